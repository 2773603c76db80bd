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
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
