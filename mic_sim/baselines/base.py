"""The one interface every comparison row implements, plus the helpers the rows share.

``Method.generate(prior, prompts, lengths, constraints, seeds) -> MethodOutput``. A method sees the
task only through the constraint interface (``mic_sim.constraints``): objectives give a torch
``loss``, criteria give ``violation``/``success`` and maybe a differentiable ``surrogate()``, which
gradient-only methods use (the surrogate belongs to the task, not to the method).

``Chain`` runs the prior's DDIM chain exactly as ``MotionPrior.sample`` does (same per-sample
generators, so the same seed gives the same x_T for every method), with three extra hooks: a wrapper
around the x0 predictor (inpainting), an explicit x_T, and a differentiable eta = 0 chain with
optional per-step gradient checkpointing (noise optimisation).
"""

from __future__ import annotations

import time
import warnings
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any, ClassVar

import numpy as np
import torch

from ..control.gradient import Timer
from ..prior.numerics import denormals_flushed
from ..prior.sampler import DDIMScheduler, draw_noise, sample_loop

__all__ = [
    "MethodOutput",
    "Method",
    "MethodError",
    "Chain",
    "TimedConstraint",
    "differentiable_terms",
    "total_loss",
    "normalize_batch",
    "split_constraints",
    "candidate_violations",
]


class MethodError(RuntimeError):
    """A method cannot run on the given input (the message says why)."""


@dataclass
class MethodOutput:
    """What every method returns.

    features_norm (N, F, 263) and joints (N, F, 22, 3) are np.float32; ``timings`` in seconds
    (``total`` always; ``denoiser`` = forward passes of the x0 predictor, ``constraints``,
    ``simulation`` where a constraint is tagged ``uses_simulation``); ``info`` is method specific.
    """

    features_norm: np.ndarray
    joints: np.ndarray
    lengths: np.ndarray
    timings: dict[str, float] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        n = len(self.lengths)
        if self.features_norm.shape[0] != n or self.joints.shape[0] != n:
            raise ValueError("MethodOutput: features, joints and lengths disagree on N")
        if self.joints.shape[-2:] != (22, 3) or self.features_norm.shape[-1] != 263:
            raise ValueError(f"MethodOutput: bad shapes {self.features_norm.shape}, {self.joints.shape}")


def normalize_batch(prompts, lengths, seeds) -> tuple[list[str], list[int], list[int]]:
    """Broadcast prompts/lengths/seeds like ``MotionPrior.sample`` (an int seed s gives s, s+1, ...)."""
    sizes = [len(v) for v in (prompts, lengths, seeds) if not isinstance(v, (str, int, np.integer))]
    n = sizes[0] if sizes else 1
    if any(s != n for s in sizes) or n == 0:
        raise ValueError(f"prompts, lengths and seeds must have the same non-zero length, got {sizes}")
    prompts = [prompts] * n if isinstance(prompts, str) else [str(p) for p in prompts]
    lengths = [int(lengths)] * n if isinstance(lengths, (int, np.integer)) else [int(v) for v in lengths]
    seeds = (
        [int(seeds) + k for k in range(n)]
        if isinstance(seeds, (int, np.integer))
        else [int(s) for s in seeds]
    )
    if min(lengths) < 1:
        raise ValueError(f"lengths must be >= 1, got {lengths}")
    return prompts, lengths, seeds


class TimedConstraint:
    """A transparent proxy that books the time of violation/success/loss under ``constraints`` (or
    ``simulation`` for constraints tagged ``uses_simulation``)."""

    def __init__(self, inner, timer: Timer):
        self._inner, self._timer = inner, timer
        self._part = "simulation" if getattr(inner, "uses_simulation", False) else "constraints"

    def __getattr__(self, name):
        attr = getattr(self._inner, name)
        if name in ("violation", "success", "loss", "error"):

            def timed(*a, **k):
                with self._timer(self._part):
                    return attr(*a, **k)

            return timed
        if name in ("surrogate", "repeat_interleave") and callable(attr):

            def wrapped(*a, **k):
                out = attr(*a, **k)
                return None if out is None else TimedConstraint(out, self._timer)

            return wrapped
        return attr

    @property
    def scope(self):
        return self._inner.scope

    @property
    def inner(self):
        return self._inner

    def __repr__(self) -> str:
        return f"Timed({self._inner!r})"


def _unwrap(c):
    return c.inner if isinstance(c, TimedConstraint) else c


def split_constraints(constraints: Sequence) -> tuple[list, list]:
    """(objectives, criteria) by ``kind``; anything else is an error."""
    objs, crits = [], []
    for c in constraints:
        kind = getattr(c, "kind", None)
        if kind == "objective":
            if not callable(getattr(c, "loss", None)):
                raise MethodError(f"objective {getattr(c, 'name', c)!r} has no loss()")
            objs.append(c)
        elif kind == "criterion":
            crits.append(c)
        else:
            raise MethodError(
                f"constraint {getattr(c, 'name', c)!r} has kind {kind!r}, expected 'objective' or 'criterion'"
            )
    return objs, crits


