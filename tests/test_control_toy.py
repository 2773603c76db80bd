"""MIC's step-wise control on a toy diffusion whose target posterior (Eq. 2) is known in closed form.

Prior: x0 ~ N(m0, s0^2) in one dimension, the exact denoiser E[x0 | x_t] (linear in x_t), run through
the real ``DDIMScheduler`` / ``sample_loop`` with eta = 1. The chain is linear-Gaussian, so the law
of its *uncontrolled* output, N(m_out, v_out), is computed exactly from the scheduler's own
coefficients (it is slightly narrower than the prior: DDIM's fixed-small variance); the target of
Eq. 2 is that law times exp(-E).

Linear energy E(x) = k x: for a Gaussian prior the Tweedie look-ahead is exact here (the
desirability psi(x) = E[exp(-k x0) | x] is exp(-k x0_hat(x)) times a constant per step, which
cancels in Eq. 9's self-normalised weights), so any mismatch is an error of Eq. 9, the importance
ratio or the injection. Target: N(m_out - k v_out, v_out).

Quadratic energy E = (x - a)^2 / (2 s^2): Gaussian posterior with known mean/var. There the paper's
plug-in look-ahead exp(-E(x0_hat)) over-tilts while x0 is still uncertain (it ignores Var[x0 | x_t]),
a property of the approximation that the test pins down; the "stochastic" look-ahead removes most of it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy import stats

from mic_sim.control import MICConfig, MICController
from mic_sim.prior import DDIMScheduler, GaussianDiffusion, sample_loop

M0, S0 = 0.0, 1.0
STEPS = 100
N = 2000


class _Scope:
    def feature_mask(self, frames: int) -> np.ndarray:
        return np.ones((frames, 1), dtype=bool)


class _Energy:
    """A criterion whose 'violation' is an energy E(x) of the 1-D state (joints = the state)."""

    kind = "criterion"

    def __init__(self, name, fn):
        self.name, self.fn, self.scope = name, fn, _Scope()

    def violation(self, joints, lengths=None):
        return self.fn(np.asarray(joints, dtype=np.float64)[:, 0, 0])

    def success(self, joints, lengths=None):
        return np.ones(len(joints), dtype=bool)


class _QuadraticObjective:
    kind = "objective"

    def __init__(self, target):
        self.name, self.target, self.scope = "quad-objective", target, _Scope()

    def loss(self, joints, lengths=None):
        return (joints[:, 0, 0] - self.target) ** 2

    def violation(self, joints, lengths=None):
        return np.abs(np.asarray(joints)[:, 0, 0] - self.target)

    def success(self, joints, lengths=None):
        return self.violation(joints) < 0.05


def _denoiser(diff: GaussianDiffusion):
    ab_all = torch.tensor(diff.alphas_cumprod, dtype=torch.float32)

    def fn(x, t):
        ab = ab_all[t].view(-1, 1, 1)
        return M0 + S0**2 * ab.sqrt() / (ab * S0**2 + 1 - ab) * (x - ab.sqrt() * M0)

    return fn


def _run(constraints, config=None, eta=1.0, seed=0, n=N):
    diff = GaussianDiffusion(1000)
    sched = DDIMScheduler(diff, STEPS, eta)
    ctrl = MICController(constraints, lambda x: x, config) if constraints else None
    g = torch.Generator().manual_seed(seed)
    x = sample_loop(_denoiser(diff), (n, 1, 1), sched, controller=ctrl, generator=g)
    return x[:, 0, 0].double().numpy(), ctrl


@pytest.fixture(autouse=True)
def _one_thread(one_thread):
    """One torch thread for every test here (conftest.one_thread)."""


@pytest.fixture(scope="module")
def output_law():
    """Exact (mean, var) of the uncontrolled chain's output, from the scheduler's coefficients."""
    diff = GaussianDiffusion(1000)
    sched = DDIMScheduler(diff, STEPS, 1.0)
    fn = _denoiser(diff)
    m, v = 0.0, 1.0
    for i in range(sched.num_steps):
        t = torch.full((2,), int(sched.timesteps[i]))
        x = torch.tensor([0.0, 1.0], dtype=torch.float64).view(2, 1, 1)
        _, mean = sched.eps_and_mean(x, i, fn(x.float(), t).double())
        beta, alpha = float(mean[0]), float(mean[1] - mean[0])
        sig = float(sched.sigmas[i]) if i < sched.num_steps - 1 else 0.0
        m, v = alpha * m + beta, alpha**2 * v + sig**2
    return m, v


K = 1.5
EXACT = MICConfig(lam=0.0, temperature=1.0, cem=False)  # one constraint, no effort penalty


def _linear_target(law):
    m, v = law
    return stats.norm(m - K * v, math.sqrt(v))


def test_output_law_is_near_the_prior(output_law):
    m, v = output_law
    assert abs(m - M0) < 1e-3 and 0.9 < v / S0**2 <= 1.0
    x, _ = _run(None, n=4000)
    assert stats.kstest(x, stats.norm(m, math.sqrt(v)).cdf).pvalue > 0.01


def test_uncontrolled_misses_the_target(output_law):
    x, _ = _run(None)
    assert stats.kstest(x, _linear_target(output_law).cdf).pvalue < 1e-3


@pytest.mark.parametrize("injection", ["fresh", "resample"])
def test_path_integral_matches_posterior_linear_energy(output_law, injection):
    tgt = _linear_target(output_law)
    x, ctrl = _run([_Energy("lin", lambda x: K * x)], EXACT.replace(injection=injection))
    assert stats.kstest(x, tgt.cdf).pvalue > 0.01
    assert abs(x.mean() - tgt.mean()) < 0.06
    assert abs(x.std() / tgt.std() - 1) < 0.05
    d = ctrl.diagnostics()
    assert d["ess_joint"].min() > 1 and d["ess_joint"].max() <= 16 + 1e-6


def test_path_integral_with_cem_stays_close(output_law):
    """The paper's CEM-adapted proposal: the p0/q ratio keeps the estimate on target."""
    tgt = _linear_target(output_law)
    x, ctrl = _run([_Energy("lin", lambda x: K * x)], EXACT.replace(cem=True))
    assert ctrl.diagnostics()["proposal_kl"].max() > 1e-3  # q did move
    assert abs(x.mean() - tgt.mean()) < 0.1
    assert abs(x.std() / tgt.std() - 1) < 0.05


