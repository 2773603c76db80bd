"""Step-wise guidance rows on the prior's control seam (``StepState -> Control``): ReAlign-style
reward nudging and the Table 3 ablations (Baselines A-D).

ReAlign (BENCHMARK-REFERENCE §6): after each scheduler step producing x_{t-1}, one gradient-ascent
step on a reward, x <- x + lambda grad_x r(x, t). ReAlign's reward is its step-aware SPM model (text
and motion encoders), which does not exist for our prior; the reward here is the negative summed
constraint loss (objectives + criteria surrogates) of the Tweedie estimate of x_{t-1}:
r(x) = -sum_k loss_k(joints(x̂0(x, t_prev))). With eta = 0 the step's x_{t-1} is its mean, so the
nudge is the mean shift lambda grad r(mean).

Baselines A-D (paper Sec. 4.2) share MIC's sampler and everything but the criterion estimator:
objectives by MIC's Eq. 10 gradient control (``control.objective_controls``, same scale), DDIM eta as
MIC (1 with criteria), controls combined by MIC's allocator (Eq. 13) with fixed weights (no
regulator), injected as mean_shift = sigma * u (fresh noise). The criterion control u_k is:

A  ``surrogate``:  Eq. 10 on the criterion's surrogate() (gradient guidance).
B  ``spsa``:       SPSA (Spall): M/2 Rademacher pairs D_p on the criteria's scope,
                   g = mean_p [E(mean + s c D_p) - E(mean - s c D_p)] / (2c) D_p.
C  ``reinforce``:  score function (Williams): M draws e_m ~ N(0, I) on the scope,
                   g = mean_m A_m e_m, A_m = (E_m - mean E) / std E (baseline-subtracted, standardised).
D  ``es``:         evolution strategies (Salimans et al.): M/2 antithetic pairs +-e, centred-rank
                   fitness r_m in [-0.5, 0.5], g = (1 / M) sum_m r_m e_m.

E(x) is a criterion's violation on the Tweedie estimate of the candidate next state (one batched
denoiser call for the M candidates: the same M = 16 evaluations per step as MIC's Eq. 9), s the
control sigma. B-D take the normalised descent step u_k = -kappa g / rms(g) (rms over the scope;
u_k = 0 when all M candidates score the same), so the three differ only in their direction estimate.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from ..control.allocator import allocate
from ..control.controller import control_sigma
from ..control.gradient import objective_controls
from ..prior.sampler import Control, StepState
from .base import (
    Chain,
    Method,
    MethodError,
    candidate_violations,
    differentiable_terms,
    split_constraints,
    total_loss,
)

ESTIMATORS = ("surrogate", "spsa", "reinforce", "es")


# -- ReAlign ---------------------------------------------------------------------------------------
class RewardNudge:
    """x_{t-1} <- x_{t-1} + lam * grad r(x_{t-1}), r = -sum loss of the Tweedie estimate (ReAlign-style)."""

    def __init__(self, terms: Sequence, to_joints: Callable, lam: float, clip: float | None = None):
        self.terms, self.to_joints, self.lam, self.clip = list(terms), to_joints, float(lam), clip
        self.grad_norms: list[np.ndarray] = []

    def __call__(self, state: StepState) -> Control | None:
        if not self.terms or self.lam == 0:
            return None
        lengths = None if state.lengths is None else state.lengths.cpu().numpy()
        with torch.enable_grad():
            x = state.mean.detach().requires_grad_(True)
            x0 = state.tweedie_next(x)
            loss = total_loss(self.terms, self.to_joints(x0), lengths)
            (g,) = torch.autograd.grad(loss.sum(), x, allow_unused=True)
        if g is None:
            return None
        g = torch.where(torch.isfinite(g), g, torch.zeros_like(g))
        self.grad_norms.append(g.flatten(1).norm(dim=1).cpu().numpy())
        shift = -self.lam * g
        if self.clip is not None:  # keeps one nudge within the noise scale (our safeguard, not ReAlign's)
            shift = shift.clamp(-self.clip, self.clip)
        return Control(mean_shift=shift)


@dataclass
class ReAlignParams:
    lam: float = 1.0  # our choice (ReAlign's lambdas for an SPM reward do not transfer); see docstring
    clip: float | None = 1.0  # per-element bound of one nudge (features_norm units); None = off
    steps: int | str = 50
    guidance: float = 2.5


class ReAlign(Method):
    """ReAlign-style reward-guided sampling with reward = -constraint loss (one nudge per DDIM step)."""

    name = "realign"
    label = "ReAlign"
    Params = ReAlignParams
    base_deviations = (
        "No SPM reward model exists for our prior: the reward is the negative constraint loss (objectives + "
        "criteria surrogates) on the Tweedie estimate of x_{t-1}, not ReAlign's text/motion "
        "alignment reward.",
        "Step size lambda (default 1.0, features_norm units) and the per-element clip of each nudge (1.0) "
        "are our choices (ReAlign's lambda_t2m / lambda_m2m belong to its SPM reward).",
    )

    def extra_deviations(self) -> list[str]:
        return [f"DDIM {self.params.steps} steps (reference protocol: ddim100)."]

    def _generate(self, prior, prompts, lengths, constraints, seeds, timer):
        p = self.params
        terms, ignored = differentiable_terms(constraints)
        chain = Chain(prior, prompts, lengths, seeds, p.steps, 0.0, p.guidance, timer)
        ctrl = RewardNudge(terms, prior.to_joints, p.lam, p.clip)
        out = chain.run(controller=ctrl)
        gn = np.stack(ctrl.grad_norms) if ctrl.grad_norms else None
        return out, {"ignored": ignored, "mean_grad_norm": None if gn is None else gn.mean(0).tolist()}


# -- Table 3 ablations -------------------------------------------------------------------------------
def centered_ranks(x: torch.Tensor) -> torch.Tensor:
    """Rows of x (B, M) -> centred ranks in [-0.5, 0.5] (Salimans et al. fitness shaping).

    Ties are broken by position."""
    m = x.shape[1]
    ranks = torch.empty_like(x)
    ranks.scatter_(1, x.argsort(1), torch.arange(m, dtype=x.dtype, device=x.device).expand_as(x).contiguous())
    return ranks / max(m - 1, 1) - 0.5


def zeroth_order_gradient(
    estimator: str, eps: torch.Tensor, costs: torch.Tensor, c: float = 1.0
) -> torch.Tensor:
    """Direction estimates g (B, F, D) of d E / d eps from candidate increments eps (B, M, F, D), costs
    (B, M).

    spsa: eps = [+c D_1..+c D_P, -c D_1..-c D_P]; reinforce: iid; es: [+e_1..+e_P, -e_1..-e_P].
    """
    b, m = costs.shape
    shape = (b, m) + (1,) * (eps.ndim - 2)
    if estimator == "spsa":
        h = m // 2
        diff = (costs[:, :h] - costs[:, h : 2 * h]) / (2 * c)  # (B, P)
        delta = eps[:, :h] / c
        return (diff.view(b, h, *shape[2:]) * delta).mean(1)
    if estimator == "reinforce":
        adv = costs - costs.mean(1, keepdim=True)
        std = costs.std(1, keepdim=True, unbiased=False)
        adv = torch.where(std > 1e-12, adv / std.clamp_min(1e-12), torch.zeros_like(adv))
        return (adv.view(shape) * eps).mean(1)
    if estimator == "es":
        r = centered_ranks(costs)
        flat = (costs.max(1, keepdim=True).values - costs.min(1, keepdim=True).values) <= 1e-12
        r = torch.where(flat, torch.zeros_like(r), r)
        return (r.view(shape) * eps).mean(1)
    raise ValueError(f"unknown estimator {estimator!r}")


class CriterionAblationController:
    """MIC's step structure with the criterion control replaced by ``estimator`` (see module docstring)."""

    def __init__(
        self,
        constraints: Sequence,
        to_joints: Callable,
        estimator: str,
        num_candidates: int = 16,
        step_rms: float = 0.5,
        spsa_c: float = 1.0,
        objective_scale: float = 100.0,
        lam: float = 1.0,
        weight: float = 1.0,
        grad_wrt: str = "xt",
        simulation_window: Sequence[float] = (0.0, 1.0),
        simulation_stride: int = 1,
    ):
        if estimator not in ESTIMATORS:
            raise ValueError(f"estimator must be one of {ESTIMATORS}, got {estimator!r}")
        if estimator != "surrogate" and num_candidates < 2:
            raise ValueError("zeroth-order estimators need num_candidates >= 2")
        self.constraints = list(constraints)
        self.objs, self.crits = split_constraints(self.constraints)
        self.order = self.objs + self.crits
        self.to_joints, self.estimator = to_joints, estimator
        self.m, self.kappa, self.c = int(num_candidates), float(step_rms), float(spsa_c)
        self.scale, self.lam, self.weight, self.grad_wrt = (
            float(objective_scale),
            float(lam),
            float(weight),
            grad_wrt,
        )
        # only Baseline A may touch surrogates; B-D see criteria through violation() alone
        self.surrogates = (
            [c.surrogate() if callable(getattr(c, "surrogate", None)) else None for c in self.crits]
            if estimator == "surrogate"
            else [None] * len(self.crits)
        )
        self.evaluations = 0
        self.simulation_evaluations = 0
        # criteria tagged ``uses_simulation`` are queried on the steps MIC queries them (MICConfig's
        # simulation_window / simulation_stride), so the two spend the same number of simulations
        self.sim_window = (float(simulation_window[0]), float(simulation_window[1]))
        self.sim_stride = int(simulation_stride)
        if not 0.0 <= self.sim_window[0] <= self.sim_window[1] <= 1.0 or self.sim_stride < 1:
            raise ValueError(f"bad simulation schedule {self.sim_window}, stride {self.sim_stride}")
        self._batch = None

    def _reset(self, state: StepState) -> None:
        f = state.x_t.shape[1]
        masks = [np.asarray(c.scope.feature_mask(f), bool) for c in self.order]
        dev = state.x_t.device
        self.masks = torch.as_tensor(np.stack(masks), device=dev) if masks else None
        crit = [np.asarray(c.scope.feature_mask(f), bool) for c in self.crits]
        self.active = torch.as_tensor(
            np.any(crit, 0) if crit else np.zeros(state.x_t.shape[1:], bool), device=dev
        )
        self._batch = state.batch

    def _draw(self, state: StepState) -> torch.Tensor:
        b, m, event = state.batch, self.m, state.x_t.shape[1:]
        if self.estimator == "reinforce":
            z = state.randn(m).reshape(b, m, *event)
        else:
            h = m // 2
            z = state.randn(h).reshape(b, h, *event)
            if self.estimator == "spsa":
                z = torch.sign(z) * self.c
            z = torch.cat([z, -z], 1)
        return z * self.active.to(z.dtype)

    def __call__(self, state: StepState) -> Control | None:
        if state.i == 0 or self._batch != state.batch:
            self._reset(state)
        sigma_c = control_sigma(state)
        if not self.order or state.is_last or sigma_c <= 0:
            return None
        b = state.batch
        lengths = None if state.lengths is None else state.lengths.cpu().numpy()
        controls = state.x_t.new_zeros((b, len(self.order), *state.x_t.shape[1:]))
        if self.objs:
            controls[:, : len(self.objs)], _ = objective_controls(
                self.objs,
                state.x_t,
                state.x0_hat,
                state.denoise,
                self.to_joints,
                lengths,
                sigma_c,
                self.scale,
                self.grad_wrt,
            )
        if self.crits:
            if self.estimator == "surrogate":
                for j, sur in enumerate(self.surrogates):
                    if sur is not None:
                        u, _ = objective_controls(
                            [sur],
                            state.x_t,
                            state.x0_hat,
                            state.denoise,
                            self.to_joints,
                            lengths,
                            sigma_c,
                            self.scale,
                            self.grad_wrt,
                        )
                        controls[:, len(self.objs) + j] = u[:, 0]
            else:
                eps = self._draw(state)  # (B, M, F, D)
                m = eps.shape[1]
                cand = (state.mean.unsqueeze(1) + sigma_c * eps).reshape(b * m, *state.x_t.shape[1:])
                with torch.no_grad():
                    joints = self.to_joints(state.tweedie_next(cand)).cpu().numpy()
                self.evaluations += m
                nact = self.active.sum().clamp_min(1).to(eps.dtype)
                tn = state.t / 999.0  # normalised timestep, as MICController._simulation_step
                simulate = (self.sim_window[0] <= tn <= self.sim_window[1]
                            and state.i % self.sim_stride == 0)
                for j, c in enumerate(self.crits):
                    if getattr(c, "uses_simulation", False):
                        if not simulate:
                            continue  # not queried on this step: no control from it (as MIC)
                        self.simulation_evaluations += m
                    costs = torch.as_tensor(
                        candidate_violations(c, joints, lengths, m), dtype=eps.dtype, device=eps.device
                    )
                    g = zeroth_order_gradient(self.estimator, eps, costs, self.c)
                    rms = (g.pow(2).flatten(1).sum(1) / nact).sqrt().view(b, *([1] * (g.ndim - 1)))
                    u = torch.where(rms > 1e-12, -self.kappa * g / rms.clamp_min(1e-12), torch.zeros_like(g))
                    controls[:, len(self.objs) + j] = u
        w = torch.full((b, len(self.order)), self.weight, dtype=controls.dtype, device=controls.device)
        u = allocate(controls, self.masks, w, self.lam)
        sigma = state.sigma if state.sigma > 0 else sigma_c
        return Control(mean_shift=sigma * u)


