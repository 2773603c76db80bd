"""Corruption suite (what each corruption does) and the calibration rule (percentile, floor)."""

import numpy as np

from mic_sim.sim.calibration import EXPECTED, TERMS, corrupt, open_calibration
from mic_sim.sim.check import Calibration
from mic_sim.sim.synthetic import squat


def test_corruptions_do_what_they_say():
    x = squat(40, depth=0.5)
    rng = np.random.default_rng(0)
    np.testing.assert_allclose(corrupt(x, "floating", rng)[..., 1] - x[..., 1], 0.25, atol=1e-6)
    np.testing.assert_allclose(corrupt(x, "sunk", rng)[..., 1] - x[..., 1], -0.10, atol=1e-6)
    s = corrupt(x, "skating", rng)
    drift = s - x
    np.testing.assert_allclose(np.linalg.norm(drift[-1, 0] - drift[0, 0]) / (39 / 20), 1.0, atol=1e-5)
    assert abs(drift[..., 1]).max() < 1e-6  # horizontal
    j = corrupt(x, "jitter", rng) - x
    assert 0.025 < j.std() < 0.035
    t = corrupt(x, "teleport", rng) - x
    jumps = np.linalg.norm(np.diff(t[:, 0], axis=0), axis=-1)
    assert np.isclose(jumps.max(), 1.0, atol=1e-5) and (jumps > 1e-6).sum() == 1
    lean = corrupt(x, "lean", rng)
    up = lean[:, 15] - lean[:, 0]
    up0 = x[:, 15] - x[:, 0]
    cos = np.sum(up * up0, -1) / np.linalg.norm(up, axis=-1) / np.linalg.norm(up0, axis=-1)
    np.testing.assert_allclose(np.degrees(np.arccos(np.clip(cos, -1, 1))), 25.0, atol=0.1)
    assert lean[:, [10, 11], 1].min() > -1e-3  # tipped over the toes: nothing sinks
    fz = corrupt(x, "frozen", rng)
    assert np.allclose(fz[20:], fz[20]) and fz[20:, :, 1].min() > x[:, :, 1].min() + 0.25


def test_open_calibration_and_terms():
    cal = open_calibration(Calibration())
    for _, fld, floor in TERMS:
        assert getattr(cal, fld) == float("inf") and floor > 0
    assert set(EXPECTED) == {"floating", "sunk", "skating", "jitter", "teleport", "lean", "frozen", "hover",
                             "slow-fall", "long-flight"}
    assert ("flight", "flight", 0.03) in TERMS


def test_airborne_corruptions_lift_the_whole_body_for_part_of_the_clip():
    """hover / slow-fall / long-flight raise every joint by the same offset, only inside a window of
    0.5-1.15 s away from the clip's ends; hover holds 0.15-0.3 m, slow-fall sinks at a constant speed,
    long-flight is a parabola under g / 4 (the apex of a flight half as long)."""
    x = squat(120, depth=0.3)
    heights = {"hover": (0.15, 0.3), "slow-fall": (0.25, 0.4), "long-flight": (0.13, 0.31)}
    for kind, (lo, hi) in heights.items():
        for seed in range(3):
            dy = corrupt(x, kind, np.random.default_rng(seed)) - x
            np.testing.assert_allclose(dy[..., (0, 2)], 0.0, atol=1e-6)
            lift = dy[:, 0, 1]
            assert np.allclose(dy[..., 1], lift[:, None], atol=1e-5)  # the whole body, rigidly
            up = np.flatnonzero(lift > 1e-6)
            assert lift[: 120 // 6].max() < 1e-6 and lift[-(120 // 6):].max() < 1e-6, kind
            assert 0.45 <= len(up) / 20 <= 1.2 and np.all(np.diff(up) == 1), (kind, len(up))
            assert lo - 1e-6 <= lift.max() <= hi + 1e-6, (kind, lift.max())
            if kind == "slow-fall":  # after the rise, a constant sinking speed: no acceleration
                top = int(np.argmax(lift))
                v = np.diff(lift[top:up[-1] + 1])
                np.testing.assert_allclose(v, v[0], atol=1e-6)
            if kind == "long-flight":
                tau = len(up) / 20
                np.testing.assert_allclose(lift.max(), 9.81 / 4 * tau ** 2 / 8, rtol=0.05)


def test_calibration_file_roundtrip(tmp_path):
    cal = Calibration(fell_error=0.3, skating=0.5, source="x")
    cal.save(tmp_path / "c.json", {"n_train": 3})
    back = Calibration.load(tmp_path / "c.json")
    assert back == cal
