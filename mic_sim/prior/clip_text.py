"""CLIP ViT-B/32's text tower as the official MDM uses it (spec MDM-HUMANML3D-REFERENCE §2.2).

MDM's handling (``model/mdm.py`` ``encode_text`` for humanml / kit): tokenise with a context of 22 and
truncation, i.e. [SOT] + the first 20 BPE tokens + [EOT], zero-pad to CLIP's 77, run the frozen text
tower (causal attention, so the padding does not change anything before EOT), take the EOT position
(the largest token id) after the final LayerNorm and multiply by the text projection; cast to float32.
MDM runs CLIP in fp16 (``clip.model.convert_weights``); :class:`CLIPTextEncoder` does the same on CUDA
and float32 on a CPU unless ``dtype`` says otherwise.

The network is ``transformers.CLIPTextModelWithProjection`` (the optional extra ``mic-sim[clip]``).
Its weights come from, in this order (:func:`load_clip_text_encoder`):

1. ``weights``: a folder in Hugging Face layout (``config.json`` + ``model.safetensors`` /
   ``pytorch_model.bin``, e.g. a copy of ``openai/clip-vit-base-patch32``), or a ``.pt`` file of OpenAI's
   own checkpoint (``ViT-B-32.pt``, TorchScript or a state dict), converted key by key;
2. the ``clip_model.*`` weights inside an official MDM checkpoint saved before 2022-12-01;
3. ``$MIC_SIM_CLIP`` (a folder or a .pt file as in 1);
4. the OpenAI ``clip`` package's download cache, ``~/.cache/clip/ViT-B-32.pt`` (where MDM's
   ``clip.load`` put it);
5. the Hugging Face cache (``$HF_HOME``) for ``openai/clip-vit-base-patch32``, offline.

The BPE tokenizer (vocab.json + merges.txt) comes from ``tokenizer`` (such a folder, or OpenAI's
``bpe_simple_vocab_16e6.txt.gz``), the weights folder, ``$MIC_SIM_CLIP_TOKENIZER``, the Hugging Face
cache, or the ``bpe_simple_vocab_16e6.txt.gz`` that the ``clip`` / ``open_clip`` packages ship.
Nothing is downloaded; where nothing is found a :class:`mic_sim.errors.UserError` says what was tried.
"""

from __future__ import annotations

import gzip
import importlib.util
import json
import os
import tempfile
from pathlib import Path

import torch

from mic_sim.errors import UserError

__all__ = [
    "CLIPTextEncoder",
    "load_clip_text_encoder",
    "convert_openai_clip_text",
    "tokenizer_from_bpe",
    "HF_REPO",
    "MDM_MAX_TOKENS",
    "CONTEXT_LENGTH",
]

HF_REPO = "openai/clip-vit-base-patch32"
MDM_MAX_TOKENS = 20  # MDM: max_text_len for humanml / kit; context 20 + SOT + EOT = 22
CONTEXT_LENGTH = 77  # CLIP's context; MDM zero-pads the 22 tokens to it
OPENAI_CACHE = Path("~/.cache/clip/ViT-B-32.pt")
BPE_FILE = "bpe_simple_vocab_16e6.txt.gz"
_INSTALL = "pip install 'mic-sim[clip]' (transformers)"


def _transformers():
    try:
        import transformers
    except ImportError as err:
        raise UserError(f"the CLIP text encoder needs the package transformers: {_INSTALL}") from err
    return transformers


