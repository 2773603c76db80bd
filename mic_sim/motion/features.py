"""The HumanML3D 263-D motion features: canonicalisation, encoding, decoding (recover_from_ric), masks.

Restated from HumanML3D ``process_file`` and MDM ``recover_from_ric`` (spec MDM-HUMANML3D-REFERENCE
§1.3-1.5). A clip of T joint frames encodes to T-1 feature rows; F rows decode to F joint frames.

Layout of one row t (0 <= t <= T-2), r_rot[t] = root heading (IK quaternion of the pelvis):

=========  ========  ===========================================================================
rot_vel    0:1       arcsin(y of r_rot[t+1] r_rot[t]^-1): the HALF yaw angle per frame (rad)
lin_vel    1:3       (x, z) of qrot(r_rot[t+1], root[t+1] - root[t])
root_y     3:4       pelvis height at t
ric        4:67      joints 1..21 minus root (x, z), rotated by r_rot[t]: joint j at 4+3(j-1)
rot6d      67:193    6-D local IK rotations of joints 1..21 (first two matrix columns): 67+6(j-1)
local_vel  193:259   qrot(r_rot[t], P[t+1] - P[t]) for all 22 joints: joint j at 193+3j
foot       259:263   contacts [l_ankle 7, l_foot 10, r_ankle 8, r_foot 11]: |dP|^2 < feet_thre
=========  ========  ===========================================================================
"""

from __future__ import annotations

import numpy as np

from . import quaternion as Q
from .retarget import MIN_BONE_LENGTH, _check_joints, inverse_kinematics
from .skeleton import FACE_JOINTS, FOOT_LEFT, FOOT_RIGHT, NUM_JOINTS

FEATURE_DIM = 263
FEATURE_SLICES: dict[str, slice] = {
    "rot_vel": slice(0, 1),
    "lin_vel": slice(1, 3),
    "root_y": slice(3, 4),
    "ric": slice(4, 67),
    "rot6d": slice(67, 193),
    "local_vel": slice(193, 259),
    "foot": slice(259, 263),
}
FOOT_CONTACT_JOINTS = (FOOT_LEFT[0], FOOT_LEFT[1], FOOT_RIGHT[0], FOOT_RIGHT[1])  # (7, 10, 8, 11)
FEET_THRESHOLD = 0.002


def ric_slice(j: int) -> slice:
    """Channels of joint ``j`` (1..21) in the ric group."""
    if not 1 <= j < NUM_JOINTS:
        raise ValueError(f"ric_slice: joint must be in 1..21, got {j}")
    return slice(4 + 3 * (j - 1), 7 + 3 * (j - 1))


def rot6d_slice(j: int) -> slice:
    """Channels of joint ``j`` (1..21) in the rot6d group."""
    if not 1 <= j < NUM_JOINTS:
        raise ValueError(f"rot6d_slice: joint must be in 1..21, got {j}")
    return slice(67 + 6 * (j - 1), 73 + 6 * (j - 1))


def local_vel_slice(j: int) -> slice:
    """Channels of joint ``j`` (0..21) in the local-velocity group."""
    if not 0 <= j < NUM_JOINTS:
        raise ValueError(f"local_vel_slice: joint must be in 0..21, got {j}")
    return slice(193 + 3 * j, 196 + 3 * j)


def face_z_rotation(joints_frame, face_joints=FACE_JOINTS) -> np.ndarray:
    """Yaw quaternion ``(..., 4)`` turning one frame ``(..., 22, 3)`` to face +Z (correct hip order)."""
    p = np.asarray(joints_frame, dtype=np.float64)
    r_hip, l_hip, sdr_r, sdr_l = face_joints
    across = (p[..., r_hip, :] - p[..., l_hip, :]) + (p[..., sdr_r, :] - p[..., sdr_l, :])
    forward = Q.cross(np.array([0.0, 1.0, 0.0]), across)
    n = Q.norm(forward, keepdims=True)
    if np.any(n < MIN_BONE_LENGTH):
        raise ValueError("canonicalize: facing direction at frame 0 is undefined (hips/shoulders degenerate)")
    return Q.qbetween(forward / n, np.array([0.0, 0.0, 1.0]))


