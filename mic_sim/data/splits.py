"""Deterministic train/val/test split by source take (all windows and mirrors of a take share a split)."""

from __future__ import annotations

import hashlib

SPLITS = ("train", "val", "test")

# Sources whose every take goes to train: lowmotion (SOURCES.md §6) has 8 usable takes, under a minute,
# too few to hold any out, and keeping it out of val / test leaves those splits (and the frozen task data
# drawn from test) exactly as they were before it was added.
TRAIN_ONLY_SOURCES = ("lowmotion",)


def split_of(take: str, fractions: tuple[float, float, float] = (0.8, 0.1, 0.1), salt: str = "") -> str:
    """Split of a take id from the SHA-1 of ``salt + take``: a fixed, platform-independent assignment."""
    if abs(sum(fractions) - 1.0) > 1e-9 or min(fractions) < 0:
        raise ValueError(f"split fractions must be >= 0 and sum to 1, got {fractions}")
    h = int.from_bytes(hashlib.sha1((salt + take).encode("utf-8")).digest()[:8], "big") / 2.0**64
    if h < fractions[0]:
        return "train"
    if h < fractions[0] + fractions[1]:
        return "val"
    return "test"


def split_for(source: str, take: str) -> str:
    """``split_of(take)``, except that every take of a ``TRAIN_ONLY_SOURCES`` source is in train."""
    return "train" if source in TRAIN_ONLY_SOURCES else split_of(take)