class CLIPTextEncoder:
    """``encode(list[str]) -> (B, 512)`` float32 CPU tensor, MDM's CLIP handling (module docstring).

    ``model``: a ``transformers.CLIPTextModelWithProjection``; ``tokenizer``: a CLIP BPE tokenizer
    (``transformers.CLIPTokenizer``). ``source`` says where the weights came from (kept in the prior's
    info)."""

    name = "clip-vit-b32"

    def __init__(self, model, tokenizer, device="cpu", dtype: torch.dtype | None = None,
                 max_tokens: int = MDM_MAX_TOKENS, source: str = ""):
        self.device = torch.device(device)
        self.dtype = dtype or (torch.float16 if self.device.type == "cuda" else torch.float32)
        self.model = model.eval().requires_grad_(False).to(self.device, self.dtype)
        self.tokenizer = tokenizer
        self.max_tokens = int(max_tokens)
        self.context_length = int(model.config.max_position_embeddings)
        if self.max_tokens + 2 > self.context_length:
            raise ValueError(f"{self.max_tokens} tokens + SOT/EOT exceed the context {self.context_length}")
        if len(tokenizer) > model.config.vocab_size:
            raise UserError(f"the CLIP tokenizer has {len(tokenizer)} tokens, the text model's vocabulary "
                            f"{model.config.vocab_size}: they do not belong together")
        self.dim = int(model.config.projection_dim)
        self.source = source
        self._cache: dict[str, torch.Tensor] = {}

    def tokenize(self, texts: list[str]) -> torch.Tensor:
        """(B, 77) token ids: [SOT] + at most ``max_tokens`` BPE tokens + [EOT], then zeros (MDM)."""
        enc = self.tokenizer(list(texts), max_length=self.max_tokens + 2, truncation=True,
                             add_special_tokens=True)
        ids = torch.zeros(len(texts), self.context_length, dtype=torch.long)
        for k, row in enumerate(enc["input_ids"]):
            ids[k, : len(row)] = torch.as_tensor(row, dtype=torch.long)
        return ids

    @torch.no_grad()
    def encode(self, texts: list[str]) -> torch.Tensor:
        from .text import _check_texts

        texts = _check_texts(texts)
        new = sorted({s for s in texts if s not in self._cache})
        for a in range(0, len(new), 256):
            chunk = new[a:a + 256]
            ids = self.tokenize(chunk).to(self.device)
            hidden = self.model.text_model(input_ids=ids).last_hidden_state  # after final_layer_norm
            pooled = hidden[torch.arange(len(chunk), device=self.device), ids.argmax(-1)]  # at EOT
            emb = self.model.text_projection(pooled).float().cpu()
            for s, e in zip(chunk, emb):
                self._cache[s] = e.clone()
        if not texts:
            return torch.zeros(0, self.dim)
        return torch.stack([self._cache[s] for s in texts])


# -- OpenAI's checkpoint -> transformers ------------------------------------------------------------

def _openai_text_keys(sd: dict, prefix: str = "") -> dict:
    """The text tower's entries of an OpenAI CLIP state dict (``prefix`` e.g. ``clip_model.``), unprefixed."""
    names = ("token_embedding.", "positional_embedding", "transformer.", "ln_final.", "text_projection")
    return {k[len(prefix):]: v for k, v in sd.items()
            if k.startswith(prefix) and k[len(prefix):].startswith(names)}


def convert_openai_clip_text(sd: dict, heads: int | None = None):
    """OpenAI CLIP weights (``model.state_dict()`` of ``clip.load``'s model) -> (CLIPTextConfig, HF state
    dict of ``CLIPTextModelWithProjection``). ``heads`` defaults to OpenAI's rule, width // 64."""
    tf = _transformers()
    t = {k: v.float() for k, v in _openai_text_keys(sd).items()}
    try:
        vocab, width = t["token_embedding.weight"].shape
        context = t["positional_embedding"].shape[0]
        proj = t["text_projection"].shape[1]
        inner = t["transformer.resblocks.0.mlp.c_fc.weight"].shape[0]
    except KeyError as err:
        raise UserError(f"not an OpenAI CLIP state dict: no {err}") from None
    layers = 1 + max(int(k.split(".")[2]) for k in t if k.startswith("transformer.resblocks."))
    heads = heads or max(width // 64, 1)
    config = tf.CLIPTextConfig(vocab_size=int(vocab), hidden_size=int(width), intermediate_size=int(inner),
                               num_hidden_layers=layers, num_attention_heads=int(heads),
                               max_position_embeddings=int(context), hidden_act="quick_gelu",
                               projection_dim=int(proj), layer_norm_eps=1e-5,
                               bos_token_id=int(vocab) - 2, eos_token_id=int(vocab) - 1, pad_token_id=0)
    hf = {
        "text_model.embeddings.token_embedding.weight": t["token_embedding.weight"],
        "text_model.embeddings.position_embedding.weight": t["positional_embedding"],
        "text_model.final_layer_norm.weight": t["ln_final.weight"],
        "text_model.final_layer_norm.bias": t["ln_final.bias"],
        "text_projection.weight": t["text_projection"].T.contiguous(),  # OpenAI: x @ P; Linear: x @ W.T
    }
    for i in range(layers):
        o, h = f"transformer.resblocks.{i}.", f"text_model.encoder.layers.{i}."
        for name, part in zip(("q_proj", "k_proj", "v_proj"), t[o + "attn.in_proj_weight"].chunk(3)):
            hf[h + f"self_attn.{name}.weight"] = part.contiguous()
        for name, part in zip(("q_proj", "k_proj", "v_proj"), t[o + "attn.in_proj_bias"].chunk(3)):
            hf[h + f"self_attn.{name}.bias"] = part.contiguous()
        for ours, theirs in (("self_attn.out_proj", "attn.out_proj"), ("layer_norm1", "ln_1"),
                             ("layer_norm2", "ln_2"), ("mlp.fc1", "mlp.c_fc"), ("mlp.fc2", "mlp.c_proj")):
            hf[h + ours + ".weight"] = t[o + theirs + ".weight"]
            hf[h + ours + ".bias"] = t[o + theirs + ".bias"]
    return config, hf


def _model_from_openai(sd: dict, heads: int | None = None):
    tf = _transformers()
    config, hf = convert_openai_clip_text(sd, heads)
    model = tf.CLIPTextModelWithProjection(config)
    missing, unexpected = model.load_state_dict(hf, strict=False)
    missing = [k for k in missing if not k.endswith("position_ids")]
    if missing or unexpected:
        raise UserError(f"OpenAI CLIP weights do not map: missing {missing[:4]}, unexpected {unexpected[:4]}")
    return model


def _read_openai_file(path: Path) -> dict:
    """OpenAI's ``ViT-B-32.pt`` is a TorchScript archive; a plain state dict is accepted too."""
    import warnings

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)  # torch.jit.load: the format OpenAI ships
            return torch.jit.load(str(path), map_location="cpu").state_dict()
    except (RuntimeError, ValueError):
        pass
    try:
        sd = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001 - one line for the user, whatever torch raised
        raise UserError(f"{path}: neither TorchScript nor a state dict ({type(err).__name__})") from None
    if isinstance(sd, dict) and "state_dict" in sd and isinstance(sd["state_dict"], dict):
        sd = sd["state_dict"]
    return sd


