"""A HumanML3D folder as a data source (spec MDM-HUMANML3D-REFERENCE §1.2), and a writer of that layout.

The layout (``HumanML3D/`` of EricGuo5513/HumanML3D, what MDM reads as ``dataset/HumanML3D``)::

    ROOT/new_joint_vecs/NAME.npy   (F, 263) float32 raw features
    ROOT/new_joints/NAME.npy       (F, 22, 3) float32 joints (recover_from_ric of the features)
    ROOT/texts/NAME.txt            one line per caption: caption#tok/POS tok/POS ...#start#end
    ROOT/Mean.npy, ROOT/Std.npy    (263,) float32 normalisation statistics
    ROOT/train.txt, val.txt, test.txt (and train_val.txt, all.txt): one NAME per line

``M``-prefixed names are the left-right mirrored copies. A caption whose start = end = 0 describes the
whole clip; any other caption describes the sub-clip of frames int(start·20) .. int(end·20) (exclusive).

:func:`read_split` reads a split the way MDM's ``Text2MotionDatasetV2`` does: the whole clip is one
entry holding its whole-clip captions (if it has any), each timed caption is an entry of its own on
its sub-clip, and every entry must have 40 <= frames < 200 (both bounds are arguments). Names listed
in the split file whose files are missing are skipped and counted, as MDM skips them. Entry ids are
``NAME`` and ``NAME@START-END`` (frame bounds) instead of MDM's random letter prefix, so they are
stable. ``MotionDataset(ROOT, split)`` uses this when ROOT has the layout, so everything that takes
``--data`` (prior training, the evaluator, the tasks' frozen data) takes a HumanML3D folder too.

:func:`write_humanml3d` writes clips in exactly this layout (the tests build their HumanML3D fixture
with it from our own clips; ``mic-sim data export-humanml3d`` does it for a prepared dataset).
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

FPS = 20
SPLIT_FILES = ("train", "val", "test")
# MDM Text2MotionDatasetV2: min_motion_len 40 (24 for KIT), and len(motion) >= 200 is dropped
MIN_FRAMES = 40
MAX_FRAMES_EXCLUSIVE = 200
SOURCE = "humanml3d"

__all__ = [
    "HumanML3DEntry",
    "is_humanml3d_dir",
    "read_split",
    "read_split_names",
    "read_texts",
    "load_humanml3d_stats",
    "write_humanml3d",
    "caption_tokens_table",
    "rough_tokens",
]


@dataclass
class HumanML3DEntry:
    id: str
    name: str  # the file name (without .npy) the entry's frames come from
    start: int  # first frame of the file used
    features: np.ndarray  # (F, 263) float32
    joints: np.ndarray  # (F, 22, 3) float32
    captions: list[str] = field(default_factory=list)
    tokens: list[list[str]] = field(default_factory=list)  # per caption, "word/POS" strings

    @property
    def mirrored(self) -> bool:
        return self.name.startswith("M")

    @property
    def take(self) -> str:
        """The source motion: a clip and its mirror share it."""
        return self.name[1:] if self.mirrored else self.name


def is_humanml3d_dir(path) -> bool:
    """Does ``path`` hold the HumanML3D layout (new_joint_vecs/, texts/ and a split file)?"""
    p = Path(path)
    return (
        (p / "new_joint_vecs").is_dir()
        and (p / "texts").is_dir()
        and any((p / f"{s}.txt").is_file() for s in (*SPLIT_FILES, "all", "train_val"))
    )


def read_split_names(root, split: str) -> list[str]:
    """The names listed in ``ROOT/<split>.txt`` (blank lines skipped)."""
    path = Path(root) / f"{split}.txt"
    if not path.is_file():
        raise FileNotFoundError(f"HumanML3D folder {root}: no split file {path.name}")
    with open(path, encoding="utf-8") as f:
        return [ln.strip() for ln in f if ln.strip()]


def _time(s: str) -> float:
    try:
        v = float(s)
    except ValueError:
        return 0.0
    return 0.0 if math.isnan(v) else v


def read_texts(path) -> list[tuple[str, list[str], float, float]]:
    """``texts/NAME.txt`` -> [(caption, tokens, start_s, end_s)] (NaN times read as 0, as MDM does)."""
    out = []
    with open(path, encoding="utf-8") as f:
        for line in f:
            line = line.strip()
            if not line:
                continue
            parts = line.split("#")
            if len(parts) < 4:
                raise ValueError(f"{path}: line {line!r} is not caption#tokens#start#end")
            caption, toks = parts[0], parts[1]
            out.append((caption, toks.split(" ") if toks else [], _time(parts[2]), _time(parts[3])))
    return out


def read_split(
    root,
    split: str,
    min_frames: int = MIN_FRAMES,
    max_frames: int = MAX_FRAMES_EXCLUSIVE,
    progress: bool = False,
) -> tuple[list[HumanML3DEntry], dict]:
    """The entries of one split (see the module docstring) and a summary of what was skipped."""
    root = Path(root)
    names = read_split_names(root, split)
    entries: list[HumanML3DEntry] = []
    skipped = {"missing_files": 0, "length": 0, "no_caption": 0}
    seen: set[str] = set()
    it = names
    if progress:
        try:
            from tqdm import tqdm

            it = tqdm(names, desc=f"HumanML3D {split}", unit="clip")
        except ImportError:  # pragma: no cover
            pass
    for name in it:
        vec_path = root / "new_joint_vecs" / f"{name}.npy"
        txt_path = root / "texts" / f"{name}.txt"
        if not vec_path.is_file() or not txt_path.is_file():
            skipped["missing_files"] += 1
            continue
        feats = np.load(vec_path).astype(np.float32)
        if feats.ndim != 2 or feats.shape[1] != 263:
            raise ValueError(f"{vec_path}: expected (F, 263) features, got {feats.shape}")
        joints = _joints_for(root, name, feats)
        texts = read_texts(txt_path)
        whole = [(c, t) for c, t, a, b in texts if a == 0.0 and b == 0.0]
        timed = [(c, t, a, b) for c, t, a, b in texts if not (a == 0.0 and b == 0.0)]
        if whole:
            if min_frames <= len(feats) < max_frames:
                entries.append(HumanML3DEntry(name, name, 0, feats, joints, [c for c, _ in whole],
                                              [t for _, t in whole]))
                seen.add(name)
            else:
                skipped["length"] += 1
        elif not timed:
            skipped["no_caption"] += 1
        for c, t, a_s, b_s in timed:
            a, b = int(a_s * FPS), int(b_s * FPS)
            sub = feats[a:b]
            if not min_frames <= len(sub) < max_frames:
                skipped["length"] += 1
                continue
            eid, k = f"{name}@{a}-{b}", 2
            while eid in seen:  # several captions on the same window: one entry each, as in MDM
                eid, k = f"{name}@{a}-{b}.{k}", k + 1
            seen.add(eid)
            entries.append(HumanML3DEntry(eid, name, a, sub, joints[a:b], [c], [t]))
    return entries, {"names": len(names), "entries": len(entries), "skipped": skipped}


def _joints_for(root: Path, name: str, feats: np.ndarray) -> np.ndarray:
    """``new_joints/NAME.npy`` when present and frame-aligned with the features, else recover_from_ric."""
    path = root / "new_joints" / f"{name}.npy"
    if path.is_file():
        j = np.load(path).astype(np.float32)
        if j.shape == (len(feats), 22, 3):
            return j
    from mic_sim.motion.features import decode

    return decode(feats.astype(np.float64)).astype(np.float32)


def load_humanml3d_stats(root):
    """``ROOT/Mean.npy`` and ``ROOT/Std.npy`` as a ``FeatureStats`` (what MDM normalises with)."""
    from mic_sim.errors import UserError
    from mic_sim.motion.stats import FeatureStats

    root = Path(root)
    mean_p, std_p = root / "Mean.npy", root / "Std.npy"
    missing = [p.name for p in (mean_p, std_p) if not p.is_file()]
    if missing:
        raise UserError(f"{root}: no {' / '.join(missing)} (HumanML3D's normalisation statistics)")
    return FeatureStats(np.load(mean_p), np.load(std_p))


def caption_tokens_table(root, splits=("test", "val", "train")) -> dict[str, list[str]]:
    """caption -> its HumanML3D tokens, from every text file of the given splits (first seen wins).

    The T2M evaluator's text encoder reads tokens, not strings; this gives the exact ones for every
    caption that comes from the dataset (e.g. HSI-1's)."""
    root = Path(root)
    table: dict[str, list[str]] = {}
    names: list[str] = []
    for s in splits:
        if (root / f"{s}.txt").is_file():
            names += read_split_names(root, s)
    for name in dict.fromkeys(names):
        p = root / "texts" / f"{name}.txt"
        if p.is_file():
            for caption, toks, _, _ in read_texts(p):
                table.setdefault(caption, toks)
                table.setdefault(caption.strip().lower(), toks)
    return table


# -- writing ----------------------------------------------------------------------------------------

# A rough tagger for the fixtures we write (HumanML3D's tokens come from spaCy, which we do not
# need): lemmatises a plural / third-person "-s" and tags a few closed word classes; anything else is
# a NOUN, or a VERB after a subject. Good enough to give the files the right form; not spaCy's tags.
_CLOSED = {
    "DET": {"a", "an", "the", "his", "her", "their", "its", "this", "that", "some", "another", "both"},
    "ADP": {"in", "on", "at", "to", "with", "from", "over", "under", "into", "of", "around", "across",
            "towards", "toward", "while", "by", "through"},
    "PRON": {"he", "she", "it", "they", "someone", "something", "them", "him"},
    "CCONJ": {"and", "or", "then", "but"},
    "ADV": {"forward", "backward", "back", "slowly", "quickly", "up", "down", "away", "again", "fast"},
    "ADJ": {"left", "right", "both", "big", "small", "high", "low"},
    "AUX": {"is", "are", "was", "be"},
}
_SUBJECTS = {"person", "man", "woman", "someone", "he", "she", "figure", "human", "they"}


def _lemma(word: str) -> str:
    for suffix in ("shes", "ches", "xes", "sses"):
        if word.endswith(suffix):
            return word[:-2]
    if word.endswith("ing") and len(word) > 5:
        return word[:-3]
    if word.endswith("s") and not word.endswith("ss") and len(word) > 3:
        return word[:-1]
    return word


def rough_tokens(caption: str) -> list[str]:
    """``caption`` as HumanML3D-style ``word/POS`` tokens (alphabetic words only, lower case)."""
    words = re.findall(r"[a-z]+", caption.replace("-", "").lower())
    out, after_subject = [], False
    for w in words:
        pos = next((p for p, ws in _CLOSED.items() if w in ws), None)
        lemma = w
        if pos is None:
            pos = "VERB" if after_subject else "NOUN"
            lemma = _lemma(w)
        if pos != "AUX":  # "is walking": the verb may follow an auxiliary
            after_subject = w in _SUBJECTS
        out.append(f"{lemma}/{pos}")
    return out


def _format_time(v: float) -> str:
    return repr(float(v))


def write_humanml3d(
    out_dir,
    splits: dict[str, list[dict]],
    stats=None,
    tokens_fn=rough_tokens,
) -> Path:
    """Write clips in the HumanML3D layout.

    ``splits``: split name -> list of clips, each a dict with ``name`` (file name, e.g. ``"000012"`` or
    ``"M000012"``), ``features`` ``(F, 263)`` raw, and ``texts``: a list of ``caption`` strings (whole
    clip) or ``(caption, start_s, end_s)`` tuples (a sub-clip, seconds). ``new_joints`` is written as
    recover_from_ric of the features (as HumanML3D's own pipeline does); ``Mean.npy`` / ``Std.npy`` are
    ``stats`` or, by default, the train split's statistics with the per-group std (§1.6).
    ``tokens_fn(caption) -> list[str]`` makes the token field (default: :func:`rough_tokens`).
    """
    from mic_sim.motion.features import decode
    from mic_sim.motion.stats import FeatureStats

    out = Path(out_dir)
    for sub in ("new_joint_vecs", "new_joints", "texts"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    names_by_split: dict[str, list[str]] = {}
    written: set[str] = set()
    for split, clips in splits.items():
        names_by_split[split] = []
        for clip in clips:
            name = str(clip["name"])
            if name in written:
                raise ValueError(f"write_humanml3d: clip name {name!r} appears twice")
            written.add(name)
            feats = np.asarray(clip["features"], dtype=np.float32)
            if feats.ndim != 2 or feats.shape[1] != 263:
                raise ValueError(f"write_humanml3d: {name}: features must be (F, 263), got {feats.shape}")
            np.save(out / "new_joint_vecs" / f"{name}.npy", feats)
            np.save(out / "new_joints" / f"{name}.npy", decode(feats.astype(np.float64)).astype(np.float32))
            lines = []
            for t in clip["texts"]:
                caption, a, b = (t, 0.0, 0.0) if isinstance(t, str) else (t[0], float(t[1]), float(t[2]))
                if "#" in caption or "\n" in caption:
                    raise ValueError(f"write_humanml3d: {name}: a caption may not hold '#' or a newline")
                lines.append(f"{caption}#{' '.join(tokens_fn(caption))}#{_format_time(a)}#{_format_time(b)}")
            (out / "texts" / f"{name}.txt").write_text("\n".join(lines) + "\n", encoding="utf-8")
            names_by_split[split].append(name)
    for split, names in names_by_split.items():
        (out / f"{split}.txt").write_text("".join(n + "\n" for n in names), encoding="utf-8")
    train_val = names_by_split.get("train", []) + names_by_split.get("val", [])
    (out / "train_val.txt").write_text("".join(n + "\n" for n in train_val), encoding="utf-8")
    everything = [n for names in names_by_split.values() for n in names]
    (out / "all.txt").write_text("".join(n + "\n" for n in everything), encoding="utf-8")
    if stats is None:
        train = splits.get("train") or [c for clips in splits.values() for c in clips]
        stats = FeatureStats.from_features([np.asarray(c["features"]) for c in train])
    np.save(out / "Mean.npy", np.asarray(stats.mean, np.float32))
    np.save(out / "Std.npy", np.asarray(stats.std, np.float32))
    return out


def export_dataset(data_dir, out_dir, limit: int | None = None) -> Path:
    """A ``mic-sim data prepare`` folder in the HumanML3D layout (``limit``: clips per split).

    Names are six digits in the order of the clips (``M`` + the original's name for a mirrored clip
    whose original is exported too); every caption covers the whole clip; our stats.npz becomes
    Mean.npy / Std.npy."""
    from .dataset import MotionDataset
    from .splits import SPLITS

    data_dir = Path(data_dir)
    splits: dict[str, list[dict]] = {}
    counter = 0
    for split in SPLITS:
        ds = MotionDataset(data_dir, split)
        clips, base = [], {}
        for k in range(len(ds) if limit is None else min(limit, len(ds))):
            c = ds[k]
            key = c.id[:-1] if c.mirrored and c.id.endswith("M") else c.id
            if c.mirrored and key in base:
                name = "M" + base[key]
            else:
                name = f"{counter:06d}"
                counter += 1
                base[key] = name
            clips.append({"name": name, "features": c.features, "texts": list(c.captions)})
        splits[split] = clips
    stats = None
    if (data_dir / "stats.npz").is_file():
        from mic_sim.motion.stats import FeatureStats

        stats = FeatureStats.load(data_dir / "stats.npz")
    return write_humanml3d(out_dir, splits, stats)


def stats_path_fallback(path: str | os.PathLike) -> Path | None:
    """The folder whose Mean.npy / Std.npy stand in for ``path`` = ``ROOT/stats.npz`` (or ``ROOT``) when
    ROOT is a HumanML3D folder without a stats.npz; None otherwise."""
    p = Path(path)
    root = p if p.is_dir() else p.parent
    if p.is_dir() or (p.name == "stats.npz" and not p.exists()):
        if (root / "Mean.npy").is_file() and (root / "Std.npy").is_file():
            return root
    return None
