"""mic_sim.metrics: skating, max acceleration, C.Err, unsuccess and pass rates, FID / R-precision /
diversity with our own text-motion evaluator (``mic_sim.metrics.evaluator``, imported on demand)."""

from .quality import (
    constraint_error,
    max_acceleration,
    pass_rate,
    quality_summary,
    skating_ratio,
    unsuccess_rate,
)
from .t2m import (
    activation_statistics,
    calculate_top_k,
    diversity,
    euclidean_distance_matrix,
    fid,
    frechet_distance,
    r_precision,
)

__all__ = [
    "constraint_error", "max_acceleration", "pass_rate", "quality_summary", "skating_ratio",
    "unsuccess_rate", "activation_statistics", "calculate_top_k", "diversity", "euclidean_distance_matrix",
    "fid", "frechet_distance", "r_precision",
]
