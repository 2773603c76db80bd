"""Shared tiny priors and constraints for the test_baselines_* tests (and checks of them).

``tiny_prior()``: HashTextEncoder + a tiny random-weight Denoiser (the brief's smoke prior).
``gaussian_prior()``: the same classes, but the denoiser is the exact posterior-mean x0 predictor of
N(0, I)-distributed features, E[x0 | x_t] = sqrt(alpha_bar_t) x_t, plus a small random network term
(so text and weights still matter). A random-weight network's x0 at t = 0 ignores the details of its
input, so no step-wise controller can steer it; this prior is a trained-like stand-in whose last step
preserves the state, which is what step-wise guidance relies on.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mic_sim.constraints import AreaConstraint, KeyframeHeight, SuccessCriterion
from mic_sim.prior.denoiser import Denoiser, DenoiserConfig
from mic_sim.prior.diffusion import GaussianDiffusion
from mic_sim.prior.model import MotionPrior
from mic_sim.prior.text import HashTextEncoder


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """The machine's cores are shared: intra-op threads only thrash here (restored afterwards)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


TINY = dict(latent_dim=32, layers=1, heads=2, ff_size=64, text_dim=16, dropout=0.0)


class GaussianDenoiser(Denoiser):
    def __init__(self, config, alphas_cumprod, net_scale: float = 0.05):
        super().__init__(config)
        self.register_buffer("ab", torch.as_tensor(np.asarray(alphas_cumprod), dtype=torch.float32),
                             persistent=False)
        self.net_scale = net_scale

    def forward(self, x_t, t, text_emb=None, cond_mask=None, lengths=None):
        net = super().forward(x_t, t, text_emb, cond_mask, lengths)
        ab = self.ab[torch.as_tensor(t, device=x_t.device).long()].view(-1, 1, 1)
        return ab.sqrt() * x_t + self.net_scale * net


def tiny_prior(seed: int = 0) -> MotionPrior:
    torch.manual_seed(seed)
    return MotionPrior(Denoiser(DenoiserConfig(**TINY)), HashTextEncoder(16))


def gaussian_prior(seed: int = 0) -> MotionPrior:
    torch.manual_seed(seed)
    diff = GaussianDiffusion()
    den = GaussianDenoiser(DenoiserConfig(**TINY), diff.alphas_cumprod)
    return MotionPrior(den, HashTextEncoder(16), diff)


N = 4
LENGTHS = [24, 20, 24, 22]
SEEDS = [11, 12, 13, 14]
PROMPTS = ["a person walks forward", "a person jumps", "someone waves", "a person crouches"]


def head_objective(n: int = N):
    return KeyframeHeight(np.array([[1.2, 1.0, 1.2]] * n))


def area_criterion():
    return SuccessCriterion(AreaConstraint(half_size=(0.3, 0.3)))


def mean_violation(constraint, out) -> float:
    return float(np.mean(constraint.violation(out.joints, out.lengths)))


def test_gaussian_prior_last_step_keeps_the_state():
    p = gaussian_prior()
    x = torch.randn(2, 8, 263)
    fn = p.x0_fn(p.encode_text(["a", "b"]), None, 2.5)
    x0 = fn(x, torch.zeros(2, dtype=torch.long))
    assert torch.allclose(x0, x, atol=0.5) and not torch.allclose(x0, x, atol=1e-4)
