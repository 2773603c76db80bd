"""Results store: atomic writes, torn / corrupt files, NaN handling, the invocation log."""

from __future__ import annotations

import json
import math
import os
from unittest import mock

import numpy as np
import pytest
import test_bench_fakes as fakes

from mic_sim.bench.grid import BenchConfig
from mic_sim.bench.runner import run_bench
from mic_sim.bench.store import ResultStore, atomic_write_bytes


def row(key="HSI-2__mic__00000__abc", **metrics):
    return {
        "key": key,
        "task": "HSI-2",
        "method": "mic",
        "sample": 0,
        "seed": 1,
        "config_hash": "abc",
        "status": "ok",
        "metrics": metrics or {"c_err": 0.1},
        "timings": {"cell_s": 0.5},
    }


def test_roundtrip_and_nan_becomes_null(tmp_path):
    store = ResultStore(tmp_path)
    store.write(
        row(c_err=float("nan"), skating=np.float32(0.25), passed=np.bool_(True)),
        {"joints": np.ones((3, 22, 3), np.float32)},
    )
    got = store.read("HSI-2__mic__00000__abc")
    assert got["metrics"] == {"c_err": None, "skating": 0.25, "passed": True}
    df = store.dataframe()
    assert math.isnan(df.loc[0, "c_err"]) and df.loc[0, "time_cell_s"] == 0.5
    assert store.load_arrays("HSI-2__mic__00000__abc")["joints"].shape == (3, 22, 3)


def test_failed_write_leaves_old_file_and_no_tmp(tmp_path):
    store = ResultStore(tmp_path)
    store.write(row(c_err=0.1))
    path = store.cell_path("HSI-2__mic__00000__abc")
    with mock.patch("os.replace", side_effect=OSError("disk full")), pytest.raises(OSError):
        store.write(row(c_err=0.9))
    assert json.loads(path.read_text())["metrics"]["c_err"] == 0.1
    assert list(tmp_path.glob("cells/.*")) == []  # the temporary file was removed


def test_torn_file_is_ignored_and_recomputed(tmp_path):
    cfg = BenchConfig(tables=("table4",), samples=3)
    store = ResultStore(tmp_path)
    run_bench(cfg, fakes.bench_cell, store, executor="serial", progress=False)
    files = sorted(store.cells_dir.glob("*.json"))
    whole = files[0].read_bytes()
    files[0].write_bytes(whole[: len(whole) // 2])  # a torn write (e.g. copied by a killed process)
    (store.cells_dir / ".x.json.123.tmp").write_bytes(b"{")  # a leftover temporary file
    other = ResultStore(tmp_path / "other")
    run_bench(cfg, fakes.bench_cell, other, executor="serial", progress=False)
    with pytest.warns(UserWarning, match="unreadable"):
        assert files[0].stem not in store.done_keys()
    with pytest.warns(UserWarning):
        s = run_bench(cfg, fakes.bench_cell, store, executor="serial", progress=False)
    assert s.computed == 1 and s.skipped == 11  # Table 4: 4 rows x 3 samples
    redone, clean = (json.loads(p.read_bytes()) for p in (files[0], other.cells_dir / files[0].name))
    assert redone["metrics"] == clean["metrics"] and redone["seed"] == clean["seed"]


def test_wrong_key_in_file_is_rejected(tmp_path):
    store = ResultStore(tmp_path)
    atomic_write_bytes(store.cell_path("a"), json.dumps(row(key="b")).encode())
    with pytest.warns(UserWarning, match="malformed"):
        assert store.read("a") is None


def test_log_tolerates_torn_last_line(tmp_path):
    store = ResultStore(tmp_path)
    store.append_log({"event": "end", "wall_s": 1.5})
    with open(tmp_path / "invocations.jsonl", "a") as fh:
        fh.write('{"event": "end", "wal')
    assert store.read_log() == [{"event": "end", "wall_s": 1.5}]


def test_atomic_write_creates_parents(tmp_path):
    p = tmp_path / "a" / "b" / "c.txt"
    atomic_write_bytes(p, b"x")
    assert p.read_bytes() == b"x" and os.listdir(p.parent) == ["c.txt"]
