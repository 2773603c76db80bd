"""Sanity report of a built dataset: ``python -m mic_sim.data.sanity DATA_DIR``.

Checks: source clips and minutes before mirroring; bone-length std over time after retargeting
(< 1e-5 m); on the real WALKING clips of the test split the foot-skating ratio (BENCHMARK-REFERENCE
§3.1, < 0.20) and max acceleration (§3.2, < 0.15 m/frame^2); root height of standing frames (0.8-1.0 m).
The metric functions come from ``mic_sim.metrics`` when importable, else the local copies below.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from scipy.ndimage import uniform_filter1d

from mic_sim.motion.skeleton import FEET, FPS, bone_lengths

from .dataset import MotionDataset


def local_skating_ratio(joints: np.ndarray) -> float:
    """ProgMoGen/DNO foot-skating ratio (§3.1) of one motion ``(T, 22, 3)``, rounded to 4 decimals."""
    feet = joints[:, list(FEET)]  # (T, 2, 3)
    v = FPS * np.linalg.norm(feet[1:, :, [0, 2]] - feet[:-1, :, [0, 2]], axis=-1)  # (T-1, 2)
    v_avg = uniform_filter1d(v, size=5, axis=0, mode="constant", origin=0)
    y = feet[:, :, 1]
    contact = (y[:-1] < 0.05) & (y[1:] < 0.05)
    skate = (contact & (v > 0.5) & (v_avg > 0.5)).any(axis=1)
    return round(float(skate.sum() / (joints.shape[0] - 1)), 4)


def local_max_acceleration(joints: np.ndarray) -> float:
    """max_t,j |x[t+2] - 2 x[t+1] + x[t]| in m/frame^2 (§3.2) of one motion ``(T, 22, 3)``."""
    a = joints[2:] - 2 * joints[1:-1] + joints[:-2]
    return float(np.linalg.norm(a, axis=-1).max())


def _metric_fns():
    try:
        from mic_sim.metrics.quality import max_acceleration, skating_ratio

        def sk(j):
            return float(skating_ratio(j[None], np.array([j.shape[0]]))[0])

        def ma(j):
            return float(max_acceleration(j[None], np.array([j.shape[0]]))[0])

        return sk, ma, "mic_sim.metrics.quality"
    except Exception:  # noqa: BLE001 - metrics part missing or half-written: use the local copies
        return local_skating_ratio, local_max_acceleration, "local (mic_sim/data/sanity.py)"


def standing_root_heights(joints: np.ndarray, speed: float = 0.1) -> np.ndarray:
    """Root heights of frames where the root moves < ``speed`` m/s and both toes are on the floor."""
    v = FPS * np.linalg.norm(joints[1:, 0, [0, 2]] - joints[:-1, 0, [0, 2]], axis=-1)
    feet_down = (joints[1:, list(FEET), 1] < 0.05).all(axis=1)
    # and upright: head above the pelvis by at least 0.4 m
    upright = (joints[1:, 15, 1] - joints[1:, 0, 1]) > 0.4
    return joints[1:, 0, 1][(v < speed) & feet_down & upright]


def is_walking(captions: list[str]) -> bool:
    text = " ".join(captions).lower()
    return ("walk" in text or "stride" in text) and not any(
        w in text for w in ("dribble", "uneven", "backward", "sideways", "to the left", "to the right"))


def sanity_report(data_dir: str | Path) -> dict:
    data_dir = Path(data_dir)
    manifest = json.loads((data_dir / "manifest.json").read_text())
    sk_fn, ma_fn, metric_src = _metric_fns()
    rep: dict = {"metrics_from": metric_src, "totals": manifest["totals"]}
    bl_std = []
    heights = []
    walk_sk, walk_ma, walk_ids = [], [], []
    per_source_sk: dict[str, list[float]] = {}
    for split in ("train", "val", "test"):
        ds = MotionDataset(data_dir, split)
        for clip in ds:
            j = clip.joints.astype(np.float64)
            bl_std.append(float(bone_lengths(j)[:, 1:].std(axis=0).max()))
            if not clip.mirrored:
                heights.append(standing_root_heights(j))
            if split == "test" and is_walking(clip.captions):
                s, a = sk_fn(j), ma_fn(j)
                walk_sk.append(s)
                walk_ma.append(a)
                walk_ids.append(clip.id)
                per_source_sk.setdefault(clip.source, []).append(s)
    h = np.concatenate(heights) if heights else np.zeros(0)
    bl_std = np.array(bl_std)
    rep["bone_length_std_max_m"] = float(bl_std.max())
    rep["bone_length_std_median_m"] = float(np.median(bl_std))
    rep["walking_test_clips"] = len(walk_ids)
    rep["walking_skating_ratio_mean"] = round(float(np.mean(walk_sk)), 4) if walk_sk else None
    rep["walking_skating_by_source"] = {k: [len(v), round(float(np.mean(v)), 4)]
                                        for k, v in per_source_sk.items()}
    rep["walking_max_acc_mean"] = round(float(np.mean(walk_ma)), 4) if walk_ma else None
    rep["walking_max_acc_max"] = round(float(np.max(walk_ma)), 4) if walk_ma else None
    rep["standing_frames"] = int(h.size)
    rep["standing_root_height_median_m"] = round(float(np.median(h)), 3) if h.size else None
    rep["standing_root_height_p5_p95_m"] = ([round(float(np.percentile(h, 5)), 3),
                                             round(float(np.percentile(h, 95)), 3)] if h.size else None)
    checks = {
        "bone_length_std<1e-5": rep["bone_length_std_max_m"] < 1e-5,
        "walking_skating<0.20": rep["walking_skating_ratio_mean"] is not None
        and rep["walking_skating_ratio_mean"] < 0.20,
        "walking_max_acc<0.15": rep["walking_max_acc_mean"] is not None
        and rep["walking_max_acc_mean"] < 0.15,
        "standing_root_height_in_0.8_1.0": rep["standing_root_height_median_m"] is not None
        and 0.8 <= rep["standing_root_height_median_m"] <= 1.0,
    }
    rep["checks"] = checks
    rep["all_ok"] = all(checks.values())
    return rep


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("data_dir")
    args = p.parse_args(argv)
    rep = sanity_report(args.data_dir)
    print(json.dumps(rep, indent=1))
    return 0 if rep["all_ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