def canonicalize(joints, face_joints=FACE_JOINTS):
    """Floor to y=0 over the clip, frame-0 root xz to the origin, face +Z at frame 0 (§1.4 steps 2-4).

    ``joints (..., T, 22, 3)``; returns the same shape and float dtype.
    """
    dtype = np.asarray(joints).dtype if np.asarray(joints).dtype.kind == "f" else np.float64
    j = _check_joints(joints).copy()
    j[..., 1] -= j[..., 1].min(axis=(-2, -1), keepdims=True)
    origin = j[..., 0:1, 0:1, :] * np.array([1.0, 0.0, 1.0])
    j = j - origin
    q = face_z_rotation(j[..., 0, :, :], face_joints)
    return Q.qrot(q[..., None, None, :], j).astype(dtype)


def foot_contacts(joints, feet_thre: float = FEET_THRESHOLD) -> np.ndarray:
    """Contacts ``(..., T-1, 4)`` for joints (7, 10, 8, 11): 1 when sum_xyz (P[t+1] - P[t])^2 < feet_thre."""
    j = np.asarray(joints, dtype=np.float64)[..., FOOT_CONTACT_JOINTS, :]
    d2 = ((j[..., 1:, :, :] - j[..., :-1, :, :]) ** 2).sum(-1)
    return (d2 < feet_thre).astype(np.float64)


def encode(joints, canonical: bool = False, feet_thre: float = FEET_THRESHOLD, *,
           hip_order_quirk: bool = True, root_identity_frame0: bool = True,
           dtype=np.float32) -> np.ndarray:
    """Joints ``(T, 22, 3)`` or ``(N, T, 22, 3)`` -> HumanML3D features ``(..., T-1, 263)`` (numpy).

    Runs ``canonicalize`` first unless ``canonical=True``. Does NOT retarget: call ``uniform_skeleton``
    first for data on other bone lengths. The two IK quirk flags are passed to ``inverse_kinematics``;
    their defaults reproduce the HumanML3D data.
    """
    j = _check_joints(joints)
    if j.shape[-3] < 2:
        raise ValueError(f"encode: need at least 2 frames, got {j.shape[-3]}")
    g = j if canonical else canonicalize(j).astype(np.float64)
    feet = foot_contacts(g, feet_thre)
    quats = inverse_kinematics(g, FACE_JOINTS, smooth_forward=True, hip_order_quirk=hip_order_quirk,
                               root_identity_frame0=root_identity_frame0)
    r_rot = quats[..., 0, :]  # (..., T, 4)
    root = g[..., 0, :]
    lin_vel = Q.qrot(r_rot[..., 1:, :], root[..., 1:, :] - root[..., :-1, :])[..., [0, 2]]
    r_vel = Q.qmul(r_rot[..., 1:, :], Q.qinv(r_rot[..., :-1, :]))
    rot_vel = np.arcsin(np.clip(r_vel[..., 2:3], -1.0, 1.0))
    rel = g - g[..., 0:1, :] * np.array([1.0, 0.0, 1.0])
    ric = Q.qrot(r_rot[..., :, None, :], rel)  # (..., T, 22, 3)
    root_y = ric[..., :-1, 0, 1:2]
    lead = g.shape[:-3]
    f = g.shape[-3] - 1
    ric_data = ric[..., :-1, 1:, :].reshape(lead + (f, 63))
    rot_data = Q.quaternion_to_cont6d(quats[..., :-1, 1:, :]).reshape(lead + (f, 126))
    local_vel = Q.qrot(r_rot[..., :-1, None, :], g[..., 1:, :, :] - g[..., :-1, :, :]).reshape(lead + (f, 66))
    out = np.concatenate([rot_vel, lin_vel, root_y, ric_data, rot_data, local_vel, feet], axis=-1)
    return out.astype(dtype)


