"""What a cell's config hashes besides its settings: the task data (``--data`` / ``--task-data``), the
official prior's files and the evaluator's; and that a cell really reads the task data it names.

The HumanML3D folder is the tests' fixture (tests/hml_fixture.py: our clips in that layout)."""

from __future__ import annotations

import argparse
import json
import os

import numpy as np
import pytest

from mic_sim.bench import bench_cli
from mic_sim.bench.grid import (
    BenchConfig,
    build_grid,
    evaluator_fingerprint,
    prior_fingerprint,
    stable_hash,
    task_data_fingerprint,
)


def _run_config(argv: list[str]) -> BenchConfig:
    parser = argparse.ArgumentParser()
    bench_cli.register_bench(parser.add_subparsers(dest="cmd"))
    return bench_cli._config_from_args(parser.parse_args(["run", *argv]))


def test_data_option_puts_the_folders_rows_in_the_cells_and_their_hash(hml, tmp_path):
    from mic_sim.bench.tasks import freeze_task_data, load_task_data

    mine = _run_config(["--quick", "--tables", "table2", "--data", str(hml)])
    shipped = _run_config(["--quick", "--tables", "table2"])
    assert mine.task_data == os.path.abspath(hml) and shipped.task_data is None
    a = {c.method: c for c in build_grid(mine)}
    b = {c.method: c for c in build_grid(shipped)}
    assert a.keys() == b.keys() and len(a) == 10  # Table 2: ten rows, Warm start only among them
    for m in a:
        assert a[m].config["task_data"] == os.path.abspath(hml)
        assert a[m].config["task_data_sha256"] != b[m].config["task_data_sha256"]
        assert a[m].config_hash != b[m].config_hash and a[m].key != b[m].key  # never mixed in a store
    drawn = freeze_task_data(hml)
    assert a["mdm"].config["task_data_sha256"] == stable_hash(drawn["hsi1"], 16)
    assert b["mdm"].config["task_data_sha256"] == stable_hash(load_task_data()["hsi1"], 16)
    # the same rows frozen to a file (--task-data) hash alike; HOI-1's fixed rows hash alike everywhere
    frozen = tmp_path / "tasks_hml.json"
    frozen.write_text(json.dumps(drawn))
    assert task_data_fingerprint("HSI-1", str(frozen)) == a["mdm"].config["task_data_sha256"]
    assert task_data_fingerprint("HOI-1", str(hml)) == task_data_fingerprint("HOI-1")
    assert task_data_fingerprint("HSI-3", str(hml)) != task_data_fingerprint("HSI-3")  # the open set
    # the tables say where the task data came from (the folder's name, no machine path)
    from mic_sim.bench.grid import TABLES
    from mic_sim.bench.report import protocol_footnotes

    notes = protocol_footnotes(mine, TABLES["table2"])
    assert any("drawn from the test split of HumanML3D (--data)" in n for n in notes), notes
    assert not any(str(hml.parent) in n for n in notes)
    assert any("tasks_hml.json (--task-data)" in n
               for n in protocol_footnotes(BenchConfig(task_data=str(frozen)), TABLES["table2"]))
    assert not any("Task data" in n for n in protocol_footnotes(shipped, TABLES["table2"]))
    with pytest.raises(SystemExit, match="not both"):
        _run_config(["--data", str(hml), "--task-data", str(frozen)])
    with pytest.raises(SystemExit, match="not a HumanML3D folder"):
        _run_config(["--data", str(tmp_path)])


