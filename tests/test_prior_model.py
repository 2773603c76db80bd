"""Denoiser (MDM structure), CFG, MotionPrior sampling, save/load, official-checkpoint loader."""

import contextlib

import numpy as np
import pytest
import torch

from mic_sim.prior.denoiser import OFFICIAL_MDM_CONFIG, Denoiser, DenoiserConfig, cfg_x0
from mic_sim.prior.model import MotionPrior, convert_official_state_dict, load_official_mdm, load_prior
from mic_sim.prior.sampler import Control
from mic_sim.prior.text import HashTextEncoder, get_text_encoder

TINY = DenoiserConfig(latent_dim=32, layers=2, heads=4, ff_size=64, text_dim=16)


def tiny_denoiser(seed=0, **kw):
    torch.manual_seed(seed)
    cfg = DenoiserConfig(**{**TINY.to_dict(), **kw})
    den = Denoiser(cfg).eval()
    # make the text pathway matter: default init of a random model already depends on the embedding
    return den


def tiny_prior(**kw):
    rng = np.random.default_rng(0)
    stats = (rng.normal(size=263).astype(np.float32), rng.uniform(0.5, 2, size=263).astype(np.float32))
    return MotionPrior(tiny_denoiser(**kw), HashTextEncoder(16), stats=stats, info={"note": "test"})


def inputs(b=3, f=10, seed=1):
    g = torch.Generator().manual_seed(seed)
    return (
        torch.randn(b, f, 263, generator=g),
        torch.randint(0, 1000, (b,), generator=g),
        torch.randn(b, 16, generator=g),
    )


def test_official_parameter_count_and_keys():
    den = Denoiser(OFFICIAL_MDM_CONFIG)
    assert sum(p.numel() for p in den.parameters()) == 17_880_327  # spec §2.1 (issue #101)
    keys = set(den.state_dict())
    assert "seqTransEncoder.layers.7.self_attn.in_proj_weight" in keys
    assert not any(k.endswith(".pe") for k in keys)


def test_null_condition_is_zero_vector_before_projection():
    den = tiny_denoiser()
    x, t, e = inputs()
    drop = torch.zeros(3, dtype=torch.bool)
    with torch.no_grad():
        a = den(x, t, e, drop)
        b = den(x, t, torch.zeros_like(e), torch.ones(3, dtype=torch.bool))
        c = den(x, t, None)
        d = den(x, t, e, ~drop)
    torch.testing.assert_close(a, b)
    torch.testing.assert_close(a, c)
    assert not torch.allclose(a, d)


def test_mask_frames_makes_valid_frames_independent_of_padding():
    den = tiny_denoiser()
    x, t, e = inputs()
    lengths = torch.tensor([10, 6, 4])
    x2 = x.clone()
    x2[1, 6:] = 50.0
    x2[2, 4:] = -9.0
    with torch.no_grad():
        a, b = den(x, t, e, None, lengths), den(x2, t, e, None, lengths)
        c = den(x[:, :6], t, e, None, torch.tensor([6, 6, 4]))
    torch.testing.assert_close(a[1, :6], b[1, :6])
    torch.testing.assert_close(a[2, :4], b[2, :4])
    torch.testing.assert_close(a[1:, :4], c[1:, :4], atol=1e-5, rtol=1e-5)
    nomask = tiny_denoiser(mask_frames=False)
    with torch.no_grad():
        d, e2 = nomask(x, t, e, None, lengths), nomask(x2, t, e, None, lengths)
    assert not torch.allclose(d[1, :6], e2[1, :6])  # MDM 2022 behaviour: padding leaks


