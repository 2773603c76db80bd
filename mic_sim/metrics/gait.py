"""Gait measures of generated motion: do the feet plant, and when they are down, do they slide?

The benchmark's skating ratio (``quality.skating_ratio``, ProgMoGen's rule) counts every frame where
a low toe moves faster than 0.5 m/s. Real walking scores 0.15-0.2 on it because a swinging toe skims
the floor at 2-4 m/s, so it cannot tell a gliding prior from a walking one. These measures can:

* **planted share**: frames where some toe (joint 10/11) is lower than 5 cm AND moves slower than
  0.3 m/s (3-D speed). Real walking: about 0.9; a prior whose feet glide: 0.1-0.3.
* **stance slide**: frames that skate by ProgMoGen's rule with a skating toe that is NOT overtaking
  the body (toe speed <= max(1.2 x pelvis ground speed, 0.5 m/s)): a foot that slides while it
  carries the body, not one that swings past it. Real walking: 0.03-0.08.
* **bone deviation**: |bone length - its median over the motion| / median, pooled over frames and
  bones (p95). The 263-d decode takes joints from the ric channels only, so nothing holds bones
  rigid but the model; real motion gives 0.
* **root / stance ratio**: the pelvis's ground speed over the ground speed of the stance toe (the
  lower one) *relative to the pelvis*. On a planted foot the body moves exactly as fast as the foot
  moves backwards under it, so real walking gives about 1; above 1 the root travels further than the
  legs step (the error is in the integrated root velocity or in strides that are too short).
* **toe lift**: the 95th percentile of the toe heights (m): do the feet leave the floor at all.

All take joints ``(N, T, 22, 3)`` (metres, y up, 20 fps) and ``lengths (N,)``; per-sample values are
NaN where a measure has no frames to average (e.g. no stance frame).
"""

from __future__ import annotations

import numpy as np

from ..constraints.base import as_joints_batch, as_lengths
from ..constraints.rules import SKATE_HEIGHT, SKATE_SPEED, SKATE_WINDOW, foot_skating_flags
from ..motion.skeleton import FEET, FPS, PARENTS, PELVIS

__all__ = [
    "PLANT_HEIGHT",
    "PLANT_SPEED",
    "OVERTAKE_FACTOR",
    "planted_share",
    "stance_slide",
    "bone_deviation",
    "root_stance_ratio",
    "toe_lift",
    "root_travel",
    "gait_measures",
    "gait_summary",
]

PLANT_HEIGHT = 0.05  # m: a toe lower than this is on the floor
PLANT_SPEED = 0.3  # m/s: ... and planted when it moves slower than this
OVERTAKE_FACTOR = 1.2  # a toe faster than 1.2 x the pelvis is swinging past the body


def _speeds(j: np.ndarray, joints, fps: float, ground: bool) -> np.ndarray:
    """(N, T-1, len(joints)) speed of the transition t -> t+1 (m/s), 3-D or ground-plane."""
    p = j[:, :, list(joints)]
    d = p[:, 1:] - p[:, :-1]
    if ground:
        d = d[..., [0, 2]]
    return fps * np.linalg.norm(d, axis=-1)


def _valid_transitions(lens: np.ndarray, t: int) -> np.ndarray:
    return np.arange(t - 1)[None, :] < (lens - 1)[:, None]


def _mean_over(flags: np.ndarray, valid: np.ndarray) -> np.ndarray:
    n = valid.sum(axis=1)
    return np.where(n > 0, (flags & valid).sum(axis=1) / np.maximum(n, 1), np.nan)


def planted_share(joints, lengths=None, fps: float = FPS, height: float = PLANT_HEIGHT,
                  speed: float = PLANT_SPEED, feet=FEET) -> np.ndarray:
    """``(N,)`` share of transitions t -> t+1 in which some toe is below ``height`` at both ends and
    moves slower than ``speed`` (3-D)."""
    j = as_joints_batch(joints)
    n, t = j.shape[:2]
    lens = as_lengths(lengths, n, t)
    if t < 2:
        return np.full(n, np.nan)
    v = _speeds(j, feet, fps, ground=False)  # (N, T-1, 2)
    y = j[:, :, list(feet), 1]
    low = (y[:, 1:] < height) & (y[:, :-1] < height)
    planted = (low & (v < speed)).any(axis=-1)
    return _mean_over(planted, _valid_transitions(lens, t))


def stance_slide(joints, lengths=None, fps: float = FPS, overtake: float = OVERTAKE_FACTOR,
                 feet=FEET) -> np.ndarray:
    """``(N,)`` share of transitions that skate by ProgMoGen's rule (toe below 5 cm, > 0.5 m/s, and
    > 0.5 m/s on a 5-frame average) with a skating toe no faster than max(overtake x pelvis ground
    speed, 0.5 m/s)."""
    j = as_joints_batch(joints)
    n, t = j.shape[:2]
    lens = as_lengths(lengths, n, t)
    if t < 2:
        return np.full(n, np.nan)
    valid = _valid_transitions(lens, t)
    v_toe = _speeds(j, feet, fps, ground=True)  # (N, T-1, 2)
    v_root = _speeds(j, (PELVIS,), fps, ground=True)[..., 0]  # (N, T-1)
    limit = np.maximum(overtake * v_root, SKATE_SPEED)[..., None]
    per_foot = np.stack(
        [foot_skating_flags(j, lens, feet=(f,), fps=fps, height=SKATE_HEIGHT, speed=SKATE_SPEED,
                            window=SKATE_WINDOW) for f in feet], axis=-1)  # (N, T-1, 2)
    sliding = (per_foot & (v_toe <= limit)).any(axis=-1)
    return _mean_over(sliding, valid)


