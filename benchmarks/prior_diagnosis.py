"""Where a prior's gait goes wrong: the four measurements of issue #17's diagnosis.

    python benchmarks/prior_diagnosis.py --data DATA_DIR [--prior CKPT] [--clips 16] [--out FILE.json]

1. **noise**: how much feature noise the gait measures stand (real walking clips of the test split,
   white noise of std sigma in features_norm added to all / root / ric channels);
2. **per_t**: the denoiser's x0 error per feature group at t = 10 ... 900 on real walking clips,
   against the noise variance 1 - alpha_bar_t that the identity denoiser would leave;
3. **sdedit**: real walking clips noised to t and denoised by the prior's own DDIM-50 chain: the
   gait measures of the result show how much noise the low-noise steps leave (t = 80: 5 steps);
4. **sample**: the gait of samples from noise for the same captions;
5. **smoothing**: the same samples (DDIM 10 and 50) smoothed in time by a Gaussian of sigma frames
   on the decoded joints: how much of the gait error is frame-to-frame jitter (smoothing fixes it)
   and how much is slow (it does not).

``per_t`` also gives ``ric_identity``: the ric error of returning x_t unchanged, so a ratio
``ric / ric_identity`` near 1 means the denoiser removes none of the noise at that t.

Everything is deterministic (fixed seeds). The prior's own stats (features_norm) are used throughout.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from mic_sim.data.dataset import MotionDataset
from mic_sim.metrics.gait import gait_summary
from mic_sim.motion.features import FEATURE_SLICES, decode
from mic_sim.prior.model import load_prior
from mic_sim.prior.sampler import DDIMScheduler

KEYS = ("planted_share", "stance_slide", "skating_ratio", "bone_dev_p95", "root_stance_ratio")
EXCLUDE = ("backward", "sideways", "jump", "crawl", "run", "jog", "turn", "curve", "sneak")


def walking_clips(data_dir, split: str, n: int, rows: int = 96):
    """(features (n, rows, 263) raw, captions) of straight walking clips with at least ``rows`` rows."""
    ds = MotionDataset(data_dir, split)
    keep = [k for k in range(len(ds)) if ds.lengths[k] >= rows and not ds.mirrored[k]
            and any(" walks" in c for c in ds.captions[k])
            and not any(w in " ".join(ds.captions[k]) for w in EXCLUDE)]
    if not keep:
        raise SystemExit(f"no straight walking clip of >= {rows} rows in {data_dir}/{split}")
    sel = np.random.default_rng(0).choice(keep, size=min(n, len(keep)), replace=False)
    feats = np.stack([ds.feature_list()[k][:rows] for k in sel]).astype(np.float64)
    return feats, [ds.captions[k][0] for k in sel]


def _gait(joints) -> dict:
    g = gait_summary(np.asarray(joints, np.float64))
    return {k: round(g[k], 4) for k in KEYS}


def noise_sensitivity(feats, std, sigmas=(0.01, 0.02, 0.04, 0.08)) -> dict:
    rng = np.random.default_rng(0)
    out = {"clean": _gait(decode(feats))}
    for s in sigmas:
        for group in ("all", "root", "ric"):
            n = rng.normal(size=feats.shape) * s
            if group == "root":
                n[..., 4:] = 0
            elif group == "ric":
                n[..., :4] = 0
                n[..., 67:] = 0
            out[f"sigma{s}_{group}"] = _gait(decode(feats + n * std))
    return out


def per_t_error(prior, xn, emb, ts=(2, 10, 20, 50, 100, 200, 300, 500, 700, 900)) -> dict:
    ab = prior.diffusion.alphas_cumprod
    g = torch.Generator().manual_seed(1)
    keep = torch.ones(len(xn), dtype=torch.bool)
    out = {}
    for t in ts:
        noise = torch.randn(xn.shape, generator=g)
        xt = float(np.sqrt(ab[t])) * xn + float(np.sqrt(1 - ab[t])) * noise
        with torch.no_grad():
            x0 = prior.denoiser(xt, torch.full((len(xn),), t), emb, keep)
        e = ((x0 - xn) ** 2).mean((0, 1))
        ident = float(((xt - xn)[..., FEATURE_SLICES["ric"]] ** 2).mean())
        out[f"t{t}"] = {"noise_var": round(float(1 - ab[t]), 6),
                        **{k: round(float(e[s].mean()), 6) for k, s in FEATURE_SLICES.items()},
                        "ric_identity": round(ident, 6),
                        "ric_over_identity": round(float(e[FEATURE_SLICES["ric"]].mean()) / ident, 3)}
    return out


def smoothing(prior, prompts, rows: int, sigmas=(0.7, 1.0, 1.5), steps=(10, 50)) -> dict:
    from scipy.ndimage import gaussian_filter1d

    out = {}
    for n in steps:
        with torch.no_grad():
            x = prior.sample(prompts, rows, list(range(len(prompts))), steps=n)
        j = prior.to_joints(x).numpy().astype(np.float64)
        smoothed = {f"sigma{s}": _gait(gaussian_filter1d(j, s, axis=1, mode="nearest")) for s in sigmas}
        out[f"ddim{n}"] = {"raw": _gait(j), **smoothed}
    return out


def sdedit_samples(prior, xn, prompts, starts=(5, 10, 20), seed: int = 2) -> dict[int, torch.Tensor]:
    """``{t0: features_norm}``: ``xn`` noised to the timestep t0 that leaves ``k`` of DDIM-50's steps
    (for each k in ``starts``) and denoised by the prior's own chain (CFG 2.5)."""
    fn = prior.x0_fn(prior.encode_text(prompts), None, 2.5)
    sched = DDIMScheduler(prior.diffusion, 50, 0.0)
    g = torch.Generator().manual_seed(seed)
    out = {}
    for k in starts:
        i0 = 50 - k
        t0 = int(sched.timesteps[i0])
        ab = prior.diffusion.alphas_cumprod[t0]
        x = float(np.sqrt(ab)) * xn + float(np.sqrt(1 - ab)) * torch.randn(xn.shape, generator=g)
        with torch.no_grad():
            for i in range(i0, 50):
                x = sched.step(x, i, fn(x, torch.full((len(xn),), int(sched.timesteps[i])))).prev_sample
        out[t0] = x
    return out


def sdedit(prior, xn, prompts, starts=(5, 10, 20)) -> dict:
    out = {}
    for t0, x in sdedit_samples(prior, xn, prompts, starts).items():
        mse = round(float(((x - xn) ** 2).mean()), 5)
        out[f"from_t{t0}"] = {**_gait(prior.to_joints(x).numpy()), "x0_mse": mse}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--prior", default=None)
    ap.add_argument("--split", default="test")
    ap.add_argument("--clips", type=int, default=16)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    prior = load_prior(args.prior)
    feats, prompts = walking_clips(args.data, args.split, args.clips)
    xn = torch.as_tensor((feats - prior.mean) / prior.std, dtype=torch.float32)
    emb = prior.encode_text(prompts)
    res = {"clips": len(feats), "split": args.split,
           "noise": noise_sensitivity(feats, prior.std.astype(np.float64)),
           "per_t": per_t_error(prior, xn, emb), "sdedit": sdedit(prior, xn, prompts)}
    with torch.no_grad():
        x = prior.sample(prompts, feats.shape[1], 0, steps=50)
    res["sample_ddim50"] = _gait(prior.to_joints(x).numpy())
    res["smoothing"] = smoothing(prior, prompts, feats.shape[1])
    print(json.dumps(res, indent=1))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(res, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
