"""Grid, runner, executors: errors, resume, determinism across worker counts, kill + resume, Ray."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import test_bench_fakes as fakes

from mic_sim.bench.executors import CellFunction, ProcessExecutor, SerialExecutor, execute_cell
from mic_sim.bench.grid import PROTOCOLS, BenchConfig, build_grid, sample_seed
from mic_sim.bench.report import build_tables, tables_equal
from mic_sim.bench.runner import run_bench
from mic_sim.bench.store import ResultStore

TESTS = Path(__file__).resolve().parent
FAKE = "test_bench_fakes:bench_cell"


def small(**kw) -> BenchConfig:
    kw.setdefault("tables", ("table3", "table4", "table5"))
    kw.setdefault("samples", 3)
    return BenchConfig(**kw)


def test_grid_dedups_shared_cells_and_seeds_are_per_sample():
    cells = build_grid(BenchConfig(samples=2))
    keys = [c.key for c in cells]
    assert len(keys) == len(set(keys))
    mic_hsi2 = [c for c in cells if c.task == "HSI-2" and c.method == "mic"]
    assert len(mic_hsi2) == 2  # in Tables 1, 3, 4 and 5 but computed once
    # Table 1: 9+9+11+11 rows (with Warm start only and MIC, no warm start), Table 2: 10, Tables 3-5
    # add 4+1+3 methods on HSI-2
    assert len(cells) == 2 * (40 + 10 + 4 + 1 + 3)
    seeds = {(c.task, c.sample): set() for c in cells}
    for c in cells:
        seeds[(c.task, c.sample)].add(c.seed)
    assert all(len(s) == 1 for s in seeds.values())  # every method sees the same sample seed
    assert sample_seed(10, "HSI-2", 0) != sample_seed(10, "HSI-2", 1) != sample_seed(11, "HSI-2", 1)


def test_protocol_sample_counts_and_quick():
    cells = build_grid(BenchConfig(tables=("table2",)))
    assert len(cells) == 10 * 544
    quick = BenchConfig(tables=("table4",), quick=True)
    assert quick.n_samples("HSI-2") == 1 and quick.n_steps() == 10
    assert BenchConfig().n_steps() == 100
    cpu = BenchConfig(protocol="cpu")
    assert cpu.n_steps() == 10 and cpu.n_samples("HSI-3") == PROTOCOLS["cpu"]["samples"]["HSI-3"]
    # the protocol's row settings sit under the run's own, MICConfig fields merged
    mine = BenchConfig(protocol="cpu", method_configs={"mic": {"config": {"temperature": 0.5}}})
    mc = mine.method_config("mic")
    assert mc["config"]["temperature"] == 0.5 and mc["config"]["eta"] == 0.0
    assert mine.cell_config("HSI-2", "mic")["method_config"] == mc
    with pytest.raises(ValueError, match="unknown protocol"):
        BenchConfig(protocol="nope")


def test_config_hash_separates_configs():
    a = {c.method: c.config_hash for c in build_grid(small())}
    b = {c.method: c.config_hash for c in build_grid(small(method_configs={"mic": {"M": 8}}))}
    assert a["mic"] != b["mic"] and a["baseline_a"] == b["baseline_a"]
    assert {c.config_hash for c in build_grid(small(quick=True))}.isdisjoint(a.values())
    # the DDIM timestep spacing changes every sample, so it separates every cell
    assert {c.config_hash for c in build_grid(small(spacing="leading"))}.isdisjoint(a.values())
    with pytest.raises(ValueError, match="spacing"):
        small(spacing="linear")


def test_error_cell_is_recorded_and_run_continues(tmp_path):
    cfg = small(extra={"fail": [["mic", 1]]})
    summary = run_bench(cfg, fakes.bench_cell, tmp_path / "r", executor="serial", progress=False)
    assert summary.computed == summary.total == 33 and summary.errors == 1
    df = ResultStore(tmp_path / "r").dataframe()
    err = df[df["status"] == "error"]
    assert len(err) == 1 and err.iloc[0]["method"] == "mic" and err.iloc[0]["sample"] == 1
    assert "fake failure in mic sample 1" in err.iloc[0]["error"]
    assert (df["status"] == "ok").sum() == 32
    # error rows count as done; --retry-errors recomputes exactly them
    again = run_bench(cfg, fakes.bench_cell, tmp_path / "r", executor="serial", progress=False)
    assert again.computed == 0 and again.skipped == 33
    retry = run_bench(
        cfg, fakes.bench_cell, tmp_path / "r", executor="serial", progress=False, retry_errors=True
    )
    assert retry.computed == 1 and retry.errors == 1


def test_bad_cell_output_is_an_error_row():
    cell = build_grid(small())[0]
    row, _ = execute_cell(lambda c: {"metrics": {"skating": 0.1}}, cell)
    assert row["status"] == "error" and "max_acc" in row["error"]
    row, _ = execute_cell(lambda c: None, cell)
    assert row["status"] == "error" and "metrics" in row["error"]
    row, _ = execute_cell(CellFunction("no_such_module_xyz:f"), cell)
    assert row["status"] == "error" and "no_such_module_xyz" in row["error"]
    with pytest.raises(ValueError, match="module:function"):
        CellFunction("nocolon").resolve()


def test_bad_cell_reference_fails_before_running(tmp_path):
    with pytest.raises(ModuleNotFoundError):
        run_bench(small(), "no_such_module_xyz:f", tmp_path / "r", executor="serial", progress=False)
    with pytest.raises(AttributeError):
        run_bench(small(), "test_bench_fakes:nope", tmp_path / "r", executor="serial", progress=False)
    assert not list(tmp_path.glob("r/cells/*.json"))


def test_resume_skips_done_cells(tmp_path):
    store = ResultStore(tmp_path / "r")
    first = run_bench(small(), fakes.bench_cell, store, executor="serial", progress=False)
    assert first.computed == 33
    victims = sorted(store.cells_dir.glob("*.json"))[:3]
    for p in victims:
        p.unlink()
    calls = []

    def counting(cell):
        calls.append(cell.key)
        return fakes.bench_cell(cell)

    second = run_bench(small(), counting, store, executor="serial", progress=False)
    assert second.skipped == 30 and second.computed == 3
    assert sorted(calls) == sorted(p.stem for p in victims)


def test_keyboard_interrupt_keeps_finished_cells(tmp_path):
    n = []

    def interrupt_after_5(cell):
        if len(n) == 5:
            raise KeyboardInterrupt
        n.append(1)
        return fakes.bench_cell(cell)

    s = run_bench(small(), interrupt_after_5, tmp_path / "r", executor="serial", progress=False)
    assert s.interrupted and s.computed == 5
    s2 = run_bench(small(), fakes.bench_cell, tmp_path / "r", executor="serial", progress=False)
    assert not s2.interrupted and s2.skipped == 5 and s2.computed == 28


def test_ctrl_c_inside_a_store_write_is_an_interrupt(tmp_path, monkeypatch):
    """Ctrl-C while numpy's savez closes its zip surfaces as a ValueError whose context is the
    KeyboardInterrupt (seen in CI): the run must still stop as interrupted, keep the finished cells and
    store nothing of the cell being written."""
    import numpy as np

    calls = []
    real = np.savez_compressed

    def savez_interrupted(*a, **k):
        calls.append(1)
        if len(calls) == 4:
            try:
                raise KeyboardInterrupt
            except KeyboardInterrupt:
                raise ValueError("Can't close the ZIP file while there is an open writing handle on it.")  # noqa: B904 (implicit context, as zipfile raises it)
        return real(*a, **k)

    monkeypatch.setattr(np, "savez_compressed", savez_interrupted)
    store = ResultStore(tmp_path / "r")
    s = run_bench(small(), fakes.bench_cell, store, executor="serial", progress=False)
    assert s.interrupted and s.computed == 3
    assert len(list(store.cells_dir.glob("*.json"))) == 3
    monkeypatch.setattr(np, "savez_compressed", real)
    s2 = run_bench(small(), fakes.bench_cell, store, executor="serial", progress=False)
    assert not s2.interrupted and s2.skipped == 3 and s2.computed == 30
    # any other error still propagates
    monkeypatch.setattr(np, "savez_compressed", lambda *a, **k: (_ for _ in ()).throw(ValueError("disk")))
    with pytest.raises(ValueError, match="disk"):
        run_bench(small(), fakes.bench_cell, tmp_path / "r2", executor="serial", progress=False)


def test_deterministic_across_worker_counts(tmp_path):
    cfg = small(samples=2)
    run_bench(cfg, fakes.bench_cell, tmp_path / "serial", executor=SerialExecutor(), progress=False)
    with ProcessExecutor(workers=2) as ex:
        s = run_bench(cfg, FAKE, tmp_path / "pool", executor=ex, progress=False)
    assert s.errors == 0 and s.computed == 22
    a = build_tables(ResultStore(tmp_path / "serial"), cfg)
    b = build_tables(ResultStore(tmp_path / "pool"), cfg)
    assert tables_equal(a, b)
    # and the tables are not trivially equal: a different seed changes them
    run_bench(
        small(samples=2, seed=11), fakes.bench_cell, tmp_path / "s11", executor="serial", progress=False
    )
    assert not tables_equal(a, build_tables(ResultStore(tmp_path / "s11"), small(samples=2, seed=11)))


def test_crashing_worker_becomes_an_error_row(tmp_path):
    cfg = small(samples=2, extra={"crash": [["baseline_b", 1]]})
    with ProcessExecutor(workers=2) as ex:
        s = run_bench(cfg, FAKE, tmp_path / "r", executor=ex, progress=False)
    assert s.computed == s.total == 22 and s.errors == 1
    df = ResultStore(tmp_path / "r").dataframe()
    bad = df[df["status"] == "error"].iloc[0]
    assert (bad["method"], bad["sample"]) == ("baseline_b", 1) and "WorkerCrash" in bad["error"]
    run_bench(small(samples=2), fakes.bench_cell, tmp_path / "ok", executor="serial", progress=False)
    good = ResultStore(tmp_path / "ok").dataframe()
    keep = df["status"] == "ok"
    assert (df.loc[keep, "c_err"].to_numpy() == good.loc[keep.to_numpy(), "c_err"].to_numpy()).all()


def test_killed_run_resumes_to_the_same_tables(tmp_path):
    """SIGKILL the CLI (and its workers) midway, rerun it, compare to an uninterrupted run."""
    cfg_json = tmp_path / "cfg.json"
    cfg_json.write_text(json.dumps({"note": "kill test"}))
    results = tmp_path / "results"
    cmd = [
        sys.executable,
        "-m",
        "mic_sim.bench.bench_cli",
        "run",
        "--hooks",
        "test_bench_fakes",
        "--tables",
        "table3,table4,table5",
        "--samples",
        "4",
        "--protocol",
        "paper",
        "--results",
        str(results),
        "--run",
        "k",
        "--workers",
        "2",
        "--no-progress",
        "--no-report",
        "--config-json",
        str(cfg_json),
    ]
    env = dict(
        os.environ,
        MIC_SIM_FAKE_SLEEP="0.1",
        PYTHONPATH=os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]),
    )
    cells_dir = results / "k" / "cells"
    proc = subprocess.Popen(
        cmd, env=env, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        if cells_dir.exists() and len(list(cells_dir.glob("*.json"))) >= 8:
            break
        time.sleep(0.02)
    assert proc.poll() is None, f"run finished before it could be killed: {proc.communicate()}"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    stored = len(list(cells_dir.glob("*.json")))
    assert 8 <= stored < 44
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert f"{44 - stored} new, {stored} resumed" in out.stdout
    cfg = small(samples=4, extra={"note": "kill test"})
    run_bench(cfg, fakes.bench_cell, tmp_path / "clean", executor="serial", progress=False)
    resumed = build_tables(ResultStore(results / "k"), cfg)
    clean = build_tables(ResultStore(tmp_path / "clean"), cfg)
    assert all(t.data["n"].eq(4).all() for t in resumed.values())
    assert tables_equal(resumed, clean)  # means, rates and their intervals, to the last bit
    # ... and so are the paired comparisons with MIC and the generated analysis of results.md
    from mic_sim.bench import analysis
    from mic_sim.bench.report import select_cells, task_rows

    rows = [select_cells(ResultStore(p).dataframe(), cfg) for p in (results / "k", tmp_path / "clean")]
    tm = task_rows(clean)
    a, b = (analysis.paired_table(r, tm) for r in rows)
    assert len(a) and a.equals(b)
    assert analysis.analysis_markdown(rows[0], tm) == analysis.analysis_markdown(rows[1], tm)


@pytest.mark.ray  # starts a local Ray: `tox -e ray` (tests/conftest.py); tests/test_bench_ray.py: a cluster
@pytest.mark.filterwarnings("ignore:Ray local mode unavailable")
def test_ray_local_mode(tmp_path):
    ray = pytest.importorskip("ray")
    from mic_sim.bench.executors import RayExecutor

    cfg = small(samples=1, extra={"fail": [["mic", 0]]})
    ex = RayExecutor(local_mode=True, num_cpus=1, init_kwargs={"include_dashboard": False})
    try:
        s = run_bench(cfg, FAKE, tmp_path / "ray", executor=ex, progress=False)
    finally:
        ex.shutdown()
    assert not ray.is_initialized()
    assert s.computed == 11 and s.errors == 1  # Tables 3-5: 11 HSI-2 rows (with issue #18's two)
    run_bench(cfg, fakes.bench_cell, tmp_path / "ser", executor="serial", progress=False)
    assert tables_equal(
        build_tables(ResultStore(tmp_path / "ray"), cfg), build_tables(ResultStore(tmp_path / "ser"), cfg)
    )


def test_ctrl_c_stops_quickly_and_keeps_finished_cells(tmp_path):
    cfg_json = tmp_path / "cfg.json"
    cfg_json.write_text(json.dumps({}))
    cmd = [
        sys.executable,
        "-m",
        "mic_sim.bench.bench_cli",
        "run",
        "--hooks",
        "test_bench_fakes",
        "--tables",
        "table4",
        "--samples",
        "20",
        "--results",
        str(tmp_path),
        "--run",
        "c",
        "--workers",
        "2",
        "--no-progress",
        "--no-report",
        "--config-json",
        str(cfg_json),
    ]
    env = dict(
        os.environ,
        MIC_SIM_FAKE_SLEEP="0.2",
        PYTHONPATH=os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]),
    )
    proc = subprocess.Popen(
        cmd,
        env=env,
        start_new_session=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    cells_dir = tmp_path / "c" / "cells"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (
        cells_dir.exists() and len(list(cells_dir.glob("*.json"))) >= 4
    ):
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal does: the whole process group
    t0 = time.monotonic()
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 130 and time.monotonic() - t0 < 5, err
    assert "interrupted:" in out and "rerun the same command to resume" in err
    stored = len(list(cells_dir.glob("*.json")))
    assert 4 <= stored < 80 and f"{stored}/80 cells stored" in out


def test_the_prior_checkpoint_content_enters_the_cell_hash(tmp_path, monkeypatch):
    """Retraining the shipped prior (or pointing $MIC_SIM_PRIOR elsewhere) must recompute cells."""
    from mic_sim.bench.grid import BenchConfig, stable_hash

    a, b = tmp_path / "a.pt", tmp_path / "b.pt"
    a.write_bytes(b"weights one")
    b.write_bytes(b"weights two")
    cfg = BenchConfig(protocol="cpu")
    monkeypatch.setenv("MIC_SIM_PRIOR", str(a))
    h_a = stable_hash(cfg.cell_config("HSI-2", "mdm"))
    assert stable_hash(cfg.cell_config("HSI-2", "mdm")) == h_a  # stable
    monkeypatch.setenv("MIC_SIM_PRIOR", str(b))
    assert stable_hash(cfg.cell_config("HSI-2", "mdm")) != h_a
    b.write_bytes(b"weights one")  # same content again: same hash
    assert stable_hash(cfg.cell_config("HSI-2", "mdm")) == h_a
    explicit = BenchConfig(protocol="cpu", prior=str(a))
    same = cfg.cell_config("HSI-2", "mdm")["prior_sha256"]
    assert explicit.cell_config("HSI-2", "mdm")["prior_sha256"] == same


def test_the_simulation_calibration_enters_the_cell_hash(monkeypatch):
    """A recalibrated simulation check changes verdicts: cells must be recomputed, not reused."""
    from mic_sim.bench import grid
    from mic_sim.bench.grid import BenchConfig, stable_hash
    from mic_sim.sim.check import Calibration

    cfg = BenchConfig(protocol="cpu")
    h = stable_hash(cfg.cell_config("HSI-2", "mdm"))
    assert stable_hash(cfg.cell_config("HSI-2", "mdm")) == h
    shipped = Calibration.load()
    monkeypatch.setattr(Calibration, "load", classmethod(lambda cls, path=None: cls(
        **{**grid.asdict(shipped), "balance_torque": shipped.balance_torque * 1.5})))
    assert stable_hash(cfg.cell_config("HSI-2", "mdm")) != h
