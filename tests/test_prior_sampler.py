"""DDIM sampler and the control seam (StepState / Control / DDIMScheduler.step)."""

import math

import numpy as np
import pytest
import torch

from mic_sim.prior.diffusion import GaussianDiffusion
from mic_sim.prior.sampler import Control, DDIMScheduler, StepState, draw_noise, sample_loop

DIFF = GaussianDiffusion(1000)
SHAPE = (3, 8, 5)


def gens(n=3, base=0):
    return [torch.Generator().manual_seed(base + k) for k in range(n)]


def toy_x0(x, t):
    """A smooth non-trivial 'denoiser' (depends on x and t)."""
    return torch.tanh(0.5 * x) * (1.0 + t[:, None, None].float() / 1000)


def test_eta0_deterministic_given_init_noise():
    s = DDIMScheduler(DIFF, 20, eta=0.0)
    a = sample_loop(toy_x0, SHAPE, s, generator=gens())
    b = sample_loop(toy_x0, SHAPE, s, generator=gens())
    c = sample_loop(toy_x0, SHAPE, s, generator=gens(base=10))
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert not torch.allclose(a, c)


def test_per_sample_generators_are_independent_of_batch():
    s = DDIMScheduler(DIFF, 10, eta=1.0)
    full = sample_loop(toy_x0, SHAPE, s, generator=gens())
    one = sample_loop(toy_x0, (1, *SHAPE[1:]), s, generator=[torch.Generator().manual_seed(1)])
    torch.testing.assert_close(full[1:2], one)


@pytest.mark.parametrize("eta", [0.0, 1.0])
def test_point_mass_is_recovered(eta):
    c = torch.randn(1, *SHAPE[1:], generator=torch.Generator().manual_seed(5))
    s = DDIMScheduler(DIFF, 50, eta=eta)
    out = sample_loop(lambda x, t: c.expand_as(x), SHAPE, s, generator=gens())
    torch.testing.assert_close(out, c.expand_as(out), atol=1e-5, rtol=0)


def test_gaussian_toy_with_exact_tweedie_denoiser():
    """x0 ~ N(mu, s²): with the exact E[x0|x_t], DDIM (eta=0 and eta=1) samples have mean mu, std s."""
    mu, sd = 1.5, 0.3
    ab_all = torch.as_tensor(DIFF.alphas_cumprod)

    def tweedie(x, t):
        ab = ab_all[t].reshape(-1, 1, 1).to(x.dtype)
        return mu + sd**2 * ab.sqrt() * (x - ab.sqrt() * mu) / (ab * sd**2 + 1 - ab)

    for eta, steps in [(0.0, 50), (1.0, 100)]:
        out = sample_loop(
            tweedie,
            (4000, 1, 1),
            DDIMScheduler(DIFF, steps, eta),
            generator=torch.Generator().manual_seed(0),
            dtype=torch.float64,
        )
        assert out.mean().item() == pytest.approx(mu, abs=0.02), eta
        assert out.std().item() == pytest.approx(sd, rel=0.06), eta


def test_step_formula_and_controls():
    s = DDIMScheduler(DIFF, 10, eta=0.5)
    g = torch.Generator().manual_seed(0)
    x, x0 = torch.randn(SHAPE, generator=g), torch.randn(SHAPE, generator=g)
    i = 2
    ab, abp, sig = s.alpha_bars[i], s.alpha_bars_prev[i], s.sigmas[i]
    eps = (x - math.sqrt(ab) * x0) / math.sqrt(1 - ab)
    mean = math.sqrt(abp) * x0 + math.sqrt(1 - abp - sig**2) * eps
    z, shift = torch.randn(SHAPE, generator=g), torch.randn(SHAPE, generator=g)
    out = s.step(x, i, x0, noise=z, mean_shift=shift)
    torch.testing.assert_close(out.mean, mean)
    torch.testing.assert_close(out.eps, eps)
    torch.testing.assert_close(out.prev_sample, mean + shift + sig * z)
    last = s.step(x, s.num_steps - 1, x0, noise=z)  # no noise at the last step; ᾱ_prev = 1 -> x0
    torch.testing.assert_close(last.prev_sample, x0)
    with pytest.raises(ValueError):
        s.step(x, i, x0, noise=z[:1])
    with pytest.raises(IndexError):
        s.step(x, 10, x0)


