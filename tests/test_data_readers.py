"""BVH and ASF/AMC readers, rig maps, on synthetic files and the cut-down real fixtures."""

from pathlib import Path

import numpy as np
import pytest

from mic_sim.data.asfamc import parse_amc, parse_asf, read_asf_amc
from mic_sim.data.bvh import BVHError, bvh_forward_kinematics, euler_to_matrix, parse_bvh
from mic_sim.data.rigs import RigError, detect_rig, map_to_smpl, repair_coincident
from mic_sim.data.sources import load_amc_joints, load_bvh_joints
from mic_sim.motion.features import canonicalize
from mic_sim.motion.skeleton import bone_lengths

RAW = Path(__file__).parent / "fixtures" / "raw"
BANDAI = RAW / "bandai/Bandai-Namco-Research-Motiondataset-2/data/dataset-2_walk_normal_001.bvh"
DAZ = RAW / "cmu/przestr/data/07/07_01.bvh"
HDM = RAW / "hdm05/train/1"

TWO_JOINT = """HIERARCHY
ROOT root
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition %s
  JOINT child
  {
    OFFSET 0 0 0
    CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 10 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.5
%s
"""


def test_end_site_named_after_parent_and_position_channels_on_child():
    # the child carries its own translation in position channels (as Bandai's Hips do)
    text = TWO_JOINT % ("Zrotation Xrotation Yrotation", "0 0 0 0 0 0  1 2 3 0 0 0\n0 0 0 0 0 0  4 5 6 0 0 0")
    bvh = parse_bvh(text)
    assert bvh.names == ["root", "child", "child_end"]
    pos = bvh_forward_kinematics(bvh)
    np.testing.assert_allclose(pos[:, 1], [[1, 2, 3], [4, 5, 6]])
    np.testing.assert_allclose(pos[:, 2], [[1, 12, 3], [4, 15, 6]])
    assert bvh.fps == pytest.approx(2.0)


def test_rotation_order_read_from_channels():
    # root: 90 deg about Z then 90 deg about X; the order of the CHANNELS line decides the result
    zx = parse_bvh(TWO_JOINT % ("Zrotation Xrotation Yrotation", "0 0 0 90 90 0  0 0 0 0 0 0\n" * 2))
    xz = parse_bvh(TWO_JOINT % ("Xrotation Zrotation Yrotation", "0 0 0 90 90 0  0 0 0 0 0 0\n" * 2))
    end_zx = bvh_forward_kinematics(zx)[0, 2]
    end_xz = bvh_forward_kinematics(xz)[0, 2]
    rz, rx = euler_to_matrix(np.array([90.0]), "Z"), euler_to_matrix(np.array([90.0]), "X")
    np.testing.assert_allclose(end_zx, rz @ rx @ [0, 10, 0], atol=1e-9)
    np.testing.assert_allclose(end_xz, rx @ rz @ [0, 10, 0], atol=1e-9)
    assert not np.allclose(end_zx, end_xz)


def test_corrupt_bvh_raises_clear_error():
    with pytest.raises(BVHError):
        parse_bvh("HIERARCHY\nROOT a\n{\n OFFSET 0 0\n")
    with pytest.raises(BVHError):
        parse_bvh((RAW / "bandai/Bandai-Namco-Research-Motiondataset-2/data/dataset-2_run_normal_999.bvh")
                  .read_bytes())


def _check_human(joints, fps, frames, thigh=(0.3, 0.55)):
    assert joints.shape == (frames, 22, 3)
    # metres: thigh (hip->knee) length plausible; y up: head well above the pelvis and the feet
    bl = bone_lengths(joints)
    assert thigh[0] < bl[0, 4] < thigh[1]
    assert joints[0, 15, 1] - joints[0, 0, 1] > 0.4
    assert joints[0, 0, 1] - joints[0, 10, 1] > 0.5
    # +X is the body's left once facing +Z
    c = canonicalize(joints)
    assert c[0, 1, 0] > c[0, 2, 0] and c[0, 16, 0] > c[0, 17, 0] and c[0, 20, 0] > c[0, 21, 0]


def test_bandai_fixture():
    joints, fps, rig = load_bvh_joints(BANDAI.read_bytes())
    assert rig == "bandai" and fps == pytest.approx(30.0, rel=1e-4)
    _check_human(joints, fps, 72)
    # global translation lives on Hips (not on joint_Root): the walk moves forward
    assert np.linalg.norm(joints[-1, 0, [0, 2]] - joints[0, 0, [0, 2]]) > 1.0


