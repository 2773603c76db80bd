"""Gradient control for objectives (MIC Eq. 10) and the per-part timer the controller reports.

Eq. 10: u_t dt = sigma(t) grad_z log p(d | z_hat), with log p(d | z) = -scale * loss(z) and z_hat the
Tweedie estimate of the current state. In the discrete DDIM step this is the noise-unit control

    u_k = -sigma_c * scale * grad loss_k(to_joints(x0_hat(x_t)))

which the controller injects as the mean shift sigma_c * u (so the step mean moves by
-sigma_c^2 scale grad loss: the Gaussian step kernel N(mean, sigma_c^2) tilted by p(d | .)).

``wrt="xt"`` (default): the gradient w.r.t. the state x_t through the denoiser, as Eq. 10 writes it
(one denoiser forward + backward per step for all objectives together). ``wrt="x0"``: w.r.t. x0_hat,
taking d x0_hat / d x_t as the identity; no denoiser backward (cheaper, stronger at high noise).
"""

from __future__ import annotations

import time
from collections import defaultdict
from collections.abc import Callable, Sequence
from contextlib import contextmanager

import torch

__all__ = ["Timer", "objective_controls"]


class Timer:
    """Accumulates wall time (time.perf_counter) per named part."""

    def __init__(self):
        self.totals: dict[str, float] = defaultdict(float)

    @contextmanager
    def __call__(self, part: str):
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.totals[part] += time.perf_counter() - t0

    def snapshot(self) -> dict[str, float]:
        return dict(self.totals)


def objective_controls(objectives: Sequence, x_t: torch.Tensor, x0_hat: torch.Tensor,
                       denoise: Callable[[torch.Tensor], torch.Tensor],
                       to_joints: Callable[[torch.Tensor], torch.Tensor], lengths, sigma: float,
                       scale: float, wrt: str = "xt", timer: Timer | None = None
                       ) -> tuple[torch.Tensor, torch.Tensor]:
    """Eq. 10 for every objective: returns (u (N, K, F, D), losses (N, K)); K = len(objectives).

    A non-finite gradient (e.g. a NaN motion) gives a zero control for that motion.
    """
    timer = timer or Timer()
    n = x_t.shape[0]
    if not objectives:
        return x_t.new_zeros((n, 0, *x_t.shape[1:])), x_t.new_zeros((n, 0))
    if wrt not in ("xt", "x0"):
        raise ValueError(f"wrt must be 'xt' or 'x0', got {wrt!r}")
    with torch.enable_grad():
        if wrt == "xt":
            leaf = x_t.detach().requires_grad_(True)
            with timer("denoiser"):
                x0 = denoise(leaf)
        else:
            leaf = x0_hat.detach().requires_grad_(True)
            x0 = leaf
        with timer("decode"):
            joints = to_joints(x0)
        grads, losses = [], []
        for k, obj in enumerate(objectives):
            with timer("constraints"):
                loss = obj.loss(joints, lengths)
            if loss.shape != (n,):
                raise ValueError(f"{obj.name}: loss must be (N,) = ({n},), got {tuple(loss.shape)}")
            with timer("backward"):
                (g,) = torch.autograd.grad(loss.sum(), leaf, retain_graph=k < len(objectives) - 1,
                                           allow_unused=True)
            g = torch.zeros_like(leaf) if g is None else g
            finite = torch.isfinite(g).flatten(1).all(1).view(-1, *([1] * (g.ndim - 1)))
            grads.append(torch.where(finite, g, torch.zeros_like(g)).detach())
            losses.append(loss.detach())
    u = -float(sigma) * float(scale) * torch.stack(grads, 1)
    return u, torch.stack(losses, 1)
