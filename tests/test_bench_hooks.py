"""The real benchmark cell (bench/hooks.py) on one cheap cell with the shipped prior."""

from __future__ import annotations

import numpy as np
import pytest

from mic_sim.bench.grid import BenchConfig, build_grid
from mic_sim.bench.hooks import bench_cell, bench_method_meta, cell_samples


def _cell(method="ik", task="HSI-3"):
    cfg = BenchConfig(tables=("table1",), samples=1, steps=4,
                      task_configs={task: {"simulation": False}},
                      method_configs={"ik": {"iters": 5}})
    return next(c for c in build_grid(cfg) if c.task == task and c.method == method)


def test_a_real_cell_reports_every_metric_from_the_task_and_the_simulation():
    cell = _cell()
    row = bench_cell(cell)
    m = row["metrics"]
    assert set(m) == {"skating", "max_acc", "c_err", "success", "passed", "sim_passed", "root_travel",
                      "root_speed", "text_match"}
    task, samples = cell_samples(cell.config)
    j = row["arrays"]["joints"][None]
    L = samples[cell.sample].length
    assert j.shape == (1, L, 22, 3) and np.isfinite(j).all()
    # C.Err and success are the task's own on the stored motion; Pass implies success
    np.testing.assert_allclose(task.c_err(j, [L], [samples[0]])[0], m["c_err"], rtol=1e-5, atol=1e-7)
    assert m["success"] == bool(task.success(j, [L], [samples[0]])[0])
    assert not m["passed"] or m["success"]
    # Pass (tracked) needs the check to pass; the check alone is stored for the paper-comparable Pass
    assert not m["passed"] or m["sim_passed"]
    assert (row["pass_reason"] == "task-failed-on-tracked-motion") == (m["sim_passed"] and not m["passed"])
    # the diagnostics: the pelvis's ground path and the evaluator's motion-prompt cosine
    step = np.linalg.norm(np.diff(j[0, :, 0][:, [0, 2]], axis=0), axis=-1)
    assert m["root_travel"] == pytest.approx(float(step.sum()), rel=1e-5)
    assert m["root_speed"] == pytest.approx(m["root_travel"] / (L - 1) * 20, rel=1e-9)
    assert -1.0 <= m["text_match"] <= 1.0
    assert row["pass_reason"] == "ok" if m["passed"] else row["pass_reason"] != "ok"
    assert row["info"]["length"] == L and row["timings"]["generate_s"] > 0


def test_a_misspelt_method_setting_is_an_error():
    import pytest

    cfg = BenchConfig(tables=("table1",), samples=1, method_configs={"ik": {"iterations": 5}})
    cell = next(c for c in build_grid(cfg) if c.method == "ik")
    with pytest.raises(ValueError, match="iterations"):
        bench_cell(cell)


def test_method_metadata_carries_deviations_for_footnotes():
    meta = bench_method_meta("dno")
    assert meta["label"] == "DNO" and meta["deviations"]


def test_table2_set_metrics_from_a_real_store(tmp_path):
    """FID / Diversity / R-precision through the real hooks on real stored cells (the store's
    dataframe, not the raw rows, is what the report hands to ``bench_set_metrics``)."""
    from mic_sim.bench import hooks
    from mic_sim.bench.executors import SerialExecutor
    from mic_sim.bench.report import build_tables
    from mic_sim.bench.store import ResultStore

    cfg = BenchConfig(tables=("table2",), samples=4, steps=4,
                      task_configs={"HSI-1": {"simulation": False}}, method_configs={"ik": {"iters": 3}})
    grid = [c for c in build_grid(cfg) if c.method == "mdm"]
    assert len(grid) == 4
    store = ResultStore(tmp_path / "run")
    for _, row, arrays in SerialExecutor().run(bench_cell, grid):
        store.write(row, arrays)
    table = build_tables(store, cfg, set_metrics_fn=hooks.bench_set_metrics)["table2"]
    t2 = table.data
    row = t2[t2.method == "mdm"].iloc[0]
    assert row["n"] == 4
    assert np.isfinite([row["fid"], row["diversity"], row["r_prec_top3"]]).all()
    assert 0.0 <= row["r_prec_top3"] <= 1.0
    # the table says which evaluator produced them: a CSV column and a footnote
    assert row["evaluator"].startswith("mic-sim's own text-motion evaluator")
    assert any(n.startswith("FID, Diversity and R-precision computed by mic-sim's own") and "'shipped'" in n
               for n in table.footnotes), table.footnotes


def test_footnotes_describe_the_run_not_the_row_defaults():
    """The CPU protocol's 10 steps and MIC's warm start reach the deviations the report prints."""
    from mic_sim.bench.grid import BenchConfig as BC

    cfg = BC(protocol="cpu")
    mic = bench_method_meta("mic", cfg.cell_config("HSI-2", "mic"))["deviations"]
    assert any("DDIM 10 steps" in d for d in mic), mic
    assert any("given warm-start x_T" in d for d in mic), mic  # the shared warm start
    ws = bench_method_meta("warm_start", cfg.cell_config("HSI-2", "warm_start"))["deviations"]
    assert any("100 iterations of DNO's noise optimiser" in d and "lr warm-up 17" in d
               and "10-step DDIM chain" in d for d in ws), ws
    b = bench_method_meta("baseline_b", cfg.cell_config("HSI-2", "baseline_b"))["deviations"]
    assert any("one step in 3" in d and "[0, 0.6]" in d for d in b), b
    assert any("given warm-start x_T" in d for d in b) and any("eta = 0" in d for d in b), b
    mdm = bench_method_meta("mdm", cfg.cell_config("HSI-2", "mdm"))["deviations"]
    assert not any("DDIM 50" in d for d in mdm), mdm
    assert any("DDIM 50" in d for d in bench_method_meta("mdm")["deviations"])  # the row's default
