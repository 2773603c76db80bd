"""Motion-quality and constraint metrics, exactly as the reference computes them.

Spec BENCHMARK-REFERENCE §3: foot-skating ratio (§3.1, ProgMoGen ``eval/metrics.py`` = DNO
``calculate_skating_ratio``), max acceleration (§3.2, ``get_jittor_stat`` order 2 "max", in m/frame^2,
no fps scaling), C.Err / unsuccess rate / pass rate (§3.3-3.5). All take joints ``(N, T, 22, 3)`` with
``lengths (N,)`` (valid frames) and are vectorised over the batch.
"""

from __future__ import annotations

import numpy as np

from ..constraints.base import as_joints_batch, as_lengths
from ..constraints.rules import foot_skating_ratio


def skating_ratio(joints, lengths=None) -> np.ndarray:
    """``(N,)`` per-sample foot-skating ratio sum_t skate[t] / (L-1), rounded to 4 decimals (§3.1).

    The reported benchmark value is the mean of these.
    """
    return np.round(foot_skating_ratio(joints, lengths), 4)


def max_acceleration(joints, lengths=None) -> np.ndarray:
    """``(N,)`` max over t < L-2 and joints of ||x[t+2] - 2 x[t+1] + x[t]|| (m/frame^2, §3.2).

    Uses only the first L frames of each motion; 0 for L < 3 (no second difference). Multiply by
    400 (= 20^2) for m/s^2.
    """
    j = as_joints_batch(joints)
    n, t = j.shape[:2]
    lens = as_lengths(lengths, n, t)
    if t < 3:
        return np.zeros(n)
    acc = np.linalg.norm(j[:, 2:] - 2 * j[:, 1:-1] + j[:, :-2], axis=-1)  # (N, T-2, 22)
    valid = np.arange(t - 2)[None, :] < (lens - 2)[:, None]
    return np.where(valid[..., None], acc, 0.0).max(axis=(1, 2))


def unsuccess_rate(success) -> float:
    """1 - mean(success) (§3.4)."""
    s = np.asarray(success, dtype=bool)
    if s.size == 0:
        raise ValueError("unsuccess_rate: no samples")
    return float(1.0 - s.mean())


def pass_rate(passed) -> float:
    """Fraction of motions that pass: simulation check passed AND the task succeeds on the tracked
    motion (combine the two per sample before calling)."""
    p = np.asarray(passed, dtype=bool)
    if p.size == 0:
        raise ValueError("pass_rate: no samples")
    return float(p.mean())


def constraint_error(errors) -> float:
    """Mean of per-sample C.Err values (§3.3); inf if any sample's error is not finite."""
    e = np.asarray(errors, dtype=np.float64)
    if e.size == 0:
        raise ValueError("constraint_error: no samples")
    return float(e.mean()) if np.isfinite(e).all() else float("inf")


def quality_summary(joints, lengths=None) -> dict[str, float]:
    """{'skating': mean skating ratio, 'max_acc': mean max acceleration} over the batch."""
    return {"skating": float(skating_ratio(joints, lengths).mean()),
            "max_acc": float(max_acceleration(joints, lengths).mean())}
