"""Feedback regulator (MIC Eq. 11): integral action on the normalised constraint violation.

    c~_k,t = max(0, v_k(x0_hat_t))                 violation of the current Tweedie estimate
    s_k,t  = beta s_k,t-1 + (1 - beta) c~_k,t       EMA running scale (s starts at the first c~ > 0)
    c_k,t  = c~_k,t / s_k,t   (0 when c~ = 0)       comparable across constraints, <= 1 / (1 - beta)
    W_k,t+1 = clip(W_k,t + gamma c_k,t, 0, W_max)   Eq. 11

Everything is per motion and per constraint, shape (N, K): a motion's weights never depend on the
other motions of the batch. Once a constraint is satisfied (c~ = 0, or <= ``satisfied_tol``) its
weight stops growing and stays where it is.
"""

from __future__ import annotations

import numpy as np

__all__ = ["FeedbackRegulator"]


class FeedbackRegulator:
    """Holds W (N, K) and the EMA scales; ``update(violations)`` applies Eq. 11 once."""

    def __init__(self, num_motions: int, num_constraints: int, w_init: float = 1.0, w_max: float = 3.0,
                 gamma: float = 0.05, ema_rate: float = 0.9, satisfied_tol: float = 0.0,
                 enabled: bool = True):
        if not 0 <= w_init <= w_max:
            raise ValueError(f"need 0 <= w_init <= w_max, got {w_init}, {w_max}")
        if gamma < 0 or not 0 <= ema_rate < 1:
            raise ValueError(f"need gamma >= 0 and 0 <= ema_rate < 1, got {gamma}, {ema_rate}")
        self.w_max, self.gamma, self.beta = float(w_max), float(gamma), float(ema_rate)
        self.tol, self.enabled = float(satisfied_tol), bool(enabled)
        self.weights = np.full((num_motions, num_constraints), float(w_init))
        self.scale = np.zeros((num_motions, num_constraints))

    def normalised(self, violations: np.ndarray) -> np.ndarray:
        """Update the EMA scale with c~ and return c = c~ / s (N, K); does not touch W."""
        v = np.asarray(violations, dtype=np.float64)
        if v.shape != self.weights.shape:
            raise ValueError(f"violations shape {v.shape} != {self.weights.shape}")
        # A non-finite violation (NaN motion) counts as maximally violated, not as satisfied.
        c_tilde = np.where(np.isfinite(v), np.maximum(v, 0.0), np.inf)
        c_tilde = np.where(c_tilde <= self.tol, 0.0, c_tilde)
        finite = np.isfinite(c_tilde)
        fresh = (self.scale <= 0) & (c_tilde > 0) & finite
        ema = self.beta * self.scale + (1 - self.beta) * np.where(finite, c_tilde, 0)
        scale = np.where(fresh, c_tilde, ema)
        self.scale = np.where(finite, scale, self.scale)
        with np.errstate(divide="ignore", invalid="ignore"):
            c = np.where(c_tilde > 0, c_tilde / np.maximum(self.scale, 1e-12), 0.0)
        return np.where(finite, c, 1.0 / (1.0 - self.beta))

    def update(self, violations: np.ndarray) -> np.ndarray:
        """Eq. 11 for one step; returns the normalised violations c (N, K). No-op on W when disabled."""
        c = self.normalised(violations)
        if self.enabled:
            self.weights = np.clip(self.weights + self.gamma * c, 0.0, self.w_max)
        return c
