"""Every comparison row runs through the one Method interface and does what it claims on tiny priors.

Direct optimisers (IK, MDM Edit, PriorMDM, DNO, ProgMoGen) are checked on the random-weight tiny
prior; step-wise controllers (ReAlign, Baselines A-D, MIC rows) on the Gaussian tiny prior, whose
last DDIM step keeps the state (see test_baselines_common).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch
from test_baselines_common import (
    LENGTHS,
    PROMPTS,
    SEEDS,
    N,
    area_criterion,
    gaussian_prior,
    head_objective,
    mean_violation,
    one_thread,  # noqa: F401  (autouse fixture)
    tiny_prior,
)

from mic_sim.baselines import METHODS, get_method, run_method_on_task
from mic_sim.baselines.ik import temporal_smoothness
from mic_sim.constraints import AreaConstraint, CriterionConstraint

STEPS = 20
FAST = {  # small budgets so that every row runs in seconds
    "dno": {"iters": 6, "warmup": 2},
    "progmogen": {"iters": 3, "steps": 5},
    "ik": {"iters": 10}, "ik_reg": {"iters": 10},
    "mdm_edit": {"target_iters": 10}, "priormdm": {"target_iters": 10},
    "warm_start": {"iters": 4, "warmup": 1},
}


def fast(name: str, **extra) -> dict:
    o = dict(FAST.get(name, {}))
    if name.startswith("mic"):
        o.update(warm_start_iters=3, config={"steps": STEPS})
    elif "steps" in get_method(name).metadata()["params"] and "steps" not in o:
        o["steps"] = STEPS
    o.update(extra)
    return o


@pytest.fixture(scope="module")
def tiny():
    return tiny_prior()


@pytest.fixture(scope="module")
def gauss():
    return gaussian_prior()


@pytest.fixture(scope="module")
def reference(gauss):
    return get_method("mdm", steps=STEPS).generate(gauss, PROMPTS, LENGTHS, [], SEEDS)


@pytest.mark.parametrize("name", list(METHODS))
def test_every_row_runs_and_returns_the_interface(tiny, name):
    cons = [head_objective(2), area_criterion()]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out = get_method(name, **fast(name)).generate(tiny, PROMPTS[:2], LENGTHS[:2], cons, SEEDS[:2])
    assert out.features_norm.shape == (2, max(LENGTHS[:2]), 263) and out.features_norm.dtype == np.float32
    assert out.joints.shape == (2, max(LENGTHS[:2]), 22, 3) and out.joints.dtype == np.float32
    assert np.isfinite(out.joints).all() and out.lengths.tolist() == LENGTHS[:2]
    assert out.timings["total"] > 0 and out.timings["denoiser"] > 0
    parts = sum(out.timings.get(k, 0.0) for k in ("denoiser", "constraints", "simulation"))
    assert parts <= 1.01 * out.timings["total"]  # no part is booked twice
    assert out.info["method"] == name


def test_unconstrained_row_is_the_prior_sample(tiny):
    out = get_method("mdm", steps=STEPS).generate(tiny, PROMPTS, LENGTHS, [], SEEDS)
    ref = tiny.sample(PROMPTS, LENGTHS, SEEDS, steps=STEPS)
    assert np.allclose(out.features_norm, ref.numpy(), atol=1e-5)
    again = get_method("mdm", steps=STEPS).generate(tiny, PROMPTS, LENGTHS, [], SEEDS)
    assert np.array_equal(out.features_norm, again.features_norm)


@pytest.mark.parametrize("name", ["ik", "ik_reg", "mdm_edit", "priormdm"])
def test_direct_editors_reduce_the_head_error(tiny, name):
    head = head_objective()
    base = get_method("mdm", steps=STEPS).generate(tiny, PROMPTS, LENGTHS, [], SEEDS)
    out = get_method(name, steps=STEPS).generate(tiny, PROMPTS, LENGTHS, [head], SEEDS)
    assert mean_violation(head, out) < 0.6 * mean_violation(head, base)


def test_ik_reg_is_smoother_than_ik(tiny):
    head = head_objective()
    a = get_method("ik", steps=STEPS).generate(tiny, PROMPTS, LENGTHS, [head], SEEDS)
    b = get_method("ik_reg", steps=STEPS).generate(tiny, PROMPTS, LENGTHS, [head], SEEDS)
    lens = torch.tensor(LENGTHS)
    assert temporal_smoothness(torch.from_numpy(b.features_norm), lens).mean() < \
        temporal_smoothness(torch.from_numpy(a.features_norm), lens).mean()


def test_mdm_edit_keeps_the_root_trajectory(tiny):
    head = head_objective()
    base = get_method("mdm", steps=STEPS).generate(tiny, PROMPTS, LENGTHS, [], SEEDS)
    out = get_method("mdm_edit", steps=STEPS).generate(tiny, PROMPTS, LENGTHS, [head], SEEDS)
    assert np.allclose(out.features_norm[..., :3], base.features_norm[..., :3], atol=1e-5)


@pytest.mark.parametrize("name,over", [("dno", {"iters": 40, "warmup": 5}),
                                       ("progmogen", {"iters": 15, "lr": 0.05, "steps": 10})])
def test_noise_optimisers_reduce_their_loss(tiny, name, over):
    head = head_objective()
    out = get_method(name, **over).generate(tiny, PROMPTS, LENGTHS, [head], SEEDS)
    first, last = np.array(out.info["loss_first"]), np.array(out.info["loss_last"])
    assert np.all(last < first) and last.mean() < 0.5 * first.mean()


def test_dno_uses_the_empty_prompt_and_progmogen_the_text(tiny):
    head = head_objective()
    a = get_method("dno", iters=2, warmup=1).generate(tiny, PROMPTS, LENGTHS, [head], SEEDS)
    b = get_method("dno", iters=2, warmup=1).generate(tiny, ["something else"] * N, LENGTHS, [head], SEEDS)
    assert np.allclose(a.features_norm, b.features_norm, atol=1e-5)
    c = get_method("progmogen", iters=2, steps=5).generate(tiny, PROMPTS, LENGTHS, [head], SEEDS)
    pg = get_method("progmogen", iters=2, steps=5)
    d = pg.generate(tiny, ["something else"] * N, LENGTHS, [head], SEEDS)
    assert not np.allclose(c.features_norm, d.features_norm, atol=1e-3)


def test_realign_reduces_the_head_error(gauss, reference):
    head = head_objective()
    out = get_method("realign", steps=STEPS, lam=0.3).generate(gauss, PROMPTS, LENGTHS, [head], SEEDS)
    assert mean_violation(head, out) < 0.3 * mean_violation(head, reference)


def test_baseline_a_guides_objectives_and_surrogates(gauss, reference):
    head, area = head_objective(), area_criterion()
    a = get_method("baseline_a", steps=STEPS, objective_scale=10.0)
    out = a.generate(gauss, PROMPTS, LENGTHS, [head], SEEDS)
    assert mean_violation(head, out) < 0.3 * mean_violation(head, reference)
    a = get_method("baseline_a", steps=STEPS, objective_scale=30.0)
    out = a.generate(gauss, PROMPTS, LENGTHS, [area], SEEDS)
    assert mean_violation(area, out) < 0.6 * mean_violation(area, reference)


class NoGradientArea(CriterionConstraint):
    """The area rule as a criterion whose surrogate must never be touched by B/C/D."""

    name = "area-no-grad"

    def __init__(self):
        self.inner = area_criterion()

    @property
    def scope(self):
        return self.inner.scope

    def violation(self, joints, lengths=None):
        return self.inner.violation(joints, lengths)

    def success(self, joints, lengths=None):
        return self.inner.success(joints, lengths)

    def surrogate(self):
        raise AssertionError("zeroth-order baselines must not use a surrogate")


@pytest.mark.parametrize("name", ["baseline_b", "baseline_c", "baseline_d"])
def test_zeroth_order_baselines_reduce_a_criterion_with_mics_budget(gauss, reference, name):
    crit = NoGradientArea()
    out = get_method(name, steps=STEPS).generate(gauss, PROMPTS, LENGTHS, [crit], SEEDS)
    assert mean_violation(crit, out) < 0.7 * mean_violation(crit, reference)
    # M = 16 evaluations on every step but the last
    assert out.info["criterion_evaluations_per_motion"] == 16 * (STEPS - 1)


@pytest.mark.parametrize("name", ["mic", "mic_separate", "mic_no_regulation", "mic_no_allocation",
                                  "mic_no_coordination"])
def test_mic_rows_reduce_a_criterion(gauss, reference, name):
    crit = area_criterion()
    out = get_method(name, warm_start_iters=0, config={"steps": STEPS}).generate(
        gauss, PROMPTS, LENGTHS, [crit], SEEDS)
    assert mean_violation(crit, out) < 0.8 * mean_violation(crit, reference)
    assert out.info["variant"] == get_method(name).mic_config().variant


def test_mic_warm_start_starts_from_optimised_noise(gauss):
    head = head_objective()
    a = get_method("mic", warm_start_iters=0, config={"steps": STEPS, "objective_scale": 1.0})
    b = get_method("mic", warm_start_iters=10, config={"steps": STEPS, "objective_scale": 1.0})
    oa = a.generate(gauss, PROMPTS, LENGTHS, [head], SEEDS)
    ob = b.generate(gauss, PROMPTS, LENGTHS, [head], SEEDS)
    first, last = ob.info["warm_start_loss"]
    assert np.mean(last) < np.mean(first)
    assert not np.allclose(oa.features_norm, ob.features_norm)


def test_run_method_on_task_with_a_duck_typed_task(tiny):
    class Task:
        method_overrides = {"ik": {"iters": 3, "steps": 5}}

        def batch(self, n, seed):
            return {"prompts": ["a person walks"] * n, "lengths": [16] * n,
                    "constraints": [AreaConstraint(half_size=(0.5, 0.5))]}

    out = run_method_on_task("ik", Task(), 2, seed=3, prior=tiny)
    assert out.joints.shape == (2, 16, 22, 3)
    assert out.info["task_batch"]["seeds"] == [3, 4] and out.info["params"]["iters"] == 3
    assert out.info["metadata"]["label"] == "IK"


def test_methods_command_lists_every_row(capsys):
    from mic_sim.cli import main

    assert main(["methods"]) == 0
    text = capsys.readouterr().out
    for name in METHODS:
        assert name in text
    assert main(["methods", "-v", "dno"]) == 0
    assert "empty prompt" in capsys.readouterr().out


def test_mic_warm_start_warmup_reaches_the_optimiser(gauss, monkeypatch):
    """``warm_start_warmup`` is the warm start's lr warm-up; unset, DNO's min(50, iters // 2)."""
    import mic_sim.baselines.mic as mic_mod

    seen = []
    real = mic_mod.make_init_noise_fn

    def spy(*args, **kw):
        seen.append(kw["warmup"])
        return real(*args, **kw)

    monkeypatch.setattr(mic_mod, "make_init_noise_fn", spy)
    head = head_objective()
    for over in ({}, {"warm_start_warmup": 1}):
        get_method("mic", warm_start_iters=4, config={"steps": 5}, **over).generate(
            gauss, PROMPTS, LENGTHS, [head], SEEDS)
    assert seen == [2, 1]


def test_warm_start_only_samples_its_optimised_noise_with_no_control(gauss):
    head = head_objective()
    out = get_method("warm_start", iters=6, warmup=1, steps=STEPS).generate(gauss, PROMPTS, LENGTHS, [head],
                                                                            SEEDS)
    first, last = np.array(out.info["loss_first"]), np.array(out.info["loss_last"])
    assert last.mean() < first.mean()
    z = torch.from_numpy(out.info["noise"])
    again = gauss.sample(PROMPTS, LENGTHS, SEEDS, steps=STEPS, eta=0.0, init_noise=z)
    np.testing.assert_allclose(out.features_norm, again.numpy(), atol=1e-5)


def test_mic_from_the_shared_warm_start_is_mic_with_its_own_warm_start(gauss):
    """MIC given the warm start's x_T equals MIC optimising the same x_T itself (same budget, chain and
    prompt): sharing the warm start changes the cost, not the result."""
    head, area = head_objective(), area_criterion()
    cfg = {"steps": STEPS, "eta": 0.0}
    ws = get_method("warm_start", iters=4, warmup=1, steps=STEPS).generate(gauss, PROMPTS, LENGTHS,
                                                                           [head, area], SEEDS)
    given = get_method("mic", warm_start="given", config=cfg).generate(
        gauss, PROMPTS, LENGTHS, [head, area], SEEDS, init_noise=ws.info["noise"])
    own = get_method("mic", warm_start_iters=4, warm_start_warmup=1, config=cfg).generate(
        gauss, PROMPTS, LENGTHS, [head, area], SEEDS)
    np.testing.assert_allclose(given.features_norm, own.features_norm, atol=1e-5)
    assert given.info["warm_start"] == "given"
    assert any("given warm-start x_T" in d for d in get_method("mic", warm_start="given").deviations)
    from mic_sim.baselines import MethodError

    with pytest.raises(MethodError, match="init_noise"):
        get_method("mic", warm_start="given").generate(gauss, PROMPTS, LENGTHS, [head], SEEDS)
    with pytest.raises(MethodError, match="given"):
        get_method("mic").generate(gauss, PROMPTS, LENGTHS, [head], SEEDS, init_noise=ws.info["noise"])
    with pytest.raises(MethodError, match="cannot start"):
        get_method("dno", iters=1).generate(gauss, PROMPTS, LENGTHS, [head], SEEDS,
                                            init_noise=ws.info["noise"])


def test_mic_no_warm_start_is_mic_from_the_seeds_noise(gauss):
    area = area_criterion()
    cfg = {"steps": STEPS}
    a = get_method("mic_no_warm_start", config=cfg).generate(gauss, PROMPTS, LENGTHS, [area], SEEDS)
    b = get_method("mic", warm_start_iters=0, config=cfg).generate(gauss, PROMPTS, LENGTHS, [area], SEEDS)
    np.testing.assert_array_equal(a.features_norm, b.features_norm)
    assert get_method("mic_no_warm_start").label == "MIC, no warm start"


@pytest.mark.parametrize("name", ["baseline_a", "baseline_d"])
def test_table3_baselines_start_from_a_given_warm_start(gauss, name):
    from mic_sim.baselines import MethodError

    crit = area_criterion()
    z = torch.randn(N, max(LENGTHS), 263, generator=torch.Generator().manual_seed(5)).numpy()
    plain = get_method(name, steps=STEPS).generate(gauss, PROMPTS, LENGTHS, [crit], SEEDS)
    warm = get_method(name, steps=STEPS, warm_start="given").generate(gauss, PROMPTS, LENGTHS, [crit], SEEDS,
                                                                      init_noise=z)
    assert not np.allclose(plain.features_norm, warm.features_norm, atol=1e-3)
    assert warm.info["warm_start"] == "given"
    with pytest.raises(MethodError):
        get_method(name, steps=STEPS, warm_start="given").generate(gauss, PROMPTS, LENGTHS, [crit], SEEDS)
    with pytest.raises(MethodError):
        get_method(name, steps=STEPS).generate(gauss, PROMPTS, LENGTHS, [crit], SEEDS, init_noise=z)


def test_zeroth_order_baselines_query_the_simulation_on_micss_schedule(gauss):
    """A criterion tagged uses_simulation is evaluated only on the scheduled steps (as MIC queries it)."""
    crit = NoGradientArea()
    crit.uses_simulation = True
    out = get_method("baseline_b", steps=STEPS, simulation_window=(0.0, 0.6), simulation_stride=3).generate(
        gauss, PROMPTS, LENGTHS, [crit], SEEDS)
    from mic_sim.prior.sampler import DDIMScheduler

    ts = DDIMScheduler(gauss.diffusion, STEPS, 1.0).timesteps
    scheduled = sum(1 for i in range(STEPS - 1) if int(ts[i]) / 999 <= 0.6 and i % 3 == 0)
    assert 0 < scheduled < STEPS - 1
    assert out.info["simulation_evaluations_per_motion"] == 16 * scheduled
    every = get_method("baseline_b", steps=STEPS).generate(gauss, PROMPTS, LENGTHS, [crit], SEEDS)
    assert every.info["simulation_evaluations_per_motion"] == 16 * (STEPS - 1)