def test_independent_candidates_shrink_the_control(output_law):
    """Without antithetic pairs the self-normalised Eq. 9 estimate is shrunk by ~(1 - 1/M)."""
    tgt = _linear_target(output_law)
    x, _ = _run([_Energy("lin", lambda x: K * x)], EXACT.replace(antithetic=False))
    assert x.mean() > tgt.mean() + 0.04


def test_scg_normalized_overcontrols(output_law):
    """SCG's soft rule sum w eps / sqrt(sum w^2) scales the drift by sqrt(ESS): clearly off target."""
    tgt = _linear_target(output_law)
    x, _ = _run([_Energy("lin", lambda x: K * x)], EXACT.replace(injection="normalized"))
    assert stats.kstest(x, tgt.cdf).pvalue < 1e-3
    assert x.mean() < tgt.mean() - 1.0


def test_quadratic_energy(output_law):
    m, v = output_law
    a, s = 2.0, 0.7
    pv = 1 / (1 / v + 1 / s**2)
    pm = pv * (m / v + a / s**2)
    energy = _Energy("quad", lambda x: (x - a) ** 2 / (2 * s**2))
    # Tweedie plug-in (paper): moves toward a, overshoots the posterior mean, stays below a
    x, _ = _run([energy], EXACT)
    assert pm + 0.1 < x.mean() < a
    # stochastic look-ahead (unbiased desirability estimate): close to the closed-form posterior
    x, _ = _run([energy], EXACT.replace(lookahead="stochastic"))
    assert abs(x.mean() - pm) < 0.1
    assert abs(x.std() / math.sqrt(pv) - 1) < 0.15


@pytest.mark.parametrize("grad_wrt", ["xt", "x0"])
@pytest.mark.parametrize("eta", [0.0, 1.0])
def test_gradient_control_pulls_toward_target(grad_wrt, eta):
    target = 1.5
    cfg = MICConfig(lam=0.0, objective_scale=1.0, grad_wrt=grad_wrt)
    x0, _ = _run(None, eta=eta, n=500)
    x, ctrl = _run([_QuadraticObjective(target)], cfg, eta=eta, n=500)
    # mean squared distance to the target at least halves (Eq. 10 is a DPS-like plug-in: it may
    # overshoot the exact posterior, so only the pull is asserted)
    assert ((x - target) ** 2).mean() < 0.5 * ((x0 - target) ** 2).mean()
    assert abs(x.mean() - target) < abs(x0.mean() - target)
    assert ctrl.diagnostics()["control_norm"].max() > 0
