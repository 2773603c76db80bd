"""Gaussian diffusion with MDM's 1000-step cosine schedule (x0 parameterisation).

Reference: MDM `diffusion/gaussian_diffusion.py` (a port of openai guided-diffusion), spec
MDM-HUMANML3D-REFERENCE §2.6. The schedule is computed in float64 and kept as numpy arrays; torch
views in float32 are made on demand for the device of the data.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import torch

__all__ = ["cosine_alpha_bar", "cosine_betas", "frame_mask", "GaussianDiffusion"]


def cosine_alpha_bar(s: np.ndarray | float) -> np.ndarray:
    """ᾱ(s) = cos((s + 0.008) / 1.008 · π/2)² for s in [0, 1] (Nichol & Dhariwal 2021)."""
    return np.cos((np.asarray(s, dtype=np.float64) + 0.008) / 1.008 * math.pi / 2) ** 2


def cosine_betas(num_timesteps: int = 1000, max_beta: float = 0.999) -> np.ndarray:
    """β_i = min(1 − ᾱ((i+1)/T) / ᾱ(i/T), max_beta), float64, shape (T,)."""
    if num_timesteps < 1:
        raise ValueError(f"num_timesteps must be >= 1, got {num_timesteps}")
    i = np.arange(num_timesteps, dtype=np.float64)
    betas = 1.0 - cosine_alpha_bar((i + 1) / num_timesteps) / cosine_alpha_bar(i / num_timesteps)
    return np.minimum(betas, max_beta)


def frame_mask(
    lengths: torch.Tensor | None,
    frames: int,
    batch: int | None = None,
    device: torch.device | str | None = None,
) -> torch.Tensor:
    """(B, F) bool mask, True on the valid rows ``f < lengths[b]``; all True when lengths is None."""
    if lengths is None:
        if batch is None:
            raise ValueError("frame_mask needs either lengths or batch")
        return torch.ones(batch, frames, dtype=torch.bool, device=device)
    lengths = torch.as_tensor(lengths, device=device)
    if lengths.ndim != 1:
        raise ValueError(f"lengths must be 1-D, got shape {tuple(lengths.shape)}")
    if (lengths < 1).any() or (lengths > frames).any():
        raise ValueError(f"lengths must lie in [1, {frames}], got {lengths.tolist()}")
    return torch.arange(frames, device=lengths.device)[None, :] < lengths[:, None]


class GaussianDiffusion:
    """Forward process, x0/eps conversions and the masked x0 training loss.

    ``alphas_cumprod[t]`` is ᾱ_t for original timesteps t = 0 … T−1 (t = 0 is the least noisy).
    """

    def __init__(self, num_timesteps: int = 1000, schedule: str = "cosine"):
        if schedule != "cosine":
            raise ValueError(f"only the cosine schedule is implemented, got {schedule!r}")
        self.num_timesteps = int(num_timesteps)
        self.schedule = schedule
        self.betas = cosine_betas(self.num_timesteps)
        self.alphas = 1.0 - self.betas
        self.alphas_cumprod = np.cumprod(self.alphas)
        self.alphas_cumprod_prev = np.append(1.0, self.alphas_cumprod[:-1])
        # FIXED_SMALL posterior variance β̃_t (used only for reference / DDPM comparisons).
        self.posterior_variance = self.betas * (1.0 - self.alphas_cumprod_prev) / (1.0 - self.alphas_cumprod)
        self._cache: dict[tuple, torch.Tensor] = {}

    # -- helpers -------------------------------------------------------------------------------
    def _ab(self, t: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
        """ᾱ_t gathered for a (B,) long tensor, shaped (B, 1, 1, ...) to broadcast against ``like``."""
        key = (like.device, like.dtype)
        if key not in self._cache:
            self._cache[key] = torch.as_tensor(self.alphas_cumprod, dtype=like.dtype, device=like.device)
        t = torch.as_tensor(t, device=like.device).long()
        if t.ndim == 0:
            t = t.expand(like.shape[0])
        if (t < 0).any() or (t >= self.num_timesteps).any():
            raise ValueError(f"timesteps must lie in [0, {self.num_timesteps - 1}]")
        return self._cache[key][t].reshape(-1, *([1] * (like.ndim - 1)))

    def sample_timesteps(
        self, batch: int, generator: torch.Generator | None = None, device: torch.device | str | None = None
    ) -> torch.Tensor:
        """Uniform t ~ U{0, …, T−1} (MDM's UniformSampler)."""
        return torch.randint(0, self.num_timesteps, (batch,), generator=generator).to(device)

    # -- forward process and conversions -----------------------------------------------------------
    def q_sample(self, x0: torch.Tensor, t: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """x_t = √ᾱ_t · x0 + √(1 − ᾱ_t) · ε."""
        ab = self._ab(t, x0)
        return ab.sqrt() * x0 + (1.0 - ab).sqrt() * noise

    def eps_from_x0(self, x_t: torch.Tensor, t: torch.Tensor, x0: torch.Tensor) -> torch.Tensor:
        """ε = (x_t − √ᾱ_t · x̂0) / √(1 − ᾱ_t) (guided-diffusion `_predict_eps_from_xstart`)."""
        ab = self._ab(t, x_t)
        return (x_t - ab.sqrt() * x0) / (1.0 - ab).sqrt()

    def x0_from_eps(self, x_t: torch.Tensor, t: torch.Tensor, eps: torch.Tensor) -> torch.Tensor:
        ab = self._ab(t, x_t)
        return (x_t - (1.0 - ab).sqrt() * eps) / ab.sqrt()

    def score_from_x0(self, x_t: torch.Tensor, t: torch.Tensor, x0: torch.Tensor) -> torch.Tensor:
        """∇ log p_t(x_t) = −ε / √(1 − ᾱ_t) (Tweedie)."""
        ab = self._ab(t, x_t)
        return -self.eps_from_x0(x_t, t, x0) / (1.0 - ab).sqrt()

    # -- training ---------------------------------------------------------------------------
    def training_loss(
        self,
        model_fn: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
        x0: torch.Tensor,
        lengths: torch.Tensor | None,
        t: torch.Tensor,
        noise: torch.Tensor,
        weighting: str = "x0",
        extra: Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor] | None = None,
        channel_weights: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Masked MSE on x0 over the valid frames, normalised by (#valid frames × D) (MDM `masked_l2`).

        ``channel_weights`` (D,) >= 0 weight the squared error per channel; the sum is then divided by
        Σ w instead of D, so equal weights give MDM's loss exactly.

        ``weighting="v"`` multiplies sample b's loss by 1 / (1 − ᾱ_t) (= SNR + 1): for the "skip"
        parameterisation this is the v-prediction loss, which trains the correction head uniformly
        over t (the unweighted x0 loss gives the low-noise steps almost no signal, leaving residual
        noise = jitter in the samples). ``extra(x̂0, x0, mask) -> (B,)`` is added after the weighting,
        unweighted as MDM adds its geometric losses (the 1 / (1 − ᾱ_t) factor reaches 2.5e4 at t = 0
        and would let those terms swamp the low-noise steps); this class knows nothing of them.
        Returns the per-sample loss (B,); the caller averages.
        """
        x_t = self.q_sample(x0, t, noise)
        pred = model_fn(x_t, t)
        mask = frame_mask(lengths, x0.shape[1], x0.shape[0], x0.device).to(pred.dtype)
        if channel_weights is None:
            se = ((pred - x0) ** 2).sum(-1) * mask
            denom = x0.shape[-1]
        else:
            w = torch.as_tensor(channel_weights, dtype=pred.dtype, device=pred.device)
            if w.shape != (x0.shape[-1],) or (w < 0).any() or w.sum() <= 0:
                raise ValueError(f"channel_weights must be ({x0.shape[-1]},), >= 0 and not all 0")
            se = (((pred - x0) ** 2) * w).sum(-1) * mask
            denom = w.sum()
        loss = se.sum(-1) / (mask.sum(-1) * denom)
        if weighting == "v":
            loss = loss / (1.0 - self._ab(t, loss))
        elif weighting != "x0":
            raise ValueError(f"weighting must be 'x0' or 'v', got {weighting!r}")
        if extra is not None:
            loss = loss + extra(pred, x0, mask)
        return loss
