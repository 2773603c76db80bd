"""Path-integral control for criteria (MIC Eq. 9) with a cross-entropy-adapted proposal.

Eq. 9: draw M noise increments eps^(m) ~ q = N(mu, Sigma), form each candidate's Tweedie estimate
z_hat^(m), evaluate the terminal cost E(z_hat^(m)), and weight

    pi~^(m) = exp(-E(z_hat^(m))) p0(eps^(m)) / q(eps^(m)),      pi^(m) = pi~^(m) / sum_j pi~^(j),
    u dt    = sum_m pi^(m) eps^(m)                                 (in units of the step noise)

with p0 = N(0, I) the sampler's own noise law. This is the self-normalised importance-sampling
estimate of Eq. 7, E_p0[exp(-E) eps] / E_p0[exp(-E)]. Here E = violation / temperature
(temperature -> 0 gives SCG's greedy argmax).

Proposal (Sec. 4: "initialised as a standard Gaussian and updated at each denoising step using the
cross-entropy method with elite ratio 20%"): ``DiagonalGaussianProposal`` keeps one diagonal Gaussian
per motion over the (F, D) noise.

- Within a step: after the M candidates are scored, the top ceil(rho M) by importance weight are the
  elites; the CE fit is their pi-weighted mean and variance (Botev et al. 2013, the likelihood-ratio
  weighted CE update), floored at ``min_var``, and q <- (1 - alpha) q + alpha q_elite. With
  ``cem_iters > 1`` the step redraws its M candidates from the updated q; the control uses the last
  round.
- Between steps: q carries over as mu <- c mu, Sigma <- 1 + c (Sigma - 1) (c = ``cem_carry``, 1 =
  unchanged), since the optimal increment of consecutive steps points the same way.
- Trust region: the noise has ~50k dimensions and log(p0/q) has a variance of about 2 KL(q || p0);
  an unrestricted diagonal fit from 4 elites would make one candidate take all the weight. After every
  update q is pulled back along the path (s mu, 1 + s (Sigma - 1)), s in [0, 1], to KL <= ``kl_max``.
- ``active``: q differs from p0 only on these channels (the criteria's scope masks by default); the
  other channels contribute exactly 0 to log(p0/q).
"""

from __future__ import annotations

import math

import torch

__all__ = ["DiagonalGaussianProposal", "importance_weights", "path_integral_control",
           "effective_sample_size"]


def importance_weights(costs: torch.Tensor, log_ratio: torch.Tensor | None = None,
                       temperature: float = 1.0) -> torch.Tensor:
    """Normalised Eq. 9 weights pi (B, M) from terminal costs (B, M) and log p0/q (B, M).

    ``temperature`` divides the cost; 0 selects the argmax of -cost (ties: larger p0/q). A row whose
    costs are all non-finite carries no information: its weights fall back to p0/q alone.
    """
    if costs.ndim != 2:
        raise ValueError(f"costs must be (B, M), got {tuple(costs.shape)}")
    lr = torch.zeros_like(costs) if log_ratio is None else log_ratio
    if lr.shape != costs.shape:
        raise ValueError(f"log_ratio shape {tuple(lr.shape)} != costs {tuple(costs.shape)}")
    costs = torch.where(torch.isnan(costs), torch.full_like(costs, math.inf), costs)
    dead = ~torch.isfinite(costs).any(1, keepdim=True)
    if temperature == 0:
        finite_cost = torch.where(torch.isfinite(costs), costs, torch.full_like(costs, math.inf))
        best = finite_cost == finite_cost.min(1, keepdim=True).values
        logits = torch.where(best, lr, torch.full_like(lr, -math.inf))
        idx = logits.argmax(1)
        hard = torch.nn.functional.one_hot(idx, costs.shape[1]).to(costs.dtype)
        return torch.where(dead, torch.softmax(lr, 1), hard)
    logits = -costs / temperature + lr
    logits = torch.where(dead, lr, logits)
    return torch.softmax(logits, 1)


