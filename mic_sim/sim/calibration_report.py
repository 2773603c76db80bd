"""``mic-sim sim calibrate``: calibrate on TRAIN clips, validate on TEST clips, write a report."""

from __future__ import annotations

import json
import re
import time
from pathlib import Path

import numpy as np

from mic_sim.sim.calibration import EXPECTED, TERMS, calibrate, corrupt, validate

PACKAGE_FILE = Path(__file__).resolve().parent / "assets" / "calibration.json"


def _clips(data_dir, split: str, n: int, rng: np.random.Generator) -> tuple[list[np.ndarray], list[str]]:
    from mic_sim.data import MotionDataset

    ds = MotionDataset(data_dir, split)
    idx = rng.choice(len(ds), size=min(n, len(ds)), replace=False)
    clips, ids = [], []
    for i in sorted(idx.tolist()):
        c = ds[int(i)]
        if len(c.joints) >= 2:
            clips.append(np.asarray(c.joints, dtype=np.float32))
            ids.append(c.id)
    return clips, ids


# Captions of real clips that leave the floor (or nearly): they must keep passing the flight test.
AIRBORNE_CAPTIONS = re.compile(r"\b(jump|hop|leap|run|jog|dash|sprint|skip)")


def _airborne_clips(data_dir, splits=("test", "val")) -> tuple[list[np.ndarray], list[str], list[str]]:
    """Every clip of ``splits`` (mirrors included) whose captions say it runs, jumps, dashes, ..."""
    from mic_sim.data import MotionDataset

    clips, ids, captions = [], [], []
    for split in splits:
        ds = MotionDataset(data_dir, split)
        for k in range(len(ds)):
            if AIRBORNE_CAPTIONS.search(" ".join(ds.captions[k]).lower()):
                c = ds[k]
                clips.append(np.asarray(c.joints, dtype=np.float32))
                ids.append(c.id)
                captions.append(c.captions[0])
    return clips, ids, captions


def validate_airborne(data_dir, cal) -> dict:
    """Pass rate and reasons of the real running / jumping clips (test + val), with each clip's
    longest airborne interval and flight statistic."""
    from mic_sim.sim.calibration import _count, _run
    from mic_sim.sim.check import SimulationCheck

    clips, ids, captions = _airborne_clips(data_dir)
    res = _run(SimulationCheck(calibration=cal), clips) if clips else []
    per = [{"id": i, "caption": c, "passed": r.passed, "reason": r.reason, "score": r.score,
            "longest_flight_s": r.diagnostics.get("stats", {}).get("longest_flight_s", 0.0),
            "flight": r.diagnostics.get("stats", {}).get("flight", 0.0)}
           for i, c, r in zip(ids, captions, res)]
    jumps = [p for p in per if re.search(r"\b(jump|hop|leap)", p["caption"].lower())]
    return {"n": len(per), "pass_rate": float(np.mean([p["passed"] for p in per])) if per else float("nan"),
            "reasons": _count([p["reason"] for p in per]) if per else {},
            "n_jump": len(jumps), "jump_passed": int(sum(p["passed"] for p in jumps)),
            "airborne_0.3s": int(sum(p["longest_flight_s"] >= 0.3 for p in per)),
            "airborne_0.3s_passed": int(sum(p["passed"] for p in per if p["longest_flight_s"] >= 0.3)),
            "clips": per}


def run_calibration(data_dir, out_dir: Path, n_train: int = 300, n_test: int = 200, seed: int = 0,
                    package_file="default", q: float = 99.0, margin: float = 1.1) -> dict:
    rng = np.random.default_rng(seed)
    out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    train, train_ids = _clips(data_dir, "train", n_train, rng)
    test, test_ids = _clips(data_dir, "test", n_test, rng)
    cal, train_stats = calibrate(train, q=q, margin=margin)
    t1 = time.time()
    val = validate(test, cal, rng)
    val["airborne_real"] = validate_airborne(data_dir, cal)
    t2 = time.time()
    extra = {
        # the folder's name only: the shipped file must not carry a machine's path
        "data": Path(data_dir).resolve().name, "seed": seed, "n_train": len(train), "n_test": len(test),
        "percentile": q, "margin": margin,
        "train_percentiles": {name: {p: float(np.nanpercentile(train_stats[name], p))
                                     for p in (50, 90, 95, 99)} for name, _, _ in TERMS},
        "train_open_reasons": {str(k): int(v)
                               for k, v in zip(*np.unique(train_stats["reason"], return_counts=True))},
    }
    if package_file is not None:
        target = PACKAGE_FILE if package_file == "default" else Path(package_file)
        target.parent.mkdir(parents=True, exist_ok=True)
        cal.save(target, extra)
    cal.save(out_dir / "calibration.json", extra)
    val_json = {k: v for k, v in val.items()}
    (out_dir / "validation.json").write_text(json.dumps(val_json, indent=1))
    # Statistics of the corrupted clips for the figure (open thresholds).
    from mic_sim.sim.calibration import collect_stats

    fig_stats = {"train": train_stats}
    sub = test[: min(len(test), 60)]
    fig_stats["test"] = collect_stats(sub)
    for kind in EXPECTED:
        fig_stats[kind] = collect_stats([corrupt(c, kind, np.random.default_rng(seed + 1)) for c in sub])
    _plot(fig_stats, cal, val, out_dir / "calibration.png")
    _markdown(out_dir / "README.md", cal, val, extra, t1 - t0, t2 - t1)
    print((out_dir / "README.md").read_text())
    return val


