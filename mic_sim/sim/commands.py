"""CLI of the simulation part: ``mic-sim check FILE`` and ``mic-sim sim {check,calibrate,export-mjcf}``."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

PIECES = ("Barrier", "Area", "Wall", "CarriedObject")


def load_motions(path: str | Path) -> tuple[np.ndarray, np.ndarray | None, list[str] | None]:
    """(joints (N,T,22,3), lengths or None, texts or None) from a .npy file.

    Accepts joints (T,22,3) / (N,T,22,3), 263-d features (T,263) / (N,T,263) (decoded with
    ``mic_sim.motion.features.decode``), or an MDM / ProgMoGen ``results.npy`` (a pickled dict with
    ``motion`` [N,22,3,T], ``text``, ``lengths``).
    """
    obj = np.load(path, allow_pickle=True)
    if obj.dtype == object and obj.shape == ():
        obj = obj.item()
    if isinstance(obj, dict):
        if "motion" not in obj:
            raise ValueError(f"{path}: a dict without 'motion' (keys {sorted(obj)})")
        motion = np.asarray(obj["motion"], dtype=np.float32)
        if motion.ndim != 4 or motion.shape[1:3] != (22, 3):
            raise ValueError(f"{path}: 'motion' should be [N,22,3,T], got {motion.shape}")
        joints = np.transpose(motion, (0, 3, 1, 2))
        lengths = np.asarray(obj["lengths"]).astype(np.int64) if "lengths" in obj else None
        texts = [str(t) for t in obj["text"]] if "text" in obj else None
        return joints, lengths, texts
    arr = np.asarray(obj)
    if arr.shape[-1] == 263 and arr.ndim in (2, 3):
        from mic_sim.motion.features import decode

        joints = decode(arr.astype(np.float32))
        return (joints[None] if joints.ndim == 3 else joints).astype(np.float32), None, None
    if arr.shape[-2:] == (22, 3) and arr.ndim in (3, 4):
        return (arr[None] if arr.ndim == 3 else arr).astype(np.float32), None, None
    raise ValueError(f"{path}: unsupported array shape {arr.shape}; expected (T,22,3), (N,T,22,3), "
                     "(T,263), (N,T,263) or an MDM results.npy dict")


def parse_scene(text: str | None):
    """A scene from JSON (inline or a file): {"type": "Wall", "plane": [...]}, or a list of such."""
    if not text:
        return None
    from mic_sim.sim import scenes as S

    p = Path(text)
    data = json.loads(p.read_text() if p.is_file() else text)
    items = data if isinstance(data, list) else [data]
    pieces = []
    for item in items:
        item = dict(item)
        kind = item.pop("type", None)
        if kind not in PIECES:
            raise ValueError(f"scene piece type must be one of {PIECES}, got {kind!r}")
        for k in ("plane", "p0", "p1"):
            if k in item:
                item[k] = tuple(float(v) for v in item[k])
        pieces.append(getattr(S, kind)(**item))
    return pieces[0] if len(pieces) == 1 else S.Scene(tuple(pieces))


def _result_json(r) -> dict:
    d = {"passed": r.passed, "reason": r.reason, "score": r.score}
    diag = {}
    for k, v in r.diagnostics.items():
        diag[k] = v.tolist() if isinstance(v, np.ndarray) else v
    d["diagnostics"] = diag
    return d


def cmd_check(args) -> int:
    from mic_sim.sim import SimulationCheck

    joints, lengths, texts = load_motions(args.file)
    check = SimulationCheck(scene=parse_scene(args.scene), calibration=args.calibration)
    results = check(joints, lengths)
    print(f"{'#':>3} {'len':>4} {'pass':>5} {'reason':<22} {'score':>7} {'err(m)':>7} {'F/mg':>6} "
          f"{'T(Nm)':>6}  text")
    for i, r in enumerate(results):
        s = r.diagnostics.get("stats", {})
        L = int(lengths[i]) if lengths is not None and i < len(lengths) else joints.shape[1]
        text = (texts[i] if texts and i < len(texts) else "")[:40]
        print(f"{i:>3} {L:>4} {str(r.passed):>5} {r.reason:<22} {r.score:>7.2f} "
              f"{s.get('max_body_error', float('nan')):>7.3f} "
              f"{s.get('residual_force_p95', float('nan')):>6.3f} "
              f"{s.get('residual_torque_p95', float('nan')):>6.1f}  {text}")
    print(f"passed {sum(r.passed for r in results)}/{len(results)} "
          f"(calibration: {check.calibration.source})")
    if args.json:
        out = Path(args.json)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps({"file": str(args.file), "results": [_result_json(r) for r in results]}))
        print(f"wrote {out}")
    return 0


def cmd_calibrate(args) -> int:
    from mic_sim.sim.calibration_report import run_calibration

    if args.no_install:
        target = None
    else:
        target = Path(args.install_to) if args.install_to else "default"
    run_calibration(args.data, Path(args.out), n_train=args.n_train, n_test=args.n_test, seed=args.seed,
                    package_file=target, q=args.q, margin=args.margin)
    return 0


def cmd_export(args) -> int:
    from mic_sim.sim.humanoid import export_mjcf

    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    export_mjcf(out)
    print(f"wrote {out}")
    return 0


def _add_check_args(p):
    p.add_argument("file", help=".npy joints (T,22,3)/(N,T,22,3), features (T,263)/(N,T,263), or results.npy")
    p.add_argument("--scene", default=None,
                   help='JSON (inline or file): {"type": "Wall", "plane": [0,0,1,-1]}, or a list of '
                   "pieces (Barrier, Area, Wall, CarriedObject)")
    p.add_argument("--calibration", default=None, help="calibration.json (default: the shipped one)")
    p.add_argument("--json", default=None, help="write the results here")
    p.set_defaults(func=cmd_check)


def register(subparsers) -> None:
    _add_check_args(subparsers.add_parser("check", help="physics check of motions in MuJoCo"))
    sim = subparsers.add_parser("sim", help="MuJoCo simulation check: check, calibrate, export-mjcf")
    sub = sim.add_subparsers(dest="sim_command", metavar="SUBCOMMAND")
    _add_check_args(sub.add_parser("check", help="same as `mic-sim check`"))
    p = sub.add_parser("calibrate",
                       help="set thresholds on TRAIN clips, validate on TEST clips, write a report")
    p.add_argument("--data", required=True, help="dataset folder (mic-sim data prepare)")
    p.add_argument("--out", default="reports/sim_calibration")
    p.add_argument("--n-train", type=int, default=300)
    p.add_argument("--n-test", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--q", type=float, default=99.0, help="percentile of the natural statistics")
    p.add_argument("--margin", type=float, default=1.1)
    p.add_argument("--install-to", default=None, help="where to write calibration.json "
                   "(default: the package's mic_sim/sim/assets/)")
    p.add_argument("--no-install", action="store_true", help="only write the report")
    p.set_defaults(func=cmd_calibrate)
    p = sub.add_parser("export-mjcf", help="write the default humanoid's generated MJCF")
    p.add_argument("--out", default="humanoid_xml/humanoid.xml")
    p.set_defaults(func=cmd_export)
    sim.set_defaults(func=lambda a: (sim.print_help(), 2)[1])


if __name__ == "__main__":  # pragma: no cover
    sys.exit(0)