def decode(features):
    """recover_from_ric (§1.5): features ``(..., F, 263)`` -> joints ``(..., F, 22, 3)``; numpy or torch.

    Uses only rot_vel, lin_vel, root_y and ric. The torch path is differentiable (no in-place ops).
    """
    f = features if Q.is_torch(features) else np.asarray(features)
    if f.shape[-1] != FEATURE_DIM or f.ndim < 2 or f.shape[-2] < 1:
        raise ValueError(f"decode: expected (..., F>=1, {FEATURE_DIM}), got {tuple(f.shape)}")
    if not Q.is_torch(f) and f.dtype.kind != "f":
        f = f.astype(np.float64)
    xp = Q._xp(f)
    rot_vel = f[..., 0]
    # ang[t] = sum_{k<t} rot_vel[k]: shifted cumulative sum of the half angles.
    ang = xp.cumsum(Q._cat([xp.zeros_like(rot_vel[..., :1]), rot_vel[..., :-1]], axis=-1), -1)
    zero = xp.zeros_like(ang)
    r_rot = Q._stack([xp.cos(ang), zero, xp.sin(ang), zero])
    vel = f[..., :-1, 1:3]
    vel3 = Q._stack([vel[..., 0], xp.zeros_like(vel[..., 0]), vel[..., 1]])
    steps = Q._cat([xp.zeros_like(f[..., :1, 1:4]), vel3], axis=-2)
    r_pos = xp.cumsum(Q.qrot(Q.qinv(r_rot), steps), -2)
    r_pos = Q._stack([r_pos[..., 0], f[..., 3], r_pos[..., 2]])
    pos = f[..., 4:67].reshape(tuple(f.shape[:-1]) + (NUM_JOINTS - 1, 3))
    pos = Q.qrot(Q.qinv(r_rot)[..., None, :], pos)
    shift = Q._stack([r_pos[..., 0], xp.zeros_like(r_pos[..., 0]), r_pos[..., 2]])
    pos = pos + shift[..., None, :]
    return Q._cat([r_pos[..., None, :], pos], axis=-2)


def feature_mask(num_frames: int, frames=None, joints=None, include_root: bool = True) -> np.ndarray:
    """Boolean ``(num_frames, 263)`` mask of the channels that describe the given frames and joints.

    ``frames``: feature rows (= decoded joint frames), None for all. ``joints``: joint indices, None
    for all. A joint j >= 1 selects its ric, rot6d and local_vel channels and, for 7/10/8/11, its
    foot-contact channel; the pelvis (0) selects the root channels 0:4 and its local_vel. With
    ``include_root`` the root channels 0:4 are selected too for any joint, since every decoded global
    position depends on the root trajectory (note that decoding integrates rot_vel/lin_vel over EARLIER
    rows, which this per-frame mask does not add).
    """
    if num_frames < 1:
        raise ValueError(f"feature_mask: num_frames must be >= 1, got {num_frames}")
    rows = np.zeros(num_frames, dtype=bool)
    if frames is None:
        rows[:] = True
    else:
        fr = np.atleast_1d(np.asarray(frames))
        if fr.dtype == bool:
            if fr.shape != (num_frames,):
                raise ValueError(f"feature_mask: boolean frames must have shape ({num_frames},)")
            rows = fr.copy()
        else:
            fr = fr.astype(int)
            if fr.size and (fr.min() < -num_frames or fr.max() >= num_frames):
                raise ValueError(f"feature_mask: frames out of range for {num_frames} rows")
            rows[fr] = True
    js = range(NUM_JOINTS) if joints is None else [int(j) for j in np.atleast_1d(joints)]
    cols = np.zeros(FEATURE_DIM, dtype=bool)
    for j in js:
        if not 0 <= j < NUM_JOINTS:
            raise ValueError(f"feature_mask: joint index {j} out of range 0..21")
        cols[local_vel_slice(j)] = True
        if j == 0:
            cols[0:4] = True
            continue
        cols[ric_slice(j)] = True
        cols[rot6d_slice(j)] = True
        if j in FOOT_CONTACT_JOINTS:
            cols[259 + FOOT_CONTACT_JOINTS.index(j)] = True
    if include_root and len(js) > 0:
        cols[0:4] = True
    return rows[:, None] & cols[None, :]
