"""``MICController``: MIC's step-wise control (Sec. 3.4) behind the prior's controller protocol.

At every guided DDIM step (``__call__(state) -> Control``):

1. Violations of the current Tweedie estimate for every constraint feed the feedback regulator
   (Eq. 11); the weights W_t of this step are the ones accumulated *before* this update.
2. Objectives: u_k = -sigma_c * scale * grad loss_k through the Tweedie estimate (Eq. 10).
3. Criteria: M candidate increments eps^(m) ~ q, candidate next states mean + sigma_c eps^(m), their
   Tweedie estimates (one batched ``state.tweedie_next`` call for all B*M), every criterion evaluated
   on all candidates, weights exp(-v_k / temperature) p0/q, u_k = sum_m pi_k^(m) eps^(m) (Eq. 9); q is
   then adapted by CEM (see ``path_integral``).
4. Coordination: u = allocate(u_k, M_k, W_k, lambda) (Eqs. 12-13) or an ablation's rule.
5. Injection (Eq. 4, dz = b dt + sigma (u dt + d eps)): the DDIM step is
   ``x_prev = mean + mean_shift + sigma * noise`` and we return

       mean_shift = sigma * u
       noise      = fresh N(0, I)                 ("fresh", default: the literal Eq. 4)
                  = eps^(m*) - M_c * u_bar        ("resample": m* ~ Categorical(pi))
                  = sum_m w eps / sqrt(sum w^2)   ("normalized", SCG soft; criteria then not in u)
                  = eps^(argmax)                  ("argmax", SCG greedy; criteria then not in u)

   with pi the joint weights (cost = sum of the criteria), u_bar = sum_m pi^(m) eps^(m) and M_c the
   union of the criteria's scope masks.
   Discrete-time reasoning. The optimally controlled step kernel is the prior kernel N(mean, sigma^2)
   tilted by the desirability psi; over one step of size sigma a smooth psi changes the kernel's mean
   by sigma^2 grad log psi and its variance only at O(sigma^2 grad^2 log psi), so "mean + sigma (u +
   fresh eps)" with u = E_tilted[eps] (Eq. 7) is the consistent discretisation (Girsanov). Two
   finite-M effects decide whether Eq. 9's estimate of u is good enough: (a) the self-normalised
   estimate is shrunk by (1 - 1/M) and (b) it carries Monte-Carlo noise of order 1/sqrt(M) per channel,
   the same order as the step noise, which "fresh" would add on top of a full unit of noise
   (over-dispersion that does not vanish with more steps). Antithetic candidates (eps, -eps)
   (``MICConfig.antithetic``, default) remove both to first order: sum eps = 0 exactly, so u is the
   tilt alone. "resample" (sampling-importance-resampling, eps^(m*) ~ pi) also realises the tilted
   variance, but its law inherits the proposal's mismatch (under-dispersed once CEM moves q away from
   p0). "normalized" multiplies the drift by sqrt(ESS) (4x at M = 16 for a flat cost).
   Measured on the closed-form toy (tests/test_control_toy.py: linear energy, where the Tweedie
   look-ahead is exact; 100 DDIM steps, eta = 1, M = 16, 2000 samples, seed 0; KS p-value against the
   exact target N(-1.432, 0.977^2)):
       antithetic, CEM off: fresh mean -1.449 sd 0.984 p = 0.87;  resample -1.423 / 1.004 p = 0.32
       antithetic, CEM on:  fresh -1.428 / 0.981 p = 0.89;        resample -1.411 / 0.964 p = 0.33
       independent, CEM off: fresh -1.353 / 1.024 p = 0.001;      resample -1.355 / 0.966 p = 0.002
       independent, CEM on:  fresh -1.306 / 1.068 p = 2e-7;       resample -1.327 / 0.918 p = 2e-4
       normalized: mean -5.61, p ~ 0; uncontrolled: p ~ 0.
   "fresh" is the default: it is Eq. 4 as written and the closest in every setting.

sigma_c: the step's own DDIM sigma when eta > 0. With eta = 0 (sigma = 0) the noise cannot carry
control, so sigma_c is the DDPM posterior std of the same step pair,
sqrt((1 - ab_prev) / (1 - ab) * (1 - ab / ab_prev)) (the eta = 1 sigma), and the whole control enters
as the mean shift sigma_c * u (criteria: their Eq. 9 mean; candidates mean + sigma_c eps^(m)).

Per-step diagnostics (``records``): weights, violations, ESS, control norms, KL of q, and wall time
per part (denoiser, decode, constraints, simulation (constraints tagged ``uses_simulation``),
backward, control).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from ..prior.sampler import Control, StepState, draw_noise
from .allocator import allocate, average, weighted_sum
from .config import MICConfig
from .gradient import Timer, objective_controls
from .path_integral import (
    DiagonalGaussianProposal,
    effective_sample_size,
    importance_weights,
    path_integral_control,
)
from .regulator import FeedbackRegulator

__all__ = ["MICController", "StepRecord", "clip_rms", "control_sigma"]


def clip_rms(u: torch.Tensor, limit: float) -> torch.Tensor:
    """Scale each u[n, k] (noise units, (N, K, *event)) down so that its RMS over the event is at most
    ``limit`` (``MICConfig.objective_clip``): a control at most the size of one noise draw per unit of
    ``limit``. Controls within the bound are returned unchanged."""
    rms = u.flatten(2).norm(dim=-1) / math.sqrt(max(u[0, 0].numel(), 1)) if u.numel() else u.new_zeros(0)
    factor = torch.clamp(limit / rms.clamp_min(1e-30), max=1.0)
    return u * factor.reshape(*factor.shape, *([1] * (u.ndim - 2)))


def control_sigma(state: StepState) -> float:
    """sigma_c: the DDIM sigma, or the DDPM posterior std of the step when eta = 0 (see module doc)."""
    if state.sigma > 0:
        return float(state.sigma)
    ab, ab_prev = state.alpha_bar, state.alpha_bar_prev
    if ab_prev >= 1.0 or ab >= 1.0:
        return 0.0
    return float(math.sqrt(max((1 - ab_prev) / (1 - ab) * (1 - ab / ab_prev), 0.0)))


@dataclass
class StepRecord:
    """What one step did (numpy arrays, N = motions, K = constraints, Kc = criteria)."""

    i: int
    t: int
    active: bool
    sigma: float
    sigma_c: float
    weights: np.ndarray | None = None  # (N, K) W_t used at this step
    violations: np.ndarray | None = None  # (N, K) of the current x0 estimate
    normalised: np.ndarray | None = None  # (N, K) c_t of Eq. 11
    ess: np.ndarray | None = None  # (N, Kc) per-criterion effective sample size
    ess_joint: np.ndarray | None = None  # (N,)
    control_norm: np.ndarray | None = None  # (N, K) ||u_k||
    applied_norm: np.ndarray | None = None  # (N,) ||u||
    proposal_kl: np.ndarray | None = None  # (N,) KL(q || p0) after the update
    times: dict = field(default_factory=dict)


def _is_objective(c) -> bool:
    return getattr(c, "kind", None) == "objective"


def _evaluate(constraint, joints: np.ndarray, lengths: np.ndarray | None) -> np.ndarray:
    v = np.asarray(constraint.violation(joints, lengths), dtype=np.float64)
    if v.shape != (joints.shape[0],):
        raise ValueError(f"{constraint.name}: violation must be ({joints.shape[0]},), got {v.shape}")
    return v


class MICController:
    """MIC for a fixed set of constraints. ``to_joints(features_norm torch) -> joints torch``.

    ``generator``: a torch.Generator for the controller's own draws (candidates, resampling); None
    uses the sampler's per-motion generators (``state.generator``), so a motion's result does not
    depend on the other motions of its batch.
    """

    def __init__(self, constraints: Sequence, to_joints: Callable[[torch.Tensor], torch.Tensor],
                 config: MICConfig | None = None, generator: torch.Generator | None = None):
        self.constraints = list(constraints)
        for c in self.constraints:
            if getattr(c, "kind", None) not in ("objective", "criterion"):
                name, kind = getattr(c, "name", c), getattr(c, "kind", None)
                raise ValueError(f"constraint {name!r} has kind {kind!r}")
            if _is_objective(c) and not callable(getattr(c, "loss", None)):
                raise TypeError(f"objective {c.name!r} has no loss()")
        self.config = config or MICConfig()
        self._simulate_now = True  # MICConfig.simulation_window / _stride decide per step
        self.to_joints = to_joints
        self.generator = generator
        self.obj_idx = [k for k, c in enumerate(self.constraints) if _is_objective(c)]
        self.crit_idx = [k for k, c in enumerate(self.constraints) if not _is_objective(c)]
        self.records: list[StepRecord] = []
        self.timer = Timer()
        self._batch = None

    # -- set-up ----------------------------------------------------------------------------------
    @property
    def names(self) -> list[str]:
        return [c.name for c in self.constraints]

    def _reset(self, state: StepState) -> None:
        cfg = self.config
        b, f = state.x_t.shape[0], state.x_t.shape[1]
        event = tuple(state.x_t.shape[1:])
        self._batch = b
        self.records, self.timer = [], Timer()
        self.regulator = FeedbackRegulator(
            b, len(self.constraints), cfg.w_init, cfg.w_max, cfg.gamma, cfg.ema_rate, cfg.satisfied_tol,
            enabled=cfg.variant != "no_regulation")
        masks = []
        for c in self.constraints:
            m = np.asarray(c.scope.feature_mask(f), dtype=bool)
            if m.shape != event:
                raise ValueError(f"{c.name}: scope mask {m.shape} does not match the state's {event}")
            masks.append(m)
        dev = state.x_t.device
        self.masks = torch.as_tensor(np.stack(masks) if masks else np.zeros((0, *event), bool), device=dev)
        if self.crit_idx:
            self.crit_union = self.masks[self.crit_idx].any(0)
        else:
            self.crit_union = torch.zeros(event, dtype=torch.bool, device=dev)
        active = self.crit_union if cfg.cem_on_scope else None
        self.proposal = DiagonalGaussianProposal(
            (b, *event), active=active, device=dev, dtype=state.x_t.dtype, smoothing=cfg.cem_smoothing,
            carry=cfg.cem_carry, kl_max=cfg.cem_kl_max, min_var=cfg.cem_min_var)

    # -- randomness ------------------------------------------------------------------------------
    def _randn(self, state: StepState, m: int) -> torch.Tensor:
        if self.generator is None:
            return state.randn(m)
        return draw_noise((state.batch * m, *state.x_t.shape[1:]), self.generator, device=state.x_t.device,
                          dtype=state.x_t.dtype)

    def _antithetic(self, state: StepState, m: int, paired: bool) -> torch.Tensor:
        """(B, M, *event) standard normal; ``paired``: rows m and m + M/2 are (z, -z), which cancels
        the O(1/M) bias of the self-normalised estimate for near-linear costs (MICConfig doc)."""
        b, event = state.batch, state.x_t.shape[1:]
        if not paired:
            return self._randn(state, m).reshape(b, m, *event)
        h = (m + 1) // 2
        z = self._randn(state, h).reshape(b, h, *event)
        return torch.cat([z, -z], 1)[:, :m]

    def _uniform(self, state: StepState) -> torch.Tensor:
        gen = self.generator if self.generator is not None else state.generator
        b = state.batch
        if gen is None or isinstance(gen, torch.Generator):
            return torch.rand(b, generator=gen)
        return torch.cat([torch.rand(1, generator=g) for g in gen])

    # -- evaluation ------------------------------------------------------------------------------
    def _decode(self, x: torch.Tensor) -> np.ndarray:
        with self.timer("decode"), torch.no_grad():
            return self.to_joints(x).detach().cpu().numpy()

    def _skipped(self, c) -> bool:
        """A simulation criterion outside its query schedule on this step (MICConfig.simulation_*)."""
        return getattr(c, "uses_simulation", False) and not self._simulate_now

    def _simulation_step(self, state: StepState, num_train: int = 1000) -> bool:
        lo, hi = self.config.simulation_window
        tn = state.t / max(num_train - 1, 1)
        return lo <= tn <= hi and state.i % self.config.simulation_stride == 0

    def _violations(self, idx: list[int], joints: np.ndarray, lengths: np.ndarray | None) -> np.ndarray:
        """(N, len(idx)) violations of the constraints ``idx`` on joints (N, ...); NaN = not queried."""
        out = np.zeros((joints.shape[0], len(idx)))
        for j, k in enumerate(idx):
            c = self.constraints[k]
            if self._skipped(c):
                out[:, j] = np.nan
                continue
            with self.timer("simulation" if getattr(c, "uses_simulation", False) else "constraints"):
                out[:, j] = _evaluate(c, joints, lengths)
        return out

    def _candidate_violations(self, joints: np.ndarray, lengths: np.ndarray | None, m: int) -> np.ndarray:
        """Criteria on all candidates: joints (B*M, ...) motion-major -> (B, M, Kc).

        A constraint with ``repeat_interleave(m)`` (per-motion targets repeated motion-major) is called
        once on all B*M candidates; otherwise it is called M times on B motions (candidate m of every
        motion), which keeps per-motion targets aligned with their rows.
        """
        b = joints.shape[0] // m
        out = np.zeros((b, m, len(self.crit_idx)))
        per = joints.reshape(b, m, *joints.shape[1:])
        lens_rep = None if lengths is None else np.repeat(lengths, m)
        for j, k in enumerate(self.crit_idx):
            c = self.constraints[k]
            if self._skipped(c):  # equal cost for every candidate: uniform weights, no control
                continue
            with self.timer("simulation" if getattr(c, "uses_simulation", False) else "constraints"):
                rep = getattr(c, "repeat_interleave", None)
                if callable(rep):
                    out[:, :, j] = _evaluate(rep(m), joints, lens_rep).reshape(b, m)
                else:
                    for mm in range(m):
                        out[:, mm, j] = _evaluate(c, np.ascontiguousarray(per[:, mm]), lengths)
        return out

    # -- the step --------------------------------------------------------------------------------
    def _in_window(self, state: StepState, num_train: int = 1000) -> bool:
        lo, hi = self.config.window
        tn = state.t / max(num_train - 1, 1)
        return lo <= tn <= hi

    def __call__(self, state: StepState) -> Control | None:
        if state.i == 0 or self._batch != state.batch:
            self._reset(state)
        t0 = time.perf_counter()
        before = self.timer.snapshot()
        cfg = self.config
        sigma_c = control_sigma(state)
        rec = StepRecord(i=state.i, t=state.t, active=False, sigma=float(state.sigma), sigma_c=sigma_c)
        if not self.constraints or state.is_last or sigma_c <= 0 or not self._in_window(state):
            self.records.append(rec)
            return None
        rec.active = True
        self._simulate_now = self._simulation_step(state)
        lengths = None if state.lengths is None else state.lengths.detach().cpu().numpy()
        b = state.batch

        # 1. regulator (Eq. 11) on the current Tweedie estimate
        joints0 = self._decode(state.x0_hat)
        viol = self._violations(list(range(len(self.constraints))), joints0, lengths)
        weights = self.regulator.weights.copy()
        held = np.isnan(viol).all(0)  # simulation criteria not queried on this step: hold W and scale
        scale = self.regulator.scale.copy()
        rec.normalised = self.regulator.update(np.nan_to_num(viol, nan=0.0))
        self.regulator.weights[:, held], self.regulator.scale[:, held] = weights[:, held], scale[:, held]
        rec.weights, rec.violations = weights, viol

        # 2. objectives (Eq. 10)
        objectives = [self.constraints[k] for k in self.obj_idx]
        u_obj, _ = objective_controls(objectives, state.x_t, state.x0_hat, state.denoise, self.to_joints,
                                      lengths, sigma_c, cfg.objective_scale, cfg.grad_wrt, self.timer)
        if self.obj_idx and cfg.objective_clip is not None:
            u_obj = clip_rms(u_obj, cfg.objective_clip)

        # 3. criteria (Eq. 9)
        controls = torch.zeros((b, len(self.constraints), *state.x_t.shape[1:]), dtype=state.x_t.dtype,
                               device=state.x_t.device)
        if self.obj_idx:
            controls[:, self.obj_idx] = u_obj
        noise = None
        replacement = None
        if self.crit_idx:
            eps, pis, pi_joint = self._path_integral(state, sigma_c, lengths, rec)
            for j, k in enumerate(self.crit_idx):
                controls[:, k] = path_integral_control(eps, pis[j])
            u_bar = path_integral_control(eps, pi_joint)
            if cfg.injection == "fresh":
                noise = None  # the scheduler draws fresh N(0, I) from the sampling generator(s)
            elif cfg.injection == "resample":
                pick = self._categorical(state, pi_joint)
                noise = eps[torch.arange(b), pick] - self.crit_union.to(eps.dtype) * u_bar
            elif cfg.injection == "argmax":
                replacement = eps[torch.arange(b), pi_joint.argmax(1)]
            elif cfg.injection == "normalized":
                ones = [1] * (eps.ndim - 2)
                w = pi_joint.reshape(b, -1, *ones)
                replacement = (w * eps).sum(1) / (pi_joint**2).sum(1).sqrt().reshape(-1, *ones)

        # 4. coordination (Eqs. 12-13 or an ablation)
        with self.timer("control"):
            u = self._coordinate(controls, weights, replacement is not None)
            rec.control_norm = controls.flatten(2).norm(dim=-1).cpu().numpy()
            rec.applied_norm = u.flatten(1).norm(dim=-1).cpu().numpy()

        # 5. injection (Eq. 4)
        if state.sigma > 0:
            mean_shift = state.sigma * u
            if replacement is not None:
                noise = replacement
        else:  # eta = 0: everything as a mean shift with sigma_c (module docstring)
            mean_shift = sigma_c * (u if replacement is None else u + replacement)
            noise = None
        after = self.timer.snapshot()
        rec.times = {k: after.get(k, 0.0) - before.get(k, 0.0) for k in after}
        rec.times["step"] = time.perf_counter() - t0
        self.timer.totals["step"] += rec.times["step"]
        self.records.append(rec)
        return Control(mean_shift=mean_shift, noise=noise)

    def _categorical(self, state: StepState, pi: torch.Tensor) -> torch.Tensor:
        """m* ~ Categorical(pi) per motion by inverse CDF on one uniform per motion."""
        u = self._uniform(state).to(pi.device, pi.dtype).unsqueeze(1)
        cdf = pi.cumsum(1)
        return torch.searchsorted(cdf, u * cdf[:, -1:]).squeeze(1).clamp_max(pi.shape[1] - 1)

    def _path_integral(self, state: StepState, sigma_c: float, lengths, rec: StepRecord):
        cfg = self.config
        b, m = state.batch, cfg.num_candidates
        event = state.x_t.shape[1:]
        for _ in range(cfg.cem_iters):
            z = self._antithetic(state, m, cfg.antithetic)
            eps = self.proposal.sample(z)
            cand = (state.mean.unsqueeze(1) + sigma_c * eps).reshape(b * m, *event)
            with self.timer("denoiser"), torch.no_grad():
                x0c = state.tweedie_next(cand)
            if cfg.lookahead == "stochastic":
                # x0 ~ N(x0_hat, r^2) with r^2 = Var[x0 | x_prev] of a N(., data_var) prior: then
                # exp(-E(x0)) is an unbiased estimate of the desirability psi(x_prev) of Eq. 6
                ab = state.alpha_bar_prev
                r2 = cfg.data_var * (1 - ab) / (ab * cfg.data_var + 1 - ab)
                x0c = x0c + math.sqrt(max(r2, 0.0)) * self._randn(state, m)
            joints = self._decode(x0c)
            criteria_v = self._candidate_violations(joints, lengths, m)  # (B, M, Kc)
            log_ratio = self.proposal.log_ratio(eps)
            with self.timer("control"):
                v = torch.as_tensor(criteria_v, dtype=eps.dtype, device=eps.device)
                pis = [importance_weights(v[..., j], log_ratio, cfg.temperature) for j in range(v.shape[-1])]
                pi_joint = importance_weights(v.sum(-1), log_ratio, cfg.temperature)
                if cfg.cem:
                    self.proposal.update(eps, pi_joint, cfg.num_elites)
        rec.ess = torch.stack([effective_sample_size(p) for p in pis], 1).cpu().numpy()
        rec.ess_joint = effective_sample_size(pi_joint).cpu().numpy()
        rec.proposal_kl = self.proposal.kl().cpu().numpy()
        if cfg.cem:
            self.proposal.next_step()
        return eps, pis, pi_joint

    def _coordinate(self, controls: torch.Tensor, weights: np.ndarray,
                    criteria_by_noise: bool) -> torch.Tensor:
        cfg = self.config
        w = torch.as_tensor(weights, dtype=controls.dtype, device=controls.device)
        keep = list(range(controls.shape[1]))
        if criteria_by_noise:  # SCG-style replacement: the criteria act through the noise only
            keep = self.obj_idx
        if not keep:
            return torch.zeros_like(controls[:, 0])
        c, wk, mk = controls[:, keep], w[:, keep], self.masks[keep]
        if cfg.variant in ("mic", "no_regulation"):
            return allocate(c, mk, wk, cfg.lam)
        if cfg.variant == "no_allocation":
            return weighted_sum(c, wk)
        if cfg.variant == "no_coordination":
            return average(c)
        # "separate": objectives by plain gradient guidance, criteria coordinated among themselves
        objs = [j for j, k in enumerate(keep) if k in self.obj_idx]
        crits = [j for j, k in enumerate(keep) if k in self.crit_idx]
        u = torch.zeros_like(controls[:, 0])
        if objs:
            u = u + c[:, objs].sum(1)
        if crits:
            u = u + allocate(c[:, crits], mk[crits], wk[:, crits], cfg.lam)
        return u

    # -- reporting -------------------------------------------------------------------------------
    def diagnostics(self) -> dict:
        """Stacked per-step arrays over the active steps plus time totals (seconds)."""
        act = [r for r in self.records if r.active]

        def stack(name):
            vals = [getattr(r, name) for r in act if getattr(r, name) is not None]
            return np.stack(vals) if vals else None

        return {
            "names": self.names,
            "kinds": [c.kind for c in self.constraints],
            "steps": [r.i for r in act],
            "timesteps": [r.t for r in act],
            "weights": stack("weights"),
            "violations": stack("violations"),
            "normalised": stack("normalised"),
            "ess": stack("ess"),
            "ess_joint": stack("ess_joint"),
            "control_norm": stack("control_norm"),
            "applied_norm": stack("applied_norm"),
            "proposal_kl": stack("proposal_kl"),
            "final_weights": None if self._batch is None else self.regulator.weights.copy(),
            "times": self.timer.snapshot(),
            "config": self.config.to_dict(),
        }
