"""Cosine schedule, respacing, q_sample, Tweedie identities (spec MDM-HUMANML3D-REFERENCE §2.6)."""

import math

import numpy as np
import pytest
import torch

from mic_sim.prior.diffusion import GaussianDiffusion, cosine_alpha_bar, cosine_betas, frame_mask
from mic_sim.prior.sampler import DDIMScheduler, space_timesteps


@pytest.fixture(scope="module")
def diff():
    return GaussianDiffusion(1000)


def test_schedule_reference_values(diff):
    b, ab = diff.betas, diff.alphas_cumprod
    assert b.dtype == np.float64 and b.shape == (1000,)
    assert b[0] == pytest.approx(4.1284e-5, rel=1e-4)
    assert b[499] == pytest.approx(3.1459e-3, rel=1e-4)
    assert b[998] == pytest.approx(0.74999, rel=1e-4)
    assert b[999] == 0.999 and (b[:999] < 0.999).all()  # only the last value is clipped
    for t, ref in [(0, 0.99995872), (99, 0.97209), (499, 0.49384), (899, 0.024092), (999, 2.4288e-9)]:
        assert ab[t] == pytest.approx(ref, rel=1e-4), t
    assert diff.posterior_variance[1] == pytest.approx(2.1789e-5, rel=1e-4)


def test_schedule_closed_form(diff):
    # Unclipped steps telescope: ᾱ_t = ᾱ((t+1)/T) / ᾱ(0).
    t = np.arange(999)
    closed = cosine_alpha_bar((t + 1) / 1000) / cosine_alpha_bar(0.0)
    np.testing.assert_allclose(diff.alphas_cumprod[:999], closed, rtol=1e-10)
    with pytest.raises(ValueError):
        cosine_betas(0)


def test_respacing():
    assert space_timesteps(1000, "ddim10") == list(range(0, 1000, 100))
    assert space_timesteps(1000, "ddim50") == list(range(0, 1000, 20))
    assert space_timesteps(1000, 100) == list(range(0, 1000, 10))
    assert space_timesteps(1000, 1000) == list(range(1000))
    with pytest.raises(ValueError):
        space_timesteps(1000, "ddim2000")
    with pytest.raises(ValueError):
        space_timesteps(1000, "foo")


def test_trailing_respacing_starts_at_the_last_timestep(diff):
    # Lin et al. 2024 Table 2: trailing = round(T - k T / N) - 1
    assert space_timesteps(1000, "ddim10", "trailing") == list(range(99, 1000, 100))
    assert space_timesteps(1000, 50, "trailing") == list(range(19, 1000, 20))
    assert space_timesteps(1000, 3, "trailing") == [332, 666, 999]
    assert space_timesteps(1000, 1000, "trailing") == list(range(1000))
    assert space_timesteps(1000, 1, "trailing") == [999]
    with pytest.raises(ValueError, match="spacing"):
        space_timesteps(1000, 10, "linear")
    s = DDIMScheduler(diff, 10, spacing="trailing")
    assert int(s.timesteps[0]) == 999 and int(s.timesteps[-1]) == 99
    # zero terminal SNR: the first step sees pure noise, as x_T is; the step stays finite
    assert s.alpha_bars[0] < 1e-6 and s.alpha_bars_prev[-1] == 1.0
    x = torch.randn(2, 5, 3)
    out = s.step(x, 0, torch.zeros_like(x))
    assert torch.isfinite(out.prev_sample).all()
    torch.testing.assert_close(out.eps, x / math.sqrt(1 - s.alpha_bars[0]))
    # leading (MDM's respacing) starts at t = 900, where sqrt(alpha_bar) is still 0.15
    lead = DDIMScheduler(diff, 10)
    assert int(lead.timesteps[0]) == 900 and math.sqrt(lead.alpha_bars[0]) == pytest.approx(0.1537, abs=1e-3)


def test_respaced_first_alpha_bar(diff):
    for n, ref in [("ddim10", 0.02362), (50, 8.77e-4), (100, 1.97e-4)]:
        s = DDIMScheduler(diff, n)
        assert s.alpha_bars[0] == pytest.approx(ref, rel=2e-3)
        assert s.alpha_bars_prev[-1] == 1.0 and int(s.timesteps[-1]) == 0
        assert (np.diff(s.timesteps.numpy()) < 0).all()


def test_ddim_sigma_formula(diff):
    s = DDIMScheduler(diff, 10, eta=0.7)
    i = 3
    ab, abp = s.alpha_bars[i], s.alpha_bars_prev[i]
    ref = 0.7 * math.sqrt((1 - abp) / (1 - ab)) * math.sqrt(1 - ab / abp)
    assert s.sigmas[i] == pytest.approx(ref)
    assert s.sigmas[-1] == 0.0
    assert (DDIMScheduler(diff, 10, eta=0.0).sigmas == 0).all()
    # eta = 1 on the full 1000-step chain is DDPM's posterior variance (FIXED_SMALL).
    full = DDIMScheduler(diff, 1000, eta=1.0)
    np.testing.assert_allclose(full.sigmas[::-1][1:] ** 2, diff.posterior_variance[1:], rtol=1e-8)


