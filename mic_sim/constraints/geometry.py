"""Goal relaxation's rigid transforms for GEO-1 and HOI-1 (spec BENCHMARK-REFERENCE §2.4, §2.5).

ProgMoGen reports GEO-1/HOI-1 after mapping a "relaxed" goal that the motion satisfies onto the true
goal with a rigid yaw + horizontal translation, applied to every joint of every frame (its
unconstrained and IK rows too). These functions compute that transform from a finished motion, so the
benchmark can apply it to any method alike:

- GEO-1: fit a vertical plane x + C z + D = 0 to the left-wrist trajectory by least squares
  (``fit_yPlane``), then rotate its normal onto the target plane's normal about the vertical axis and
  translate the plane point (-D, 0, 0) onto the target's (``calc_RT_from_two_planes``).
- HOI-1: keep the targets' heights, XZ centre and half-lengths, but turn the XZ direction of the
  target segment to the predicted one (``get_xz_constraint``); then solve the 2-D similarity that maps
  the relaxed targets onto the true ones (``calc_RT_between_goals``), a rotation about the centre.
"""

from __future__ import annotations

import numpy as np

from ..motion.skeleton import LEFT_WRIST
from .base import as_joints_batch, as_lengths


def fit_vertical_plane(points) -> np.ndarray:
    """Least-squares vertical plane [1, 0, C, D] (x + C z + D = 0) through points ``(T, 3)``."""
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 2:
        raise ValueError(f"fit_vertical_plane: expected (T>=2, 3) points, got {p.shape}")
    a = np.stack([p[:, 2], np.ones(len(p))], axis=1)
    sol, *_ = np.linalg.lstsq(a, -p[:, 0], rcond=None)  # min ||C z + D + x||
    return np.array([1.0, 0.0, sol[0], sol[1]])


def yaw_rotation(angle: float) -> np.ndarray:
    """Rotation matrix about +y by ``angle`` (right-handed: maps +z towards +x for angle > 0)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def plane_rigid_transform(plane_from, plane_to) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) mapping vertical plane ``plane_from`` onto ``plane_to`` (both [A, 0, C, D], A != 0).

    R turns the normal (A, 0, C) of the first onto that of the second about the vertical axis (the
    smaller angle: the normals are first made to point the same way); t = p_to - R p_from with the
    plane points (-D/A, 0, 0).
    """
    f, g = np.asarray(plane_from, dtype=np.float64), np.asarray(plane_to, dtype=np.float64)
    for name, pl in (("plane_from", f), ("plane_to", g)):
        if pl.shape != (4,) or abs(pl[1]) > 1e-9 or abs(pl[0]) < 1e-12:
            raise ValueError(f"{name}: expected a vertical plane [A, 0, C, D] with A != 0, got {pl}")
    nf, ng = f[[0, 2]], g[[0, 2]]
    if np.dot(nf, ng) < 0:
        nf = -nf
    # yaw angle that maps the 2-D (x, z) vector nf onto ng, with R(angle) acting as x' = c x + s z
    angle = np.arctan2(ng[0], ng[1]) - np.arctan2(nf[0], nf[1])
    r = yaw_rotation(angle)
    p_from = np.array([-f[3] / f[0], 0.0, 0.0])
    p_to = np.array([-g[3] / g[0], 0.0, 0.0])
    return r, p_to - r @ p_from


def relaxed_segment_goal(p0, p1, p0_pred, p1_pred) -> np.ndarray:
    """HOI-1 relaxed targets ``(2, 3)``: the true targets' XZ centre, half-lengths and heights, along the
    predicted XZ direction (``get_xz_constraint``). Returns the true targets if the prediction has no
    XZ extent."""
    p0, p1 = np.asarray(p0, dtype=np.float64), np.asarray(p1, dtype=np.float64)
    q0, q1 = np.asarray(p0_pred, dtype=np.float64), np.asarray(p1_pred, dtype=np.float64)
    flat = np.array([1.0, 0.0, 1.0])
    c_pred = (q0 + q1) / 2 * flat
    d0, d1 = q0 * flat - c_pred, q1 * flat - c_pred
    if np.linalg.norm(d0) < 1e-9 or np.linalg.norm(d1) < 1e-9:
        return np.stack([p0, p1])
    d0, d1 = d0 / np.linalg.norm(d0), d1 / np.linalg.norm(d1)
    c_gt = (p0 + p1) / 2 * flat
    r0 = c_gt + np.linalg.norm(p0 * flat - c_gt) * d0
    r1 = c_gt + np.linalg.norm(p1 * flat - c_gt) * d1
    r0[1], r1[1] = p0[1], p1[1]
    return np.stack([r0, r1])