def test_an_hsi1_cell_reads_the_folders_head_targets_and_caption(hml):
    """The done-when's HSI-1 known scenario from a HumanML3D folder, through the real cell."""
    from mic_sim.bench.hooks import bench_cell, cell_samples
    from mic_sim.bench.tasks import HEAD, freeze_task_data, load_task_data

    cfg = BenchConfig(tables=("table2",), quick=True, steps=4, task_data=str(hml),
                      task_configs={"HSI-1": {"simulation": False}}, method_configs={"ik": {"iters": 2}})
    cell = next(c for c in build_grid(cfg) if c.method == "ik")
    row0 = freeze_task_data(hml)["hsi1"][0]
    shipped0 = load_task_data()["hsi1"][0]
    assert row0["caption"] != shipped0["caption"] or row0["targets"] != shipped0["targets"]
    _, samples = cell_samples(cell.config)
    assert samples[0].prompt == row0["caption"] and samples[0].length == row0["length"]
    out = bench_cell(cell)
    assert out["info"]["prompt"] == row0["caption"]
    np.testing.assert_allclose(out["info"]["targets"]["head_heights"], row0["targets"])
    # ... which are the head heights of that clip of the folder's test split at frames 0, L/2, L-1
    name, _, window = row0["id"].partition("@")
    a = int(window.split("-")[0]) if window else 0
    head = np.load(hml / "new_joints" / f"{name}.npy")[:, HEAD, 1]
    L = row0["length"]
    np.testing.assert_allclose(row0["targets"], head[a + np.array([0, L // 2, L - 1])], atol=1e-5)
    # a worker whose task data gives other rows than the run's refuses the cell
    bad = dict(cell.config, task_data_sha256="0" * 16)
    with pytest.raises(RuntimeError, match="differ from the run's"):
        cell_samples(bad)


def test_official_prior_fingerprint_hashes_the_files_it_loads(tmp_path):
    ckpt = tmp_path / "save" / "model000475000.pt"
    ckpt.parent.mkdir(parents=True)
    ckpt.write_bytes(b"mdm weights")
    (ckpt.parent / "args.json").write_text('{"arch": "trans_enc"}')
    stats = tmp_path / "HumanML3D"
    stats.mkdir()
    np.save(stats / "Mean.npy", np.zeros(263, np.float32))
    np.save(stats / "Std.npy", np.ones(263, np.float32))
    spec = f"official:{ckpt},stats={stats}"
    fp = prior_fingerprint(spec)
    assert not fp.startswith("unavailable") and prior_fingerprint(spec) == fp
    h = stable_hash(BenchConfig(prior=spec).cell_config("HSI-1", "mdm"))
    for path, content in ((ckpt, b"other weights"), (ckpt.parent / "args.json", b"{}"),
                          (stats / "Std.npy", None)):
        old = path.read_bytes()
        if content is None:
            np.save(path, np.full(263, 2.0, np.float32))
        else:
            path.write_bytes(content)
        assert prior_fingerprint(spec) != fp, path.name
        assert stable_hash(BenchConfig(prior=spec).cell_config("HSI-1", "mdm")) != h
        path.write_bytes(old)
        assert prior_fingerprint(spec) == fp
    assert prior_fingerprint(f"official:{tmp_path / 'nope.pt'}").startswith("unavailable:")


def test_the_evaluator_enters_every_cells_hash(tmp_path, monkeypatch):
    monkeypatch.delenv("MIC_SIM_EVALUATOR", raising=False)
    t2m = tmp_path / "MDM"
    (t2m / "t2m" / "text_mot_match" / "model").mkdir(parents=True)
    (t2m / "t2m" / "text_mot_match" / "model" / "finest.tar").write_bytes(b"t2m weights")
    (t2m / "glove").mkdir()
    for k in ("data.npy", "words.pkl", "idx.pkl"):
        (t2m / "glove" / f"our_vab_{k}").write_bytes(k.encode())
    (t2m / "dataset").mkdir()
    for k in ("mean", "std"):
        np.save(t2m / "dataset" / f"t2m_{k}.npy", np.zeros(263))
    spec = f"t2m:{t2m}"
    ours = BenchConfig().cell_config("HSI-3", "mdm")
    theirs = BenchConfig(evaluator=spec).cell_config("HSI-3", "mdm")
    assert ours["evaluator_sha256"] == evaluator_fingerprint() != theirs["evaluator_sha256"]
    assert not theirs["evaluator_sha256"].startswith("unavailable")
    (t2m / "glove" / "our_vab_data.npy").write_bytes(b"other vectors")
    assert evaluator_fingerprint(spec) != theirs["evaluator_sha256"]
    # "shipped" resolves like load_evaluator: $MIC_SIM_EVALUATOR first
    monkeypatch.setenv("MIC_SIM_EVALUATOR", spec)
    assert evaluator_fingerprint("shipped") == evaluator_fingerprint(spec)
    assert _run_config([]).evaluator == spec  # --evaluator defaults to $MIC_SIM_EVALUATOR
