"""The T2M text-motion evaluator (Guo et al., CVPR 2022) with the official weights, for the paper's FID,
Diversity, R-precision and matching score (spec MDM-HUMANML3D-REFERENCE §3).

Networks (text-to-motion ``networks/modules.py``; module names are the checkpoint's keys):

* ``MovementConvEncoder(259, 512, 512)``: the normalised features without the 4 foot contacts ->
  Conv1d(4, 2, 1) -> Dropout(0.2) -> LeakyReLU(0.2) -> Conv1d(4, 2, 1) -> Dropout -> LeakyReLU, then a
  per-step Linear: time / 4 (``main.0``, ``main.3``, ``out_net``);
* ``MotionEncoderBiGRUCo(512, 1024, 512)``: Linear -> BiGRU over ``m_len // 4`` steps from a learned
  initial state ``hidden`` [2, 1, 1024] -> concat of the last states -> Linear, LayerNorm, LeakyReLU,
  Linear;
* ``TextEncoderBiGRUCo(300, 15, 512, 512)``: GloVe vector + Linear(15 -> 300) of the POS one-hot ->
  Linear(300, 512) -> BiGRU over the caption's tokens (``sos`` + <= 20 tokens + ``eos``) -> the same head.

:func:`load_t2m_evaluator` reads an evaluator folder (``t2m:DIR``; see :func:`find_t2m_files` for the
layouts it recognises): ``text_mot_match/model/finest.tar`` (keys ``movement_encoder``,
``text_encoder``, ``motion_encoder``), the GloVe files ``our_vab_data.npy`` / ``our_vab_words.pkl`` /
``our_vab_idx.pkl``, and the evaluator's own normalisation ``mean.npy`` / ``std.npy``
(``Comp_v6_KLD01/meta``, MDM's ``dataset/t2m_mean.npy`` / ``t2m_std.npy``), which differ from
HumanML3D's Mean / Std (§1.6): generated motions are de-normalised by the prior and re-normalised
here, as MDM's evaluation does.

Text tokens: the evaluator reads ``word/POS`` tokens, not strings. For a caption of the HumanML3D
folder given as ``data`` its own tokens are used (exact: how MDM evaluates, since generated motions are
evaluated against dataset captions). Otherwise spaCy's ``en_core_web_sm`` when installed (T2M's
``process_text``), else a word table from the same folder's captions, else a rough tagger; the
source of every caption's tokens is counted in ``token_sources`` so a report can say so.

``T2MEvaluator`` has the interface of our own ``TextMotionEvaluator`` (``embed_motion``,
``embed_joints``, ``embed_text``, ``fid_to_reference``), so anything that takes our evaluator takes it;
``load_evaluator("t2m:DIR[,data=HML_DIR]")`` and ``$MIC_SIM_EVALUATOR`` select it. Its FID reference is
the real test split of ``data`` (computed once, on first use).
"""

from __future__ import annotations

import os
import pickle
import re
from collections import Counter
from pathlib import Path

import numpy as np

from mic_sim.errors import UserError

from .t2m import activation_statistics, frechet_distance

__all__ = [
    "POS_ENUMERATOR", "VIP_WORDS", "MAX_TEXT_LEN", "UNIT_LENGTH", "build_t2m_networks", "WordVectorizer",
    "T2MEvaluator", "find_t2m_files", "load_t2m_evaluator", "parse_t2m_spec", "official_state_shapes",
]

UNIT_LENGTH = 4
MAX_TEXT_LEN = 20
FOOT_DIMS = 4
# utils/word_vectorizer.py: 15 classes; words of the VIP lists override spaCy's POS
POS_ENUMERATOR = {"VERB": 0, "NOUN": 1, "DET": 2, "ADP": 3, "NUM": 4, "AUX": 5, "PRON": 6, "ADJ": 7, "ADV": 8,
                  "Loc_VIP": 9, "Body_VIP": 10, "Obj_VIP": 11, "Act_VIP": 12, "Desc_VIP": 13, "OTHER": 14}
