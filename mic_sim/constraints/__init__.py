"""mic_sim.constraints: one interface for objective and criterion constraints (docs/ARCHITECTURE.md)."""

from .base import (
    KINDS,
    Constraint,
    CriterionConstraint,
    ObjectiveConstraint,
    Scope,
    as_joints_batch,
    as_lengths,
    valid_frame_mask,
)
from .criteria import (
    DEFAULT_MAX_SKATING,
    FootSkatingCriterion,
    SimulationCheckCriterion,
    SoftFootSkating,
    SoftZoneEntries,
    SuccessCriterion,
    ZoneEntryCriterion,
    constraint_kinds,
)
from .geometry import (
    apply_rigid,
    fit_vertical_plane,
    goal_rigid_transform,
    plane_rigid_transform,
    relax_plane_goal,
    relax_segment_goal,
    relaxed_segment_goal,
)
from .objectives import (
    AreaConstraint,
    BarClearance,
    CompositeObjective,
    KeyframeHeight,
    KeyframePositions,
    OverheadBarrier,
    PlaneConstraint,
    keyframe_indices,
    resolve_keyframes,
    travel_direction,
)
from .rules import foot_skating_flags, foot_skating_ratio, zone_entries

__all__ = [
    "KINDS", "Constraint", "CriterionConstraint", "ObjectiveConstraint", "Scope", "as_joints_batch",
    "as_lengths", "valid_frame_mask", "DEFAULT_MAX_SKATING", "FootSkatingCriterion",
    "SimulationCheckCriterion", "SoftFootSkating", "SoftZoneEntries", "SuccessCriterion",
    "ZoneEntryCriterion", "constraint_kinds", "apply_rigid", "fit_vertical_plane", "goal_rigid_transform",
    "plane_rigid_transform", "relax_plane_goal", "relax_segment_goal", "relaxed_segment_goal",
    "AreaConstraint", "BarClearance", "CompositeObjective", "KeyframeHeight", "KeyframePositions",
    "OverheadBarrier", "PlaneConstraint", "keyframe_indices", "resolve_keyframes", "travel_direction",
    "foot_skating_flags", "foot_skating_ratio", "zone_entries",
]
