"""The lowmotion source's readers (SOURCES.md §6): DeepMimic JSON + character FK, the SFU / CMU-MB / DeepMimic
rig maps (units, axes, floor, facing, the joints placed from neighbours), and the archive's member names.

The fixtures (tests/fixtures/lowmotion_mocap, see tests/fixtures/SOURCES.md) are cut from the archive; the
``archive`` tests read the whole archive from ``$MIC_SIM_MOCAP`` and are skipped without it.
"""

import json
import os
from pathlib import Path

import numpy as np
import pytest

from mic_sim.data.bvh import bvh_forward_kinematics, parse_bvh
from mic_sim.data.deepmimic import (
    DeepMimicError,
    deepmimic_forward_kinematics,
    parse_character,
    parse_motion,
    read_deepmimic,
)
from mic_sim.data.process import trim_glitch_frames
from mic_sim.data.rigs import RIG_MAPS, RIG_UNITS, detect_rig, map_to_smpl, repair_coincident
from mic_sim.data.sources import FPS_OVERRIDES, classify, iter_archive, load_bvh_joints, load_deepmimic_joints
from mic_sim.motion.features import canonicalize
from mic_sim.motion.skeleton import bone_lengths

LOW = Path(__file__).parent / "fixtures" / "lowmotion_mocap" / "lowmotion"
SFU_CRAWL = LOW / "sfu/0007_Crawling001.bvh"
CMU_DUCK = LOW / "cmu/139_09.bvh"
DM_CHAR = LOW / "deepmimic/humanoid3d_character.txt"
DM_ROLL = LOW / "deepmimic/humanoid3d_roll.txt"
ARCHIVE_NAME = "lowmotion-crawl-duck-getup.tar.xz"
ALL_STEMS = {"0007_Crawling001", "0017_ParkourRoll001", "humanoid3d_crawl", "humanoid3d_getup_facedown",
             "humanoid3d_getup_faceup", "humanoid3d_roll", "139_09", "127_29", "77_14"}


def _floor_head(joints):
    """Head height above the lowest foot point (SMPL ankles and feet) of the clip, per frame."""
    return joints[:, 15, 1] - joints[:, [7, 8, 10, 11], 1].min()


def _left_is_plus_x(joints):
    c = canonicalize(joints)
    return c[0, 1, 0] > c[0, 2, 0] and c[0, 16, 0] > c[0, 17, 0] and c[0, 20, 0] > c[0, 21, 0]


# ----------------------------------------------------------------------------------------------- DeepMimic

TOY_CHARACTER = {
    "Skeleton": {"Joints": [
        {"ID": 0, "Name": "root", "Type": "none", "Parent": -1, "AttachX": 0, "AttachY": 0, "AttachZ": 0},
        {"ID": 1, "Name": "right_hip", "Type": "spherical", "Parent": 0,
         "AttachX": 0, "AttachY": 0, "AttachZ": 0.1},
        {"ID": 2, "Name": "right_knee", "Type": "revolute", "Parent": 1,
         "AttachX": 0, "AttachY": -0.4, "AttachZ": 0},
        {"ID": 3, "Name": "right_ankle", "Type": "fixed", "Parent": 2,
         "AttachX": 0, "AttachY": -0.4, "AttachZ": 0},
    ]},
    "BodyDefs": [{"Name": "right_ankle", "Shape": "box", "AttachX": 0.05, "AttachY": -0.02, "AttachZ": 0,
                  "Param0": 0.2, "Param1": 0.04, "Param2": 0.1}],
}


def _toy_frame(dt, root_y, root_q, hip_q, knee):
    return [dt, 0.0, root_y, 0.0, *root_q, *hip_q, knee]