def test_cfg_formula_batched():
    den = tiny_denoiser()
    x, t, e = inputs()
    keep = torch.ones(3, dtype=torch.bool)
    with torch.no_grad():
        c, u = den(x, t, e, keep), den(x, t, e, ~keep)
        for s in [0.0, 1.0, 2.5]:
            torch.testing.assert_close(cfg_x0(den, x, t, e, s), u + s * (c - u), atol=1e-5, rtol=1e-5)
        s = torch.tensor([0.0, 1.0, 3.0])
        torch.testing.assert_close(
            cfg_x0(den, x, t, e, s), u + s[:, None, None] * (c - u), atol=1e-5, rtol=1e-5
        )
    calls = []
    h = den.register_forward_hook(lambda m, i, o: calls.append(i[0].shape[0]))
    with torch.no_grad():
        cfg_x0(den, x, t, e, 2.5)
    h.remove()
    assert calls == [6]  # cond + uncond in one batched call


def test_prior_sample_shapes_seeds_and_candidates():
    prior = tiny_prior()
    a = prior.sample(["a person walks", "a person runs"], [12, 8], [3, 4], steps=5)
    assert a.shape == (2, 12, 263) and torch.isfinite(a).all()
    b = prior.sample(["a person walks", "a person runs"], [12, 8], [3, 4], steps=5)
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    # the same seed and length alone in a batch gives the same motion (mask_frames + per-sample noise)
    one = prior.sample(["a person walks"], [12], [3], steps=5)
    torch.testing.assert_close(one[0], a[0], atol=1e-5, rtol=1e-5)
    other = prior.sample(["a person jumps", "a person runs"], [12, 8], [3, 4], steps=5)
    assert not torch.allclose(other[0], a[0])  # text matters

    seen = []

    def controller(st):
        cand = st.repeat(st.x_t, 3)
        x0 = st.unflatten(st.denoise(cand), 3)
        torch.testing.assert_close(x0[:, 2], st.x0_hat, atol=1e-5, rtol=1e-5)
        seen.append(st.i)
        return Control(mean_shift=torch.zeros_like(st.mean))

    c = prior.sample(["a person walks", "a person runs"], [12, 8], [3, 4], steps=5, controller=controller)
    assert seen == list(range(5))
    torch.testing.assert_close(c, a, atol=1e-5, rtol=1e-5)
    with pytest.raises(ValueError):
        prior.sample(["x", "y"], [12], [1, 2], steps=5)


def test_to_joints_differentiable():
    prior = tiny_prior()
    xn = torch.randn(2, 7, 263, requires_grad=True)
    j = prior.to_joints(xn)
    assert j.shape == (2, 7, 22, 3)
    j[..., 1].sum().backward()
    assert xn.grad is not None and torch.isfinite(xn.grad).all() and xn.grad.abs().sum() > 0
    from mic_sim.motion.features import decode

    np.testing.assert_allclose(j.detach().numpy(), decode(prior.to_features(xn).detach().numpy()), atol=1e-4)


def test_save_load_roundtrip(tmp_path, monkeypatch):
    prior = tiny_prior()
    ref = prior.sample(["a person waves"], [9], [0], steps=4)
    prior.save(tmp_path / "p.pt")
    back = load_prior(tmp_path / "p.pt")
    assert back.config == prior.config and back.info == prior.info
    assert back.text_encoder.name == "hash-16"
    np.testing.assert_array_equal(back.mean, prior.mean)
    torch.testing.assert_close(back.sample(["a person waves"], [9], [0], steps=4), ref, rtol=0, atol=0)
    prior.save(tmp_path / "h.pt", half=True)
    half = load_prior(tmp_path / "h.pt")
    assert next(half.denoiser.parameters()).dtype == torch.float32
    torch.testing.assert_close(half.sample(["a person waves"], [9], [0], steps=4), ref, atol=0.05, rtol=0.05)
    monkeypatch.setenv("MIC_SIM_PRIOR", str(tmp_path / "p.pt"))
    assert load_prior().config == prior.config
    with pytest.raises(FileNotFoundError):
        load_prior(tmp_path / "missing.pt")
    torch.save({"format": "other"}, tmp_path / "bad.pt")
    with pytest.raises(ValueError):
        load_prior(tmp_path / "bad.pt")


