"""Reading the mocap archives: streaming members, classifying them by path, loading SMPL-22 joints.

The mocap folder may hold the ``.tar.xz`` archives (streamed member by member, one pass each, never
extracted as a whole) and/or extracted folders (``bandai/``, ``cmu/``, ``hdm05/``, ``lowmotion/``); the path
is an argument.
"""

from __future__ import annotations

import csv
import io
import lzma
import os
import re
import tarfile
import zlib
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from .asfamc import read_asf_amc
from .bvh import bvh_forward_kinematics, parse_bvh
from .deepmimic import read_deepmimic
from .rigs import RIG_UNITS, detect_rig, map_to_smpl

# CMU przestr 16_01 / 16_02 declare 1/30 s but are 120 fps (SOURCES.md §2.1). lowmotion CMU 77_14 declares
# 1/120 s, but `CMU data.csv` lists subject 77 at 60 fps, and at 120 fps its "careful creeping" would take
# 4 steps/s at 1.05 m/s (feet at 4.1 m/s, p95); at 60 fps: 2 steps/s at 0.53 m/s, a creeping walk.
FPS_OVERRIDES = {("przestr", "16_01"): 120.0, ("przestr", "16_02"): 120.0, ("lowmotion-cmu", "77_14"): 60.0}

# The crawl / duck / get-up archive (SOURCES.md §6): its own source name, whatever the sub-folder.
LOWMOTION = "lowmotion"
DEEPMIMIC_CHARACTER = "humanoid3d_character"

_BANDAI_RE = re.compile(r"(dataset-\d)_(.+)_([^_]+)_(\d+)$")
_HDM_RE = re.compile(r"HDM_([a-z]+)_(.+)_(\d+)_(\d+)$")


def iter_archive(path: str | os.PathLike) -> Iterator[tuple[str, bytes]]:
    """Yield ``(member name, bytes)`` of the regular files of a tar archive, streaming (mode ``r|*``)."""
    with tarfile.open(path, mode="r|*") as tar:
        for member in tar:
            if not member.isfile():
                continue
            f = tar.extractfile(member)
            if f is None:
                continue
            yield member.name, f.read()


def iter_folder(path: str | os.PathLike, prefix: str = "") -> Iterator[tuple[str, bytes]]:
    """Yield ``(relative name, bytes)`` of every file below ``path`` in sorted order."""
    root = Path(path)
    for p in sorted(root.rglob("*")):
        if p.is_file():
            yield prefix + p.relative_to(root).as_posix(), p.read_bytes()


def iter_mocap(mocap_dir: str | os.PathLike, errors: list[dict] | None = None) -> Iterator[tuple[str, bytes]]:
    """All members of all archives (``*.tar.xz``, ``*.tar.gz``, ``*.tar``) and subfolders of ``mocap_dir``.

    A member path seen twice (an archive and its extracted folder) is yielded once. An unreadable or
    truncated archive is recorded in ``errors`` (``{"file", "source", "reason"}``) after the members read
    so far; the other archives are still read.
    """
    root = Path(mocap_dir)
    if not root.is_dir():
        raise FileNotFoundError(f"mocap folder not found: {root}")
    seen: set[str] = set()
    for p in sorted(root.iterdir()):
        if p.is_dir():
            it = iter_folder(p, prefix=p.name + "/")
        elif p.name.endswith((".tar.xz", ".tar.gz", ".tar", ".tgz", ".txz")):
            it = iter_archive(p)
        else:
            continue
        try:
            for name, data in it:
                if name in seen:
                    continue
                seen.add(name)
                yield name, data
        except (tarfile.TarError, OSError, EOFError, lzma.LZMAError, zlib.error) as err:
            if errors is None:
                raise
            errors.append({"file": p.name, "source": "archive", "reason": f"{type(err).__name__}: {err}"})