def path_integral_control(eps: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Eq. 9: u = sum_m pi^(m) eps^(m); eps (B, M, ...), weights (B, M) -> (B, ...)."""
    if weights.shape != eps.shape[:2]:
        raise ValueError(f"weights {tuple(weights.shape)} do not match eps {tuple(eps.shape[:2])}")
    w = weights.reshape(*weights.shape, *([1] * (eps.ndim - 2))).to(eps.dtype)
    return (w * eps).sum(1)


def effective_sample_size(weights: torch.Tensor) -> torch.Tensor:
    """1 / sum pi^2 per row (M for uniform weights, 1 for a single candidate)."""
    return 1.0 / (weights**2).sum(1)


class DiagonalGaussianProposal:
    """q = N(mu, diag var) per motion over noise of shape (B, *event); starts at N(0, I)."""

    def __init__(self, shape, active: torch.Tensor | None = None, device=None, dtype=torch.float32,
                 smoothing: float = 0.5, carry: float = 1.0, kl_max: float = 0.25, min_var: float = 0.05):
        self.shape = tuple(int(s) for s in shape)
        self.mu = torch.zeros(self.shape, device=device, dtype=dtype)
        self.var = torch.ones(self.shape, device=device, dtype=dtype)
        if active is None:
            active = torch.ones(self.shape[1:], dtype=torch.bool, device=device)
        self.active = torch.as_tensor(active, device=device).bool().expand(self.shape)
        self.smoothing, self.carry, self.kl_max, self.min_var = smoothing, carry, kl_max, min_var

    @property
    def is_standard(self) -> bool:
        return bool((self.mu == 0).all() and (self.var == 1).all())

    def sample(self, z: torch.Tensor) -> torch.Tensor:
        """eps = mu + sqrt(var) z for standard-normal z (B, M, *event)."""
        return self.mu.unsqueeze(1) + self.var.sqrt().unsqueeze(1) * z

    def log_ratio(self, eps: torch.Tensor) -> torch.Tensor:
        """log p0(eps) - log q(eps), summed over the event dims: (B, M)."""
        if self.is_standard:
            return eps.new_zeros(eps.shape[:2])
        mu, var = self.mu.unsqueeze(1), self.var.unsqueeze(1)
        per = -0.5 * eps**2 + 0.5 * (eps - mu) ** 2 / var + 0.5 * torch.log(var)
        return per.flatten(2).sum(-1)

    def kl(self, mu=None, var=None) -> torch.Tensor:
        """KL(q || N(0, I)) per motion (B,)."""
        mu = self.mu if mu is None else mu
        var = self.var if var is None else var
        return 0.5 * (var + mu**2 - 1.0 - torch.log(var)).flatten(1).sum(-1)

    def _project(self) -> None:
        """Shrink q toward N(0, I) along (s mu, 1 + s (var - 1)) until KL <= kl_max (bisection on s).

        KL(s) = 1/2 sum(s a + s^2 mu^2 - log(1 + s a)), a = var - 1, is increasing in s on [0, 1].
        """
        kl = self.kl()
        over = kl > self.kl_max
        if not bool(over.any()):
            return
        rows = over.nonzero().squeeze(1)
        a = (self.var[rows] - 1).flatten(1)
        mu2 = (self.mu[rows] ** 2).flatten(1)
        keep = (a != 0).any(0) | (mu2 != 0).any(0)  # only channels where q differs from p0
        a, mu2 = a[:, keep], mu2[:, keep]
        lo = torch.zeros(len(rows), device=a.device, dtype=a.dtype)
        hi = torch.ones_like(lo)
        for _ in range(24):  # s to ~6e-8
            s = (0.5 * (lo + hi)).unsqueeze(1)
            k = 0.5 * (s * a + s**2 * mu2 - torch.log1p(s * a)).sum(1)
            ok = k <= self.kl_max
            lo, hi = torch.where(ok, s[:, 0], lo), torch.where(ok, hi, s[:, 0])
        view = (-1, *([1] * (self.mu.ndim - 1)))
        s = lo.view(view)
        self.mu[rows] = s * self.mu[rows]
        self.var[rows] = 1 + s * (self.var[rows] - 1)

    def update(self, eps: torch.Tensor, weights: torch.Tensor, num_elites: int) -> None:
        """Cross-entropy step from candidates eps (B, M, *event) and their Eq. 9 weights (B, M)."""
        b, m = weights.shape
        k = max(1, min(int(num_elites), m))
        top = weights.topk(k, dim=1).indices  # (B, k)
        ew = torch.gather(weights, 1, top)
        ew = ew / ew.sum(1, keepdim=True).clamp_min(1e-30)
        idx = top.reshape(b, k, *([1] * (eps.ndim - 2))).expand(b, k, *eps.shape[2:])
        elites = torch.gather(eps, 1, idx)
        w = ew.reshape(b, k, *([1] * (eps.ndim - 2))).to(eps.dtype)
        mu_e = (w * elites).sum(1)
        var_e = (w * (elites - mu_e.unsqueeze(1)) ** 2).sum(1).clamp_min(self.min_var)
        a = self.smoothing
        mu = (1 - a) * self.mu + a * mu_e
        var = (1 - a) * self.var + a * var_e
        self.mu = torch.where(self.active, mu, torch.zeros_like(mu))
        self.var = torch.where(self.active, var, torch.ones_like(var))
        self._project()

    def next_step(self) -> None:
        """Carry q to the next denoising step (decay toward N(0, I) by ``carry``)."""
        c = self.carry
        self.mu = c * self.mu
        self.var = 1 + c * (self.var - 1)
