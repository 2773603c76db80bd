"""Build the dataset folder (docs/ARCHITECTURE.md, data/) from the mocap archives.

The main process streams the archives once each and hands every motion file to a process pool
(bounded number in flight, so memory stays flat); workers parse, map, repair, resample, retarget,
window, canonicalise, mirror and encode. A file that fails is skipped with its reason.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from collections import defaultdict
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from mic_sim.motion.skeleton import FPS
from mic_sim.motion.stats import FeatureStats

from .captions import (
    bandai_captions,
    cmu_captions,
    hdm05_captions,
    lowmotion_captions,
    lowmotion_phases,
    swap_left_right,
)
from .process import MIN_FEATURE_ROWS, STRIDE, WINDOW, encode_window, process_take
from .sources import (
    LOWMOTION,
    classify,
    iter_mocap,
    load_amc_joints,
    load_bvh_joints,
    load_deepmimic_joints,
    read_cmu_descriptions,
)
from .splits import SPLITS, TRAIN_ONLY_SOURCES, split_for
from .stitch import build_stitches, stitch_captions

MAX_IN_FLIGHT_PER_WORKER = 6


def _work(job: dict) -> dict:
    """Worker: one motion file -> processed windows, or a failure with its reason. Never raises."""
    meta = job["meta"]
    base = {"name": job["name"], "source": meta["source"], "variant": meta["variant"], "stem": meta["stem"],
            "take": meta["take"], "labels": meta["labels"]}
    try:
        if meta["kind"] == "bvh":
            joints, fps, rig = load_bvh_joints(job["data"], meta["variant"], meta["stem"])
        elif meta["kind"] == "deepmimic":
            joints, fps, rig = load_deepmimic_joints(job["asf"], job["data"])
        else:
            joints, fps, rig = load_amc_joints(job["asf"], job["data"], meta.get("fps", 120.0))
        # lowmotion clips are windowed per phase (captions say what happens in each phase)
        phases = lowmotion_phases(meta["stem"]) if meta["source"] == LOWMOTION else None
        windows, info = process_take(joints, fps, mirror=job.get("mirror", True),
                                     min_rows=job.get("min_rows", MIN_FEATURE_ROWS), phases=phases)
    except Exception as err:  # noqa: BLE001 - a corrupt file is skipped with its reason, never aborts
        return {**base, "ok": False, "reason": f"{type(err).__name__}: {err}"}
    return {**base, "ok": True, "rig": rig, "src_fps": float(fps), "src_frames": int(joints.shape[0]),
            "windows": [(w.start, w.mirrored, w.joints, w.features, w.phase) for w in windows], **info}


def _seed_for(seed: int, key: str) -> np.random.Generator:
    h = int.from_bytes(hashlib.sha1(key.encode("utf-8")).digest()[:8], "big")
    return np.random.default_rng([seed, h])


def make_captions(result: dict, descriptions: dict, rng: np.random.Generator) -> list[str]:
    labels = result["labels"]
    src = result["source"]
    if src == "bandai" and labels:
        return bandai_captions(labels["content"], labels["style"], rng)
    if src == "hdm05" and labels:
        return hdm05_captions(labels["class"], rng)
    if src == "cmu":
        desc = descriptions.get((labels.get("subject"), labels.get("trial")))
        if desc:
            return cmu_captions(desc, rng)
    return ["a person moves."]


def window_captions(result: dict, phase: str | None, caps: list[str], seed: int, clip_base: str) -> list[str]:
    """A window's captions: its phase's (lowmotion, seeded per clip and phase) or the take's ``caps``."""
    if phase is None:
        return caps
    if result.get("stitched"):
        return stitch_captions(result["stem"], _seed_for(seed, f"{clip_base}#{phase}"))
    return lowmotion_captions(result["stem"], phase, _seed_for(seed, f"{clip_base}#{phase}"))