# -- tokenizer --------------------------------------------------------------------------------------

def _bytes_to_unicode() -> dict[int, str]:
    """GPT-2 / CLIP byte -> printable character table (the BPE's base alphabet)."""
    bs = [*range(ord("!"), ord("~") + 1), *range(ord("¡"), ord("¬") + 1), *range(ord("®"), 256)]
    cs = bs[:]
    n = 0
    for b in range(256):
        if b not in bs:
            bs.append(b)
            cs.append(256 + n)
            n += 1
    return dict(zip(bs, (chr(c) for c in cs)))


def tokenizer_from_bpe(bpe_path, cache_dir=None):
    """A ``transformers.CLIPTokenizer`` from OpenAI's ``bpe_simple_vocab_16e6.txt.gz`` (the file the
    ``clip`` and ``open_clip`` packages ship), built as OpenAI's ``SimpleTokenizer`` builds its
    vocabulary: 256 byte characters, the same with ``</w>``, one entry per merge, SOT, EOT."""
    tf = _transformers()
    with gzip.open(bpe_path, "rt", encoding="utf-8") as f:
        lines = f.read().split("\n")
    merges = [ln for ln in lines[1: 49152 - 256 - 2 + 1] if ln.strip()]
    base = list(_bytes_to_unicode().values())
    vocab = base + [v + "</w>" for v in base] + ["".join(m.split()) for m in merges]
    vocab += ["<|startoftext|>", "<|endoftext|>"]
    with tempfile.TemporaryDirectory(dir=cache_dir) as tmp:
        ids = {v: i for i, v in enumerate(vocab)}
        (Path(tmp) / "vocab.json").write_text(json.dumps(ids), encoding="utf-8")
        (Path(tmp) / "merges.txt").write_text("#version: 0.2\n" + "\n".join(merges) + "\n", encoding="utf-8")
        return tf.CLIPTokenizer.from_pretrained(tmp, local_files_only=True)


def _usable(tok):
    """A real CLIP BPE tokenizer, or None: transformers 5 builds an EMPTY tokenizer (2 tokens) instead of
    failing when the files are missing."""
    if tok is None or len(tok) <= 512 or tok.convert_tokens_to_ids("<|endoftext|>") != len(tok) - 1:
        return None
    return tok


