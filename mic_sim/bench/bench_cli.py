"""``mic-sim bench run`` / ``mic-sim bench report``: the grid runner and the report writer.

The benchmark's real parts are reached through a *hooks module* (``--hooks``, env
``MIC_SIM_BENCH_HOOKS``, default :data:`DEFAULT_HOOKS`) that defines

- ``bench_cell(cell) -> dict`` (required; see :mod:`mic_sim.bench.executors`),
- ``bench_set_metrics(task, method, rows, load_arrays) -> dict`` (FID / Diversity / R-precision),
- ``bench_method_meta(method) -> dict`` and ``bench_task_meta(task) -> dict`` (labels, deviations),
- ``bench_scene_plot(ax, task, info)`` (draws more on the motion figures' top views, plot
  coordinates world (x, z); the task's scene itself is drawn by ``plots.py``).

Only ``bench_cell`` is required; the others are used when present.
"""

from __future__ import annotations

import argparse
import functools
import importlib
import inspect
import json
import os
import shlex
import sys
from pathlib import Path

from .grid import ALL_TABLES, PROTOCOLS, TABLES, TASKS, BenchConfig
from .runner import run_bench
from .store import ResultStore

DEFAULT_HOOKS = "mic_sim.bench.hooks"
OPTIONAL_HOOKS = ("bench_set_metrics", "bench_method_meta", "bench_task_meta", "bench_scene_plot")


def _hooks_name(args) -> str:
    return args.hooks or os.environ.get("MIC_SIM_BENCH_HOOKS") or DEFAULT_HOOKS


def load_hooks(name: str) -> dict:
    try:
        module = importlib.import_module(name)
    except ModuleNotFoundError as err:
        raise SystemExit(f"bench: cannot import hooks module {name!r} ({err}); pass --hooks MODULE") from err
    if not callable(getattr(module, "bench_cell", None)):
        raise SystemExit(f"bench: hooks module {name!r} defines no bench_cell(cell) function")
    return {h: getattr(module, h, None) for h in OPTIONAL_HOOKS}


def _tables(text: str) -> tuple[str, ...]:
    names = tuple(t.strip() for t in text.split(",") if t.strip())
    unknown = [n for n in names if n not in ALL_TABLES]
    if unknown:
        raise argparse.ArgumentTypeError(f"unknown table(s) {unknown}; known: {','.join(ALL_TABLES)}")
    return names


def _samples(text: str) -> int | dict[str, int]:
    """``--samples 16`` (every task) or ``--samples HSI-2=16,HSI-3=32`` (per task; the others keep the
    protocol's)."""
    text = text.strip()
    if "=" not in text:
        try:
            return int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"--samples: expected N or TASK=N,... , got {text!r}") from None
    out = {}
    for part in text.split(","):
        task, _, n = part.partition("=")
        task = task.strip().upper()
        if task not in TASKS or not n.strip().isdigit():
            raise argparse.ArgumentTypeError(
                f"--samples: {part!r} is not TASK=N with TASK one of {', '.join(TASKS)}")
        out[task] = int(n)
    return out


def _window(text: str) -> list[float]:
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--sim-window: expected LO,HI (normalised t), got {text!r}") from None
    if not 0.0 <= lo <= hi <= 1.0:
        raise argparse.ArgumentTypeError(f"--sim-window: need 0 <= LO <= HI <= 1, got {text!r}")
    return [lo, hi]


