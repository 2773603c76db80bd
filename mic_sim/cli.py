"""The ``mic-sim`` command: a thin dispatcher.

Each part registers its own sub-commands in ``mic_sim/<part>/commands.py`` with a function
``register(subparsers)``; this module only wires them together, so parts stay independent.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# (module, help) in the order they appear in `mic-sim --help`.
COMMAND_MODULES = (
    "mic_sim.data.commands",
    "mic_sim.prior.commands",
    "mic_sim.sim.commands",
    "mic_sim.bench.commands",
    "mic_sim.metrics.commands",
    "mic_sim.baselines.commands",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mic-sim", description=__doc__.splitlines()[0])
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as err:
            if err.name == name:  # that part has no commands (yet)
                continue
            raise
        module.register(subparsers)
    _add_task_generation(subparsers)
    return parser


def _add_task_generation(subparsers) -> None:
    """``mic-sim generate --task T --method M``: the prior's generate command, extended here (the
    composition layer) because prior/ may not know tasks or methods."""
    gen = subparsers.choices.get("generate")
    if gen is None:
        return
    for action in gen._actions:  # --prompt is not needed with --task
        if action.dest == "prompt":
            action.required = False
    gen.add_argument("--task", default=None, help="a benchmark task (hsi1, hsi2, hsi3, geo1, hoi1)")
    gen.add_argument("--method", default="mic", help="a comparison row with --task (see `mic-sim methods`)")
    gen.add_argument("--no-sim", action="store_true", help="with --task: skip the simulation check")
    plain = gen.get_default("func")

    def dispatch(args):
        if args.task is None:
            if not args.prompt:
                gen.error("one of --prompt or --task is required")
            return plain(args)
        from .bench.generate import generate_for_task, print_summary

        summary = generate_for_task(args.task, args.method, args.n, args.out, seed=args.seed,
                                    prior_path=args.prior, simulate=not args.no_sim,
                                    plot=not args.no_plot)
        print_summary(summary)
        return 0

    gen.set_defaults(func=dispatch)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
