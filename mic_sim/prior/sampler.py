"""DDIM sampling with respacing and the per-step control hook (the seam with ``mic_sim.control``).

One reverse step (DDIM, Song et al. 2021; MDM `ddim_sample`), with the paper's control injection
(MIC Eq. 4: the controlled dynamics add σ(t)·u_t to the prior drift, realised here as a shift of the
step mean and/or a chosen noise draw)::

    eps   = (x_t − √ᾱ_t · x̂0) / √(1 − ᾱ_t)
    σ     = η · √((1 − ᾱ_prev) / (1 − ᾱ_t)) · √(1 − ᾱ_t / ᾱ_prev)
    mean  = √ᾱ_prev · x̂0 + √(1 − ᾱ_prev − σ²) · eps
    x_prev = mean + mean_shift + σ · noise          (noise ~ N(0, I) unless the controller gives one;
                                                    no noise at the last step)

Candidate batches: ``StepState.denoise`` / ``tweedie_next`` take (B·M, F, D) inputs whose rows are
ordered motion-major (row b·M + m is candidate m of motion b), the order of
``torch.repeat_interleave(x, M, dim=0)``; use ``StepState.repeat`` / ``StepState.unflatten``.
The x0 function passed to ``sample_loop`` must accept such batches (it repeats its conditioning by
B'/B the same way). This module knows nothing about constraints or simulation.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from .diffusion import GaussianDiffusion

__all__ = [
    "SPACINGS",
    "space_timesteps",
    "draw_noise",
    "StepOutput",
    "StepState",
    "Control",
    "DDIMScheduler",
    "sample_loop",
]

GeneratorLike = torch.Generator | Sequence[torch.Generator] | None
X0Fn = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


SPACINGS = ("leading", "trailing")


def space_timesteps(num_timesteps: int, steps: int | str, spacing: str = "leading") -> list[int]:
    """Kept original timesteps (ascending) for a respaced schedule.

    ``spacing="leading"`` is MDM's / guided-diffusion's `respace.py`: ``"ddimN"`` takes the first integer
    stride i with ``len(range(0, T, i)) == N`` (ddim10 -> 0, 100, ..., 900); an int N uses the same stride
    rule when one exists, else N evenly rounded steps from 0 to T-1. Its first step is t = 900 at N = 10,
    where a cosine schedule still has sqrt(alpha_bar) = 0.15 of signal that pure-noise x_T lacks: the
    first x0 estimate is pulled to the data mean, and our priors' 10-step walks came out at a third of
    their 50-step speed (docs/ARCHITECTURE.md, "Timestep spacing").
    ``spacing="trailing"`` (Lin et al. 2024, "Common diffusion noise schedules and sample steps are
    flawed", Table 2) starts at T-1 and keeps ``round(T - k T / N) - 1``: ddim10 -> 99, 199, ..., 999.
    """
    if spacing not in SPACINGS:
        raise ValueError(f"spacing must be one of {SPACINGS}, got {spacing!r}")
    if isinstance(steps, str):
        if not steps.startswith("ddim"):
            raise ValueError(f"steps must be an int or 'ddimN', got {steps!r}")
        n = int(steps[len("ddim") :])
        if spacing == "trailing":
            return _trailing(num_timesteps, n)
        for stride in range(1, num_timesteps):
            if len(range(0, num_timesteps, stride)) == n:
                return list(range(0, num_timesteps, stride))
        if n == num_timesteps:
            return list(range(num_timesteps))
        raise ValueError(f"cannot create exactly {n} steps with an integer stride from {num_timesteps}")
    n = int(steps)
    if not 1 <= n <= num_timesteps:
        raise ValueError(f"steps must lie in [1, {num_timesteps}], got {n}")
    if spacing == "trailing":
        return _trailing(num_timesteps, n)
    if n == num_timesteps:
        return list(range(num_timesteps))
    for stride in range(1, num_timesteps):
        if len(range(0, num_timesteps, stride)) == n:
            return list(range(0, num_timesteps, stride))
    if n == 1:
        return [0]
    frac = (num_timesteps - 1) / (n - 1)
    return sorted({int(round(k * frac)) for k in range(n)})


def _trailing(num_timesteps: int, n: int) -> list[int]:
    if not 1 <= n <= num_timesteps:
        raise ValueError(f"steps must lie in [1, {num_timesteps}], got {n}")
    kept = sorted({int(round(num_timesteps - k * num_timesteps / n)) - 1 for k in range(n)})
    if len(kept) != n:  # pragma: no cover - distinct for every n <= T
        raise ValueError(f"cannot create {n} distinct trailing steps from {num_timesteps}")
    return kept


def draw_noise(
    shape: Sequence[int], generator: GeneratorLike = None, device=None, dtype: torch.dtype = torch.float32
) -> torch.Tensor:
    """N(0, I) of ``shape``; with a list of generators, row b comes from generator b (per-sample seeds).

    With a list of B generators and shape[0] = B·M, rows b·M … b·M+M−1 come from generator b.
    Noise is drawn on the CPU (generators are CPU generators) and moved to ``device``.
    """
    shape = tuple(int(s) for s in shape)
    if generator is None or isinstance(generator, torch.Generator):
        gen_device = generator.device if isinstance(generator, torch.Generator) else "cpu"
        return torch.randn(shape, generator=generator, device=gen_device, dtype=dtype).to(device)
    gens = list(generator)
    if shape[0] % len(gens):
        raise ValueError(f"batch {shape[0]} is not a multiple of the {len(gens)} generators")
    m = shape[0] // len(gens)
    rows = [torch.randn((m, *shape[1:]), generator=g, device=g.device, dtype=dtype) for g in gens]
    return torch.cat(rows, 0).to(device)


@dataclass
class StepOutput:
    prev_sample: torch.Tensor  # mean + mean_shift + sigma * noise
    mean: torch.Tensor  # the DDIM deterministic part, *without* mean_shift
    sigma: float
    eps: torch.Tensor


@dataclass
class Control:
    """What a controller returns: a shift of the step mean and/or the noise to use (B, F, D)."""

    mean_shift: torch.Tensor | None = None
    noise: torch.Tensor | None = None


@dataclass
class StepState:
    """Everything a controller sees at reverse step ``i`` (0 = first, noisiest).

    ``t``/``t_prev`` are original timesteps (``t_prev = -1`` at the last step, where the next state is
    the final sample). ``denoise(x)`` is the (CFG) x0 prediction at ``t`` for any (B·M, F, D) batch;
    ``tweedie_next(x_prev)`` is the x0 estimate of a candidate next state at ``t_prev`` (identity at
    the last step). Both follow the ambient autograd mode (wrap in ``torch.enable_grad()`` to
    differentiate through the denoiser).
    """

    i: int
    num_steps: int
    t: int
    t_prev: int
    x_t: torch.Tensor
    x0_hat: torch.Tensor
    mean: torch.Tensor
    eps: torch.Tensor
    sigma: float
    alpha_bar: float
    alpha_bar_prev: float
    lengths: torch.Tensor | None
    denoise: Callable[[torch.Tensor], torch.Tensor] = field(repr=False)
    tweedie_next: Callable[[torch.Tensor], torch.Tensor] = field(repr=False)
    generator: GeneratorLike = field(default=None, repr=False)

    @property
    def batch(self) -> int:
        return self.x_t.shape[0]

    @property
    def is_last(self) -> bool:
        return self.i == self.num_steps - 1

    @staticmethod
    def repeat(x: torch.Tensor, m: int) -> torch.Tensor:
        """(B, …) -> (B·M, …), motion-major (row b·M + m)."""
        return torch.repeat_interleave(x, m, dim=0)

    def unflatten(self, x: torch.Tensor, m: int) -> torch.Tensor:
        """(B·M, …) -> (B, M, …)."""
        return x.reshape(self.batch, m, *x.shape[1:])

    def repeated_lengths(self, m: int) -> torch.Tensor | None:
        return None if self.lengths is None else torch.repeat_interleave(self.lengths, m, dim=0)

    def randn(self, m: int = 1) -> torch.Tensor:
        """M fresh N(0, I) draws per motion, (B·M, F, D), from the sampling generator(s)."""
        return draw_noise(
            (self.batch * m, *self.x_t.shape[1:]),
            self.generator,
            device=self.x_t.device,
            dtype=self.x_t.dtype,
        )


class DDIMScheduler:
    """Respaced DDIM over a ``GaussianDiffusion`` (``num_steps``: int N or ``"ddimN"``; ``spacing``: see
    :func:`space_timesteps`)."""

    def __init__(self, diffusion: GaussianDiffusion, num_steps: int | str = 50, eta: float = 0.0,
                 spacing: str = "leading"):
        if eta < 0:
            raise ValueError(f"eta must be >= 0, got {eta}")
        self.diffusion = diffusion
        self.eta = float(eta)
        self.spacing = spacing
        kept = space_timesteps(diffusion.num_timesteps, num_steps, spacing)
        self.timesteps = torch.tensor(kept[::-1], dtype=torch.long)  # descending original t
        self.num_steps = len(kept)
        ab = diffusion.alphas_cumprod[self.timesteps.numpy()]
        ab_prev = np.append(ab[1:], 1.0)
        self.alpha_bars = ab  # float64 (N,)
        self.alpha_bars_prev = ab_prev
        self.sigmas = self.eta * np.sqrt((1 - ab_prev) / (1 - ab)) * np.sqrt(1 - ab / ab_prev)

    def __len__(self) -> int:
        return self.num_steps

    def t_prev(self, i: int) -> int:
        return int(self.timesteps[i + 1]) if i + 1 < self.num_steps else -1

    def _check_i(self, i: int) -> None:
        if not 0 <= i < self.num_steps:
            raise IndexError(f"step index {i} outside [0, {self.num_steps})")

    def eps_and_mean(
        self, x_t: torch.Tensor, i: int, x0_hat: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(eps, mean) of step i; mean = √ᾱ_prev x̂0 + √(1 − ᾱ_prev − σ²) eps."""
        self._check_i(i)
        ab, ab_prev, sigma = self.alpha_bars[i], self.alpha_bars_prev[i], self.sigmas[i]
        eps = (x_t - math.sqrt(ab) * x0_hat) / math.sqrt(1.0 - ab)
        mean = math.sqrt(ab_prev) * x0_hat + math.sqrt(max(1.0 - ab_prev - sigma**2, 0.0)) * eps
        return eps, mean

    def step(
        self,
        x_t: torch.Tensor,
        i: int,
        x0_hat: torch.Tensor,
        noise: torch.Tensor | None = None,
        mean_shift: torch.Tensor | None = None,
        generator: GeneratorLike = None,
    ) -> StepOutput:
        """One DDIM step: prev_sample = mean + mean_shift + σ · noise (no noise at the last step)."""
        eps, mean = self.eps_and_mean(x_t, i, x0_hat)
        sigma = float(self.sigmas[i])
        prev = mean
        if mean_shift is not None:
            if mean_shift.shape != mean.shape:
                raise ValueError(f"mean_shift shape {tuple(mean_shift.shape)} != {tuple(mean.shape)}")
            prev = prev + mean_shift
        if sigma > 0 and i < self.num_steps - 1:
            if noise is None:
                noise = draw_noise(mean.shape, generator, device=mean.device, dtype=mean.dtype)
            elif noise.shape != mean.shape:
                raise ValueError(f"noise shape {tuple(noise.shape)} != {tuple(mean.shape)}")
            prev = prev + sigma * noise
        return StepOutput(prev_sample=prev, mean=mean, sigma=sigma, eps=eps)


def sample_loop(
    x0_fn: X0Fn,
    shape: Sequence[int],
    scheduler: DDIMScheduler,
    controller: Callable[[StepState], Control | None] | None = None,
    generator: GeneratorLike = None,
    lengths: torch.Tensor | None = None,
    init_noise: torch.Tensor | None = None,
    device=None,
    dtype: torch.dtype = torch.float32,
    grad: bool = False,
) -> torch.Tensor:
    """Run the reverse DDIM chain from x_T ~ N(0, I) (or ``init_noise``) and return the final sample.

    ``x0_fn(x_t, t_batch) -> x̂0`` with ``t_batch`` (B',) original timesteps; it must accept B' = B·M
    (motion-major) for candidate evaluation. With ``grad=False`` the main chain runs without autograd
    (controllers can still enable it locally); ``grad=True`` keeps the graph (noise optimisation).
    """
    shape = tuple(int(s) for s in shape)
    if init_noise is not None:
        if tuple(init_noise.shape) != shape:
            raise ValueError(f"init_noise shape {tuple(init_noise.shape)} != {shape}")
        x = init_noise.to(device=device, dtype=dtype)
    else:
        x = draw_noise(shape, generator, device=device, dtype=dtype)
    batch = shape[0]
    if lengths is not None:
        lengths = torch.as_tensor(lengths, device=x.device).long()
        if lengths.shape != (batch,):
            raise ValueError(f"lengths shape {tuple(lengths.shape)} != ({batch},)")

    def _at(t: int) -> Callable[[torch.Tensor], torch.Tensor]:
        def fn(xb: torch.Tensor) -> torch.Tensor:
            if xb.shape[0] % batch:
                raise ValueError(f"candidate batch {xb.shape[0]} is not a multiple of {batch}")
            return x0_fn(xb, torch.full((xb.shape[0],), t, dtype=torch.long, device=xb.device))

        return fn

    for i in range(scheduler.num_steps):
        t = int(scheduler.timesteps[i])
        with torch.set_grad_enabled(grad and torch.is_grad_enabled()):
            x0_hat = _at(t)(x)
        ctrl = None
        if controller is not None:
            eps, mean = scheduler.eps_and_mean(x, i, x0_hat)
            t_prev = scheduler.t_prev(i)
            state = StepState(
                i=i,
                num_steps=scheduler.num_steps,
                t=t,
                t_prev=t_prev,
                x_t=x,
                x0_hat=x0_hat,
                mean=mean,
                eps=eps,
                sigma=float(scheduler.sigmas[i]),
                alpha_bar=float(scheduler.alpha_bars[i]),
                alpha_bar_prev=float(scheduler.alpha_bars_prev[i]),
                lengths=lengths,
                denoise=_at(t),
                tweedie_next=(_at(t_prev) if t_prev >= 0 else (lambda xp: xp)),
                generator=generator,
            )
            ctrl = controller(state)
            if ctrl is not None and not isinstance(ctrl, Control):
                raise TypeError(f"controller must return Control or None, got {type(ctrl).__name__}")
        out = scheduler.step(
            x,
            i,
            x0_hat,
            noise=None if ctrl is None else ctrl.noise,
            mean_shift=None if ctrl is None else ctrl.mean_shift,
            generator=generator,
        )
        x = out.prev_sample if grad else out.prev_sample.detach()
    return x