def test_controller_called_every_step_with_consistent_state():
    s = DDIMScheduler(DIFF, 12, eta=0.8)
    lengths = torch.tensor([8, 5, 6])
    states: list[StepState] = []
    noises = []

    def controller(state: StepState):
        states.append(state)
        # candidate evaluation: 4 copies per motion, motion-major
        cand = state.repeat(state.x_t, 4)
        x0c = state.unflatten(state.denoise(cand), 4)
        for m in range(4):
            torch.testing.assert_close(x0c[:, m], state.x0_hat)
        assert state.repeated_lengths(4).tolist() == np.repeat(lengths.numpy(), 4).tolist()
        z = state.randn(1)
        noises.append(z)
        return Control(noise=z, mean_shift=0.01 * torch.ones_like(state.mean))

    out = sample_loop(toy_x0, SHAPE, s, controller=controller, generator=gens(), lengths=lengths)
    assert [st.i for st in states] == list(range(12))
    assert [st.t for st in states] == s.timesteps.tolist()
    assert [st.t_prev for st in states] == s.timesteps.tolist()[1:] + [-1]
    # replay the chain by hand with the same noises and shifts
    x = states[0].x_t
    for k, st in enumerate(states):
        torch.testing.assert_close(st.x_t, x)
        assert st.alpha_bar == pytest.approx(s.alpha_bars[k]) and st.sigma == pytest.approx(s.sigmas[k])
        x0 = toy_x0(x, torch.full((3,), st.t))
        torch.testing.assert_close(st.x0_hat, x0)
        eps = (x - math.sqrt(st.alpha_bar) * x0) / math.sqrt(1 - st.alpha_bar)
        mean = math.sqrt(st.alpha_bar_prev) * x0 + math.sqrt(1 - st.alpha_bar_prev - st.sigma**2) * eps
        torch.testing.assert_close(st.mean, mean)
        if st.t_prev >= 0:
            torch.testing.assert_close(st.tweedie_next(x), toy_x0(x, torch.full((3,), st.t_prev)))
        else:
            torch.testing.assert_close(st.tweedie_next(x), x)
        x = mean + 0.01 + (st.sigma * noises[k] if k < 11 else 0)
    torch.testing.assert_close(out, x)
    # the noise supplied by the controller is actually used: a different one changes the result
    other = sample_loop(
        toy_x0,
        SHAPE,
        s,
        controller=lambda st: Control(noise=torch.zeros_like(st.mean)),
        generator=gens(),
        lengths=lengths,
    )
    plain = sample_loop(toy_x0, SHAPE, s, generator=gens(), lengths=lengths)
    assert not torch.allclose(other, plain)
    zero_eta = sample_loop(toy_x0, SHAPE, DDIMScheduler(DIFF, 12, 0.0), generator=gens())
    zero_noise = sample_loop(
        toy_x0, SHAPE, s, controller=lambda st: Control(noise=torch.zeros_like(st.mean)), generator=gens()
    )
    assert not torch.allclose(zero_eta, zero_noise)  # eta changes the mean coefficients too


def test_controller_none_equals_uncontrolled_and_bad_return_raises():
    s = DDIMScheduler(DIFF, 8, eta=1.0)
    a = sample_loop(toy_x0, SHAPE, s, controller=lambda st: None, generator=gens())
    b = sample_loop(toy_x0, SHAPE, s, generator=gens())
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    with pytest.raises(TypeError):
        sample_loop(toy_x0, SHAPE, s, controller=lambda st: 3, generator=gens())
    with pytest.raises(ValueError):
        sample_loop(toy_x0, SHAPE, s, controller=lambda st: st.denoise(st.x_t[:2]), generator=gens())


def test_gradient_through_denoise_in_controller():
    w = torch.tensor(0.3, requires_grad=True)
    grads = []

    def x0_fn(x, t):
        return w * x

    def controller(st):
        with torch.enable_grad():
            x = st.x_t.detach().requires_grad_(True)
            loss = st.denoise(x).pow(2).sum()
            (g,) = torch.autograd.grad(loss, x)
        grads.append(g)
        torch.testing.assert_close(g, 2 * 0.3**2 * st.x_t)
        return Control(mean_shift=-0.0 * g)

    with torch.no_grad():
        sample_loop(x0_fn, SHAPE, DDIMScheduler(DIFF, 4), controller=controller, generator=gens())
    assert len(grads) == 4


def test_draw_noise_shapes():
    z = draw_noise((6, 2, 2), gens(3))
    torch.testing.assert_close(z[:2], torch.randn((2, 2, 2), generator=torch.Generator().manual_seed(0)))
    with pytest.raises(ValueError):
        draw_noise((4, 2), gens(3))
