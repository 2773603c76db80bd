"""``mic-sim data ...`` sub-commands."""

from __future__ import annotations

import argparse
from pathlib import Path


def _prepare(args: argparse.Namespace) -> int:
    from ..errors import UserError, existing_dir
    from .build import build_dataset, format_summary

    existing_dir(args.mocap, "mocap folder")
    if Path(args.out).is_file():
        raise UserError(f"--out {args.out}: is a file, expected a folder for the dataset")
    if args.limit is not None and args.limit < 1:
        raise UserError(f"--limit {args.limit}: needs at least 1 file per source")

    manifest = build_dataset(args.mocap, args.out, workers=args.workers, limit=args.limit, seed=args.seed,
                             mirror=not args.no_mirror, progress=not args.quiet,
                             min_rows=args.min_length)
    print(format_summary(manifest))
    return 0


def _export_humanml3d(args: argparse.Namespace) -> int:
    from ..errors import UserError, existing_dir
    from .humanml3d import export_dataset

    existing_dir(args.data, "dataset folder")
    if Path(args.out).is_file():
        raise UserError(f"--out {args.out}: is a file, expected a folder")
    if args.limit is not None and args.limit < 1:
        raise UserError(f"--limit {args.limit}: needs at least 1 clip per split")
    out = export_dataset(args.data, args.out, limit=args.limit)
    print(f"wrote a HumanML3D-layout folder at {out}")
    return 0


def register(subparsers) -> None:
    data = subparsers.add_parser("data", help="prepare the motion dataset from the mocap archives")
    sub = data.add_subparsers(dest="data_command", metavar="SUBCOMMAND")
    p = sub.add_parser("prepare", help="build DATA_DIR (npz splits, captions, stats, manifest)")
    p.add_argument("--mocap", required=True,
                   help="folder with the mocap .tar.xz archives and/or extracted folders")
    p.add_argument("--out", required=True, help="output DATA_DIR")
    p.add_argument("--workers", type=int, default=2, help="worker processes (default 2; <=1 runs inline)")
    p.add_argument("--limit", type=int, default=None, help="at most K motion files per source (quick builds)")
    p.add_argument("--min-length", type=int, default=40,
                   help="drop takes shorter than this many feature rows at 20 fps (HumanML3D: 40)")
    p.add_argument("--seed", type=int, default=0, help="seed of the caption paraphrase choice")
    p.add_argument("--no-mirror", action="store_true", help="do not add left-right mirrored copies")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_prepare)
    p = sub.add_parser("export-humanml3d",
                       help="write a prepared dataset in HumanML3D's folder layout")
    p.add_argument("--data", required=True, help="DATA_DIR from `mic-sim data prepare`")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--limit", type=int, default=None, help="at most K clips per split")
    p.set_defaults(func=_export_humanml3d)
    data.set_defaults(func=lambda a: (data.print_help(), 2)[1])