def _tokenizer_from(path: Path):
    tf = _transformers()
    if path.is_file() and path.name.endswith(".gz"):
        return _usable(tokenizer_from_bpe(path))
    if path.is_dir() and ((path / "tokenizer.json").is_file()
                          or ((path / "vocab.json").is_file() and (path / "merges.txt").is_file())):
        return _usable(tf.CLIPTokenizer.from_pretrained(str(path), local_files_only=True))
    return None


def _package_bpe() -> Path | None:
    """``bpe_simple_vocab_16e6.txt.gz`` inside an installed ``clip`` or ``open_clip`` (not imported)."""
    for pkg in ("clip", "open_clip"):
        try:
            spec = importlib.util.find_spec(pkg)
        except (ImportError, ValueError):
            spec = None
        if spec is not None and spec.origin:
            p = Path(spec.origin).parent / BPE_FILE
            if p.is_file():
                return p
    return None


def _hf_cached(loader):
    try:
        return loader(HF_REPO, local_files_only=True)
    except (OSError, ValueError):
        return None


def _resolve_tokenizer(tokenizer, weights_dir: Path | None, tried: list[str]):
    tf = _transformers()
    for label, cand in (("tokenizer", tokenizer), ("the weights folder", weights_dir),
                        ("$MIC_SIM_CLIP_TOKENIZER", os.environ.get("MIC_SIM_CLIP_TOKENIZER"))):
        if cand:
            p = Path(cand).expanduser()
            tok = _tokenizer_from(p)
            if tok is not None:
                return tok, str(p)
            tried.append(f"{label} {p} (no tokenizer.json / vocab.json + merges.txt, nor a {BPE_FILE})")
    tok = _usable(_hf_cached(tf.CLIPTokenizer.from_pretrained))
    if tok is not None:
        return tok, f"Hugging Face cache ({HF_REPO})"
    tried.append(f"the Hugging Face cache ({HF_REPO}, offline)")
    bpe = _package_bpe()
    if bpe is not None:
        return tokenizer_from_bpe(bpe), str(bpe)
    tried.append(f"the {BPE_FILE} of an installed clip / open_clip package")
    raise UserError("no CLIP tokenizer found; tried " + "; ".join(tried)
                    + ". Pass a folder with vocab.json and merges.txt, or OpenAI's " + BPE_FILE)


def load_clip_text_encoder(weights=None, tokenizer=None, mdm_state: dict | None = None, device="cpu",
                           dtype: torch.dtype | None = None) -> CLIPTextEncoder:
    """CLIP ViT-B/32's text tower with MDM's handling, from local files only (module docstring)."""
    tf = _transformers()
    tried: list[str] = []
    model = source = weights_dir = None
    candidates = [("weights", weights)]
    if mdm_state is not None and any(k.startswith("clip_model.token_embedding") for k in mdm_state):
        candidates.append(("mdm", None))
    candidates += [("$MIC_SIM_CLIP", os.environ.get("MIC_SIM_CLIP")), ("openai-cache", OPENAI_CACHE)]
    for label, cand in candidates:
        if label == "mdm":
            model = _model_from_openai(_openai_text_keys(mdm_state, "clip_model."))
            source = "the clip_model.* weights inside the MDM checkpoint"
            break
        if not cand:
            continue
        p = Path(cand).expanduser()
        if p.is_dir() and (p / "config.json").is_file():
            model = tf.CLIPTextModelWithProjection.from_pretrained(str(p), local_files_only=True)
            source, weights_dir = str(p), p
            break
        if p.is_file():
            model, source = _model_from_openai(_read_openai_file(p)), str(p)
            break
        if label != "openai-cache":
            raise UserError(f"{label} {p}: neither a Hugging Face CLIP folder (config.json) nor a .pt file")
        tried.append(f"the clip package's cache {p}")
    if model is None:
        model = _hf_cached(tf.CLIPTextModelWithProjection.from_pretrained)
        if model is None:
            tried.append(f"the Hugging Face cache ({HF_REPO}, offline)")
            raise UserError("no CLIP ViT-B/32 weights found; tried " + "; ".join(tried) + ". Pass --clip "
                            "PATH (OpenAI's ViT-B-32.pt or a Hugging Face CLIP folder) or set MIC_SIM_CLIP")
        source = f"Hugging Face cache ({HF_REPO})"
    tok, tok_source = _resolve_tokenizer(tokenizer, weights_dir, tried)
    enc = CLIPTextEncoder(model, tok, device=device, dtype=dtype, source=source)
    enc.tokenizer_source = tok_source
    return enc
