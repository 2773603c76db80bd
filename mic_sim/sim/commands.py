"""CLI of the simulation part: ``mic-sim check FILE`` and ``mic-sim sim {check,calibrate,export-mjcf}``."""

from __future__ import annotations

import dataclasses
import json
import pickle
import sys
from pathlib import Path

import numpy as np

from mic_sim.errors import UserError, existing_dir, readable_file
from mic_sim.motion import skeleton as sk

PIECES = ("Barrier", "Area", "Wall", "CarriedObject")


SHAPES = ("joints (T,22,3) or (N,T,22,3) in metres, y up, 20 fps; raw 263-d features (T,263) or "
          "(N,T,263); or an MDM results.npy dict with 'motion' [N,22,3,T]")


def _load_npy(path: str):
    """``np.load`` of a user's file, its failures as one-line :class:`UserError`s."""
    with open(path, "rb") as fh:
        head = fh.read(6)
    if not head:
        raise UserError(f"{path}: the file is empty; expected a .npy file holding {SHAPES}")
    try:
        return np.load(path, allow_pickle=True)
    except (ValueError, EOFError, OSError, pickle.UnpicklingError, UnicodeError, AttributeError,
            ImportError, IndexError, TypeError) as err:
        if head == b"\x93NUMPY":
            raise UserError(f"{path}: a truncated or damaged .npy file ({' '.join(str(err).split())}); "
                            "save it again with numpy.save") from None
        raise UserError(f"{path}: not a NumPy .npy file; expected one holding {SHAPES}") from None


def load_motions(path: str | Path) -> tuple[np.ndarray, np.ndarray | None, list[str] | None]:
    """(joints (N,T,22,3), lengths or None, texts or None) from a .npy file.

    Accepts joints (T,22,3) / (N,T,22,3), 263-d features (T,263) / (N,T,263) (decoded with
    ``mic_sim.motion.features.decode``), or an MDM / ProgMoGen ``results.npy`` (a pickled dict with
    ``motion`` [N,22,3,T], ``text``, ``lengths``). Whatever the file holds that the check cannot take
    (missing, unreadable, truncated, wrong shape, NaN, too few frames, not metres) raises a
    :class:`~mic_sim.errors.UserError` that says what is wrong and what is expected.
    """
    path = readable_file(path, "motion file (.npy)")
    obj = _load_npy(path)
    if isinstance(obj, np.lib.npyio.NpzFile):
        names = ", ".join(obj.files) or "none"
        obj.close()
        raise UserError(f"{path}: an .npz archive (arrays: {names}); expected a .npy file holding {SHAPES}")
    if obj.dtype == object and obj.shape == ():
        obj = obj.item()
        if not isinstance(obj, dict):
            raise UserError(f"{path}: holds a pickled {type(obj).__name__}; expected {SHAPES}")
    if isinstance(obj, dict):
        return _from_results(path, obj)
    arr = np.asarray(obj)
    if arr.dtype.kind not in "fiu":
        raise UserError(f"{path}: holds {arr.dtype} values, not numbers; expected {SHAPES}")
    if arr.shape[-1:] == (263,) and arr.ndim in (2, 3):
        feats = arr if arr.ndim == 3 else arr[None]
        _need_frames(path, feats.shape[1], "feature rows (a row decodes to a frame)")
        _need_finite(path, feats, "feature")
        from mic_sim.motion.features import decode

        joints = decode(feats.astype(np.float32)).astype(np.float32)
        return _checked(path, joints, None, "features"), None, None
    if arr.shape[-2:] == (22, 3) and arr.ndim in (3, 4):
        joints = (arr[None] if arr.ndim == 3 else arr).astype(np.float32)
        return _checked(path, joints, None, "joints"), None, None
    hint = ""
    if arr.ndim in (2, 3) and arr.shape[-1] == 66:
        hint = " (flattened joints? reshape to (..., 22, 3))"
    elif arr.ndim in (3, 4) and arr.shape[-1] == 3 and arr.shape[-2] != 22:
        hint = f" ({arr.shape[-2]} joints: the check takes HumanML3D's 22)"
    raise UserError(f"{path}: an array of shape {arr.shape}{hint}; expected {SHAPES}")


