"""Retargeting: 22 joint positions -> humanoid qpos per frame (analytic, vectorised over frames).

Like HumanML3D's IK, every bone's rotation comes from its direction in the data, but per body and
relative to the parent (minimal swing), so the twist never jumps when the body turns:
- pelvis and spine3 (several children) take the rigid frame spanned by their children: lateral axis
  from the left-minus-right child, up axis from the spine child, orthogonalised;
- the feet take the frame whose forward axis is the ankle->toe direction and whose lateral axis is
  horizontal (box soles lie flat when the data's foot is flat);
- every other body takes the minimal rotation of its rest bone direction onto the data's direction
  (spine2's aim runs on to the neck: its own 5 cm would amplify joint noise, see ``LONG_AIM``);
  the thighs and upper arms then twist into the plane of the next joint's bend (``BEND_TWIST``).
The local rotations are decomposed into each body's hinge triplet (intrinsic Euler, middle axis =
bone axis), unwrapped in time and clipped to the joint ranges.

Per motion the body offsets are refitted to the motion's own skeleton (:func:`fit_shape`): bone
lengths = the per-motion median, and the pelvis / spine3 children at their median position in the
parent's frame, so FK of the retargeted qpos reproduces a rigid skeleton exactly.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.spatial.transform import Rotation

from mic_sim.motion import skeleton as sk
from mic_sim.sim import kernels as K
from mic_sim.sim.frames import to_mujoco
from mic_sim.sim.humanoid import (
    AXIS_ORDER,
    BODY_JOINTS,
    HINGE_BODIES,
    MULTI_CHILD,
    SINGLE_CHILD,
    default_offsets,
)

_UP = np.array([0.0, 0.0, 1.0])
LENGTH_CLAMP = (0.8, 1.25)  # per-motion bone lengths stay within this factor of the canonical ones
SOLE_DEPTH_RANGE = (0.06, 0.12)  # m, ankle joint above the sole (sources differ: 7.7-10.6 cm standing)


def _normalize(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)


def _frame_from_lateral_up(lateral: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(T,3,3)`` with columns (forward, lateral, up), from a lateral and an up hint."""
    y = _normalize(lateral)
    z = _normalize(up - np.sum(up * y, axis=-1, keepdims=True) * y)
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=-1)


