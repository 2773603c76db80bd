"""Uncertainty of the benchmark's numbers: intervals for rates and means, paired tests on shared samples.

Every row of a table is a handful of motions (4-8 on the CPU protocol), so every number comes with an
interval, and MIC is compared with every other row on the *same* samples (the samples share seeds,
prompts, lengths and targets across rows, so the comparison is paired):

- a rate (Unsucc., Pass, Pass (tracked)) gets the 95 % **Wilson score interval** (:func:`wilson_interval`);
- a mean (Skating, Max Acc., C.Err., root travel, text match) gets a 95 % **percentile bootstrap
  interval** of the mean with a fixed seed (:func:`bootstrap_mean_ci`);
- a paired difference (MIC - other row, per sample) gets a paired percentile bootstrap interval of the
  mean difference and a p-value: the **exact McNemar test** for a 0/1 outcome (:func:`mcnemar_exact`)
  and the **paired sign-flip permutation test** of the mean difference for a continuous one
  (:func:`sign_flip_test`; exact over all 2^n sign assignments up to n = 16).

Seeds: every interval takes ``seed`` and the parts that name what it is of (task, row, metric) through
:func:`stream_seed`, so a number does not depend on which other numbers were computed before it.
"""

from __future__ import annotations

import itertools
import math
import zlib
from collections.abc import Sequence

import numpy as np

__all__ = [
    "Z95",
    "stream_seed",
    "wilson_interval",
    "bootstrap_mean_ci",
    "paired_bootstrap_ci",
    "sign_flip_test",
    "mcnemar_exact",
    "paired_comparison",
]

Z95 = 1.959963984540054  # the standard normal's 97.5 % quantile
N_BOOT = 2000
EXACT_SIGN_FLIPS = 16  # enumerate all 2^n sign flips up to this n (65,536), Monte Carlo above


def stream_seed(seed: int, *parts) -> int:
    """An integer seed for the random stream of ``parts`` (e.g. task, method, metric) under ``seed``:
    stable across processes and Python versions (CRC-32 of the parts' text)."""
    text = "|".join(str(p) for p in (int(seed), *parts))
    return zlib.crc32(text.encode())


