"""Tests of FeatureStats (HumanML3D group std)."""

import numpy as np
import pytest
import torch

from mic_sim.motion import FEATURE_SLICES, FeatureStats


def test_group_std_and_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    clips = [rng.normal(loc=1.0, scale=rng.uniform(0.1, 2.0, 263), size=(n, 263)) for n in (30, 50)]
    clips[1][:, 259:263] = 1.0  # a constant group: std 0 must be guarded
    bad = np.full((5, 263), np.nan)
    st = FeatureStats.from_features(clips + [bad])
    data = np.concatenate(clips)
    np.testing.assert_allclose(st.mean, data.mean(0), rtol=1e-5, atol=1e-6)
    raw_std = data.std(0)
    for name, sl in FEATURE_SLICES.items():
        assert np.allclose(st.std[sl], st.std[sl][0]), name
        if name != "foot":
            np.testing.assert_allclose(st.std[sl][0], raw_std[sl].mean(), rtol=1e-5)
    assert np.all(st.std > 0)
    x = clips[0].astype(np.float32)
    n = st.normalize(x)
    np.testing.assert_allclose(n, (x - st.mean) / st.std, rtol=1e-6)
    np.testing.assert_allclose(st.denormalize(n), x, atol=1e-5)
    nt = st.normalize(torch.from_numpy(x))
    assert isinstance(nt, torch.Tensor) and nt.dtype == torch.float32
    np.testing.assert_allclose(nt.numpy(), n, atol=1e-6)
    np.testing.assert_allclose(st.denormalize(nt).numpy(), x, atol=1e-5)
    st.save(tmp_path / "stats.npz")
    st2 = FeatureStats.load(tmp_path / "stats.npz")
    np.testing.assert_array_equal(st2.mean, st.mean)
    np.testing.assert_array_equal(st2.std, st.std)


def test_bad_input():
    with pytest.raises(ValueError):
        FeatureStats(np.zeros(262), np.ones(262))
    with pytest.raises(ValueError):
        FeatureStats(np.zeros(263), np.zeros(263))
    with pytest.raises(ValueError):
        FeatureStats.from_features([np.full((3, 263), np.nan)])
