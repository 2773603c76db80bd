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
    hm = build_humanoid()
    x = squat(40, depth=1.2)
    r = retarget(x, hm.joint_range)
    np.testing.assert_allclose(r.positions, to_mujoco(x), atol=1e-6)
    np.testing.assert_allclose(_mujoco_fk(hm, r), to_mujoco(x), atol=1e-5)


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
