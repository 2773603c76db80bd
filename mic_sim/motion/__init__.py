"""mic_sim.motion: skeleton, quaternions, HumanML3D 263-D codec, FK/IK, feature statistics."""

from .features import (
    FEATURE_DIM,
    FEATURE_SLICES,
    FEET_THRESHOLD,
    FOOT_CONTACT_JOINTS,
    canonicalize,
    decode,
    encode,
    feature_mask,
    foot_contacts,
    local_vel_slice,
    ric_slice,
    rot6d_slice,
)
from .retarget import forward_kinematics, inverse_kinematics, offsets_from_joints, uniform_skeleton
from .skeleton import (
    CANONICAL_BONE_LENGTHS,
    CANONICAL_OFFSETS,
    FACE_JOINTS,
    FEET,
    FPS,
    JOINT_NAMES,
    KINEMATIC_CHAIN,
    MAX_FRAMES,
    NUM_JOINTS,
    PARENTS,
    RAW_OFFSETS,
    bone_lengths,
    mirror_joints,
)
from .stats import FeatureStats

__all__ = [
    "FEATURE_DIM", "FEATURE_SLICES", "FEET_THRESHOLD", "FOOT_CONTACT_JOINTS", "canonicalize", "decode",
    "encode", "feature_mask", "foot_contacts", "local_vel_slice", "ric_slice", "rot6d_slice",
    "forward_kinematics", "inverse_kinematics", "offsets_from_joints", "uniform_skeleton",
    "CANONICAL_BONE_LENGTHS", "CANONICAL_OFFSETS", "FACE_JOINTS", "FEET", "FPS", "JOINT_NAMES",
    "KINEMATIC_CHAIN", "MAX_FRAMES", "NUM_JOINTS", "PARENTS", "RAW_OFFSETS", "bone_lengths",
    "mirror_joints", "FeatureStats",
]
