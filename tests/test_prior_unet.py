"""The 1-D conv U-Net denoiser: dispatch, initial function, padding invariance, conditioning, round trip."""

import numpy as np
import pytest
import torch

from mic_sim.prior.denoiser import Denoiser, DenoiserConfig, _mha_fastpath, build_denoiser
from mic_sim.prior.diffusion import GaussianDiffusion
from mic_sim.prior.model import MotionPrior
from mic_sim.prior.text import HashTextEncoder
from mic_sim.prior.unet import UNetDenoiser, unet_receptive_field

SMALL = dict(arch="unet", latent_dim=32, text_dim=16, unet_channels=(16, 24, 32), unet_blocks=1,
             unet_kernel=3, unet_attn_layers=1, heads=4, parameterization="skip", dropout=0.0)


def _randomise(model: torch.nn.Module, seed: int = 0) -> torch.nn.Module:
    """Give the zero-initialised layers weights, so the tests see a network that does something."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in model.parameters():
            p.copy_(0.2 * torch.randn(p.shape, generator=g))
    return model.eval()


def test_build_denoiser_dispatches_on_arch():
    assert isinstance(build_denoiser(DenoiserConfig(**SMALL)), UNetDenoiser)
    assert isinstance(build_denoiser(DenoiserConfig(latent_dim=32, text_dim=16, ff_size=64)), Denoiser)
    with pytest.raises(ValueError, match="arch"):
        DenoiserConfig(arch="lstm")
    with pytest.raises(ValueError, match="build_denoiser"):
        Denoiser(DenoiserConfig(**SMALL))


def test_old_configs_without_arch_load_as_transformer():
    d = DenoiserConfig(latent_dim=32, text_dim=16, ff_size=64).to_dict()
    for k in ("arch", "unet_channels", "unet_blocks", "unet_kernel", "unet_attn_layers"):
        d.pop(k)
    assert DenoiserConfig.from_dict(d).arch == "transformer"
    cfg = DenoiserConfig(**SMALL)
    assert DenoiserConfig.from_dict(cfg.to_dict()) == cfg  # lists from JSON come back as tuples


def test_untrained_skip_unet_is_the_wiener_denoiser():
    """Zero-initialised head: x̂0 = sqrt(ab_t) x_t, the posterior mean for unit-variance white data."""
    model = UNetDenoiser(DenoiserConfig(**SMALL)).eval()
    x = torch.randn(3, 37, 263)
    t = torch.tensor([0, 400, 999])
    ab = torch.as_tensor(GaussianDiffusion().alphas_cumprod, dtype=torch.float32)[t]
    out = model(x, t, torch.randn(3, 16), None, torch.tensor([37, 20, 5]))
    torch.testing.assert_close(out, ab.sqrt()[:, None, None] * x)


@pytest.mark.parametrize("frames", [37, 64])
def test_output_does_not_depend_on_padding(frames):
    model = _randomise(UNetDenoiser(DenoiserConfig(**SMALL)))
    g = torch.Generator().manual_seed(1)
    lengths = torch.tensor([frames, frames - 11])
    x = torch.randn(2, frames, 263, generator=g)
    emb = torch.randn(2, 16, generator=g)
    t = torch.tensor([10, 700])
    out = model(x, t, emb, None, lengths)
    # the same motions padded by 29 more frames of garbage
    xp = torch.cat([x, 5 * torch.randn(2, 29, 263, generator=g)], dim=1)
    xp[1, frames - 11 :] = 7.0
    outp = model(xp, t, emb, None, lengths)
    for b, n in enumerate(lengths.tolist()):
        torch.testing.assert_close(outp[b, :n], out[b, :n], rtol=1e-4, atol=1e-4)
    # and the second motion alone, unpadded
    alone = model(x[1:, : frames - 11], t[1:], emb[1:], None, lengths[1:])
    torch.testing.assert_close(alone[0], out[1, : frames - 11], rtol=1e-4, atol=1e-4)


def test_condition_and_cond_mask_change_the_output():
    model = _randomise(UNetDenoiser(DenoiserConfig(**SMALL)))
    x = torch.randn(2, 24, 263)
    t = torch.tensor([300, 300])
    emb = torch.randn(2, 16)
    a = model(x, t, emb, torch.tensor([True, True]))
    b = model(x, t, emb, torch.tensor([True, False]))
    torch.testing.assert_close(a[0], b[0])
    assert (a[1] - b[1]).abs().max() > 1e-3
    null = model(x, t, torch.zeros(2, 16), None)
    torch.testing.assert_close(b[1], null[1])  # the null condition is the zero embedding


def test_gradients_reach_every_parameter():
    model = _randomise(UNetDenoiser(DenoiserConfig(**SMALL))).train()
    x, t, lens = torch.randn(2, 20, 263), torch.tensor([5, 900]), torch.tensor([20, 13])
    out = model(x, t, torch.randn(2, 16), None, lens)
    out.pow(2).mean().backward()
    missing = [n for n, p in model.named_parameters() if p.grad is None or not torch.isfinite(p.grad).all()]
    assert not missing


def test_prior_round_trip_with_unet():
    den = _randomise(UNetDenoiser(DenoiserConfig(**SMALL)))
    prior = MotionPrior(den, HashTextEncoder(16), GaussianDiffusion(), (np.zeros(263), np.ones(263)))
    again = MotionPrior.from_state(prior.state(half=False), text_encoder=HashTextEncoder(16))
    assert isinstance(again.denoiser, UNetDenoiser)
    x = torch.randn(1, 30, 263)
    t = torch.tensor([123])
    torch.testing.assert_close(again.denoiser(x, t), den(x, t))
    s1 = prior.sample(["walk"], [30], [0], steps=4)
    s2 = again.sample(["walk"], [30], [0], steps=4)
    torch.testing.assert_close(s1, s2)


def test_receptive_field_matches_an_impulse_response():
    cfg = DenoiserConfig(**{**SMALL, "unet_attn_layers": 0})
    model = _randomise(UNetDenoiser(cfg))
    frames = 129
    x = torch.zeros(1, frames, 263)
    base = model(x, torch.tensor([500]))
    x[0, 64] = 1.0
    diff = (model(x, torch.tensor([500])) - base).abs().sum(-1)[0]
    reach = torch.nonzero(diff > 1e-7).flatten()
    assert int(reach.max() - 64) <= unet_receptive_field(cfg)
    assert int(64 - reach.min()) <= unet_receptive_field(cfg)


def test_xt_highpass_acts_on_x0_with_the_same_weights_at_every_t():
    """xt_highpass: x̂0 gains filter(x_t) · √(1−ᾱ_t) / max(√(1−ᾱ_t), 0.02), i.e. exactly filter(x_t) wherever
    √(1−ᾱ_t) >= 0.02, whatever t; zero-initialised, so a model with it starts as the one without."""
    torch.manual_seed(0)
    plain = _randomise(UNetDenoiser(DenoiserConfig(**SMALL)))
    hp = UNetDenoiser(DenoiserConfig(**SMALL, xt_highpass=3)).eval()
    missing, unexpected = hp.load_state_dict(plain.state_dict(), strict=False)
    assert not unexpected and sorted(missing) == ["hp_filter.bias", "hp_filter.weight", "hp_gain.bias",
                                                   "hp_gain.weight"]
    x, emb, lengths = torch.randn(3, 30, 263), torch.randn(3, 16), torch.tensor([30, 30, 30])
    t = torch.tensor([1, 40, 900])
    with torch.no_grad():
        torch.testing.assert_close(hp(x, t, emb, None, lengths), plain(x, t, emb, None, lengths))
        w = torch.tensor([-0.25, 0.5, -0.25])  # a high-pass (second difference)
        hp.hp_filter.weight.copy_(w.repeat(263, 1, 1))
        diff = hp(x, t, emb, None, lengths) - plain(x, t, emb, None, lengths)
    xp = torch.nn.functional.pad(x.transpose(1, 2), (1, 1))
    expected = (w[0] * xp[..., :-2] + w[1] * xp[..., 1:-1] + w[2] * xp[..., 2:]).transpose(1, 2)
    sig = torch.as_tensor(1 - GaussianDiffusion().alphas_cumprod, dtype=torch.float32)[t].sqrt()
    scale = (sig / sig.clamp_min(0.02))[:, None, None]
    torch.testing.assert_close(diff, scale * expected, atol=2e-5, rtol=1e-4)
    assert scale[1:].eq(1.0).all()  # t = 40 and 900: the filter's output itself
    with pytest.raises(ValueError, match="odd kernel"):
        UNetDenoiser(DenoiserConfig(**SMALL, xt_highpass=4))


def _reference_forward(net: UNetDenoiser, x_t, t, text_emb, lengths):
    """The U-Net written the plain way, (B, C, T) activations through the nn.Conv1d modules, as the
    network was before it kept (B, T, C) for speed; the fast forward must compute the same function."""
    F_ = torch.nn.functional
    cfg = net.config

    def gn(mod, h):  # per-frame GroupNorm of (B, C, T)
        b, c, n = h.shape
        y = F_.group_norm(h.transpose(1, 2).reshape(b * n, c), mod.num_groups, mod.weight, mod.bias, mod.eps)
        return y.reshape(b, n, c).transpose(1, 2)

    def block(blk, h, cond, mask):
        y = gn(blk.norm1, blk.conv1(h * mask))
        scale, shift = blk.film(cond)[:, :, None].chunk(2, dim=1)
        return blk.skip(h) + blk.conv2(F_.mish(y * (1.0 + scale) + shift) * mask)

    b, f, _ = x_t.shape
    t_emb = net.time_embed(net.t_table[t])
    cond = net.cond_act(t_emb + net.embed_text(text_emb))
    masks = [(torch.arange(f)[None] < lengths[:, None])[:, None, :].float()]
    for _ in range(net.levels - 1):
        masks.append(masks[-1][:, :, ::2])
    xm = x_t.transpose(1, 2) * masks[0]
    h, skips = net.input_conv(xm), []
    for lvl in range(net.levels):
        for blk in net.down_blocks[lvl]:
            h = block(blk, h, cond, masks[lvl])
        if lvl < net.levels - 1:
            skips.append(h)
            h = net.downsample[lvl](h * masks[lvl])
    pos = net.pos_table[torch.arange(h.shape[-1]) * 2 ** (net.levels - 1)]
    with _mha_fastpath(False):  # as the network does: the fused path differs at padded frames
        h = net.attn(h.transpose(1, 2) + pos[None], src_key_padding_mask=~(masks[-1][:, 0] > 0))
    h = h.transpose(1, 2)
    h = h * masks[-1]
    for k, lvl in enumerate(range(net.levels - 2, -1, -1)):
        h = F_.interpolate(h, scale_factor=2.0, mode="nearest")[..., : skips[lvl].shape[-1]] * masks[lvl]
        h = torch.cat([net.upsample[k](h), skips[lvl]], dim=1)
        for blk in net.up_blocks[k]:
            h = block(blk, h, cond, masks[lvl])
    out = net.out_conv(F_.mish(gn(net.out_norm, h)) * masks[0]).transpose(1, 2)
    if net.skip_filter is not None:
        out = out + (1.0 + net.skip_gain(t_emb)[:, None, :]) * net.skip_filter(xm).transpose(1, 2)
    if net.hp_filter is not None:
        inv_sigma = 1.0 / net._sqrt_1mab[t].clamp_min(0.02)[:, None, None]
        out = out + (1.0 + net.hp_gain(t_emb)[:, None, :]) * inv_sigma * net.hp_filter(xm).transpose(1, 2)
    if net.mix is not None:
        inv_sigma = 1.0 / net._sqrt_1mab[t].clamp_min(0.02)[:, None, None]
        out = out + (1.0 + net.mix_gain(t_emb)[:, None, :]) * inv_sigma * net.mix(xm.transpose(1, 2))
    assert cfg.parameterization == "skip"
    return net._sqrt_ab[t][:, None, None] * x_t + net._sqrt_1mab[t][:, None, None] * out


def test_fast_layout_computes_the_reference_function():
    net = _randomise(UNetDenoiser(DenoiserConfig(**{**SMALL, "temporal_conv": 5, "xt_highpass": 3,
                                                     "xt_mix": True})), seed=3)
    g = torch.Generator().manual_seed(1)
    x = torch.randn(3, 37, 263, generator=g)
    t = torch.tensor([0, 400, 999])
    emb = torch.randn(3, 16, generator=g)
    lengths = torch.tensor([37, 20, 9])
    with torch.no_grad():
        got = net(x, t, emb, torch.ones(3, dtype=torch.bool), lengths)  # cond_mask 1 = keep the text
        want = _reference_forward(net, x, t, emb, lengths)
    valid = (torch.arange(37)[None] < lengths[:, None])[..., None]
    torch.testing.assert_close(got * valid, want * valid, rtol=1e-4, atol=1e-4)


def test_xt_mix_is_a_linear_map_across_channels_acting_on_x0():
    """xt_mix: x̂0 gains mix(x_t) · √(1−ᾱ_t) / max(√(1−ᾱ_t), 0.02), a per-frame map across the 263 channels;
    zero-initialised, so a model with it starts as the one without (and loads its weights)."""
    torch.manual_seed(0)
    plain = _randomise(UNetDenoiser(DenoiserConfig(**SMALL)))
    mixed = UNetDenoiser(DenoiserConfig(**SMALL, xt_mix=True)).eval()
    missing, unexpected = mixed.load_state_dict(plain.state_dict(), strict=False)
    assert not unexpected
    assert sorted(missing) == ["mix.bias", "mix.weight", "mix_gain.bias", "mix_gain.weight"]
    x, emb, lengths = torch.randn(2, 24, 263), torch.randn(2, 16), torch.tensor([24, 24])
    t = torch.tensor([40, 900])
    with torch.no_grad():
        torch.testing.assert_close(mixed(x, t, emb, None, lengths), plain(x, t, emb, None, lengths))
        a = 0.01 * torch.randn(263, 263)
        mixed.mix.weight.copy_(a)
        diff = mixed(x, t, emb, None, lengths) - plain(x, t, emb, None, lengths)
    # t = 40 and 900 have sqrt(1 - alpha_bar) >= 0.02: x0 moves by exactly A x_t at every frame
    torch.testing.assert_close(diff, x @ a.T, atol=2e-5, rtol=1e-4)
    # one frame's channels only: a change at frame 5 moves frame 5 of the map's term, no other frame
    x2 = x.clone()
    x2[:, 5] += 1.0
    with torch.no_grad():
        d2 = (mixed(x2, t, emb, None, lengths) - plain(x2, t, emb, None, lengths)) - diff
    torch.testing.assert_close(d2[:, 5], torch.ones(2, 263) @ a.T, atol=2e-5, rtol=1e-4)
    assert d2[:, :5].abs().max() < 1e-5 and d2[:, 6:].abs().max() < 1e-5
