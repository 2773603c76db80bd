"""The 22-joint SMPL / HumanML3D skeleton (joint order, parents, chains, raw offsets, special indices).

Facts from HumanML3D's ``paramUtil.py`` (see docs/ARCHITECTURE.md). Every part of mic-sim uses this
joint order: joints arrays are ``(..., T, 22, 3)`` in metres, y up, +X = the body's left, floor at y = 0.
"""

from __future__ import annotations

import numpy as np

JOINT_NAMES: tuple[str, ...] = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar",
    "right_collar", "head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_wrist", "right_wrist",
)
NUM_JOINTS = 22
JOINT_INDEX = {name: i for i, name in enumerate(JOINT_NAMES)}

# t2m_kinematic_chain: right leg, left leg, spine+head, right arm, left arm.
KINEMATIC_CHAIN: tuple[tuple[int, ...], ...] = (
    (0, 2, 5, 8, 11),
    (0, 1, 4, 7, 10),
    (0, 3, 6, 9, 12, 15),
    (9, 14, 17, 19, 21),
    (9, 13, 16, 18, 20),
)

PARENTS: tuple[int, ...] = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19)

# t2m_raw_offsets: unit bone directions in the rest pose.
RAW_OFFSETS = np.array(
    [
        [0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, -1, 0], [0, 1, 0], [0, -1, 0],
        [0, -1, 0], [0, 1, 0], [0, 0, 1], [0, 0, 1], [0, 1, 0], [1, 0, 0], [-1, 0, 0], [0, 0, 1],
        [0, -1, 0], [0, -1, 0], [0, -1, 0], [0, -1, 0], [0, -1, 0], [0, -1, 0],
    ],
    dtype=np.float64,
)

# Bone lengths (m) of the one skeleton every HumanML3D clip is retargeted to (measured on the
# shipped clip 012314). mic-sim retargets its own data to the same lengths, so that features made by
# HumanML3D tools and by ours mean the same thing. Index = child joint; pelvis has none.
CANONICAL_BONE_LENGTHS = np.array(
    [0.0, 0.10307, 0.10988, 0.13157, 0.39362, 0.39019, 0.14319, 0.43243, 0.42564, 0.05736, 0.14338,
     0.14942, 0.21936, 0.13749, 0.14338, 0.10304, 0.13161, 0.12298, 0.25684, 0.26309, 0.26601, 0.26988],
    dtype=np.float64,
)
CANONICAL_OFFSETS = RAW_OFFSETS * CANONICAL_BONE_LENGTHS[:, None]

# Special indices (HumanML3D motion_representation.ipynb).
FOOT_RIGHT = (8, 11)  # fid_r: right ankle, right foot
FOOT_LEFT = (7, 10)  # fid_l: left ankle, left foot
FEET = (10, 11)  # the toe joints used by the foot-skating metric
FACE_JOINTS = (2, 1, 17, 16)  # r_hip, l_hip, r_shoulder, l_shoulder
LOWER_LEG = (5, 8)  # l_idx1, l_idx2: legs used for the leg-length scale
PELVIS, HEAD, LEFT_WRIST, RIGHT_WRIST = 0, 15, 20, 21
LOWER_BODY = (0, 1, 2, 4, 5, 7, 8, 10, 11)
END_EFFECTORS = (10, 11, 20, 21, 15)

# Left/right mirror: swap these chains and negate x.
MIRROR_LEFT = (1, 4, 7, 10, 13, 16, 18, 20)
MIRROR_RIGHT = (2, 5, 8, 11, 14, 17, 19, 21)
MIRROR_PERMUTATION = np.arange(NUM_JOINTS)
MIRROR_PERMUTATION[list(MIRROR_LEFT)] = MIRROR_RIGHT
MIRROR_PERMUTATION[list(MIRROR_RIGHT)] = MIRROR_LEFT

FPS = 20
MAX_FRAMES = 196


def mirror_joints(joints: np.ndarray) -> np.ndarray:
    """Left-right mirror of joints ``(..., 22, 3)``: negate x and swap the left and right chains."""
    out = joints[..., MIRROR_PERMUTATION, :].copy()
    out[..., 0] *= -1
    return out


def bone_lengths(joints: np.ndarray) -> np.ndarray:
    """Per-frame bone lengths ``(..., 22)`` (index = child joint, 0 for the pelvis)."""
    parents = np.array(PARENTS)
    parents[0] = 0
    return np.linalg.norm(joints - joints[..., parents, :], axis=-1)