def _official_state_dict(seed=0):
    """Synthetic state dict with the official names and shapes (spec §2.4), incl. junk to be skipped."""
    g = torch.Generator().manual_seed(seed)
    shapes = {
        "input_process.poseEmbedding.weight": (512, 263),
        "input_process.poseEmbedding.bias": (512,),
        "embed_timestep.time_embed.0.weight": (512, 512),
        "embed_timestep.time_embed.0.bias": (512,),
        "embed_timestep.time_embed.2.weight": (512, 512),
        "embed_timestep.time_embed.2.bias": (512,),
        "embed_text.weight": (512, 512),
        "embed_text.bias": (512,),
        "output_process.poseFinal.weight": (263, 512),
        "output_process.poseFinal.bias": (263,),
    }
    for L in range(8):
        p = f"seqTransEncoder.layers.{L}."
        shapes |= {
            p + "self_attn.in_proj_weight": (1536, 512),
            p + "self_attn.in_proj_bias": (1536,),
            p + "self_attn.out_proj.weight": (512, 512),
            p + "self_attn.out_proj.bias": (512,),
            p + "linear1.weight": (1024, 512),
            p + "linear1.bias": (1024,),
            p + "linear2.weight": (512, 1024),
            p + "linear2.bias": (512,),
            p + "norm1.weight": (512,),
            p + "norm1.bias": (512,),
            p + "norm2.weight": (512,),
            p + "norm2.bias": (512,),
        }
    sd = {k: 0.02 * torch.randn(s, generator=g) for k, s in shapes.items()}
    sd["sequence_pos_encoder.pe"] = torch.zeros(5000, 1, 512)
    sd["embed_timestep.sequence_pos_encoder.pe"] = torch.zeros(5000, 1, 512)
    sd["clip_model.token_embedding.weight"] = torch.zeros(10, 4)
    return sd


def test_official_loader_on_synthetic_state_dict():
    sd = _official_state_dict()
    config, ours = convert_official_state_dict(sd)
    assert (config.latent_dim, config.layers, config.ff_size, config.text_dim) == (512, 8, 1024, 512)
    assert config.mask_frames is False and config.heads == 4
    enc = HashTextEncoder(512)
    prior = load_official_mdm({"model": sd, "model_avg": sd}, enc, stats=None)
    w = prior.denoiser.state_dict()["seqTransEncoder.layers.3.linear1.weight"]
    torch.testing.assert_close(w, sd["seqTransEncoder.layers.3.linear1.weight"])
    # the loaded model is a working denoiser on those weights
    x, t = torch.randn(2, 6, 263), torch.tensor([10, 900])
    with torch.no_grad():
        out = prior.denoiser(x, t, enc.encode(["walk", "run"]))
    assert out.shape == (2, 6, 263) and torch.isfinite(out).all()
    torch.testing.assert_close(ours["embed_text.weight"], sd["embed_text.weight"])
    bad = dict(sd)
    bad["extra.weight"] = torch.zeros(1)
    with pytest.raises(ValueError, match="unexpected"):
        convert_official_state_dict(bad)
    bad = {k: v for k, v in sd.items() if k != "embed_text.bias"}
    with pytest.raises(ValueError, match="missing"):
        convert_official_state_dict(bad)
    with pytest.raises(ValueError):
        load_official_mdm(sd, HashTextEncoder(384))  # text encoder dim must match


def test_text_encoders():
    enc = get_text_encoder("hash-16")
    a = enc.encode(["A person walks.", "a person walks", "someone runs", ""])
    assert a.shape == (4, 16)
    torch.testing.assert_close(a[0], a[1])
    torch.testing.assert_close(a[0].norm(), torch.tensor(1.0))
    assert a[3].abs().sum() == 0
    with pytest.raises(TypeError):
        enc.encode("not a list")
    with pytest.raises(ValueError):
        get_text_encoder("clip")


