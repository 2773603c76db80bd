"""Unit tests of MIC's parts: allocator (Eqs. 12-13), regulator (Eq. 11), Eq. 9 weights and proposal."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from mic_sim.control import (
    DiagonalGaussianProposal,
    FeedbackRegulator,
    MICConfig,
    allocate,
    average,
    effective_sample_size,
    importance_weights,
    path_integral_control,
    weighted_sum,
)

# -- allocator --------------------------------------------------------------------------------


def _lstsq_allocation(controls, masks, weights, lam):
    """Direct solve of Eq. 12 on the stacked system [W_k M_k; sqrt(lam) I] u = [W_k M_k u_k; 0]."""
    k, f, d = masks.shape
    e = f * d
    rows, rhs = [], []
    for j in range(k):
        mk = np.diag(masks[j].reshape(e).astype(float))
        rows.append(weights[j] * mk)
        rhs.append(weights[j] * mk @ controls[j].reshape(e))
    if lam > 0:
        rows.append(math.sqrt(lam) * np.eye(e))
        rhs.append(np.zeros(e))
    sol = np.linalg.lstsq(np.concatenate(rows), np.concatenate(rhs), rcond=None)[0]
    return sol.reshape(f, d)


@pytest.mark.parametrize("lam", [0.0, 0.3, 2.0])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_allocator_equals_least_squares(lam, seed):
    rng = np.random.default_rng(seed)
    n, k, f, d = 3, 3, 4, 5
    controls = rng.normal(size=(n, k, f, d))
    masks = rng.random((k, f, d)) < 0.5
    weights = rng.uniform(0, 3, size=(n, k))
    weights[0, 1] = 0.0  # a zero weight drops that constraint
    got = allocate(torch.tensor(controls), torch.tensor(masks), torch.tensor(weights), lam).numpy()
    for i in range(n):
        want = _lstsq_allocation(controls[i], masks, weights[i], lam)
        np.testing.assert_allclose(got[i], want, atol=1e-9)


def test_allocator_single_constraint_shrinks_and_masks():
    u = torch.randn(1, 1, 3, 2, dtype=torch.float64)
    mask = torch.tensor([[[True, False], [True, True], [False, False]]])
    out = allocate(u, mask, torch.tensor([[2.0]], dtype=torch.float64), lam=1.0)
    np.testing.assert_allclose(out[0], (4 / 5) * u[0, 0] * mask[0], atol=1e-12)


def test_allocator_rejects_bad_shapes():
    with pytest.raises(ValueError):
        allocate(torch.zeros(2, 3, 4, 5), torch.ones(2, 4, 5, dtype=torch.bool), torch.ones(2, 3), 1.0)
    with pytest.raises(ValueError):
        allocate(torch.zeros(2, 3, 4, 5), torch.ones(3, 4, 5, dtype=torch.bool), torch.ones(2, 2), 1.0)
    with pytest.raises(ValueError):
        allocate(torch.zeros(2, 3, 4, 5), torch.ones(3, 4, 5, dtype=torch.bool), torch.ones(2, 3), -1.0)


def test_weighted_sum_and_average():
    c = torch.randn(2, 3, 4, 1)
    w = torch.rand(2, 3)
    np.testing.assert_allclose(weighted_sum(c, w), (w[:, :, None, None] * c).sum(1), rtol=1e-6)
    np.testing.assert_allclose(average(c), c.mean(1), rtol=1e-6)


# -- regulator --------------------------------------------------------------------------------


def test_regulator_integrates_while_violated_and_freezes_when_satisfied():
    reg = FeedbackRegulator(1, 2, w_init=1.0, w_max=10.0, gamma=0.5, ema_rate=0.9)
    history = []
    for v in [1.0, 1.0, 1.0]:
        reg.update(np.array([[v, 0.0]]))
        history.append(reg.weights.copy())
    # first violation normalises to c = 1 exactly; constant violations keep c = 1
    np.testing.assert_allclose([h[0, 0] for h in history], [1.5, 2.0, 2.5])
    np.testing.assert_allclose([h[0, 1] for h in history], [1.0, 1.0, 1.0])  # never violated
    reg.update(np.array([[0.0, 0.0]]))  # satisfied: no change
    np.testing.assert_allclose(reg.weights, [[2.5, 1.0]])
    reg.update(np.array([[0.0, 0.0]]))
    np.testing.assert_allclose(reg.weights, [[2.5, 1.0]])


def test_regulator_respects_bounds_and_is_scale_free():
    a = FeedbackRegulator(2, 1, w_init=0.5, w_max=2.0, gamma=1.0, ema_rate=0.5)
    b = FeedbackRegulator(2, 1, w_init=0.5, w_max=2.0, gamma=1.0, ema_rate=0.5)
    rng = np.random.default_rng(0)
    for _ in range(20):
        v = rng.uniform(0, 1, size=(2, 1))
        a.update(v)
        b.update(1000.0 * v)  # EMA normalisation: units do not matter
        assert (a.weights >= 0).all() and (a.weights <= 2.0).all()
    np.testing.assert_allclose(a.weights, b.weights)
    assert np.all(a.weights == 2.0)  # saturates at W_max


def test_regulator_normalised_violation_is_bounded_and_nan_counts_as_violated():
    reg = FeedbackRegulator(1, 1, gamma=0.1, ema_rate=0.9, w_max=100.0)
    reg.update(np.array([[1e-3]]))
    c = reg.update(np.array([[1e3]]))  # a jump: c <= 1 / (1 - beta)
    assert 0 < c[0, 0] <= 10.0 + 1e-9
    w = reg.weights.copy()
    c = reg.update(np.array([[np.nan]]))
    assert c[0, 0] == pytest.approx(10.0) and reg.weights[0, 0] > w[0, 0]


def test_regulator_disabled_keeps_weights_and_tolerance():
    reg = FeedbackRegulator(1, 1, w_init=1.0, enabled=False)
    reg.update(np.array([[5.0]]))
    assert reg.weights[0, 0] == 1.0
    reg = FeedbackRegulator(1, 1, w_init=1.0, gamma=1.0, satisfied_tol=0.1)
    reg.update(np.array([[0.05]]))
    assert reg.weights[0, 0] == 1.0


# -- Eq. 9 weights, importance ratio, proposal ---------------------------------------------------


def _proposal(mu, var, d):
    q = DiagonalGaussianProposal((1, d), dtype=torch.float64, kl_max=1e9)
    q.mu = torch.full((1, d), float(mu), dtype=torch.float64)
    q.var = torch.full((1, d), float(var), dtype=torch.float64)
    return q


@pytest.mark.parametrize("mu,var", [(0.8, 1.0), (-0.5, 0.6), (0.3, 1.5)])
def test_importance_ratio_recovers_p0_expectations(mu, var):
    """Shifted proposal + flat cost: the p0/q-weighted E[eps] is ~0 and E[eps^2] ~1 (not q's moments)."""
    d, m = 2, 200_000
    q = _proposal(mu, var, d)
    g = torch.Generator().manual_seed(0)
    eps = q.sample(torch.randn(1, m, d, generator=g, dtype=torch.float64))
    w = importance_weights(torch.zeros(1, m, dtype=torch.float64), q.log_ratio(eps), temperature=1.0)
    mean = path_integral_control(eps, w)[0]
    second = path_integral_control(eps**2, w)[0]
    assert torch.all(mean.abs() < 0.03), mean
    assert torch.all((second - 1).abs() < 0.05), second
    assert torch.all((eps.mean(1)[0] - mu).abs() < 0.02)  # the unweighted mean is q's, so the ratio matters


def test_path_integral_recovers_gaussian_tilt_under_a_shifted_proposal():
    """Linear cost c.eps: the exact tilted law of N(0, I) is N(-c, I); Eq. 9 must give u = -c."""
    d, m = 3, 200_000
    c = torch.tensor([0.5, -0.2, 0.0], dtype=torch.float64)
    q = _proposal(0.4, 1.3, d)
    g = torch.Generator().manual_seed(1)
    eps = q.sample(torch.randn(1, m, d, generator=g, dtype=torch.float64))
    w = importance_weights((eps * c).sum(-1), q.log_ratio(eps), temperature=1.0)
    np.testing.assert_allclose(path_integral_control(eps, w)[0], -c, atol=0.03)


def test_importance_weights_temperature_dead_rows_and_ess():
    costs = torch.tensor([[3.0, 1.0, 2.0, 1.0], [math.inf, math.inf, math.inf, math.inf]])
    lr = torch.tensor([[0.0, -1.0, 0.0, 0.5], [0.0, 0.0, 0.0, 0.0]])
    hard = importance_weights(costs, lr, temperature=0.0)
    np.testing.assert_allclose(hard[0], [0, 0, 0, 1])  # argmax of -cost, tie broken by p0/q
    np.testing.assert_allclose(hard[1], [0.25] * 4)  # no information: p0/q alone
    soft = importance_weights(costs, lr, temperature=0.5)
    want = torch.softmax(-costs[0] / 0.5 + lr[0], 0)
    np.testing.assert_allclose(soft[0], want, rtol=1e-6)
    np.testing.assert_allclose(effective_sample_size(torch.full((1, 8), 1 / 8)), [8.0], rtol=1e-6)


def test_cem_update_moves_toward_low_cost_and_respects_trust_region_and_scope():
    d, m = 4, 64
    active = torch.tensor([True, True, False, True])
    q = DiagonalGaussianProposal((1, d), active=active, dtype=torch.float64, kl_max=0.3, smoothing=1.0)
    g = torch.Generator().manual_seed(2)
    for _ in range(5):
        eps = q.sample(torch.randn(1, m, d, generator=g, dtype=torch.float64))
        w = importance_weights(-(eps[..., 0]) * 3.0, q.log_ratio(eps), temperature=1.0)  # prefers eps_0 > 0
        q.update(eps, w, num_elites=13)
        assert float(q.kl()[0]) <= 0.3 + 1e-6
    assert q.mu[0, 0] > 0.2
    assert q.mu[0, 2] == 0 and q.var[0, 2] == 1  # outside the scope q stays p0
    # log-ratio is exactly 0 on inactive channels
    z = torch.zeros(1, 1, d, dtype=torch.float64)
    z[..., 2] = 5.0
    base = q.log_ratio(torch.zeros(1, 1, d, dtype=torch.float64))
    np.testing.assert_allclose(q.log_ratio(z), base)
    q.next_step()
    kl = float(q.kl()[0])
    q.carry = 0.0
    q.next_step()
    assert kl > 0 and q.is_standard


def test_config_validation_and_roundtrip():
    cfg = MICConfig()
    assert cfg.num_candidates == 16 and cfg.elite_ratio == 0.2 and cfg.num_elites == 4
    assert MICConfig.from_dict(cfg.to_dict()) == cfg
    for bad in [dict(num_candidates=0), dict(injection="x"), dict(variant="y"), dict(w_init=5, w_max=1),
                dict(lam=-1), dict(window=(0.5, 0.2)), dict(grad_wrt="z"), dict(lookahead="q")]:
        with pytest.raises(ValueError):
            MICConfig(**bad)
    with pytest.raises(ValueError):
        MICConfig.from_dict({"nope": 1})


def test_objective_clip_bounds_the_rms_and_keeps_direction():
    import torch

    from mic_sim.control.controller import clip_rms

    g = torch.Generator().manual_seed(0)
    u = torch.randn(3, 2, 6, 4, generator=g)
    u[:, 0] *= torch.tensor([0.1, 5.0, 50.0]).view(3, 1, 1)
    u[:, 1] *= 0.2
    out = clip_rms(u, 1.0)
    rms0 = out[:, 0].flatten(1).norm(dim=1) / 24**0.5
    assert torch.allclose(out[0], u[0]) and torch.allclose(out[:, 1], u[:, 1])  # within bounds: unchanged
    assert torch.allclose(rms0[1:], torch.ones(2), atol=1e-6)  # clipped exactly to the bound
    cos = torch.nn.functional.cosine_similarity(out[1:, 0].flatten(1), u[1:, 0].flatten(1))
    assert torch.allclose(cos, torch.ones(2), atol=1e-6)  # same direction
