"""MIC and its Table 4/5 variants behind the Method interface (``mic_sim.control.mic_sample``).

Rows: ``mic`` (variant "mic"), ``mic_separate`` ("separate"), ``mic_no_regulation``,
``mic_no_allocation``, ``mic_no_coordination``: the same ``MICConfig`` with only ``variant`` changed.
Warm start (paper Sec. 4, implementation details: "we adopt the optimization strategy used in prior
methods [DNO, ProgMoGen] as a warm start"): x_T is first optimised by ``optimize_noise`` on the
differentiable terms (objectives + surrogates), then MIC samples from it. ``warm_start_iters = 0``
turns it off.

The warm start optimises x_T for one particular chain, so it only carries over when MIC then runs
that chain: by default it optimises through MIC's own DDIM steps, and with ``MICConfig.eta = 0``
MIC's chain is exactly that deterministic chain plus the control (the criterion control then enters
as a mean shift, see ``mic_sim.control.controller``). Measured on HSI-2 sample 0 (shipped prior,
no simulation criterion, 1 thread): 20 iterations through a 10-step chain followed by 50 stochastic
(eta = 1) steps left C.Err at 0.357 (unconstrained 0.368); 100 iterations through the same 10-step
chain gave 0.066 with eta = 1 and 0.000 with eta = 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..control import MICConfig, mic_sample
from .base import Method, MethodError, differentiable_terms
from .noise_opt import make_init_noise_fn, terms_loss_fn


@dataclass
class MICParams:
    config: dict = field(default_factory=dict)  # MICConfig overrides (variant is set by the row)
    warm_start_iters: int = 20  # CPU budget; see deviations
    warm_start_lr: float = 5e-2
    warm_start_ode_steps: int | None = None  # None: MIC's own chain (MICConfig.steps), so that the
    # optimised x_T is optimal for the chain it then drives (with eta = 0 exactly that chain)
    warm_start_text: bool = True
    warm_start_warmup: int | None = None  # lr warm-up iterations; None: DNO's min(50, iters // 2)
    # "own": optimise x_T here (warm_start_iters; 0 = none); "given": start from the x_T passed to
    # generate(..., init_noise=) (the benchmark's shared warm start, computed once per task sample)
    warm_start: str = "own"


class MIC(Method):
    """MIC (the paper's method): ``mic_sample`` with ``init_noise_fn`` = our ``optimize_noise`` warm start."""

    name = "mic"
    label = "MIC"
    variant = "mic"
    Params = MICParams
    accepts_init_noise = True

    def __init__(self, **overrides):
        super().__init__(**overrides)
        if self.params.warm_start not in ("own", "given"):
            raise ValueError(f"{self.name}: warm_start must be 'own' or 'given', "
                             f"got {self.params.warm_start!r}")

    def mic_config(self) -> MICConfig:
        cfg = dict(self.params.config)
        cfg["variant"] = self.variant
        return MICConfig.from_dict(cfg)

    def extra_deviations(self) -> list[str]:
        p, cfg = self.params, self.mic_config()
        out = []
        if str(cfg.steps) not in ("100", "ddim100"):
            out.append(f"DDIM {cfg.steps} steps (paper: the benchmark's ddim100).")
        if p.warm_start == "given":
            out.append("Starts from a given warm-start x_T (in the benchmark: the shared warm start of "
                       "the 'Warm start only' row, computed once per task sample).")
        elif p.warm_start_iters:
            out.append(
                f"Warm start: {p.warm_start_iters} DNO-style noise-optimisation iterations through a "
                f"{p.warm_start_ode_steps or cfg.steps}-step chain (text kept); the paper does not give its "
                f"warm-start budget."
            )
        else:
            out.append("No warm start: the step-wise control (Eqs. 9-13) from the seed's x_T.")
        return out

    def _generate(self, prior, prompts, lengths, constraints, seeds, timer, init_noise=None):
        p, cfg = self.params, self.mic_config()
        info, record, init_fn = {}, {}, None
        if p.warm_start == "given":
            if init_noise is None:
                raise MethodError(f"{self.name}: warm_start='given' needs generate(..., init_noise=x_T)")
            info["warm_start"] = "given"

            def init_fn(prompts, lengths, seeds):
                return init_noise
        elif init_noise is not None:
            raise MethodError(f"{self.name}: a given x_T needs warm_start='given' (it would be ignored)")
        elif p.warm_start_iters:
            terms, ignored = differentiable_terms(constraints)
            info["warm_start_ignored"] = ignored
            if terms:
                init_fn = make_init_noise_fn(
                    prior,
                    terms_loss_fn(terms),
                    record,
                    iters=p.warm_start_iters,
                    lr=p.warm_start_lr,
                    ode_steps=p.warm_start_ode_steps or cfg.steps,
                    warmup=(min(50, p.warm_start_iters // 2) if p.warm_start_warmup is None
                            else p.warm_start_warmup),
                    decorrelate_scale=1000.0,
                    text_override=None if p.warm_start_text else "",
                    guidance=cfg.guidance,
                    timer=timer,
                )
        x, diag = mic_sample(prior, prompts, lengths, seeds, constraints, cfg, init_noise_fn=init_fn)
        if "result" in record:
            res = record["result"]
            info["warm_start_loss"] = [res.loss_history[0].tolist(), res.loss_history[-1].tolist()]
        times = diag["times"]
        # mic_sample runs the chain through prior.sample: book its parts in this method's timer
        # ("chain" = the sampler's own denoiser calls and DDIM arithmetic outside the controller)
        timer.totals["denoiser"] += times.get("denoiser", 0.0) + times.get("chain", 0.0)
        # (constraints / simulation are already booked by the TimedConstraint proxies MIC receives)
        for part in ("decode", "backward", "control"):
            if part in times:
                timer.totals[part] += times[part]
        fw = diag.get("final_weights")
        info.update(
            {
                "variant": cfg.variant,
                "eta": diag.get("eta"),
                "final_weights": None if fw is None else np.asarray(fw).tolist(),
                "controller_times": times,
            }
        )
        return x, info


class MICSeparate(MIC):
    name, label, variant = "mic_separate", "Separate handling", "separate"


class MICNoRegulation(MIC):
    name, label, variant = "mic_no_regulation", "w/o regulation", "no_regulation"


class MICNoAllocation(MIC):
    name, label, variant = "mic_no_allocation", "w/o allocation", "no_allocation"


class MICNoCoordination(MIC):
    name, label, variant = "mic_no_coordination", "w/o coordination", "no_coordination"


@dataclass
class MICNoWarmStartParams(MICParams):
    warm_start_iters: int = 0


class MICNoWarmStart(MIC):
    """MIC's step-wise control (Eqs. 9-13) alone, from the seed's x_T: what the warm start adds is the
    difference to the MIC row (issue #18)."""

    name, label, variant = "mic_no_warm_start", "MIC, no warm start", "mic"
    Params = MICNoWarmStartParams
