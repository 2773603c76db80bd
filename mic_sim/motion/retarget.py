"""HumanML3D inverse / forward kinematics on the 22-joint skeleton and skeleton retargeting.

Restated from the HumanML3D ``Skeleton.inverse_kinematics_np`` / ``forward_kinematics_np`` and
``uniform_skeleton`` (spec MDM-HUMANML3D-REFERENCE §1.4). The local rotation stored at joint k
rotates the bone that ENDS at k (not the SMPL convention); ``quat[..., 0]`` is the root heading.
All functions are batched over leading dims and over frames; the only Python loops run over the
five kinematic chains.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d

from . import quaternion as Q
from .skeleton import (
    CANONICAL_OFFSETS,
    FACE_JOINTS,
    KINEMATIC_CHAIN,
    LOWER_LEG,
    NUM_JOINTS,
    PARENTS,
    RAW_OFFSETS,
)

# Bones shorter than this (m) have no direction; IK refuses them instead of dividing by zero.
MIN_BONE_LENGTH = 1e-8
FORWARD_SMOOTH_SIGMA = 20.0


def _check_joints(joints, name: str = "joints") -> np.ndarray:
    j = np.asarray(joints, dtype=np.float64)
    if j.ndim < 3 or j.shape[-2:] != (NUM_JOINTS, 3):
        raise ValueError(f"{name}: expected (..., T, {NUM_JOINTS}, 3), got {j.shape}")
    if not np.all(np.isfinite(j)):
        raise ValueError(f"{name}: contains NaN or inf")
    return j


def root_forward(joints, face_joints=FACE_JOINTS, smooth_forward: bool = True,
                 hip_order_quirk: bool = True, sigma: float = FORWARD_SMOOTH_SIGMA) -> np.ndarray:
    """Unit horizontal facing direction per frame ``(..., T, 3)`` as computed inside HumanML3D IK.

    ``face_joints`` = (r_hip, l_hip, r_shoulder, l_shoulder). With ``hip_order_quirk`` (HumanML3D's
    default) the first two are unpacked swapped, so across = (P[l_hip] - P[r_hip]) + (P[r_sdr] - P[l_sdr]).
    The forward direction cross(+Y, across) is Gaussian-smoothed over time (sigma 20 frames, 'nearest').
    """
    j = _check_joints(joints)
    r_hip, l_hip, sdr_r, sdr_l = face_joints
    if hip_order_quirk:
        r_hip, l_hip = l_hip, r_hip
    across = (j[..., r_hip, :] - j[..., l_hip, :]) + (j[..., sdr_r, :] - j[..., sdr_l, :])
    n = Q.norm(across, keepdims=True)
    if np.any(n < MIN_BONE_LENGTH):
        raise ValueError("root_forward: the hip/shoulder 'across' vector has zero length in some frame")
    forward = Q.cross(np.array([0.0, 1.0, 0.0]), across / n)
    if smooth_forward:
        forward = gaussian_filter1d(forward, sigma, axis=-2, mode="nearest")
    n = Q.norm(forward, keepdims=True)
    if np.any(n < 1e-9):
        raise ValueError("root_forward: the facing direction is undefined (body axis vertical or "
                         "smoothed heading cancels out) in some frame")
    return forward / n


def inverse_kinematics(joints, face_joints=FACE_JOINTS, smooth_forward: bool = True, *,
                       hip_order_quirk: bool = True, root_identity_frame0: bool = True,
                       raw_offsets=RAW_OFFSETS) -> np.ndarray:
    """HumanML3D IK: global joints ``(..., T, 22, 3)`` -> local quaternions ``(..., T, 22, 4)``.

    quat[..., 0] = qbetween(forward, +Z) (the heading that turns the body to face +Z). For each chain,
    R starts at the root quaternion and for each bone a -> b: quat[b] = R^-1 qbetween(raw[b], P[b]-P[a]),
    R <- R quat[b]. Quirks kept by default because the HumanML3D data was made with them:
    ``hip_order_quirk`` (see ``root_forward``) and ``root_identity_frame0`` (quat[..., 0, 0] = identity).
    Raises ValueError on zero-length bones.
    """
    j = _check_joints(joints)
    forward = root_forward(j, face_joints, smooth_forward, hip_order_quirk)
    root_quat = Q.qbetween(forward, np.array([0.0, 0.0, 1.0]))
    if root_identity_frame0:
        root_quat[..., 0, :] = Q.identity_quat()
    quats = np.zeros(j.shape[:-1] + (4,))
    quats[..., 0, :] = root_quat
    raw = np.asarray(raw_offsets, dtype=np.float64)
    for chain in KINEMATIC_CHAIN:
        R = root_quat
        for a, b in zip(chain[:-1], chain[1:]):
            v = j[..., b, :] - j[..., a, :]
            length = Q.norm(v, keepdims=True)
            if np.any(length < MIN_BONE_LENGTH):
                frames = np.nonzero((length[..., 0] < MIN_BONE_LENGTH).reshape(-1, j.shape[-3]).any(0))[0]
                raise ValueError(f"inverse_kinematics: zero-length bone {a}->{b} at frames "
                                 f"{frames[:10].tolist()} (repair the input first)")
            r_loc = Q.qmul(Q.qinv(R), Q.qbetween(np.broadcast_to(raw[b], v.shape), v / length))
            quats[..., b, :] = r_loc
            R = Q.qmul(R, r_loc)
    return quats


def forward_kinematics(quats, root_pos, offsets=CANONICAL_OFFSETS, do_root_rotation: bool = True):
    """HumanML3D FK: local quats ``(..., T, 22, 4)`` + root ``(..., T, 3)`` -> joints ``(..., T, 22, 3)``.

    For each chain R starts at quat[0] (or identity) and joint[b] = (R <- R quat[b]) offset[b] + joint[a].
    ``offsets`` is ``(22, 3)`` or broadcastable ``(..., 22, 3)``. numpy or torch (no in-place ops,
    differentiable).
    """
    if quats.shape[-1] != 4 or quats.shape[-2] != NUM_JOINTS:
        raise ValueError(f"forward_kinematics: quats must be (..., {NUM_JOINTS}, 4), "
                         f"got {tuple(quats.shape)}")
    if tuple(root_pos.shape) != tuple(quats.shape[:-2]) + (3,):
        raise ValueError(f"forward_kinematics: root_pos {tuple(root_pos.shape)} does not match quats "
                         f"{tuple(quats.shape)}")
    quats, offsets = Q._as_pair(quats, offsets)
    out: list = [None] * NUM_JOINTS
    out[0] = root_pos
    root_r = quats[..., 0, :] if do_root_rotation else Q.identity_quat(like=quats) + 0.0 * quats[..., 0, :]
    for chain in KINEMATIC_CHAIN:
        R = root_r
        for a, b in zip(chain[:-1], chain[1:]):
            R = Q.qmul(R, quats[..., b, :])
            out[b] = Q.qrot(R, offsets[..., b, :]) + out[a]
    return Q._stack(out, axis=-2)


def offsets_from_joints(joints) -> np.ndarray:
    """Offsets ``raw[j] * |P[j] - P[parent j]|`` measured on frame 0: ``(..., 22, 3)``."""
    j = _check_joints(joints)
    parents = np.array(PARENTS)
    parents[0] = 0
    lengths = Q.norm(j[..., 0, :, :] - j[..., 0, parents, :])
    return RAW_OFFSETS * lengths[..., None]


def leg_length(offsets) -> np.ndarray:
    """HumanML3D leg length: max |component| of the offsets of joints 5 and 8, summed."""
    off = np.asarray(offsets, dtype=np.float64)
    return np.abs(off[..., LOWER_LEG[0], :]).max(-1) + np.abs(off[..., LOWER_LEG[1], :]).max(-1)


def uniform_skeleton(joints, target_offsets=None, *, offsets=None) -> np.ndarray:
    """Retarget ``joints (..., T, 22, 3)`` onto the target skeleton (HumanML3D ``uniform_skeleton``).

    IK on the source, FK with ``target_offsets`` (default ``CANONICAL_OFFSETS``; ``offsets`` is an alias,
    the name in docs/ARCHITECTURE.md). The root trajectory is scaled by the ratio of leg lengths
    (target / source, source measured on frame 0). Returns the input dtype (float32 stays float32).
    """
    if target_offsets is not None and offsets is not None:
        raise ValueError("uniform_skeleton: pass target_offsets or offsets, not both")
    tgt = np.asarray(CANONICAL_OFFSETS if target_offsets is None and offsets is None
                     else (target_offsets if target_offsets is not None else offsets), dtype=np.float64)
    if tgt.shape != (NUM_JOINTS, 3):
        raise ValueError(f"uniform_skeleton: target offsets must be ({NUM_JOINTS}, 3), got {tgt.shape}")
    dtype = np.asarray(joints).dtype if np.asarray(joints).dtype.kind == "f" else np.float64
    j = _check_joints(joints)
    src_leg = leg_length(offsets_from_joints(j))
    if np.any(src_leg < MIN_BONE_LENGTH):
        raise ValueError("uniform_skeleton: source leg length is zero at frame 0")
    scale = leg_length(tgt) / src_leg
    root = j[..., 0, :] * np.asarray(scale)[..., None, None]
    # Positions do not depend on the heading smoothing, so skip it (as HumanML3D does here).
    quats = inverse_kinematics(j, smooth_forward=False)
    return forward_kinematics(quats, root, tgt).astype(dtype)