def _from_results(path: str, obj: dict):
    """joints, lengths, texts of an MDM results.npy dict."""
    if "motion" not in obj:
        raise UserError(f"{path}: a dict without 'motion' (keys: {', '.join(map(str, sorted(obj)))}); "
                        "an MDM results.npy has 'motion' [N,22,3,T], 'text' and 'lengths'")
    try:
        motion = np.asarray(obj["motion"], dtype=np.float32)
    except (TypeError, ValueError):
        raise UserError(f"{path}: 'motion' does not hold numbers; expected an array [N,22,3,T]") from None
    if motion.ndim != 4 or motion.shape[1:3] != (22, 3):
        raise UserError(f"{path}: 'motion' has shape {motion.shape}; expected [N,22,3,T] (MDM's layout)")
    joints = np.ascontiguousarray(np.transpose(motion, (0, 3, 1, 2)))
    lengths = None
    if obj.get("lengths") is not None:
        try:
            lengths = np.asarray(obj["lengths"]).astype(np.int64).reshape(-1)
        except (TypeError, ValueError):
            raise UserError(f"{path}: 'lengths' is not a list of integers") from None
        if len(lengths) != len(joints):
            raise UserError(f"{path}: 'lengths' has {len(lengths)} entries for {len(joints)} motions; "
                            "expected one length per motion")
        for i, L in enumerate(lengths):
            if L < 2:
                raise UserError(f"{path}: motion {i} has length {L}; each motion needs at least 2 frames")
            if L > joints.shape[1]:
                raise UserError(f"{path}: motion {i} has length {L} but 'motion' holds only "
                                f"{joints.shape[1]} frames; a length counts frames of 'motion'")
    texts = None
    if obj.get("text") is not None:
        texts = [str(t) for t in np.asarray(obj["text"], dtype=object).reshape(-1)]
    return _checked(path, joints, lengths, "joints"), lengths, texts


def _need_frames(path: str, n: int, what: str = "frames") -> None:
    if n < 2:
        raise UserError(f"{path}: needs at least 2 {what} per motion, got {n}")


def _need_finite(path: str, arr: np.ndarray, what: str, lengths=None) -> None:
    """Every value of ``arr (N,T,...)`` within each motion's length is finite."""
    for i in range(len(arr)):
        x = arr[i] if lengths is None else arr[i, : int(lengths[i])]
        bad = ~np.isfinite(x)
        if bad.any():
            where = np.argwhere(bad)[0]
            at = f"frame {where[0]}" + (f", joint {where[1]} ({sk.JOINT_NAMES[where[1]]})"
                                        if what == "joint" else "")
            raise UserError(f"{path}: motion {i} has NaN or Inf {what} values (first at {at}); every "
                            "value must be a finite number")


def _checked(path: str, joints: np.ndarray, lengths, source: str) -> np.ndarray:
    """``joints (N,T,22,3)`` after the checks every input needs: motions, frames, finite, metres."""
    if len(joints) == 0:
        raise UserError(f"{path}: holds no motions (N = 0)")
    _need_frames(path, joints.shape[1])
    _need_finite(path, joints, "joint", lengths)
    for i in range(len(joints)):
        x = joints[i] if lengths is None else joints[i, : int(lengths[i])]
        reach = float(np.median(np.linalg.norm(x[:, sk.HEAD] - x[:, 0], axis=-1)))
        if not 0.2 <= reach <= 3.0:
            unit = " (centimetres or millimetres?)" if reach > 3.0 else ""
            norm = " (normalised features? pass raw ones)" if source == "features" else ""
            raise UserError(f"{path}: in motion {i} the head is {reach:.3g} units from the pelvis{unit}"
                            f"{norm}; expected metres (about 0.5 for a person)")
    return joints


