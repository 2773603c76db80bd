"""MIC hyper-parameters: one dataclass with the paper's values where the paper gives them.

Paper (Sec. 4, implementation details): M = 16 candidates per step (Eq. 9), a proposal q = N(mu, Sigma)
that starts as the standard normal and is adapted by the cross-entropy method with elite ratio 20%.
Everything else (gamma, W_max, lambda, temperature, EMA rate, window) is not given in the main text;
the values below are our choices, documented field by field.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

VARIANTS = ("mic", "no_regulation", "no_allocation", "no_coordination", "separate")
INJECTIONS = ("resample", "fresh", "normalized", "argmax")
GRAD_WRT = ("xt", "x0")
LOOKAHEADS = ("tweedie", "stochastic")


@dataclass(frozen=True)
class MICConfig:
    """All MIC knobs (see ``mic_sim.control`` for where each equation uses them).

    Path-integral control (Eq. 9)
      num_candidates: M noise increments per step and motion (paper: 16).
      temperature: E_k = violation_k / temperature in exp(-E) (violations are in the constraint's own
        units, metres for the geometric tasks; 0.1 means a 10 cm violation costs one nat).
      antithetic: draw the M candidates as M/2 pairs (eps, -eps) (our choice; a standard variance
        reduction of the same estimator): cancels the O(1/M) shrinkage and the zeroth-order
        Monte-Carlo noise of the self-normalised Eq. 9 estimate (see ``controller`` docstring).
      lookahead: "tweedie" (the paper: cost of the Tweedie estimate of each candidate) or
        "stochastic" (cost of x0 ~ N(x0_hat, r^2), r^2 = Var[x0 | x_prev] for a N(., data_var) prior:
        an unbiased estimate of the desirability; less biased for sharp criteria, noisier weights).
      injection: how the criterion control enters the DDIM step (see ``controller`` docstring);
        "fresh" (default; paper-literal Eq. 4: x = mean + sigma (u + fresh eps)), "resample"
        (sampling-importance-resampling), "normalized" (SCG soft: noise = sum w eps / sqrt(sum w^2)),
        "argmax" (SCG greedy: the best candidate's noise).
      cem: adapt q by the cross-entropy method (paper: yes); elite_ratio: paper 20% (ceil(0.2 M) = 4).
      cem_iters: proposal rounds per step (1: draw once, update q for the next step).
      cem_smoothing: alpha in q <- (1 - alpha) q + alpha q_elite (standard CE smoothing).
      cem_carry: q carried to the next step as mu <- c mu, Sigma <- 1 + c (Sigma - 1) (1 = keep).
      cem_kl_max: trust region KL(q || N(0, I)) <= cem_kl_max nats per motion, so that the
        importance ratios p0/q stay usable in the ~50k-dimensional noise space (log-ratio variance is
        about 2 KL); larger proposals are shrunk toward N(0, I).
      cem_min_var: floor of the diagonal Sigma; cem_on_scope: adapt q only on the union of the
        criteria's scope masks (q = p0 elsewhere, so those channels contribute nothing to p0/q).

    Gradient control (Eq. 10)
      objective_scale: log p(d | x) = -objective_scale * loss (the paper writes exp(-v_d); the scale is
        the objective's inverse temperature).
      grad_wrt: "xt" differentiates through the denoiser (Eq. 10 as written, default); "x0" takes the
        gradient w.r.t. the Tweedie estimate only (Jacobian taken as identity; no denoiser backward).
      objective_clip: bound on each objective control's RMS over the whole state, in noise units
        (None: no bound, the paper's Eq. 10). Our safeguard: Eq. 9's criterion controls are weighted means of
        unit-variance noise and so are bounded by construction, Eq. 10's are not; with a 10-step chain
        (large sigma_c) and objective_scale 100 one GEO-1 motion of the first CPU run diverged (C.Err
        8.9 m, max acc 13 m/frame^2). 1.0 lets an objective move the state by at most one noise unit
        per step (as much as one noise draw), commensurate with the criteria.

    Feedback regulator (Eq. 11)
      w_init: W_k at the first step; w_max: projection bound; gamma: integral gain; ema_rate: beta in
        the running violation scale s <- beta s + (1 - beta) c~; satisfied_tol: violations <= tol
        count as satisfied (c~ = 0, weight frozen). c is about 1 while a violation persists (it is
        normalised by its own EMA), so gamma = 0.05 over 50 steps lifts W from 1 to W_max = 3 only for
        a constraint that stays violated throughout.

    Control allocator (Eqs. 12-13)
      lam: effort penalty lambda. With one constraint on its scope the applied control is
        W^2 / (W^2 + lambda) u_k: 0.5 at W = 1, 0.9 at W = 3, so the regulator raises the pressure
        from half to nearly the full per-constraint control.

    Schedule and sampler
      window: control is applied on steps whose normalised timestep t / (T_train - 1) lies in
        [window[0], window[1]] (default: every step, as the paper describes).
      simulation_window, simulation_stride: criteria tagged ``uses_simulation`` (a physics check costs
        ~1 s per 16 candidates on 2 CPU cores) are only queried on steps inside ``simulation_window``
        (normalised t, as ``window``) and on every ``simulation_stride``-th step; on the other steps
        they contribute no control and the regulator holds their weight. Defaults (every step) are the
        paper's; the benchmark's CPU protocol narrows them and says so in its footnotes.
      eta: DDIM eta when any criterion is present (noise must exist to be controlled);
        eta_objective_only: eta for runs with objectives only (DDIM deterministic, as ProgMoGen).
      steps, guidance: DDIM steps and CFG scale handed to the prior by ``mic_sample`` (50 for the CPU
        budget; the benchmark protocol is ddim100, spec BENCHMARK-REFERENCE §1; CFG 2.5 as there).

    variant: "mic" or an ablation of Tab. 4/5: "no_regulation" (fixed W = w_init),
      "no_allocation" (u = sum_k W_k u_k, no masks, no least squares), "no_coordination"
      (u = mean_k u_k), "separate" (objectives by plain gradient guidance added outside the
      coordination, criteria by MIC's path-integral control with regulator + allocator).
    """

    # Eq. 9
    num_candidates: int = 16
    temperature: float = 0.1
    antithetic: bool = True
    lookahead: str = "tweedie"
    data_var: float = 1.0
    injection: str = "fresh"
    cem: bool = True
    elite_ratio: float = 0.2
    cem_iters: int = 1
    cem_smoothing: float = 0.5
    cem_carry: float = 1.0
    cem_kl_max: float = 0.25
    cem_min_var: float = 0.05
    cem_on_scope: bool = True
    # Eq. 10
    objective_scale: float = 100.0
    grad_wrt: str = "xt"
    objective_clip: float | None = 1.0
    # Eq. 11
    w_init: float = 1.0
    w_max: float = 3.0
    gamma: float = 0.05
    ema_rate: float = 0.9
    satisfied_tol: float = 0.0
    # Eqs. 12-13
    lam: float = 1.0
    # schedule
    window: tuple[float, float] = (0.0, 1.0)
    simulation_window: tuple[float, float] = (0.0, 1.0)
    simulation_stride: int = 1
    eta: float = 1.0
    eta_objective_only: float = 0.0
    steps: int | str = 50
    guidance: float = 2.5
    variant: str = "mic"

    def __post_init__(self):
        if self.num_candidates < 1:
            raise ValueError(f"num_candidates must be >= 1, got {self.num_candidates}")
        if not self.temperature >= 0:
            raise ValueError(f"temperature must be >= 0, got {self.temperature}")
        if self.injection not in INJECTIONS:
            raise ValueError(f"injection must be one of {INJECTIONS}, got {self.injection!r}")
        if not 0 < self.elite_ratio <= 1:
            raise ValueError(f"elite_ratio must lie in (0, 1], got {self.elite_ratio}")
        if self.cem_iters < 1:
            raise ValueError(f"cem_iters must be >= 1, got {self.cem_iters}")
        if not 0 <= self.cem_smoothing <= 1 or not 0 <= self.cem_carry <= 1:
            raise ValueError("cem_smoothing and cem_carry must lie in [0, 1]")
        if not self.cem_kl_max >= 0 or not 0 < self.cem_min_var <= 1:
            raise ValueError("cem_kl_max must be >= 0 and cem_min_var in (0, 1]")
        if self.lookahead not in LOOKAHEADS:
            raise ValueError(f"lookahead must be one of {LOOKAHEADS}, got {self.lookahead!r}")
        if not self.data_var > 0:
            raise ValueError(f"data_var must be > 0, got {self.data_var}")
        if self.objective_clip is not None and not self.objective_clip > 0:
            raise ValueError(f"objective_clip must be > 0 or None, got {self.objective_clip}")
        if self.grad_wrt not in GRAD_WRT:
            raise ValueError(f"grad_wrt must be one of {GRAD_WRT}, got {self.grad_wrt!r}")
        if not 0 <= self.w_init <= self.w_max:
            raise ValueError(f"need 0 <= w_init <= w_max, got {self.w_init}, {self.w_max}")
        if self.gamma < 0 or not 0 <= self.ema_rate < 1 or self.satisfied_tol < 0:
            raise ValueError("need gamma >= 0, 0 <= ema_rate < 1, satisfied_tol >= 0")
        if self.lam < 0:
            raise ValueError(f"lam must be >= 0, got {self.lam}")
        if self.simulation_stride < 1:
            raise ValueError(f"simulation_stride must be >= 1, got {self.simulation_stride}")
        slo, shi = self.simulation_window
        if not 0.0 <= slo <= shi <= 1.0:
            raise ValueError(f"simulation_window must satisfy 0 <= lo <= hi <= 1, got {(slo, shi)}")
        lo, hi = self.window
        if not 0 <= lo <= hi <= 1:
            raise ValueError(f"window must satisfy 0 <= lo <= hi <= 1, got {self.window}")
        if self.eta < 0 or self.eta_objective_only < 0:
            raise ValueError("eta must be >= 0")
        if self.variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}, got {self.variant!r}")

    @property
    def num_elites(self) -> int:
        return max(1, min(self.num_candidates, int(-(-self.elite_ratio * self.num_candidates // 1))))

    def replace(self, **kw) -> MICConfig:
        return replace(self, **kw)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> MICConfig:
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown MICConfig fields: {sorted(unknown)}")
        d = dict(d)
        if "window" in d:
            d["window"] = tuple(d["window"])
        if "simulation_window" in d:
            d["simulation_window"] = tuple(d["simulation_window"])
        return cls(**d)
