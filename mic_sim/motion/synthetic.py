"""Synthetic but human-like test motions built by FK on a skeleton (no data needed).

Smooth random joint rotations (sums of low-frequency sinusoids) on the HumanML3D rest pose plus a
walking root trajectory that turns at a constant rate. Used by tests of every part.
"""

from __future__ import annotations

import numpy as np

from . import quaternion as Q
from .retarget import forward_kinematics
from .skeleton import CANONICAL_OFFSETS, FPS, NUM_JOINTS


def synthetic_motion(num_frames: int, rng: np.random.Generator, *, offsets=CANONICAL_OFFSETS,
                     speed: float = 1.0, turn_rate: float = 0.4, amplitude: float = 0.35,
                     heading0: float = 0.0, fps: float = FPS) -> np.ndarray:
    """Joints ``(num_frames, 22, 3)`` float64: smooth random pose, root moving ``speed`` m/s forward
    while yawing ``turn_rate`` rad/s, starting at heading ``heading0`` (0 = facing +Z)."""
    if num_frames < 2:
        raise ValueError("synthetic_motion: need at least 2 frames")
    t = np.arange(num_frames)[:, None, None] / fps
    freq = rng.uniform(0.2, 1.5, size=(1, NUM_JOINTS, 3))
    phase = rng.uniform(0, 2 * np.pi, size=(1, NUM_JOINTS, 3))
    amp = amplitude * rng.uniform(0.3, 1.0, size=(1, NUM_JOINTS, 3))
    aa = amp * np.sin(2 * np.pi * freq * t + phase)
    quats = Q.qfrom_axis_angle(aa)
    yaw = heading0 + turn_rate * t[:, 0, 0]
    quats[:, 0] = Q.qmul(Q.qyaw(yaw), quats[:, 0])
    fwd = np.stack([np.sin(yaw), np.zeros_like(yaw), np.cos(yaw)], -1)
    root = np.concatenate([np.zeros((1, 3)), np.cumsum(fwd[1:] * speed / fps, axis=0)], axis=0)
    root[:, 1] = 0.9 + 0.02 * np.sin(2 * np.pi * 1.8 * t[:, 0, 0])
    joints = forward_kinematics(quats, root, offsets)
    joints[..., 1] -= joints[..., 1].min()  # lowest point of the clip on the floor
    return joints
