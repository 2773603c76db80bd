"""MIC end to end on a tiny random prior (HashTextEncoder + a one-layer Denoiser): seconds, no weights."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mic_sim.constraints import AreaConstraint, KeyframeHeight, SuccessCriterion
from mic_sim.constraints.base import Scope
from mic_sim.control import MICConfig, MICController, mic_sample
from mic_sim.prior.denoiser import Denoiser, DenoiserConfig
from mic_sim.prior.model import MotionPrior
from mic_sim.prior.text import HashTextEncoder

PROMPTS, LENGTHS, SEEDS = ["a person walks forward", "a person jumps"], [20, 16], [3, 4]
CFG = MICConfig(steps=8, num_candidates=4)


@pytest.fixture(autouse=True)
def _one_thread(one_thread):
    """One torch thread for every test here (conftest.one_thread)."""


@pytest.fixture(scope="module")
def prior():
    torch.manual_seed(0)
    den = Denoiser(DenoiserConfig(latent_dim=32, layers=1, heads=2, ff_size=64, text_dim=16, dropout=0.0))
    return MotionPrior(den, HashTextEncoder(16))


def _objective():
    return KeyframeHeight([1.5, 1.0, 1.5])


def _criterion():
    return SuccessCriterion(AreaConstraint(center=(0.0, 0.0), half_size=(0.5, 0.5)))


class _Counting:
    """A duck-typed criterion that counts its calls; optionally offers repeat_interleave (returning
    itself, so the calls are counted here) and is tagged as a simulation."""

    kind = "criterion"

    def __init__(self, repeatable: bool, uses_simulation: bool = False):
        self.name, self.calls, self.rows = "counting", 0, []
        self.uses_simulation = uses_simulation
        if repeatable:
            self.repeat_interleave = lambda m: self

    @property
    def scope(self):
        return Scope(frames=None, joints=(0,))

    def violation(self, joints, lengths=None):
        self.calls += 1
        self.rows.append(len(joints))
        return np.abs(np.asarray(joints)[:, :, 0, 1]).mean(1)

    def success(self, joints, lengths=None):
        return self.violation(joints, lengths) < 0.1


def test_mic_end_to_end_objective_and_criterion(prior):
    cons = [_objective(), _criterion()]
    x, d = mic_sample(prior, PROMPTS, LENGTHS, SEEDS, cons, CFG)
    assert x.shape == (2, 20, 263) and torch.isfinite(x).all()
    steps = len(d["steps"])
    assert steps == CFG.steps - 1  # every step but the last (which has no noise to control)
    assert d["weights"].shape == (steps, 2, 2) and d["violations"].shape == (steps, 2, 2)
    assert d["ess"].shape == (steps, 2, 1) and (d["ess"] >= 1 - 1e-6).all()
    assert d["eta"] == CFG.eta and d["names"] == [c.name for c in cons]
    for part in ("denoiser", "decode", "constraints", "backward", "control", "step", "total", "chain"):
        assert d["times"][part] >= 0
    assert d["times"]["total"] >= d["times"]["step"] >= d["times"]["denoiser"]
    # regulator: weights only grow, within [0, W_max]
    w = d["weights"]
    assert (np.diff(w, axis=0) >= -1e-12).all() and w.max() <= CFG.w_max
    # deterministic for fixed seeds
    x2, _ = mic_sample(prior, PROMPTS, LENGTHS, SEEDS, cons, CFG)
    assert torch.equal(x, x2)


def test_objective_only_uses_eta0_and_gradient_reduces_the_violation(prior):
    obj = _objective()
    seeds = list(range(10, 16))
    prompts, lengths = ["a person walks"] * 6, [20] * 6
    base = prior.sample(prompts, lengths, seeds, steps=CFG.steps, eta=0.0)
    x, d = mic_sample(prior, prompts, lengths, seeds, [obj], CFG)
    assert d["eta"] == 0.0
    v0 = obj.violation(prior.to_joints(base).numpy(), lengths)
    v1 = obj.violation(prior.to_joints(x).numpy(), lengths)
    assert v1.mean() < v0.mean() - 0.03


@pytest.mark.parametrize("variant", ["mic", "no_regulation", "no_allocation", "no_coordination", "separate"])
@pytest.mark.parametrize("injection", ["fresh", "resample", "normalized", "argmax"])
def test_variants_and_injections_run(prior, variant, injection):
    cfg = CFG.replace(variant=variant, injection=injection, steps=4, grad_wrt="x0")
    x, d = mic_sample(prior, PROMPTS, LENGTHS, SEEDS, [_objective(), _criterion()], cfg)
    assert torch.isfinite(x).all()
    if variant == "no_regulation":
        assert np.all(d["weights"] == cfg.w_init)


def test_empty_window_equals_the_uncontrolled_sampler(prior):
    cfg = CFG.replace(window=(0.0, 0.0))
    x, d = mic_sample(prior, PROMPTS, LENGTHS, SEEDS, [_criterion()], cfg)
    ref = prior.sample(PROMPTS, LENGTHS, SEEDS, steps=cfg.steps, eta=cfg.eta)
    assert torch.equal(x, ref) and d["steps"] == []


def test_control_changes_the_sample_and_batch_independence(prior):
    cons = [_objective(), _criterion()]
    x, _ = mic_sample(prior, PROMPTS, LENGTHS, SEEDS, cons, CFG)
    ref = prior.sample(PROMPTS, LENGTHS, SEEDS, steps=CFG.steps, eta=CFG.eta)
    assert not torch.allclose(x, ref)
    # a motion's result does not depend on its batch mates (per-motion generators and state)
    x0, _ = mic_sample(prior, PROMPTS[:1], LENGTHS[:1], SEEDS[:1], cons, CFG)
    torch.testing.assert_close(x0[0], x[0], atol=1e-4, rtol=1e-4)


def test_warm_start_is_used(prior):
    calls = []

    def init_noise_fn(prompts, lengths, seeds):
        calls.append((list(prompts), list(lengths), list(seeds)))
        return torch.zeros(len(prompts), max(lengths), 263)

    x, d = mic_sample(prior, PROMPTS, LENGTHS, SEEDS, [], CFG, init_noise_fn=init_noise_fn)
    assert calls == [(PROMPTS, LENGTHS, SEEDS)] and d["warm_start"]
    ref = prior.sample(PROMPTS, LENGTHS, SEEDS, steps=CFG.steps, eta=CFG.eta_objective_only,
                       init_noise=torch.zeros(2, 20, 263))
    assert torch.equal(x, ref)
    with pytest.raises(ValueError, match="init_noise_fn"):
        mic_sample(prior, PROMPTS, LENGTHS, SEEDS, [], CFG, init_noise_fn=lambda *a: torch.zeros(2, 5, 263))


@pytest.mark.parametrize("repeatable", [True, False])
def test_candidate_batching_and_simulation_timing(prior, repeatable):
    c = _Counting(repeatable, uses_simulation=True)
    cfg = CFG.replace(steps=3)
    _, d = mic_sample(prior, PROMPTS, LENGTHS, SEEDS, [c], cfg)
    active = len(d["steps"])
    m = cfg.num_candidates
    per_step = 1 + (1 if repeatable else m)  # regulator's x0 check + candidates
    assert c.calls == active * per_step
    assert max(c.rows) == (2 * m if repeatable else 2)
    assert d["times"]["simulation"] > 0 and d["times"].get("constraints", 0.0) == 0.0


def test_bad_constraints_are_rejected():
    class NoKind:
        name = "x"
        kind = "wish"

    with pytest.raises(ValueError):
        MICController([NoKind()], lambda x: x)
    with pytest.raises(ValueError):
        mic_sample(None, ["a"], [10, 12], [1], [], CFG)


def test_criteria_with_eta0_act_through_the_mean(prior):
    """eta = 0: no noise to control; the criterion's Eq. 9 mean enters as sigma_c * u (module doc)."""
    ctrl = MICController([_criterion()], prior.to_joints, CFG)
    with torch.no_grad():
        x = prior.sample(PROMPTS, LENGTHS, SEEDS, steps=CFG.steps, eta=0.0, controller=ctrl)
    ref = prior.sample(PROMPTS, LENGTHS, SEEDS, steps=CFG.steps, eta=0.0)
    d = ctrl.diagnostics()
    assert len(d["steps"]) == CFG.steps - 1 and not torch.allclose(x, ref)
    assert all(r.sigma == 0 and r.sigma_c > 0 for r in ctrl.records if r.active)


def test_simulation_schedule_queries_only_scheduled_steps_and_holds_the_weight(prior):
    c = _Counting(True, uses_simulation=True)
    cfg = CFG.replace(steps=6, simulation_stride=2)
    _, d = mic_sample(prior, PROMPTS, LENGTHS, SEEDS, [c], cfg)
    steps = d["steps"]  # indices of the active steps
    queried = [i for i in steps if i % 2 == 0]
    assert 0 < len(queried) < len(steps)
    assert c.calls == 2 * len(queried)  # regulator's x0 check + one batched candidate call per step
    w = d["weights"]  # (active steps, N, K): W before each step's update
    for k, i in enumerate(steps[:-1]):
        if i % 2 == 1:  # skipped: the weight after it equals the weight before it
            np.testing.assert_allclose(w[k + 1], w[k])
    with pytest.raises(ValueError):
        MICConfig(simulation_stride=0)