def test_skip_parameterization_is_the_wiener_denoiser_plus_head():
    """parameterization='skip': x̂0 = √ᾱ_t x_t + √(1−ᾱ_t) head; with a zero head it is √ᾱ_t x_t."""
    from mic_sim.prior.diffusion import GaussianDiffusion

    ab = GaussianDiffusion(1000).alphas_cumprod
    skip = tiny_denoiser(parameterization="skip")
    plain = tiny_denoiser(parameterization="x0")
    plain.load_state_dict(skip.state_dict())
    x, t, e = inputs()
    with torch.no_grad():
        head = plain(x, t, e)
        ref = (
            torch.as_tensor(np.sqrt(ab[t.numpy()]), dtype=torch.float32)[:, None, None] * x
            + torch.as_tensor(np.sqrt(1 - ab[t.numpy()]), dtype=torch.float32)[:, None, None] * head
        )
        torch.testing.assert_close(skip(x, t, e), ref)
        torch.nn.init.zeros_(skip.output_process.poseFinal.weight)
        torch.nn.init.zeros_(skip.output_process.poseFinal.bias)
        t0 = torch.zeros(3, dtype=torch.long)
        torch.testing.assert_close(skip(x, t0, e), float(np.sqrt(ab[0])) * x)
    with pytest.raises(ValueError):
        tiny_denoiser(parameterization="eps")


@pytest.mark.parametrize("param", ["x0", "skip"])
def test_temporal_conv_zero_init_and_padding_independence(param):
    base = tiny_denoiser(parameterization=param)
    conv = tiny_denoiser(temporal_conv=5, parameterization=param)
    missing, unexpected = conv.load_state_dict(base.state_dict(), strict=False)
    assert not unexpected and all(k.startswith(("temporal_", "skip_")) for k in missing)
    x, t, e = inputs()
    lengths = torch.tensor([10, 6, 4])
    with torch.no_grad():
        torch.testing.assert_close(conv(x, t, e, None, lengths), base(x, t, e, None, lengths))  # zero init
        for m in conv.modules():
            if isinstance(m, torch.nn.Conv1d):
                m.weight.normal_()
        x2 = x.clone()
        x2[1, 6:] = 50.0
        a, b = conv(x, t, e, None, lengths), conv(x2, t, e, None, lengths)
    torch.testing.assert_close(a[1, :6], b[1, :6])
    assert not torch.allclose(a, base(x, t, e, None, lengths))
    with pytest.raises(ValueError):
        tiny_denoiser(temporal_conv=4)


def test_denormals_are_flushed_inside_the_block_and_restored_after():
    """mic_sim.prior.numerics: subnormals (1e-40 in float32) become 0 inside ``denormals_flushed()``,
    and the process state is restored on exit (hypothesis, for one, needs subnormals)."""
    import torch

    from mic_sim.prior.numerics import denormals_flushed

    x = torch.tensor([1e-40, 1.0], dtype=torch.float32)
    assert (x * 1.0)[0].item() != 0.0
    with denormals_flushed():
        assert (x * 1.0)[0].item() == 0.0 and (x * 1.0)[1].item() == 1.0
    assert (x * 1.0)[0].item() != 0.0


