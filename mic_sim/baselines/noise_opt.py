"""Noise optimisation: ``optimize_noise`` (DNO, Karunratanakul et al. 2024) and the DNO / ProgMoGen rows.

Both optimise only x_T (= z) through the deterministic DDIM chain (eta = 0) with Adam:

- DNO (BENCHMARK-REFERENCE §5): a short chain (``num_ode_steps`` 10), lr 5e-2, lr(k) = lr0 *
  warmup(k) * cosine(k) with warmup(k) = min(k / 50, 1) and cosine(k) = (cos(pi k / K) + 1) / 2,
  per-sample unit-normalised gradients g / ||g||_2, the decorrelation regulariser
  ``noise_regularize_1d`` x 1000, and the text condition replaced by the empty prompt.
- ProgMoGen (§1-2): the full sampling chain, text kept, constant lr, no regulariser, no gradient
  normalisation; lr/iterations per task (HSI-1 .005 x 50, HSI-2 .005 x 100, HSI-3 .005 x 50).

Returned sample (both references): the prediction of the *last forward pass*, i.e. after K - 1
Adam updates; the returned noise is z after K updates (what MIC's warm start continues from).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from ..control.gradient import Timer
from ..prior.sampler import draw_noise
from .base import Chain, Method, MethodError, differentiable_terms, total_loss

__all__ = [
    "noise_regularize_1d",
    "dno_lr_factor",
    "NoiseOptResult",
    "optimize_noise",
    "DNO",
    "ProgMoGen",
    "DNOParams",
    "ProgMoGenParams",
]

LossFn = Callable[[torch.Tensor, np.ndarray], torch.Tensor]


def noise_regularize_1d(
    z: torch.Tensor, dim: int = 1, stop_at: int = 2, generator: torch.Generator | None = None
) -> torch.Tensor:
    """DNO's decorrelation penalty (dno.py:226-270), per sample (N,).

    Pad the time axis ``dim`` to a power of two with fresh N(0, 1) noise; then, while the length is
    > ``stop_at``: add (mean over non-batch dims of z * roll(z, 1, dim))^2 and average-pool z by 2
    along ``dim`` (StyleGAN2's noise regulariser in 1-D). ``generator``: one, or one per row.
    """
    size = z.shape[dim]
    if size & (size - 1):
        pad_shape = list(z.shape)
        pad_shape[dim] = 2 ** (size - 1).bit_length() - size
        pad = draw_noise(pad_shape, generator, device=z.device, dtype=z.dtype)
        z = torch.cat([z, pad], dim=dim)
        size = z.shape[dim]
    loss = z.new_zeros(z.shape[0])
    red = tuple(range(1, z.ndim))
    while size > stop_at:
        loss = loss + (z * torch.roll(z, 1, dims=dim)).mean(dim=red).pow(2)
        z = z.reshape(*z.shape[:dim], size // 2, 2, *z.shape[dim + 1 :]).mean(dim=dim + 1)
        size //= 2
    return loss


def dno_lr_factor(k: int, total: int, warmup: int) -> float:
    """warmup_scheduler(k) * cosine_decay_scheduler(k, total, total) of DNO (dno.py:202-223)."""
    w = k / warmup if warmup and k < warmup else 1.0
    c = 0.0 if k >= total else (math.cos(k / total * math.pi) + 1) / 2
    return w * c


@dataclass
class NoiseOptResult:
    noise: torch.Tensor  # z after the last update (N, F, 263)
    features_norm: torch.Tensor  # prediction of the last forward pass
    loss_history: np.ndarray  # (iters, N) task loss per iteration (before the update)
    seconds_per_iter: float


def optimize_noise(
    prior,
    prompts: Sequence[str],
    lengths: Sequence[int],
    seeds: Sequence[int],
    loss_fn: LossFn,
    *,
    iters: int = 300,
    lr: float = 5e-2,
    ode_steps: int | str = 10,
    warmup: int = 50,
    cosine: bool = True,
    normalize_grad: bool = True,
    decorrelate_scale: float = 1000.0,
    guidance: float = 2.5,
    text_override: str | None = "",
    init_noise: torch.Tensor | None = None,
    checkpoint: bool = False,
    batch_size: int = 8,
    timer: Timer | None = None,
    lr_fn: Callable[[int], float] | None = None,
) -> NoiseOptResult:
    """Optimise x_T of the eta = 0 DDIM chain for ``loss_fn(joints torch (N,F,22,3), lengths) -> (N,)``.

    Defaults are DNO's (see module docstring); ``text_override=None`` keeps the prompts (ProgMoGen).
    ``init_noise`` defaults to each seed's x_T (the same x_T every method starts from). Motions are
    optimised in chunks of ``batch_size`` (independent: Adam is element-wise and the gradient
    normalisation is per sample). ``lr_fn(k) -> lr`` replaces the schedule (ProgMoGen's lr epochs).
    Returns a :class:`NoiseOptResult`.
    """
    if iters < 1:
        raise MethodError(f"iters must be >= 1, got {iters}")
    timer = timer or Timer()
    chain = Chain(prior, prompts, lengths, seeds, ode_steps, 0.0, guidance, timer, text_override)
    z_all = (chain.initial_noise() if init_noise is None else init_noise.to(chain.device)).detach().clone()
    if tuple(z_all.shape) != chain.shape:
        raise MethodError(f"init_noise shape {tuple(z_all.shape)} != {chain.shape}")
    n = chain.n
    feats = torch.empty_like(z_all)
    hist = np.zeros((iters, n))
    t0 = time.perf_counter()
    for a in range(0, n, batch_size):
        rows = slice(a, min(n, a + batch_size))
        z = z_all[rows].clone().requires_grad_(True)
        opt = torch.optim.Adam([z], lr=lr)
        # fresh padding noise for the decorrelation term, reproducible per motion (chunking-invariant)
        pad_gen = [torch.Generator().manual_seed(int(sd) + 7919) for sd in chain.seeds[rows]]
        lens = chain.len_np[rows]
        with torch.enable_grad():
            for k in range(iters):
                if lr_fn is not None:
                    lr_k = float(lr_fn(k))
                else:
                    lr_k = lr * (dno_lr_factor(k, iters, warmup) if cosine else 1.0)
                for g in opt.param_groups:
                    g["lr"] = lr_k
                x0 = chain.differentiable(z, checkpoint=checkpoint, rows=rows)
                with timer("decode"):
                    joints = prior.to_joints(x0)
                if rows.stop - rows.start < n:
                    # constraints hold one target row per motion of the whole batch: evaluate on a full
                    # batch whose other rows are placeholders (losses are per row, so they do not matter)
                    pad = joints.new_zeros((n, *joints.shape[1:]))
                    full = torch.cat([pad[: rows.start], joints, pad[rows.stop :]])
                    task = loss_fn(full, chain.len_np)[rows]
                else:
                    task = loss_fn(joints, lens)
                hist[k, rows] = task.detach().cpu().numpy()
                obj = task
                if decorrelate_scale:
                    obj = obj + decorrelate_scale * noise_regularize_1d(z, 1, generator=pad_gen)
                opt.zero_grad()
                with timer("backward"):
                    obj.sum().backward()
                if normalize_grad:
                    g = z.grad
                    z.grad = g / g.flatten(1).norm(dim=1).clamp_min(1e-12).view(-1, 1, 1)
                opt.step()
                if k == iters - 1:
                    feats[rows] = x0.detach()
        z_all[rows] = z.detach()
    spi = (time.perf_counter() - t0) / iters
    return NoiseOptResult(noise=z_all, features_norm=feats, loss_history=hist, seconds_per_iter=spi)


def terms_loss_fn(terms) -> LossFn:
    return lambda joints, lengths: total_loss(terms, joints, lengths)


def make_init_noise_fn(prior, loss_fn: LossFn, record: dict | None = None, **kwargs) -> Callable:
    """``init_noise_fn(prompts, lengths, seeds) -> x_T`` for ``mic_sample``: ``optimize_noise(...).noise``.

    ``kwargs`` go to :func:`optimize_noise`; ``record`` (a dict) receives the last result under "result".
    """

    def init_noise_fn(prompts, lengths, seeds):
        res = optimize_noise(prior, prompts, lengths, seeds, loss_fn, **kwargs)
        if record is not None:
            record["result"] = res
        return res.noise

    return init_noise_fn


# -- rows ------------------------------------------------------------------------------------------
@dataclass
class DNOParams:
    iters: int = 100  # reference editing eval: 300 (demo 800, refinement 500); CPU cost, see deviations
    lr: float = 5e-2
    ode_steps: int = 10
    warmup: int = 50
    decorrelate_scale: float = 1000.0
    normalize_grad: bool = True
    text_condition: bool = False  # DNO optimises with the empty prompt
    guidance: float = 2.5
    checkpoint: bool = False
    batch_size: int = 8


class DNO(Method):
    """DNO: x_T optimisation through a 10-step DDIM chain (all reference hyper-parameters by default)."""

    name = "dno"
    label = "DNO"
    Params = DNOParams
    base_deviations = (
        "Task loss = the task's objectives + criteria surrogates (DNO's own loss is an L1 "
        "key-location loss).",
        "Start noise = the seed's N(0, I) x_T (DNO's refinement/generation setting; no DDIM inversion, so no "
        "diff penalty).",
    )

    def extra_deviations(self) -> list[str]:
        p = self.params
        out = []
        if p.iters != 300:
            out.append(
                f"{p.iters} optimisation iterations (reference editing eval: 300): CPU cost (about 0.6 s "
                f"per iteration for one 196-frame motion on the shipped prior, 1 thread; see the timing "
                f"table)."
                if p.iters < 300
                else f"{p.iters} optimisation iterations (reference editing eval: 300)."
            )
        if not p.text_condition:
            out.append(
                "Optimised and generated with the empty prompt, as DNO does: the output ignores the text."
            )
        return out

    def _generate(self, prior, prompts, lengths, constraints, seeds, timer):
        p = self.params
        terms, ignored = differentiable_terms(constraints)
        res = optimize_noise(
            prior,
            prompts,
            lengths,
            seeds,
            terms_loss_fn(terms),
            iters=p.iters,
            lr=p.lr,
            ode_steps=p.ode_steps,
            warmup=p.warmup,
            cosine=True,
            normalize_grad=p.normalize_grad,
            decorrelate_scale=p.decorrelate_scale,
            guidance=p.guidance,
            text_override=None if p.text_condition else "",
            checkpoint=p.checkpoint,
            batch_size=p.batch_size,
            timer=timer,
        )
        return res.features_norm, _opt_info(res, ignored)


def _opt_info(res: NoiseOptResult, ignored) -> dict:
    return {
        "iterations": int(res.loss_history.shape[0]),
        "loss_first": res.loss_history[0].tolist(),
        "loss_last": res.loss_history[-1].tolist(),
        "loss_min": res.loss_history.min(0).tolist(),
        "seconds_per_iter": res.seconds_per_iter,
        "ignored": ignored,
    }


@dataclass
class ProgMoGenParams:
    lr: float = 5e-3  # HSI-1/HSI-3; HSI-2: 100 iterations
    iters: int = 50
    steps: int | str = 50
    guidance: float = 2.5
    # piecewise-constant lr: ((iters, lr), ...) replaces lr/iters (the reference's GEO-1/HOI-1 relax
    # epochs, run here as one plain optimisation without the goal update between epochs)
    lr_epochs: tuple | None = None
    checkpoint: bool = False
    batch_size: int = 2  # the full chain's graph is ~1.5 GB per 196-frame motion on a 256x4 prior


class ProgMoGen(Method):
    """ProgMoGen "ours": x_T optimisation through the full DDIM chain with the text kept (plain version).

    Per-task reference settings (pass as overrides): HSI-1 lr 5e-3 x 50, HSI-2 5e-3 x 100,
    HSI-3 5e-3 x 50. GEO-1/HOI-1 use goal relaxation epochs in the reference, not implemented here.
    """

    name = "progmogen"
    label = "ProgMoGen"
    Params = ProgMoGenParams
    base_deviations = (
        "Plain noise optimisation only: the GEO-1 (5 relax epochs x 20 its) and HOI-1 (3 x 30) goal updates "
        "between epochs and the rigid post-transform are not implemented; their per-epoch lrs run as one "
        "piecewise-constant schedule (lr_epochs).",
        "Task loss = the task's objectives + criteria surrogates.",
    )

    def extra_deviations(self) -> list[str]:
        p = self.params
        out = []
        if str(p.steps) not in ("100", "ddim100"):
            out.append(f"Differentiable chain of DDIM {p.steps} steps (reference: all 100 steps of ddim100).")
        return out

    def _generate(self, prior, prompts, lengths, constraints, seeds, timer):
        p = self.params
        terms, ignored = differentiable_terms(constraints)
        iters, lr_fn = p.iters, None
        if p.lr_epochs:
            epochs = [(int(n), float(v)) for n, v in p.lr_epochs]
            iters = sum(n for n, _ in epochs)
            bounds = np.cumsum([n for n, _ in epochs])

            def lr_fn(k):
                return epochs[int(np.searchsorted(bounds, k, side="right"))][1]

        res = optimize_noise(
            prior,
            prompts,
            lengths,
            seeds,
            terms_loss_fn(terms),
            iters=iters,
            lr=p.lr,
            lr_fn=lr_fn,
            ode_steps=p.steps,
            warmup=0,
            cosine=False,
            normalize_grad=False,
            decorrelate_scale=0.0,
            guidance=p.guidance,
            text_override=None,
            checkpoint=p.checkpoint,
            batch_size=p.batch_size,
            timer=timer,
        )
        return res.features_norm, _opt_info(res, ignored)
