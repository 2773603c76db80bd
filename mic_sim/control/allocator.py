"""Control allocator (MIC Eqs. 12-13) and the ablations' combination rules.

Eq. 12: u_t = argmin_u sum_k || W_k (M_k u - M_k u_k) ||^2 + lambda ||u||^2, with M_k a diagonal 0/1
mask of the k-th constraint's scope over the flattened (F, D) control. Eq. 13 is its closed form
u_t = (sum_k W_k^2 M_k^T M_k + lambda I)^-1 sum_k W_k^2 M_k^T M_k u_k; because every M_k is diagonal
(and M^T M = M for a 0/1 mask) the inverse is element-wise:

    u_t[e] = sum_k W_k^2 m_k[e] u_k[e] / (sum_k W_k^2 m_k[e] + lambda)

An element no constraint covers gets 0 (also when lambda = 0, where the problem leaves it free and
the minimum-norm solution is 0).
"""

from __future__ import annotations

import torch

__all__ = ["allocate", "weighted_sum", "average"]


def _check(controls: torch.Tensor, weights: torch.Tensor) -> None:
    if controls.ndim < 3:
        raise ValueError(f"controls must be (N, K, ...), got shape {tuple(controls.shape)}")
    if weights.shape != controls.shape[:2]:
        raise ValueError(f"weights shape {tuple(weights.shape)} != (N, K) = {tuple(controls.shape[:2])}")


def allocate(controls: torch.Tensor, masks: torch.Tensor, weights: torch.Tensor, lam: float) -> torch.Tensor:
    """Eq. 13, element-wise: controls (N, K, F, D), masks (K, F, D) or (N, K, F, D) bool/0-1,
    weights (N, K) >= 0 -> applied control (N, F, D)."""
    _check(controls, weights)
    if lam < 0:
        raise ValueError(f"lambda must be >= 0, got {lam}")
    m = masks.to(controls.dtype)
    if m.ndim == controls.ndim - 1:
        m = m.unsqueeze(0)
    if m.shape[-controls.ndim + 1:] != controls.shape[1:]:
        raise ValueError(f"masks shape {tuple(masks.shape)} does not match controls {tuple(controls.shape)}")
    w2 = (weights.to(controls.dtype) ** 2).reshape(*weights.shape, *([1] * (controls.ndim - 2)))
    num = (w2 * m * controls).sum(1)
    den = (w2 * m).sum(1) + lam
    return torch.where(den > 0, num / den.clamp_min(1e-30), torch.zeros_like(num))


def weighted_sum(controls: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """"w/o allocation": u = sum_k W_k u_k (the naive combination the paper starts from, Sec. 3.3)."""
    _check(controls, weights)
    w = weights.to(controls.dtype).reshape(*weights.shape, *([1] * (controls.ndim - 2)))
    return (w * controls).sum(1)


def average(controls: torch.Tensor) -> torch.Tensor:
    """"w/o coordination": the plain average of the control signals."""
    if controls.ndim < 3:
        raise ValueError(f"controls must be (N, K, ...), got shape {tuple(controls.shape)}")
    return controls.mean(1)
