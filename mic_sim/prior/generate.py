"""``mic-sim generate``: sample motions for prompts and write arrays, MDM-style results.npy and plots."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import torch

from .model import load_prior

__all__ = ["generate"]


def generate(
    prompts: list[str],
    n: int,
    out_dir,
    length: int = 120,
    steps: int = 50,
    eta: float = 0.0,
    guidance: float = 2.5,
    seed: int = 0,
    prior_path=None,
    threads: int | None = None,
    plot: bool = True,
    prior=None,
    device="cpu",
    spacing: str | None = None,
) -> dict:
    """Sample ``n`` motions per prompt; files in ``out_dir``:

    ``joints.npy`` (N, T, 22, 3), ``features.npy`` raw 263-d (N, T, 263), ``results.npy`` (MDM layout:
    dict motion [N, 22, 3, T], text, lengths, num_samples = #prompts, num_repetitions = n; sample
    ``r * #prompts + p`` is repetition r of prompt p, seed ``seed + that index``) and one PNG per sample.
    ``device``: where the prior is loaded and samples (``cuda``; the noise is drawn on the CPU either way).
    ``spacing``: DDIM timestep spacing (None: the prior's own, ``MotionPrior.spacing``).
    """
    if threads:
        torch.set_num_threads(threads)
    if not prompts or n < 1:
        raise ValueError("need at least one prompt and n >= 1")
    if not 1 <= length <= 196:
        raise ValueError(f"length must lie in [1, 196], got {length}")
    prior = prior or load_prior(prior_path, device=device)
    texts = [p for _ in range(n) for p in prompts]  # repetition-major like MDM
    seeds = [seed + k for k in range(len(texts))]
    t0 = time.time()
    with torch.no_grad():
        xn = prior.sample(texts, [length] * len(texts), seeds, steps=steps, eta=eta, guidance=guidance,
                          spacing=spacing)
        feats = prior.to_features(xn)
        joints = prior.to_joints(xn).cpu().numpy().astype(np.float32)
    wall = time.time() - t0
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    np.save(out / "joints.npy", joints)
    np.save(out / "features.npy", feats.cpu().numpy().astype(np.float32))
    results = {
        "motion": joints.transpose(0, 2, 3, 1),
        "text": texts,
        "lengths": np.full(len(texts), length, dtype=np.int64),
        "num_samples": len(prompts),
        "num_repetitions": n,
    }
    np.save(out / "results.npy", results, allow_pickle=True)
    if plot:
        from .plotting import plot_motion

        for k, text in enumerate(texts):
            r, p = divmod(k, len(prompts))
            plot_motion(joints[k], out / f"sample{p:02d}_rep{r:02d}.png", title=f"{text} (seed {seeds[k]})")
    meta = {
        "prompts": prompts,
        "n": n,
        "length": length,
        "steps": steps,
        "eta": eta,
        "spacing": spacing or prior.spacing,
        "guidance": guidance,
        "seeds": seeds,
        "sampling_wall_s": round(wall, 2),
        "device": str(prior.device),
        "prior_info": prior.info,
    }
    (out / "meta.json").write_text(json.dumps(meta, indent=2, default=str))
    print(f"wrote {len(texts)} samples to {out} ({wall:.1f} s sampling)")
    return meta