class _Runner:
    """Inline (workers <= 1) or process-pool execution with a bounded number of jobs in flight."""

    def __init__(self, workers: int):
        self.workers = workers
        self.pool = None
        if workers > 1:
            self.pool = ProcessPoolExecutor(max_workers=workers, mp_context=get_context("fork"))
        self.futures: set[Future] = set()
        self.results: list[dict] = []

    def submit(self, job: dict, on_done) -> None:
        if self.pool is None:
            r = _work(job)
            self.results.append(r)
            on_done(r)
            return
        while len(self.futures) >= self.workers * MAX_IN_FLIGHT_PER_WORKER:
            self._drain(on_done, FIRST_COMPLETED)
        self.futures.add(self.pool.submit(_work, job))

    def _drain(self, on_done, mode) -> None:
        done, self.futures = wait(self.futures, return_when=mode)
        self.futures = set(self.futures)
        for f in done:
            r = f.result()
            self.results.append(r)
            on_done(r)

    def finish(self, on_done) -> list[dict]:
        if self.futures:
            self._drain(on_done, "ALL_COMPLETED")
        if self.pool is not None:
            self.pool.shutdown()
        return self.results


def build_dataset(mocap_dir: str | os.PathLike, out_dir: str | os.PathLike, workers: int = 2,
                  limit: int | None = None, seed: int = 0, mirror: bool = True,
                  progress: bool = True, min_rows: int = MIN_FEATURE_ROWS) -> dict:
    """Build DATA_DIR from the archives/folders in ``mocap_dir``; returns the manifest (also written)."""
    t0 = time.time()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    try:
        from tqdm import tqdm
        bar = tqdm(desc="mocap files", unit="file", disable=not progress)
    except ImportError:  # pragma: no cover
        bar = None
    descriptions: dict = {}
    asf_by_dir: dict[tuple[str, str], bytes] = {}
    asf_by_actor: dict[str, bytes] = {}
    pending_amc: list[tuple[str, bytes, dict]] = []
    characters: dict[str, bytes] = {}  # DeepMimic character file per folder
    pending_dm: list[tuple[str, bytes, dict]] = []
    skipped: list[dict] = []
    submitted = defaultdict(int)
    runner = _Runner(workers)

    def on_done(r):
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(r["source"])

    def submit(name, data, meta, asf=None):
        if limit is not None and submitted[meta["source"]] >= limit:
            return
        submitted[meta["source"]] += 1
        runner.submit({"name": name, "data": data, "meta": meta, "asf": asf, "mirror": mirror,
                       "min_rows": min_rows}, on_done)

    try:
        for name, data in iter_mocap(mocap_dir, errors=skipped):
            meta = classify(name)
            if meta is None:
                continue
            kind = meta["kind"]
            if kind == "cmu_csv":
                descriptions = read_cmu_descriptions(data)
            elif kind == "asf":
                asf_by_dir[(meta["dir"], meta["actor"])] = data
                asf_by_actor.setdefault(meta["actor"], data)
                still = []
                for n, d, m in pending_amc:
                    a = asf_by_dir.get((m["dir"], m["actor"]))
                    if a is not None:
                        submit(n, d, m, a)
                    else:
                        still.append((n, d, m))
                pending_amc = still
            elif kind == "amc":
                a = asf_by_dir.get((meta["dir"], meta["actor"]))
                if a is not None:
                    submit(name, data, meta, a)
                else:
                    pending_amc.append((name, data, meta))
            elif kind == "deepmimic_character":
                characters[meta["dir"]] = data
                for n, d, m in [p for p in pending_dm if p[2]["dir"] == meta["dir"]]:
                    submit(n, d, m, data)
                pending_dm = [p for p in pending_dm if p[2]["dir"] != meta["dir"]]
            elif kind == "deepmimic":
                c = characters.get(meta["dir"])
                if c is not None:
                    submit(name, data, meta, c)
                else:
                    pending_dm.append((name, data, meta))
            else:
                submit(name, data, meta)
        for n, d, m in pending_amc:  # AMC whose folder has no ASF: fall back to the actor's ASF elsewhere
            a = asf_by_actor.get(m["actor"]) if m["actor"] else None
            if a is not None:
                submit(n, d, m, a)
            else:
                skipped.append({"file": n, "source": m["source"], "reason": "no ASF skeleton for this AMC"})
        for n, _, m in pending_dm:
            skipped.append({"file": n, "source": m["source"],
                            "reason": "no DeepMimic character file (humanoid3d_character.txt) in its folder"})
        results = runner.finish(on_done)
    finally:
        if bar is not None:
            bar.close()

    results.sort(key=lambda r: (r["take"], r["variant"], r["name"]))
    stitched, stitch_skipped = build_stitches(
        results, lambda joints, start, phase: [(w.start, w.mirrored, w.joints, w.features, w.phase)
                                               for w in encode_window(joints, start, phase, mirror)])
    results.extend(stitched)
    for r in results:
        if not r["ok"]:
            skipped.append({"file": r["name"], "source": r["source"], "reason": r["reason"]})
    skipped.sort(key=lambda s: s["file"])
    manifest = _write(out, [r for r in results if r["ok"]], descriptions, seed, mirror)
    manifest["skipped"] = skipped
    manifest["stitched"] = [{"take": r["take"], "pieces": r["pieces"], "blend": r["blend"],
                             "frames": r["frames_20fps"]} for r in stitched]
    manifest["stitches_skipped"] = stitch_skipped
    manifest["files_submitted"] = dict(submitted)
    for s in skipped:
        manifest["sources"].setdefault(s["source"], {}).setdefault("skipped", 0)
        manifest["sources"][s["source"]]["skipped"] += 1
    manifest["mocap_dir"] = str(mocap_dir)
    manifest["limit"] = limit
    manifest["min_feature_rows"] = min_rows
    manifest["window_frames"] = WINDOW
    manifest["window_stride"] = STRIDE
    manifest["train_only_sources"] = list(TRAIN_ONLY_SOURCES)
    manifest["wall_time_s"] = round(time.time() - t0, 1)
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1))
    return manifest


