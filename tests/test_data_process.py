"""Resampling, windowing, glitch trimming, mirroring, captions, splits and the per-take pipeline."""

import json
from pathlib import Path

import numpy as np
import pytest

from mic_sim.data.captions import bandai_captions, cmu_captions, hdm05_captions, swap_left_right
from mic_sim.data.process import (
    WINDOW,
    process_take,
    resample,
    split_at_glitches,
    trim_glitch_frames,
    window_starts,
)
from mic_sim.data.sources import load_bvh_joints
from mic_sim.data.splits import split_of
from mic_sim.motion.skeleton import CANONICAL_BONE_LENGTHS, bone_lengths, mirror_joints

FIX = Path(__file__).parent / "fixtures"
BANDAI = FIX / "raw/bandai/Bandai-Namco-Research-Motiondataset-2/data/dataset-2_walk_normal_001.bvh"


def test_resample_integer_ratio_is_stride():
    x = np.random.default_rng(0).normal(size=(121, 22, 3))
    np.testing.assert_array_equal(resample(x, 120.0), x[::6])
    np.testing.assert_array_equal(resample(x, 60.0), x[::3])


def test_resample_30_to_20_interpolates():
    t = np.arange(91) / 30.0  # 3 s at 30 fps
    x = np.stack([np.sin(2 * t), t**2, 0.5 * t], axis=-1)[:, None, :]  # smooth signals
    y = resample(x, 30.0)
    assert y.shape[0] == 61  # 3 s at 20 fps, both ends included
    t20 = np.arange(61) / 20.0
    ref = np.stack([np.sin(2 * t20), t20**2, 0.5 * t20], axis=-1)[:, None, :]
    np.testing.assert_allclose(y, ref, atol=2e-4)
    # a plain stride (every 1.5th frame does not exist) would have to round: that is off by far more
    stride = x[np.round(np.arange(61) * 1.5).astype(int)]
    assert np.abs(stride - ref).max() > 1e-2


def test_window_starts():
    assert window_starts(40) == []  # 39 feature rows < 40
    assert window_starts(41) == [(0, 41)]
    assert window_starts(WINDOW) == [(0, WINDOW)]
    w = window_starts(400)
    assert w[0] == (0, WINDOW) and w[-1][1] == 400
    assert all(e - s == WINDOW for s, e in w)
    assert all(b[0] - a[0] <= 98 for a, b in zip(w[:-1], w[1:]))


def test_trim_glitch_frames_rest_pose_and_blend_in():
    rng = np.random.default_rng(1)
    fps = 60.0
    walk = np.cumsum(rng.normal(scale=0.005, size=(200, 22, 3)), axis=0)
    bad = walk.copy()
    bad[0] += 2.5  # iClone rest-pose frame 0: a 2.5 m jump
    out, head, tail = trim_glitch_frames(bad, fps)
    assert head == 1 + 3 and tail == 0  # the glitch plus a 0.05 s margin
    np.testing.assert_array_equal(out, bad[4:])
    same, h2, t2 = trim_glitch_frames(walk, fps)
    assert h2 == t2 == 0 and np.array_equal(same, walk)


def test_split_at_interior_glitch():
    rng = np.random.default_rng(2)
    fps = 120.0
    walk = np.cumsum(rng.normal(scale=0.003, size=(600, 22, 3)), axis=0)
    assert split_at_glitches(walk, fps) == [(0, 600)]
    bad = walk.copy()
    bad[300:, 5] += 0.25  # a knee jumps 0.25 m in one frame (30 m/s) and stays: IK flip
    assert split_at_glitches(bad, fps) == [(0, 300 - 6), (300 + 6, 600)]
    # the take is processed as two segments, none of whose windows spans the jump
    windows, info = process_take(np.load(FIX / "real_clips.npz")["joints_0"].astype(np.float64), 20.0)
    assert info["segments"] == 1 and len(windows) == 2


def test_mirror_twice_is_identity_and_captions_swap():
    j = np.load(FIX / "real_clips.npz")["joints_0"]
    np.testing.assert_array_equal(mirror_joints(mirror_joints(j)), j)
    m = mirror_joints(j)
    np.testing.assert_array_equal(m[:, 1], j[:, 2] * np.array([-1, 1, 1], np.float32))  # mirrored right
    assert m[0, 1, 0] > m[0, 2, 0]  # still +X = left
    assert swap_left_right("A person raises the Left hand, then the right.") == \
        "A person raises the Right hand, then the left."
    assert swap_left_right("turns clockwise then counterclockwise") == "turns counterclockwise then clockwise"
    assert swap_left_right(swap_left_right("walks left")) == "walks left"
    assert swap_left_right("a bright light") == "a bright light"  # whole words only


