"""Synthetic, physically consistent motions of our humanoid (tests and benchmarks without data).

``squat(T)``: feet planted flat, knees bending to ``depth`` and back, torso leaning to keep the centre
of mass over the feet, arms swinging gently; made with the humanoid's own FK, so retargeting it is
exact. ``walk_through(T, speed)``: the same pose sliding along +z (a motion that crosses the scene in
front of it, for collision tests; it also skates, which those tests do not look at).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from mic_sim.sim.frames import to_motion
from mic_sim.sim.humanoid import HINGE_BODIES, default_offsets
from mic_sim.sim.retarget import fk

_B = {j: b for b, j in enumerate(HINGE_BODIES)}


def squat(T: int = 120, depth: float = 1.2, period: float = 4.0, fps: float = 20.0, yaw: float = 0.0,
          phase: float = 0.0) -> np.ndarray:
    """Joints ``(T,22,3)`` in motion coordinates of a slow squat (knee flexion up to ``depth`` rad)."""
    t = np.arange(T) / fps
    beta = depth * 0.5 * (1 - np.cos(2 * np.pi * t / period + phase))  # knee flexion
    ang = np.zeros((T, len(HINGE_BODIES), 3))
    # AXIS_ORDER "xzy": index 2 is the y (flexion) hinge; feet "yxz": index 0 is y.
    for hip, knee, ankle in ((1, 4, 7), (2, 5, 8)):
        ang[:, _B[hip], 2] = -0.6 * beta
        ang[:, _B[knee], 2] = beta
        ang[:, _B[ankle], 0] = -0.4 * beta
    ang[:, _B[3], 2] = -0.25 * beta
    ang[:, _B[6], 2] = -0.15 * beta
    for sh in (16, 17):
        ang[:, _B[sh], 2] = -0.5 * beta - 0.2 * np.sin(2 * np.pi * t / period)
    ang[:, _B[18], 2] = ang[:, _B[19], 2] = -0.4
    off = default_offsets()
    rot = np.broadcast_to(Rotation.from_euler("z", yaw).as_matrix(), (T, 3, 3)).copy()
    p, _ = fk(np.zeros((T, 3)), rot, ang, off)
    # Shift every frame so that the feet stay where they start, flat on the floor.
    feet = p[:, [7, 8]].mean(axis=1)
    shift = feet[0] - feet
    shift[:, 2] = -p[:, [10, 11], 2].min(axis=1)
    p = p + shift[:, None, :]
    return to_motion(p).astype(np.float32)


def walk_through(T: int = 80, speed: float = 1.0, fps: float = 20.0, start_z: float = 0.0) -> np.ndarray:
    """A standing pose gliding along +z at ``speed`` m/s from ``start_z`` (motion coordinates)."""
    base = squat(T, depth=0.1, fps=fps)
    base[..., 2] += start_z + speed * (np.arange(T) / fps)[:, None]
    return base