def _swing(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Minimal rotations ``(T,3,3)`` taking unit vectors a onto unit vectors b (Rodrigues)."""
    a = np.broadcast_to(a, b.shape)
    k = np.cross(a, b)
    c = np.sum(a * b, axis=-1)
    K = np.zeros(b.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -k[..., 2], k[..., 1], -k[..., 0]
    K[..., 1, 0], K[..., 2, 0], K[..., 2, 1] = k[..., 2], -k[..., 1], k[..., 0]
    anti = c < -1.0 + 1e-6
    f = 1.0 / np.where(anti, 1.0, 1.0 + c)
    R = np.eye(3) + K + (K @ K) * f[..., None, None]
    if np.any(anti):  # opposite vectors: half turn about any axis perpendicular to a
        perp = np.cross(a[anti], np.array([1.0, 0.0, 0.0]))
        bad = np.linalg.norm(perp, axis=-1) < 1e-6
        perp[bad] = np.cross(a[anti][bad], np.array([0.0, 1.0, 0.0]))
        perp = _normalize(perp)
        R[anti] = 2.0 * perp[:, :, None] * perp[:, None, :] - np.eye(3)
    return R


# Bodies aimed past their child, at a grandchild: body -> grandchild. Spine2 -> spine3 is ~5 cm, so
# the few cm of noise in generated joints swung it (and spine3 back) by up to 2 rad per frame, and the
# spine servos saturated (the HSI-2 crouches' and most unconstrained samples' "residual-exceeded");
# spine2 -> neck (~25 cm) sets the same chain without amplifying that noise, and spine3's own frame
# (from the neck and collars) takes up the rest.
LONG_AIM = {6: 12}

# Upper limbs whose twist comes from the plane of the next joint's bend: body -> (grandchild, sign of
# the bend axis along the body's y, bend (deg) below which the plane sets no twist, bend from which it
# sets it fully; blended between). A knee flexes about +y, an elbow about -y (humanoid.py ranges).
# A nearly straight limb's bend plane is noise and flips as the bend passes through zero: in generated
# motions that turned the upper arm ~180 deg between frames at elbow bends of 10-25 deg and saturated
# the shoulder servos (unconstrained samples of the prior passing the check, 32 test captions: 10 with
# the legs' 0/25 for the arms, 19 with 15/45, 23 with 20/60). The legs keep 0/25: a kneeling or lying
# body's knee plane must turn the thigh (real "lies down" clips fell with 20/60 for the hips).
BEND_TWIST = {1: (7, 1.0, 0.0, 25.0), 2: (8, 1.0, 0.0, 25.0), 16: (20, -1.0, 20.0, 60.0),
              17: (21, -1.0, 20.0, 60.0)}


def _bend_twist(S: np.ndarray, d1: np.ndarray, lower: np.ndarray, sign: float, none_deg: float,
                full_deg: float) -> np.ndarray:
    """Twist frames ``S (T,3,3)`` (bone axis ``d1``) about d1 so that their y axis is the bend axis
    of the next segment ``lower`` (weighted by how much it bends: a straight limb keeps its twist)."""
    n = sign * np.cross(d1, _normalize(lower))
    lo, hi = np.sin(np.deg2rad(none_deg)), np.sin(np.deg2rad(full_deg))
    w = np.clip((np.linalg.norm(n, axis=-1) - lo) / (hi - lo), 0.0, 1.0)
    n = _normalize(n - np.sum(n * d1, axis=-1, keepdims=True) * d1)
    y = S[:, :, 1]
    phi = np.arctan2(np.sum(np.cross(y, n) * d1, axis=-1), np.sum(y * n, axis=-1)) * w
    K = np.zeros(S.shape)
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -d1[:, 2], d1[:, 1], -d1[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = d1[:, 2], -d1[:, 1], d1[:, 0]
    sp, cp = np.sin(phi)[:, None, None], np.cos(phi)[:, None, None]
    return (np.eye(3) + sp * K + (1 - cp) * (K @ K)) @ S


def _kabsch(rest: np.ndarray, data: np.ndarray) -> np.ndarray:
    """Rotations ``(T,3,3)`` best mapping rest vectors ``(k,3)`` or ``(T,k,3)`` onto data ``(T,k,3)``."""
    H = np.einsum("tki,tkj->tij", np.broadcast_to(rest, data.shape), data)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.swapaxes(Vt, -1, -2) @ np.swapaxes(U, -1, -2)))
    D = np.zeros_like(H)
    D[:, 0, 0] = D[:, 1, 1] = 1.0
    D[:, 2, 2] = d
    return np.swapaxes(Vt, -1, -2) @ D @ np.swapaxes(U, -1, -2)


def _frame_of(j: int, P: np.ndarray) -> np.ndarray:
    """Data frame of a multi-child body ``(T,3,3)`` (MuJoCo coordinates)."""
    if j == 0:
        return _frame_from_lateral_up(P[:, 1] - P[:, 2], P[:, 3] - P[:, 0])
    return _frame_from_lateral_up(P[:, 13] - P[:, 14], P[:, 12] - P[:, 9])


def fit_shape(P: np.ndarray, base: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Per-motion body offsets ``(22,3)`` and sole depths below the ankles ``(2,)`` (MuJoCo coords,
    metres) fitted to joints ``P (T,22,3)`` (MuJoCo coords).

    Bone lengths are the motion's median (clamped to LENGTH_CLAMP x canonical); the pelvis and spine3
    children sit at their median position in the parent's data frame; other directions stay as
    ``base`` (the model's rest directions).
    """
    base = default_offsets() if base is None else base
    off = base.copy()
    parents = np.array(sk.PARENTS)
    canon = np.linalg.norm(base, axis=1)
    lengths = np.median(np.linalg.norm(P[:, 1:] - P[:, parents[1:]], axis=-1), axis=0)
    lengths = np.clip(lengths, canon[1:] * LENGTH_CLAMP[0], canon[1:] * LENGTH_CLAMP[1])
    off[1:] = _normalize(base[1:]) * lengths[:, None]
    # Feet: rest pitch of ankle->toe and depth of the sole below the ankle = the motion's medians over
    # the frames in which that foot stands (ankle slow and near its lowest), so that the box sole lies
    # flat on the floor (y = 0) when the data's foot stands. Sources differ (toe on the floor or not).
    soles = np.zeros(2)
    for k, (an, toe) in enumerate(((7, 10), (8, 11))):
        d = P[:, toe] - P[:, an]
        h = P[:, an, 2]
        if len(P) > 1:
            speed = np.linalg.norm(np.gradient(P[:, an], axis=0), axis=-1) * 20.0
        else:
            speed = np.zeros(len(P))
        stand = (speed < 0.25) & (h < h.min() + 0.03)
        if stand.sum() < 3:
            stand = h <= np.percentile(h, 10)
        pitch = np.arctan2(-d[:, 2], np.linalg.norm(d[:, :2], axis=-1))
        p = float(np.clip(np.median(pitch[stand]), -0.3, 1.0))
        off[toe] = np.array([np.cos(p), 0.0, -np.sin(p)]) * np.linalg.norm(off[toe])
        # Anatomical range: the sole never follows a motion that sinks into or floats above the floor.
        soles[k] = float(np.clip(np.median(h[stand]), *SOLE_DEPTH_RANGE))
    for j, children in MULTI_CHILD.items():
        F = _frame_of(j, P)
        for c in children:
            local = np.einsum("tji,tj->ti", F, P[:, c] - P[:, j])
            v = np.median(local, axis=0)
            n = np.linalg.norm(v)
            lo, hi = canon[c] * LENGTH_CLAMP[0], canon[c] * LENGTH_CLAMP[1]
            off[c] = v * (np.clip(n, lo, hi) / max(n, 1e-9))
    return off, soles


@dataclass
class Retargeted:
    """The retargeted reference of one motion (MuJoCo coordinates)."""

    root_pos: np.ndarray  # (T, 3)
    root_quat: np.ndarray  # (T, 4) (w, x, y, z), sign-continuous
    angles: np.ndarray  # (T, 16, 3) hinge angles (rad), clipped to the ranges
    offsets: np.ndarray  # (22, 3) body offsets used
    sole_depth: np.ndarray  # (2,) depth of the left / right sole below the ankle (foot box)
    rotations: np.ndarray  # (T, 22, 3, 3) world rotation of each joint's body (leaves: parent's)
    positions: np.ndarray  # (T, 22, 3) FK joint positions of the clipped qpos
    range_violation: np.ndarray  # (T,) max amount (rad) by which the data exceeded a joint range

    def head(self, n: int) -> Retargeted:
        """The first n frames."""
        return Retargeted(self.root_pos[:n], self.root_quat[:n], self.angles[:n], self.offsets,
                          self.sole_depth, self.rotations[:n], self.positions[:n], self.range_violation[:n])


def _euler_matrices(order: str, angles: np.ndarray) -> np.ndarray:
    """Intrinsic rotations R = R_a1(t1) R_a2(t2) R_a3(t3) ``(T,3,3)`` (MuJoCo's hinge composition)."""
    T = angles.shape[0]
    out = np.broadcast_to(np.eye(3), (T, 3, 3))
    for k, axis in enumerate(order):
        c, s = np.cos(angles[:, k]), np.sin(angles[:, k])
        R = np.zeros((T, 3, 3))
        i = "xyz".index(axis)
        u, w = (i + 1) % 3, (i + 2) % 3
        R[:, i, i] = 1.0
        R[:, u, u], R[:, u, w], R[:, w, u], R[:, w, w] = c, -s, s, c
        out = out @ R
    return out


def intrinsic_euler(R: np.ndarray, order: str) -> np.ndarray:
    """Angles ``(..., 3)`` with R = R_a1(t1) R_a2(t2) R_a3(t3) for a Tait-Bryan ``order`` such as "xzy"
    (intrinsic, MuJoCo's hinge composition; scipy's uppercase ``as_euler``), in closed form.

    For axes (i, j, k) and parity s (+1 when cyclic): t2 = asin(s R_ik), t1 = atan2(-s R_jk, R_kk),
    t3 = atan2(-s R_ij, R_ii). Exact for rotation matrices; at |t2| = 90 deg (gimbal lock) it returns
    one of the equivalent decompositions. Replaces scipy's ``from_matrix`` (which first re-orthogonalises
    every matrix: the largest single cost of retargeting)."""
    i, j, k = ("xyz".index(a) for a in order)
    s = 1.0 if (j - i) % 3 == 1 else -1.0
    t2 = np.arcsin(np.clip(s * R[..., i, k], -1.0, 1.0))
    t1 = np.arctan2(-s * R[..., j, k], R[..., k, k])
    t3 = np.arctan2(-s * R[..., i, j], R[..., i, i])
    return np.stack([t1, t2, t3], axis=-1)


def fk(root_pos: np.ndarray, root_rot: np.ndarray, angles: np.ndarray, offsets: np.ndarray):
    """Forward kinematics of the humanoid: positions ``(T,22,3)`` and body rotations ``(T,22,3,3)``.

    ``offsets`` is ``(22,3)`` or per frame ``(T,22,3)``."""
    T = root_pos.shape[0]
    off = np.broadcast_to(offsets, (T, 22, 3))
    R = np.zeros((T, 22, 3, 3))
    p = np.zeros((T, 22, 3))
    R[:, 0], p[:, 0] = root_rot, root_pos
    local = {j: _euler_matrices(AXIS_ORDER[j], angles[:, b]) for b, j in enumerate(HINGE_BODIES)}
    for j in range(1, sk.NUM_JOINTS):
        par = sk.PARENTS[j]
        p[:, j] = p[:, par] + np.einsum("tij,tj->ti", R[:, par], off[:, j])
        R[:, j] = R[:, par] @ local[j] if j in local else R[:, par]
    return p, R


def retarget(joints: np.ndarray, joint_range: np.ndarray, offsets: np.ndarray | None = None,
             sole_depth: np.ndarray | None = None) -> Retargeted:
    """Retarget one motion ``joints (T,22,3)`` in motion coordinates (y up) to humanoid qpos.

    ``joint_range (16,3,2)`` comes from the compiled model; ``offsets`` default to
    :func:`fit_shape` of this motion.
    """
    shape = None if offsets is None else (offsets, sole_depth)
    return retarget_many([joints], joint_range, None if shape is None else [shape])[0]


def retarget_many(motions: list, joint_range: np.ndarray, shapes: list | None = None) -> list[Retargeted]:
    """Retarget several motions ``(T_i,22,3)`` (motion coords) in one pass over all frames: the
    compiled kernels (:mod:`kernels`) when numba is installed, else vectorised numpy."""
    Ps = [to_mujoco(np.asarray(x, dtype=np.float64)) for x in motions]
    lens = [len(P) for P in Ps]
    bounds = np.concatenate([[0], np.cumsum(lens)])
    offs, soles = [], []
    for k, P in enumerate(Ps):
        if shapes is None or shapes[k][0] is None:
            o, so = fit_shape(P)
        else:
            o, so = shapes[k]
            so = np.full(2, -o[10][2]) if so is None else np.asarray(so)
        offs.append(o)
        soles.append(so)
    P = np.concatenate(Ps)
    OFF = np.concatenate([np.broadcast_to(o, (n, 22, 3)) for o, n in zip(offs, lens)])
    if USE_KERNELS:
        tables = _kernel_tables()
        Rw = K.chain_frames(P, OFF, *tables["chain"])
        angles = K.local_euler(Rw, *tables["euler"])
    else:
        Rw = _chain_numpy(P, OFF)
        angles = _local_angles(Rw)
    quat = Rotation.from_matrix(Rw[:, 0]).as_quat()[:, [3, 0, 1, 2]]
    for s0, s1 in zip(bounds[:-1], bounds[1:]):
        a = np.unwrap(angles[s0:s1], axis=0)
        # Keep each trajectory's first frame in (-pi, pi] after unwrapping.
        angles[s0:s1] = a - 2 * np.pi * np.round(a[:1] / (2 * np.pi))
        q = quat[s0:s1]
        sign = np.sign(np.sum(q[1:] * q[:-1], axis=-1))
        quat[s0:s1] = q * np.concatenate([[1.0], np.cumprod(np.where(sign == 0, 1.0, sign))])[:, None]
    lo, hi = joint_range[None, ..., 0], joint_range[None, ..., 1]
    viol = np.maximum(angles - hi, lo - angles).max(axis=(1, 2)).clip(min=0.0)
    angles = np.clip(angles, lo, hi)
    if USE_KERNELS:
        positions, rotations = K.fk_frames(P[:, 0], Rw[:, 0], angles, OFF, *_kernel_tables()["fk"])
    else:
        positions, rotations = fk(P[:, 0], Rw[:, 0], angles, OFF)
    out = []
    for k, (s0, s1) in enumerate(zip(bounds[:-1], bounds[1:])):
        out.append(Retargeted(root_pos=P[s0:s1, 0].copy(), root_quat=quat[s0:s1], angles=angles[s0:s1],
                              offsets=offs[k], sole_depth=soles[k], rotations=rotations[s0:s1],
                              positions=positions[s0:s1], range_violation=viol[s0:s1]))
    return out


def _chain_numpy(P: np.ndarray, OFF: np.ndarray) -> np.ndarray:
    """World rotations ``(T,22,3,3)`` of every body (the chain of ``retarget_many``, in numpy)."""
    T = P.shape[0]
    Rw = np.zeros((T, 22, 3, 3))
    pos = np.zeros((T, 22, 3))
    pos[:, 0] = P[:, 0]
    ch = list(MULTI_CHILD[0])
    Rw[:, 0] = _kabsch(OFF[:, ch], P[:, ch] - P[:, :1])
    y = np.array([0.0, 1.0, 0.0])
    for j in BODY_JOINTS[1:]:
        par = sk.PARENTS[j]
        pos[:, j] = pos[:, par] + np.einsum("tij,tj->ti", Rw[:, par], OFF[:, j])
        if j in MULTI_CHILD:
            ch = list(MULTI_CHILD[j])
            Rw[:, j] = _kabsch(OFF[:, ch], P[:, ch] - pos[:, j:j + 1])
            continue
        c = SINGLE_CHILD[j]
        # Aim from the FK position of this joint (not the data's): errors of a non-rigid or
        # differently proportioned skeleton then shrink down the chain instead of carrying over.
        if j in LONG_AIM:
            c2 = LONG_AIM[j]
            v = _normalize(P[:, c2] - pos[:, j])
            d = _normalize(OFF[:, c] + OFF[:, c2])
        else:
            v = _normalize(P[:, c] - pos[:, j])
            d = _normalize(OFF[:, c])
        if j in (7, 8):  # feet: forward = ankle->toe, lateral = the shin's lateral made horizontal
            h = Rw[:, par][:, :, 1].copy()
            h[:, 2] = 0.0
            h = np.where(np.linalg.norm(h, axis=-1, keepdims=True) > 1e-3, h, Rw[:, par][:, :, 1])
            lat = _normalize(h - np.sum(h * v, axis=-1, keepdims=True) * v)
            G = np.stack([v, lat, np.cross(v, lat)], axis=-1)
            yy = np.broadcast_to(y, d.shape)
            H = np.stack([d, yy, np.cross(d, yy)], axis=-1)  # rest frame: the toe offset has no y part
            Rw[:, j] = G @ np.swapaxes(H, -1, -2)
        else:
            local_v = np.einsum("tji,tj->ti", Rw[:, par], v)
            Rw[:, j] = Rw[:, par] @ _swing(d, local_v)
            if j in BEND_TWIST:
                g, sign, none_deg, full_deg = BEND_TWIST[j]
                Rw[:, j] = _bend_twist(Rw[:, j], v, P[:, g] - P[:, c], sign, none_deg, full_deg)
    return Rw


def _local_angles(Rw: np.ndarray) -> np.ndarray:
    """Hinge angles ``(T,16,3)``: each body's rotation relative to its parent, as intrinsic Euler."""
    angles = np.zeros((Rw.shape[0], len(HINGE_BODIES), 3))
    hb = np.array(HINGE_BODIES)
    local = np.swapaxes(Rw[:, [sk.PARENTS[j] for j in HINGE_BODIES]], -1, -2) @ Rw[:, hb]  # (T,16,3,3)
    for order in sorted({AXIS_ORDER[j] for j in HINGE_BODIES}):  # one vectorised call per axis order
        cols = [b for b, j in enumerate(HINGE_BODIES) if AXIS_ORDER[j] == order]
        angles[:, cols] = intrinsic_euler(local[:, cols], order)
    return angles


# The compiled path (kernels.py) when numba is installed; MIC_SIM_NUMPY_RETARGET=1 forces the
# numpy path (the reference the kernels are tested against).
USE_KERNELS = K.AVAILABLE and os.environ.get("MIC_SIM_NUMPY_RETARGET", "") in ("", "0")


@lru_cache(maxsize=1)
def _kernel_tables() -> dict:
    """The skeleton's tables as int / float arrays for the kernels (built once)."""
    parents = np.array(sk.PARENTS, dtype=np.int64)
    kind = np.full(22, -1, dtype=np.int64)
    child = np.full(22, -1, dtype=np.int64)
    aim = np.full(22, -1, dtype=np.int64)
    multi = np.full((22, 3), -1, dtype=np.int64)
    bend_g = np.full(22, -1, dtype=np.int64)
    bend_sign, bend_lo, bend_hi = np.zeros(22), np.zeros(22), np.ones(22)
    for j in BODY_JOINTS:
        if j in MULTI_CHILD:
            kind[j] = 0
            multi[j, :len(MULTI_CHILD[j])] = MULTI_CHILD[j]
            continue
        kind[j] = 1 if j in (7, 8) else 2
        child[j] = SINGLE_CHILD[j]
        aim[j] = LONG_AIM.get(j, -1)
        if j in BEND_TWIST:
            g, sign, none_deg, full_deg = BEND_TWIST[j]
            bend_g[j], bend_sign[j] = g, sign
            bend_lo[j], bend_hi[j] = np.sin(np.deg2rad(none_deg)), np.sin(np.deg2rad(full_deg))
    hinge = np.array(HINGE_BODIES, dtype=np.int64)
    ax = np.zeros((len(HINGE_BODIES), 4), dtype=np.int64)
    orders = np.zeros((len(HINGE_BODIES), 3), dtype=np.int64)
    body_of = np.full(22, -1, dtype=np.int64)
    for b, j in enumerate(HINGE_BODIES):
        i, jj, k = ("xyz".index(a) for a in AXIS_ORDER[j])
        ax[b] = (i, jj, k, 1 if (jj - i) % 3 == 1 else -1)
        orders[b] = (i, jj, k)
        body_of[j] = b
    return {
        "chain": (parents, np.array(BODY_JOINTS, dtype=np.int64), kind, child, aim, bend_g, bend_sign,
                  bend_lo, bend_hi, multi),
        "euler": (hinge, parents, ax),
        "fk": (parents, body_of, orders),
    }


def assemble_qpos(
    ret: Retargeted, hinge_qpos: np.ndarray, nq: int, base: np.ndarray | None = None
) -> np.ndarray:
    """qpos ``(T, nq)`` of a retargeted motion for a model with hinge addresses ``hinge_qpos (16,3)``.

    ``base`` (the model's ``qpos0``) fills the entries that are not the humanoid's, e.g. a scene
    object's free joint; without it they are zero, which would put such an object at the origin
    with an invalid (zero) quaternion."""
    q = np.zeros((ret.root_pos.shape[0], nq))
    if base is not None:
        q[:] = np.asarray(base, dtype=np.float64).reshape(1, nq)
    q[:, 0:3], q[:, 3:7] = ret.root_pos, ret.root_quat
    q[:, hinge_qpos.ravel()] = ret.angles.reshape(len(q), -1)
    return q