def test_cmu_daz_fixture():
    bvh = parse_bvh(DAZ.read_bytes())
    assert "lFoot_end" in bvh.names
    joints, fps, rig = load_bvh_joints(DAZ.read_bytes())
    assert rig == "cmu_daz" and fps == pytest.approx(120.0, rel=1e-4)
    _check_human(joints, fps, 40)


def test_cmu_asf_bvh_fps_override():
    # przestr 16_01/16_02 declare 30 fps but are 120 fps (SOURCES.md §2.1)
    from mic_sim.data.sources import FPS_OVERRIDES
    assert FPS_OVERRIDES[("przestr", "16_01")] == 120.0


def test_hdm05_asf_amc_fixture():
    asf = (HDM / "HDM_bd.asf").read_bytes()
    amc = (HDM / "HDM_bd_depositFloorR_001_120.amc").read_bytes()
    with pytest.raises(UnicodeDecodeError):
        amc.decode("utf-8")  # the Latin-1 header byte is there, the reader copes with it
    motion, degrees = parse_amc(amc)
    assert degrees and motion["root"].shape == (260, 6)
    names, pos = read_asf_amc(asf, amc)
    assert "lfemur" in names and "ltoes_end" in names
    # root height frame 0 = 17.2839 units * 0.0254 / 0.45 m (SOURCES.md: ~0.98 m)
    assert pos[0, names.index("root"), 1] == pytest.approx(17.2839 * 0.0254 / 0.45, rel=1e-9)
    joints, fps, rig = load_amc_joints(asf, amc)
    assert fps == 120.0
    _check_human(joints, fps, 260)


def test_asf_fk_bone_start_points():
    asf_text = """:units
  length 0.45
  angle deg
:root
   order TX TY TZ RX RY RZ
   axis XYZ
   position 0 0 0
   orientation 0 0 0
:bonedata
  begin
     id 1
     name a
     direction 0 1 0
     length 2
     axis 0 0 0 XYZ
    dof rx ry rz
  end
  begin
     id 2
     name b
     direction 1 0 0
     length 3
     axis 0 0 90 XYZ
    dof rz
  end
:hierarchy
  begin
    root a
    a b
  end
"""
    amc = ":FULLY-SPECIFIED\n:DEGREES\n1\nroot 1 0 0 0 0 0\na 0 0 90\nb 0\n"
    names, pos = read_asf_amc(asf_text, amc)
    u = 0.0254 / 0.45
    p = dict(zip(names, pos[0]))
    np.testing.assert_allclose(p["a"], np.array([1, 0, 0]) * u, atol=1e-12)  # a starts at the root
    # a is rotated 90 deg about z: its direction +y becomes -x; b starts at a's end
    np.testing.assert_allclose(p["b"], np.array([1 - 2, 0, 0]) * u, atol=1e-12)
    # b's local axis (90 about z) cancels in C M C^-1 with zero dof: b's direction +x, rotated by a: +y
    np.testing.assert_allclose(p["b_end"], np.array([-1, 3, 0]) * u, atol=1e-12)
    asf = parse_asf(asf_text)
    assert asf.to_metres == pytest.approx(u)


def test_unknown_rig_and_missing_joint():
    with pytest.raises(RigError):
        detect_rig(["a", "b"])
    with pytest.raises(RigError):
        map_to_smpl(np.zeros((1, 2, 3)), ["Hips", "UpperLeg_L"], "bandai")


def test_zero_bone_repair_places_joints_along_chain():
    joints, _, _ = load_bvh_joints(BANDAI.read_bytes())
    # Bandai: spine2 = spine3 = Chest
    assert np.allclose(joints[:, 6], joints[:, 9])
    fixed, done = repair_coincident(joints)
    assert done == ["spine3"]
    np.testing.assert_allclose(fixed[:, 9], 0.5 * (joints[:, 6] + joints[:, 12]))
    bl = bone_lengths(fixed)
    assert bl[:, 1:].min() > 0.02
    # ASF-like rig: spine1 on the pelvis and both collars on the neck
    asf_like = fixed.copy()
    asf_like[:, 3] = asf_like[:, 0]
    asf_like[:, 13] = asf_like[:, 12]
    asf_like[:, 14] = asf_like[:, 12]
    fixed2, done2 = repair_coincident(asf_like)
    assert done2 == ["spine1", "left_collar", "right_collar"]
    np.testing.assert_allclose(fixed2[:, 13], asf_like[:, 12] + (asf_like[:, 16] - asf_like[:, 12]) / 3)
    assert bone_lengths(fixed2)[:, 1:].min() > 0.02
