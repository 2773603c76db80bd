"""Retargeting: FK of the retargeted qpos reproduces the joints (real clips, or an exact synthetic)."""

import copy
from pathlib import Path

import mujoco
import numpy as np
import pytest

from mic_sim.motion.skeleton import JOINT_NAMES
from mic_sim.sim.frames import to_motion, to_mujoco
from mic_sim.sim.humanoid import BODY_JOINTS, LEAF_JOINTS, build_humanoid
from mic_sim.sim.retarget import assemble_qpos, retarget
from mic_sim.sim.synthetic import squat

FIXTURE = Path(__file__).parent / "fixtures" / "real_clips.npz"


def test_frames_roundtrip_and_up_axis():
    v = np.random.default_rng(0).normal(size=(5, 3))
    np.testing.assert_allclose(to_motion(to_mujoco(v)), v)
    np.testing.assert_allclose(to_mujoco(np.array([0.0, 1.0, 0.0])), [0.0, 0.0, 1.0])  # y up -> z up
    np.testing.assert_allclose(to_mujoco(np.array([0.0, 0.0, 1.0])), [1.0, 0.0, 0.0])  # facing -> +x


def _mujoco_fk(hm, r):
    """Joint positions of the retargeted qpos computed by MuJoCo itself, with the motion's offsets."""
    mm = copy.copy(hm.model)

    for j in BODY_JOINTS[1:]:
        mm.body_pos[mujoco.mj_name2id(mm, mujoco.mjtObj.mjOBJ_BODY, JOINT_NAMES[j])] = r.offsets[j]
    for j in LEAF_JOINTS:
        mm.site_pos[mujoco.mj_name2id(mm, mujoco.mjtObj.mjOBJ_SITE, f"s_{JOINT_NAMES[j]}")] = r.offsets[j]
    d = mujoco.MjData(mm)
    q = assemble_qpos(r, hm.hinge_qpos, mm.nq)
    out = np.zeros((len(q), 22, 3))
    for t in range(len(q)):
        d.qpos[:] = q[t]
        mujoco.mj_forward(mm, d)
        out[t] = d.sensordata[hm.sensor_joints].reshape(22, 3)
    return out


def test_retarget_roundtrip_synthetic_exact():
    """A motion made by our own FK comes back exactly below spine3; from spine3 up within 1 cm, since
    spine2 aims at the neck (``LONG_AIM``) along its rest direction spine3 + neck offset, whose neck
    part is fitted per motion in spine3's data frame (lateral from the collars, up to the neck), not
    in the model's body frame: a few degrees off, 7 mm at spine3. MuJoCo's FK equals ours exactly."""
    from mic_sim.sim.retarget import LONG_AIM

    assert LONG_AIM == {6: 12}
    hm = build_humanoid()
    x = squat(40, depth=1.2)
    r = retarget(x, hm.joint_range)
    lower = [0, 1, 2, 3, 4, 5, 6, 7, 8, 10, 11]
    np.testing.assert_allclose(r.positions[:, lower], to_mujoco(x)[:, lower], atol=1e-6)
    np.testing.assert_allclose(r.positions, to_mujoco(x), atol=0.01)
    np.testing.assert_allclose(_mujoco_fk(hm, r), r.positions, atol=1e-6)


@pytest.mark.skipif(not FIXTURE.is_file(), reason="tests/fixtures/real_clips.npz not present")
def test_retarget_roundtrip_real_clips_within_mm():
    hm = build_humanoid()
    z = np.load(FIXTURE)
    keys = [k for k in z.files if k.startswith("joints_")]
    errs = []
    for k in keys:
        x = z[k].astype(np.float64)
        r = retarget(x, hm.joint_range)
        sim = _mujoco_fk(hm, r)
        e = np.linalg.norm(sim - to_mujoco(x), axis=-1)
        errs.append(np.median(e))
        # MuJoCo and the numpy FK agree exactly; the data is reproduced within millimetres.
        np.testing.assert_allclose(sim, r.positions, atol=1e-6)
    assert np.median(errs) < 0.003, errs
    assert max(errs) < 0.01, errs


def test_intrinsic_euler_matches_scipy_and_recomposes():
    """Closed-form Tait-Bryan angles equal scipy's intrinsic ``as_euler`` away from gimbal lock and
    always recompose to the same matrix (every order the humanoid uses, and the other three)."""
    from scipy.spatial.transform import Rotation

    from mic_sim.sim.retarget import _euler_matrices, intrinsic_euler

    R = Rotation.random(2000, random_state=0).as_matrix()
    for order in ("xzy", "yxz", "xyz", "zyx", "yzx", "zxy"):
        got = intrinsic_euler(R, order)
        want = Rotation.from_matrix(R).as_euler(order.upper())
        ok = np.abs(np.cos(want[:, 1])) > 1e-3
        np.testing.assert_allclose(got[ok], want[ok], atol=1e-9)
        np.testing.assert_allclose(_euler_matrices(order, got), R, atol=1e-9)


