"""The shared warm start (issue #18): one per (task, sample), stored like a cell, read by every row that
starts from it (MIC, its ablations, Baselines A-D), by hash; its budget is DNO's row's."""

from __future__ import annotations

import numpy as np
import pytest
import test_bench_fakes as fakes

from mic_sim.bench import grid
from mic_sim.bench.executors import ProcessExecutor
from mic_sim.bench.grid import WARM_START, WARM_STARTED, BenchConfig, TableSpec, build_grid, stable_hash
from mic_sim.bench.runner import run_bench
from mic_sim.bench.store import ResultStore, array_digest

FAKE = "test_bench_fakes:bench_cell"


def _warm_start_keys(cells) -> dict[tuple[str, int], str]:
    return {(c.task, c.sample): c.key for c in cells if c.method == WARM_START}


def test_every_warm_started_row_depends_on_its_samples_warm_start():
    cfg = BenchConfig(protocol="cpu")
    cells = build_grid(cfg)
    ws = _warm_start_keys(cells)
    assert set(ws) == {(c.task, c.sample) for c in cells}  # every task has MIC, so a warm start
    for c in cells:
        if c.method in WARM_STARTED:
            assert c.deps == (ws[(c.task, c.sample)],), c.key
            assert c.config["warm_start"]["hash"] == ws[(c.task, c.sample)].rsplit("__", 1)[1]
        else:
            assert c.deps == () and "warm_start" not in c.config
    # Table 3's A-D and Tables 4-5's ablations start from the same x_T as MIC on every sample
    hsi2 = {c.method: c for c in cells if c.task == "HSI-2" and c.sample == 0}
    assert len({hsi2[m].deps for m in WARM_STARTED}) == 1
    # "MIC, no warm start" and the rest of Table 1 start from the seed's x_T
    assert hsi2["mic_no_warm_start"].deps == () and hsi2["dno"].deps == ()


def test_the_warm_start_budget_is_dnos_row():
    for cfg in (BenchConfig(protocol="cpu"), BenchConfig(quick=True), BenchConfig(protocol="paper"),
                BenchConfig(protocol="cpu", method_configs={"dno": {"iters": 37, "warmup": 6}})):
        ws, dno = cfg.method_config(WARM_START), cfg.method_config("dno")
        assert all(ws.get(k) == dno.get(k) for k in grid.WARM_START_FROM_DNO), (ws, dno)
        assert any("budget equals DNO's row's" in n for n in cfg.protocol_notes())
    assert BenchConfig(protocol="cpu").method_config(WARM_START) == {"iters": 100, "warmup": 17}
    # a changed DNO budget changes the warm start's hash and so every dependent's
    a = BenchConfig(protocol="cpu")
    b = BenchConfig(protocol="cpu", method_configs={"dno": {"iters": 37}})
    assert a.warm_start_hash("HSI-2") != b.warm_start_hash("HSI-2")
    assert stable_hash(a.cell_config("HSI-2", "mic")) != stable_hash(b.cell_config("HSI-2", "mic"))
    assert stable_hash(a.cell_config("HSI-2", "mdm")) == stable_hash(b.cell_config("HSI-2", "mdm"))
    # a run may set its own warm-start budget; the note then says it differs
    c = BenchConfig(protocol="cpu", method_configs={WARM_START: {"iters": 50}})
    assert c.method_config(WARM_START)["iters"] == 50
    assert any("differs from DNO's row's: iters 50 (DNO: 100)" in n for n in c.protocol_notes())
    # on a longer chain than DNO's own 10 steps, the note says an iteration costs more
    assert not any("its own 10-step chain" in n for n in a.protocol_notes())
    assert any("its own 10-step chain, the warm start through the rows' 50-step chain" in n
               for n in BenchConfig(protocol="cpu_target").protocol_notes())


def test_a_row_can_start_from_noise_instead():
    cfg = BenchConfig(protocol="cpu", tables=("table3",),
                      method_configs={"baseline_a": {"warm_start": False}})
    cells = {c.method: c for c in build_grid(cfg) if c.sample == 0}
    assert cells["baseline_a"].deps == () and cells["baseline_b"].deps != ()
    assert "Baseline A" not in cfg.protocol_notes()[-1]


def test_the_rows_that_start_from_the_warm_start_sample_the_same_chain():
    cfg = BenchConfig(protocol="cpu")
    for m in ("mic", "mic_separate", "mic_no_warm_start"):
        assert cfg.method_config(m)["config"]["eta"] == 0.0
    for m in grid.TABLE3_BASELINES:
        assert cfg.method_config(m)["eta"] == 0.0
    # and query the simulation on the same steps: MIC's rows and Baselines B-D
    sched = {"simulation_window": [0.0, 0.6], "simulation_stride": 3}
    assert {k: cfg.method_config("mic")["config"][k] for k in sched} == sched
    assert {k: cfg.method_config("baseline_d")[k] for k in sched} == sched
    raised = BenchConfig(protocol="cpu", simulation={"stride": 1, "window": [0.0, 1.0]})
    assert raised.method_config("baseline_b")["simulation_stride"] == 1
    assert any("every DDIM step" in n for n in raised.protocol_notes())


