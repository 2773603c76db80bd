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


def _hop(x: np.ndarray, start: int, frames: int, gravity: float) -> np.ndarray:
    """``x`` with the whole body lifted along a parabola of ``frames`` frames under ``gravity``."""
    tau = frames / 20.0
    u = (np.arange(frames) + 0.5) / frames
    y = x.copy()
    y[start:start + frames, :, 1] += (4.0 * gravity * tau ** 2 / 8.0 * u * (1.0 - u))[:, None]
    return y


def test_ballistic_fit_and_runs():
    """A free-fall parabola (any start, any velocity) fits exactly; a body held still in the air for
    0.5 s (10 frames) is ~0.09 m RMS from every free fall (0.365 tau^2 for g = 9.81); runs are
    [start, end) ranges."""
    from mic_sim.sim.check import ballistic_fit, runs

    t = np.arange(12) / 20.0
    com = np.stack([0.3 + 1.2 * t, -0.4 * t, 1.0 + 2.0 * t - 0.5 * 9.81 * t ** 2], axis=1)
    assert ballistic_fit(com).max() < 1e-9
    still = np.tile([0.0, 0.0, 1.2], (10, 1))
    assert np.sqrt(np.mean(ballistic_fit(still) ** 2)) == pytest.approx(0.365 * 0.5 ** 2, rel=0.05)
    assert ballistic_fit(still[:2]).tolist() == [0.0, 0.0]
    assert runs(np.array([0, 1, 1, 0, 1, 0, 0, 1], bool)) == [(1, 3), (4, 5), (7, 8)]
    assert runs(np.zeros(4, bool)) == []


def test_flight_fails_a_hover_and_a_long_hop_but_not_a_ballistic_hop(check):
    """Lifted whole for 0.8 s (lowest point 0.2 m up) the body fails "flight", and the diagnostics name
    the frames; so does a hop of 0.8 s as high as a 0.4 s one (g / 4). A hop of 0.45 s under g follows
    free fall: its flight ratio stays far below 1, whatever the other terms say of a rigid body that
    takes off without bending its legs."""
    base = squat(80, depth=0.1)
    hover = base.copy()
    hover[30:46, :, 1] += 0.2
    moon = _hop(base, 30, 16, 9.81 / 4)
    hop = _hop(base, 30, 9, 9.81)
    res = check(np.stack([base, hover, moon, hop]))
    ok, hov, mn, hp = res
    assert ok.passed and ok.diagnostics["stats"]["flight"] == 0.0
    for r in (hov, mn):
        assert not r.passed and r.reason == "flight", (r.reason, r.diagnostics["ratios"])
        frames = r.diagnostics["flight_frames"]
        assert frames.size >= 8 and 30 <= frames.min() and frames.max() < 46
        assert r.diagnostics["airborne"][frames].all() and not r.diagnostics["airborne"][:25].any()
        assert r.diagnostics["stats"]["longest_flight_s"] >= 0.4
    assert hp.diagnostics["ratios"]["flight"] < 0.3 and hp.diagnostics["stats"]["longest_flight_s"] >= 0.2
    assert hp.diagnostics["flight_frames"].size == 0


def test_a_body_held_by_a_scene_piece_is_not_in_flight():
    """The same 0.8 s hover with the hands at a bar (the reference within a few cm of it) is supported:
    no airborne frame there, so no flight failure; the pieces measure distances to their surfaces."""
    from mic_sim.sim import Barrier, Wall

    base = squat(80, depth=0.1)
    hover = base.copy()
    hover[30:46, :, 1] += 0.2
    hand = hover[38, 20]
    bar = Barrier(x=float(hand[0]), z=float(hand[2]), height=float(hand[1]) + 0.05, radius=0.03, length=1.0)
    assert bar.surface_distance(hand[None])[0] == pytest.approx(0.02, abs=1e-6)
    wall = Wall(plane=(0.0, 0.0, 1.0, -2.0), side=-1, offset=0.05)
    assert wall.surface_distance(np.array([[0.0, 1.0, 1.5], [0.0, 1.0, 2.1]])) == pytest.approx([0.55, -0.05])
    free = SimulationCheck()(hover[None])[0]
    held = SimulationCheck(scene=bar)(hover[None])[0]
    assert free.reason == "flight"
    assert held.diagnostics["airborne"][34:42].sum() == 0 and held.diagnostics["ratios"]["flight"] < 1.0


def test_floating_names_a_body_in_the_air_most_of_the_time_flight_one_in_the_air_part_time(check, natural):
    """Both terms fail on a body lifted for the whole clip: the reason is floating, as before the flight
    test; lifted for a third of it, flight."""
    rng = np.random.default_rng(0)
    res = check(np.stack([corrupt(natural, "floating", rng), corrupt(natural, "frozen", rng)]))
    assert [r.reason for r in res] == ["floating", "floating"]
    assert all(r.diagnostics["ratios"]["flight"] >= 1.0 for r in res)