def test_q_sample_moments(diff):
    g = torch.Generator().manual_seed(0)
    x0 = torch.full((20000, 1, 1), 2.0)
    t = torch.full((20000,), 499)
    xt = diff.q_sample(x0, t, torch.randn(x0.shape, generator=g))
    ab = diff.alphas_cumprod[499]
    assert xt.mean().item() == pytest.approx(2 * math.sqrt(ab), abs=0.02)
    assert xt.std().item() == pytest.approx(math.sqrt(1 - ab), abs=0.02)


def test_eps_x0_roundtrip_and_score(diff):
    g = torch.Generator().manual_seed(1)
    x0 = torch.randn(4, 5, 3, generator=g)
    eps = torch.randn(4, 5, 3, generator=g)
    t = torch.tensor([0, 10, 500, 990])
    xt = diff.q_sample(x0, t, eps)
    torch.testing.assert_close(diff.eps_from_x0(xt, t, x0), eps, atol=1e-3, rtol=1e-4)
    torch.testing.assert_close(diff.x0_from_eps(xt, t, eps), x0, atol=1e-3, rtol=1e-4)


def test_tweedie_regression_on_gaussian_toy(diff):
    """For x0 ~ N(mu, s²), E[x0|x_t] = mu + s²√ᾱ (x_t − √ᾱ mu)/(ᾱ s² + 1 − ᾱ); the least-squares fit
    of x0 on q_sample(x0) must recover it, and the score from that x̂0 is the Gaussian score."""
    mu, s, t = 0.7, 0.4, 300
    ab = diff.alphas_cumprod[t]
    g = torch.Generator().manual_seed(2)
    x0 = mu + s * torch.randn(200000, 1, 1, generator=g, dtype=torch.float64)
    xt = diff.q_sample(x0, torch.full((200000,), t), torch.randn(x0.shape, generator=g, dtype=torch.float64))
    a_fit, b_fit = np.polyfit(xt.flatten().numpy(), x0.flatten().numpy(), 1)
    var = ab * s**2 + 1 - ab
    a_ref = s**2 * math.sqrt(ab) / var
    assert a_fit == pytest.approx(a_ref, rel=0.02)
    assert b_fit == pytest.approx(mu - a_ref * math.sqrt(ab) * mu, abs=0.01)
    x = torch.linspace(-2, 2, 7, dtype=torch.float64).reshape(7, 1, 1)
    tt = torch.full((7,), t)
    x0_hat = mu + a_ref * (x - math.sqrt(ab) * mu)
    score = diff.score_from_x0(x, tt, x0_hat)
    torch.testing.assert_close(score, -(x - math.sqrt(ab) * mu) / var)


def test_masked_loss_ignores_padding(diff):
    g = torch.Generator().manual_seed(3)
    x0 = torch.randn(2, 6, 4, generator=g)
    noise = torch.randn(2, 6, 4, generator=g)
    t = torch.tensor([5, 700])
    lengths = torch.tensor([6, 3])

    def model(x, tt):
        out = torch.zeros_like(x)
        out[1, 3:] = 100.0  # garbage on the padding of sample 1 must not count
        return out

    loss = diff.training_loss(model, x0, lengths, t, noise)
    ref = torch.stack([(x0[0] ** 2).mean(), (x0[1, :3] ** 2).mean()])
    torch.testing.assert_close(loss, ref)
    with pytest.raises(ValueError):
        frame_mask(torch.tensor([0]), 6)


def test_v_weighting_is_x0_mse_over_one_minus_alpha_bar(diff):
    """For the skip parameterisation x̂0 = √ᾱ x_t + √(1−ᾱ) F, the v-weighted x0 loss equals the MSE of F
    against the v-target √(1−ᾱ) x0 − √ᾱ ε (Salimans & Ho 2022)."""
    g = torch.Generator().manual_seed(4)
    x0, noise = torch.randn(3, 5, 7, generator=g), torch.randn(3, 5, 7, generator=g)
    F = torch.randn(3, 5, 7, generator=g)
    t = torch.tensor([1, 300, 950])
    ab = torch.as_tensor(diff.alphas_cumprod[t.numpy()], dtype=torch.float32)[:, None, None]

    def model(xt, tt):
        return ab.sqrt() * xt + (1 - ab).sqrt() * F

    v_target = (1 - ab).sqrt() * x0 - ab.sqrt() * noise
    ref = ((F - v_target) ** 2).mean((1, 2))
    torch.testing.assert_close(diff.training_loss(model, x0, None, t, noise, "v"), ref, rtol=1e-3, atol=1e-5)
    plain = diff.training_loss(model, x0, None, t, noise, "x0")
    torch.testing.assert_close(plain, ref * (1 - ab.flatten()), rtol=1e-3, atol=1e-6)
    with pytest.raises(ValueError):
        diff.training_loss(model, x0, None, t, noise, "eps")