def test_inference_skips_the_fused_attention_path_and_leaves_the_global_flag_alone():
    """The denoiser avoids PyTorch's fused masked-softmax path (slow on CPU) without changing the
    process-wide setting, and its outputs equal the fused path's and the grad (training) path's."""
    from mic_sim.prior import denoiser as D

    den = tiny_denoiser()
    x, t, e = inputs(b=3, f=12)
    lengths = torch.tensor([12, 7, 3])
    valid = (torch.arange(12)[None] < lengths[:, None])[..., None]
    seen = []
    layer_forward = torch.nn.TransformerEncoderLayer.forward

    def spy(self, *a, **k):
        seen.append(torch.backends.mha.get_fastpath_enabled())
        return layer_forward(self, *a, **k)

    for setting in (True, False):
        torch.backends.mha.set_fastpath_enabled(setting)
        try:
            with pytest.MonkeyPatch.context() as mp:
                mp.setattr(torch.nn.TransformerEncoderLayer, "forward", spy)
                with torch.inference_mode():
                    out = den(x, t, e, None, lengths)
            assert torch.backends.mha.get_fastpath_enabled() is setting  # restored
        finally:
            torch.backends.mha.set_fastpath_enabled(True)
        assert seen and not any(seen)
        seen.clear()
    with pytest.MonkeyPatch.context() as mp:  # the fused path itself, for the comparison
        mp.setattr(D, "_mha_fastpath", lambda enabled: contextlib.nullcontext())  # global flag: on
        with torch.inference_mode():
            fused = den(x, t, e, None, lengths)
    grad_out = den(x, t, e, None, lengths)  # grad mode: the standard path in any case
    torch.testing.assert_close(out * valid, fused * valid, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(out * valid, grad_out.detach() * valid, atol=1e-5, rtol=1e-5)


def test_shipped_checkpoints_load_and_default_is_run16(monkeypatch):
    """default.pt is run 16 (run 15 trained on for 2,500 steps from the shipped file: run 13's U-Net plus the
    x_t cross-channel path, on the data with the stitched stand -> floor -> stand clips); prior_run15.pt (the
    default until 2026-12-17 12:00), prior_run13.pt (until 09:00; the committed bench reports), prior_run11.pt
    (until 05:30), prior_run7.pt and prior_run9.pt (the transformer with geometric weights 1 / 0.5 and 10 / 5)
    stay (MODEL_CARD.md, "Which checkpoint"). All sample finite motions."""
    from mic_sim.prior.model import default_checkpoint_path

    monkeypatch.delenv("MIC_SIM_PRIOR", raising=False)
    enc = HashTextEncoder(384)
    default = load_prior(text_encoder=enc)
    run15 = load_prior(default_checkpoint_path().with_name("prior_run15.pt"), text_encoder=enc)
    run13 = load_prior(default_checkpoint_path().with_name("prior_run13.pt"), text_encoder=enc)
    run11 = load_prior(default_checkpoint_path().with_name("prior_run11.pt"), text_encoder=enc)
    run7 = load_prior(default_checkpoint_path().with_name("prior_run7.pt"), text_encoder=enc)
    run9 = load_prior(default_checkpoint_path().with_name("prior_run9.pt"), text_encoder=enc)
    assert default.config.arch == run13.config.arch == run11.config.arch == "unet"
    assert run7.config.arch == "transformer"
    assert default.config.xt_highpass == run13.config.xt_highpass == 5 and run11.config.xt_highpass == 0
    assert default.config == run15.config and default.config.xt_mix and not run13.config.xt_mix
    assert run7.config == run9.config
    priors = (default, run15, run13, run11, run7, run9)
    tc16, tc15, tc13, tc11, tc7, tc9 = (p.info["train_config"] for p in priors)
    for tc in (tc16, tc15, tc13, tc11):
        assert (tc["foot_contact_weight"], tc["velocity_weight"], tc["bone_weight"]) == (1.0, 0.5, 500.0)
        assert tc["emphasis"] == {"root": 3.0, "ric": 3.0}
    assert default.info["data_dir"] == run13.info["data_dir"] == "mic_data3"
    assert default.info["init_from"] | {"model": None} == {
        "path": "default.pt", "step": 5345, "model": None, "weights": "exported prior (EMA weights)"
    }  # run 16 started from the shipped run 15 (this machine had lost run 15's last.pt)
    assert run15.info["init_from"]["step"] == 1531 and run13.info["init_from"]["step"] == 800
    assert (default.info["steps"], run15.info["steps"]) == (2500, 5345)
    assert (tc7["foot_contact_weight"], tc7["velocity_weight"]) == (1.0, 0.5)
    assert (tc9["foot_contact_weight"], tc9["velocity_weight"]) == (10.0, 5.0)
    for prior in priors:
        x = prior.sample(["a person walks forward."], [40], [0], steps=4)
        assert torch.isfinite(x).all()
        assert prior.spacing == "trailing"  # our priors' DDIM timestep spacing (sampler.space_timesteps)
    lead = default.sample(["a person walks forward."], [40], [0], steps=4, spacing="leading")
    assert not torch.allclose(lead, default.sample(["a person walks forward."], [40], [0], steps=4))
    from mic_sim.bench.hooks import _prior

    assert _prior("shipped", "cpu", "leading").spacing == "leading"  # bench --spacing
    assert _prior("shipped", "cpu").spacing == "trailing"
