"""``mic-sim methods``: list the comparison rows (name, label, deviations, hyper-parameters)."""

from __future__ import annotations

import json


def cmd_methods(args) -> int:
    from .registry import METHODS, get_method

    names = args.names or list(METHODS)
    unknown = [n for n in names if n not in METHODS]
    if unknown:
        print(f"unknown method(s): {', '.join(unknown)}; known: {', '.join(METHODS)}")
        return 2
    metas = [get_method(n).metadata() for n in names]
    if args.json:
        print(json.dumps(metas, indent=2, default=str))
        return 0
    width = max(len(n) for n in names)
    for m in metas:
        print(f"{m['name']:<{width}}  {m['label']}  ({len(m['deviations'])} deviations)")
        if args.verbose:
            for k, v in m["params"].items():
                print(f"{'':<{width}}    {k} = {v}")
            for d in m["deviations"]:
                print(f"{'':<{width}}    - {d}")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("methods", help="list the comparison rows (baselines, MIC and its ablations)")
    p.add_argument("names", nargs="*", help="rows to show (default: all)")
    p.add_argument("-v", "--verbose", action="store_true", help="print hyper-parameters and deviations")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_methods)