def classify(name: str) -> dict | None:
    """What a member is, from its path; None for files the build does not use."""
    parts = name.split("/")
    base = parts[-1]
    stem, ext = os.path.splitext(base)
    ext = ext.lower()
    top = parts[0]
    if ext == ".csv" and base == "CMU data.csv":
        return {"kind": "cmu_csv"}
    if top == LOWMOTION and len(parts) >= 3:
        return _classify_lowmotion(parts, stem, ext)
    if ext == ".asf":
        return {"kind": "asf", "actor": stem.split("_")[-1], "dir": "/".join(parts[:-1])}
    if ext == ".amc":
        m = _HDM_RE.match(stem)
        labels = {"actor": m.group(1), "class": m.group(2)} if m else {}
        hdm_split = parts[1] if top == "hdm05" and len(parts) > 2 else None
        return {"kind": "amc", "source": "hdm05" if m else "other", "variant": "hdm05" if m else "amc",
                "stem": stem, "take": f"hdm05/{stem}" if m else f"other/{stem}", "labels": labels,
                "actor": m.group(1) if m else None, "hdm_split": hdm_split, "dir": "/".join(parts[:-1]),
                "fps": float(m.group(4)) if m else 120.0}
    if ext != ".bvh":
        return None
    if top == "bandai" or stem.startswith("dataset-"):
        m = _BANDAI_RE.match(stem)
        labels = {"dataset": m.group(1), "content": m.group(2), "style": m.group(3)} if m else {}
        return {"kind": "bvh", "source": "bandai", "variant": "bandai", "stem": stem,
                "take": f"bandai/{stem}", "labels": labels}
    if top == "cmu" or re.fullmatch(r"\d{2,3}_\d{2}", stem):
        variant = "iclone" if ("iclone" in parts or len(stem.split("_")[0]) == 3) else "przestr"
        try:
            subj, trial = (int(v) for v in stem.split("_"))
        except ValueError:
            subj = trial = None
        take = f"cmu/{subj:02d}_{trial:02d}" if subj is not None else f"cmu/{stem}"
        return {"kind": "bvh", "source": "cmu", "variant": variant, "stem": stem, "take": take,
                "labels": {"subject": subj, "trial": trial}}
    return {"kind": "bvh", "source": "other", "variant": "bvh", "stem": stem, "take": f"other/{stem}",
            "labels": {}}


def _classify_lowmotion(parts: list[str], stem: str, ext: str) -> dict | None:
    """``lowmotion/{sfu,cmu}/*.bvh`` and ``lowmotion/deepmimic/*.txt`` (motions + the character file)."""
    sub = parts[1]
    meta = {"source": LOWMOTION, "variant": f"{LOWMOTION}-{sub}", "stem": stem,
            "take": f"{LOWMOTION}/{sub}/{stem}", "labels": {"clip": stem}, "dir": "/".join(parts[:-1])}
    if ext == ".bvh" and sub in ("sfu", "cmu"):
        return {"kind": "bvh", **meta}
    if ext == ".txt" and sub == "deepmimic":
        if stem == DEEPMIMIC_CHARACTER:
            return {"kind": "deepmimic_character", "dir": meta["dir"]}
        if stem.startswith("humanoid3d_"):
            return {"kind": "deepmimic", **meta}
    return None  # MANIFEST.txt and anything else


def read_cmu_descriptions(data: bytes) -> dict[tuple[int, int], str]:
    """``CMU data.csv`` -> {(subject, trial): description}."""
    out = {}
    for row in csv.DictReader(io.StringIO(data.decode("utf-8", errors="replace"))):
        try:
            out[(int(row["Subject"]), int(row["Trial #"]))] = row["Motion Description"].strip()
        except (KeyError, ValueError):
            continue
    return out


def load_bvh_joints(data: bytes, variant: str | None = None, stem: str | None = None
                    ) -> tuple[np.ndarray, float, str]:
    """BVH bytes -> SMPL-22 joints in metres ``(T, 22, 3)``, fps, rig name."""
    bvh = parse_bvh(data)
    rig = detect_rig(bvh.names)
    pos = bvh_forward_kinematics(bvh)
    joints = map_to_smpl(pos, bvh.names, rig) * RIG_UNITS[rig]
    fps = FPS_OVERRIDES.get((variant, stem), bvh.fps)
    return joints, fps, rig


def load_amc_joints(asf: bytes, amc: bytes, fps: float = 120.0) -> tuple[np.ndarray, float, str]:
    """ASF + AMC bytes -> SMPL-22 joints in metres ``(T, 22, 3)``, fps (AMC has none: 120), rig."""
    names, pos = read_asf_amc(asf, amc)
    return map_to_smpl(pos, names, "cmu_asf") * RIG_UNITS["hdm05"], fps, "cmu_asf"


def load_deepmimic_joints(character: bytes, motion: bytes) -> tuple[np.ndarray, float, str]:
    """DeepMimic character + motion bytes -> SMPL-22 joints in metres ``(T, 22, 3)``, fps, rig."""
    names, pos, fps = read_deepmimic(character, motion)
    return map_to_smpl(pos, names, "deepmimic"), fps, "deepmimic"
