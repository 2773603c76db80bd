"""mic_sim.control: MIC, Motion-Inference-as-Control (path-integral Eq. 9, gradient Eq. 10,
feedback regulator Eq. 11, control allocator Eqs. 12-13, injection Eq. 4)."""

from .allocator import allocate, average, weighted_sum
from .config import MICConfig
from .controller import MICController, StepRecord, control_sigma
from .gradient import Timer, objective_controls
from .path_integral import (
    DiagonalGaussianProposal,
    effective_sample_size,
    importance_weights,
    path_integral_control,
)
from .regulator import FeedbackRegulator
from .sample import mic_sample

__all__ = [
    "MICConfig",
    "MICController",
    "mic_sample",
    "StepRecord",
    "control_sigma",
    "allocate",
    "weighted_sum",
    "average",
    "FeedbackRegulator",
    "DiagonalGaussianProposal",
    "importance_weights",
    "path_integral_control",
    "effective_sample_size",
    "objective_controls",
    "Timer",
]
