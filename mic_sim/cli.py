"""The ``mic-sim`` command: a thin dispatcher.

Each part registers its own sub-commands in ``mic_sim/<part>/commands.py`` with a function
``register(subparsers)``; this module only wires them together, so parts stay independent.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from .errors import USAGE_STATUS, UserError

# (module, help) in the order they appear in `mic-sim --help`.
COMMAND_MODULES = (
    "mic_sim.data.commands",
    "mic_sim.prior.commands",
    "mic_sim.sim.commands",
    "mic_sim.bench.commands",
    "mic_sim.metrics.commands",
    "mic_sim.baselines.commands",
)


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error (sub-command parsers inherit the class): what is wrong and
    where the usage is, instead of the usage block."""

    def error(self, message: str):
        self.exit(USAGE_STATUS, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="mic-sim", description=__doc__.splitlines()[0])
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
    _task_name_choices(subparsers)
    return parser


def _task_name_choices(subparsers) -> None:
    """``mic-sim tasks show NAME``: NAME must be a task (argparse then names the choices)."""
    tasks = subparsers.choices.get("tasks")
    show = tasks and next((a for a in tasks._actions if isinstance(a, argparse._SubParsersAction)), None)
    show = show and show.choices.get("show")
    if show is None:
        return
    from .bench.tasks import TASKS

    for action in show._actions:
        if action.dest == "name":
            action.choices = list(TASKS)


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
        from .prior.official import prior_spec_from_args

        summary = generate_for_task(args.task, args.method, args.n, args.out, seed=args.seed,
                                    prior_path=prior_spec_from_args(args), simulate=not args.no_sim,
                                    plot=not args.no_plot)
        print_summary(summary)
        return 0

    gen.set_defaults(func=dispatch)


def _command_name(args: argparse.Namespace) -> str:
    """"mic-sim sim calibrate" for the sub-command that ``args`` was parsed for."""
    words = [getattr(args, "command", None)]
    words += [v for k, v in vars(args).items() if k.endswith("_command") and isinstance(v, str)]
    return " ".join(["mic-sim"] + [w for w in words if w])


def _one_line(err: BaseException) -> str:
    """An exception's message on one line (an OSError without its "[Errno N]" prefix)."""
    if isinstance(err, OSError) and err.strerror and err.filename is not None:
        text = f"{err.filename}: {err.strerror}"
    else:
        text = str(err) or type(err).__name__
    return " ".join(text.split())


def main(argv: list[str] | None = None) -> int:
    """Run one ``mic-sim`` command. A :class:`mic_sim.errors.UserError` raised by a command, or a
    missing / unreadable file or folder (an OSError naming it), is printed as one line on stderr and
    exits with status 2; any other exception is a bug and keeps its traceback."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return USAGE_STATUS
    try:
        return int(args.func(args) or 0)
    except (UserError, FileNotFoundError, IsADirectoryError, NotADirectoryError, PermissionError) as err:
        print(f"{_command_name(args)}: error: {_one_line(err)}", file=sys.stderr)
        return USAGE_STATUS


if __name__ == "__main__":
    sys.exit(main())
