"""T2M-style generative metrics on embeddings (spec MDM-HUMANML3D-REFERENCE §3.3).

Same definitions as Guo et al.'s ``utils/metrics.py`` / MDM ``eval_humanml.py``: R-precision top-1/2/3
in batches of 32 with ``drop_last`` (1-of-32 retrieval by Euclidean distance), matching score (mean
distance of matched pairs), FID with SciPy ``sqrtm`` (1e-6 diagonal offset when not finite, imaginary
part dropped within atol 1e-3), diversity over 300 random pairs. Absolute values are specific to our own
evaluator's embedding space.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy import linalg

R_PRECISION_BATCH = 32
DIVERSITY_TIMES = 300


def euclidean_distance_matrix(a, b) -> np.ndarray:
    """``(N1, N2)`` pairwise Euclidean distances between rows of ``a (N1, D)`` and ``b (N2, D)``."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    d1 = -2 * a @ b.T
    d2 = np.sum(a**2, axis=1, keepdims=True)
    d3 = np.sum(b**2, axis=1)
    return np.sqrt(np.maximum(d1 + d2 + d3, 0.0))


def calculate_top_k(dist: np.ndarray, top_k: int = 3) -> np.ndarray:
    """``(N, top_k)`` bool: is row i's own column i among its k nearest (cumulative over k)."""
    order = np.argsort(dist, axis=1, kind="stable")
    gt = np.arange(dist.shape[0])[:, None]
    hits = order[:, :top_k] == gt
    return np.cumsum(hits, axis=1) > 0


def r_precision(text_emb, motion_emb, rng: np.random.Generator | None = None,
                batch_size: int = R_PRECISION_BATCH, top_k: int = 3) -> tuple[np.ndarray, float]:
    """(R-precision top-1..k ``(k,)``, matching score) over shuffled batches of 32 with drop_last.

    Pairs (text_emb[i], motion_emb[i]) are matched. ``rng`` shuffles the pairs into batches (no
    shuffle when None). Raises if fewer than ``batch_size`` pairs.
    """
    t, m = np.asarray(text_emb, dtype=np.float64), np.asarray(motion_emb, dtype=np.float64)
    if t.shape != m.shape or t.ndim != 2:
        raise ValueError(f"r_precision: text {t.shape} and motion {m.shape} embeddings must match (N, D)")
    n = t.shape[0]
    if n < batch_size:
        raise ValueError(f"r_precision: need at least {batch_size} pairs, got {n}")
    idx = rng.permutation(n) if rng is not None else np.arange(n)
    nb = n // batch_size
    hits = np.zeros(top_k)
    match = 0.0
    for b in range(nb):
        sel = idx[b * batch_size:(b + 1) * batch_size]
        dist = euclidean_distance_matrix(t[sel], m[sel])
        match += np.trace(dist)
        hits += calculate_top_k(dist, top_k).sum(axis=0)
    count = nb * batch_size
    return hits / count, float(match / count)


def activation_statistics(emb) -> tuple[np.ndarray, np.ndarray]:
    """(mean ``(D,)``, covariance ``(D, D)``, variables in columns)."""
    e = np.asarray(emb, dtype=np.float64)
    if e.ndim != 2 or e.shape[0] < 2:
        raise ValueError(f"activation_statistics: need (N>=2, D) embeddings, got {e.shape}")
    return e.mean(axis=0), np.cov(e, rowvar=False)


def frechet_distance(mu1, sigma1, mu2, sigma2, eps: float = 1e-6) -> float:
    """||mu1 - mu2||^2 + Tr(S1 + S2 - 2 sqrtm(S1 S2)) (T2M ``calculate_frechet_distance``)."""
    mu1, mu2 = np.atleast_1d(mu1), np.atleast_1d(mu2)
    sigma1, sigma2 = np.atleast_2d(sigma1), np.atleast_2d(sigma2)
    if mu1.shape != mu2.shape or sigma1.shape != sigma2.shape:
        raise ValueError("frechet_distance: mean / covariance shapes differ")
    diff = mu1 - mu2
    with warnings.catch_warnings():  # singular products are handled below, as T2M does
        warnings.simplefilter("ignore", linalg.LinAlgWarning)
        covmean = linalg.sqrtm(sigma1.dot(sigma2))
        if not np.isfinite(covmean).all():
            offset = np.eye(sigma1.shape[0]) * eps
            covmean = linalg.sqrtm((sigma1 + offset).dot(sigma2 + offset))
    if np.iscomplexobj(covmean):
        if not np.allclose(np.diagonal(covmean).imag, 0, atol=1e-3):
            raise ValueError(f"frechet_distance: imaginary component {np.max(np.abs(covmean.imag))}")
        covmean = covmean.real
    return float(diff.dot(diff) + np.trace(sigma1) + np.trace(sigma2) - 2 * np.trace(covmean))


def fid(emb_a, emb_b) -> float:
    """FID between two embedding sets ``(N, D)``."""
    return frechet_distance(*activation_statistics(emb_a), *activation_statistics(emb_b))


def diversity(emb, rng: np.random.Generator, times: int = DIVERSITY_TIMES) -> float:
    """Mean distance between ``times`` random pairs: two index draws, each without replacement."""
    e = np.asarray(emb, dtype=np.float64)
    if e.ndim != 2 or e.shape[0] < times:
        raise ValueError(f"diversity: need at least {times} embeddings, got {e.shape[0] if e.ndim else 0}")
    first = rng.choice(e.shape[0], times, replace=False)
    second = rng.choice(e.shape[0], times, replace=False)
    return float(np.linalg.norm(e[first] - e[second], axis=1).mean())
