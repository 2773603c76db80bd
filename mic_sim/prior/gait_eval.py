"""Gait of a prior's samples on a fixed prompt set: the measure priors are judged on.

A lower validation loss does not mean a prior that walks (run 9 had a better one and steered worse),
so designs and training curves are read off generated motion: ``gait_eval(prior)`` samples fixed
prompts with fixed seeds and returns the gait measures of ``mic_sim.metrics.gait`` per prompt group:

* ``walk_seen``: walking captions that occur in the training data;
* ``walk_unseen``: walking prompts that occur nowhere in it (checked by a test against our captions);
* ``run``: running prompts (seen and unseen), for speed and flight;
* ``low``: roll and duck prompts (HSI-2's head below 0.5 m and back above 1.5 m, asked of each sample);
* ``crawl``: crawling prompts (the head should stay low).

``python -m mic_sim.prior.gait_eval --prior CKPT [--steps 10 50]`` prints the table; the trainer calls
:func:`gait_eval` every ``eval_every`` steps to write the curve of these measures against steps.
Deterministic: seeds are fixed per prompt and sample.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

__all__ = ["GAIT_PROMPTS", "gait_eval", "low_motion_measures", "format_table", "main"]

GAIT_PROMPTS: dict[str, tuple[str, ...]] = {
    "walk_seen": (
        "a person walks forward.",
        "someone walks straight ahead.",
        "a figure walks.",
        "a person walks forward and turns left.",
    ),
    "walk_unseen": (
        "a man is walking forward at a steady pace.",
        "a woman strolls ahead calmly.",
        "somebody walks across the room.",
        "the man walks slowly forward.",
    ),
    "run": ("a person runs forward.", "someone jogs straight ahead.", "a man sprints ahead."),
    "low": (
        "a person rolls forward on the floor and stands up.",
        "a person ducks down low and stands back up.",
        "somebody drops to the floor, rolls over and gets back up.",
    ),
    "crawl": ("a person crawls forward on hands and knees.", "a man crawls along the ground."),
}
LOW_GROUPS = ("low", "crawl")
HEAD = 15


def low_motion_measures(joints: np.ndarray, lengths: np.ndarray) -> dict[str, float]:
    """Share of samples whose head goes below 0.5 m at some frame while it is above 1.5 m at both
    the first and the last frame (HSI-2's stand -> low -> stand), the share that goes below 0.5 m at
    all, and the mean lowest head height."""
    ok, low = [], []
    for k in range(len(joints)):
        h = joints[k, : lengths[k], HEAD, 1]
        low.append(float(h.min()))
        ok.append(bool(h.min() < 0.5 and h[0] > 1.5 and h[-1] > 1.5))
    return {"stand_low_stand": float(np.mean(ok)), "head_below_0.5": float(np.mean(np.array(low) < 0.5)),
            "head_min_mean": float(np.mean(low))}


def gait_eval(
    prior,
    steps=(10, 50),
    samples: int = 4,
    length: int = 120,
    groups: dict[str, tuple[str, ...]] | None = None,
    seed: int = 0,
    batch: int = 32,
    spacing: str | None = None,
    guidance: float = 2.5,
    eta: float = 0.0,
) -> dict:
    """``{f"ddim{s}": {group: {measure: value}}}`` for every DDIM step count in ``steps``.

    ``spacing``: the DDIM timestep spacing (None: the prior's own, ``MotionPrior.spacing``).
    ``guidance`` (CFG scale) and ``eta`` (DDIM stochasticity) default to ``MotionPrior.sample``'s, which
    the benchmark uses; they are here to sweep the sampler on the same prompts and seeds.

    Sample ``m`` of prompt ``p`` in a group uses seed ``seed + 1000 * p + m``, the same for every
    prior and step count. The low-motion group also reports :func:`low_motion_measures`.
    """
    from mic_sim.metrics.gait import gait_summary

    groups = groups or GAIT_PROMPTS
    out: dict = {}
    for s in steps:
        res = {}
        t0 = time.perf_counter()
        for name, prompts in groups.items():
            ps = [p for p in prompts for _ in range(samples)]
            seeds = [seed + 1000 * i + m for i in range(len(prompts)) for m in range(samples)]
            joints = []
            for a in range(0, len(ps), batch):
                with torch.no_grad():
                    x = prior.sample(ps[a : a + batch], length, seeds[a : a + batch], steps=int(s),
                                     spacing=spacing, guidance=guidance, eta=eta)
                    joints.append(prior.to_joints(x).float().cpu().numpy())
            j = np.concatenate(joints).astype(np.float64)
            lens = np.full(len(j), length)
            g = gait_summary(j, lens)
            if name in LOW_GROUPS:
                g.update(low_motion_measures(j, lens))
            res[name] = {k: round(float(v), 4) for k, v in g.items()}
        res["wall_s"] = round(time.perf_counter() - t0, 2)
        out[f"ddim{s}"] = res
    return out


def format_table(result: dict) -> str:
    """A markdown table (one row per DDIM setting and group) of :func:`gait_eval`'s result."""
    cols = ("planted_share", "stance_slide", "skating_ratio", "bone_dev_p95", "root_stance_ratio",
            "toe_lift_p95", "root_speed", "stand_low_stand", "head_below_0.5")
    lines = ["| steps | group | " + " | ".join(cols) + " |", "|---|---|" + "---|" * len(cols)]
    for sk, res in result.items():
        for group, m in res.items():
            if not isinstance(m, dict):
                continue
            cells = [f"{m[c]:.3f}" if c in m else "" for c in cols]
            lines.append(f"| {sk} | {group} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mic_sim.prior.gait_eval",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--prior", default=None, help="checkpoint (default: $MIC_SIM_PRIOR or the shipped one)")
    ap.add_argument("--steps", type=int, nargs="+", default=[10, 50])
    ap.add_argument("--samples", type=int, default=4, help="samples per prompt")
    ap.add_argument("--length", type=int, default=120)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--spacing", choices=("leading", "trailing"), default=None,
                    help="DDIM timestep spacing (default: the prior's)")
    ap.add_argument("--guidance", type=float, default=2.5, help="classifier-free guidance scale")
    ap.add_argument("--eta", type=float, default=0.0, help="DDIM eta (0: deterministic)")
    ap.add_argument("--json", default=None, help="also write the result here")
    args = ap.parse_args(argv)
    from .model import load_prior

    torch.set_num_threads(args.threads)
    res = gait_eval(load_prior(args.prior), args.steps, args.samples, args.length, spacing=args.spacing,
                    guidance=args.guidance, eta=args.eta)
    print(format_table(res))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
