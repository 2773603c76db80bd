"""FID, diversity, R-precision and matching score on hand-built embeddings."""

import numpy as np
import pytest

from mic_sim.metrics import (
    calculate_top_k,
    diversity,
    euclidean_distance_matrix,
    fid,
    frechet_distance,
    r_precision,
)


def test_distance_matrix_and_top_k():
    a = np.array([[0.0, 0.0], [3.0, 4.0]])
    b = np.array([[0.0, 0.0], [0.0, 1.0], [3.0, 0.0]])
    np.testing.assert_allclose(euclidean_distance_matrix(a, b), [[0, 1, 3], [5, np.sqrt(18), 4]])
    dist = np.array([[0.1, 0.5, 0.9], [0.2, 0.8, 0.1], [0.0, 0.3, 0.4]])
    # row 0: own at rank 1; row 1: own (0.8) at rank 3; row 2: own (0.4) at rank 3
    np.testing.assert_array_equal(calculate_top_k(dist, 3), [[1, 1, 1], [0, 0, 1], [0, 0, 1]])


def test_r_precision_perfect_and_batched_drop_last():
    rng = np.random.default_rng(0)
    m = rng.normal(size=(70, 8)) * 10
    t = m + 0.01  # each text right next to its motion
    top, match = r_precision(t, m, rng=np.random.default_rng(1))
    np.testing.assert_allclose(top, [1, 1, 1])
    assert match == pytest.approx(0.01 * np.sqrt(8))
    # 70 pairs -> 2 batches of 32, the last 6 dropped: make the last 6 wrong, no shuffle -> still perfect
    t2 = t.copy()
    t2[64:] = -t2[64:]
    top2, _ = r_precision(t2, m)
    np.testing.assert_allclose(top2, [1, 1, 1])
    with pytest.raises(ValueError, match="at least 32"):
        r_precision(t[:31], m[:31])


def test_r_precision_hand_counted_ranks():
    # 32 motions on a line at x = i; text i sits at x = i + 0.6 (next nearest is motion i+1 at 0.4):
    # text i's own motion is 2nd nearest for i < 31, and 1st for i = 31 (no motion 32)
    m = np.zeros((32, 2))
    m[:, 0] = np.arange(32)
    t = m.copy()
    t[:, 0] += 0.6
    top, match = r_precision(t, m)
    np.testing.assert_allclose(top, [1 / 32, 1, 1])
    assert match == pytest.approx(0.6)


def test_fid_hand_values():
    # 1-D Gaussians: FID = (mu1 - mu2)^2 + s1 + s2 - 2 sqrt(s1 s2)
    assert frechet_distance(np.array([1.0]), np.array([[4.0]]), np.array([3.0]), np.array([[1.0]])) == \
        pytest.approx(4 + 4 + 1 - 2 * 2)
    rng = np.random.default_rng(0)
    a = rng.normal(size=(5000, 3))
    assert fid(a, a) == pytest.approx(0.0, abs=1e-8)
    shift = np.array([1.0, 0.0, 0.0])
    b = a * 2 + shift  # cov(b) = 4 cov(a): Tr(S + 4S - 2 * 2S) = Tr(S); mean(b) - mean(a) = mean(a) + shift
    want = np.sum((a.mean(0) + shift) ** 2) + np.trace(np.cov(a, rowvar=False))
    assert fid(a, b) == pytest.approx(want, rel=1e-9)
    assert want == pytest.approx(4.0, abs=0.01)


def test_fid_singular_covariance_uses_offset():
    a = np.zeros((10, 3))
    a[:, 0] = np.arange(10)  # rank-1 covariance
    assert np.isfinite(fid(a, a + 1.0))
    assert fid(a, a + 1.0) == pytest.approx(3.0, abs=1e-3)


def test_diversity_hand_value_and_errors():
    # half the points at 0, half at 1 in one dim: pairs drawn without replacement from all 600
    e = np.zeros((600, 1))
    e[300:] = 1.0
    d = diversity(e, np.random.default_rng(0))
    assert 0.3 < d < 0.7  # expected 0.5 for random pairs
    same = np.ones((300, 4))
    assert diversity(same, np.random.default_rng(0)) == 0.0
    line = np.arange(300, dtype=float)[:, None]
    # with exactly 300 points both draws are permutations: the mean |i - j| of two permutations
    rng = np.random.default_rng(3)
    r2 = np.random.default_rng(3)
    f, s = r2.choice(300, 300, replace=False), r2.choice(300, 300, replace=False)
    assert diversity(line, rng) == pytest.approx(np.abs(f - s).mean())
    with pytest.raises(ValueError):
        diversity(line[:299], rng)
