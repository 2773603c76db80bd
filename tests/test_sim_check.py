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


def test_rotvec_and_angular_velocity_match_scipy():
    """The closed-form log map (and the half-turn fallback) equals scipy's; the batched angular
    velocity is the rotation vector of R[t+1] R[t-1]^T over the two frames' span."""
    from scipy.spatial.transform import Rotation

    from mic_sim.sim.check import _angular_velocity, _rotvec

    rng = np.random.default_rng(0)
    vecs = rng.normal(size=(200, 3))
    vecs *= (rng.uniform(0.0, 3.1, size=200) / np.linalg.norm(vecs, axis=1))[:, None]
    vecs[:3] = [[0.0, 0.0, 0.0], [1e-8, 0.0, 0.0], [0.0, 3.14159, 0.0]]
    got = _rotvec(Rotation.from_rotvec(vecs).as_matrix())
    np.testing.assert_allclose(got, vecs, atol=1e-6)
    R = Rotation.from_rotvec(np.cumsum(rng.normal(scale=0.05, size=(2, 9, 3)), axis=1).reshape(-1, 3))
    R = R.as_matrix().reshape(2, 9, 3, 3)
    w = _angular_velocity(R, fps=20.0)
    want = Rotation.from_matrix(R[1, 5] @ R[1, 3].T).as_rotvec() / (2 / 20.0)
    np.testing.assert_allclose(w[1, 4], want, atol=1e-9)
    want_end = Rotation.from_matrix(R[0, 8] @ R[0, 7].T).as_rotvec() / (1 / 20.0)
    np.testing.assert_allclose(w[0, 8], want_end, atol=1e-9)


def test_upsampled_setpoints_interpolate_at_step_ends():
    """Step s of frame f ends at f + (s+1)/k frames: the setpoint is the linear interpolation there,
    and the last step of the last frame lands exactly on the last frame."""
    from mic_sim.sim.check import _columns, _upsample

    rng = np.random.default_rng(1)
    X = rng.normal(size=(2, 6, 4))
    k = 5
    got = _upsample(X, k)
    assert got.shape == (2, 5 * k, 4)
    t = (np.arange(5 * k) + 1) / k
    for b in range(2):
        for d in range(4):
            np.testing.assert_allclose(got[b, :, d], np.interp(t, np.arange(6), X[b, :, d]), atol=1e-12)
    assert np.array_equal(got[:, -1], X[:, -1])
    assert _columns([0, 3, 6, 9]) == slice(0, 10, 3)
    assert isinstance(_columns([0, 3, 7]), np.ndarray)
    A = np.zeros((2, 12))
    A[:, _columns([1, 4, 7])] = 1.0
    assert A[0].nonzero()[0].tolist() == [1, 4, 7]


def test_threaded_retargeting_equals_serial_and_timing_is_reported(natural):
    """Chunks retargeted on the pool give exactly the serial result, in the input order; the call
    reports its time per part."""
    from mic_sim.sim.humanoid import HumanoidConfig, build_humanoid
    from mic_sim.sim.retarget import retarget_many

    motions = [natural[: 30 + 3 * i] for i in range(9)]
    hm = build_humanoid(HumanoidConfig())
    serial = retarget_many(motions, hm.joint_range)
    threaded = SimulationCheck(nthread=2)._retarget(motions, hm.joint_range)
    for a, b in zip(serial, threaded):
        np.testing.assert_array_equal(a.angles, b.angles)
        np.testing.assert_array_equal(a.positions, b.positions)
    chk = SimulationCheck(nthread=2)
    chk(np.stack([natural[:30]] * 2))
    assert set(chk.timing) == {"retarget", "prepare", "rollout", "evaluate"}
    assert chk.timing["rollout"] > 0.0