def test_deepmimic_fk_layout_revolute_z_and_axes():
    char = parse_character(json.dumps(TOY_CHARACTER))
    assert char.frame_size == 1 + 7 + 4 + 1  # the fixed ankle has no values
    # the foot site: front bottom edge of the ankle's box, in the ankle frame
    k, off = char.sites["right_ankle_toe"]
    assert char.joints[k].name == "right_ankle"
    np.testing.assert_allclose(off, [0.05 + 0.1, -0.02 - 0.02, 0.0])
    ident = [1.0, 0.0, 0.0, 0.0]
    motion = {"Loop": "none", "Frames": [_toy_frame(0.5, 1.0, ident, ident, 0.0),
                                         _toy_frame(0.0, 1.0, ident, ident, np.pi / 2)]}
    times, poses = parse_motion(json.dumps(motion), char)
    np.testing.assert_allclose(times, [0.0, 0.5])
    names, pos = deepmimic_forward_kinematics(char, poses)
    p = {n: pos[:, i] for i, n in enumerate(names)}
    np.testing.assert_allclose(p["right_knee"][0], [0, 0.6, 0.1], atol=1e-12)
    np.testing.assert_allclose(p["right_ankle"][0], [0, 0.2, 0.1], atol=1e-12)
    # a revolute joint turns about its own z: +90 deg takes the shin (-y) to +x (DeepMimic's forward)
    np.testing.assert_allclose(p["right_ankle"][1], [0.4, 0.6, 0.1], atol=1e-12)
    # HumanML3D axes: DeepMimic's forward +x -> +Z, its right +z -> -X (the body's left is +X)
    names, pos, fps = read_deepmimic(json.dumps(TOY_CHARACTER), json.dumps(motion))
    p = {n: pos[:, i] for i, n in enumerate(names)}
    assert fps == 2.0
    np.testing.assert_allclose(p["right_hip"][0], [-0.1, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(p["right_ankle"][1], [-0.1, 0.6, 0.4], atol=1e-12)


def test_deepmimic_quaternion_is_w_x_y_z():
    char = parse_character(json.dumps(TOY_CHARACTER))
    s = np.sqrt(0.5)
    rot_y90 = [s, 0.0, s, 0.0]  # w, x, y, z: 90 deg about +y takes +z to +x
    motion = {"Frames": [_toy_frame(0.1, 1.0, rot_y90, [1, 0, 0, 0], 0.0),
                         _toy_frame(0.0, 1.0, rot_y90, [1, 0, 0, 0], 0.0)]}
    _, poses = parse_motion(json.dumps(motion), char)
    names, pos = deepmimic_forward_kinematics(char, poses)
    np.testing.assert_allclose(pos[0, names.index("right_hip")], [0.1, 1.0, 0.0], atol=1e-12)


def test_deepmimic_bad_input_raises_clear_errors():
    char = json.dumps(TOY_CHARACTER)
    ok = _toy_frame(0.1, 1.0, [1, 0, 0, 0], [1, 0, 0, 0], 0.0)
    with pytest.raises(DeepMimicError, match="not valid JSON"):
        read_deepmimic(char, (LOW / "deepmimic/humanoid3d_broken.txt").read_bytes())
    with pytest.raises(DeepMimicError, match="does not have"):
        read_deepmimic(char, json.dumps({"Frames": [ok, ok[:-1]]}))
    with pytest.raises(DeepMimicError, match="duration"):
        read_deepmimic(char, json.dumps({"Frames": [[0.0, *ok[1:]], ok, ok]}))
    with pytest.raises(DeepMimicError, match="degenerate quaternion"):
        zero = _toy_frame(0.0, 1.0, [0, 0, 0, 0], [1, 0, 0, 0], 0)
        read_deepmimic(char, json.dumps({"Frames": [ok, zero]}))
    no_foot = dict(TOY_CHARACTER, BodyDefs=[])
    with pytest.raises(DeepMimicError, match="foot box"):
        parse_character(json.dumps(no_foot))


def test_deepmimic_character_fixture_bones_sites_and_rig_map():
    char = parse_character(DM_CHAR.read_bytes())
    # SOURCES.md §6: knees 0.422 and ankles 0.410 below the hips, wrists 0.259 below the elbows
    att = {j.name: j.attach for j in char.joints}
    assert att["left_knee"][1] == pytest.approx(-0.421546)
    assert att["right_ankle"][1] == pytest.approx(-0.40987)
    assert att["right_hip"][2] > 0 > att["left_hip"][2]  # the right hip at +z: DeepMimic faces +x
    np.testing.assert_allclose(char.sites["left_ankle_toe"][1], [0.045 + 0.0885, -0.0225 - 0.0275, 0.0])
    np.testing.assert_allclose(char.sites["neck_head"][1], [0.0, 0.175, 0.0])
    names, pos, fps = read_deepmimic(DM_CHAR.read_bytes(), DM_ROLL.read_bytes())
    assert fps == 60.0 and detect_rig(names) == "deepmimic"
    # 121 frames over 2.016 s (frame 5 lasts 2/60 s): resampled onto 1/60 s
    assert pos.shape[0] == 121
    j = map_to_smpl(pos, names, "deepmimic")
    i = {n: k for k, n in enumerate(names)}
    # the derived joints are where the rig map says
    np.testing.assert_allclose(j[:, 3], 0.5 * (pos[:, i["root"]] + pos[:, i["chest"]]))
    np.testing.assert_allclose(j[:, 9], 0.5 * (pos[:, i["chest"]] + pos[:, i["neck"]]))
    neck = pos[:, i["neck"]]
    np.testing.assert_allclose(j[:, 13], neck + (pos[:, i["left_shoulder"]] - neck) / 3)
    np.testing.assert_allclose(j[:, 10], pos[:, i["left_ankle_toe"]])
    bl = bone_lengths(j)
    np.testing.assert_allclose(bl[:, 4], 0.421546, atol=1e-9)  # thigh (left hip -> knee)
    np.testing.assert_allclose(bl[:, 10], np.hypot(0.1335, 0.05), atol=1e-9)  # ankle -> toe site
    assert bl[:, 1:].min() > 0.05  # no coincident joints left for repair_coincident
    assert repair_coincident(j)[1] == []
    assert _left_is_plus_x(j)


def test_deepmimic_roll_heights_floor_and_facing():
    joints, fps, rig = load_deepmimic_joints(DM_CHAR.read_bytes(), DM_ROLL.read_bytes())
    # SOURCES.md §6: root 0.10-0.87 m; the roll stands, goes down and stands again
    assert joints[:, 0, 1].min() == pytest.approx(0.10, abs=0.01)
    assert joints[:, 0, 1].max() == pytest.approx(0.87, abs=0.01)
    # the foot sites stand on DeepMimic's floor (y = 0) in the standing first frame
    assert joints[0, [10, 11], 1].min() == pytest.approx(0.0, abs=0.02)
    head = joints[:, 15, 1]
    assert head[0] > 1.45 and head[-1] > 1.45 and head.min() < 0.3
    # facing: the forward roll travels along the body's forward direction (+Z after canonicalisation)
    c = canonicalize(joints)
    assert c[-1, 0, 2] - c[0, 0, 2] > 0.7


# --------------------------------------------------------------------------------------------- BVH rigs

def test_sfu_crawl_fixture_rig_units_heights():
    data = SFU_CRAWL.read_bytes()
    assert b"\r\n" in data  # the hierarchy has CRLF line ends
    joints, fps, rig = load_bvh_joints(data, "lowmotion-sfu", "0007_Crawling001")
    assert rig == "sfu" and RIG_UNITS["sfu"] == 0.0254 and fps == pytest.approx(10.0, rel=1e-3)
    bl = bone_lengths(joints)
    # inches -> metres: SFU's thigh (16.596 in) is the DeepMimic humanoid3d thigh, 0.4215 m
    assert np.median(bl[:, 4]) == pytest.approx(16.59631 * 0.0254, rel=1e-6)
    assert np.median(bl[:, 4]) == pytest.approx(0.421546, abs=1e-4)
    # SOURCES.md §6: standing head 1.51 m, lowest 0.21 m, ends on the floor (floor: lowest foot point;
    # the fixture keeps every 12th frame, so the minimum is coarser)
    h = _floor_head(joints)
    assert h[0] == pytest.approx(1.48, abs=0.03)
    assert h.min() < 0.25 and h[-1] < 0.3
    assert _left_is_plus_x(joints)
    # the rig map places SFU's missing spine1 / spine3 / collars itself: nothing coincident is left
    assert bl[:, 1:].min() > 0.02 and repair_coincident(joints)[1] == []


def test_sfu_map_choices_against_raw_joints():
    bvh = parse_bvh(SFU_CRAWL.read_bytes())
    pos = bvh_forward_kinematics(bvh)
    i = {n: k for k, n in enumerate(bvh.names)}
    # SFU's own Spine sits 0.039 in above the Hips, its Shoulders on the Neck: why they are not used
    assert np.linalg.norm(bvh.offsets[i["Spine"]]) < 0.05
    np.testing.assert_allclose(bvh.offsets[i["LeftShoulder"]], bvh.offsets[i["Neck"]])
    j = map_to_smpl(pos, bvh.names, "sfu")
    np.testing.assert_allclose(j[:, 3], 0.5 * (pos[:, i["Hips"]] + pos[:, i["Spine1"]]))
    np.testing.assert_allclose(j[:, 9], 0.5 * (pos[:, i["Spine1"]] + pos[:, i["Neck"]]))
    np.testing.assert_allclose(j[:, 14], pos[:, i["Neck"]] + (pos[:, i["RightArm"]] - pos[:, i["Neck"]]) / 3)
    np.testing.assert_allclose(j[:, [15, 16, 20, 10]], pos[:, [i["Head"], i["LeftArm"], i["LeftHand"],
                                                               i["LeftToeBase"]]])


def test_cmu_mb_fixture_crlf_tpose_units_heights():
    data = CMU_DUCK.read_bytes()
    assert b"\r\n" in data and b"LHipJoint" in data
    joints, fps, rig = load_bvh_joints(data, "lowmotion-cmu", "139_09")
    assert rig == "cmu_mb" and fps == pytest.approx(10.0, rel=1e-3)
    # line 0 is a T-pose; the glitch trim drops it (and its margin)
    trimmed, head, tail = trim_glitch_frames(joints, fps)
    assert head >= 1 and tail == 0
    bl = bone_lengths(trimmed)
    assert np.median(bl[:, 4]) == pytest.approx(np.hypot(2.38468, 6.55187) * 0.0254 / 0.45, rel=1e-6)
    assert 0.35 < np.median(bl[:, 4]) < 0.45  # ASF units -> metres: a 0.39 m thigh
    # ducking: head 1.28 -> 0.63 -> back up in ASF-unit metres (SOURCES.md quotes 1.49 -> 0.73 after scaling
    # standing to 1.5 m: the same ratio, 0.49; this rig's thorax has no length, so the raw torso is short)
    h = _floor_head(trimmed)
    assert h[0] == pytest.approx(1.28, abs=0.03)
    assert h.min() / h[0] == pytest.approx(0.73 / 1.49, abs=0.03)
    assert h[-1] > 1.2
    assert _left_is_plus_x(trimmed)
    j, done = repair_coincident(trimmed)
    assert done == [] and bl[:, 1:].min() > 0.02


def test_rig_detection_does_not_change_for_the_old_rigs():
    assert detect_rig(["Hips", "UpperLeg_L"]) == "bandai"
    assert detect_rig(["hip", "lThigh", "abdomen"]) == "cmu_daz"
    assert detect_rig(["hip", "lfemur", "lowerback"]) == "cmu_asf"
    assert detect_rig(["Hips", "LHipJoint", "LeftUpLeg", "Spine1"]) == "cmu_mb"
    assert detect_rig(["Hips", "LeftUpLeg", "Spine1"]) == "sfu"
    for rig in ("sfu", "cmu_mb", "deepmimic"):
        assert len(RIG_MAPS[rig]) == 22


def test_fps_override_77_14():
    assert FPS_OVERRIDES[("lowmotion-cmu", "77_14")] == 60.0


# --------------------------------------------------------------------------------------------- classify

def test_classify_lowmotion_members():
    m = classify("lowmotion/cmu/139_09.bvh")
    assert (m["kind"], m["source"], m["variant"], m["take"]) == ("bvh", "lowmotion", "lowmotion-cmu",
                                                                 "lowmotion/cmu/139_09")
    assert classify("lowmotion/sfu/0007_Crawling001.bvh")["source"] == "lowmotion"
    assert classify("lowmotion/deepmimic/humanoid3d_roll.txt")["kind"] == "deepmimic"
    assert classify("lowmotion/deepmimic/humanoid3d_character.txt")["kind"] == "deepmimic_character"
    assert classify("lowmotion/cmu/MANIFEST.txt") is None
    # the old sources are classified as before
    assert classify("cmu/przestr/data/07/07_01.bvh")["source"] == "cmu"
    assert classify("cmu/iclone/All_BVH/subjects/005/005_02.bvh")["variant"] == "iclone"


# ---------------------------------------------------------------------------------------- whole archive

def _archive():
    d = os.environ.get("MIC_SIM_MOCAP")
    if not d or not (Path(d) / ARCHIVE_NAME).is_file():
        pytest.skip(f"the real archive: set MIC_SIM_MOCAP to a folder holding {ARCHIVE_NAME}")
    return Path(d) / ARCHIVE_NAME


@pytest.fixture(scope="module")
def archive_joints():
    files = dict(iter_archive(_archive()))
    char = files["lowmotion/deepmimic/humanoid3d_character.txt"]
    out = {}
    for name, data in files.items():
        meta = classify(name)
        if meta is None or meta["kind"] not in ("bvh", "deepmimic"):
            continue
        if meta["kind"] == "bvh":
            out[meta["stem"]] = load_bvh_joints(data, meta["variant"], meta["stem"])
        else:
            out[meta["stem"]] = load_deepmimic_joints(char, data)
    return out


def test_archive_heights_against_sources_md(archive_joints):
    assert set(archive_joints) == ALL_STEMS
    j, fps, _ = archive_joints["0007_Crawling001"]
    # SOURCES.md's floor: the lowest point of the feet incl. the toe end sites (1.51 m / 0.21 m); here the
    # SMPL feet (toe bases) stand ~3 cm higher
    h = _floor_head(j)
    assert (h[0], h.min()) == (pytest.approx(1.48, abs=0.02), pytest.approx(0.17, abs=0.02))
    assert j.shape[0] == 1575 and fps == pytest.approx(120.0, rel=1e-3)
    h = _floor_head(archive_joints["0017_ParkourRoll001"][0])
    assert h.min() < 0.15 and h[0] > 1.35 and h[-1] > 1.35
    j, fps, _ = archive_joints["77_14"]
    assert fps == 60.0 and j.shape[0] == 991
    for stem, (lo, hi) in {"humanoid3d_crawl": (0.17, 0.40), "humanoid3d_roll": (0.10, 0.87)}.items():
        y = archive_joints[stem][0][:, 0, 1]
        assert (y.min(), y.max()) == (pytest.approx(lo, abs=0.01), pytest.approx(hi, abs=0.01))
    for stem, (a, b) in {"humanoid3d_getup_facedown": (0.09, 0.88),
                         "humanoid3d_getup_faceup": (0.12, 0.84)}.items():
        y = archive_joints[stem][0][:, 0, 1]  # lying (lowest root) -> standing (the last frame)
        assert (y.min(), y[-1]) == (pytest.approx(a, abs=0.01), pytest.approx(b, abs=0.01))
    # CMU 139_09 / 127_29: the ratios of SOURCES.md's scaled heights (1.49 -> 0.73 -> 1.58; 1.51 -> 0.91
    # -> 1.65) hold on the joints in metres
    j, fps, _ = archive_joints["139_09"]
    h = _floor_head(trim_glitch_frames(j, fps)[0])
    assert h.min() / h[0] == pytest.approx(0.73 / 1.49, abs=0.03)
    assert h[-1] / h[0] == pytest.approx(1.58 / 1.49, abs=0.03)
    j, fps, rig = archive_joints["127_29"]
    h = _floor_head(trim_glitch_frames(j, fps)[0])
    assert rig == "cmu_daz" and h.min() / h[0] == pytest.approx(0.91 / 1.51, abs=0.05)
