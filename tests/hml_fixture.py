"""A tiny HumanML3D folder written by our own code (mic_sim.data.humanml3d.write_humanml3d) from our clips.

Clips: the eight real clips of ``fixtures/real_clips.npz`` (windows of them) and synthetic walks
(``mic_sim.motion.synthetic``), with mirrored ``M`` copies, captions in HumanML3D's
``caption#tokens#start#end`` form (some timed: sub-clips) and Mean.npy / Std.npy. The test split holds
40 walking clips of >= 60 frames, so ``freeze_task_data`` (HSI-1 and the open set, which needs 32) runs
on it. Nothing here is HumanML3D data.

``python tests/hml_fixture.py OUT_DIR`` writes it (e.g. for ``mic-sim tasks freeze --data OUT_DIR``).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from mic_sim.data.humanml3d import write_humanml3d
from mic_sim.motion.features import encode
from mic_sim.motion.skeleton import mirror_joints
from mic_sim.motion.synthetic import synthetic_motion

FIXTURE = Path(__file__).parent / "fixtures" / "real_clips.npz"
WALK_CAPTIONS = ("a person walks forward.", "someone walks forward slowly.", "a man walks in a curve.",
                 "a person is walking ahead.")


def _real_clips():
    with np.load(FIXTURE) as z:
        meta = json.loads(str(z["captions"]))
        return [(z[f"joints_{m['index']}"].astype(np.float64), list(m["captions"])) for m in meta]


def build_clips(n_test_walks: int = 40, n_val: int = 33, seed: int = 0) -> dict[str, list[dict]]:
    """split -> clips for ``write_humanml3d``; names are HumanML3D-style six digits (``M`` = mirror)."""
    rng = np.random.default_rng(seed)
    splits: dict[str, list[dict]] = {"train": [], "val": [], "test": []}
    counter = [0]

    def add(split, joints, texts, mirror=True):
        name = f"{counter[0]:06d}"
        counter[0] += 1
        splits[split].append({"name": name, "features": encode(joints), "texts": texts})
        if mirror:
            mt = [t.replace("left", "_L_").replace("right", "left").replace("_L_", "right")
                  if isinstance(t, str) else t for t in texts]
            splits[split].append({"name": "M" + name, "features": encode(mirror_joints(joints)), "texts": mt})

    real = _real_clips()
    # train: every real clip (long ones also as a window), the walk with a timed sub-clip caption
    for k, (j, caps) in enumerate(real):
        texts = list(caps[:2])
        if k == 0:  # 182 frames: a whole-clip caption and one on the sub-clip 1.0 s .. 4.0 s
            texts.append(("a person takes a few steps.", 1.0, 4.0))
        add("train", j, texts, mirror=k < 4)
    for k in range(6):
        j = synthetic_motion(int(rng.integers(70, 120)), rng, speed=float(rng.uniform(0.8, 1.4)))
        add("train", j, [WALK_CAPTIONS[k % len(WALK_CAPTIONS)]], mirror=False)
    for k in range(n_val):  # >= 32: the evaluator's validation R-precision needs one batch of 32
        j = synthetic_motion(int(rng.integers(45, 80)), rng, speed=float(rng.uniform(0.5, 1.5)))
        add("val", j, [WALK_CAPTIONS[k % len(WALK_CAPTIONS)]], mirror=False)
    # test: windows of the real walk and synthetic walks, each >= 60 frames; a few non-walks
    walk = real[0][0]
    for k in range(n_test_walks):
        if k % 4 == 0:
            n = int(rng.integers(61, 100))
            a = int(rng.integers(0, len(walk) - n))
            j = walk[a:a + n + 1]
        else:
            j = synthetic_motion(int(rng.integers(62, 110)), rng, speed=float(rng.uniform(0.7, 1.5)),
                                 turn_rate=float(rng.uniform(-0.5, 0.5)))
        add("test", j, [WALK_CAPTIONS[k % len(WALK_CAPTIONS)]], mirror=False)
    for k in (2, 3, 5):  # wave, raise both hands, grab high: not walking
        add("test", real[k][0], list(real[k][1][:1]), mirror=False)
    # a clip too short for MDM's filter (< 40 frames) and one whose only caption is timed
    add("test", walk[:30], ["a person walks forward."], mirror=False)
    add("test", walk[:120], [("a person walks forward.", 0.5, 4.5)], mirror=False)
    return splits


def write_fixture(out_dir) -> Path:
    """Write the fixture folder and return it."""
    return write_humanml3d(out_dir, build_clips())


def shared_fixture(tmp_path_factory) -> Path:
    """One fixture folder per pytest session (the test modules only read it)."""
    path = tmp_path_factory.getbasetemp() / "HumanML3D-shared" / "HumanML3D"
    if not (path / "all.txt").is_file():  # all.txt is among the last files written
        write_fixture(path)
    return path


if __name__ == "__main__":
    if len(sys.argv) != 2:
        raise SystemExit("usage: python tests/hml_fixture.py OUT_DIR")
    print(write_fixture(sys.argv[1]))
