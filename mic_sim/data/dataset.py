"""``MotionDataset(DATA_DIR, split)``: the clips of one split of a ``mic-sim data prepare`` folder, or of
a HumanML3D folder (``new_joint_vecs/``, ``texts/``, ``Mean.npy`` / ``Std.npy``, split files; see
``mic_sim.data.humanml3d``)."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .splits import SPLITS


@dataclass
class Clip:
    id: str
    joints: np.ndarray  # (T, 22, 3) float32, canonical, 20 fps
    features: np.ndarray  # (T-1, 263) float32, raw (not normalised)
    captions: list[str]
    source: str
    take: str
    mirrored: bool
    # HumanML3D's "word/POS" tokens per caption (the T2M evaluator reads them); None for our own data
    tokens: list[list[str]] | None = None

    @property
    def length(self) -> int:
        """Feature rows (HumanML3D ``m_length``)."""
        return int(self.features.shape[0])


class MotionDataset:
    """Clips of one split; ``features`` / ``feat_offsets`` / ``lengths`` give all features at once.

    ``layout`` is ``"mic-sim"`` (``DATA_DIR/<split>.npz``) or ``"humanml3d"``. A HumanML3D clip's joints
    have as many frames as its features (HumanML3D's new_joints), ours one more; ``tokens`` holds the
    HumanML3D tokens per clip (None for our layout). ``min_frames`` / ``max_frames`` (HumanML3D only)
    are MDM's loader filter: 40 <= frames < 200.
    """

    def __init__(self, data_dir: str | os.PathLike | None = None, split: str = "train",
                 min_frames: int = 40, max_frames: int = 200, progress: bool = False):
        if data_dir is None:
            data_dir = os.environ.get("MIC_SIM_DATA")
            if not data_dir:
                raise ValueError("MotionDataset: pass data_dir or set MIC_SIM_DATA")
        if split not in SPLITS:
            raise ValueError(f"MotionDataset: split must be one of {SPLITS}, got {split!r}")
        self.data_dir = Path(data_dir)
        self.split = split
        path = self.data_dir / f"{split}.npz"
        self.tokens: list[list[list[str]]] | None = None
        self.layout = "mic-sim"
        if not path.is_file():
            from .humanml3d import is_humanml3d_dir

            if is_humanml3d_dir(self.data_dir):
                self._load_humanml3d(min_frames, max_frames, progress)
                return
            raise FileNotFoundError(f"MotionDataset: {path} not found (run `mic-sim data prepare`, or "
                                    "pass a HumanML3D folder: new_joint_vecs/, texts/, <split>.txt)")
        with np.load(path) as z:
            self.joints = z["joints"]  # (sum_T, 22, 3)
            self.features = z["features"]  # (sum_F, 263)
            self.offsets = z["offsets"]
            self.feat_offsets = z["feat_offsets"]
            self.ids = [str(s) for s in z["ids"]]
            self.mirrored = z["mirrored"].astype(bool)
            self.sources = [str(s) for s in z["sources"]]
            self.takes = [str(s) for s in z["takes"]]
        self.lengths = np.diff(self.feat_offsets)
        caps: dict[str, list[str]] = {}
        cap_path = self.data_dir / "captions.jsonl"
        if cap_path.is_file():
            with open(cap_path, encoding="utf-8") as f:
                for line in f:
                    rec = json.loads(line)
                    if rec.get("split") == split:
                        caps[rec["id"]] = list(rec["captions"])
        missing = [i for i in self.ids if i not in caps]
        if missing:
            raise ValueError(f"MotionDataset: {len(missing)} clips of {split} have no captions "
                             f"(e.g. {missing[0]})")
        self.captions = [caps[i] for i in self.ids]
        self._index = {cid: k for k, cid in enumerate(self.ids)}

    def _load_humanml3d(self, min_frames: int, max_frames: int, progress: bool) -> None:
        from .humanml3d import SOURCE, read_split

        entries, self.summary = read_split(self.data_dir, self.split, min_frames, max_frames, progress)
        self.layout = "humanml3d"
        lf = np.array([len(e.features) for e in entries], dtype=np.int64)
        lj = np.array([len(e.joints) for e in entries], dtype=np.int64)
        self.feat_offsets = np.concatenate([[0], np.cumsum(lf)]).astype(np.int64)
        self.offsets = np.concatenate([[0], np.cumsum(lj)]).astype(np.int64)
        self.features = (np.concatenate([e.features for e in entries]) if entries
                         else np.zeros((0, 263), np.float32))
        self.joints = (np.concatenate([e.joints for e in entries]) if entries
                       else np.zeros((0, 22, 3), np.float32))
        self.ids = [e.id for e in entries]
        self.mirrored = np.array([e.mirrored for e in entries], dtype=bool)
        self.sources = [SOURCE] * len(entries)
        self.takes = [e.take for e in entries]
        self.captions = [list(e.captions) for e in entries]
        self.tokens = [list(e.tokens) for e in entries]
        self.lengths = lf
        self._index = {cid: k for k, cid in enumerate(self.ids)}

    def __len__(self) -> int:
        return len(self.ids)

    def __getitem__(self, k: int | str) -> Clip:
        if isinstance(k, str):
            k = self._index[k]
        if not -len(self) <= k < len(self):
            raise IndexError(k)
        k %= len(self)
        j = self.joints[self.offsets[k]: self.offsets[k + 1]]
        f = self.features[self.feat_offsets[k]: self.feat_offsets[k + 1]]
        return Clip(self.ids[k], j, f, self.captions[k], self.sources[k], self.takes[k],
                    bool(self.mirrored[k]), None if self.tokens is None else self.tokens[k])

    def __iter__(self):
        for k in range(len(self)):
            yield self[k]

    def feature_list(self) -> list[np.ndarray]:
        """Per-clip feature views ``(F_i, 263)`` (no copies)."""
        return [self.features[a:b] for a, b in zip(self.feat_offsets[:-1], self.feat_offsets[1:])]

    def padded_features(self, max_len: int = 196) -> tuple[np.ndarray, np.ndarray]:
        """All clips as ``(N, max_len, 263)`` zero-padded float32 and ``lengths (N,)`` (<= max_len)."""
        n = len(self)
        out = np.zeros((n, max_len, self.features.shape[1]), dtype=np.float32)
        lengths = np.minimum(self.lengths, max_len)
        for k in range(n):
            a = self.feat_offsets[k]
            out[k, : lengths[k]] = self.features[a: a + lengths[k]]
        return out, lengths
