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


def _lying_on_back(T: int = 40) -> np.ndarray:
    """The rest pose turned to lie on its back, pelvis joint 10 cm above the floor (motion coords)."""
    from scipy.spatial.transform import Rotation

    from mic_sim.sim.frames import to_motion
    from mic_sim.sim.humanoid import HINGE_BODIES, default_offsets
    from mic_sim.sim.retarget import fk

    rot = np.broadcast_to(Rotation.from_euler("y", -90, degrees=True).as_matrix(), (T, 3, 3)).copy()
    p, _ = fk(np.zeros((T, 3)), rot, np.zeros((T, len(HINGE_BODIES), 3)), default_offsets())
    p[..., 2] += 0.10 - p[0, 0, 2]
    return to_motion(p).astype(np.float32)


def test_a_body_lying_on_the_floor_is_supported_and_passes(check):
    """Balance's support area is every body part on the floor, not only the soles: the centre of mass
    of a body lying on its back is ~0.8 m from its feet (m g d ~ 500 Nm with the soles only, 5x the
    threshold), yet the floor under its torso holds it. A standing body leaning 25 deg still fails."""
    from mic_sim.sim.check import geometric_terms
    from mic_sim.sim.retarget import retarget

    hm = check._model_for(None)
    lying = _lying_on_back()
    terms = geometric_terms(retarget(lying, hm.joint_range), check.calibration)
    assert terms["balance_torque"] == 0.0
    res = check(lying[None])[0]
    assert res.passed, (res.reason, res.diagnostics["ratios"])
    lean = corrupt(squat(40, depth=0.1), "lean", np.random.default_rng(0))
    assert geometric_terms(retarget(lean, hm.joint_range), check.calibration)["balance_torque"] \
        > check.calibration.balance_torque
    # Mocap joints sit near the skin: lowered until its lowest joint (not a foot) is 1 cm above the
    # floor, the body must not read as sunk (it did with a 5 cm limb depth: penetration 0.040 m).
    others = [j for j in range(22) if j not in (7, 8, 10, 11)]
    low = lying.copy()
    low[..., 1] -= low[0, others, 1].min() - 0.01
    pen = geometric_terms(retarget(low, hm.joint_range), check.calibration)["penetration"]
    assert pen < check.calibration.penetration


def test_support_depths_are_the_model_geoms_and_soles_end_at_the_toe_joint(check):
    """JOINT_SURFACE_DEPTH uses the compiled geoms' radii; the soles' front corners lie under the toe
    joint (the box's 3 cm overhang past it stands for bending toes), the heel corners at the box's end."""
    import mujoco

    from mic_sim.sim.humanoid import SEGMENT_RADIUS, default_offsets, foot_box, sole_corners

    m = check._model_for(None).model
    for seg, radius in SEGMENT_RADIUS.items():
        names = [f"g_{seg}"] if seg in ("pelvis", "spine1", "spine2", "chest", "neck", "head") \
            else [f"g_{seg}_l", f"g_{seg}_r"]
        for name in names:
            gid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)
            assert gid >= 0 and m.geom_size[gid, 0] == pytest.approx(radius), name
    off = default_offsets()
    corners = sole_corners(off, np.array([0.08, 0.09]))
    for k, toe in enumerate((10, 11)):
        c, h = foot_box(off[toe], (0.08, 0.09)[k])
        assert np.allclose(np.sort(corners[k, :, 0]), [c[0] - h[0]] * 2 + [off[toe][0]] * 2)
        assert np.allclose(corners[k, :, 2], -(0.08, 0.09)[k])
        assert np.allclose(np.sort(corners[k, :, 1]), [-h[1]] * 2 + [h[1]] * 2)


def test_upsample_kernel_is_bitwise_the_numpy_interpolation():
    """The compiled setpoint interpolation writes exactly (bit for bit) what the numpy expression
    X0 (1 - w) + X1 w gives, into a strided view of a wider control array."""
    from mic_sim.sim import check as C
    from mic_sim.sim import kernels

    if not kernels.AVAILABLE:
        pytest.skip("numba is not installed")
    rng = np.random.default_rng(0)
    X = rng.normal(size=(3, 17, 6))
    k = 5
    w = (np.arange(1, k + 1) / k)[:, None]
    want = (X[:, :-1, None] * (1.0 - w) + X[:, 1:, None] * w).reshape(3, 16 * k, 6)
    control = np.zeros((3, 16 * k, 20))
    C._upsample_into(control, np.arange(2, 20, 3), X, k)
    assert np.array_equal(control[..., 2:20:3], want)
    assert not control[..., 0].any() and not control[..., 3].any()  # nothing else written
    assert np.array_equal(C._upsample(X, k), want)