def goal_rigid_transform(goal_from, goal_to) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) of the XZ similarity x' = a x - b z + c, z' = b x + a z + d mapping the two points of
    ``goal_from (2, 3)`` onto ``goal_to (2, 3)`` (``calc_RT_between_goals``; y is kept)."""
    gf, gt = np.asarray(goal_from, dtype=np.float64), np.asarray(goal_to, dtype=np.float64)
    (x1, _, z1), (x2, _, z2) = gf
    a_mat = np.array([[x1, -z1, 1, 0], [z1, x1, 0, 1], [x2, -z2, 1, 0], [z2, x2, 0, 1]], dtype=np.float64)
    b_vec = np.array([gt[0, 0], gt[0, 2], gt[1, 0], gt[1, 2]])
    a, b, c, d = np.linalg.solve(a_mat, b_vec)
    r = np.array([[a, 0.0, -b], [0.0, 1.0, 0.0], [b, 0.0, a]])
    return r, np.array([c, 0.0, d])


def apply_rigid(joints, r, t) -> np.ndarray:
    """joints ``(..., 22, 3)`` -> R p + t for every joint and frame (float32)."""
    j = np.asarray(joints, dtype=np.float64)
    return (j @ np.asarray(r, dtype=np.float64).T + np.asarray(t, dtype=np.float64)).astype(np.float32)


def relax_plane_goal(joints, lengths, planes, joint: int = LEFT_WRIST,
                     all_frames: bool = False) -> np.ndarray:
    """GEO-1 relaxation: per motion, fit a vertical plane to ``joint`` over its frames (the first L, or
    all with ``all_frames``) and apply the rigid transform that maps it onto its target plane.

    planes ``(4,)`` or ``(N, 4)``. Returns transformed joints ``(N, T, 22, 3)`` float32.
    """
    j = as_joints_batch(joints)
    lens = as_lengths(lengths, j.shape[0], j.shape[1])
    pl = np.broadcast_to(np.asarray(planes, dtype=np.float64), (j.shape[0], 4))
    out = np.empty(j.shape, dtype=np.float32)
    for i in range(j.shape[0]):
        n = j.shape[1] if all_frames else lens[i]
        fitted = fit_vertical_plane(j[i, :n, joint])
        r, t = plane_rigid_transform(fitted, pl[i])
        out[i] = apply_rigid(j[i], r, t)
    return out


def relax_segment_goal(joints, lengths, targets, joint: int = LEFT_WRIST) -> np.ndarray:
    """HOI-1 relaxation: per motion, relaxed targets from its wrist at frames 0 and L-1, then the rigid
    transform relaxed -> true applied to all joints. targets ``(6,)`` or ``(N, 6)`` = (p0, p1)."""
    j = as_joints_batch(joints)
    lens = as_lengths(lengths, j.shape[0], j.shape[1])
    tg = np.broadcast_to(np.asarray(targets, dtype=np.float64), (j.shape[0], 6))
    out = np.empty(j.shape, dtype=np.float32)
    for i in range(j.shape[0]):
        p0, p1 = tg[i, :3], tg[i, 3:]
        relaxed = relaxed_segment_goal(p0, p1, j[i, 0, joint], j[i, lens[i] - 1, joint])
        r, t = goal_rigid_transform(relaxed, np.stack([p0, p1]))
        out[i] = apply_rigid(j[i], r, t)
    return out