def differentiable_terms(constraints: Sequence) -> tuple[list, list[str]]:
    """Objectives as they are plus the ``surrogate()`` of every criterion that has one.

    Returns (terms, ignored names): a criterion without a surrogate cannot steer a gradient method;
    it is left out (and reported in the method's ``info``), never silently replaced.
    """
    objs, crits = split_constraints(constraints)
    terms, ignored = list(objs), []
    for c in crits:
        sur = c.surrogate() if callable(getattr(c, "surrogate", None)) else None
        if sur is None:
            ignored.append(c.name)
        else:
            terms.append(sur)
    if ignored:
        warnings.warn(
            f"criteria without a differentiable surrogate are ignored by a gradient method: {ignored}",
            stacklevel=3,
        )
    return terms, ignored


def total_loss(
    terms: Sequence, joints: torch.Tensor, lengths, weights: Sequence[float] | None = None
) -> torch.Tensor:
    """(N,) sum of the terms' losses on joints (N, F, 22, 3) torch; zeros when there are no terms."""
    n = joints.shape[0]
    out = joints.new_zeros(n)
    for k, term in enumerate(terms):
        loss = term.loss(joints, lengths)
        if loss.shape != (n,):
            raise MethodError(f"{term.name}: loss must have shape ({n},), got {tuple(loss.shape)}")
        out = out + (1.0 if weights is None else float(weights[k])) * loss
    return out


def candidate_violations(constraint, joints: np.ndarray, lengths: np.ndarray | None, m: int) -> np.ndarray:
    """One criterion on B*M motion-major candidates -> (B, M) violations (per-motion targets kept aligned,
    as ``MICController`` does: ``repeat_interleave(m)`` when the constraint offers it, else M calls)."""
    b = joints.shape[0] // m
    rep = getattr(constraint, "repeat_interleave", None)
    if callable(rep):
        lens = None if lengths is None else np.repeat(lengths, m)
        v = np.asarray(rep(m).violation(joints, lens), dtype=np.float64).reshape(b, m)
    else:
        per = joints.reshape(b, m, *joints.shape[1:])
        v = np.stack(
            [
                np.asarray(constraint.violation(np.ascontiguousarray(per[:, k]), lengths), np.float64)
                for k in range(m)
            ],
            axis=1,
        )
    return np.where(np.isfinite(v), v, 1e6)  # a non-finite candidate is the worst candidate


class Chain:
    """The prior's DDIM chain for one batch (same conventions as ``MotionPrior.sample``).

    ``text_override``: condition on this prompt instead (DNO optimises with ""). The denoiser's
    forward time is booked in ``timer`` under ``denoiser``.
    """

    def __init__(
        self,
        prior,
        prompts: Sequence[str],
        lengths: Sequence[int],
        seeds: Sequence[int],
        steps: int | str = 50,
        eta: float = 0.0,
        guidance: float = 2.5,
        timer: Timer | None = None,
        text_override: str | None = None,
    ):
        self.prior = prior
        self.prompts, self.lengths, self.seeds = list(prompts), list(lengths), list(seeds)
        self.n, self.frames = len(self.prompts), max(self.lengths)
        self.timer = timer or Timer()
        self.device = prior.device
        self.len_t = torch.tensor(self.lengths, dtype=torch.long, device=self.device)
        self.len_np = np.asarray(self.lengths, dtype=np.int64)
        texts = [text_override] * self.n if text_override is not None else self.prompts
        with torch.no_grad():
            self.emb = prior.encode_text(texts)
        # the prior's own timestep spacing (MotionPrior.spacing; MDM's leading one for other objects)
        self.scheduler = DDIMScheduler(prior.diffusion, steps, eta, getattr(prior, "spacing", "leading"))
        self.guidance = guidance
        raw_fn = prior.x0_fn(self.emb, self.len_t if prior.config.mask_frames else None, guidance)

        def timed(x, t):
            with self.timer("denoiser"):
                return raw_fn(x, t)

        self.x0_fn = timed
        self.shape = (self.n, self.frames, prior.config.nfeats)

    def generators(self) -> list[torch.Generator]:
        return [torch.Generator().manual_seed(s) for s in self.seeds]

    def initial_noise(self) -> torch.Tensor:
        """x_T exactly as ``sample_loop`` draws it from fresh per-sample generators."""
        return draw_noise(self.shape, self.generators(), device=self.device)

    def run(
        self,
        controller=None,
        init_noise: torch.Tensor | None = None,
        x0_wrap: Callable[[torch.Tensor, torch.Tensor, Callable], torch.Tensor] | None = None,
    ) -> torch.Tensor:
        """Sample features_norm (no autograd on the main chain). ``x0_wrap(x, t, fn)`` replaces fn."""
        fn = self.x0_fn if x0_wrap is None else (lambda x, t: x0_wrap(x, t, self.x0_fn))
        with torch.no_grad():
            return sample_loop(
                fn,
                self.shape,
                self.scheduler,
                controller=controller,
                generator=self.generators(),
                lengths=self.len_t,
                init_noise=init_noise,
                device=self.device,
            )

    def differentiable(
        self, z: torch.Tensor, checkpoint: bool = False, rows: slice | None = None
    ) -> torch.Tensor:
        """The eta = 0 DDIM chain from x_T = z with autograd (noise optimisation).

        ``rows`` selects a sub-batch of the motions (``z`` then holds those rows only).
        ``checkpoint`` recomputes each step in the backward pass (memory O(1) in the step count).
        """
        if self.scheduler.eta != 0:
            raise MethodError("the differentiable chain is the deterministic DDIM (eta = 0)")
        emb = self.emb if rows is None else self.emb[rows]
        lens = self.len_t if rows is None else self.len_t[rows]
        fn = self.prior.x0_fn(emb, lens if self.prior.config.mask_frames else None, self.guidance)
        sched = self.scheduler

        def step(x, i):
            t = torch.full((x.shape[0],), int(sched.timesteps[i]), dtype=torch.long, device=x.device)
            with self.timer("denoiser"):
                x0 = fn(x, t)
            return sched.step(x, i, x0).prev_sample

        x = z
        for i in range(sched.num_steps):
            if checkpoint and x.requires_grad:
                x = torch.utils.checkpoint.checkpoint(step, x, i, use_reentrant=False)
            else:
                x = step(x, i)
        return x


