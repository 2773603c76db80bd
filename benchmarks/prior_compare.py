"""Two or more priors side by side in one run: text-motion metrics, gait and sampling cost (issue #17).

    python benchmarks/prior_compare.py --data DATA_DIR --out FILE.json [--markdown FILE.md] PRIOR [PRIOR ...]
        [--names A B]
    python benchmarks/prior_compare.py --speed-only PRIOR [PRIOR ...] [--names A B] [--repeats 5]

For each prior, on the same ``--n`` test captions at their clips' lengths (seeds 0..n-1, DDIM 50, CFG 2.5):
FID against the evaluator's real test statistics, Diversity, R-precision top 1/2/3 (batches of 32) and
the mean text-motion matching distance, with the project's own evaluator (``mic_sim.metrics.evaluator``;
real test clips give the reference row); plus ``mic_sim.prior.gait_eval`` at DDIM 10 and 50, and the
seconds per DDIM step of 16 x 196 (CFG batched), measured interleaved across the priors with
``--threads`` 1 and 2 (medians of ``--repeats``; the machine's speed drifts, so compare ratios).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch


def text_metrics(prior, ev, clips, prompts, lengths, batch: int = 16) -> dict:
    from mic_sim.metrics.evaluator import generative_metrics

    feats = []
    for a in range(0, len(prompts), batch):
        chunk = prompts[a:a + batch]
        with torch.no_grad():
            x = prior.sample(chunk, lengths[a:a + batch], list(range(a, a + len(chunk))), steps=50)
        j = prior.to_joints(x).cpu().numpy()
        for k in range(len(j)):
            feats.append(j[k, : lengths[a + k]])
    frames = max(lengths)
    joints = np.zeros((len(feats), frames, 22, 3), np.float32)
    for i, j in enumerate(feats):
        joints[i, : len(j)] = j
        joints[i, len(j):] = j[-1]
    gen = ev.embed_joints(joints, np.array(lengths))
    text = ev.embed_text(prompts)
    m = generative_metrics(gen, text, gen, np.random.default_rng(0))
    return {"fid": float(ev.fid_to_reference(gen, "test")), "diversity": float(m["diversity"]),
            **{k: float(v) for k, v in m.items() if k.startswith(("r_precision", "matching"))}}


def speed(priors: dict, threads: int, repeats: int, ddim: int = 5) -> dict:
    torch.set_num_threads(threads)
    times = {n: [] for n in priors}
    for rep in range(repeats + 1):
        for name, prior in priors.items():
            t0 = time.perf_counter()
            with torch.no_grad():
                prior.sample(["a person walks forward."] * 16, 196, 0, steps=ddim)
            if rep:
                times[name].append((time.perf_counter() - t0) / ddim)
    base = next(iter(priors))
    return {n: {"s_per_ddim_step": float(np.median(t)),
                f"ratio_vs_{base}": float(np.median(np.array(t) / np.array(times[base])))}
            for n, t in times.items()}


GAIT_COLS = ("planted_share", "stance_slide", "skating_ratio", "bone_dev_p95", "root_speed")


def markdown(res: dict) -> str:
    """The comparison as markdown tables (text metrics, gait per group and DDIM steps, speed)."""
    names = list(res["priors"])
    lines = [f"# Priors side by side ({res['n']} test captions, DDIM 50, CFG 2.5; {res['evaluator']})", "",
             "Written by `python benchmarks/prior_compare.py`; every number below is read from its JSON.", "",
             "| | FID ↓ | Diversity → | R-prec top 1 ↑ | top 3 ↑ | matching ↓ |", "|---|---|---|---|---|---|"]
    for name, t in [("real test motions", res["real"])] + [(n, res["priors"][n]["text"]) for n in names]:
        lines.append(f"| {name} | {t['fid']:.3f} | {t['diversity']:.3f} | {t['r_precision_top1']:.3f} | "
                     f"{t['r_precision_top3']:.3f} | {t['matching_score']:.3f} |")
    lines += ["", "Gait (`mic_sim.prior.gait_eval`: 4 samples per prompt, 120 rows):", "",
              "| prior | DDIM | group | " + " | ".join(GAIT_COLS) + " | stand-low-stand |",
              "|---|---|---|" + "---|" * (len(GAIT_COLS) + 1)]
    for n in names:
        for sk, groups in res["priors"][n]["gait"].items():
            for g, m in groups.items():
                if isinstance(m, dict):
                    low = f"{m['stand_low_stand']:.2f} (below 0.5 m: {m['head_below_0.5']:.2f})" \
                        if "stand_low_stand" in m else ""
                    lines.append(f"| {n} | {sk[4:]} | {g} | " + " | ".join(f"{m[c]:.3f}" for c in GAIT_COLS)
                                 + f" | {low} |")
    lines += ["", "Seconds per DDIM step, 16 x 196, CFG batched (medians of interleaved repeats):", "",
              "| threads | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for th, sp in res["speed"].items():
        base = names[0]
        lines.append(f"| {th[len('threads'):]} | " + " | ".join(
            f"{sp[n]['s_per_ddim_step']:.3f} ({sp[n][f'ratio_vs_{base}']:.2f}x)" for n in names) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    from mic_sim.data.dataset import MotionDataset
    from mic_sim.metrics.evaluator import generative_metrics, load_evaluator
    from mic_sim.motion.features import decode
    from mic_sim.prior.gait_eval import gait_eval
    from mic_sim.prior.model import load_prior

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("priors", nargs="+")
    ap.add_argument("--names", nargs="+", default=None)
    ap.add_argument("--data", default=None, help="dataset folder (not needed with --speed-only)")
    ap.add_argument("--speed-only", action="store_true",
                    help="only the interleaved seconds per DDIM step (prints the JSON, --out optional)")
    ap.add_argument("--n", type=int, default=128)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", default=None, help="the JSON (required unless --speed-only)")
    ap.add_argument("--markdown", default=None, help="also write the tables here")
    args = ap.parse_args(argv)
    names = args.names or args.priors
    if len(names) != len(args.priors):
        raise SystemExit("--names needs one name per prior")
    if not args.speed_only and (not args.data or not args.out):
        raise SystemExit("--data and --out are required (or --speed-only)")
    torch.set_num_threads(args.threads)
    priors = {n: load_prior(p) for n, p in zip(names, args.priors)}
    if args.speed_only:
        sp = {f"threads{t}": speed(priors, t, args.repeats) for t in (1, 2)}
        print(json.dumps(sp, indent=1))
        if args.out:
            with open(args.out, "w") as f:
                json.dump({"speed": sp, "priors": dict(zip(names, args.priors))}, f, indent=1)
        return 0
    ev = load_evaluator()
    ds = MotionDataset(args.data, "test")
    rng = np.random.default_rng(0)
    idx = rng.choice(len(ds), size=min(args.n, len(ds)), replace=False)
    clips = [ds[int(k)] for k in idx]
    prompts = [c.captions[int(rng.integers(len(c.captions)))] for c in clips]
    lengths = [min(c.length, 196) for c in clips]
    frames = max(lengths)
    real = np.zeros((len(clips), frames, 22, 3), np.float32)
    for i, c in enumerate(clips):
        j = decode(c.features[: lengths[i]].astype(np.float64))
        real[i, : len(j)] = j
        real[i, len(j):] = j[-1]
    rg = ev.embed_joints(real, np.array(lengths))
    m = generative_metrics(rg, ev.embed_text(prompts), rg, np.random.default_rng(0))
    res = {"n": len(clips), "evaluator": ev.describe() if hasattr(ev, "describe") else str(ev),
           "real": {"fid": float(ev.fid_to_reference(rg, "test")), "diversity": float(m["diversity"]),
                    **{k: float(v) for k, v in m.items() if k.startswith(("r_precision", "matching"))}},
           "priors": {}}
    for name, prior in priors.items():
        t0 = time.time()
        res["priors"][name] = {"path": args.priors[names.index(name)],
                               "text": text_metrics(prior, ev, clips, prompts, lengths),
                               "gait": gait_eval(prior, steps=(10, 50), samples=4)}
        print(name, json.dumps(res["priors"][name]["text"]), f"{time.time() - t0:.0f} s", flush=True)
    res["speed"] = {f"threads{t}": speed(priors, t, args.repeats) for t in (1, 2)}
    print(json.dumps(res["speed"], indent=1))
    with open(args.out, "w") as f:
        json.dump(res, f, indent=1)
    if args.markdown:
        with open(args.markdown, "w") as f:
            f.write(markdown(res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