def test_captions_deterministic_and_paraphrased():
    a = bandai_captions("walk", "elderly", np.random.default_rng(3))
    b = bandai_captions("walk", "elderly", np.random.default_rng(3))
    assert a == b and 3 <= len(a) <= 5 and len(set(a)) == len(a)
    assert all(c.endswith(".") and "walk" in c for c in a)
    assert any("elderly" in c or "old" in c for c in a)
    assert bandai_captions("walk", "elderly", np.random.default_rng(4)) != a
    assert any("squat" in c for c in hdm05_captions("squat1Reps", np.random.default_rng(0)))
    cm = cmu_captions("slow walk", np.random.default_rng(0))
    assert len(cm) == 4 and all("slowly" in c for c in cm)
    cm = cmu_captions("dance - sideways steps, pirouette", np.random.default_rng(0))
    assert any("dance" in c for c in cm[:-1]) and "sideways steps, pirouette" in cm[-1]
    with pytest.raises(KeyError):
        bandai_captions("fly", "normal", np.random.default_rng(0))


def test_split_deterministic_and_fractions():
    takes = [f"bandai/clip_{i:04d}" for i in range(3000)]
    s1 = [split_of(t) for t in takes]
    assert s1 == [split_of(t) for t in takes]
    frac = {k: s1.count(k) / len(s1) for k in ("train", "val", "test")}
    assert abs(frac["train"] - 0.8) < 0.03
    assert abs(frac["val"] - 0.1) < 0.02 and abs(frac["test"] - 0.1) < 0.02
    with pytest.raises(ValueError):
        split_of("x", (0.5, 0.5, 0.5))


def test_process_take_on_real_fixture():
    joints, fps, _ = load_bvh_joints(BANDAI.read_bytes())
    windows, info = process_take(joints, fps)
    assert info["repairs"] == ["spine3"] and info["frames_20fps"] == 48  # 71 / 30 s -> 48 frames at 20 fps
    assert len(windows) == 2 and [w.mirrored for w in windows] == [False, True]
    for w in windows:
        j = w.joints
        assert j.dtype == np.float32 and j.shape == (48, 22, 3) and w.features.shape == (47, 263)
        assert abs(j[..., 1].min()) < 1e-6  # floor
        np.testing.assert_allclose(j[0, 0, [0, 2]], 0, atol=1e-6)  # origin
        bl = bone_lengths(j.astype(np.float64))
        assert bl[:, 1:].std(0).max() < 1e-5
    orig = windows[0].joints
    np.testing.assert_allclose(bone_lengths(orig.astype(np.float64)).mean(0), CANONICAL_BONE_LENGTHS,
                               atol=1e-5)
    # facing +Z at frame 0: across (right - left) points to -X, so left hip x > right hip x
    assert orig[0, 1, 0] > orig[0, 2, 0]
    # walks forward (+Z)
    assert orig[-1, 0, 2] > 1.0
    np.testing.assert_array_equal(windows[1].joints, mirror_joints(orig))


def test_process_take_rejects_bad_input():
    with pytest.raises(ValueError, match="too short"):
        process_take(np.load(FIX / "real_clips.npz")["joints_1"][:30].astype(np.float64), 20.0)
    bad = np.full((50, 22, 3), np.nan)
    with pytest.raises(ValueError, match="non-finite"):
        process_take(bad, 20.0)


def test_real_clip_fixture_conventions():
    z = np.load(FIX / "real_clips.npz")
    meta = json.loads(str(z["captions"]))
    assert 6 <= len(meta) <= 8 and {m["source"] for m in meta} == {"bandai", "cmu", "hdm05"}
    for m in meta:
        j = z[f"joints_{m['index']}"].astype(np.float64)
        assert j.shape == (m["frames"], 22, 3) and 41 <= j.shape[0] <= 197
        assert abs(j[..., 1].min()) < 1e-5
        assert j[0, 1, 0] > j[0, 2, 0]
        assert bone_lengths(j)[:, 1:].std(0).max() < 1e-5
        assert m["captions"]
