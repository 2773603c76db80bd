"""Intervals and paired tests of the reports (mic_sim.bench.stats): closed forms, and on a tiny grid."""

from __future__ import annotations

import math

import numpy as np
import pytest
import test_bench_fakes as fakes
from scipy import stats as sps

from mic_sim.bench import analysis, report, stats
from mic_sim.bench.grid import BenchConfig
from mic_sim.bench.runner import run_bench
from mic_sim.bench.store import ResultStore

Z = stats.Z95


def wilson_closed_form(k: int, n: int) -> tuple[float, float]:
    """The textbook form: (k + z^2/2 -+ z sqrt(k (n - k) / n + z^2 / 4)) / (n + z^2)."""
    root = Z * math.sqrt(k * (n - k) / n + Z * Z / 4)
    return ((k + Z * Z / 2 - root) / (n + Z * Z), (k + Z * Z / 2 + root) / (n + Z * Z))


@pytest.mark.parametrize("k,n", [(0, 8), (1, 8), (3, 6), (4, 4), (5, 32), (16, 32), (81, 263)])
def test_wilson_matches_the_closed_form(k, n):
    lo, hi = stats.wilson_interval(k, n)
    want = wilson_closed_form(k, n)
    assert lo == pytest.approx(max(want[0], 0.0), abs=1e-12)
    assert hi == pytest.approx(min(want[1], 1.0), abs=1e-12)
    assert 0.0 <= lo <= k / n <= hi <= 1.0


def test_wilson_edge_cases():
    # 0 of n: [0, z^2 / (n + z^2)]; n of n: [n / (n + z^2), 1]
    assert stats.wilson_interval(0, 8) == (0.0, pytest.approx(Z * Z / (8 + Z * Z)))
    assert stats.wilson_interval(8, 8) == (pytest.approx(8 / (8 + Z * Z)), 1.0)
    assert stats.wilson_interval(0, 8)[1] == pytest.approx(0.3244, abs=1e-4)
    assert all(math.isnan(v) for v in stats.wilson_interval(0, 0))
    with pytest.raises(ValueError):
        stats.wilson_interval(5, 4)


def test_bootstrap_is_fixed_by_its_seed_and_covers_the_mean():
    x = np.random.default_rng(1).normal(2.0, 1.0, size=40)
    a, b = stats.bootstrap_mean_ci(x, seed=3), stats.bootstrap_mean_ci(x, seed=3)
    assert a == b and a != stats.bootstrap_mean_ci(x, seed=4)
    lo, hi = a
    assert lo < x.mean() < hi
    # close to the normal-theory interval for a mean of 40 normal draws
    se = x.std(ddof=1) / math.sqrt(len(x))
    assert lo == pytest.approx(x.mean() - Z * se, abs=0.35 * se) and hi == pytest.approx(x.mean() + Z * se,
                                                                                             abs=0.35 * se)
    # the percentile rule on the seed's own resamples, written out
    rng = np.random.default_rng(3)
    means = x[rng.integers(0, len(x), size=(stats.N_BOOT, len(x)))].mean(axis=1)
    assert a == pytest.approx(tuple(np.quantile(means, [0.025, 0.975])), rel=1e-12)
    assert stats.bootstrap_mean_ci([0.5, 0.5, 0.5]) == (0.5, 0.5)
    assert all(math.isnan(v) for v in stats.bootstrap_mean_ci([1.0]))
    assert stats.bootstrap_mean_ci([1.0, np.nan, 3.0], seed=0) == stats.bootstrap_mean_ci([1.0, 3.0], seed=0)