VIP_WORDS = {
    "Loc_VIP": ("left", "right", "clockwise", "counterclockwise", "anticlockwise", "forward", "back",
                "backward", "up", "down", "straight", "curve"),
    "Body_VIP": ("arm", "chin", "foot", "feet", "face", "hand", "mouth", "leg", "waist", "eye", "knee",
                 "shoulder", "thigh"),
    "Obj_VIP": ("stair", "dumbbell", "chair", "window", "floor", "car", "ball", "handrail", "baseball",
                "basketball"),
    "Act_VIP": ("walk", "run", "swing", "pick", "bring", "kick", "put", "squat", "throw", "hop", "dance",
                "jump", "turn", "stumble", "dance", "stop", "sit", "lift", "lower", "raise", "wash", "stand",
                "kneel", "stroll", "rub", "bend", "balance", "flap", "jog", "shuffle", "lean", "rotate",
                "spin", "spread", "climb"),
    "Desc_VIP": ("slowly", "carefully", "fast", "careful", "slow", "quickly", "happy", "angry", "sad",
                 "happily", "angrily", "sadly"),
}
# MDM's evaluator_wrapper options for HumanML3D
T2M_DIMS = {"dim_pose": 263, "dim_word": 300, "dim_pos_ohot": len(POS_ENUMERATOR), "dim_text_hidden": 512,
            "dim_coemb_hidden": 512, "dim_motion_hidden": 1024, "dim_movement_enc_hidden": 512,
            "dim_movement_latent": 512}


def _torch():
    import torch

    return torch


def build_t2m_networks(dims: dict | None = None):
    """(movement_encoder, text_encoder, motion_encoder) of the given sizes (default: T2M's)."""
    torch = _torch()
    nn = torch.nn
    d = {**T2M_DIMS, **(dims or {})}

    class MovementConvEncoder(nn.Module):
        def __init__(self, input_size, hidden_size, output_size):
            super().__init__()
            self.main = nn.Sequential(
                nn.Conv1d(input_size, hidden_size, 4, 2, 1), nn.Dropout(0.2), nn.LeakyReLU(0.2),
                nn.Conv1d(hidden_size, output_size, 4, 2, 1), nn.Dropout(0.2), nn.LeakyReLU(0.2))
            self.out_net = nn.Linear(output_size, output_size)

        def forward(self, x):  # (B, T, 259) -> (B, T // 4, out)
            return self.out_net(self.main(x.permute(0, 2, 1)).permute(0, 2, 1))

    class _BiGRUCo(nn.Module):
        def __init__(self, input_size, hidden_size, output_size):
            super().__init__()
            self.input_emb = nn.Linear(input_size, hidden_size)
            self.gru = nn.GRU(hidden_size, hidden_size, batch_first=True, bidirectional=True)
            self.output_net = nn.Sequential(nn.Linear(hidden_size * 2, hidden_size),
                                            nn.LayerNorm(hidden_size), nn.LeakyReLU(0.2),
                                            nn.Linear(hidden_size, output_size))
            self.hidden = nn.Parameter(torch.randn((2, 1, hidden_size)))

        def _run(self, emb, lengths):
            packed = nn.utils.rnn.pack_padded_sequence(emb, lengths.cpu(), batch_first=True,
                                                       enforce_sorted=False)
            _, last = self.gru(packed, self.hidden.repeat(1, emb.shape[0], 1).contiguous())
            return self.output_net(torch.cat([last[0], last[1]], dim=-1))

    class MotionEncoderBiGRUCo(_BiGRUCo):
        def forward(self, movements, lengths):  # lengths in movement steps (m_len // 4)
            return self._run(self.input_emb(movements), lengths)

    class TextEncoderBiGRUCo(_BiGRUCo):
        def __init__(self, word_size, pos_size, hidden_size, output_size):
            super().__init__(word_size, hidden_size, output_size)
            self.pos_emb = nn.Linear(pos_size, word_size)

        def forward(self, word_embs, pos_onehot, cap_lens):
            return self._run(self.input_emb(word_embs + self.pos_emb(pos_onehot)), cap_lens)

    movement = MovementConvEncoder(d["dim_pose"] - FOOT_DIMS, d["dim_movement_enc_hidden"],
                                   d["dim_movement_latent"])
    text = TextEncoderBiGRUCo(d["dim_word"], d["dim_pos_ohot"], d["dim_text_hidden"], d["dim_coemb_hidden"])
    motion = MotionEncoderBiGRUCo(d["dim_movement_latent"], d["dim_motion_hidden"], d["dim_coemb_hidden"])
    return movement, text, motion