def test_joint_noise_does_not_swing_the_spine():
    """Centimetres of joint noise (as in generated motions) must not turn into radian jumps of the
    spine's reference angles: spine2 aims at the neck, not across its 5 cm bone to spine3 (aiming
    there, 1 cm of noise gave p99 jumps of 1.34 rad at spine2 and 1.07 at spine3, against 0.60 and
    0.50 now; the jumps saturated the spine servos of generated motions)."""
    from mic_sim.sim.humanoid import HINGE_BODIES

    hm = build_humanoid()
    x = squat(120, depth=0.6).astype(np.float64)
    noisy = x + np.random.default_rng(0).normal(0.0, 0.01, x.shape)
    jumps = np.abs(np.diff(retarget(noisy, hm.joint_range).angles, axis=0)).max(axis=2)  # (T-1, 16)
    for j in (6, 9):
        assert np.percentile(jumps[:, HINGE_BODIES.index(j)], 99) < 0.8, j


def test_a_nearly_straight_elbow_does_not_twist_the_upper_arm():
    """BEND_TWIST: the upper arm turns into the elbow's bend plane only for clear bends. At 10 deg the
    plane is noise and flips with it: the twist must stay put (the legs' 0/25 deg ramp would turn the
    arm by 0.41 x 180 deg between such frames); at 70 deg the plane sets the twist fully."""
    from mic_sim.sim.retarget import BEND_TWIST, _bend_twist

    _, sign, none_deg, full_deg = BEND_TWIST[16]
    S = np.broadcast_to(np.eye(3), (2, 3, 3)).copy()
    d1 = np.array([[0.0, 0.0, -1.0]] * 2)
    for bend, moved in ((10.0, False), (70.0, True)):
        b = np.deg2rad(bend)
        lower = np.array([[np.sin(b), 0.0, -np.cos(b)], [-np.sin(b), 0.0, -np.cos(b)]])  # plane flips
        out = _bend_twist(S, d1, lower, sign, none_deg, full_deg)
        if moved:
            # fully twisted: the body y axis is the bend axis of each frame (opposite in the two)
            for t in range(2):
                n = sign * np.cross(d1[t], lower[t])
                assert np.allclose(out[t][:, 1], n / np.linalg.norm(n), atol=1e-9)
        else:
            assert np.allclose(out, S)
    legs = BEND_TWIST[1]
    assert (legs[2], legs[3]) == (0.0, 25.0)


def _kernel_or_skip():
    from mic_sim.sim import kernels

    if not kernels.AVAILABLE:
        pytest.skip("numba is not installed: retargeting runs the numpy path only")
    return kernels


def test_compiled_kernels_equal_the_numpy_path(monkeypatch):
    """The numba chain / Euler / FK kernels reproduce the numpy statement of the method to 1e-9 on
    real clips, the same with 3 cm of joint noise (noisy bend planes, flipped swings) and a squat."""
    _kernel_or_skip()
    from mic_sim.sim import retarget as R

    hm = build_humanoid()
    rng = np.random.default_rng(3)
    motions = [squat(30, depth=1.2)]
    if FIXTURE.is_file():
        z = np.load(FIXTURE)
        clips = [z[k].astype(np.float64) for k in z.files if k.startswith("joints_")][:4]
        motions += clips + [c + 0.03 * rng.normal(size=c.shape) for c in clips]
    else:
        motions.append(squat(30) + 0.03 * rng.normal(size=(30, 22, 3)))
    monkeypatch.setattr(R, "USE_KERNELS", True)
    fast = R.retarget_many(motions, hm.joint_range)
    monkeypatch.setattr(R, "USE_KERNELS", False)
    ref = R.retarget_many(motions, hm.joint_range)
    for a, b in zip(fast, ref):
        for field in ("angles", "root_quat", "positions", "rotations", "range_violation"):
            np.testing.assert_allclose(getattr(a, field), getattr(b, field), atol=1e-9, err_msg=field)


def test_compiled_kabsch_equals_svd_also_for_coplanar_vectors():
    """Horn's quaternion solution in the kernel equals the SVD Kabsch rotation, including the
    pelvis's case of three nearly coplanar child offsets (a rank-2 correlation matrix)."""
    K = _kernel_or_skip()
    from scipy.spatial.transform import Rotation

    from mic_sim.sim.retarget import _kabsch

    rng = np.random.default_rng(0)
    for trial in range(50):
        rest = rng.normal(size=(3, 3))
        if trial % 2:
            rest[:, 2] = 0.0  # coplanar (through the origin): H has rank 2
        rot = Rotation.random(random_state=trial).as_matrix()
        data = rest @ rot.T + 0.02 * rng.normal(size=(3, 3))
        want = _kabsch(rest, data[None])[0]
        got = np.array(K._kabsch(rest, data, 3)).reshape(3, 3)
        np.testing.assert_allclose(got, want, atol=1e-10)
        np.testing.assert_allclose(got @ got.T, np.eye(3), atol=1e-12)
