"""benchmarks/foot_jitter.py: a dragged foot reads as glide, a shaking one as jitter, a still one as none."""

from __future__ import annotations

import numpy as np
from _scripts import benchmark_script


def _motion(feet_xz: np.ndarray, root_speed: float) -> np.ndarray:
    """(T, 22, 3): every joint 1 m up, the root moving along z, both feet on the floor at feet_xz."""
    t = len(feet_xz)
    j = np.zeros((t, 22, 3))
    j[..., 1] = 1.0
    j[:, 0, 2] = root_speed / 20 * np.arange(t)
    for foot in (7, 8, 10, 11):
        j[:, foot, [0, 2]] = feet_xz
        j[:, foot, 1] = 0.02
    return j


def test_glide_jitter_and_still_feet_are_told_apart():
    from mic_sim.motion.skeleton import FEET

    assert set(FEET) <= {7, 8, 10, 11}
    mod = benchmark_script("foot_jitter")
    t = 40
    glide = np.stack([np.zeros(t), 0.05 * np.arange(t)], -1)  # 1 m/s straight drag
    jitter = np.stack([np.zeros(t), 0.04 * (np.arange(t) % 2)], -1)  # 4 cm back and forth each frame
    still = np.zeros((t, 2))
    joints = np.stack([_motion(glide, 1.0), _motion(jitter, 0.0), _motion(still, 0.0)])
    lengths = np.array([t, t, t])
    g = mod._foot_measures(joints[:1], lengths[:1])
    assert g["skating_ratio"] > 0.9 and g["straightness_median"] > 0.99 and g["jitter_share"] == 0.0
    s = mod._foot_measures(joints[1:2], lengths[1:2])
    assert s["skating_ratio"] > 0.9 and s["straightness_median"] < 0.3 and s["jitter_share"] == 1.0
    assert s["stance_hf_cm"] > 7.0 and g["stance_hf_cm"] < 1e-6
    z = mod._foot_measures(joints[2:], lengths[2:])
    assert z["skating_ratio"] == 0.0 and z["skating_transitions"] == 0 and z["jitter_share"] is None
    split = mod.measure(joints, lengths)
    assert split["moving"]["samples"] == 1 and split["standing"]["samples"] == 2
