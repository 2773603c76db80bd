"""Unit checks of the baselines' building blocks (formulas from BENCHMARK-REFERENCE §4-§5 and Sec. 4.2)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from test_baselines_common import one_thread  # noqa: F401  (autouse fixture)

from mic_sim.baselines import METHODS, get_method, noise_regularize_1d, resolve_task_batch
from mic_sim.baselines.base import MethodError, candidate_violations, differentiable_terms, normalize_batch
from mic_sim.baselines.editing import editable_mask, inpainting_mask
from mic_sim.baselines.guidance import centered_ranks, zeroth_order_gradient
from mic_sim.baselines.ik import temporal_smoothness
from mic_sim.baselines.noise_opt import dno_lr_factor
from mic_sim.constraints import FootSkatingCriterion, KeyframeHeight, SimulationCheckCriterion


def test_decorrelation_penalty_matches_the_stylegan_recursion():
    g = torch.Generator().manual_seed(0)
    z = torch.randn(3, 8, 5, generator=g)
    ref = torch.zeros(3)
    x = z.clone()
    for size in (8, 4):  # sizes > stop_at = 2
        ref += ((x * torch.roll(x, 1, 1)).mean(dim=(1, 2))) ** 2
        x = x.reshape(3, size // 2, 2, 5).mean(2)
    assert torch.allclose(noise_regularize_1d(z, 1), ref)
    # a perfectly correlated (constant-in-time) noise is penalised far more than white noise
    const = torch.ones(1, 16, 4)
    assert noise_regularize_1d(const, 1).item() == pytest.approx(3.0)  # sizes 16, 8, 4 each add 1
    assert noise_regularize_1d(torch.randn(1, 16, 4, generator=g), 1).item() < 0.1


def test_decorrelation_pads_to_a_power_of_two_reproducibly():
    z = torch.randn(2, 196, 3)
    a = noise_regularize_1d(z, 1, generator=torch.Generator().manual_seed(5))
    b = noise_regularize_1d(z, 1, generator=torch.Generator().manual_seed(5))
    assert a.shape == (2,) and torch.equal(a, b)


def test_dno_lr_schedule_warmup_times_cosine():
    assert dno_lr_factor(0, 300, 50) == 0.0
    assert dno_lr_factor(25, 300, 50) == pytest.approx(0.5 * (math.cos(25 / 300 * math.pi) + 1) / 2)
    assert dno_lr_factor(150, 300, 50) == pytest.approx(0.5)
    assert dno_lr_factor(300, 300, 50) == 0.0


def test_temporal_smoothness_is_the_reference_mean_of_squared_differences():
    f = torch.zeros(1, 4, 263)
    f[0, 2, :193] = 1.0
    f[0, 2, 193:] = 100.0  # channels >= 193 are not regularised
    assert temporal_smoothness(f).item() == pytest.approx(2 / 3)
    # with lengths only the differences inside the motion count
    assert temporal_smoothness(f, torch.tensor([2])).item() == pytest.approx(0.0)


def test_zeroth_order_estimators_find_a_linear_descent_direction():
    g = torch.Generator().manual_seed(1)
    d = 200
    w = torch.randn(d, generator=g)
    for est in ("spsa", "reinforce", "es"):
        h = 32
        z = torch.randn(1, h, d, generator=g)
        if est == "spsa":
            z = torch.sign(z)
        eps = z if est == "reinforce" else torch.cat([z, -z], 1)
        costs = eps[0] @ w
        ghat = zeroth_order_gradient(est, eps, costs[None])
        cos = torch.nn.functional.cosine_similarity(ghat[0], w, dim=0)
        assert cos > 0.25, (est, cos)
        # a flat cost gives no direction
        assert torch.all(zeroth_order_gradient(est, eps, torch.zeros(1, eps.shape[1])) == 0)


def test_centered_ranks_range_and_order():
    r = centered_ranks(torch.tensor([[3.0, 1.0, 2.0]]))
    assert torch.allclose(r, torch.tensor([[0.5, -0.5, 0.0]]))


def test_edit_mask_covers_root_and_scoped_ric_only():
    c = KeyframeHeight(np.array([1.0, 1.0, 1.0]), length=10)  # head (15) at frames 0, 5, 9
    edit = editable_mask([c], 10)
    rows = np.nonzero(edit.any(1))[0].tolist()
    assert rows == [0, 5, 9]
    assert np.nonzero(edit[0])[0].tolist() == list(range(4 + 14 * 3, 4 + 15 * 3))  # head ric
    m = inpainting_mask(edit)
    assert m[:, :3].all() and not m[:, 3].any() and not m[:, 67:].any()


def test_edit_mask_is_per_motion_for_stacked_per_sample_constraints():
    from mic_sim.baselines.stacking import stack_constraints

    cons = stack_constraints([[KeyframeHeight(np.array([[1.0, 1.0, 1.0]]), length=L)] for L in (10, 6)])
    edit = editable_mask(cons, 10, 2)
    assert np.nonzero(edit[0].any(1))[0].tolist() == [0, 5, 9]
    assert np.nonzero(edit[1].any(1))[0].tolist() == [0, 3, 5]


def test_registry_lists_every_row_and_rejects_unknown_parameters():
    rows = {"mdm", "mdm_edit", "priormdm", "ik", "ik_reg", "dno", "progmogen", "realign", "baseline_a",
            "baseline_b", "baseline_c", "baseline_d", "mic", "mic_separate", "mic_no_regulation",
            "mic_no_allocation", "mic_no_coordination", "warm_start", "mic_no_warm_start"}
    assert set(METHODS) == rows
    for name in rows:
        meta = get_method(name).metadata()
        assert meta["name"] == name and meta["label"] and isinstance(meta["deviations"], list)
        assert all(isinstance(d, str) and d for d in meta["deviations"])
    assert get_method("dno", iters=50).params.iters == 50
    assert any("50 optimisation iterations" in d for d in get_method("dno", iters=50).deviations)
    with pytest.raises(ValueError, match="unknown hyper-parameters"):
        get_method("dno", nonsense=1)
    with pytest.raises(ValueError, match="unknown method"):
        get_method("nope")
    assert get_method("mic_no_allocation").mic_config().variant == "no_allocation"


def test_gradient_methods_use_surrogates_and_report_missing_ones():
    skate = FootSkatingCriterion()
    sim = SimulationCheckCriterion()
    with pytest.warns(UserWarning, match="ignored"):
        terms, ignored = differentiable_terms([skate, sim])
    assert len(terms) == 1 and terms[0] is not skate and ignored == [sim.name]

    class Bad:
        kind, name = "weird", "bad"

    with pytest.raises(MethodError, match="kind"):
        differentiable_terms([Bad()])


def test_candidate_violations_keep_per_motion_targets_aligned():
    c = KeyframeHeight(np.array([[1.0, 1.0, 1.0], [2.0, 2.0, 2.0]]), joint=15)
    joints = np.zeros((2 * 3, 5, 22, 3), np.float32)
    joints[:3, :, 15, 1] = 1.0  # motion 0's candidates hit motion 0's target
    joints[3:, :, 15, 1] = 2.0
    v = candidate_violations(c, joints, np.array([5, 5]), 3)
    assert v.shape == (2, 3) and np.allclose(v, 0.0)


def test_batch_normalisation_and_task_resolution():
    assert normalize_batch("a", 10, 3) == (["a"], [10], [3])
    assert normalize_batch(["a", "b"], 10, 3) == (["a", "b"], [10, 10], [3, 4])
    with pytest.raises(ValueError):
        normalize_batch(["a", "b"], [10, 10, 10], 0)

    class Task:
        method_overrides = {"ik": {"lr": 0.1}}

        def batch(self, n, seed):
            return {"prompts": ["x"] * n, "lengths": [8] * n, "constraints": []}

    b = resolve_task_batch(Task(), 3, 7)
    assert b.seeds == [7, 8, 9] and b.lengths == [8, 8, 8]
    with pytest.raises(TypeError):
        resolve_task_batch(object(), 1, 0)


def test_stacked_constraints_evaluate_each_sample_on_its_rows():
    from mic_sim.baselines.stacking import stack_constraints
    from mic_sim.constraints import SuccessCriterion

    def per_sample(h):
        obj = KeyframeHeight(np.array([[h, h, h]]), length=5)
        return [obj, SuccessCriterion(obj)]

    stacked = stack_constraints([per_sample(1.0), per_sample(2.0)])
    joints = np.zeros((2, 5, 22, 3), np.float32)
    joints[0, :, 15, 1], joints[1, :, 15, 1] = 1.0, 2.0
    lens = np.array([5, 5])
    assert np.allclose(stacked[0].violation(joints, lens), 0.0) and stacked[1].success(joints, lens).all()
    loss = stacked[0].loss(torch.from_numpy(joints), lens)
    assert loss.shape == (2,) and torch.allclose(loss, torch.zeros(2))
    # candidates: 3 motion-major rows per sample keep their sample's target
    cand = np.repeat(joints, 3, axis=0)
    assert np.allclose(candidate_violations(stacked[1], cand, lens, 3), 0.0)
    swapped = joints[::-1].copy()
    assert np.all(stacked[0].violation(swapped, lens) > 0.9)
    assert stacked[1].surrogate() is not None and stacked[0].scope.frames == (0, 2, 4)


def test_task_with_per_sample_constraints_resolves_to_a_stacked_batch():
    class Sample:
        def __init__(self, i):
            self.prompt, self.length, self.seed = f"p{i}", 8 + i, 100 + i
            self.constraints = [KeyframeHeight(np.array([[1.0, 1.0, 1.0]]), length=self.length)]

    class Task:
        def samples(self, n, seed, **kw):
            return [Sample(i) for i in range(n)]

    b = resolve_task_batch(Task(), 3, 0)
    assert b.prompts == ["p0", "p1", "p2"] and b.lengths == [8, 9, 10] and b.seeds == [100, 101, 102]
    assert len(b.constraints) == 1 and b.constraints[0].kind == "objective" and len(b.samples) == 3


def test_noise_optimisation_is_independent_per_motion():
    from test_baselines_common import LENGTHS, PROMPTS, SEEDS, head_objective, tiny_prior

    from mic_sim.baselines.noise_opt import optimize_noise, terms_loss_fn

    prior, fn = tiny_prior(), terms_loss_fn([head_objective()])
    kw = dict(iters=4, warmup=2, ode_steps=3)
    a = optimize_noise(prior, PROMPTS, LENGTHS, SEEDS, fn, batch_size=4, **kw)
    b = optimize_noise(prior, PROMPTS, LENGTHS, SEEDS, fn, batch_size=1, **kw)
    assert torch.allclose(a.noise, b.noise, atol=1e-4)
    assert np.allclose(a.loss_history, b.loss_history, atol=1e-4)
    # one iteration at warm-up factor 0 leaves x_T unchanged; four iterations move it
    z0 = optimize_noise(prior, PROMPTS, LENGTHS, SEEDS, fn, iters=1, warmup=2, ode_steps=3).noise
    assert not torch.allclose(a.noise, z0, atol=1e-3)


def test_reference_per_task_settings_and_lr_epochs():
    from test_baselines_common import LENGTHS, PROMPTS, SEEDS, head_objective, tiny_prior

    from mic_sim.baselines.reference import reference_overrides

    assert reference_overrides("HSI-2", "progmogen") == {"lr": 5e-3, "iters": 100}
    assert reference_overrides("hsi3", "ik_reg")["lr_decay_at"] == 100
    assert reference_overrides("hsi2", "ik") == {} and reference_overrides("nope", "dno") == {}
    epochs = ((2, 0.05), (1, 0.0))  # the last epoch has lr 0: the optimisation stops moving x_T
    out = get_method("progmogen", steps=3, lr_epochs=epochs).generate(
        tiny_prior(), PROMPTS, LENGTHS, [head_objective()], SEEDS)
    assert out.info["iterations"] == 3 and out.info["loss_last"] != out.info["loss_first"]