def to_numpy_joints(prior, features_norm: torch.Tensor, timer: Timer | None = None) -> np.ndarray:
    with torch.no_grad():
        if timer is None:
            return prior.to_joints(features_norm).cpu().numpy().astype(np.float32)
        with timer("decode"):
            return prior.to_joints(features_norm).cpu().numpy().astype(np.float32)


class Method(ABC):
    """A comparison row. Subclasses set ``name``, ``label``, ``Params`` (a dataclass) and ``deviations``."""

    name: ClassVar[str] = "method"
    label: ClassVar[str] = "Method"
    Params: ClassVar[type] = None  # a dataclass type
    base_deviations: ClassVar[tuple[str, ...]] = ()
    # rows that can start from a given x_T (``generate(..., init_noise=)``; e.g. the benchmark's shared
    # warm start) implement ``_generate(..., timer, init_noise=None)``
    accepts_init_noise: ClassVar[bool] = False

    def __init__(self, **overrides):
        known = {f.name for f in fields(self.Params)}
        unknown = set(overrides) - known
        if unknown:
            raise ValueError(
                f"{self.name}: unknown hyper-parameters {sorted(unknown)}; known: {sorted(known)}"
            )
        self.params = replace(self.Params(), **overrides)

    @property
    def deviations(self) -> list[str]:
        """Every way this row differs from the public implementation it reproduces."""
        return list(self.base_deviations) + self.extra_deviations()

    def extra_deviations(self) -> list[str]:
        return []

    def metadata(self) -> dict:
        return {
            "name": self.name,
            "label": self.label,
            "deviations": self.deviations,
            "params": asdict(self.params),
        }

    def generate(self, prior, prompts, lengths, constraints: Sequence, seeds,
                 init_noise=None) -> MethodOutput:
        """Run the method on one batch; timings['total'] covers everything.

        ``init_noise`` (N, F, 263), F = max(lengths), numpy or torch: the x_T to start from instead of
        the seeds' (only rows with ``accepts_init_noise``; the benchmark passes its shared warm start).
        """
        prompts, lengths, seeds = normalize_batch(prompts, lengths, seeds)
        extra = {}
        if init_noise is not None:
            if not self.accepts_init_noise:
                raise MethodError(f"{self.name} cannot start from a given x_T (init_noise)")
            x_t = torch.as_tensor(np.asarray(init_noise, dtype=np.float32), device=prior.device)
            want = (len(prompts), max(lengths), prior.config.nfeats)
            if tuple(x_t.shape) != want:
                raise MethodError(f"{self.name}: init_noise has shape {tuple(x_t.shape)}, expected {want}")
            extra["init_noise"] = x_t
        timer = Timer()
        timed = [TimedConstraint(_unwrap(c), timer) for c in constraints]
        t0 = time.perf_counter()
        with denormals_flushed():  # see mic_sim.prior.numerics: a 20x slower backward otherwise
            feats, info = self._generate(prior, prompts, lengths, timed, seeds, timer, **extra)
        joints = to_numpy_joints(prior, feats, timer)
        total = time.perf_counter() - t0
        timings = {"total": total}
        timings.update(timer.snapshot())
        info = {"method": self.name, "params": asdict(self.params), **info}
        return MethodOutput(
            features_norm=feats.detach().cpu().numpy().astype(np.float32),
            joints=joints,
            lengths=np.asarray(lengths, dtype=np.int64),
            timings=timings,
            info=info,
        )

    @abstractmethod
    def _generate(
        self, prior, prompts: list[str], lengths: list[int], constraints: list, seeds: list[int], timer: Timer
    ) -> tuple[torch.Tensor, dict]:
        """Return (features_norm (N, F, 263) torch, info)."""
