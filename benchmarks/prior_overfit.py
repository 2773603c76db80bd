"""Can a recipe overfit? Train on 32 straight walking clips, then sample their captions (issue #17).

    python benchmarks/prior_overfit.py --data DATA_DIR --variant unet --steps 600 --out DIR

The variants are designs of ``benchmarks/prior_bakeoff.py`` (``mdm``, ``mdm_fix``, ``unet_fix``, ...) or
the diagnosis' single changes (``mdm_lr1e-3``, ``mdm_lr1e-3_emph3``, ``unet_lr1e-3``); every one trains
the same 32 clips (Bandai, not mirrored, seed 0) for ``--steps`` steps with one torch thread and no
geometric losses, so the comparison is of the denoiser and its training alone. Reported: the gait
of samples of the clips' own captions at DDIM 10 and 50, and of SDEdit from t = 80 / 180 (the clips
noised and denoised by the model's own DDIM-50 chain), against the clips themselves.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from prior_diagnosis import sdedit_samples  # the script beside this one (benchmarks/ is on sys.path[0])

from mic_sim.data.dataset import MotionDataset
from mic_sim.metrics.gait import gait_summary
from mic_sim.motion.features import decode
from mic_sim.motion.stats import FeatureStats
from mic_sim.prior.denoiser import DenoiserConfig
from mic_sim.prior.text import MiniLMTextEncoder
from mic_sim.prior.train import TrainConfig, TrainData, Trainer, emphasised_stats

_MDM = dict(latent_dim=128, layers=4, heads=4, ff_size=512, parameterization="skip", temporal_conv=5)
_UNET = dict(arch="unet", latent_dim=128, unet_channels=(64, 128, 256), unet_attn_layers=2,
             parameterization="skip", temporal_conv=5)
VARIANTS = {
    "mdm_lr2e-4": dict(lr=2e-4, model=_MDM),
    "mdm_lr1e-3": dict(lr=1e-3, model=_MDM),
    "mdm_lr1e-3_emph3": dict(lr=1e-3, emphasis={"root": 3.0, "ric": 3.0}, model=_MDM),
    "unet_lr1e-3": dict(lr=1e-3, model=_UNET),
    "unet_lr1e-3_emph3": dict(lr=1e-3, emphasis={"root": 3.0, "ric": 3.0}, model=_UNET),
}
EXCLUDE = ("backward", "sideways", "jump", "crawl", "run", "jog", "turn", "curve")


def overfit_clips(data_dir, n: int = 32):
    ds = MotionDataset(data_dir, "train")
    walk = [k for k in range(len(ds)) if ds.sources[k] == "bandai" and not ds.mirrored[k]
            and any(" walks" in c for c in ds.captions[k])
            and not any(w in " ".join(ds.captions[k]) for w in EXCLUDE)]
    sel = sorted(np.random.default_rng(0).choice(walk, n, replace=False))
    return [ds.feature_list()[k] for k in sel], [ds.captions[k] for k in sel]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--variant", required=True, choices=sorted(VARIANTS))
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    v = VARIANTS[args.variant]
    feats, caps = overfit_clips(args.data)
    stats = emphasised_stats(FeatureStats.load(Path(args.data) / "stats.npz"), v.get("emphasis", {}))
    enc = MiniLMTextEncoder(cache_path=Path(args.out) / "text_cache.pt")
    cfg = TrainConfig(steps=args.steps, lr=v["lr"], warmup=100, loss_weighting="v", ckpt_every=10**9,
                      val_batches=0, emphasis=v.get("emphasis", {}),
                      model=DenoiserConfig(**v["model"]).to_dict())
    tr = Trainer(cfg, TrainData(feats, caps, stats, enc), args.out, None, stats=stats, text_encoder=enc)
    tr.run(progress=False)
    tr.save()
    prior = tr.prior()
    lens = [min(len(f), 196) for f in feats]
    prompts = [c[0] for c in caps]
    real = np.stack([decode(f[:96].astype(np.float64)) for f in feats if len(f) >= 96])
    res = {"variant": args.variant, "steps": tr.step, "train_s": round(tr.elapsed),
           "loss_last100": float(np.mean([r["loss"] for r in tr.rows[-100:]])),
           "real_first96": gait_summary(real)}
    for steps in (10, 50):
        with torch.no_grad():
            x = prior.sample(prompts, lens, 0, steps=steps)
        res[f"sample_ddim{steps}"] = gait_summary(prior.to_joints(x).numpy(), np.array(lens))
    long = [i for i in range(len(feats)) if lens[i] >= 96][:16]
    x0 = torch.tensor(np.stack([(feats[i][:96] - stats.mean) / stats.std for i in long]), dtype=torch.float32)
    for t0, x in sdedit_samples(prior, x0, [prompts[i] for i in long], starts=(5, 10), seed=0).items():
        res[f"sdedit_t{t0}"] = gait_summary(prior.to_joints(x).numpy())
    res = json.loads(json.dumps(res, default=float))
    print(json.dumps(res, indent=1))
    (Path(args.out) / "overfit.json").write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
