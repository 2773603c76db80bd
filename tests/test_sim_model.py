"""The generated humanoid: mass, bone lengths, dofs, ranges, actuators; numpy FK == MuJoCo FK."""

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from mic_sim.motion import skeleton as sk
from mic_sim.sim.humanoid import (
    HINGE_BODIES,
    TOTAL_MASS,
    build_humanoid,
    default_offsets,
    export_mjcf,
)
from mic_sim.sim.retarget import Retargeted, assemble_qpos, fk


def test_model_mass_dofs_and_actuators():
    hm = build_humanoid()
    m = hm.model
    assert abs(hm.mass - TOTAL_MASS) < 0.5
    assert m.nq == 7 + 3 * len(HINGE_BODIES) and m.nv == 6 + 3 * len(HINGE_BODIES)
    assert m.njnt == 1 + 3 * len(HINGE_BODIES)
    hinge = m.jnt_type == mujoco.mjtJoint.mjJNT_HINGE
    assert hinge.sum() == 48 and np.all(m.jnt_limited[hinge])
    assert np.all(m.jnt_range[hinge, 1] > m.jnt_range[hinge, 0])
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    # 48 joint pid servos (pos vel ff) + 6 residual pid servos (pos vel) = 48*3 + 6*2 controls
    assert m.nactuator == 54 and m.nu == 48 * 3 + 6 * 2
    assert m.nmocap == 1
    # box feet, capsule limbs
    foot = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "g_foot_l")
    thigh = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "g_thigh_l")
    assert m.geom_type[foot] == mujoco.mjtGeom.mjGEOM_BOX
    assert m.geom_type[thigh] == mujoco.mjtGeom.mjGEOM_CAPSULE


def test_bone_lengths_match_canonical_skeleton():
    hm = build_humanoid()
    d = mujoco.MjData(hm.model)
    mujoco.mj_forward(hm.model, d)
    p = d.sensordata[hm.sensor_joints].reshape(22, 3)
    lengths = sk.bone_lengths(p)
    np.testing.assert_allclose(lengths[1:], sk.CANONICAL_BONE_LENGTHS[1:], atol=1e-6)


def test_numpy_fk_matches_mujoco():
    hm = build_humanoid()
    m, d = hm.model, mujoco.MjData(hm.model)
    rng = np.random.default_rng(0)
    ang = rng.uniform(-0.4, 0.4, (3, 16, 3))
    rot = Rotation.from_rotvec(rng.normal(0, 0.4, (3, 3))).as_matrix()
    pos = rng.normal(0, 0.2, (3, 3)) + [0, 0, 1]
    off = default_offsets()
    p, _ = fk(pos, rot, ang, off)
    quat = Rotation.from_matrix(rot).as_quat()[:, [3, 0, 1, 2]]
    r = Retargeted(pos, quat, ang, off, np.full(2, 0.07), rot[:, None].repeat(22, 1), p, np.zeros(3))
    q = assemble_qpos(r, hm.hinge_qpos, m.nq)
    for t in range(3):
        d.qpos[:] = q[t]
        mujoco.mj_forward(m, d)
        np.testing.assert_allclose(d.sensordata[hm.sensor_joints].reshape(22, 3), p[t], atol=1e-9)


def test_export_mjcf_roundtrip(tmp_path):
    xml = export_mjcf(tmp_path / "h.xml")
    m = mujoco.MjModel.from_xml_path(str(tmp_path / "h.xml"))
    assert "pid" in xml or "gaintype" in xml
    assert m.nu == build_humanoid().model.nu and abs(m.body_subtreemass[1] - TOTAL_MASS) < 0.5
