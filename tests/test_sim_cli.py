"""`mic-sim check FILE`: joints, batched joints, 263-d features and MDM results.npy; JSON output."""

import argparse
import json

import numpy as np

from mic_sim.sim.commands import load_motions, parse_scene, register
from mic_sim.sim.scenes import Scene, Wall
from mic_sim.sim.synthetic import squat


def main(argv):
    """The sim part's sub-commands alone (mic_sim.cli imports every part, which is slow)."""
    parser = argparse.ArgumentParser(prog="mic-sim")
    register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    return int(args.func(args) or 0)


def test_load_formats(tmp_path):
    x = squat(30, depth=0.3)
    np.save(tmp_path / "one.npy", x)
    np.save(tmp_path / "many.npy", np.stack([x, x]))
    motion = np.stack([x, x]).transpose(0, 2, 3, 1)
    mdm = {"motion": motion, "text": ["a", "b"], "lengths": np.array([30, 20])}
    np.save(tmp_path / "results.npy", mdm, allow_pickle=True)
    j, lens, texts = load_motions(tmp_path / "one.npy")
    assert j.shape == (1, 30, 22, 3) and lens is None
    assert load_motions(tmp_path / "many.npy")[0].shape == (2, 30, 22, 3)
    j, lens, texts = load_motions(tmp_path / "results.npy")
    np.testing.assert_allclose(j[0], x)
    assert list(lens) == [30, 20] and texts == ["a", "b"]


def test_features_file_is_decoded(tmp_path):
    from mic_sim.motion.features import encode

    x = squat(31, depth=0.3)
    np.save(tmp_path / "feat.npy", encode(x).astype(np.float32))
    j, _, _ = load_motions(tmp_path / "feat.npy")
    assert j.shape == (1, 30, 22, 3)


def test_parse_scene():
    assert parse_scene(None) is None
    assert parse_scene('{"type": "Wall", "plane": [0, 0, 1, -1]}') == Wall(plane=(0.0, 0.0, 1.0, -1.0))
    s = parse_scene('[{"type": "Wall"}, {"type": "Area", "hx": 1, "hz": 1}]')
    assert isinstance(s, Scene) and len(s.pieces) == 2


def test_registers_check_and_sim_commands():
    p = argparse.ArgumentParser()
    register(p.add_subparsers(dest="command"))
    assert p.parse_args(["check", "x.npy"]).func.__name__ == "cmd_check"
    assert p.parse_args(["sim", "check", "x.npy", "--json", "o"]).func.__name__ == "cmd_check"
    assert p.parse_args(["sim", "calibrate", "--data", "d"]).func.__name__ == "cmd_calibrate"
    assert p.parse_args(["sim", "export-mjcf"]).func.__name__ == "cmd_export"


def test_check_command_writes_json(tmp_path, capsys):
    x = np.stack([squat(30, depth=0.3), squat(30, depth=0.3) + np.array([0, 0.3, 0], dtype=np.float32)])
    np.save(tmp_path / "m.npy", x)
    out = tmp_path / "out.json"
    assert main(["check", str(tmp_path / "m.npy"), "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "floating" in printed and "passed 1/2" in printed
    data = json.loads(out.read_text())
    assert [r["reason"] for r in data["results"]] == ["ok", "floating"]
    assert len(data["results"][0]["diagnostics"]["tracking_error"]) == 30
