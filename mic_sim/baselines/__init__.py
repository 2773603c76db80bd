"""mic_sim.baselines: every comparison row of the paper (and MIC itself) behind one ``Method`` interface."""

from .api import TaskBatch, resolve_task_batch, run_method_on_task
from .base import Chain, Method, MethodError, MethodOutput, differentiable_terms
from .noise_opt import NoiseOptResult, noise_regularize_1d, optimize_noise
from .registry import METHODS, get_method, method_metadata

__all__ = [
    "METHODS",
    "get_method",
    "method_metadata",
    "Method",
    "MethodOutput",
    "MethodError",
    "Chain",
    "differentiable_terms",
    "optimize_noise",
    "NoiseOptResult",
    "noise_regularize_1d",
    "run_method_on_task",
    "resolve_task_batch",
    "TaskBatch",
]
