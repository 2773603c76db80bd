"""The real benchmark cell (bench/hooks.py) on one cheap cell with the shipped prior."""

from __future__ import annotations

import numpy as np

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
    assert set(m) == {"skating", "max_acc", "c_err", "success", "passed"}
    task, samples = cell_samples(cell.config)
    j = row["arrays"]["joints"][None]
    L = samples[cell.sample].length
    assert j.shape == (1, L, 22, 3) and np.isfinite(j).all()
    # C.Err and success are the task's own on the stored motion; Pass implies success
    np.testing.assert_allclose(task.c_err(j, [L], [samples[0]])[0], m["c_err"], rtol=1e-5, atol=1e-7)
    assert m["success"] == bool(task.success(j, [L], [samples[0]])[0])
    assert not m["passed"] or m["success"]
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
