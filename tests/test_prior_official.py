"""The official stack (MDM checkpoint + CLIP + HumanML3D Mean/Std) behind one prior id, and what the
converter records or refuses about what the state dict does not store (heads, frame masking).

Everything runs on tiny random weights in the official key layouts: an MDM state dict with a small
latent size (the loader reads every size from the shapes) holding a tiny OpenAI-structure CLIP as
``clip_model.*`` (as MDM checkpoints saved before 2022-12 do)."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
import torch

pytest.importorskip("transformers")

from test_prior_clip import MERGES, OpenAIText  # noqa: E402

from mic_sim.errors import UserError  # noqa: E402
from mic_sim.prior.model import convert_official_state_dict, load_official_mdm, load_prior  # noqa: E402
from mic_sim.prior.official import (  # noqa: E402
    official_prior_spec,
    parse_prior_spec,
    prior_files,
    prior_spec_from_args,
    resolve_prior,
)
from mic_sim.prior.text import HashTextEncoder  # noqa: E402

D, LAYERS, FF, TEXT = 64, 2, 128, 32


def mdm_state_dict(seed=0, d=D, layers=LAYERS, ff=FF, text=TEXT):
    g = torch.Generator().manual_seed(seed)
    shapes = {
        "input_process.poseEmbedding.weight": (d, 263), "input_process.poseEmbedding.bias": (d,),
        "embed_timestep.time_embed.0.weight": (d, d), "embed_timestep.time_embed.0.bias": (d,),
        "embed_timestep.time_embed.2.weight": (d, d), "embed_timestep.time_embed.2.bias": (d,),
        "embed_text.weight": (d, text), "embed_text.bias": (d,),
        "output_process.poseFinal.weight": (263, d), "output_process.poseFinal.bias": (263,),
    }
    for L in range(layers):
        p = f"seqTransEncoder.layers.{L}."
        shapes |= {p + "self_attn.in_proj_weight": (3 * d, d), p + "self_attn.in_proj_bias": (3 * d,),
                   p + "self_attn.out_proj.weight": (d, d), p + "self_attn.out_proj.bias": (d,),
                   p + "linear1.weight": (ff, d), p + "linear1.bias": (ff,),
                   p + "linear2.weight": (d, ff), p + "linear2.bias": (d,),
                   p + "norm1.weight": (d,), p + "norm1.bias": (d,),
                   p + "norm2.weight": (d,), p + "norm2.bias": (d,)}
    sd = {k: 0.05 * torch.randn(s, generator=g) for k, s in shapes.items()}
    for k in list(sd):
        if k.endswith(("norm1.weight", "norm2.weight")):
            sd[k] = 1.0 + sd[k]
    sd["sequence_pos_encoder.pe"] = torch.zeros(5000, 1, d)
    sd["embed_timestep.sequence_pos_encoder.pe"] = torch.zeros(5000, 1, d)
    return sd



@pytest.fixture(scope="module")
def official(tmp_path_factory):
    """save/humanml_tiny/model000000.pt with clip_model.* inside, args.json beside it, a BPE file."""
    import gzip

    root = tmp_path_factory.mktemp("official")
    bpe = root / "bpe_simple_vocab_16e6.txt.gz"
    with gzip.open(bpe, "wt", encoding="utf-8") as f:
        f.write("\n".join(["#version: 0.2"] + MERGES) + "\n")
    torch.manual_seed(1)
    clip = OpenAIText(512 + len(MERGES) + 2, embed=TEXT).eval()
    sd = mdm_state_dict()
    sd |= {"clip_model." + k: v.half() for k, v in clip.state_dict().items()}
    ckpt = root / "save" / "humanml_tiny" / "model000000.pt"
    ckpt.parent.mkdir(parents=True)
    torch.save(sd, ckpt)
    args = {"arch": "trans_enc", "latent_dim": D, "layers": LAYERS, "dataset": "humanml",
            "cond_mask_prob": 0.1, "diffusion_steps": 1000, "noise_schedule": "cosine", "lambda_fc": 0.0}
    (ckpt.parent / "args.json").write_text(json.dumps(args, indent=4, sort_keys=True))
    return {"ckpt": ckpt, "bpe": bpe, "sd": sd, "args": args}


def test_heads_are_recorded_and_a_contradiction_fails(official):
    sd = official["sd"]
    config, _ = convert_official_state_dict(sd)
    assert config.heads == 4
    prior = load_official_mdm(sd, HashTextEncoder(TEXT))
    assert prior.info["heads"] == 4 and prior.info["heads_source"].startswith("assumed")
    assert prior.spacing == "leading"  # MDM's own respacing, to reproduce the official model
    prior = load_official_mdm(official["ckpt"], HashTextEncoder(TEXT))  # args.json beside it
    assert prior.info["args_json"] and "args.json" in prior.info["heads_source"]
    assert prior.info["checkpoint"] == "model000000.pt"
    with pytest.raises(UserError, match="does not divide"):
        convert_official_state_dict(sd, heads=3)  # 64 % 3: the shapes rule it out
    with pytest.raises(UserError, match="says 4"):
        convert_official_state_dict(sd, heads=8, args={**official["args"], "heads": 4})
    assert convert_official_state_dict(sd, args={"heads": 8})[0].heads == 8  # a fork that records it
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        prior = load_official_mdm(sd, HashTextEncoder(TEXT), heads=8, args=official["args"])
    assert prior.config.heads == 8 and "always uses 4" in prior.info["heads_source"]
    assert any("always builds 4 heads" in str(w.message) for w in caught)
    # a wrong head count is a different network: the record is what tells them apart
    x, t = torch.randn(1, 5, 263), torch.tensor([500])
    e = torch.randn(1, TEXT)
    with torch.no_grad():
        a = load_official_mdm(sd, HashTextEncoder(TEXT)).denoiser(x, t, e)
        b = prior.denoiser(x, t, e)
    assert not torch.allclose(a, b)


def test_mask_frames_comes_from_args_json_or_is_stated(official):
    sd, args = official["sd"], official["args"]
    prior = load_official_mdm(sd, HashTextEncoder(TEXT))
    assert prior.config.mask_frames is False and "assumed off" in prior.info["mask_frames_source"]
    prior = load_official_mdm(sd, HashTextEncoder(TEXT), args=args)
    assert prior.config.mask_frames is False and "predates" in prior.info["mask_frames_source"]
    prior = load_official_mdm(sd, HashTextEncoder(TEXT), args={**args, "mask_frames": True})
    assert prior.config.mask_frames is True and prior.info["mask_frames_source"] == "args.json 'mask_frames'"
    # with masking the valid frames do not see the padding (MDM's --mask_frames: key padding mask)
    x = torch.randn(1, 12, 263)
    e = torch.randn(1, TEXT)
    with torch.no_grad():
        full = prior.denoiser(x, torch.tensor([300]), e, lengths=torch.tensor([8]))
        cut = prior.denoiser(x[:, :8], torch.tensor([300]), e, lengths=torch.tensor([8]))
    torch.testing.assert_close(full[:, :8], cut, rtol=1e-5, atol=1e-5)
    # MDM-50steps: a native 50-step schedule
    fifty = load_official_mdm(sd, HashTextEncoder(TEXT), args={**args, "diffusion_steps": 50})
    assert fifty.diffusion.num_timesteps == 50 and fifty.info["diffusion_steps"] == 50


def test_args_json_that_does_not_fit_fails_loudly(official):
    sd, args = official["sd"], official["args"]
    for bad, match in (({"latent_dim": 512}, "does not belong"), ({"layers": 8}, "does not belong"),
                       ({"arch": "trans_dec"}, "trans_enc"), ({"text_encoder_type": "bert"}, "CLIP"),
                       ({"dataset": "kit"}, "HumanML3D")):
        with pytest.raises(UserError, match=match):
            convert_official_state_dict(sd, args={**args, **bad})


def test_prior_ids():
    spec = official_prior_spec("/m/model.pt", stats="/data/HML", clip="/w/ViT-B-32.pt", heads=4)
    assert spec == "official:/m/model.pt,stats=/data/HML,clip=/w/ViT-B-32.pt,heads=4"
    assert parse_prior_spec(spec) == ("/m/model.pt",
                                      {"stats": "/data/HML", "clip": "/w/ViT-B-32.pt", "heads": 4})
    assert parse_prior_spec("official:/a,b/model.pt")[0] == "/a,b/model.pt"  # only known keys split

    class A:
        prior, stats, clip = "official:/m.pt", "/hml", None

    assert prior_spec_from_args(A) == "official:/m.pt,stats=/hml"
    A.prior = "some.pt"
    with pytest.raises(UserError, match="official:CKPT"):
        prior_spec_from_args(A)
    with pytest.raises(UserError, match="no checkpoint path"):
        parse_prior_spec("official:")


def test_one_id_wires_checkpoint_clip_and_stats(official, hml, monkeypatch):
    from mic_sim.prior.clip_text import _package_bpe

    spec = official_prior_spec(official["ckpt"], stats=hml)
    if _package_bpe() is None:  # no clip / open_clip package: then no tokenizer anywhere here
        monkeypatch.setenv("HOME", str(official["ckpt"].parent))
        monkeypatch.setenv("HF_HOME", str(official["ckpt"].parent / "hf"))
        monkeypatch.setenv("HF_HUB_CACHE", str(official["ckpt"].parent / "hf" / "hub"))
        monkeypatch.delenv("MIC_SIM_CLIP_TOKENIZER", raising=False)
        with pytest.raises(UserError, match="no CLIP tokenizer found"):
            resolve_prior(spec)
    monkeypatch.setenv("MIC_SIM_CLIP_TOKENIZER", str(official["bpe"]))
    prior = load_prior(spec)  # what the bench's cells call with their prior id
    assert prior.text_encoder.name == "clip-vit-b32"
    np.testing.assert_array_equal(prior.mean, np.load(hml / "Mean.npy"))
    np.testing.assert_array_equal(prior.std, np.load(hml / "Std.npy"))
    assert prior.info["stats"] == "HumanML3D"
    assert prior.info["clip_weights"] == "the clip_model.* weights inside the MDM checkpoint"
    emb = prior.encode_text(["the person walks"])
    assert emb.shape == (1, TEXT)
    xn = prior.sample(["the person walks"], [24], [0], steps=2)
    assert xn.shape == (1, 24, 263) and torch.isfinite(prior.to_joints(xn)).all()
    assert [f.name for f in prior_files(spec)] == ["model000000.pt", "args.json", "Mean.npy", "Std.npy"]
    from mic_sim.bench.grid import file_fingerprint, prior_fingerprint, stable_hash

    # the bench's cells hash exactly those files (tests/test_bench_inputs.py: a change to any recomputes)
    files = [[f.name, file_fingerprint(f)] for f in prior_files(spec)]
    assert prior_fingerprint(spec) == stable_hash(files, 16)
    monkeypatch.setenv("MIC_SIM_PRIOR", spec)
    assert load_prior().info["checkpoint"] == "model000000.pt"
    with pytest.raises(UserError, match="--stats HML_DIR"):
        resolve_prior(f"official:{official['ckpt']}")


def test_generate_and_evaluate_commands_take_the_official_stack(official, hml, monkeypatch, tmp_path, capsys):
    from mic_sim.cli import main

    monkeypatch.setenv("MIC_SIM_CLIP_TOKENIZER", str(official["bpe"]))
    out = tmp_path / "gen"
    rc = main(["generate", "--prompt", "the person walks", "--n", "1", "--length", "20", "--steps", "2",
               "--prior", f"official:{official['ckpt']}", "--stats", str(hml), "--no-plot",
               "--threads", "1", "--out", str(out)])
    assert rc == 0 and np.load(out / "joints.npy").shape == (1, 20, 22, 3)
    meta = json.loads((out / "meta.json").read_text())
    assert meta["prior_info"]["source"] == "official MDM checkpoint" and meta["prior_info"]["heads"] == 4
    capsys.readouterr()
    rc = main(["prior", "evaluate", "--data", str(hml), "--prior", f"official:{official['ckpt']}",
               "--n", "4", "--steps", "2", "--no-speed", "--no-sim", "--threads", "1"])
    assert rc == 0 and json.loads(capsys.readouterr().out)["n"] == 4  # stats came from --data
    assert main(["generate", "--prompt", "x", "--out", str(out), "--stats", str(hml)]) == 2  # no official