def _write(out: Path, results: list[dict], descriptions: dict, seed: int, mirror: bool) -> dict:
    per_split: dict[str, dict[str, list]] = {s: defaultdict(list) for s in SPLITS}
    src_stats: dict[str, dict] = defaultdict(lambda: defaultdict(float))
    caption_lines = []
    seen_ids: set[str] = set()
    for r in results:
        split = split_for(r["source"], r["take"])
        clip_base = f"{r['variant']}/{r['stem']}"
        rng = _seed_for(seed, clip_base)
        caps = make_captions(r, descriptions, rng)
        st = src_stats[r["source"]]
        if r.get("stitched"):  # synthetic (data/stitch.py): counted apart from the source's files
            st["stitched_clips"] += 1
        else:
            st["files_used"] += 1
            st["source_minutes"] += r["src_frames"] / r["src_fps"] / 60.0
            st["take_minutes_20fps"] += r["frames_20fps"] / FPS / 60.0
            st[f"files_{split}"] += 1
        for start, mirrored, joints, feats, phase in r["windows"]:
            # a phase window's id names its phase: phases of one clip may start on the same frame
            cid = (f"{clip_base}/{start:04d}" if phase is None else f"{clip_base}/{phase}/{start:04d}") + (
                "M" if mirrored else "")
            if cid in seen_ids:
                raise ValueError(f"duplicate clip id {cid}")
            seen_ids.add(cid)
            cc = window_captions(r, phase, caps, seed, clip_base)
            cc = [swap_left_right(c) for c in cc] if mirrored else list(cc)
            d = per_split[split]
            d["ids"].append(cid)
            d["joints"].append(joints)
            d["features"].append(feats)
            d["mirrored"].append(mirrored)
            d["sources"].append(r["source"])
            d["takes"].append(r["take"])
            minutes = feats.shape[0] / FPS / 60.0
            key = "mirrored" if mirrored else "original"
            st[f"windows_{key}"] += 1
            st[f"minutes_{key}"] += minutes
            st[f"minutes_{split}"] += minutes
            line = {"id": cid, "split": split, "source": r["source"], "take": r["take"],
                    "mirrored": bool(mirrored), "length": int(feats.shape[0]), "start": int(start)}
            if phase is not None:
                line["phase"] = phase
            caption_lines.append({**line, "captions": cc})
    split_summary = {}
    train_feats = None
    for split, d in per_split.items():
        n = len(d["ids"])
        lengths_j = np.array([j.shape[0] for j in d["joints"]], dtype=np.int64)
        lengths_f = np.array([f.shape[0] for f in d["features"]], dtype=np.int64)
        offsets = np.concatenate([[0], np.cumsum(lengths_j)]).astype(np.int64)
        feat_offsets = np.concatenate([[0], np.cumsum(lengths_f)]).astype(np.int64)
        joints = np.concatenate(d["joints"]) if n else np.zeros((0, 22, 3), np.float32)
        feats = np.concatenate(d["features"]) if n else np.zeros((0, 263), np.float32)
        np.savez(out / f"{split}.npz", joints=joints.astype(np.float32), features=feats.astype(np.float32),
                 offsets=offsets, feat_offsets=feat_offsets, ids=np.array(d["ids"], dtype=str),
                 mirrored=np.array(d["mirrored"], dtype=bool), sources=np.array(d["sources"], dtype=str),
                 takes=np.array(d["takes"], dtype=str))
        split_summary[split] = {"clips": n, "takes": len(set(d["takes"])),
                                "feature_rows": int(feat_offsets[-1]),
                                "minutes": round(float(feat_offsets[-1]) / FPS / 60.0, 2)}
        if split == "train":
            train_feats = d["features"]
    if train_feats:
        FeatureStats.from_features(train_feats).save(out / "stats.npz")
    with open(out / "captions.jsonl", "w", encoding="utf-8") as f:
        for line in caption_lines:
            f.write(json.dumps(line) + "\n")
    sources = {s: {k: (round(v, 2) if isinstance(v, float) and not float(v).is_integer() else int(v))
                   for k, v in sorted(st.items())} for s, st in sorted(src_stats.items())}
    tot = lambda key: sum(float(st.get(key, 0)) for st in src_stats.values())  # noqa: E731
    totals = {
        "source_files_used": int(tot("files_used")),
        "source_minutes": round(tot("source_minutes"), 2),
        "take_minutes_20fps": round(tot("take_minutes_20fps"), 2),
        "windows_before_mirroring": int(tot("windows_original")),
        "minutes_before_mirroring": round(tot("minutes_original"), 2),
        "clips_after_mirroring": int(tot("windows_original") + tot("windows_mirrored")),
        "minutes_after_mirroring": round(tot("minutes_original") + tot("minutes_mirrored"), 2),
    }
    return {"fps": FPS, "mirror": mirror, "seed": seed, "splits": split_summary, "sources": sources,
            "totals": totals}