def test_sign_flip_test_exact_values():
    # every difference of one sign: only the all-same and all-flipped assignments reach |mean|: 2 / 2^n
    assert stats.sign_flip_test([0.3, 0.1, 0.2, 0.5, 0.4, 0.2]) == pytest.approx(2 / 64)
    assert stats.sign_flip_test([1.0, -1.0]) == 1.0
    assert stats.sign_flip_test([0.0, 0.0]) == 1.0
    # d = (1, 2, 3): |mean(s d)| >= 2 only for s = +-(1, 1, 1): p = 2 / 8
    assert stats.sign_flip_test([1.0, 2.0, 3.0]) == pytest.approx(0.25)
    # Monte Carlo above the exact limit: close to the exact value, fixed by its seed
    d = np.random.default_rng(0).normal(0.4, 1.0, size=12)
    exact = stats.sign_flip_test(d)
    mc = stats.sign_flip_test(d, exact_max=4, n_mc=40000, seed=1)
    assert mc == stats.sign_flip_test(d, exact_max=4, n_mc=40000, seed=1)
    assert mc == pytest.approx(exact, abs=0.01)


def test_mcnemar_is_the_exact_binomial_test_on_discordant_pairs():
    a = np.array([1, 1, 1, 1, 1, 0, 1, 0], bool)
    b = np.array([0, 0, 0, 0, 1, 0, 1, 1], bool)  # n10 = 4, n01 = 1
    assert stats.mcnemar_exact(a, b) == pytest.approx(sps.binomtest(4, 5, 0.5).pvalue)
    assert stats.mcnemar_exact(a, b) == pytest.approx(2 * (1 + 5) / 32)
    assert stats.mcnemar_exact(a, a) == 1.0
    assert stats.mcnemar_exact(np.ones(6, bool), np.zeros(6, bool)) == pytest.approx(2 / 64)


def test_paired_comparison_drops_incomplete_pairs():
    c = stats.paired_comparison([0.1, 0.2, np.nan, 0.4], [0.2, 0.4, 0.1, np.nan], binary=False, seed=0)
    assert c["n"] == 2 and c["diff"] == pytest.approx(-0.15) and c["test"] == "sign-flip"
    assert c["p"] == pytest.approx(0.5)  # 2 of 4 sign assignments reach |mean|
    r = stats.paired_comparison([1, 1, 0], [0, 0, 0], binary=True)
    assert r["test"] == "exact McNemar" and r["p"] == pytest.approx(0.5) and r["diff"] == pytest.approx(2 / 3)


def test_tiny_grid_intervals_are_the_closed_forms_of_the_stored_cells(tmp_path):
    """Table rows on a tiny fake grid: Wilson intervals equal the closed form of the stored cells' counts,
    bootstrap intervals equal the seeded bootstrap of their values, and the seed fixes them."""
    cfg = BenchConfig(tables=("table3",), samples=6)
    store = ResultStore(tmp_path / "r")
    run_bench(cfg, fakes.bench_cell, store, executor="serial", progress=False)
    rows = report.select_cells(store.dataframe(), cfg)
    t = report.build_tables(store, cfg)["table3"].data.set_index("method")
    for method in ("mic", "baseline_b", "warm_start"):
        mine = rows[rows["method"] == method].sort_values("sample")
        passed = int((mine["sim_passed"] & mine["success"]).sum())
        lo, hi = wilson_closed_form(passed, len(mine))
        assert t.loc[method, "pass_lo"] == pytest.approx(max(lo, 0.0), abs=1e-12)
        assert t.loc[method, "pass_hi"] == pytest.approx(min(hi, 1.0), abs=1e-12)
        k = int((~mine["success"].astype(bool)).sum())
        assert (t.loc[method, "unsucc_lo"], t.loc[method, "unsucc_hi"]) == stats.wilson_interval(k, len(mine))
        seed = stats.stream_seed(analysis.BOOTSTRAP_SEED, "HSI-2", method, "c_err")
        assert (t.loc[method, "c_err_lo"], t.loc[method, "c_err_hi"]) == stats.bootstrap_mean_ci(
            mine["c_err"].to_numpy(), seed=seed)
    again = report.build_tables(store, cfg)["table3"].data
    assert report.tables_equal({"a": report.build_tables(store, cfg)["table3"]},
                               {"a": report.build_tables(store, cfg)["table3"]})
    other = report.aggregate(rows, report.table_specs(["table3"])[0], cfg, seed=1)
    assert not np.allclose(other["c_err_lo"], again["c_err_lo"])  # another seed, another bootstrap
    np.testing.assert_array_equal(other["pass_lo"], again["pass_lo"])  # Wilson has no seed
