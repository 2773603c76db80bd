"""Gait measures (mic_sim.metrics.gait) on synthetic walkers whose answers are known by construction."""

import numpy as np
import pytest

from mic_sim.metrics.gait import (
    bone_deviation,
    gait_summary,
    planted_share,
    root_stance_ratio,
    root_travel,
    stance_slide,
    toe_lift,
)
from mic_sim.motion.skeleton import CANONICAL_OFFSETS, PARENTS

FPS = 20


def _rest_pose() -> np.ndarray:
    p = np.zeros((22, 3))
    for j in range(1, 22):
        p[j] = p[PARENTS[j]] + CANONICAL_OFFSETS[j]
    return p


def _walker(frames=120, speed=1.2, step=10, glide=False, lift=0.1):
    """Pelvis at constant ground speed along +z. Each toe alternates ``step`` frames of stance (fixed
    in the world where it landed, under the pelvis) and of swing (forward to its next landing point,
    two body-steps ahead, i.e. at twice the body speed, with a sine lift). With ``glide`` both toes
    instead stay on the floor and move with the pelvis."""
    z_root = speed * np.arange(frames) / FPS
    j = np.tile(_rest_pose(), (frames, 1, 1))
    j[:, :, 2] += z_root[:, None]
    j[:, :, 1] += 0.9
    d = speed * step / FPS  # body travel per phase
    for k, (toe, x) in enumerate(((10, 0.1), (11, -0.1))):
        for f in range(frames):
            p = f // step
            if glide:
                z, y = z_root[f], 0.02
            elif (p + k) % 2 == 0:  # stance: landed at the start of this phase
                z, y = d * p, 0.02
            else:  # swing from the landing of phase p-1 to that of phase p+1
                s = (f - p * step + 1) / step
                z, y = d * (p - 1) + 2 * d * s, 0.02 + lift * np.sin(np.pi * s)
            j[f, toe] = (x, y, z)
    return j


def test_planted_walker_is_planted_and_does_not_slide():
    j = _walker()
    ps = planted_share(j)[0]
    assert ps > 0.9
    assert stance_slide(j)[0] < 0.02


def test_gliding_feet_are_not_planted_and_slide():
    j = _walker(glide=True)
    assert planted_share(j)[0] < 0.05
    assert stance_slide(j)[0] > 0.9  # feet on the floor moving with the body: all stance slide


def test_overtaking_swing_is_not_stance_slide():
    """A toe skimming the floor at 3x the body speed skates by ProgMoGen's rule but overtakes."""
    frames = 60
    j = np.tile(_rest_pose(), (frames, 1, 1)) + np.array([0, 0.9, 0])
    j[:, :, 2] += 1.0 * np.arange(frames)[:, None] / FPS
    j[:, 10, 1] = 0.01
    j[:, 10, 2] = 3.0 * np.arange(frames) / FPS
    j[:, 11, 1] = 0.5  # the other foot in the air
    from mic_sim.metrics.quality import skating_ratio

    assert skating_ratio(j)[0] > 0.9
    assert stance_slide(j)[0] == 0.0


def test_bone_deviation_zero_for_rigid_and_measures_stretch():
    rigid = np.tile(_rest_pose(), (50, 1, 1)) + np.linspace(0, 1, 50)[:, None, None]
    assert bone_deviation(rigid)[0] == pytest.approx(0.0, abs=1e-12)
    stretched = rigid.copy()
    stretched[::2, 20] = stretched[::2, 18] + 1.3 * (rigid[::2, 20] - rigid[::2, 18])  # forearm +30 %
    # median forearm length is 1.15x rest; half the frames deviate by 0.15/1.15, the other half the same
    dev = bone_deviation(stretched, q=100)[0]
    assert dev == pytest.approx(0.15 / 1.15, rel=1e-6)


def test_root_stance_ratio_is_one_on_planted_feet():
    j = _walker(frames=80)
    r = root_stance_ratio(j)[0]
    assert r == pytest.approx(1.0, abs=0.15)


def test_lengths_mask_the_padding():
    j = _walker(frames=100)
    padded = np.concatenate([j, np.repeat(j[-1:], 40, 0) + np.array([0, 0, 5.0])])  # jump in padding
    lens = np.array([100])
    for fn in (planted_share, stance_slide, bone_deviation, toe_lift, root_travel):
        assert fn(padded[None], lens)[0] == pytest.approx(fn(j[None], lens)[0])


def test_summary_has_every_measure_and_travel_is_path_length():
    j = _walker(frames=41, speed=1.0)
    s = gait_summary(j)
    assert set(s) >= {"planted_share", "stance_slide", "skating_ratio", "bone_dev_p95", "root_stance_ratio",
                      "toe_lift_p95", "root_speed"}
    assert root_travel(j)[0] == pytest.approx(40 / FPS * 1.0)
    assert s["root_speed"] == pytest.approx(1.0)