def bone_deviation(joints, lengths=None, q: float = 95.0) -> np.ndarray:
    """``(N,)`` percentile ``q`` of |bone - median bone| / median bone over valid frames and the 21
    bones of each motion."""
    j = as_joints_batch(joints)
    n, t = j.shape[:2]
    lens = as_lengths(lengths, n, t)
    par = np.asarray(PARENTS[1:])
    bones = np.linalg.norm(j[:, :, 1:] - j[:, :, par], axis=-1)  # (N, T, 21)
    out = np.empty(n)
    for k in range(n):
        b = bones[k, : lens[k]]
        med = np.median(b, axis=0)
        rel = np.abs(b - med) / np.maximum(med, 1e-6)
        out[k] = np.percentile(rel, q)
    return out


def root_stance_ratio(joints, lengths=None, fps: float = FPS, feet=FEET,
                      height: float = PLANT_HEIGHT) -> np.ndarray:
    """``(N,)`` mean pelvis ground speed / mean ground speed of the lower toe relative to the pelvis,
    over the transitions where that toe is below ``height``; NaN where there are none or the toe
    does not move relative to the pelvis."""
    j = as_joints_batch(joints)
    n, t = j.shape[:2]
    lens = as_lengths(lengths, n, t)
    if t < 2:
        return np.full(n, np.nan)
    valid = _valid_transitions(lens, t)
    toes = j[:, :, list(feet)]
    lower = np.argmin(toes[:, :-1, :, 1], axis=-1)  # (N, T-1) the stance toe at t
    rel = toes - j[:, :, PELVIS : PELVIS + 1]
    d_rel = rel[:, 1:] - rel[:, :-1]  # (N, T-1, 2, 3)
    d_rel = np.take_along_axis(d_rel, lower[..., None, None], axis=2)[:, :, 0]
    v_rel = fps * np.linalg.norm(d_rel[..., [0, 2]], axis=-1)
    v_root = _speeds(j, (PELVIS,), fps, ground=True)[..., 0]
    y_low = np.take_along_axis(toes[:, :-1, :, 1], lower[..., None], axis=2)[..., 0]
    sel = valid & (y_low < height)
    out = np.full(n, np.nan)
    for k in range(n):
        s = sel[k]
        if s.sum() == 0:
            continue
        denom = v_rel[k, s].mean()
        if denom > 1e-6:
            out[k] = v_root[k, s].mean() / denom
    return out


def toe_lift(joints, lengths=None, q: float = 95.0, feet=FEET) -> np.ndarray:
    """``(N,)`` percentile ``q`` of both toes' heights over the valid frames (m)."""
    j = as_joints_batch(joints)
    n, t = j.shape[:2]
    lens = as_lengths(lengths, n, t)
    return np.array([np.percentile(j[k, : lens[k], list(feet), 1], q) for k in range(n)])


def root_travel(joints, lengths=None) -> np.ndarray:
    """``(N,)`` ground-plane path length of the pelvis (m)."""
    j = as_joints_batch(joints)
    n, t = j.shape[:2]
    lens = as_lengths(lengths, n, t)
    if t < 2:
        return np.zeros(n)
    step = np.linalg.norm(np.diff(j[:, :, PELVIS, :][..., [0, 2]], axis=1), axis=-1)
    return np.where(_valid_transitions(lens, t), step, 0.0).sum(axis=1)


def gait_measures(joints, lengths=None, fps: float = FPS) -> dict[str, np.ndarray]:
    """Every per-sample measure of this module, plus the benchmark's skating ratio."""
    from .quality import skating_ratio

    j = as_joints_batch(joints)
    lens = as_lengths(lengths, j.shape[0], j.shape[1])
    return {
        "planted_share": planted_share(j, lens, fps),
        "stance_slide": stance_slide(j, lens, fps),
        "skating_ratio": skating_ratio(j, lens),
        "bone_dev_p95": bone_deviation(j, lens),
        "root_stance_ratio": root_stance_ratio(j, lens, fps),
        "toe_lift_p95": toe_lift(j, lens),
        "root_speed": root_travel(j, lens) / np.maximum(lens - 1, 1) * fps,
    }


def gait_summary(joints, lengths=None, fps: float = FPS) -> dict[str, float]:
    """Means over the samples of :func:`gait_measures` (NaN samples left out)."""
    out = {}
    for k, v in gait_measures(joints, lengths, fps).items():
        v = np.asarray(v, dtype=np.float64)
        out[k] = float(np.nanmean(v)) if np.isfinite(v).any() else float("nan")
    return out
