"""Skating ratio and max acceleration on hand-built motions with hand-computed values (spec §3.1-3.2)."""

import numpy as np
import pytest
from scipy.ndimage import uniform_filter1d

from mic_sim.metrics import (
    constraint_error,
    max_acceleration,
    pass_rate,
    quality_summary,
    skating_ratio,
    unsuccess_rate,
)


def sliding_feet(t, step, height=0.01, foot=10):
    """T frames; one foot slides ``step`` m/frame along x at ``height``; the other foot is lifted."""
    j = np.zeros((t, 22, 3), dtype=np.float32)
    j[:, 10, 1] = j[:, 11, 1] = 0.3
    j[:, foot, 1] = height
    j[:, foot, 0] = step * np.arange(t)
    return j


def reference_skating(joints, length):
    """Per-sample transcription of ProgMoGen eval/metrics.py (loop form) for cross-checking."""
    p = joints[:length, [10, 11]]
    v = 20 * np.linalg.norm(p[1:, :, [0, 2]] - p[:-1, :, [0, 2]], axis=-1)
    vbar = uniform_filter1d(v, 5, axis=0, mode="constant", origin=0)
    y = p[:, :, 1]
    contact = (y[:-1] < 0.05) & (y[1:] < 0.05)
    skate = (contact & (v > 0.5) & (vbar > 0.5)).any(axis=1)
    return round(skate.sum() / (length - 1), 4)


def test_skating_constant_slide_hand_value():
    # 0.03 m/frame = 0.6 m/s on 10 transitions; zero-padded 5-frame mean: 0.36, 0.48, 0.6 x6, 0.48, 0.36
    j = sliding_feet(11, 0.03)
    assert skating_ratio(j[None])[0] == pytest.approx(0.6)
    # the right foot alone gives the same (OR over feet), a lifted foot gives none
    assert skating_ratio(sliding_feet(11, 0.03, foot=11)[None])[0] == pytest.approx(0.6)
    assert skating_ratio(sliding_feet(11, 0.03, height=0.06)[None])[0] == 0.0
    # slower than 0.5 m/s never skates
    assert skating_ratio(sliding_feet(11, 0.02)[None])[0] == 0.0


def test_skating_contact_needs_both_frames_and_rounding():
    j = sliding_feet(11, 0.03)
    j[5, 10, 1] = 0.1  # transitions 4 and 5 lose contact -> skating at 2, 3, 6, 7
    assert skating_ratio(j[None])[0] == pytest.approx(0.4)
    j = sliding_feet(7, 0.05)  # 1 m/s: vbar 0.6, 0.8, 1, 0.8, 0.6 ... all > 0.5 except none -> 6/6
    assert skating_ratio(j[None])[0] == pytest.approx(1.0)
    j = sliding_feet(4, 0.05)  # 3 transitions: vbar = 0.6 each -> 3/3
    assert skating_ratio(j[None])[0] == 1.0
    j = sliding_feet(11, 0.03)[:10]  # 9 transitions, skating at 2..6 = 5 -> 0.5556 rounded
    assert skating_ratio(j[None])[0] == 0.5556


def test_skating_lengths_ignore_padding_and_match_reference_loop():
    rng = np.random.default_rng(0)
    n, t = 6, 40
    j = np.zeros((n, t, 22, 3))
    j[:, :, [10, 11], 1] = rng.uniform(0, 0.08, (n, t, 2))
    j[:, :, [10, 11], 0] = np.cumsum(rng.uniform(-0.06, 0.06, (n, t, 2)), axis=1)
    j[:, :, [10, 11], 2] = np.cumsum(rng.uniform(-0.06, 0.06, (n, t, 2)), axis=1)
    lengths = np.array([40, 30, 12, 5, 2, 21])
    got = skating_ratio(j, lengths)
    want = [reference_skating(j[i], lengths[i]) for i in range(n)]
    np.testing.assert_allclose(got, want)
    assert got.max() > 0  # the random walk does skate somewhere, so the comparison is not vacuous
    # garbage after the length does not change the value
    j2 = j.copy()
    j2[1, 30:, 10] = [100.0, 0.0, 100.0]
    np.testing.assert_allclose(skating_ratio(j2, lengths), got)


def test_max_acceleration_hand_values():
    t = 20
    j = np.zeros((1, t, 22, 3))
    j[0, :, 3, 0] = 0.01 * np.arange(t) ** 2  # second difference 0.02 everywhere
    assert max_acceleration(j)[0] == pytest.approx(0.02)
    j[0, 5, 7] = [0.0, 1.0, 0.0]  # spike: second differences 1, -2, 1 around frame 5
    assert max_acceleration(j)[0] == pytest.approx(2.0)
    # L = 5 uses frames 0..4 only, so the spike at frame 5 is excluded
    assert max_acceleration(j, [5])[0] == pytest.approx(0.02)
    # L = 6 includes frame 5 at t = 3 (x[5] - 2 x[4] + x[3]) -> 1
    assert max_acceleration(j, [6])[0] == pytest.approx(1.0)
    # 3-D norm, no fps scaling
    k = np.zeros((1, 3, 22, 3))
    k[0, 1, 0] = [0.3, 0.0, -0.4]
    assert max_acceleration(k)[0] == pytest.approx(1.0)


def test_rates_and_summary():
    assert unsuccess_rate([True, False, False, True]) == 0.5
    assert pass_rate([True, True, False]) == pytest.approx(2 / 3)
    assert constraint_error([0.1, 0.3]) == pytest.approx(0.2)
    assert constraint_error([0.1, np.inf]) == np.inf
    with pytest.raises(ValueError):
        unsuccess_rate([])
    s = quality_summary(sliding_feet(11, 0.03)[None])
    assert s["skating"] == pytest.approx(0.6) and s["max_acc"] == pytest.approx(0.0, abs=1e-6)


def test_bad_input_is_a_clear_error():
    with pytest.raises(ValueError, match="22, 3"):
        skating_ratio(np.zeros((2, 10, 21, 3)))
    with pytest.raises(ValueError, match="lengths"):
        max_acceleration(np.zeros((2, 10, 22, 3)), [11, 3])
