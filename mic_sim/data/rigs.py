"""Rig maps from the source skeletons onto the 22 SMPL / HumanML3D joints (SOURCES.md §4).

Every map lists, per SMPL joint in HumanML3D order, the source joint whose world position is used
(BVH: the joint, ``<name>_end`` for an End Site; ASF: the start point of the named bone; DeepMimic: the
joint or a site of ``mic_sim.data.deepmimic``). A joint the source lacks is written ``(a, b, t)``: it is
placed at ``P[a] + t (P[b] - P[a])`` between two source joints (``Derived``); each such entry says why.
"""

from __future__ import annotations

import numpy as np

from mic_sim.motion.skeleton import NUM_JOINTS, PARENTS

INCH = 0.0254
ASF_UNIT = INCH / 0.45  # metres per CMU/HDM05 ASF length unit

Derived = tuple[str, str, float]  # (a, b, t): P[a] + t (P[b] - P[a])

RIG_MAPS: dict[str, tuple[str | Derived, ...]] = {
    "bandai": (
        "Hips", "UpperLeg_L", "UpperLeg_R", "Spine", "LowerLeg_L", "LowerLeg_R", "Chest", "Foot_L",
        "Foot_R", "Chest", "Toes_L", "Toes_R", "Neck", "Shoulder_L", "Shoulder_R", "Head", "UpperArm_L",
        "UpperArm_R", "LowerArm_L", "LowerArm_R", "Hand_L", "Hand_R",
    ),
    "cmu_daz": (
        "hip", "lThigh", "rThigh", "abdomen", "lShin", "rShin", "chest", "lFoot", "rFoot", "chest",
        "lFoot_end", "rFoot_end", "neck", "lCollar", "rCollar", "head", "lShldr", "rShldr", "lForeArm",
        "rForeArm", "lHand", "rHand",
    ),
    # CMU ASF joint names; the BVH conversion (przestr 16_*) calls the root "hip", the ASF "root".
    "cmu_asf": (
        "hip", "lfemur", "rfemur", "lowerback", "ltibia", "rtibia", "upperback", "lfoot", "rfoot",
        "thorax", "ltoes", "rtoes", "lowerneck", "lclavicle", "rclavicle", "head", "lhumerus", "rhumerus",
        "lradius", "rradius", "lwrist", "rwrist",
    ),
    "cmu_iclone": (
        "CC_Base_Hip", "CC_Base_L_Thigh", "CC_Base_R_Thigh", "CC_Base_Waist", "CC_Base_L_Calf",
        "CC_Base_R_Calf", "CC_Base_Spine01", "CC_Base_L_Foot", "CC_Base_R_Foot", "CC_Base_Spine02",
        "CC_Base_L_ToeBase", "CC_Base_R_ToeBase", "CC_Base_NeckTwist01", "CC_Base_L_Clavicle",
        "CC_Base_R_Clavicle", "CC_Base_Head", "CC_Base_L_Upperarm", "CC_Base_R_Upperarm",
        "CC_Base_L_Forearm", "CC_Base_R_Forearm", "CC_Base_L_Hand", "CC_Base_R_Hand",
    ),
    # SFU (lowmotion/sfu, SOURCES.md §6): Hips, Spine, Spine1, Neck, Head, Left/RightShoulder, Arm,
    # ForeArm, Hand, UpLeg, Leg, Foot, ToeBase; inches. SFU has no separate spine1 / spine3 / collar:
    # its "Spine" sits 1 mm above "Hips" and both "Shoulder"s sit on "Neck" (same OFFSET from Spine1).
    "sfu": (
        "Hips", "LeftUpLeg", "RightUpLeg",
        ("Hips", "Spine1", 0.5),  # spine1: halfway pelvis -> spine2 (SFU "Spine" is on the pelvis)
        "LeftLeg", "RightLeg", "Spine1", "LeftFoot", "RightFoot",
        ("Spine1", "Neck", 0.5),  # spine3: halfway spine2 -> neck (SFU has one joint there)
        "LeftToeBase", "RightToeBase", "Neck",
        ("Neck", "LeftArm", 1 / 3),  # left collar: 1/3 neck -> shoulder (SFU's sits on the neck)
        ("Neck", "RightArm", 1 / 3),  # right collar: likewise
        "Head", "LeftArm", "RightArm", "LeftForeArm", "RightForeArm", "LeftHand", "RightHand",
    ),
    # CMU's own BVH conversion (cgspeed "MotionBuilder-friendly", lowmotion/cmu 139_09 and 77_14): the ASF
    # bones renamed (LHipJoint, LeftUpLeg = lfemur, LeftLeg = ltibia, LeftFoot, LeftToeBase, LowerBack,
    # Spine = upperback, Spine1 = thorax, Neck = lowerneck, Neck1, Head, LeftShoulder = lclavicle, LeftArm
    # = lhumerus, LeftForeArm = lradius, LeftHand = lwrist); ASF units. LowerBack has a zero OFFSET from
    # Hips, and Neck and both Shoulders a zero OFFSET from Spine1 (the thorax bone has no length here).
    "cmu_mb": (
        "Hips", "LeftUpLeg", "RightUpLeg",
        ("Hips", "Spine", 0.5),  # spine1: halfway pelvis -> spine2 (LowerBack starts on the pelvis)
        "LeftLeg", "RightLeg", "Spine", "LeftFoot", "RightFoot",
        ("Spine", "Neck", 0.5),  # spine3: halfway spine2 -> neck (Spine1 starts on the neck)
        "LeftToeBase", "RightToeBase", "Neck",
        ("Neck", "LeftArm", 1 / 3),  # left collar: 1/3 neck -> shoulder (LeftShoulder starts on the neck)
        ("Neck", "RightArm", 1 / 3),  # right collar: likewise
        "Head", "LeftArm", "RightArm", "LeftForeArm", "RightForeArm", "LeftHand", "RightHand",
    ),
    # DeepMimic humanoid3d (lowmotion/deepmimic): root, chest, neck, hips, knees, ankles, shoulders,
    # elbows, wrists; metres. It has one chest and one neck joint and no toe, head or collar joint.
    "deepmimic": (
        "root", "left_hip", "right_hip",
        ("root", "chest", 0.5),  # spine1: halfway root -> chest joint (0.236 m up the pelvis)
        "left_knee", "right_knee", "chest", "left_ankle", "right_ankle",
        ("chest", "neck", 0.5),  # spine3: halfway chest -> neck joint (one rigid chest body)
        "left_ankle_toe", "right_ankle_toe",  # feet: front bottom edge of the foot box (a site)
        "neck",
        ("neck", "left_shoulder", 1 / 3),  # left collar: 1/3 neck -> shoulder, on the chest body
        ("neck", "right_shoulder", 1 / 3),  # right collar: likewise
        "neck_head",  # head: centre of the head sphere the neck joint drives (a site)
        "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
    ),
}