def _config_from_args(args) -> BenchConfig:
    """The run's BenchConfig: the protocol's settings, then --config-json's, then the flags'.

    ``--config-json`` holds a JSON object with any of ``samples`` (N or {TASK: N}), ``steps``,
    ``simulation`` ({"window": [lo, hi], "stride": k}), ``method_configs``, ``task_configs``; other keys
    go to ``extra`` (they enter every cell's hash)."""
    extra = {}
    if args.config_json:
        extra = json.loads(Path(args.config_json).read_text())
        if not isinstance(extra, dict):
            raise SystemExit("--config-json must hold a JSON object")
    simulation = dict(extra.pop("simulation", None) or {})
    if args.sim_window is not None:
        simulation["window"] = args.sim_window
    if args.sim_stride is not None:
        simulation["stride"] = args.sim_stride
    samples, steps = extra.pop("samples", None), extra.pop("steps", None)
    try:
        return BenchConfig(
            tables=args.tables,
            seed=args.seed,
            samples=args.samples if args.samples is not None else samples,
            steps=args.steps if args.steps is not None else steps,
            quick=args.quick,
            protocol=args.protocol,
            prior=args.prior,
            spacing=getattr(args, "spacing", "prior"),
            device=args.device,
            task_data=_task_data_arg(args),
            evaluator=args.evaluator,
            method_configs=extra.pop("method_configs", {}),
            task_configs=extra.pop("task_configs", {}),
            extra=extra,
            simulation=simulation or None,
        )
    except ValueError as err:
        raise SystemExit(f"bench: {err}") from None


def _task_data_arg(args) -> str | None:
    """--data DIR (a dataset folder: ours or HumanML3D's layout) or --task-data FILE (a frozen JSON) as
    an absolute path (it enters the cells' config), or None for the shipped task data."""
    data, frozen = getattr(args, "data", None), getattr(args, "task_data", None)
    if data and frozen:
        raise SystemExit("bench: give --data DIR or --task-data FILE, not both")
    if data:
        from ..data.humanml3d import is_humanml3d_dir

        p = Path(data)
        if not (is_humanml3d_dir(p) or (p / "test.npz").is_file()):
            raise SystemExit(f"bench: --data {data}: not a HumanML3D folder (new_joint_vecs/, texts/, "
                             "test.txt) nor a `mic-sim data prepare` folder (test.npz)")
        return os.path.abspath(data)
    if frozen:
        if not Path(frozen).is_file():
            raise SystemExit(f"bench: --task-data {frozen}: no such file")
        return os.path.abspath(frozen)
    return None


def reports_dir(args, quick: bool = False) -> str:
    """Where tables and figures go: --out, else reports/quick for a --quick run (never over the
    committed full-run reports), else reports."""
    if args.reports:
        return args.reports
    return str(Path("reports") / "quick") if quick or getattr(args, "quick", False) else "reports"


def _store(args) -> ResultStore:
    if args.run:
        run = args.run
    elif getattr(args, "quick", False):
        run = "quick"
    else:
        run = "protocol" if getattr(args, "protocol", "cpu") == "cpu" else str(args.protocol)
    return ResultStore(Path(args.results) / run)


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--results",
        default=os.environ.get("MIC_SIM_RESULTS", "results"),
        help="folder holding one sub-folder per run (default: results or $MIC_SIM_RESULTS)",
    )
    p.add_argument("--run", default=None, help="run name (default: 'quick' with --quick, else 'protocol')")
    p.add_argument("--hooks", default=None, help=f"module with bench_cell & co. (default: {DEFAULT_HOOKS})")
    p.add_argument(
        "--reports",
        "--out",
        dest="reports",
        default=None,
        help="where tables and figures go (default: reports; reports/quick with --quick)",
    )
    p.add_argument("--no-plots", action="store_true", help="tables only")
    p.add_argument("--no-render", action="store_true",
                   help="no simulation figures (they re-simulate a few stored motions and render them with "
                   "MuJoCo's offscreen renderer; skipped anyway where no OpenGL is available)")


