"""`mic-sim generate --task T --method M` composes task, method, metrics and the shipped prior."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mic_sim.cli import main


def test_generate_requires_a_prompt_or_a_task(tmp_path):
    with pytest.raises(SystemExit):
        main(["generate", "--out", str(tmp_path)])


def test_generate_for_a_task_writes_arrays_and_a_summary(tmp_path):
    out = tmp_path / "g"
    assert main(["generate", "--task", "hsi3", "--method", "ik", "--n", "1", "--out", str(out),
                 "--no-sim", "--no-plot"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    row = summary["samples"][0]
    joints = np.load(out / "joints.npy")
    assert joints.shape[0] == 1 and joints.shape[2:] == (22, 3) and np.isfinite(joints).all()
    # the summary's C.Err is the task's own on the saved motion
    from mic_sim.bench.tasks import get_task

    task = get_task("hsi3")
    s = task.samples(1, 0)
    assert row["length"] == s[0].length and row["prompt"] == s[0].prompt
    np.testing.assert_allclose(task.c_err(joints, [s[0].length], s)[0], row["c_err"], rtol=1e-5)
    res = np.load(out / "results.npy", allow_pickle=True).item()
    assert res["motion"].shape == (1, 22, 3, joints.shape[1])