def parse_scene(text: str | None):
    """A scene from JSON (inline or a file): {"type": "Wall", "plane": [...]}, or a list of such.
    A malformed scene raises a :class:`~mic_sim.errors.UserError` naming the piece and field."""
    if not text:
        return None
    from mic_sim.sim import scenes as S

    p = Path(text)
    source = f"--scene {p}" if p.is_file() else "--scene"
    try:
        data = json.loads(p.read_text() if p.is_file() else text)
    except json.JSONDecodeError as err:
        hint = "" if text.lstrip().startswith(("{", "[")) else " nor an existing file"
        raise UserError(f"{source}: not valid JSON{hint} ({err.msg} at character {err.pos}); expected "
                        '{"type": "Wall", "plane": [0, 0, 1, -1]} or a list of such pieces') from None
    items = data if isinstance(data, list) else [data]
    if not items:
        raise UserError(f"{source}: an empty list; expected one or more scene pieces")
    pieces = [_piece(S, item, source) for item in items]
    return pieces[0] if len(pieces) == 1 else S.Scene(tuple(pieces))


def _piece(S, item, source: str):
    """One scene piece from its JSON object, every field checked against the piece's defaults."""
    if not isinstance(item, dict):
        raise UserError(f"{source}: a piece must be a JSON object with a \"type\", got {json.dumps(item)}")
    item = dict(item)
    kind = item.pop("type", None)
    if kind not in PIECES:
        raise UserError(f"{source}: piece type must be one of {', '.join(PIECES)}, got {kind!r}")
    cls = getattr(S, kind)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(item) - set(fields))
    if unknown:
        raise UserError(f"{source}: {kind} has no field {', '.join(unknown)}; its fields are "
                        f"{', '.join(fields)}")
    out = {}
    for name, value in item.items():
        default = fields[name].default
        try:
            if isinstance(default, tuple) and (not default or isinstance(default[0], str)):
                if isinstance(value, str) or not isinstance(value, list):
                    raise TypeError
                out[name] = tuple(str(v) for v in value)
            elif isinstance(default, tuple):
                if not isinstance(value, list) or len(value) != len(default):
                    raise TypeError
                out[name] = tuple(float(v) for v in value)
            elif isinstance(default, str):
                if not isinstance(value, str):
                    raise TypeError
                out[name] = value
            elif name == "side":
                if value not in (None, 1, -1):
                    raise TypeError
                out[name] = value
            else:
                if isinstance(value, (bool, str)) or value is None:
                    raise TypeError
                out[name] = float(value)
        except (TypeError, ValueError):
            want = (f"a list of {len(default)} numbers" if isinstance(default, tuple) and default
                    and not isinstance(default[0], str) else "a list of geom names"
                    if isinstance(default, tuple) else "a string" if isinstance(default, str)
                    else "1, -1 or null" if name == "side" else "a number")
            raise UserError(f"{source}: {kind}.{name} must be {want}, got {json.dumps(value)}") from None
    try:
        return cls(**out)
    except ValueError as err:
        raise UserError(f"{source}: {kind}: {err}") from None


def _result_json(r) -> dict:
    d = {"passed": r.passed, "reason": r.reason, "score": r.score}
    diag = {}
    for k, v in r.diagnostics.items():
        diag[k] = v.tolist() if isinstance(v, np.ndarray) else v
    d["diagnostics"] = diag
    return d


def _calibration(path):
    """The calibration of ``--calibration PATH`` (None: the shipped one); a UserError if unusable."""
    from mic_sim.sim.check import Calibration

    if path is None:
        return Calibration.load()
    path = readable_file(path, "calibration file (.json)")
    try:
        return Calibration.load(path)
    except (ValueError, TypeError, AttributeError, UnicodeError) as err:
        raise UserError(f"--calibration {path}: not a calibration JSON ({' '.join(str(err).split())}); "
                        "expected one written by `mic-sim sim calibrate`") from None