@pytest.mark.parametrize("executor", ["serial", "process"])
def test_every_warm_started_cell_reads_the_stored_warm_start_by_hash(tmp_path, executor):
    cfg = BenchConfig(tables=("table3", "table4", "table5"), samples=2)
    store = ResultStore(tmp_path / "r")
    if executor == "process":
        with ProcessExecutor(workers=2) as ex:
            s = run_bench(cfg, FAKE, store, executor=ex, progress=False)
    else:
        s = run_bench(cfg, fakes.bench_cell, store, executor="serial", progress=False)
    assert s.errors == 0
    df = store.dataframe()
    ws = _warm_start_keys(build_grid(cfg))
    dependents = df[df["method"].isin(WARM_STARTED)]
    assert set(dependents["method"]) == set(WARM_STARTED) and len(dependents) == 2 * len(WARM_STARTED)
    for r in dependents.itertuples():
        key = ws[(r.task, r.sample)]
        assert r.info_warm_start_key == key
        assert r.info_warm_start_sha256 == array_digest(store.load_arrays(key)["noise"])
    # the rows that start from noise read nothing
    assert df.loc[~df["method"].isin(WARM_STARTED), "info_warm_start_key"].isna().all()


def test_a_failed_warm_start_fails_its_dependents_and_retry_recomputes_them(tmp_path):
    cfg = BenchConfig(tables=("table4",), samples=2)
    fakes.FAIL_ONCE.add((WARM_START, 1))
    store = ResultStore(tmp_path / "r")
    s = run_bench(cfg, fakes.bench_cell, store, executor="serial", progress=False)
    df = store.dataframe().set_index(["method", "sample"])
    assert s.errors == 1 + 2  # the warm start of sample 1, and MIC and Separate handling on it
    assert "DependencyFailed" in df.loc[("mic", 1), "error"] and "one-off" in df.loc[("mic", 1), "error"]
    assert df.loc[("mic", 0), "status"] == "ok" and df.loc[("mic_no_warm_start", 1), "status"] == "ok"
    again = run_bench(cfg, fakes.bench_cell, store, executor="serial", progress=False, retry_errors=True)
    assert again.computed == 3 and again.errors == 0
    assert (store.dataframe()["status"] == "ok").all()


def test_a_dependent_cell_without_its_warm_start_input_is_refused():
    from mic_sim.bench.hooks import bench_cell

    cfg = BenchConfig(tables=("table3",), samples=1, steps=2)
    cell = next(c for c in build_grid(cfg) if c.method == "baseline_a")
    with pytest.raises(RuntimeError, match="shared warm start"):
        bench_cell(cell)


def test_real_cells_share_the_warm_start_and_warm_start_only_samples_it(tmp_path, monkeypatch):
    """The real hooks on one tiny HSI-3 sample: the warm-start cell stores x_T, MIC and Baseline A read
    it (digests match the store), and the Warm start only motion is the prior's eta = 0 chain from it."""
    import torch

    from mic_sim.bench.hooks import _prior, bench_method_meta, cell_samples
    from mic_sim.metrics.gait import root_travel

    torch.set_num_threads(1)
    spec = TableSpec("tiny", "tiny", (("HSI-3", WARM_START), ("HSI-3", "mic"), ("HSI-3", "baseline_a")))
    monkeypatch.setitem(grid.ALL_TABLES, "tiny", spec)
    cfg = BenchConfig(tables=("tiny",), samples=1, steps=3, task_configs={"HSI-3": {"simulation": False}},
                      method_configs={"dno": {"iters": 3, "warmup": 1}})
    store = ResultStore(tmp_path / "r")
    s = run_bench(cfg, "mic_sim.bench.hooks:bench_cell", store, executor="serial", progress=False)
    df = store.dataframe().set_index("method")
    assert s.errors == 0, df["error"].tolist()
    ws_key = df.loc[WARM_START, "key"]
    noise = store.load_arrays(ws_key)["noise"]
    for m in ("mic", "baseline_a"):
        assert df.loc[m, "info_warm_start_key"] == ws_key
        assert df.loc[m, "info_warm_start_sha256"] == array_digest(noise)
    cell = next(c for c in build_grid(cfg) if c.method == WARM_START)
    task, samples = cell_samples(cell.config)
    sample = samples[0]
    assert noise.shape == (sample.length, 263)
    prior = _prior("shipped", "cpu")
    with torch.no_grad():
        again = prior.sample([sample.prompt], [sample.length], [sample.seed], steps=3, eta=0.0,
                             init_noise=torch.from_numpy(noise[None])).numpy()[0]
    stored = store.load_arrays(ws_key)["features_norm"]
    np.testing.assert_allclose(stored, again, atol=1e-4)
    assert not np.allclose(store.load_arrays(df.loc["mic", "key"])["features_norm"], stored, atol=1e-3)
    # the diagnostics and both Pass ingredients are stored
    joints = store.load_arrays(ws_key)["joints"]
    assert df.loc[WARM_START, "root_travel"] == pytest.approx(float(root_travel(joints[None])[0]), rel=1e-5)
    assert -1.0 <= df.loc["mic", "text_match"] <= 1.0 and df.loc["mic", "sim_passed"] in (True, False)
    # the footnotes say where the rows start from
    mic_meta = bench_method_meta("mic", cfg.cell_config("HSI-3", "mic"))["deviations"]
    assert any("given warm-start x_T" in d for d in mic_meta)
    ws_meta = bench_method_meta(WARM_START, cfg.cell_config("HSI-3", WARM_START))["deviations"]
    assert any("3 iterations of DNO's noise optimiser" in d and "3-step DDIM chain" in d for d in ws_meta)
