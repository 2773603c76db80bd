"""Rule evaluations on joints (numpy, vectorised over a batch with lengths).

``foot_skating_flags`` is the reference foot-skating rule (spec BENCHMARK-REFERENCE §3.1, ProgMoGen
``eval/metrics.py`` = DNO ``calculate_skating_ratio``); ``mic_sim.metrics`` reports its ratio, and
:class:`~mic_sim.constraints.criteria.FootSkatingCriterion` uses it as a criterion.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import uniform_filter1d

from ..motion.skeleton import FEET, FPS, PELVIS
from .base import as_joints_batch, as_lengths

SKATE_HEIGHT = 0.05  # m, absolute foot height (floor at y = 0)
SKATE_SPEED = 0.5  # m/s
SKATE_WINDOW = 5  # frames, centred moving average with zero padding


def foot_skating_flags(joints, lengths=None, feet=FEET, fps: float = FPS, height: float = SKATE_HEIGHT,
                       speed: float = SKATE_SPEED, window: int = SKATE_WINDOW) -> np.ndarray:
    """``(N, T-1)`` bool: transition t -> t+1 skates (either foot); False past L-1 transitions.

    Per foot: v[t] = fps * ||(x, z)[t+1] - (x, z)[t]||; vbar = uniform_filter1d(v, 5, mode='constant')
    over the valid range (zeros outside it); contact[t] = y[t] < 0.05 and y[t+1] < 0.05;
    skate = contact and v > 0.5 and vbar > 0.5; OR over the feet.
    """
    j = as_joints_batch(joints)
    n, t = j.shape[:2]
    lens = as_lengths(lengths, n, t)
    if t < 2:
        return np.zeros((n, 0), dtype=bool)
    valid = np.arange(t - 1)[None, :] < (lens - 1)[:, None]  # (N, T-1)
    p = j[:, :, list(feet)]  # (N, T, F, 3)
    v = fps * np.linalg.norm(p[:, 1:, :, [0, 2]] - p[:, :-1, :, [0, 2]], axis=-1)  # (N, T-1, F)
    v = np.where(valid[..., None], v, 0.0)  # zeros past the valid range, as per-sample filtering has
    vbar = uniform_filter1d(v, size=window, axis=1, mode="constant", cval=0.0, origin=0)
    y = p[..., 1]
    contact = (y[:, :-1] < height) & (y[:, 1:] < height)
    skate = contact & (v > speed) & (vbar > speed)
    return skate.any(axis=-1) & valid


def foot_skating_ratio(joints, lengths=None, **kwargs) -> np.ndarray:
    """``(N,)`` per-sample skating ratio sum_t skate[t] / (L - 1), unrounded (0 when L < 2)."""
    j = as_joints_batch(joints)
    lens = as_lengths(lengths, j.shape[0], j.shape[1])
    flags = foot_skating_flags(j, lens, **kwargs)
    return np.where(lens > 1, flags.sum(axis=1) / np.maximum(lens - 1, 1), 0.0)


def zone_inside(joints, center, radius: float, joint: int = PELVIS) -> np.ndarray:
    """``(N, T)`` bool: the joint's ground projection (x, z) is inside the disc (strictly)."""
    j = as_joints_batch(joints)
    d = np.linalg.norm(j[:, :, joint, [0, 2]] - np.asarray(center, dtype=np.float64)[None, None], axis=-1)
    return d < radius


def zone_entries(joints, lengths, center, radius: float, joint: int = PELVIS) -> np.ndarray:
    """``(N,)`` number of times the joint enters the zone within the first L frames.

    Being inside on frame 0 counts as one entry; afterwards every outside -> inside step counts.
    """
    j = as_joints_batch(joints)
    lens = as_lengths(lengths, j.shape[0], j.shape[1])
    inside = zone_inside(j, center, radius, joint)
    valid = np.arange(j.shape[1])[None, :] < lens[:, None]
    inside &= valid
    steps = inside[:, 1:] & ~inside[:, :-1]
    return inside[:, 0].astype(np.int64) + steps.sum(axis=1)
