"""Bake-off of prior designs at one CPU budget, judged on the gait of generated motion (issue #17).

    python benchmarks/prior_bakeoff.py speed  --data DATA_DIR --out DIR [--designs A B ...]
    python benchmarks/prior_bakeoff.py train  --data DATA_DIR --out DIR --design A --train-s 1200
    python benchmarks/prior_bakeoff.py report --data DATA_DIR --out DIR [--designs A B ...]

``speed`` measures, in one run and interleaved (the machine's speed drifts), each design's seconds
per training step on real batches and its seconds per DDIM step at 16 x 196 (CFG batched), and
writes ``DIR/speed.json``. ``train`` trains a design until its training time (optimiser steps only,
summed over resumes) reaches ``--train-s``, with the gait curve (``mic_sim.prior.gait_eval``) every
``--eval-every`` steps; the run folder ``DIR/NAME`` resumes with the same command. Designs trained side
by side share the machine's load, so compare designs of one pair first (the report lists the pairs).
``report`` evaluates every trained design the same way (gait at DDIM 10 and 50 on the fixed prompt
groups; skating / max acc against real and the simulation check's pass rate on 64 test captions)
and writes ``DIR/bakeoff.md`` and ``bakeoff.json``. The planned schedule of every design is long
(``PLANNED_STEPS``): the bake-off is the first part of a long run, so the winner continues it with
``mic-sim prior train --resume``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

PLANNED_STEPS = 40_000
# A design is a set of TrainConfig overrides (model = DenoiserConfig overrides).
BASE = dict(batch=32, lr=2e-4, warmup=200, lr_min_ratio=0.1, loss_weighting="v", ema_beta=0.999,
            foot_contact_weight=1.0, velocity_weight=0.5, ckpt_every=250,
            source_weights={"lowmotion": 8.0})  # about 5 % of the drawn clips
_MDM = dict(latent_dim=128, layers=4, heads=4, ff_size=512, parameterization="skip", temporal_conv=5)
_UNET = dict(arch="unet", latent_dim=128, unet_channels=(64, 128, 256), unet_attn_layers=2,
             parameterization="skip", temporal_conv=5)
# What the overfit diagnosis (32 walking clips, docs/ARCHITECTURE.md) found: a 5x learning rate, and the
# decode's channels (root, ric) emphasised 3x so that the same residual error is 3x smaller in metres.
_FIX = dict(lr=1e-3, emphasis={"root": 3.0, "ric": 3.0})
DESIGNS: dict[str, dict] = {
    # today's shipped structure and recipe (run 7), from scratch
    "mdm": dict(model=_MDM),
    # the same network with the diagnosis' fixes
    "mdm_fix": dict(**_FIX, model=_MDM),
    # temporal patching: 4 frames per token, a 2x wider transformer at about the same cost
    "patch4_fix": dict(**_FIX, model=dict(_MDM, latent_dim=256, ff_size=1024, patch=4)),
    # the 1-D conv U-Net (prior/unet.py)
    "unet_fix": dict(**_FIX, model=_UNET),
    # a smaller U-Net, at about the sampling cost of today's prior
    "unet_small_fix": dict(**_FIX, model=dict(_UNET, unet_channels=(64, 128, 192), unet_attn_layers=1)),
    # the U-Net on crops of at most 96 rows (convolutions do not care where a frame is), more steps
    "unet_fix_short": dict(**_FIX, max_len=96, full_clip_prob=0.0, model=_UNET),
}


def train_config(name: str, text_dim: int = 384):
    from mic_sim.prior.denoiser import DenoiserConfig
    from mic_sim.prior.train import TrainConfig

    d = {**BASE, **{k: v for k, v in DESIGNS[name].items() if k != "model"}}
    model = DenoiserConfig(**{**DESIGNS[name].get("model", {}), "text_dim": text_dim}).to_dict()
    return TrainConfig(steps=PLANNED_STEPS, model=model, **d)


def _data(data_dir, cfg, split="train"):
    from mic_sim.motion.stats import FeatureStats
    from mic_sim.prior.text import MiniLMTextEncoder
    from mic_sim.prior.train import TrainData, emphasised_stats

    stats = emphasised_stats(FeatureStats.load(Path(data_dir) / "stats.npz"), cfg.emphasis)
    enc = MiniLMTextEncoder()
    return TrainData.from_dir(data_dir, split, enc, cfg.min_len, cfg.max_len, stats), stats, enc


def cmd_speed(args) -> int:
    from mic_sim.prior.denoiser import build_denoiser
    from mic_sim.prior.diffusion import GaussianDiffusion
    from mic_sim.prior.model import MotionPrior
    from mic_sim.prior.train import Trainer

    torch.set_num_threads(args.threads)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    trainers, priors = {}, {}
    for name in args.designs:
        cfg = train_config(name)
        data, stats, enc = _data(args.data, cfg)
        trainers[name] = Trainer(cfg, data, out / "_speed" / name, stats=stats, text_encoder=enc)
        den = build_denoiser(trainers[name].ema.config).eval()
        priors[name] = MotionPrior(den, enc, GaussianDiffusion(), stats)
    train_s = {n: [] for n in args.designs}
    sample_s = {n: [] for n in args.designs}
    for rep in range(args.repeats + 1):  # interleaved; the first round warms up
        for name in args.designs:
            tr = trainers[name]
            t0 = time.perf_counter()
            for _ in range(args.train_steps):
                tr._train_step()
            if rep:
                train_s[name].append((time.perf_counter() - t0) / args.train_steps)
            t0 = time.perf_counter()
            with torch.no_grad():
                priors[name].sample(["a person walks forward."] * 16, 196, 0, steps=args.ddim)
            if rep:
                sample_s[name].append((time.perf_counter() - t0) / args.ddim)
    base = args.designs[0]
    res = {}
    for name in args.designs:
        nparam = sum(p.numel() for p in trainers[name].model.parameters())
        res[name] = {
            "params": nparam,
            "s_per_step": float(np.median(train_s[name])),
            "s_per_ddim_step_16x196": float(np.median(sample_s[name])),
            "train_ratio_vs_" + base: float(np.median(np.array(train_s[name]) / np.array(train_s[base]))),
            "sample_ratio_vs_" + base: float(np.median(np.array(sample_s[name]) / np.array(sample_s[base]))),
        }
        print(name, json.dumps({k: round(v, 4) if isinstance(v, float) else v
                                for k, v in res[name].items()}))
    old = json.loads((out / "speed.json").read_text()) if (out / "speed.json").exists() else {}
    old.update({"threads": args.threads, "designs": {**old.get("designs", {}), **res}})
    (out / "speed.json").write_text(json.dumps(old, indent=2))
    return 0


def cmd_train(args) -> int:
    from mic_sim.prior.gait_eval import gait_eval
    from mic_sim.prior.train import Trainer

    torch.set_num_threads(args.threads)
    out = Path(args.out)
    speed = json.loads((out / "speed.json").read_text())["designs"].get(args.design, {})
    cfg = train_config(args.design)
    cfg.eval_every = args.eval_every
    data, stats, enc = _data(args.data, cfg)
    val, _, _ = _data(args.data, cfg, "val")
    run = out / args.design
    tr = Trainer(cfg, data, run, val, stats=stats, text_encoder=enc,
                 info={"bakeoff": {"train_s": args.train_s, **speed}},
                 evaluator=lambda prior: gait_eval(prior, steps=(10,), samples=2))
    if (run / "last.pt").exists():
        tr.load()
    tr.run(progress=not args.no_progress, train_budget_s=args.train_s)
    print(f"{args.design}: {tr.step} steps, {tr.elapsed:.0f} s of training")
    return 0


def cmd_report(args) -> int:
    from mic_sim.prior.evaluate import evaluate
    from mic_sim.prior.gait_eval import gait_eval
    from mic_sim.prior.model import load_prior

    torch.set_num_threads(args.threads)
    out = Path(args.out)
    speed = json.loads((out / "speed.json").read_text())["designs"]
    rows = {}
    for name in args.designs:
        path = out / name / "prior.pt"
        if not path.exists():
            print(f"{name}: not trained, skipped")
            continue
        prior = load_prior(path)
        g = gait_eval(prior, steps=(10, 50), samples=4)
        q = evaluate(prior, args.data, n=args.n, steps=50, speed_check=False, simulate=True)
        rows[name] = {"steps": prior.info.get("steps"), "train_wall_s": prior.info.get("train_wall_s"),
                      **speed.get(name, {}), "gait": g,
                      "test": {"skating_vs_real": q["skating_ratio_vs_real"],
                               "max_acc_vs_real": q["max_acc_vs_real"],
                               "sim_pass": q["simulation"]["generated"]["pass_rate"],
                               "sim_pass_real": q["simulation"]["real"]["pass_rate"],
                               "bone_dev_p95": q["generated"]["bone_rel_dev_p95"],
                               "run_over_walk": q["text"]["run_over_walk"]}}
        print(name, json.dumps(rows[name]["test"]))
    (out / "bakeoff.json").write_text(json.dumps(rows, indent=2))
    text = markdown(rows)
    if args.overfit:
        text += "\n" + overfit_markdown(Path(args.overfit))
    (out / "bakeoff.md").write_text(text)
    print(text)
    return 0


def markdown(rows: dict) -> str:
    head = ("| design | params | s/step | steps | DDIM | walk planted ↑ | walk stance slide ↓ | "
            "walk skating ↓ | walk bone p95 ↓ | unseen walk planted | unseen walk slide | "
            "test skating / real | test max acc / real | sim pass | s / DDIM step 16x196 |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for name, r in rows.items():
        for sk in ("ddim10", "ddim50"):
            ws, wu = r["gait"][sk]["walk_seen"], r["gait"][sk]["walk_unseen"]
            lines.append(
                f"| {name} | {r['params'] / 1e6:.2f} M | {r.get('s_per_step', float('nan')):.2f} | "
                f"{r['steps']} | {sk[4:]} | {ws['planted_share']:.3f} | {ws['stance_slide']:.3f} | "
                f"{ws['skating_ratio']:.3f} | {ws['bone_dev_p95']:.3f} | {wu['planted_share']:.3f} | "
                f"{wu['stance_slide']:.3f} | "
                f"{r['test']['skating_vs_real']:.2f}x | {r['test']['max_acc_vs_real']:.2f}x | "
                f"{r['test']['sim_pass']:.2f} | {r.get('s_per_ddim_step_16x196', float('nan')):.3f} |")
    return "\n".join(lines) + "\n"


# overfit_<name>.json files (benchmarks/prior_overfit.py, or its first probe's layout) -> one table
OVERFIT_KEYS = (("sample", "gen10", "sample_ddim10"), ("sample", "gen50", "sample_ddim50"),
                ("SDEdit t=80", "sdedit_t80", "sdedit_t80"), ("SDEdit t=180", "sdedit_t180", "sdedit_t180"))


def overfit_markdown(folder: Path) -> str:
    """The overfit runs stored in ``folder`` as a markdown table (planted share / bone p95 per mode)."""
    files = sorted(folder.glob("overfit_*.json"))
    if not files:
        return ""
    names = [f"{a} {b[-2:] if a == 'sample' else ''}".strip() for a, b, _ in OVERFIT_KEYS]
    head = "| run | steps | " + " | ".join(f"{n} planted / bone p95" for n in names) + " |"
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for f in files:
        r = json.loads(f.read_text())
        cells = []
        for _, old, new in OVERFIT_KEYS:
            m = r.get(new) or r.get(old)
            cells.append(f"{m['planted_share']:.3f} / {m['bone_dev_p95']:.3f}" if m else "—")
        lines.append(f"| {f.stem[len('overfit_'):]} | {r['steps']} | " + " | ".join(cells) + " |")
    reals = [r.get("real") or r.get("real_first96") for r in map(lambda f: json.loads(f.read_text()), files)]
    real = next((r for r in reals if r), None)
    if real:
        lines.append(f"| (the 32 clips themselves) | | {real['planted_share']:.3f} / "
                     f"{real['bone_dev_p95']:.3f} | | | |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    for name in ("speed", "train", "report"):
        p = sub.add_parser(name)
        p.add_argument("--data", required=True)
        p.add_argument("--out", required=True)
        p.add_argument("--threads", type=int, default=1)
        if name != "train":
            p.add_argument("--designs", nargs="+", default=list(DESIGNS))
    sp = sub.choices["speed"]
    sp.add_argument("--repeats", type=int, default=3)
    sp.add_argument("--train-steps", type=int, default=3)
    sp.add_argument("--ddim", type=int, default=5)
    tp = sub.choices["train"]
    tp.add_argument("--design", required=True, choices=list(DESIGNS))
    tp.add_argument("--train-s", type=float, required=True,
                    help="training time of the run (optimiser steps only, summed over resumes)")
    tp.add_argument("--eval-every", type=int, default=500, help="steps between gait evaluations")
    tp.add_argument("--no-progress", action="store_true")
    sub.choices["report"].add_argument("--n", type=int, default=64, help="test captions")
    sub.choices["report"].add_argument("--overfit", default=None,
                                       help="folder with overfit_*.json to tabulate as well")
    tab = sub.add_parser("tables", help="rewrite bakeoff.md from bakeoff.json (+ overfit) computing nothing")
    tab.add_argument("--out", required=True)
    tab.add_argument("--overfit", default=None)
    args = ap.parse_args(argv)
    commands = {"speed": cmd_speed, "train": cmd_train, "report": cmd_report, "tables": cmd_tables}
    return commands[args.cmd](args)


def cmd_tables(args) -> int:
    out = Path(args.out)
    text = markdown(json.loads((out / "bakeoff.json").read_text()))
    if args.overfit:
        text += "\n" + overfit_markdown(Path(args.overfit))
    (out / "bakeoff.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