# File units -> metres. ASF/AMC positions come out of the reader in metres already.
RIG_UNITS = {"bandai": 0.01, "cmu_daz": 0.01, "cmu_asf": ASF_UNIT, "cmu_iclone": 0.01, "hdm05": 1.0,
             "sfu": INCH, "cmu_mb": ASF_UNIT, "deepmimic": 1.0}

# Below this median length (m) two SMPL joints count as coincident.
COINCIDENT = 0.01


class RigError(ValueError):
    """The skeleton matches no known rig, or a mapped joint is missing."""


def detect_rig(names: list[str]) -> str:
    s = set(names)
    if "UpperLeg_L" in s and "Hips" in s:
        return "bandai"
    if "CC_Base_Hip" in s:
        return "cmu_iclone"
    if "lThigh" in s:
        return "cmu_daz"
    if "lfemur" in s and ("hip" in s or "root" in s):
        return "cmu_asf"
    if "LHipJoint" in s and "LeftUpLeg" in s and "Hips" in s:
        return "cmu_mb"
    if "LeftUpLeg" in s and "Hips" in s and "Spine1" in s:
        return "sfu"
    if "left_hip" in s and "chest" in s and "root" in s:
        return "deepmimic"
    raise RigError(f"unknown rig (joints {sorted(s)[:6]}...)")


def map_to_smpl(positions: np.ndarray, names: list[str], rig: str | None = None) -> np.ndarray:
    """Source positions ``(T, J, 3)`` -> SMPL-22 ``(T, 22, 3)`` in the same units."""
    rig = rig or detect_rig(names)
    table = list(RIG_MAPS[rig])
    if rig == "cmu_asf" and "hip" not in names:
        table[0] = "root"  # ASF/AMC reader output
    index = {n: i for i, n in enumerate(names)}
    needed = [n for e in table for n in ((e[0], e[1]) if isinstance(e, tuple) else (e,))]
    missing = sorted({n for n in needed if n not in index})
    if missing:
        raise RigError(f"rig {rig}: missing joints {missing}")
    out = np.empty(positions.shape[:-2] + (len(table), positions.shape[-1]), dtype=positions.dtype)
    for k, e in enumerate(table):
        if isinstance(e, tuple):
            a, b, t = positions[..., index[e[0]], :], positions[..., index[e[1]], :], e[2]
            out[..., k, :] = a + t * (b - a)
        else:
            out[..., k, :] = positions[..., index[e], :]
    return out


def _median_dist(joints: np.ndarray, a: int, b: int) -> float:
    return float(np.median(np.linalg.norm(joints[:, a] - joints[:, b], axis=-1)))


def repair_coincident(joints: np.ndarray, tol: float = COINCIDENT) -> tuple[np.ndarray, list[str]]:
    """Re-place duplicated joints along their chain (SOURCES.md §4, "Zero-length bones").

    Checked in chain order, each only when detected (median distance < ``tol`` metres):
    spine1 = pelvis -> spine1 halfway pelvis..spine2; spine3 = spine2 or spine3 = neck -> spine3
    halfway spine2..neck; a collar on spine3 or neck -> collar 1/3 of the way neck..shoulder.
    Returns the repaired copy and the list of repairs made.
    """
    j = np.array(joints, dtype=np.float64, copy=True)
    done = []
    if _median_dist(j, 3, 0) < tol:
        j[:, 3] = j[:, 0] + 0.5 * (j[:, 6] - j[:, 0])
        done.append("spine1")
    if _median_dist(j, 9, 6) < tol or _median_dist(j, 9, 12) < tol:
        j[:, 9] = j[:, 6] + 0.5 * (j[:, 12] - j[:, 6])
        done.append("spine3")
    for collar, shoulder in ((13, 16), (14, 17)):
        if _median_dist(j, collar, 9) < tol or _median_dist(j, collar, 12) < tol:
            j[:, collar] = j[:, 12] + (j[:, shoulder] - j[:, 12]) / 3.0
            done.append("left_collar" if collar == 13 else "right_collar")
    return j, done


def check_bones(joints: np.ndarray, tol: float = COINCIDENT) -> None:
    """Raise RigError if any SMPL bone still has (median) length below ``tol``."""
    for child in range(1, NUM_JOINTS):
        d = _median_dist(joints, child, PARENTS[child])
        if d < tol:
            raise RigError(f"bone {PARENTS[child]}->{child} has length {d:.4f} m")
