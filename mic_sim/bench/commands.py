"""``mic-sim tasks {list,show,freeze}`` (and ``mic-sim bench ...`` from bench_cli when present)."""

from __future__ import annotations

import importlib
import os
from pathlib import Path

import numpy as np


def _task_from_args(args):
    from .tasks import get_task, load_task_data

    data = load_task_data(path=args.task_data, data_dir=args.data) if (args.task_data or args.data) else None
    return get_task(args.name, data=data, all_frames=args.all_frames, relaxation=args.relax)


def cmd_list(args) -> int:
    from .tasks import TASKS, get_task

    for name in TASKS:
        t = get_task(name)
        print(
            f"{name:5s} {t.title:28s} {t.scenario:9s} default n={t.n_for('default'):3d}"
            f"  relaxation={'yes' if t.relaxable else 'no'}"
        )
    return 0


def cmd_show(args) -> int:
    task = _task_from_args(args)
    samples = task.samples(n=args.n, seed=args.seed, protocol=args.protocol)
    print(task.describe())
    print(
        f"{len(samples)} samples (seed {args.seed}, protocol {args.protocol}); success: per-sample rule, "
        f"tol 5 cm; all_frames={task.all_frames}; relaxation={task.relaxation}"
    )
    print("constraints per sample: " + ", ".join(f"{c.name} [{c.kind}]" for c in samples[0].constraints))
    print(f"scene: {samples[0].scene.kind} {samples[0].scene.params}")
    shown = samples if args.all else samples[: min(8, len(samples))]
    for i, s in enumerate(shown):
        tg = ", ".join(f"{k}={_fmt(v)}" for k, v in s.targets.items())
        print(f"  [{i:3d}] L={s.length:3d} seed={s.seed:10d} {tg}\n        {s.prompt!r}")
    if len(shown) < len(samples):
        print(f"  ... {len(samples) - len(shown)} more (--all)")
    if args.plot != "none":
        out = Path(args.plot or f"task_{task.name}.png")
        plot_task(task, samples, out)
        print(f"plot: {out}")
    return 0


def cmd_freeze(args) -> int:
    from .tasks import TASK_DATA_FILE, freeze_task_data, write_task_data

    data = freeze_task_data(args.data, seed=args.seed)
    path = write_task_data(data, args.out or TASK_DATA_FILE)
    print(
        f"wrote {path}: {len(data['hsi1'])} HSI-1 rows, {len(data['open_set'])} open-set rows "
        f"from {data['test_clips']} test clips (seed {data['seed']})"
    )
    return 0


def _fmt(v) -> str:
    a = np.asarray(v)
    if a.ndim == 0:
        return f"{float(a):.3g}"
    return "[" + ", ".join(f"{x:.3f}" for x in a.ravel()) + "]"


