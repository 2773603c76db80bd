"""The one place where motion coordinates (y up) meet MuJoCo coordinates (z up).

Motion: +X = the body's left, +Y = up, +Z = forward (HumanML3D faces +Z at frame 0).
MuJoCo: +x = forward, +y = left, +z = up. The map is the cyclic permutation
``mj = (motion_z, motion_x, motion_y)``, a proper rotation (det = +1), so it maps rotations and
cross products consistently and the body's left stays at +y, the usual MuJoCo convention.
"""

from __future__ import annotations

import numpy as np

# Rotation matrix with mj = MOTION_TO_MJ @ motion.
MOTION_TO_MJ = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
MJ_TO_MOTION = MOTION_TO_MJ.T


def to_mujoco(points: np.ndarray) -> np.ndarray:
    """Points or vectors ``(..., 3)`` from motion coordinates (y up) to MuJoCo coordinates (z up)."""
    p = np.asarray(points)
    return np.stack([p[..., 2], p[..., 0], p[..., 1]], axis=-1)


def to_motion(points: np.ndarray) -> np.ndarray:
    """Points or vectors ``(..., 3)`` from MuJoCo coordinates (z up) to motion coordinates (y up)."""
    p = np.asarray(points)
    return np.stack([p[..., 1], p[..., 2], p[..., 0]], axis=-1)
