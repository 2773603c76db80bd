"""``mic_sample``: one call from a prior, prompts and constraints to MIC-controlled features_norm.

Section 4: "For a stable initialization, we adopt the optimization strategy used in prior methods
[DNO, ProgMoGen] as a warm start, and subsequently apply MIC for step-wise constraint control". The
warm start is any callable ``init_noise_fn(prompts, lengths, seeds) -> x_T (N, F, 263)`` (e.g. a
DNO/ProgMoGen noise optimiser); MIC's step-wise control then runs from that x_T.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import torch

from ..prior.numerics import denormals_flushed
from .config import MICConfig
from .controller import MICController

__all__ = ["mic_sample"]


def mic_sample(prior, prompts: Sequence[str], lengths: Sequence[int], seeds: Sequence[int],
               constraints: Sequence, config: MICConfig | None = None,
               init_noise_fn: Callable | None = None, generator: torch.Generator | None = None,
               ) -> tuple[torch.Tensor, dict]:
    """Sample with MIC; returns ``(features_norm (N, F, 263), diagnostics)``.

    ``prior``: a ``MotionPrior`` (``sample(..., controller=, init_noise=)``, ``to_joints``). eta is
    ``config.eta`` when any constraint is a criterion (the path-integral control needs noise), else
    ``config.eta_objective_only``. ``diagnostics`` is ``MICController.diagnostics()`` plus ``eta``,
    ``warm_start`` and, in ``times``: ``warm_start``, ``total`` and ``chain`` (the sampler's own work
    outside the controller: its denoiser calls and DDIM steps).
    """
    config = config or MICConfig()
    constraints = list(constraints)
    prompts, lengths, seeds = list(prompts), [int(v) for v in lengths], [int(s) for s in seeds]
    if not (len(prompts) == len(lengths) == len(seeds)) or not prompts:
        raise ValueError(f"prompts ({len(prompts)}), lengths ({len(lengths)}) and seeds ({len(seeds)}) "
                         "must have the same non-zero length")
    has_criterion = any(getattr(c, "kind", None) == "criterion" for c in constraints)
    eta = config.eta if has_criterion else config.eta_objective_only
    controller = MICController(constraints, prior.to_joints, config, generator)
    t0 = time.perf_counter()
    with denormals_flushed():  # see mic_sim.prior.numerics
        x, t_warm = _run(prior, prompts, lengths, seeds, constraints, config, eta, controller,
                         init_noise_fn, t0)
    total = time.perf_counter() - t0
    diag = controller.diagnostics()
    diag["eta"], diag["warm_start"] = eta, init_noise_fn is not None
    times = diag["times"]
    times["warm_start"], times["total"] = t_warm, total
    times["chain"] = total - t_warm - times.get("step", 0.0)
    return x, diag


def _run(prior, prompts, lengths, seeds, constraints, config, eta, controller, init_noise_fn, t0):
    init = None
    if init_noise_fn is not None:
        init = init_noise_fn(prompts, lengths, seeds)
        want = (len(prompts), max(lengths), prior.config.nfeats)
        if not torch.is_tensor(init) or tuple(init.shape) != want:
            raise ValueError(f"init_noise_fn must return a tensor of shape {want}, got "
                             f"{tuple(init.shape) if torch.is_tensor(init) else type(init).__name__}")
        init = init.detach().to(prior.device, torch.float32)
    t_warm = time.perf_counter() - t0
    with torch.no_grad():  # the controller enables autograd locally for Eq. 10
        x = prior.sample(prompts, lengths, seeds, steps=config.steps, eta=eta, guidance=config.guidance,
                         controller=controller if constraints else None, init_noise=init)
    return x, t_warm