def _add_config(p: argparse.ArgumentParser) -> None:
    extra_tables = ",".join(k for k in ALL_TABLES if k not in TABLES)
    p.add_argument("--tables", type=_tables, default=tuple(TABLES),
                   help=f"comma list (default: the paper's five; also: {extra_tables})")
    p.add_argument("--quick", action="store_true", help="a few samples per task and fewer steps (smoke run)")
    p.add_argument(
        "--protocol",
        choices=tuple(PROTOCOLS),
        default="cpu",
        help="cpu (default): fewer samples, 10 DDIM steps, smaller budgets, fits ~1 h on 2 cores; "
        "cpu_target: DDIM 50, 16 motions per open-set task, the simulation on every step (for a faster "
        "prior; not timed yet); paper: 32 motions per task (544 for HSI-1), DDIM 100 (days on a CPU)",
    )
    p.add_argument("--samples", type=_samples, default=None,
                   help="motions per task: N, or TASK=N,... (default: the protocol's)")
    p.add_argument("--steps", type=int, default=None, help="DDIM steps (default: the protocol's; quick: 10)")
    p.add_argument("--spacing", choices=("prior", "leading", "trailing"), default="prior",
                   help="DDIM timestep spacing: the prior's own (default; trailing for ours, MDM's leading "
                   "for official:), or one for every row; part of the cells' config")
    p.add_argument("--sim-stride", type=int, default=None,
                   help="MIC's rows and Baselines B-D query the simulation criterion on every k-th DDIM step "
                   "(default: the protocol's; cpu: 3, paper: 1)")
    p.add_argument("--sim-window", type=_window, default=None,
                   help="... on steps with normalised t in LO,HI (default: the protocol's; cpu: 0,0.6; "
                   "paper: 0,1)")
    p.add_argument("--seed", type=int, default=10, help="base seed; per-sample seeds derive from it")
    p.add_argument(
        "--prior",
        default=os.environ.get("MIC_SIM_PRIOR", "shipped"),
        help="prior id passed to the cells (default: $MIC_SIM_PRIOR or 'shipped')",
    )
    p.add_argument(
        "--device", default="cpu", help="torch device for the cells (cpu, cuda); part of the config"
    )
    p.add_argument(
        "--data",
        default=None,
        help="draw the tasks' prompts, lengths and HSI-1's head targets from this dataset's test split "
        "(a HumanML3D folder or a `mic-sim data prepare` folder; as `mic-sim tasks freeze` does) instead "
        "of the shipped task data; its rows' hash enters every cell's config",
    )
    p.add_argument("--task-data", default=None,
                   help="a task-data JSON from `mic-sim tasks freeze --out FILE` instead of the shipped one")
    p.add_argument(
        "--evaluator",
        default=os.environ.get("MIC_SIM_EVALUATOR", "shipped"),
        help="text-motion evaluator of Text match and FID / Diversity / R-precision: 'shipped' (ours), "
        "a checkpoint, or t2m:DIR[,data=HML_DIR] (default: $MIC_SIM_EVALUATOR or 'shipped'); its files' "
        "hash enters every cell's config",
    )
    p.add_argument(
        "--config-json",
        default=None,
        help="JSON object with method_configs / task_configs / extra settings for the cells",
    )


def _write_reports(args, store: ResultStore, config: BenchConfig, hooks: dict) -> None:
    from .report import write_reports

    out = reports_dir(args, config.quick)
    set_metrics = hooks.get("bench_set_metrics")
    if set_metrics is not None and "evaluator" in inspect.signature(set_metrics).parameters:
        set_metrics = functools.partial(set_metrics, evaluator=config.evaluator)  # the run's evaluator
    written = write_reports(
        store,
        config,
        out,
        set_metrics_fn=set_metrics,
        method_meta=hooks.get("bench_method_meta"),
        task_meta=hooks.get("bench_task_meta"),
        scene_plot=hooks.get("bench_scene_plot"),
        plots=not args.no_plots,
        render=not args.no_render,
        command=args.command_line,
    )
    print(f"reports: {len(written)} files in {out}")