def official_state_shapes(dims: dict | None = None) -> dict[str, dict[str, tuple]]:
    """The shapes of ``finest.tar``'s three state dicts, from the architecture (no allocation)."""
    torch = _torch()
    with torch.device("meta"):
        nets = build_t2m_networks(dims)
    return {name: {k: tuple(v.shape) for k, v in net.state_dict().items()}
            for name, net in zip(("movement_encoder", "text_encoder", "motion_encoder"), nets)}


def _dims_from_state(ck: dict) -> dict:
    """Network sizes read from the checkpoint's shapes (the official ones are T2M_DIMS)."""
    mv, tx, mo = ck["movement_encoder"], ck["text_encoder"], ck["motion_encoder"]
    return {"dim_pose": int(mv["main.0.weight"].shape[1]) + FOOT_DIMS,
            "dim_movement_enc_hidden": int(mv["main.0.weight"].shape[0]),
            "dim_movement_latent": int(mv["main.3.weight"].shape[0]),
            "dim_word": int(tx["pos_emb.weight"].shape[0]),
            "dim_pos_ohot": int(tx["pos_emb.weight"].shape[1]),
            "dim_text_hidden": int(tx["input_emb.weight"].shape[0]),
            "dim_coemb_hidden": int(tx["output_net.3.weight"].shape[0]),
            "dim_motion_hidden": int(mo["input_emb.weight"].shape[0])}


# -- GloVe ------------------------------------------------------------------------------------------

class _SafeUnpickler(pickle.Unpickler):
    """The vocabulary pickles hold a list of words and a dict word -> index: builtins and numpy scalars
    only; anything else (code) is refused."""

    _ALLOWED = {("numpy", "dtype"), ("numpy.core.multiarray", "scalar"), ("numpy._core.multiarray", "scalar"),
                ("numpy", "int64"), ("numpy", "int32")}

    def find_class(self, module, name):
        if (module, name) in self._ALLOWED:
            return super().find_class(module, name)
        if module == "builtins" and name in ("list", "dict", "str", "int", "tuple", "set", "frozenset"):
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"refusing to load {module}.{name} from a vocabulary pickle")


def _load_pickle(path: Path):
    with open(path, "rb") as f:
        try:
            return _SafeUnpickler(f).load()
        except pickle.UnpicklingError as err:
            raise UserError(f"{path}: {err}") from None