def _output_path(path, option: str, suffixes: tuple[str, ...] | None = None) -> Path:
    """An output file path checked before any work: not a directory, a known suffix."""
    out = Path(path)
    if out.is_dir():
        raise UserError(f"{option} {out}: is a directory, expected a file name")
    if suffixes and out.suffix.lower() not in suffixes:
        raise UserError(f"{option} {out}: unknown file type {out.suffix or '(none)'!r}; expected "
                        f"{', '.join(suffixes)}")
    return out


def cmd_check(args) -> int:
    from mic_sim.sim import SimulationCheck

    render = None
    if getattr(args, "render", None):
        from mic_sim.sim import render as R

        render = _output_path(args.render, "--render", R.SUFFIXES)
    out = _output_path(args.json, "--json") if args.json else None
    cal = _calibration(args.calibration)
    scene = parse_scene(args.scene)
    joints, lengths, texts = load_motions(args.file)
    if render is not None and not 0 <= args.render_motion < len(joints):
        raise UserError(f"--render-motion {args.render_motion}: the file holds motions 0 to "
                        f"{len(joints) - 1}")
    check = SimulationCheck(scene=scene, calibration=cal, record_qpos=render is not None)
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
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps({"file": str(args.file), "results": [_result_json(r) for r in results]}))
        print(f"wrote {out}")
    if render is not None:
        from mic_sim.sim import render as R

        k = args.render_motion
        L = int(lengths[k]) if lengths is not None else joints.shape[1]
        scene_k = scene[k] if isinstance(scene, list) else scene
        name = f"{Path(args.file).name}, motion {k}" + (f" ({texts[k][:40]})" if texts else "")
        try:
            R.render_result(joints[k, :L], results[k], render, scene=scene_k, calibration=cal, title=name)
        except R.NoGL as err:
            print(f"mic-sim check: render skipped: {err}", file=sys.stderr)
            return 0
        print(f"wrote {render}")
    return 0


def cmd_calibrate(args) -> int:
    from mic_sim.sim.calibration_report import run_calibration

    data = existing_dir(args.data, "dataset folder")
    for split in ("train", "test"):
        if not (Path(data) / f"{split}.npz").is_file():
            raise UserError(f"--data {data}: not a dataset folder (no {split}.npz); make one with "
                            "`mic-sim data prepare`")
    if args.n_train < 1 or args.n_test < 1:
        raise UserError(f"--n-train {args.n_train} / --n-test {args.n_test}: each needs at least 1 clip")
    if not 0.0 < args.q <= 100.0:
        raise UserError(f"--q {args.q}: a percentile, expected a number in (0, 100]")
    if args.margin <= 0.0:
        raise UserError(f"--margin {args.margin}: expected a positive factor such as 1.1")
    if Path(args.out).is_file():
        raise UserError(f"--out {args.out}: is a file, expected a folder for the report")

    if args.no_install:
        target = None
    else:
        target = Path(args.install_to) if args.install_to else "default"
    run_calibration(args.data, Path(args.out), n_train=args.n_train, n_test=args.n_test, seed=args.seed,
                    package_file=target, q=args.q, margin=args.margin)
    return 0


def cmd_export(args) -> int:
    from mic_sim.sim.humanoid import export_mjcf

    out = _output_path(args.out, "--out")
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
    p.add_argument("--render", default=None, metavar="OUT",
                   help="draw the reference and the simulated body side by side: a filmstrip .png, or a "
                   ".gif / .mp4 video (MuJoCo's offscreen renderer; MUJOCO_GL=egl by default)")
    p.add_argument("--render-motion", type=int, default=0, metavar="K",
                   help="which motion of the file --render draws (default 0)")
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
