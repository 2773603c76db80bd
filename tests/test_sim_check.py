"""SimulationCheck verdicts: natural passes, floating / teleport fail with their reason, invalid input
is contained to its motion, results are deterministic."""

from pathlib import Path

import numpy as np
import pytest

from mic_sim.sim import SimResult, SimulationCheck
from mic_sim.sim.calibration import corrupt
from mic_sim.sim.synthetic import squat

FIXTURE = Path(__file__).parent / "fixtures" / "real_clips.npz"


@pytest.fixture(scope="module")
def check():
    return SimulationCheck()


@pytest.fixture(scope="module")
def natural():
    """A natural motion: a real clip (arms waving) when the fixture exists, else a synthetic squat."""
    if FIXTURE.is_file():
        return np.load(FIXTURE)["joints_2"][:60].astype(np.float32)
    return squat(60, depth=0.8)


def test_natural_passes_floating_and_teleport_fail(check, natural):
    rng = np.random.default_rng(0)
    batch = np.stack([natural, corrupt(natural, "floating", rng), corrupt(natural, "teleport", rng)])
    res = check(batch)
    assert [type(r) for r in res] == [SimResult] * 3
    ok, floating, teleport = res
    assert ok.passed and ok.reason == "ok" and ok.score < 1.0, (ok.reason, ok.diagnostics.get("ratios"))
    assert not floating.passed and floating.reason == "floating" and floating.score >= 1.0
    assert not teleport.passed and teleport.reason in ("fell", "residual-exceeded"), teleport.reason
    # diagnostics are per-frame arrays; tracked joints are in motion coordinates (y up)
    T = len(natural)
    for key in ("tracking_error", "residual_force", "residual_torque", "contacts"):
        assert ok.diagnostics[key].shape == (T,)
    assert ok.tracked_joints.shape == (T, 22, 3)
    assert np.abs(ok.tracked_joints - natural).mean() < 0.05
    assert abs(ok.tracked_joints[:, 0, 1].mean() - natural[:, 0, 1].mean()) < 0.05  # y is up


def test_invalid_input_does_not_lose_the_batch(check, natural):
    x = np.stack([natural, natural, natural, natural])
    x[1, 10, 3, 0] = np.nan
    x[2, 5, 0, 1] = np.inf
    res = check(x, lengths=[60, 60, 60, 1])
    assert [r.reason for r in res[1:]] == ["invalid-input"] * 3
    assert res[0].passed and res[1].tracked_joints is None and res[1].score == float("inf")
    # NaN beyond a motion's length is padding, not invalid
    y = np.stack([natural, natural])
    y[1, 40:] = np.nan
    res = check(y, lengths=[60, 40])
    assert res[1].reason != "invalid-input" and res[1].tracked_joints.shape == (40, 22, 3)
    # wrong shapes: one invalid result per motion, or one for an unreadable array
    assert [r.reason for r in check(np.zeros((2, 30, 21, 3)))] == ["invalid-input"] * 2
    assert [r.reason for r in check(np.zeros((5, 3)))] == ["invalid-input"]
    assert [r.reason for r in check([["a"]])] == ["invalid-input"]


def test_deterministic(check, natural):
    a = check(natural[None, :40])[0]
    b = check(natural[None, :40])[0]
    assert a.score == b.score and a.reason == b.reason
    np.testing.assert_array_equal(a.tracked_joints, b.tracked_joints)
    np.testing.assert_array_equal(a.diagnostics["residual_force"], b.diagnostics["residual_force"])


def test_sunk_motion_penetrates(check, natural):
    res = check(corrupt(natural, "sunk", np.random.default_rng(0))[None])[0]
    assert res.reason == "penetration"


def test_moving_average_equals_edge_padded_convolution():
    """The one-call moving average behind penetration/skating/balance equals the per-column
    convolution it replaced, for odd and even windows and series shorter than the window."""
    from mic_sim.sim.check import moving_average

    rng = np.random.default_rng(0)
    for T in (1, 2, 3, 4, 7):
        x = rng.normal(size=(T, 3, 2))
        for size in range(1, min(5, T) + 1):
            pad = np.pad(x, ((size // 2, size - 1 - size // 2), (0, 0), (0, 0)), mode="edge")
            want = np.apply_along_axis(lambda v, k=size: np.convolve(v, np.ones(k) / k, mode="valid"), 0, pad)
            np.testing.assert_allclose(moving_average(x, size), want, atol=1e-12)
