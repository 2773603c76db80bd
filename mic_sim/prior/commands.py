"""``mic-sim prior train`` / ``mic-sim prior speed`` / ``mic-sim generate``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser("prior", help="train / benchmark the text-to-motion diffusion prior")
    sub = p.add_subparsers(dest="prior_command", metavar="SUBCOMMAND")
    t = sub.add_parser("train", help="train the prior on a dataset folder (resumable)")
    t.add_argument("--data", required=True, help="dataset folder from `mic-sim data prepare`")
    t.add_argument("--out", required=True, help="checkpoint folder (last.pt, prior.pt, loss.csv, loss.png)")
    t.add_argument("--steps", type=int, default=None, help="total optimisation steps (default 4000)")
    t.add_argument("--batch", type=int, default=32)
    t.add_argument("--lr", type=float, default=None)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    t.add_argument("--latent-dim", type=int, default=None)
    t.add_argument("--layers", type=int, default=None)
    t.add_argument("--heads", type=int, default=None)
    t.add_argument("--ff-size", type=int, default=None)
    t.add_argument("--dropout", type=float, default=None)
    t.add_argument(
        "--no-mask-frames", action="store_true", help="train without the padding mask (as MDM 2022)"
    )
    t.add_argument(
        "--parameterization",
        choices=["x0", "skip"],
        default="skip",
        help="x0: head output is x0 (MDM); skip: x0 = sqrt(ab) x_t + sqrt(1-ab) head (default)",
    )
    t.add_argument(
        "--temporal-conv", type=int, default=0, help="kernel of the residual temporal convs (0: off)"
    )
    t.add_argument("--arch", choices=["transformer", "unet"], default="transformer",
                   help="denoiser: MDM-structured transformer (default) or the 1-D conv U-Net")
    t.add_argument("--patch", type=int, default=None, help="transformer: frames per token (default 1)")
    t.add_argument("--unet-channels", type=int, nargs="+", default=None,
                   help="U-Net channels per level, full rate first (default 128 192 256)")
    t.add_argument("--unet-blocks", type=int, default=None, help="U-Net residual blocks per level (2)")
    t.add_argument("--unet-kernel", type=int, default=None, help="U-Net temporal kernel (default 5)")
    t.add_argument("--xt-mix", action="store_true",
                   help="U-Net: a per-frame linear map of x_t across channels into x0 (xt_mix)")
    t.add_argument("--xt-highpass", type=int, default=None,
                   help="U-Net: kernel of a direct x_t filter into x0 scaled by 1/sqrt(1-alpha_bar) (0 off)")
    t.add_argument("--unet-attn-layers", type=int, default=None,
                   help="transformer layers at the U-Net bottleneck (default 2)")
    t.add_argument("--group-weight", action="append", default=[], metavar="GROUP=W",
                   help="x0-loss weight of a feature group (root, rot_vel, lin_vel, root_y, ric, rot6d, "
                        "local_vel, foot); repeat for several")
    t.add_argument("--source-weight", action="append", default=[], metavar="SOURCE=W",
                   help="clip sampling weight of a data source (default 1), e.g. lowmotion=40")
    t.add_argument("--emphasis", action="append", default=[], metavar="GROUP=F",
                   help="divide a feature group's std by F (F times more variance in features_norm), "
                        "e.g. ric=3 root=3")
    t.add_argument("--eval-every", type=int, default=None,
                   help="steps between gait evaluations of the EMA prior (gait_curve.json/.png; 0: off)")
    t.add_argument("--min-len", type=int, default=None, help="shortest training crop in rows (default 40)")
    t.add_argument("--max-len", type=int, default=None, help="longest training crop in rows (default 196)")
    t.add_argument("--full-clip-prob", type=float, default=None,
                   help="probability of training on the whole clip instead of a crop (default 0.5)")
    t.add_argument(
        "--loss-weighting",
        choices=["x0", "v"],
        default="v",
        help="x0: MDM's plain x0 MSE; v: x0 MSE / (1 - alpha_bar_t) (default, for --parameterization skip)",
    )
    t.add_argument("--foot-contact-weight", type=float, default=0.0,
                   help="weight of MDM's foot-contact loss on decoded joints, per (m/s)^2 (default 0)")
    t.add_argument("--velocity-weight", type=float, default=0.0,
                   help="weight of MDM's joint-velocity loss on decoded joints, per (m/s)^2 (default 0)")
    t.add_argument("--bone-weight", type=float, default=0.0,
                   help="weight of the bone-length loss on decoded joints, per m^2 (default 0; a 3 cm error "
                        "is 9e-4 m^2)")
    t.add_argument("--init-from", default=None,
                   help="warm start from another run's last.pt, or from an exported prior such as the "
                        "shipped default.pt (weights only)")
    t.add_argument("--warmup", type=int, default=None, help="LR warm-up steps (default 200)")
    t.add_argument("--text-encoder", default="minilm", help="'minilm' or 'hash-<dim>'")
    t.add_argument("--ckpt-every", type=int, default=None, help="steps between checkpoints (default 200)")
    t.add_argument("--max-steps", type=int, default=None, help="stop this invocation after N more steps")
    t.add_argument(
        "--time-budget-min", type=float, default=None, help="stop (and checkpoint) after M minutes"
    )
    t.add_argument("--threads", type=int, default=2, help="torch.set_num_threads")
    t.add_argument("--bf16", action="store_true", help="bf16 autocast (CPU)")
    t.add_argument("--device", default="cpu", help="torch device of the model and batches (cpu, cuda)")
    t.add_argument("--no-progress", action="store_true")
    t.set_defaults(func=_train)

    s = sub.add_parser("speed", help="measure training steps/s for model widths")
    s.add_argument("--batch", type=int, default=32)
    s.add_argument("--frames", type=int, nargs="+", default=[196, 100])
    s.add_argument("--widths", type=int, nargs="+", default=[128, 256])
    s.add_argument("--layers", type=int, default=4)
    s.add_argument("--steps", type=int, default=3)
    s.add_argument("--threads", type=int, default=2)
    s.add_argument("--bf16", action="store_true")
    s.set_defaults(func=_speed)
    p.set_defaults(func=lambda a: p.print_help() or 2)

    g = subparsers.add_parser("generate", help="sample motions from the prior for a text prompt")
    g.add_argument("--prompt", required=True, action="append", help="text prompt (repeat for several)")
    g.add_argument("--n", type=int, default=4, help="samples per prompt")
    g.add_argument("--out", required=True, help="output folder")
    g.add_argument("--length", type=int, default=120, help="feature rows = frames at 20 fps (<= 196)")
    g.add_argument("--steps", type=int, default=50, help="DDIM steps")
    g.add_argument("--eta", type=float, default=0.0)
    g.add_argument("--spacing", choices=("leading", "trailing"), default=None,
                   help="DDIM timestep spacing (default: the prior's: trailing for ours, leading for "
                   "official MDM)")
    g.add_argument("--guidance", type=float, default=2.5)
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--prior", default=None, help="checkpoint, or official:CKPT for an official MDM "
                   "checkpoint (default: $MIC_SIM_PRIOR or the shipped one)")
    _add_official_flags(g)
    g.add_argument("--threads", type=int, default=2)
    g.add_argument("--device", default="cpu", help="torch device to sample on (cpu, cuda)")
    g.add_argument("--no-plot", action="store_true")
    g.set_defaults(func=_generate)

    from .evaluate import add_arguments, run

    e = sub.add_parser("evaluate", help="evaluate a prior on a dataset's test split")
    add_arguments(e)
    e.set_defaults(func=run)


def _add_official_flags(p) -> None:
    """--stats / --clip: the rest of the official stack for ``--prior official:CKPT``."""
    p.add_argument("--stats", default=None,
                   help="with --prior official:CKPT: HumanML3D folder whose Mean.npy / Std.npy MDM uses")
    p.add_argument("--clip", default=None,
                   help="with --prior official:CKPT: CLIP ViT-B/32 weights (OpenAI's ViT-B-32.pt or a "
                        "Hugging Face folder; default: the checkpoint's own, $MIC_SIM_CLIP or the caches)")


def _train(args: argparse.Namespace) -> int:
    import torch

    from mic_sim.data.humanml3d import is_humanml3d_dir
    from mic_sim.motion.stats import FeatureStats

    from .denoiser import DenoiserConfig
    from .train import TrainConfig, TrainData, Trainer, emphasised_stats, make_text_encoder, write_json

    torch.set_num_threads(args.threads)
    out = Path(args.out)
    data_dir = Path(args.data)
    if (out / "last.pt").exists() and not args.resume:
        print(f"error: {out / 'last.pt'} exists; pass --resume to continue or choose another --out")
        return 2
    if args.resume and not (out / "last.pt").exists():
        print(f"error: --resume but {out / 'last.pt'} does not exist")
        return 2
    if args.resume:
        saved = torch.load(out / "last.pt", map_location="cpu", weights_only=True)["train_config"]
        cfg = TrainConfig.from_dict(saved)
        if args.steps is not None:
            cfg.steps = args.steps
    else:
        mdict = DenoiserConfig().to_dict()
        for key, val in [
            ("latent_dim", args.latent_dim),
            ("layers", args.layers),
            ("heads", args.heads),
            ("ff_size", args.ff_size),
            ("dropout", args.dropout),
        ]:
            if val is not None:
                mdict[key] = val
        for key, val in [
            ("patch", args.patch),
            ("unet_channels", args.unet_channels),
            ("unet_blocks", args.unet_blocks),
            ("unet_kernel", args.unet_kernel),
            ("unet_attn_layers", args.unet_attn_layers),
            ("xt_highpass", args.xt_highpass),
        ]:
            if val is not None:
                mdict[key] = val
        if args.xt_mix:
            mdict["xt_mix"] = True
        mdict["arch"] = args.arch
        if args.no_mask_frames:
            mdict["mask_frames"] = False
        mdict["parameterization"] = args.parameterization
        mdict["temporal_conv"] = args.temporal_conv
        cfg = TrainConfig(
            batch=args.batch, seed=args.seed, text_encoder=args.text_encoder, bf16=args.bf16, model=mdict
        )
        if args.steps is not None:
            cfg.steps = args.steps
        if args.lr is not None:
            cfg.lr = args.lr
        if args.ckpt_every is not None:
            cfg.ckpt_every = args.ckpt_every
        cfg.loss_weighting = args.loss_weighting
        cfg.foot_contact_weight = args.foot_contact_weight
        cfg.velocity_weight = args.velocity_weight
        cfg.bone_weight = args.bone_weight
        if args.warmup is not None:
            cfg.warmup = args.warmup
        cfg.group_weights = _pairs(args.group_weight, "--group-weight")
        cfg.source_weights = _pairs(args.source_weight, "--source-weight")
        cfg.emphasis = _pairs(args.emphasis, "--emphasis")
        for key, val in [("min_len", args.min_len), ("max_len", args.max_len),
                         ("full_clip_prob", args.full_clip_prob)]:
            if val is not None:
                setattr(cfg, key, val)
    if args.eval_every is not None:
        cfg.eval_every = args.eval_every
    enc = make_text_encoder(cfg.text_encoder, cache_path=out / "text_cache.pt")
    cfg.model["text_dim"] = enc.dim
    stats = emphasised_stats(FeatureStats.load(data_dir / "stats.npz"), cfg.emphasis)
    train = TrainData.from_dir(data_dir, "train", enc, cfg.min_len, cfg.max_len, stats)
    hml_val = is_humanml3d_dir(data_dir) and (data_dir / "val.txt").exists()
    has_val = (data_dir / "val.npz").exists() or hml_val  # our val.npz, or a HumanML3D folder's val.txt
    val = TrainData.from_dir(data_dir, "val", enc, cfg.min_len, cfg.max_len, stats) if has_val else None
    manifest = {}
    if (data_dir / "manifest.json").exists():
        m = json.loads((data_dir / "manifest.json").read_text())
        manifest = {"splits": m.get("splits"), "sources": sorted(m.get("sources", {}))}
    info = {
        # the folder's name only: a checkpoint must not carry this machine's paths
        "data_dir": data_dir.resolve().name,
        "dataset": manifest,
        "train_clips": len(train),
        "train_clips_dropped_short": train.dropped,
        "unique_train_captions": len(train.captions),
        "text_encoder": enc.name,
        "threads": args.threads,
    }
    evaluator = None
    if cfg.eval_every:
        from .gait_eval import gait_eval

        def evaluator(prior):
            return gait_eval(prior)

    trainer = Trainer(cfg, train, out, val, stats=stats, text_encoder=enc, info=info, evaluator=evaluator,
                      device=args.device)
    trainer.info["source_shares"] = {k: round(v, 4) for k, v in train.source_shares().items()}
    if args.init_from and not args.resume:
        trainer.init_from(args.init_from)
    if args.resume:
        trainer.load()
        print(f"resumed at step {trainer.step}/{cfg.steps}")
    write_json(out / "train_config.json", {"train_config": cfg.__dict__, "info": info})
    nparam = sum(p.numel() for p in trainer.model.parameters())
    print(f"{len(train)} train clips, {len(train.captions)} captions, model {nparam / 1e6:.2f} M params")
    trainer.run(
        max_steps=args.max_steps,
        progress=not args.no_progress,
        time_budget_s=None if args.time_budget_min is None else 60 * args.time_budget_min,
    )
    print(f"stopped at step {trainer.step}/{cfg.steps}; prior: {out / 'prior.pt'}")
    return 0


def _pairs(items: list[str], flag: str) -> dict[str, float]:
    """["a=1.5", "b=2"] -> {"a": 1.5, "b": 2.0}, with a clear message for a malformed item."""
    out = {}
    for item in items:
        name, sep, val = item.partition("=")
        try:
            if not sep or not name:
                raise ValueError
            out[name] = float(val)
        except ValueError:
            raise SystemExit(f"error: {flag} takes NAME=NUMBER, got {item!r}") from None
    return out


def _speed(args: argparse.Namespace) -> int:
    from .train import measure_speed

    for row in measure_speed(
        args.widths,
        args.frames,
        layers=args.layers,
        batch=args.batch,
        steps=args.steps,
        threads=args.threads,
        bf16=args.bf16,
    ):
        print(json.dumps(row))
    return 0


def _generate(args: argparse.Namespace) -> int:
    from .generate import generate
    from .official import prior_spec_from_args

    generate(
        args.prompt,
        args.n,
        args.out,
        length=args.length,
        steps=args.steps,
        eta=args.eta,
        spacing=args.spacing,
        guidance=args.guidance,
        seed=args.seed,
        prior_path=prior_spec_from_args(args),
        threads=args.threads,
        plot=not args.no_plot,
        device=args.device,
    )
    return 0