def _plot(stats: dict, cal, val: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [t for t in TERMS if t[0] != "residual_saturation"]
    rows = (len(names) + 1 + 2) // 3
    fig, axes = plt.subplots(rows, 3, figsize=(16, 4 * rows))
    groups = list(stats)
    colors = plt.cm.tab20(np.linspace(0, 1, 20))
    for ax in axes.flat[len(names):-1]:
        ax.set_visible(False)
    for ax, (name, fld, _) in zip(axes.flat[:-1], names):
        for gi, g in enumerate(groups):
            v = stats[g][name]
            v = v[np.isfinite(v)]
            if v.size == 0:
                continue
            y = np.full(v.size, gi) + np.random.default_rng(gi).uniform(-0.3, 0.3, v.size)
            ax.scatter(np.maximum(v, 1e-4), y, s=6, color=colors[gi % 20], alpha=0.6)
        ax.axvline(getattr(cal, fld), color="k", ls="--", lw=1)
        ax.set_xscale("log")
        ax.set_yticks(range(len(groups)))
        ax.set_yticklabels(groups, fontsize=8)
        ax.set_title(f"{name} (threshold {getattr(cal, fld):.3g})", fontsize=9)
    ax = axes.flat[-1]
    kinds = list(val["corruptions"])
    rej = [val["corruptions"][k]["reject_rate"] for k in kinds]
    right = [val["corruptions"][k]["right_reason_rate"] for k in kinds]
    xs = np.arange(len(kinds) + 1)
    ax.bar(xs[:-1] - 0.2, rej, 0.4, label="rejected")
    ax.bar(xs[:-1] + 0.2, right, 0.4, label="right reason")
    ax.bar(xs[-1], val["natural"]["pass_rate"], 0.4, label="natural test: passed", color="g")
    ax.axhline(0.9, color="k", ls="--", lw=1)
    ax.set_xticks(xs)
    ax.set_xticklabels(kinds + ["natural"], rotation=45, fontsize=8)
    ax.set_ylim(0, 1.05)
    ax.legend(fontsize=7)
    fig.suptitle("Simulation check calibration: natural train/test clips vs corruptions (x: statistic, log)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _markdown(path: Path, cal, val: dict, extra: dict, t_cal: float, t_val: float) -> None:
    lines = ["# Simulation check calibration", "",
             f"Data: a dataset folder named `{extra['data']}`; {extra['n_train']} TRAIN clips for the "
             f"thresholds, {extra['n_test']} held-out TEST clips for validation (seed {extra['seed']}). "
             f"Thresholds = max(floor, {extra['margin']} x p{extra['percentile']:g} of the natural train "
             f"statistic; floors: {', '.join(f'{n} {fl:g}' for n, _, fl in TERMS)}). A body is airborne "
             f"when its lowest point is {cal.airborne_height * 100:.0f} cm above the floor and nothing of "
             "the scene holds it (not calibrated); flight is then its centre of mass's RMS distance (m) "
             "from free fall. "
             f"Calibration {t_cal:.0f} s, validation {t_val:.0f} s.", "",
             "| term | threshold | train p50 | p90 | p95 | p99 |", "|---|---|---|---|---|---|"]
    for name, fld, _ in TERMS:
        p = extra["train_percentiles"][name]
        lines.append(f"| {name} | {getattr(cal, fld):.4g} | {p[50]:.4g} | {p[90]:.4g} | {p[95]:.4g} "
                     f"| {p[99]:.4g} |")
    nat = val["natural"]
    lines += ["", f"**Natural TEST clips: pass rate {nat['pass_rate']:.3f}** (n = {nat['n']}, goal >= 0.93); "
              f"reasons {nat['reasons']}", "",
              "| corruption | rejected | right reason | right reason (natural passed) | expected | reasons |",
              "|---|---|---|---|---|---|"]
    for k, v in val["corruptions"].items():
        lines.append(f"| {k} | {v['reject_rate']:.3f} | {v['right_reason_rate']:.3f} "
                     f"| {v['right_reason_rate_natural_ok']:.3f} "
                     f"| {', '.join(v['expected'])} "
                     f"| {v['reasons']} |")
    air = val.get("airborne_real")
    if air:
        lines += ["", f"**Real clips that run, jump or dash** (test + val, captions matching "
                  f"`{AIRBORNE_CAPTIONS.pattern}`, mirrors included): pass rate {air['pass_rate']:.3f} "
                  f"(n = {air['n']}); reasons {air['reasons']}. Jumps: {air['jump_passed']} of "
                  f"{air['n_jump']} pass; clips airborne for 0.3 s or more: {air['airborne_0.3s_passed']} "
                  f"of {air['airborne_0.3s']} pass."]
        longest = sorted(air["clips"], key=lambda p: -p["longest_flight_s"])[:8]
        if longest:
            lines += ["", "| clip | caption | longest airborne (s) | flight (m) | verdict |",
                      "|---|---|---|---|---|"]
            lines += [f"| {p['id']} | {p['caption']} | {p['longest_flight_s']:.2f} | {p['flight']:.4f} "
                      f"| {p['reason']} |" for p in longest]
    lines += ["", "![calibration](calibration.png)", "",
              f"Residual bound: {cal.residual_force_bound} m g per axis, "
              f"{cal.residual_torque_bound} Nm per axis. "
              f"Train reasons with open thresholds: {extra['train_open_reasons']}."]
    path.write_text("\n".join(lines) + "\n")