def format_summary(manifest: dict) -> str:
    """A few lines for the terminal."""
    t = manifest["totals"]
    lines = [f"dataset: {t['source_files_used']} source files ({t['source_minutes']} min at source rate), "
             f"{t['windows_before_mirroring']} windows / {t['minutes_before_mirroring']} min before "
             f"mirroring, "
             f"{t['clips_after_mirroring']} clips / {t['minutes_after_mirroring']} min after"]
    for s, v in manifest["splits"].items():
        lines.append(f"  {s:5s}: {v['clips']} clips, {v['takes']} takes, {v['minutes']} min")
    for s, v in manifest["sources"].items():
        lines.append(f"  {s}: files used {v.get('files_used', 0)}, skipped {v.get('skipped', 0)}, "
                     f"windows {v.get('windows_original', 0)} (+{v.get('windows_mirrored', 0)} mirrored), "
                     f"{v.get('minutes_original', 0)} min")
    if manifest.get("stitched") or manifest.get("stitches_skipped"):
        lines.append(f"  stitched clips (data/stitch.py): {len(manifest.get('stitched', []))}, skipped "
                     f"{len(manifest.get('stitches_skipped', []))}")
    sk = manifest.get("skipped", [])
    lines.append(f"  skipped files: {len(sk)}")
    reasons = defaultdict(int)
    for s in sk:
        reasons[s["reason"].split(":")[0] + (": too short" if "too short" in s["reason"] else "")] += 1
    for k, v in sorted(reasons.items(), key=lambda kv: -kv[1]):
        lines.append(f"    {v} x {k}")
    lines.append(f"  wall time: {manifest.get('wall_time_s')} s")
    return "\n".join(lines)
