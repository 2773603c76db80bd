"""User errors of `mic-sim`: one line on stderr that says what is wrong and what is expected, exit
status 2, no traceback (mic_sim.errors.UserError and mic_sim.cli.main)."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from mic_sim.cli import main
from mic_sim.errors import UserError
from mic_sim.sim.synthetic import squat


def run(argv, capsys) -> tuple[int, str]:
    """``mic-sim ARGV`` in this process: (exit status, stderr)."""
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as stop:  # argparse
        rc = stop.code
    return rc, capsys.readouterr().err


def assert_one_line(rc, err, *fragments):
    lines = err.strip().splitlines()
    assert rc == 2, (rc, err)
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("mic-sim"), err
    for f in fragments:
        assert f in lines[0], (f, lines[0])


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """One file per kind of bad motion file, and a good one."""
    d = tmp_path_factory.mktemp("bad")
    x = squat(20, depth=0.2)
    kinds = ("good", "dir", "empty", "text", "truncated", "npz", "joints21", "flat", "vector", "strings",
             "nan", "one_frame", "one_row", "cm", "no_motion", "short_len", "long_len", "pickled_list",
             "no_motions", "nan_features")
    out = {k: d / f"{k}.npy" for k in kinds}
    np.save(out["good"], x)
    out["dir"].mkdir()
    out["empty"].write_bytes(b"")
    out["text"].write_text("frame,x,y,z\n0,1,2,3\n")
    np.save(out["truncated"], np.stack([x] * 4))
    out["truncated"].write_bytes(out["truncated"].read_bytes()[:-5000])
    with open(out["npz"], "wb") as fh:
        np.savez(fh, joints=x)
    np.save(out["joints21"], x[:, :21])
    np.save(out["flat"], x.reshape(20, 66))
    np.save(out["vector"], np.zeros(7))
    np.save(out["strings"], np.array([["a", "b"]]))
    bad = x.copy()
    bad[5, 4, 1] = np.nan
    np.save(out["nan"], bad)
    np.save(out["one_frame"], x[:1])
    np.save(out["one_row"], np.zeros((1, 263), np.float32))
    np.save(out["cm"], x * 100.0)
    np.save(out["no_motion"], {"text": ["a"]}, allow_pickle=True)
    motion = x[None].transpose(0, 2, 3, 1)
    np.save(out["short_len"], {"motion": motion, "lengths": [1]}, allow_pickle=True)
    np.save(out["long_len"], {"motion": motion, "lengths": [50]}, allow_pickle=True)
    np.save(out["pickled_list"], np.array([[1, 2], "x"], dtype=object), allow_pickle=True)
    np.save(out["no_motions"], np.zeros((0, 20, 22, 3), np.float32))
    feats = np.zeros((10, 263), np.float32)
    feats[3, 7] = np.inf
    np.save(out["nan_features"], feats)
    return out


# (file kind, fragments the one line must hold)
CHECK_CASES = [
    ("missing", ("no such motion file",)),
    ("dir", ("is a directory",)),
    ("empty", ("the file is empty", "expected a .npy file holding joints (T,22,3)")),
    ("text", ("not a NumPy .npy file", "expected")),
    ("truncated", ("truncated or damaged .npy file",)),
    ("npz", ("an .npz archive (arrays: joints)", "expected a .npy file")),
    ("joints21", ("shape (20, 21, 3)", "21 joints", "expected joints (T,22,3)")),
    ("flat", ("shape (20, 66)", "flattened joints? reshape to (..., 22, 3)")),
    ("vector", ("shape (7,)", "expected joints")),
    ("strings", ("not numbers",)),
    ("nan", ("motion 0 has NaN or Inf joint values (first at frame 5, joint 4 (left_knee))",
             "must be a finite number")),
    ("one_frame", ("needs at least 2 frames per motion, got 1",)),
    ("one_row", ("needs at least 2 feature rows",)),
    ("cm", ("centimetres or millimetres?", "expected metres")),
    ("no_motion", ("a dict without 'motion'",)),
    ("short_len", ("motion 0 has length 1; each motion needs at least 2 frames",)),
    ("long_len", ("length 50 but 'motion' holds only 20 frames",)),
    ("pickled_list", ("not numbers",)),
    ("no_motions", ("holds no motions",)),
    ("nan_features", ("NaN or Inf feature values (first at frame 3)",)),
]


@pytest.mark.parametrize("kind,fragments", CHECK_CASES, ids=[c[0] for c in CHECK_CASES])
def test_check_bad_file_is_one_line_and_status_2(files, capsys, kind, fragments):
    path = files.get(kind, files["good"].parent / "does_not_exist.npy")
    rc, err = run(["check", path], capsys)
    assert_one_line(rc, err, "mic-sim check: error:", *fragments)


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0, reason="root reads every file")
def test_check_unreadable_file(files, capsys, tmp_path):
    p = tmp_path / "locked.npy"
    p.write_bytes(files["good"].read_bytes())
    p.chmod(0)
    try:
        assert_one_line(*run(["check", p], capsys), "cannot be read")
    finally:
        p.chmod(0o600)


OPTION_CASES = [
    (["--scene", "{nope"], ("--scene: not valid JSON",)),
    (["--scene", "wall.json"], ("not valid JSON nor an existing file",)),
    (["--scene", '{"type": "Door"}'],
     ("piece type must be one of Barrier, Area, Wall, CarriedObject", "'Door'")),
    (["--scene", '{"type": "Barrier", "hight": 1}'],
     ("Barrier has no field hight", "its fields are x, z, height")),
    (["--scene", '{"type": "Barrier", "height": "high"}'], ("Barrier.height must be a number", '"high"')),
    (["--scene", '{"type": "Wall", "plane": [0, 1]}'], ("Wall.plane must be a list of 4 numbers",)),
    (["--scene", "[]"], ("an empty list",)),
    (["--calibration", "missing.json"], ("no such calibration file",)),
    (["--json", "."], ("--json .: is a directory",)),
    (["--render", "out.bmp"], ("--render out.bmp: unknown file type '.bmp'", ".png")),
    (["--render-motion", "3", "--render", "x.png"], ("--render-motion 3: the file holds motions 0 to 0",)),
]


@pytest.mark.parametrize("extra,fragments", OPTION_CASES, ids=[" ".join(c[0])[:30] for c in OPTION_CASES])
def test_check_bad_options(files, capsys, tmp_path, monkeypatch, extra, fragments):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "bad_cal.json").write_text("{not json")
    rc, err = run(["check", files["good"], *extra], capsys)
    assert_one_line(rc, err, *fragments)


def test_check_bad_calibration_json(files, capsys, tmp_path):
    p = tmp_path / "cal.json"
    p.write_text("[1, 2")
    assert_one_line(*run(["check", files["good"], "--calibration", p], capsys), "not a calibration JSON")


def test_other_commands_user_errors(capsys, tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    (tmp_path / "a_file").write_text("x")
    cases = [
        (["sim", "calibrate", "--data", tmp_path / "nope", "--no-install"], ("no such dataset folder",)),
        (["sim", "calibrate", "--data", tmp_path / "a_file", "--no-install"],
         ("is a file, expected a dataset",)),
        (["sim", "calibrate", "--data", data, "--no-install"], ("not a dataset folder (no train.npz)",
                                                                 "mic-sim data prepare")),
        (["sim", "export-mjcf", "--out", tmp_path], ("is a directory, expected a file name",)),
        (["data", "prepare", "--mocap", tmp_path / "nope", "--out", tmp_path / "o"],
         ("no such mocap folder",)),
        (["tasks", "show", "nope"], ("invalid choice: 'nope'", "hsi1")),
        (["tasks", "freeze", "--data", tmp_path / "nope"], ("not found", "mic-sim data prepare")),
        (["evaluator", "eval", "--data", tmp_path / "nope"], ("not found", "mic-sim data prepare")),
        (["check"], ("the following arguments are required: file", "mic-sim check --help")),
        (["nonsense"], ("invalid choice: 'nonsense'",)),
    ]
    for argv, fragments in cases:
        assert_one_line(*run(argv, capsys), *fragments)
    assert not (tmp_path / "o").exists()  # nothing written before the error


def test_user_error_raised_by_a_command_is_one_line(capsys, monkeypatch):
    """The general mechanism: any command raising UserError (or a missing file's OSError) prints one
    line and exits 2; other exceptions are bugs and propagate."""
    import mic_sim.sim.commands as C

    def boom(args):
        raise UserError("a thing is wrong;\n expected another")

    monkeypatch.setattr(C, "cmd_export", boom)
    assert_one_line(*run(["sim", "export-mjcf"], capsys), "mic-sim sim export-mjcf: error: a thing is wrong; "
                    "expected another")

    def missing(args):
        open("/definitely/not/here.txt")

    monkeypatch.setattr(C, "cmd_export", missing)
    assert_one_line(*run(["sim", "export-mjcf"], capsys),
                    "/definitely/not/here.txt: No such file or directory")

    def bug(args):
        raise KeyError("bug")

    monkeypatch.setattr(C, "cmd_export", bug)
    with pytest.raises(KeyError):
        main(["sim", "export-mjcf"])


def test_the_installed_command_prints_no_traceback(files, tmp_path):
    """End to end, as a user runs it: a truncated file and a bad scene, through the console entry."""
    for argv in (["check", str(files["truncated"])],
                 ["check", str(files["good"]), "--scene", json.dumps({"type": "Wall", "plane": "x"})]):
        entry = "import sys; from mic_sim.cli import main; sys.exit(main())"
        p = subprocess.run([sys.executable, "-c", entry, *argv], capture_output=True, text=True,
                           timeout=300, env={**os.environ, "OMP_NUM_THREADS": "1"})
        assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
        assert len(p.stderr.strip().splitlines()) == 1 and p.stdout == "", (p.stdout, p.stderr)


def test_task_data_too_small_is_one_line(capsys, tmp_path):
    """bench run / tasks freeze on a dataset whose test split cannot hold the open-set tasks: the
    rule (how many walking clips of which length) in one line, exit 2, nothing written."""
    from hml_fixture import build_clips

    from mic_sim.data.humanml3d import write_humanml3d

    hml = write_humanml3d(tmp_path / "HumanML3D", build_clips(n_test_walks=10))
    for argv in (["tasks", "freeze", "--data", hml, "--out", tmp_path / "tasks.json"],
                 ["bench", "run", "--quick", "--tables", "table2", "--data", hml, "--results",
                  tmp_path / "res", "--out", tmp_path / "rep", "--no-progress"]):
        assert_one_line(*run(argv, capsys), "need 32 walking-type test clips", "its test split has 1")
    assert not (tmp_path / "tasks.json").exists() and not (tmp_path / "rep").exists()