class WordVectorizer:
    """T2M's ``WordVectorizer``: ``vec["walk/VERB"] -> (300-d GloVe vector, 15-d POS one-hot)``.

    A word in a VIP list takes that class instead of its POS; a word without a vector takes ``unk``'s
    vector and the class OTHER."""

    def __init__(self, vectors: np.ndarray, words, word2idx: dict):
        self.vectors = np.asarray(vectors, dtype=np.float32)
        self.word2vec = {w: self.vectors[int(word2idx[w])] for w in words}
        if "unk" not in self.word2vec:
            raise UserError("GloVe vocabulary has no 'unk' entry (T2M's unknown-word vector)")
        self.vip = {w: k for k, ws in VIP_WORDS.items() for w in ws}

    @classmethod
    def load(cls, glove_dir, prefix: str = "our_vab") -> WordVectorizer:
        g = Path(glove_dir)
        paths = [g / f"{prefix}_data.npy", g / f"{prefix}_words.pkl", g / f"{prefix}_idx.pkl"]
        missing = [p.name for p in paths if not p.is_file()]
        if missing:
            raise UserError(f"{g}: no {', '.join(missing)} (T2M's GloVe files)")
        return cls(np.load(paths[0]), _load_pickle(paths[1]), _load_pickle(paths[2]))

    @property
    def dim(self) -> int:
        return int(self.vectors.shape[1])

    def _pos(self, pos: str) -> np.ndarray:
        v = np.zeros(len(POS_ENUMERATOR), dtype=np.float32)
        v[POS_ENUMERATOR.get(pos, POS_ENUMERATOR["OTHER"])] = 1.0
        return v

    def __getitem__(self, token: str) -> tuple[np.ndarray, np.ndarray]:
        word, _, pos = token.rpartition("/")
        if not word:
            word, pos = pos, "OTHER"
        if word in self.word2vec:
            return self.word2vec[word], self._pos(self.vip.get(word, pos))
        return self.word2vec["unk"], self._pos("OTHER")

    def encode_tokens(self, tokens: list[str], max_text_len: int = MAX_TEXT_LEN):
        """(word_embs (22, 300), pos_onehot (22, 15), sent_len): T2M's ``sos`` + tokens[:20] + ``eos``,
        padded with ``unk/OTHER`` (``Text2MotionDatasetV2.__getitem__``)."""
        toks = ["sos/OTHER"] + list(tokens)[:max_text_len] + ["eos/OTHER"]
        sent_len = len(toks)
        toks += ["unk/OTHER"] * (max_text_len + 2 - sent_len)
        pairs = [self[t] for t in toks]
        return np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs]), sent_len


# -- tokens for free text ---------------------------------------------------------------------------

def _spacy_tokens():
    """T2M's ``process_text`` on spaCy's en_core_web_sm, or None when spaCy / the model is missing."""
    try:
        import spacy

        nlp = spacy.load("en_core_web_sm")
    except (ImportError, OSError):
        return None

    def tokens(sentence: str) -> list[str]:
        out = []
        for tok in nlp(sentence.replace("-", "")):
            word = tok.text
            if not word.isalpha():
                continue
            lemma = tok.lemma_ if tok.pos_ in ("NOUN", "VERB") and word != "left" else word
            out.append(f"{lemma.lower()}/{tok.pos_}")
        return out

    return tokens


def _word_table(captions_tokens: dict[str, list[str]]) -> dict[str, str]:
    """surface word -> its most frequent token in the HumanML3D captions (where words and tokens align)."""
    counts: dict[str, Counter] = {}
    for caption, toks in captions_tokens.items():
        words = re.findall(r"[A-Za-z]+", caption.replace("-", ""))
        if len(words) == len(toks):
            for w, t in zip(words, toks):
                counts.setdefault(w.lower(), Counter())[t] += 1
    return {w: c.most_common(1)[0][0] for w, c in counts.items()}