def wilson_interval(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion with ``k`` successes in ``n`` trials.

    With p = k / n: centre = (p + z^2 / (2n)) / (1 + z^2 / n) and half-width
    = z / (1 + z^2 / n) * sqrt(p (1 - p) / n + z^2 / (4 n^2)); z = 1.96 gives 95 %. Unlike the normal
    (Wald) interval it stays inside [0, 1] and is not empty at k = 0 or k = n (0 of 8: [0, 0.324]).
    (nan, nan) when n = 0.
    """
    k, n = int(k), int(n)
    if n <= 0:
        return (math.nan, math.nan)
    if not 0 <= k <= n:
        raise ValueError(f"need 0 <= k <= n, got k = {k}, n = {n}")
    p = k / n
    z2 = z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    # exact ends where the closed form rounds (k = 0 gives lo = 0, k = n gives hi = 1)
    lo = 0.0 if k == 0 else max(0.0, centre - half)
    hi = 1.0 if k == n else min(1.0, centre + half)
    return (lo, hi)


def _clean(x) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64).ravel()
    return a[np.isfinite(a)]


def bootstrap_mean_ci(x: Sequence[float], level: float = 0.95, n_boot: int = N_BOOT,
                      seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of ``x`` (non-finite values dropped).

    ``n_boot`` resamples of size n with replacement (``numpy.random.default_rng(seed)``), the mean of
    each, and the (1 - level) / 2 and (1 + level) / 2 quantiles of those means. The same ``seed`` gives
    the same interval. (nan, nan) for fewer than 2 values: one motion says nothing about its spread.
    """
    a = _clean(x)
    if len(a) < 2:
        return (math.nan, math.nan)
    if np.all(a == a[0]):
        return (float(a[0]), float(a[0]))
    rng = np.random.default_rng(seed)
    means = a[rng.integers(0, len(a), size=(int(n_boot), len(a)))].mean(axis=1)
    lo, hi = np.quantile(means, [(1 - level) / 2, (1 + level) / 2])
    return (float(lo), float(hi))


def paired_bootstrap_ci(a: Sequence[float], b: Sequence[float], level: float = 0.95, n_boot: int = N_BOOT,
                        seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap interval of mean(a - b) over pairs (a_i, b_i) resampled together (pairs with
    a non-finite member dropped)."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if a.shape != b.shape:
        raise ValueError(f"paired samples differ in shape: {a.shape} vs {b.shape}")
    return bootstrap_mean_ci(a - b, level, n_boot, seed)


def sign_flip_test(d: Sequence[float], n_mc: int = 20000, seed: int = 0,
                   exact_max: int = EXACT_SIGN_FLIPS) -> float:
    """Two-sided p-value of the paired sign-flip (randomisation) test that mean(d) = 0.

    Under the null each paired difference d_i is as likely to be +|d_i| as -|d_i|, so p = the share of
    sign assignments s in {-1, +1}^n with |mean(s d)| >= |mean(d)|. Exact over all 2^n assignments for
    n <= ``exact_max`` (the smallest possible p is then 2 / 2^n: 0.031 at n = 6); above, ``n_mc`` random
    assignments with p = (1 + hits) / (1 + n_mc). 1.0 when every difference is 0 or there are none.
    """
    x = _clean(d)
    n = len(x)
    if n == 0 or np.all(x == 0):
        return 1.0
    obs = abs(x.mean())
    tol = 1e-12 * max(1.0, float(np.abs(x).max()))
    if n <= exact_max:
        signs = np.array(list(itertools.product((1.0, -1.0), repeat=n)))
        stats = np.abs(signs @ x) / n
        return float(np.mean(stats >= obs - tol))
    rng = np.random.default_rng(seed)
    signs = rng.choice((-1.0, 1.0), size=(int(n_mc), n))
    hits = int(np.sum(np.abs(signs @ x) / n >= obs - tol))
    return float((1 + hits) / (1 + n_mc))


def mcnemar_exact(a: Sequence[bool], b: Sequence[bool]) -> float:
    """Two-sided exact McNemar p-value for paired 0/1 outcomes ``a`` and ``b`` (same samples).

    Only discordant pairs carry information: n10 = #(a = 1, b = 0), n01 = #(a = 0, b = 1). Under the
    null both kinds are equally likely, so n10 ~ Binomial(n10 + n01, 1/2) and
    p = min(1, 2 P(X <= min(n10, n01))). 1.0 without discordant pairs.
    """
    a, b = np.asarray(a, bool).ravel(), np.asarray(b, bool).ravel()
    if a.shape != b.shape:
        raise ValueError(f"paired samples differ in shape: {a.shape} vs {b.shape}")
    n10, n01 = int(np.sum(a & ~b)), int(np.sum(~a & b))
    m = n10 + n01
    if m == 0:
        return 1.0
    tail = sum(math.comb(m, i) for i in range(min(n10, n01) + 1)) / 2.0**m
    return float(min(1.0, 2.0 * tail))


def paired_comparison(a: Sequence[float], b: Sequence[float], binary: bool, seed: int = 0) -> dict:
    """MIC-style paired comparison of two rows on the same samples: ``a`` and ``b`` per sample.

    Returns n (pairs with both values finite), mean_a, mean_b, diff = mean(a - b), its paired bootstrap
    95 % interval (lo, hi), p and the test's name ("exact McNemar" for ``binary``, else "sign-flip").
    """
    a, b = np.asarray(a, np.float64).ravel(), np.asarray(b, np.float64).ravel()
    keep = np.isfinite(a) & np.isfinite(b)
    a, b = a[keep], b[keep]
    n = len(a)
    out = {"n": n, "mean_a": float(a.mean()) if n else math.nan, "mean_b": float(b.mean()) if n else math.nan,
           "diff": float((a - b).mean()) if n else math.nan}
    out["lo"], out["hi"] = paired_bootstrap_ci(a, b, seed=seed)
    if binary:
        out["p"], out["test"] = (mcnemar_exact(a > 0.5, b > 0.5) if n else math.nan), "exact McNemar"
    else:
        out["p"], out["test"] = (sign_flip_test(a - b, seed=seed) if n else math.nan), "sign-flip"
    return out
