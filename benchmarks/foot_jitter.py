"""Is a prior's skating glide or jitter? Split ProgMoGen's skating frames by how straight the foot moves.

    python benchmarks/foot_jitter.py --data DATA_DIR [--prior P] [--n 64] [--steps 50] --out F.json

Samples the test captions of ``mic_sim.prior.evaluate`` (same clips, seeds and lengths) and measures, for
real and generated motions alike:

* ``skating_ratio``: ProgMoGen's (``constraints.rules.foot_skating_flags``: foot < 5 cm high, > 0.5 m/s
  and > 0.5 m/s averaged over 5 frames);
* ``straightness`` of each skating transition: |net (x, z) displacement| / path length of that foot over
  the 5 transitions centred on it. A glide (the foot dragged along with the body) is near 1; jitter (the
  foot shaking in place, frame-to-frame noise) is near 0. ``jitter_share``: skating transitions with
  straightness < 0.5;
* ``stance_hf_cm``: RMS of the second difference of a low foot's (x, z) per frame (cm), the
  high-frequency content of a foot that should be still or moving smoothly;
* the same split for standing samples (root speed < 0.3 m/s) and moving ones.

A diagnostic only: nothing here changes a motion.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from mic_sim.constraints.rules import FEET, SKATE_HEIGHT, foot_skating_flags


def _foot_measures(joints: np.ndarray, lengths: np.ndarray) -> dict:
    n, t = joints.shape[:2]
    flags = foot_skating_flags(joints, lengths)  # (N, T-1), OR over the feet
    valid = np.arange(t - 1)[None, :] < (lengths - 1)[:, None]
    p = joints[:, :, list(FEET)][..., [0, 2]]  # (N, T, F, 2)
    d = p[:, 1:] - p[:, :-1]  # (N, T-1, F, 2)
    step = np.linalg.norm(d, axis=-1)  # (N, T-1, F)
    k = 2  # 5 transitions centred on each
    straight = np.full(step.shape, np.nan)  # undefined where the window leaves the motion
    if t - 1 > 2 * k:
        cd = np.concatenate([np.zeros_like(d[:, :1]), d.cumsum(axis=1)], axis=1)
        cs = np.concatenate([np.zeros_like(step[:, :1]), step.cumsum(axis=1)], axis=1)
        w = 2 * k + 1  # window sums over transitions i-k .. i+k
        net = np.linalg.norm(cd[:, w:] - cd[:, :-w], axis=-1)
        straight[:, k : t - 1 - k] = net / np.maximum(cs[:, w:] - cs[:, :-w], 1e-9)
    low = joints[:, :, list(FEET), 1] < SKATE_HEIGHT  # (N, T, F)
    low_pair = low[:, :-1] & low[:, 1:]
    # per transition: the straightness of the fastest low foot (the one that trips the flag)
    speed_low = np.where(low_pair, step, -1.0)
    which = speed_low.argmax(axis=-1)
    s_flag = np.take_along_axis(straight, which[..., None], axis=-1)[..., 0]
    sel = flags & valid & np.isfinite(s_flag)
    acc = p[:, 2:] - 2 * p[:, 1:-1] + p[:, :-2]  # (N, T-2, F, 2)
    low3 = low[:, 2:] & low[:, 1:-1] & low[:, :-2]
    valid3 = (np.arange(t - 2)[None, :] < (lengths - 2)[:, None])[..., None] & low3
    hf = np.linalg.norm(acc, axis=-1)[valid3]
    ratio = np.where(lengths > 1, (flags & valid).sum(1) / np.maximum(lengths - 1, 1), 0.0)
    return {
        "samples": int(n),
        "skating_ratio": round(float(ratio.mean()), 4),
        "skating_transitions": int(sel.sum()),
        "straightness_median": round(float(np.median(s_flag[sel])), 3) if sel.any() else None,
        "jitter_share": round(float((s_flag[sel] < 0.5).mean()), 3) if sel.any() else None,
        "stance_hf_cm": round(100 * float(np.sqrt(np.mean(hf**2))), 3) if hf.size else None,
    }


def measure(joints: np.ndarray, lengths: np.ndarray) -> dict:
    """The measures over all samples and split into standing (root speed < 0.3 m/s) and moving ones."""
    root = joints[:, :, 0, [0, 2]]
    speed = np.array([
        20 * np.linalg.norm(root[i, lengths[i] - 1] - root[i, 0]) / max(lengths[i] - 1, 1)
        for i in range(len(lengths))
    ])
    out = {"all": _foot_measures(joints, lengths)}
    for name, mask in (("standing", speed < 0.3), ("moving", speed >= 0.3)):
        if mask.any():
            out[name] = _foot_measures(joints[mask], lengths[mask])
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--prior", default=None, help="checkpoint (default: $MIC_SIM_PRIOR or the shipped one)")
    ap.add_argument("--n", type=int, default=64)
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    import torch

    from mic_sim.prior import load_prior
    from mic_sim.prior.evaluate import _sample_joints, test_selection

    torch.set_num_threads(args.threads)
    prompts, lengths, real = test_selection(args.data, args.n, args.seed)
    prior = load_prior(args.prior)
    gen, wall = _sample_joints(prior, prompts, list(lengths), [args.seed + k for k in range(len(prompts))],
                               args.steps)
    res = {"n": len(prompts), "steps": args.steps, "sampling_wall_s": round(wall, 1),
           "real": measure(real, lengths), "generated": measure(np.asarray(gen), lengths)}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(res, indent=1))
    print(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
