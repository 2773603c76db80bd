"""Evaluate a trained prior on the held-out test split.

``mic-sim prior evaluate --data DATA_DIR [--prior CKPT] --out DIR`` (or ``python -m mic_sim.prior.evaluate``);
``--prior official:CKPT --data HML_DIR`` evaluates the official MDM on HumanML3D's test split.

* unconstrained samples for ``--n`` test captions (DDIM ``--steps``, CFG 2.5) at the clips' lengths:
  foot-skating ratio and max acceleration (BENCHMARK-REFERENCE §3.1-3.2, via ``mic_sim.metrics``)
  relative to the real test motions (decoded from their features, so both pass the same codec);
* NaN check, root height, floor penetration, bone-length deviation from the canonical skeleton;
* the simulation check's pass rate (empty scene) of the generated and the real motions;
* text sensitivity: root speed of "run" vs "walk" prompts; wrist vs head height for "raise both hands";
* sampling wall time for 16 motions x 196 frames x 50 DDIM steps.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from .model import MotionPrior, load_prior

__all__ = ["evaluate", "motion_stats", "main"]

HEAD, LEFT_WRIST, RIGHT_WRIST = 15, 20, 21


def _metrics(joints: np.ndarray, lengths: np.ndarray) -> dict:
    from mic_sim.metrics.quality import max_acceleration, skating_ratio

    return {
        "skating_ratio": float(np.mean(skating_ratio(joints, lengths))),
        "max_acc": float(np.mean(max_acceleration(joints, lengths))),
    }


def motion_stats(joints: np.ndarray, lengths: np.ndarray) -> dict:
    """Plausibility numbers over the valid frames of joints (N, T, 22, 3)."""
    from mic_sim.motion.skeleton import CANONICAL_BONE_LENGTHS, PARENTS

    n, t = joints.shape[:2]
    valid = np.arange(t)[None] < lengths[:, None]
    root_y = joints[..., 0, 1][valid]
    min_y = joints[..., 1].min(-1)[valid]
    par = np.asarray(PARENTS)
    bones = np.linalg.norm(joints[..., 1:, :] - joints[..., par[1:], :], axis=-1)[valid]  # (V, 21)
    ref = np.asarray(CANONICAL_BONE_LENGTHS, dtype=np.float64).reshape(-1)
    ref = ref[1:] if ref.shape[0] == 22 else ref
    rel = np.abs(bones - ref[None]) / ref[None]
    speed = np.linalg.norm(np.diff(joints[:, :, 0, [0, 2]], axis=1), axis=-1) * 20.0
    sp = [float(speed[k, : max(lengths[k] - 1, 1)].mean()) for k in range(n)]
    return {
        "finite": bool(np.isfinite(joints).all()),
        "root_height_mean": float(root_y.mean()),
        "root_height_p05_p95": [float(np.percentile(root_y, 5)), float(np.percentile(root_y, 95))],
        "lowest_joint_mean": float(min_y.mean()),
        "frames_below_floor_5cm": float((min_y < -0.05).mean()),
        "bone_rel_dev_mean": float(rel.mean()),
        "bone_rel_dev_p95": float(np.percentile(rel, 95)),
        "root_speed_mean": float(np.mean(sp)),
    }


def _sim_summary(joints: np.ndarray, lengths: np.ndarray) -> dict:
    """Pass rate and reasons of the simulation check in the empty scene (floor only)."""
    from collections import Counter

    from mic_sim.sim import SimulationCheck

    results = SimulationCheck()(joints, lengths)
    reasons = Counter(r.reason for r in results)
    return {
        "pass_rate": float(np.mean([r.passed for r in results])),
        "reasons": dict(sorted(reasons.items(), key=lambda kv: -kv[1])),
    }


def _sample_joints(prior: MotionPrior, prompts, lengths, seeds, steps, batch=16):
    out, t0 = [], time.time()
    frames = max(lengths)
    for a in range(0, len(prompts), batch):
        with torch.no_grad():
            xn = prior.sample(
                prompts[a : a + batch], lengths[a : a + batch], seeds[a : a + batch], steps=steps
            )
            j = prior.to_joints(xn).cpu().numpy()
        pad = np.zeros((j.shape[0], frames, 22, 3), np.float32)
        pad[:, : j.shape[1]] = j
        # keep padding frames finite copies of the last valid frame, metrics use lengths anyway
        out.append(pad)
    return np.concatenate(out), time.time() - t0


def test_selection(data_dir, n: int = 64, seed: int = 0):
    """The evaluation's test clips: ``(prompts, lengths, real joints (N, T, 22, 3))`` drawn with ``seed``
    (one caption each, lengths capped at 196); shared with the benchmarks that must see the same set."""
    from mic_sim.motion.features import decode

    try:
        from mic_sim.data import MotionDataset
    except ImportError:
        from mic_sim.data.dataset import MotionDataset
    ds = MotionDataset(data_dir, "test")
    rng = np.random.default_rng(seed)
    idx = rng.choice(len(ds), size=min(n, len(ds)), replace=False)
    clips = [ds[int(k)] for k in idx]
    prompts = [c.captions[int(rng.integers(len(c.captions)))] for c in clips]
    lengths = np.array([min(c.length, 196) for c in clips])
    real = np.zeros((len(clips), lengths.max(), 22, 3), np.float32)
    for k, c in enumerate(clips):
        real[k, : lengths[k]] = decode(c.features[: lengths[k]].astype(np.float64))
    return prompts, lengths, real


def evaluate(
    prior: MotionPrior,
    data_dir,
    n: int = 64,
    steps: int = 50,
    seed: int = 0,
    out_dir=None,
    text_samples: int = 16,
    speed_check: bool = True,
    simulate: bool = True,
) -> dict:
    prompts, lengths, real = test_selection(data_dir, n, seed)
    gen, wall = _sample_joints(prior, prompts, list(lengths), [seed + k for k in range(len(prompts))], steps)
    res: dict = {"n": len(prompts), "steps": steps, "guidance": 2.5, "sampling_wall_s": round(wall, 1)}
    res["real"] = {**_metrics(real, lengths), **motion_stats(real, lengths)}
    res["generated"] = {**_metrics(gen, lengths), **motion_stats(gen, lengths)}
    if simulate:
        res["simulation"] = {"real": _sim_summary(real, lengths), "generated": _sim_summary(gen, lengths)}
    g, r = res["generated"], res["real"]
    res["skating_ratio_vs_real"] = g["skating_ratio"] / max(r["skating_ratio"], 1e-6)
    res["max_acc_vs_real"] = g["max_acc"] / max(r["max_acc"], 1e-9)

    # text sensitivity
    m = text_samples
    walk, _ = _sample_joints(
        prior, ["a person walks forward."] * m, [120] * m, list(range(1000, 1000 + m)), steps
    )
    run, _ = _sample_joints(
        prior, ["a person runs forward."] * m, [120] * m, list(range(1000, 1000 + m)), steps
    )
    hands, _ = _sample_joints(
        prior, ["a person raises both hands."] * m, [120] * m, list(range(2000, 2000 + m)), steps
    )
    lm = np.full(m, 120)
    v_walk = motion_stats(walk, lm)["root_speed_mean"]
    v_run = motion_stats(run, lm)["root_speed_mean"]
    # a sample "raises both hands" if at some frame both wrists are above the head
    above = np.minimum(hands[..., LEFT_WRIST, 1], hands[..., RIGHT_WRIST, 1]) > hands[..., HEAD, 1]
    res["text"] = {
        "walk_root_speed": v_walk,
        "run_root_speed": v_run,
        "run_over_walk": v_run / max(v_walk, 1e-6),
        "raise_hands_fraction_above_head": float(above.any(1).mean()),
        "raise_hands_max_wrist_minus_head_mean": float(
            (np.minimum(hands[..., LEFT_WRIST, 1], hands[..., RIGHT_WRIST, 1]) - hands[..., HEAD, 1])
            .max(1)
            .mean()
        ),
    }
    if speed_check:
        t0 = time.time()
        with torch.no_grad():
            prior.sample(["a person walks forward."] * 16, [196] * 16, list(range(16)), steps=50)
        res["speed_16x196x50_s"] = round(time.time() - t0, 1)
        res["threads"] = torch.get_num_threads()
    res["checks"] = {
        "no_nan": g["finite"],
        "skating_le_1.5x_real": res["skating_ratio_vs_real"] <= 1.5,
        "max_acc_le_1.5x_real": res["max_acc_vs_real"] <= 1.5,
        "run_gt_1.5x_walk": res["text"]["run_over_walk"] > 1.5,
        "raise_hands_most_above_head": res["text"]["raise_hands_fraction_above_head"] > 0.5,
    }
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        (out / "eval.json").write_text(json.dumps(res, indent=2))
        (out / "README.md").write_text(markdown(res, prior_info=getattr(prior, "info", None)))
        from .plotting import plot_motion

        for name, arr, text in [
            ("walk", walk, "a person walks forward."),
            ("run", run, "a person runs forward."),
            ("hands", hands, "a person raises both hands."),
        ]:
            plot_motion(arr[0], out / f"{name}.png", title=text)
        for k in range(min(4, len(prompts))):
            plot_motion(gen[k, : lengths[k]], out / f"test{k}_gen.png", title=f"generated: {prompts[k]}")
            plot_motion(real[k, : lengths[k]], out / f"test{k}_real.png", title=f"real: {prompts[k]}")
    return res


def markdown(res: dict, prior_info: dict | None = None) -> str:
    """The evaluation as a short report (written next to eval.json)."""
    g, r = res["generated"], res["real"]
    lines = [
        "# Prior evaluation on the held-out test split",
        "",
        f"{res['n']} test captions at their clips' lengths, DDIM {res['steps']}, CFG {res['guidance']}; "
        "regenerate with `python -m mic_sim.prior.evaluate --data DATA_DIR --out reports/prior_eval`.",
        "",
        "| | real test | generated | ratio | target |",
        "|---|---|---|---|---|",
        f"| foot-skating ratio | {r['skating_ratio']:.3f} | {g['skating_ratio']:.3f} | "
        f"{res['skating_ratio_vs_real']:.2f}x | <= 1.5x |",
        f"| max acceleration (m/frame^2) | {r['max_acc']:.3f} | {g['max_acc']:.3f} | "
        f"{res['max_acc_vs_real']:.2f}x | <= 1.5x |",
        f"| root height mean (m) | {r['root_height_mean']:.3f} | {g['root_height_mean']:.3f} | | |",
        f"| frames with lowest joint < -5 cm | {r['frames_below_floor_5cm']:.1%} | "
        f"{g['frames_below_floor_5cm']:.1%} | | |",
        f"| bone length rel. deviation mean / p95 | {r['bone_rel_dev_mean']:.1%} / "
        f"{r['bone_rel_dev_p95']:.1%} | "
        f"{g['bone_rel_dev_mean']:.1%} / {g['bone_rel_dev_p95']:.1%} | | |",
    ]
    sim = res.get("simulation")
    if sim:
        lines.append(
            f"| simulation check pass rate (empty scene) | {sim['real']['pass_rate']:.3f} | "
            f"{sim['generated']['pass_rate']:.3f} | | |"
        )
    t = res["text"]
    lines += [
        "",
        f'Text: root speed "runs" {t["run_root_speed"]:.2f} m/s vs "walks" {t["walk_root_speed"]:.2f} m/s '
        f'({t["run_over_walk"]:.2f}x, target > 1.5x); "raises both hands": both wrists above the head in '
        f"{t['raise_hands_fraction_above_head']:.1%} of samples.",
    ]
    if sim:
        lines += [
            "",
            f"Simulation reasons: real {sim['real']['reasons']}; generated {sim['generated']['reasons']}.",
        ]
    if "speed_16x196x50_s" in res:
        lines += [
            "",
            f"Speed: 16 x 196 x 50 DDIM steps in {res['speed_16x196x50_s']} s ({res['threads']} threads).",
        ]
    lines += ["", "Checks: " + ", ".join(f"{k} {'ok' if v else 'FAILS'}" for k, v in res["checks"].items())]
    tc = (prior_info or {}).get("train_config") or {}
    if tc:
        keys = ("loss_weighting", "foot_contact_weight", "velocity_weight", "bone_weight", "emphasis",
                "source_weights")
        done = ""
        if "steps" in prior_info:
            done = f"trained {prior_info['steps']} of {tc.get('steps')} planned steps, "
        init = prior_info.get("init_from")
        if isinstance(init, dict) and "step" in init:
            done += f"starting from the weights of another run at its step {init['step']}, "
        lines += ["", "Prior: " + done + ", ".join(f"{k} {tc[k]}" for k in keys if k in tc)
                  + (f"; model {tc['model']}" if "model" in tc else "")]
    return "\n".join(lines) + "\n"


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """The options of ``mic-sim prior evaluate`` / ``python -m mic_sim.prior.evaluate``."""
    ap.add_argument("--data", required=True, help="dataset folder (ours or a HumanML3D folder)")
    ap.add_argument("--prior", default=None,
                    help="checkpoint or official:CKPT (default: $MIC_SIM_PRIOR or the shipped one)")
    ap.add_argument("--stats", default=None,
                    help="with --prior official:CKPT: HumanML3D folder with Mean.npy / Std.npy "
                         "(default: --data when it is one)")
    ap.add_argument("--clip", default=None, help="with --prior official:CKPT: CLIP ViT-B/32 weights")
    ap.add_argument("--out", default=None)
    ap.add_argument("--n", type=int, default=64)
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--device", default="cpu", help="torch device to sample on (cpu, cuda)")
    ap.add_argument("--no-speed", action="store_true")
    ap.add_argument("--no-sim", action="store_true", help="skip the simulation check")


def prior_for(args):
    """The prior ``--prior`` / ``--stats`` / ``--clip`` name; an official checkpoint's stats default to
    ``--data`` when that is a HumanML3D folder."""
    import os

    from .official import OFFICIAL_PREFIX, parse_prior_spec, prior_spec_from_args

    spec = prior_spec_from_args(args) or os.environ.get("MIC_SIM_PRIOR")
    if spec and spec.startswith(OFFICIAL_PREFIX) and "stats" not in parse_prior_spec(spec)[1]:
        from mic_sim.data.humanml3d import is_humanml3d_dir

        if is_humanml3d_dir(args.data):
            args.stats = args.data
            spec = prior_spec_from_args(args)
    return load_prior(spec, device=getattr(args, "device", "cpu"))


def run(args) -> int:
    torch.set_num_threads(args.threads)
    res = evaluate(
        prior_for(args),
        args.data,
        args.n,
        args.steps,
        args.seed,
        args.out,
        speed_check=not args.no_speed,
        simulate=not args.no_sim,
    )
    print(json.dumps(res, indent=2))
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mic_sim.prior.evaluate", description=__doc__.splitlines()[0])
    add_arguments(ap)
    return run(ap.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