class T2MEvaluator:
    """Motion and text embeddings of the T2M evaluator (module docstring); numpy in, numpy out."""

    kind = "t2m"
    label = "T2M evaluator (Guo et al. 2022, official text_mot_match weights)"

    def __init__(self, movement_encoder, text_encoder, motion_encoder, words: WordVectorizer, mean, std,
                 data_dir=None, meta: dict | None = None, device="cpu"):
        torch = _torch()
        self.device = torch.device(device)
        self.movement_encoder = movement_encoder.eval().to(self.device)
        self.text_encoder = text_encoder.eval().to(self.device)
        self.motion_encoder = motion_encoder.eval().to(self.device)
        self.words = words
        self.mean = np.asarray(mean, dtype=np.float32).reshape(-1)
        self.std = np.asarray(std, dtype=np.float32).reshape(-1)
        if self.mean.shape != (263,) or self.std.shape != (263,) or (self.std <= 0).any():
            raise UserError("T2M evaluator mean / std must be positive (263,) vectors")
        self.data_dir = Path(data_dir) if data_dir is not None else None
        self.meta = dict(meta or {})
        self.config = {"evaluator": "t2m", "unit_length": UNIT_LENGTH, "max_text_len": MAX_TEXT_LEN}
        self.token_sources: Counter = Counter()
        self.reference_stats: dict = {}
        self._table: dict[str, list[str]] | None = None
        self._words_table: dict[str, str] | None = None
        self._spacy = None
        self._spacy_tried = False

    # -- motion ---------------------------------------------------------------------------------
    def embed_motion(self, features, lengths=None, batch_size: int = 256) -> np.ndarray:
        """Raw features ``(N, F, 263)`` zero-padded, ``lengths (N,)`` rows -> ``(N, 512)``.

        Normalised with the evaluator's mean / std, zero past each length, foot contacts dropped; the
        motion GRU runs over ``length // 4`` movement steps (MDM's ``get_co_embeddings``)."""
        torch = _torch()
        f = np.asarray(features, dtype=np.float32)
        if f.ndim != 3 or f.shape[-1] != 263:
            raise ValueError(f"embed_motion: expected (N, F, 263) raw features, got {f.shape}")
        lens = np.full(len(f), f.shape[1]) if lengths is None else np.asarray(lengths, dtype=np.int64)
        if lens.shape != (len(f),) or lens.min() < UNIT_LENGTH or lens.max() > f.shape[1]:
            raise ValueError(f"embed_motion: lengths must be in {UNIT_LENGTH}..{f.shape[1]}")
        if not np.isfinite(f).all():
            raise ValueError("embed_motion: features are not finite")
        x = (f - self.mean) / self.std
        x[np.arange(f.shape[1])[None, :] >= lens[:, None]] = 0.0  # MDM pads with 0 after normalising
        out = []
        with torch.no_grad():
            for a in range(0, len(x), batch_size):
                xb = torch.from_numpy(x[a:a + batch_size, :, : 263 - FOOT_DIMS]).to(self.device)
                mov = self.movement_encoder(xb)
                steps = torch.as_tensor(lens[a:a + batch_size] // UNIT_LENGTH).clamp(1, mov.shape[1])
                out.append(self.motion_encoder(mov, steps).cpu().numpy())
        return np.concatenate(out).astype(np.float64)

    def embed_joints(self, joints, lengths=None) -> np.ndarray:
        """Joints ``(N, T, 22, 3)``: the first L frames encoded to L-1 feature rows, then embedded."""
        from ..motion.features import encode

        j = np.asarray(joints, dtype=np.float64)
        lens = np.full(len(j), j.shape[1]) if lengths is None else np.asarray(lengths, dtype=np.int64)
        f = np.zeros((len(j), j.shape[1] - 1, 263), dtype=np.float32)
        for i, n in enumerate(lens):
            f[i, : n - 1] = encode(j[i, :n])
        return self.embed_motion(f, lens - 1)

    # -- text -----------------------------------------------------------------------------------
    def _caption_table(self) -> dict[str, list[str]]:
        if self._table is None:
            self._table = {}
            if self.data_dir is not None:
                from ..data.humanml3d import caption_tokens_table, is_humanml3d_dir

                if is_humanml3d_dir(self.data_dir):
                    self._table = caption_tokens_table(self.data_dir)
        return self._table

    def tokens_for(self, text: str) -> list[str]:
        """``word/POS`` tokens of a caption (module docstring); counts the source in token_sources."""
        table = self._caption_table()
        for key in (text, text.strip().lower()):
            if key in table:
                self.token_sources["humanml3d"] += 1
                return list(table[key])
        if not self._spacy_tried:
            self._spacy, self._spacy_tried = _spacy_tokens(), True
        if self._spacy is not None:
            self.token_sources["spacy"] += 1
            return self._spacy(text)
        from ..data.humanml3d import rough_tokens

        if self._words_table is None:
            self._words_table = _word_table(table)
        if self._words_table:
            self.token_sources["word-table"] += 1
            words = re.findall(r"[a-z]+", text.replace("-", "").lower())
            rough = rough_tokens(text)
            return [self._words_table.get(w, r) for w, r in zip(words, rough)]
        self.token_sources["rough"] += 1
        return rough_tokens(text)

    def embed_tokens(self, token_lists: list[list[str]]) -> np.ndarray:
        """HumanML3D token lists -> ``(N, 512)`` text embeddings."""
        torch = _torch()
        if not token_lists:
            return np.zeros((0, T2M_DIMS["dim_coemb_hidden"]))
        enc = [self.words.encode_tokens(t) for t in token_lists]
        we = torch.from_numpy(np.stack([e[0] for e in enc])).to(self.device)
        po = torch.from_numpy(np.stack([e[1] for e in enc])).to(self.device)
        cl = torch.as_tensor([e[2] for e in enc])
        with torch.no_grad():
            return self.text_encoder(we, po, cl).cpu().numpy().astype(np.float64)

    def embed_text(self, texts: list[str]) -> np.ndarray:
        return self.embed_tokens([self.tokens_for(t) for t in texts])

    # -- FID reference --------------------------------------------------------------------------
    def fid_to_reference(self, emb, split: str = "test") -> float:
        """FID of embeddings ``(N, 512)`` against the real ``split`` of ``data`` (computed once)."""
        if split not in self.reference_stats:
            if self.data_dir is None:
                raise UserError("the T2M evaluator's FID needs the real motions: t2m:DIR,data=HML_DIR")
            self.reference_stats[split] = activation_statistics(self.embed_dataset(self.data_dir, split))
        mu, cov = self.reference_stats[split]
        return frechet_distance(*activation_statistics(emb), mu, cov)

    def embed_dataset(self, data_dir, split: str = "test", max_len: int = 196) -> np.ndarray:
        """Every clip of a split, at its length (rounded down to a multiple of 4, as T2M's loader)."""
        from ..data.dataset import MotionDataset

        ds = MotionDataset(data_dir, split)
        feats, lens = ds.padded_features(max_len)
        return self.embed_motion(feats, np.maximum(lens // UNIT_LENGTH * UNIT_LENGTH, UNIT_LENGTH))

    def describe(self) -> str:
        src = ", ".join(f"{k} {v}" for k, v in sorted(self.token_sources.items())) or "none yet"
        return f"{self.label}; caption tokens from: {src}"


# -- files ------------------------------------------------------------------------------------------

def parse_t2m_spec(spec: str) -> tuple[Path, Path | None]:
    """``"t2m:DIR[,data=HML_DIR]"`` -> (DIR, HML_DIR or None)."""
    if not spec.startswith("t2m:"):
        raise ValueError(f"not a T2M evaluator id: {spec!r}")
    body, _, data = spec[4:].partition(",data=")
    if not body:
        raise UserError(f"evaluator {spec!r}: no folder after 't2m:'")
    return Path(body).expanduser(), (Path(data).expanduser() if data else None)


def _first(cands) -> Path | None:
    return next((p for p in cands if p.is_file()), None)


def find_t2m_files(root) -> dict[str, Path]:
    """The evaluator's files under ``root``: MDM's checkout layout (``t2m/`` and ``glove/`` side by side,
    ``dataset/t2m_mean.npy``), T2M's ``checkpoints/t2m`` folder, or everything in one folder."""
    r = Path(root)
    if not r.is_dir():
        raise UserError(f"t2m:{r}: no such folder")
    bases = [r, r / "t2m", r / "checkpoints" / "t2m", r.parent]
    ckpt = _first([b / "text_mot_match" / "model" / "finest.tar" for b in bases] + [r / "finest.tar"])
    glove = next((g for g in [r / "glove", r.parent / "glove", r]
                  if (g / "our_vab_data.npy").is_file()), None)
    mean = std = None
    for m, s in ([(b / "Comp_v6_KLD01" / "meta" / "mean.npy", b / "Comp_v6_KLD01" / "meta" / "std.npy")
                  for b in bases]
                 + [(b / "meta" / "mean.npy", b / "meta" / "std.npy") for b in bases]
                 + [(b / "t2m_mean.npy", b / "t2m_std.npy")
                    for b in (r, r / "dataset", r.parent / "dataset")]):
        if m.is_file() and s.is_file():
            mean, std = m, s
            break
    missing = [name for name, v in (("text_mot_match/model/finest.tar", ckpt),
                                    ("glove/our_vab_data.npy (+ our_vab_words.pkl, our_vab_idx.pkl)", glove),
                                    ("Comp_v6_KLD01/meta/mean.npy + std.npy (or dataset/t2m_mean.npy + "
                                     "t2m_std.npy)", mean)) if v is None]
    if missing:
        raise UserError(f"t2m:{r}: not found: {'; '.join(missing)}")
    return {"checkpoint": ckpt, "glove": glove, "mean": mean, "std": std}


def _read_checkpoint(path: Path) -> dict:
    torch = _torch()
    trust = os.environ.get("MIC_SIM_TRUST_CHECKPOINTS") == "1"
    try:
        ck = torch.load(path, map_location="cpu", weights_only=not trust)
    except Exception as err:  # noqa: BLE001 - one line for the user, whatever torch raised
        raise UserError(f"{path}: not loadable as a tensors-only checkpoint ({type(err).__name__}); if you "
                        "trust the file, MIC_SIM_TRUST_CHECKPOINTS=1 loads it with full unpickling") from None
    missing = [k for k in ("movement_encoder", "text_encoder", "motion_encoder") if k not in ck]
    if missing:
        raise UserError(f"{path}: not T2M's text_mot_match checkpoint (no {', '.join(missing)})")
    return ck


def load_t2m_evaluator(spec_or_dir, data_dir=None, device="cpu") -> T2MEvaluator:
    """The official T2M evaluator from ``t2m:DIR[,data=HML_DIR]`` or a folder (see module docstring)."""
    spec = os.fspath(spec_or_dir)
    root, data = parse_t2m_spec(spec) if spec.startswith("t2m:") else (Path(spec), None)
    data = Path(data_dir) if data_dir is not None else data
    files = find_t2m_files(root)
    ck = _read_checkpoint(files["checkpoint"])
    dims = _dims_from_state(ck)
    nets = build_t2m_networks(dims)
    for name, net in zip(("movement_encoder", "text_encoder", "motion_encoder"), nets):
        try:
            net.load_state_dict({k: v.float() for k, v in ck[name].items()})
        except RuntimeError as err:
            raise UserError(f"{files['checkpoint']}: {name} does not fit T2M's network: "
                            f"{str(err).splitlines()[0]}") from None
    words = WordVectorizer.load(files["glove"])
    if words.dim != dims["dim_word"]:
        raise UserError(f"GloVe vectors are {words.dim}-d, the text encoder expects {dims['dim_word']}")
    meta = {"evaluator": "t2m", "checkpoint": files["checkpoint"].name, "epoch": ck.get("epoch"),
            "iter": ck.get("iter"), "dims": dims, "data": None if data is None else data.name}
    return T2MEvaluator(*nets, words, np.load(files["mean"]), np.load(files["std"]), data_dir=data, meta=meta,
                        device=device)
