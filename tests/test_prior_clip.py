"""CLIP text encoder with MDM's handling, on a tiny randomly initialised CLIP of OpenAI's structure.

The reference below restates OpenAI CLIP's ``encode_text`` (pre-LN residual blocks with
nn.MultiheadAttention under a causal mask, QuickGELU, ln_final, EOT pooling by argmax, x @ P); the
encoder under test loads the same weights through transformers after the key conversion. The
tokenizer is built from a small BPE file in OpenAI's format. No weights are downloaded."""

from __future__ import annotations

import copy
import gzip
from collections import OrderedDict

import pytest
import torch
from torch import nn

pytest.importorskip("transformers")

from mic_sim.errors import UserError  # noqa: E402
from mic_sim.prior.clip_text import (  # noqa: E402
    CLIPTextEncoder,
    _bytes_to_unicode,
    load_clip_text_encoder,
    tokenizer_from_bpe,
)

MERGES = ["t h", "th e</w>", "w a", "l k", "wa lk", "walk s</w>", "p e", "r s", "pe rs", "o n</w>",
          "pers on</w>", "r u", "n s</w>", "ru ns</w>"]
WIDTH, LAYERS, HEADS = 128, 2, 2  # OpenAI: heads = width // 64


class _QuickGELU(nn.Module):
    def forward(self, x):
        return x * torch.sigmoid(1.702 * x)


class _Block(nn.Module):
    def __init__(self, d, h, mask):
        super().__init__()
        self.attn = nn.MultiheadAttention(d, h)
        self.ln_1 = nn.LayerNorm(d)
        self.mlp = nn.Sequential(OrderedDict([("c_fc", nn.Linear(d, 4 * d)), ("gelu", _QuickGELU()),
                                              ("c_proj", nn.Linear(4 * d, d))]))
        self.ln_2 = nn.LayerNorm(d)
        self.mask = mask

    def forward(self, x):
        y = self.ln_1(x)
        x = x + self.attn(y, y, y, need_weights=False, attn_mask=self.mask[: x.shape[0], : x.shape[0]])[0]
        return x + self.mlp(self.ln_2(x))


class _Transformer(nn.Module):
    def __init__(self, d, layers, h, mask):
        super().__init__()
        self.resblocks = nn.Sequential(*[_Block(d, h, mask) for _ in range(layers)])

    def forward(self, x):
        return self.resblocks(x)


class OpenAIText(nn.Module):
    """OpenAI CLIP's text side (the parameter names of ``clip.model.CLIP``)."""

    def __init__(self, vocab, ctx=77, d=WIDTH, layers=LAYERS, h=HEADS, embed=32):
        super().__init__()
        mask = torch.full((ctx, ctx), float("-inf")).triu_(1)
        self.token_embedding = nn.Embedding(vocab, d)
        self.positional_embedding = nn.Parameter(0.01 * torch.randn(ctx, d))
        self.transformer = _Transformer(d, layers, h, mask)
        self.ln_final = nn.LayerNorm(d)
        self.text_projection = nn.Parameter(d ** -0.5 * torch.randn(d, embed))
        for ln in [self.ln_final] + [m for m in self.modules() if isinstance(m, nn.LayerNorm)]:
            nn.init.normal_(ln.weight, 1.0, 0.1)
            nn.init.normal_(ln.bias, 0.0, 0.1)

    def encode_text(self, text):
        x = self.token_embedding(text) + self.positional_embedding[: text.shape[1]]
        x = self.transformer(x.permute(1, 0, 2)).permute(1, 0, 2)
        x = self.ln_final(x)
        return x[torch.arange(x.shape[0]), text.argmax(-1)] @ self.text_projection


@pytest.fixture(scope="module")
def bpe(tmp_path_factory):
    path = tmp_path_factory.mktemp("bpe") / "bpe_simple_vocab_16e6.txt.gz"
    with gzip.open(path, "wt", encoding="utf-8") as f:
        f.write("\n".join(["#version: 0.2"] + MERGES) + "\n")
    return path


@pytest.fixture(scope="module")
def ref(bpe):
    torch.manual_seed(0)
    vocab = 512 + len(MERGES) + 2
    return OpenAIText(vocab).eval()


