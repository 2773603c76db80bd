"""Feature normalisation statistics with HumanML3D's per-group std (spec MDM-HUMANML3D-REFERENCE §1.6)."""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from . import quaternion as Q
from .features import FEATURE_DIM, FEATURE_SLICES

STD_EPS = 1e-8  # a group whose std is (numerically) 0 would make normalisation divide by zero


@dataclass
class FeatureStats:
    """Mean and std ``(263,)`` float32; ``features_norm = (features - mean) / std``."""

    mean: np.ndarray
    std: np.ndarray

    def __post_init__(self):
        self.mean = np.asarray(self.mean, dtype=np.float32).reshape(-1)
        self.std = np.asarray(self.std, dtype=np.float32).reshape(-1)
        if self.mean.shape != (FEATURE_DIM,) or self.std.shape != (FEATURE_DIM,):
            raise ValueError(f"FeatureStats: mean/std must be ({FEATURE_DIM},), got {self.mean.shape}, "
                             f"{self.std.shape}")
        if not (np.all(np.isfinite(self.mean)) and np.all(np.isfinite(self.std))):
            raise ValueError("FeatureStats: mean/std contain NaN or inf")
        if np.any(self.std <= 0):
            raise ValueError("FeatureStats: std must be > 0 everywhere")

    @classmethod
    def from_features(cls, features, eps: float = STD_EPS) -> FeatureStats:
        """Mean/std over all rows of a list of ``(F, 263)`` arrays; std replaced by its mean per group.

        Clips with NaN/inf are skipped (as HumanML3D's cal_mean_variance does); ``eps`` floors the std.
        """
        clips = [np.asarray(f, dtype=np.float64).reshape(-1, FEATURE_DIM) for f in features]
        clips = [c for c in clips if c.size and np.all(np.isfinite(c))]
        if not clips:
            raise ValueError("FeatureStats.from_features: no finite feature rows")
        data = np.concatenate(clips, axis=0)
        mean = data.mean(0)
        std = data.std(0)
        for sl in FEATURE_SLICES.values():
            std[sl] = std[sl].mean()
        return cls(mean, np.maximum(std, eps))

    def _cast(self, x):
        if Q.is_torch(x):
            torch = Q._xp(x)
            return (torch.as_tensor(self.mean, dtype=x.dtype, device=x.device),
                    torch.as_tensor(self.std, dtype=x.dtype, device=x.device))
        return self.mean, self.std

    def normalize(self, features):
        """``(features - mean) / std`` for numpy or torch ``(..., 263)``."""
        mean, std = self._cast(features)
        return (features - mean) / std

    def denormalize(self, features_norm):
        """``features_norm * std + mean`` for numpy or torch ``(..., 263)``."""
        mean, std = self._cast(features_norm)
        return features_norm * std + mean

    def save(self, path: str | os.PathLike) -> None:
        """Write ``path`` (.npz with ``mean`` and ``std``)."""
        np.savez(path, mean=self.mean, std=self.std)

    @classmethod
    def load(cls, path: str | os.PathLike) -> FeatureStats:
        """Read a .npz with ``mean`` and ``std`` (e.g. DATA_DIR/stats.npz).

        A HumanML3D folder has no stats.npz: for ``ROOT/stats.npz`` that does not exist (or for ``ROOT``
        itself) where ROOT holds ``Mean.npy`` and ``Std.npy``, those are read instead, so code that
        loads ``DATA_DIR / "stats.npz"`` takes a HumanML3D folder unchanged."""
        from mic_sim.data.humanml3d import load_humanml3d_stats, stats_path_fallback

        root = stats_path_fallback(path)
        if root is not None:
            return load_humanml3d_stats(root)
        with np.load(path) as z:
            missing = {"mean", "std"} - set(z.files)
            if missing:
                raise ValueError(f"FeatureStats.load: {path} lacks {sorted(missing)}")
            return cls(z["mean"], z["std"])