def plot_task(task, samples, path, joints=None, label: str = "generated") -> Path:
    """PNG: the samples' targets and the scene geometry of ``task`` (top view + heights).

    With ``joints`` (N, T, 22, 3) of generated motions (one per sample), their pelvis and left-wrist
    paths are drawn over the scene in the top view."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_top, ax_side) = plt.subplots(1, 2, figsize=(12, 5.2))
    name = task.name
    ax_top.set_title(f"{task.describe()}: top view (x, z)")
    ax_side.set_title("targets")
    if name == "hsi1":
        h = np.stack([s.targets["head_heights"] for s in samples])
        for k, lab in enumerate(("frame 0", "frame L//2", "frame L-1")):
            ax_side.scatter(np.arange(len(samples)), h[:, k], s=10, label=lab)
        ax_side.set_xlabel("sample")
        ax_side.set_ylabel("head height target (m)")
        ax_side.legend()
        ax_top.hist([s.length for s in samples], bins=20, color="gray")
        ax_top.set_title("HSI-1: lengths (frames); no scene object (floor only)")
    elif name == "hsi2":
        ax_side.axhspan(1.5, 2.2, color="tab:green", alpha=0.2, label="head at 0 and L-1 (> 1.5 m)")
        ax_side.axhspan(
            0.0,
            0.5,
            xmin=0.4,
            xmax=0.6,
            color="tab:blue",
            alpha=0.3,
            label="head at L//2 (< 0.5 m), feet on floor",
        )
        ax_side.axhline(
            task_bar_height(samples[0]), color="tab:red", lw=3, label="bar (passed under at L//2)"
        )
        ax_side.set_xlim(0, 1)
        ax_side.set_ylim(0, 2.2)
        ax_side.set_xlabel("normalised time t / (L-1)")
        ax_side.set_ylabel("height (m)")
        ax_side.legend(loc="upper right", fontsize=8)
        for s in samples:
            x, z, yaw = s.scene.params["nominal"]
            half = s.scene.params["bar_length"] / 2
            u = np.array([np.cos(yaw), np.sin(yaw)]) * half
            ax_top.plot([x - u[0], x + u[0]], [z - u[1], z + u[1]], color="tab:red", alpha=0.4)
            ax_top.scatter([x], [z], s=8, color="k")
        _source_paths(ax_top, task, samples)
        ax_top.set_title(
            "HSI-2: bars at each prompt's source-clip mid-frame pelvis (the check places it "
            "on the evaluated motion)",
            fontsize=8,
        )
    elif name == "hsi3":
        (cx, cz), (hx, hz) = samples[0].targets["center"], samples[0].targets["half_size"]
        ax_top.add_patch(
            plt.Rectangle((cx - hx, cz - hz), 2 * hx, 2 * hz, fill=False, lw=2, color="tab:green")
        )
        _source_paths(ax_top, task, samples)
        ax_top.legend(fontsize=7, loc="upper right")
        ax_side.hist([s.length for s in samples], bins=16, color="gray")
        ax_side.set_xlabel("length (frames)")
        ax_side.set_title("HSI-3: lengths; every joint inside the square on every frame")
    elif name == "geo1":
        th = np.linspace(0, 2 * np.pi, 200)
        ax_top.plot(3 * np.cos(th), 3 * np.sin(th), "k:", lw=0.8, label="r = 3 m")
        for s in samples:
            a, _, c, d = s.targets["plane"]
            n = np.array([a, c]) / np.hypot(a, c)
            p = -d * np.array([a, c]) / (a * a + c * c)  # tangent point
            t = np.array([-n[1], n[0]])
            ax_top.plot([p[0] - t[0], p[0] + t[0]], [p[1] - t[1], p[1] + t[1]], color="tab:blue", alpha=0.6)
            ax_top.scatter([p[0]], [p[1]], s=8, color="tab:blue")
        ax_top.set_xlim(-4, 4)
        ax_top.set_ylim(-4, 4)
        r = [np.abs(s.targets["plane"][3]) / np.hypot(1, s.targets["plane"][2]) for s in samples]
        ax_side.hist(r, bins=12, color="tab:blue")
        ax_side.set_xlabel("wall distance from origin (m)")
    elif name == "hoi1":
        for s in samples[:8]:
            p0, p1 = s.targets["p0"], s.targets["p1"]
            ax_top.annotate(
                "", xy=(p1[0], p1[2]), xytext=(p0[0], p0[2]), arrowprops={"arrowstyle": "->", "alpha": 0.6}
            )
            ax_side.plot([0, 1], [p0[1], p1[1]], marker="o", alpha=0.6)
        ax_top.scatter([0], [0.2], marker="s", s=60, color="tab:brown", label="support at p0 (1 kg object)")
        ax_top.set_xlim(-0.5, 5.5)
        ax_top.set_ylim(-1, 1.4)
        ax_side.set_xticks([0, 1], ["frame 0 (p0)", "frame L-1 (p1)"])
        ax_side.set_ylabel("left-wrist height target (m)")
    if joints is not None:
        _motion_paths(ax_top, samples, np.asarray(joints), label)
    ax_top.set_xlabel("x (m)")
    ax_top.set_ylabel("z (m)")
    if name != "hsi1":
        ax_top.set_aspect("equal", adjustable="box")
    ax_top.grid(alpha=0.3)
    prompts = "\n".join(f"{i}: {s.prompt} (L={s.length})" for i, s in enumerate(samples[:6]))
    fig.text(0.01, 0.01, prompts, fontsize=7, va="bottom", family="monospace")
    fig.tight_layout(rect=(0, 0.16, 1, 1))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _source_paths(ax, task, samples) -> None:
    """Pelvis (x, z) of each prompt's source clip at frames 0, L//2, L-1 (what the unconstrained
    motion of that caption roughly does)."""
    rows = {r.get("id"): r for r in task.rows()}
    for k, s in enumerate(samples):
        r = rows.get(s.source)
        if r is None or "pelvis_xz" not in r:
            continue
        p = np.asarray(r["pelvis_xz"])
        ax.plot(
            p[:, 0],
            p[:, 1],
            "-",
            color="gray",
            alpha=0.5,
            lw=0.8,
            label="source-clip pelvis at 0, L//2, L-1" if k == 0 else None,
        )
        ax.scatter(p[-1:, 0], p[-1:, 1], s=6, color="gray")


def _motion_paths(ax, samples, joints, label: str) -> None:
    """Top view of each generated motion: pelvis (solid) and left wrist (dotted), start marked."""
    for k, (s, j) in enumerate(zip(samples, joints)):
        j = j[: s.length]
        line = ax.plot(j[:, 0, 0], j[:, 0, 2], "-", lw=1.2, label=f"{label} pelvis" if k == 0 else None)[0]
        ax.plot(j[:, 20, 0], j[:, 20, 2], ":", lw=1.0, color=line.get_color(),
                label=f"{label} left wrist" if k == 0 else None)
        ax.scatter(j[:1, 0, 0], j[:1, 0, 2], s=14, color=line.get_color(), marker="o")


def task_bar_height(sample) -> float:
    return float(sample.scene.params.get("height", 1.0))


def _common(p) -> None:
    p.add_argument("name", help="hsi1 | hsi2 | hsi3 | geo1 | hoi1")
    p.add_argument("--n", type=int, default=None, help="number of samples (default: the task's)")
    p.add_argument("--seed", type=int, default=0, help="base seed of the per-sample seeds")
    p.add_argument(
        "--protocol",
        choices=("default", "full"),
        default="default",
        help="full: HSI-1 with 544 samples as ProgMoGen",
    )
    p.add_argument(
        "--data", default=None, help="draw from this dataset's test split instead of the shipped JSON"
    )
    p.add_argument("--task-data", default=None, help="a task-data JSON made by `mic-sim tasks freeze`")
    p.add_argument("--all-frames", action="store_true", help="count padding frames (reference protocol)")
    p.add_argument("--relax", action="store_true", help="goal relaxation (GEO-1, HOI-1)")


def register(subparsers) -> None:
    tasks = subparsers.add_parser("tasks", help="benchmark tasks: list, show, freeze")
    sub = tasks.add_subparsers(dest="tasks_command", metavar="SUBCOMMAND")
    p = sub.add_parser("list", help="the tasks")
    p.set_defaults(func=cmd_list)
    p = sub.add_parser("show", help="print a task's samples and plot targets and scene")
    _common(p)
    p.add_argument("--all", action="store_true", help="print every sample")
    p.add_argument("--plot", default=None, help="PNG path (default task_NAME.png; 'none' for no plot)")
    p.set_defaults(func=cmd_show)
    p = sub.add_parser("freeze", help="freeze task definitions from a dataset into the shipped JSON")
    p.add_argument("--data", default=os.environ.get("MIC_SIM_DATA"),
                   required="MIC_SIM_DATA" not in os.environ,
                   help="dataset folder (mic-sim data prepare; default $MIC_SIM_DATA)")
    p.add_argument("--out", default=None, help="output JSON (default: the package's task_data/tasks.json)")
    from .tasks import FREEZE_SEED

    p.add_argument("--seed", type=int, default=FREEZE_SEED)
    p.set_defaults(func=cmd_freeze)
    tasks.set_defaults(func=lambda a: (tasks.print_help(), 2)[1])
    # the grid runner's `mic-sim bench ...` lives in bench_cli (another part); wire it when present
    try:
        bench_cli = importlib.import_module("mic_sim.bench.bench_cli")
    except ModuleNotFoundError as err:
        if err.name != "mic_sim.bench.bench_cli":
            raise
    else:
        bench_cli.register(subparsers)