def _executor_kwargs(args) -> dict | None:
    """The Ray executor's options: the cluster's address, and a GPU share per cell when the cells run on
    a GPU (--ray-gpus-per-cell; default 1 with --device cuda, else none: Ray hides GPUs from tasks
    that ask for none)."""
    if args.executor != "ray":
        return None
    gpus = args.ray_gpus_per_cell
    if gpus is None:
        gpus = 1.0 if str(args.device).startswith("cuda") else 0.0
    return {"address": args.ray_address, "gpus_per_cell": float(gpus)}


def cmd_run(args) -> int:
    hooks_name = _hooks_name(args)
    hooks = load_hooks(hooks_name)
    config = _config_from_args(args)
    store = _store(args)
    summary = run_bench(
        config,
        f"{hooks_name}:bench_cell",
        store,
        executor=args.executor,
        workers=args.workers,
        progress=not args.no_progress,
        retry_errors=args.retry_errors,
        executor_kwargs=_executor_kwargs(args),
    )
    print(summary.line())
    if summary.interrupted:
        print("interrupted: rerun the same command to resume", file=sys.stderr)
        return 130
    if not args.no_report:
        _write_reports(args, store, config, hooks)
    return 0


def cmd_report(args) -> int:
    hooks = load_hooks(_hooks_name(args))
    store = _store(args)
    manifest = store.read_manifest()
    if not manifest:
        raise SystemExit(f"bench report: no run at {store.root} (run `mic-sim bench run` first)")
    cfg = dict(manifest["config"])
    cfg["tables"] = tuple(args.tables or cfg["tables"])
    try:
        config = BenchConfig(**cfg)
    except ValueError as err:  # e.g. the run's --data folder is gone
        raise SystemExit(f"bench report: {err}") from None
    _write_reports(args, store, config, hooks)
    return 0


def register_bench(subparsers) -> None:
    """Add ``run`` and ``report`` to the ``bench`` command's sub-parsers."""
    p = subparsers.add_parser("run", help="run the benchmark grid (resumable) and write reports")
    _add_common(p)
    _add_config(p)
    p.add_argument(
        "--executor",
        choices=("process", "serial", "ray"),
        default="process",
        help="process: local spawn pool (default); ray: a Ray cluster (pip install 'mic-sim[ray]')",
    )
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: all cores)")
    p.add_argument("--ray-address", default=None,
                   help="Ray cluster address, e.g. HEAD:6379 (default: start a local Ray)")
    p.add_argument("--ray-gpus-per-cell", type=float, default=None,
                   help="with --executor ray: the GPU share each cell asks for (default: 1 with --device "
                   "cuda, else 0; e.g. 0.25 runs four cells per GPU)")
    p.add_argument("--retry-errors", action="store_true", help="recompute cells stored as errors")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-report", action="store_true", help="only fill the results store")
    p.set_defaults(func=cmd_run, command_line=_command_line())

    p = subparsers.add_parser("report", help="write tables, timing and figures of a stored run")
    _add_common(p)
    p.add_argument("--quick", action="store_true", help="the run named 'quick' (same as --run quick)")
    p.add_argument("--tables", type=_tables, default=None, help="comma list (default: the run's tables)")
    p.set_defaults(func=cmd_report, command_line=_command_line())


def _command_line() -> str:
    return "mic-sim " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv[1:] else "mic-sim"


def register(subparsers) -> None:
    """Stand-alone wiring: ``mic-sim bench {run,report}`` (commands.py may call register_bench instead)."""
    bench = subparsers.add_parser("bench", help="benchmark: tasks, grid runner, tables and figures")
    register_bench(bench.add_subparsers(dest="bench_command", metavar="SUBCOMMAND"))


def main(argv: list[str] | None = None) -> int:
    """``python -m mic_sim.bench.bench_cli run ...`` (works before commands.py wires it in)."""
    parser = argparse.ArgumentParser(prog="mic-sim bench")
    register_bench(parser.add_subparsers(dest="bench_command", metavar="SUBCOMMAND"))
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    if argv is not None:
        args.command_line = "mic-sim bench " + " ".join(shlex.quote(a) for a in argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
