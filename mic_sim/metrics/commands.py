"""``mic-sim evaluator train`` / ``mic-sim evaluator eval``: our text-motion evaluator and the real-data
reference row (test split vs itself / the training split)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np


def real_data_reference(data_dir, evaluator=None, seed: int = 0, max_len: int = 196) -> dict:
    """Sanity row on real motions: skating and max acc of the test split; the evaluator's R-precision
    and matching score of test motions vs one random caption each (batches of 32, drop_last);
    FID(test, train), FID(test half, other half); Diversity of the test split."""
    from ..data.dataset import MotionDataset
    from . import diversity, fid, max_acceleration, r_precision, skating_ratio
    from .evaluator import evaluator_description, load_evaluator

    ev = evaluator if evaluator is not None else load_evaluator()
    rng = np.random.default_rng(seed)
    test, train = MotionDataset(data_dir, "test"), MotionDataset(data_dir, "train")
    out: dict = {"data": str(data_dir), "test_clips": len(test), "train_clips": len(train)}
    lens = np.minimum(test.lengths, max_len)
    joints = np.zeros((len(test), max_len, 22, 3), dtype=np.float32)
    for k, clip in enumerate(test):
        joints[k, : lens[k]] = clip.joints[: lens[k]]
    out["skating"] = float(skating_ratio(joints, lens).mean())
    out["max_acc"] = float(max_acceleration(joints, lens).mean())
    f_test, l_test = test.padded_features(max_len)
    f_train, l_train = train.padded_features(max_len)
    e_test = ev.embed_motion(f_test, l_test)
    e_train = ev.embed_motion(f_train, l_train)
    pick = [int(rng.integers(len(c))) for c in test.captions]
    if test.tokens is not None and hasattr(ev, "embed_tokens"):
        # a HumanML3D folder's own tokens of the chosen caption (how MDM feeds the T2M evaluator)
        t_emb = ev.embed_tokens([test.tokens[k][i] for k, i in enumerate(pick)])
    else:
        t_emb = ev.embed_text([test.captions[k][i] for k, i in enumerate(pick)])
    top, match = r_precision(t_emb, e_test, rng=rng)
    out.update({"r_precision_top1": float(top[0]), "r_precision_top2": float(top[1]),
                "r_precision_top3": float(top[2]), "matching_score": match,
                "r_precision_chance_top3": 3 / 32})
    # mismatched pairs (captions shuffled) give the chance level of this evaluator
    top_s, match_s = r_precision(t_emb[rng.permutation(len(t_emb))], e_test, rng=rng)
    out.update({"shuffled_r_precision_top3": float(top_s[2]), "shuffled_matching_score": match_s})
    out["fid_test_vs_train"] = fid(e_test, e_train)
    # halves by take, so a clip and its mirror stay on the same side
    takes = sorted(set(test.takes))
    half = set(rng.permutation(takes)[: len(takes) // 2])
    side = np.array([t in half for t in test.takes])
    out["fid_test_half_vs_half"] = fid(e_test[side], e_test[~side])
    out["diversity_test"] = diversity(e_test, rng, min(300, len(e_test)))
    out["diversity_train"] = diversity(e_train, rng, min(300, len(e_train)))
    out["evaluator"] = evaluator_description(ev)
    return out


def cmd_train(args) -> int:
    from .evaluator import EVALUATOR_FILE, train_evaluator

    out = Path(args.out or EVALUATOR_FILE)
    ev = train_evaluator(args.data, out=out, epochs=args.epochs, batch_size=args.batch_size, lr=args.lr,
                         hidden=args.hidden, dim=args.dim, seed=args.seed, max_minutes=args.minutes,
                         threads=args.threads)
    print(f"saved {out} ({out.stat().st_size / 1e6:.2f} MB); best epoch {ev.meta['best_epoch']} "
          f"val R@3 {ev.meta['val_r3']:.3f}; {ev.meta['minutes']} min")
    ref = None
    if not args.no_reference:
        ref = real_data_reference(args.data, ev, seed=args.seed)
        print(json.dumps(ref, indent=1))
    card = out.with_name(out.stem + "_CARD.md")
    card.write_text(model_card(ev, ref))
    print(f"wrote {card}")
    return 0


def model_card(ev, ref: dict | None) -> str:
    """A short markdown card: what the evaluator is, how it was trained, its real-data reference row."""
    m, c = ev.meta, ev.config
    lines = [
        "# mic-sim text-motion evaluator", "",
        "Our stand-in for the T2M evaluator (FID / Diversity / R-precision / matching score), trained by",
        "`mic-sim evaluator train`; see `mic_sim/metrics/evaluator.py`.", "",
        f"- motion side: 259-d normalised features (foot contacts dropped) -> 2 x Conv1d(stride 2) -> BiGRU "
        f"({c['hidden']}) -> {c['dim']}-d unit vector",
        f"- text side: frozen all-MiniLM-L6-v2 (384-d) -> MLP -> {c['dim']}-d unit vector",
        f"- loss: {c['loss']} (learned temperature), negatives with the same caption masked",
        f"- data: {m.get('data')} train split ({m.get('train_clips')} clips), selection on val R@3 "
        f"({m.get('val_clips')} clips); best epoch {m.get('best_epoch')} of {m.get('epochs_run')}, "
        f"val R@3 {m.get('val_r3', float('nan')):.3f}; {m.get('minutes')} min on CPU",
        "- FID reference statistics of the test split are stored in the checkpoint",
        "- weights stored in float16; distances live on the unit sphere (not comparable with T2M values)", "",
    ]
    if ref:
        lines += ["## Real-data reference row", "", "| metric | value |", "|---|---|"]
        lines += [f"| {k} | {v:.4f} |" if isinstance(v, float) else f"| {k} | {v} |" for k, v in ref.items()]
        lines.append("")
    return "\n".join(lines)


def cmd_eval(args) -> int:
    from .evaluator import load_evaluator

    spec = args.evaluator or os.environ.get("MIC_SIM_EVALUATOR")
    if spec and spec.startswith("t2m:") and ",data=" not in spec:
        spec += f",data={args.data}"  # the T2M evaluator takes its caption tokens from --data
    ref = real_data_reference(args.data, load_evaluator(spec), seed=args.seed)
    text = json.dumps(ref, indent=1)
    print(text)
    if args.json:
        Path(args.json).write_text(text + "\n")
    return 0


def register(subparsers) -> None:
    ev = subparsers.add_parser("evaluator", help="text-motion evaluator for FID / R-precision / diversity")
    sub = ev.add_subparsers(dest="evaluator_command", metavar="SUBCOMMAND")
    p = sub.add_parser("train", help="train the evaluator on a dataset's train split")
    p.add_argument("--data", default=os.environ.get("MIC_SIM_DATA"),
                   required="MIC_SIM_DATA" not in os.environ,
                   help="dataset folder (mic-sim data prepare; default $MIC_SIM_DATA)")
    p.add_argument("--out", default=None, help="checkpoint path (default: the shipped one)")
    p.add_argument("--epochs", type=int, default=60)
    p.add_argument("--minutes", type=float, default=14.0, help="stop after this much wall time")
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--hidden", type=int, default=128)
    p.add_argument("--dim", type=int, default=256)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1: CPU is shared)")
    p.add_argument("--no-reference", action="store_true", help="skip the real-data reference row")
    p.set_defaults(func=cmd_train)
    p = sub.add_parser("eval", help="real-data reference row (test vs itself / train)")
    p.add_argument("--data", default=os.environ.get("MIC_SIM_DATA"),
                   required="MIC_SIM_DATA" not in os.environ,
                   help="dataset folder (default $MIC_SIM_DATA)")
    p.add_argument("--evaluator", default=None,
                   help="checkpoint, or t2m:DIR for the official T2M evaluator (default: $MIC_SIM_EVALUATOR "
                        "or the shipped one)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default=None, help="also write the row to this JSON file")
    p.set_defaults(func=cmd_eval)
    ev.set_defaults(func=lambda a: (ev.print_help(), 2)[1])