@dataclass
class AblationParams:
    num_candidates: int = 16  # = MIC's M: the same evaluation budget per step
    step_rms: float = 0.5  # kappa (B-D), noise units, our choice
    spsa_c: float = 1.0
    objective_scale: float = 100.0  # = MICConfig.objective_scale
    lam: float = 1.0  # = MICConfig.lam
    weight: float = 1.0  # = MICConfig.w_init, fixed (no regulator)
    eta: float = 1.0  # = MICConfig.eta (criteria need noise); objectives only: eta_objective_only
    eta_objective_only: float = 0.0
    steps: int | str = 50
    guidance: float = 2.5
    # the simulation criterion's query schedule (B-D; A uses the surrogate): = MICConfig's fields
    simulation_window: tuple = (0.0, 1.0)
    simulation_stride: int = 1
    # "none": the seed's x_T; "given": the x_T passed to generate(..., init_noise=), in the benchmark
    # the shared warm start MIC starts from
    warm_start: str = "none"


class _Ablation(Method):
    estimator = "surrogate"
    Params = AblationParams
    accepts_init_noise = True

    def extra_deviations(self) -> list[str]:
        p = self.params
        out = [
            f"Budget: {p.num_candidates} criterion evaluations per step (= MIC's M), one batched "
            f"denoiser call "
            f"for the candidates; kappa = {p.step_rms} (our choice).",
            "Baselines A-D are defined in one sentence each by the paper; their concrete estimators, "
            "step size "
            "and coordination (MIC's allocator with fixed weights) are ours.",
        ]
        if self.estimator == "surrogate":
            out[0] = (
                "Gradient guidance: one denoiser forward + backward per step per surrogate (no candidates)."
            )
        elif tuple(p.simulation_window) != (0.0, 1.0) or p.simulation_stride != 1:
            lo, hi = p.simulation_window
            every = "every step" if p.simulation_stride == 1 else f"one step in {p.simulation_stride}"
            out.append(f"The simulation criterion is queried on {every} with normalised t in "
                       f"[{lo:g}, {hi:g}], as MIC's rows.")
        if p.warm_start == "given":
            out.append("Starts from a given warm-start x_T (in the benchmark: the shared warm start MIC "
                       "starts from).")
        if str(p.steps) not in ("100", "ddim100"):
            out.append(f"DDIM {p.steps} steps, eta = {p.eta:g} with criteria (reference protocol: ddim100).")
        return out

    def _generate(self, prior, prompts, lengths, constraints, seeds, timer, init_noise=None):
        p = self.params
        if p.warm_start not in ("none", "given"):
            raise MethodError(f"{self.name}: warm_start must be 'none' or 'given', got {p.warm_start!r}")
        if (p.warm_start == "given") != (init_noise is not None):
            raise MethodError(f"{self.name}: warm_start={p.warm_start!r} "
                              f"{'needs' if init_noise is None else 'ignores'} a given x_T (init_noise)")
        _, crits = split_constraints(constraints)
        eta = p.eta if crits else p.eta_objective_only
        chain = Chain(prior, prompts, lengths, seeds, p.steps, eta, p.guidance, timer)
        ctrl = CriterionAblationController(
            constraints,
            prior.to_joints,
            self.estimator,
            p.num_candidates,
            p.step_rms,
            p.spsa_c,
            p.objective_scale,
            p.lam,
            p.weight,
            simulation_window=p.simulation_window,
            simulation_stride=p.simulation_stride,
        )
        out = chain.run(controller=ctrl, init_noise=init_noise)
        ignored = (
            [c.name for c, s in zip(ctrl.crits, ctrl.surrogates) if s is None]
            if self.estimator == "surrogate"
            else []
        )
        return out, {
            "estimator": self.estimator,
            "eta": eta,
            "criterion_evaluations_per_motion": ctrl.evaluations,
            "simulation_evaluations_per_motion": ctrl.simulation_evaluations,
            "warm_start": p.warm_start,
            "ignored": ignored,
        }


class BaselineA(_Ablation):
    """Baseline A: criteria replaced by their surrogates, gradient guidance (Eq. 10 form)."""

    name, label, estimator = "baseline_a", "Baseline A", "surrogate"


class BaselineB(_Ablation):
    """Baseline B: zeroth-order (SPSA) gradient estimate of the criteria."""

    name, label, estimator = "baseline_b", "Baseline B", "spsa"


class BaselineC(_Ablation):
    """Baseline C: REINFORCE score-function estimate of the criteria's gradient."""

    name, label, estimator = "baseline_c", "Baseline C", "reinforce"


class BaselineD(_Ablation):
    """Baseline D: evolution strategies (antithetic, centred ranks)."""

    name, label, estimator = "baseline_d", "Baseline D", "es"