def test_tokenizer_from_openai_bpe_file(bpe):
    tok = tokenizer_from_bpe(bpe)
    assert len(tok) == 512 + len(MERGES) + 2
    ids = tok(["The person walks"])["input_ids"][0]
    vocab = tok.get_vocab()
    assert ids == [vocab["<|startoftext|>"], vocab["the</w>"], vocab["person</w>"], vocab["walks</w>"],
                   vocab["<|endoftext|>"]]
    assert vocab["<|endoftext|>"] == len(tok) - 1  # EOT is the largest id: the pooling's argmax finds it
    assert len(_bytes_to_unicode()) == 256


def test_mdm_handling_matches_openai_encode_text(ref, bpe, tmp_path):
    path = tmp_path / "ViT-tiny.pt"
    torch.save(ref.state_dict(), path)
    enc = load_clip_text_encoder(weights=path, tokenizer=bpe)
    assert isinstance(enc, CLIPTextEncoder) and enc.dim == 32 and enc.dtype == torch.float32
    texts = ["the person walks", "the person runs " * 15, ""]
    ids = enc.tokenize(texts)
    sot, eot = len(enc.tokenizer) - 2, len(enc.tokenizer) - 1
    assert ids.shape == (3, 77) and (ids[:, 0] == sot).all()
    assert ids[0, :5].tolist()[-1] == eot and (ids[0, 5:] == 0).all()
    assert (ids[1, 21] == eot) and (ids[1, 22:] == 0).all()  # SOT + 20 tokens + EOT, zero-padded to 77
    assert ids[2, :2].tolist() == [sot, eot]
    got = enc.encode(texts)
    with torch.no_grad():
        want = ref.encode_text(ids)
        # causal attention: the 55 zeros after the 22 tokens change nothing (MDM's padding)
        short = ref.encode_text(ids[:, :22])
    assert got.dtype == torch.float32 and got.shape == (3, 32)
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(got, short, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(enc.encode(["the person walks"]), got[:1])  # cached per prompt


def test_weights_from_the_mdm_checkpoint_and_from_a_transformers_folder(ref, bpe, tmp_path):
    mdm = {"embed_text.weight": torch.zeros(4, 32)}
    mdm |= {"clip_model." + k: v.half() for k, v in ref.state_dict().items()}  # MDM saved CLIP in fp16
    mdm["clip_model.visual.proj"] = torch.zeros(3, 3)
    enc = load_clip_text_encoder(mdm_state=mdm, tokenizer=bpe)
    assert "inside the MDM checkpoint" in enc.source
    with torch.no_grad():
        want = copy.deepcopy(ref).half().float().encode_text(enc.tokenize(["the person walks"]))
    torch.testing.assert_close(enc.encode(["the person walks"]), want, rtol=1e-4, atol=1e-4)
    folder = tmp_path / "hf"
    enc.model.save_pretrained(folder)
    enc.tokenizer.save_pretrained(folder)
    again = load_clip_text_encoder(weights=folder)  # tokenizer from the same folder
    torch.testing.assert_close(again.encode(["the person walks"]), enc.encode(["the person walks"]))


def test_no_weights_is_a_clear_user_error(monkeypatch, tmp_path, bpe):
    monkeypatch.setenv("HOME", str(tmp_path))  # no ~/.cache/clip/ViT-B-32.pt
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))
    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path / "hf" / "hub"))
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.delenv("MIC_SIM_CLIP", raising=False)
    with pytest.raises(UserError, match="no CLIP ViT-B/32 weights found.*ViT-B-32.pt"):
        load_clip_text_encoder(tokenizer=bpe)
    with pytest.raises(UserError, match="neither a Hugging Face CLIP folder"):
        load_clip_text_encoder(weights=tmp_path / "nothing-here")
    torch.save({"something": torch.zeros(1)}, tmp_path / "bad.pt")
    with pytest.raises(UserError, match="not an OpenAI CLIP state dict"):
        load_clip_text_encoder(weights=tmp_path / "bad.pt", tokenizer=bpe)
