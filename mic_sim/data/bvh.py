"""Generic BVH reader with vectorised forward kinematics.

Channels and rotation orders are read per joint from each ``CHANNELS`` line; position channels are
honoured on every joint (Bandai carries the global translation on ``Hips``, not on the root).
End Sites become joints named ``<parent>_end``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


class BVHError(ValueError):
    """A BVH file that cannot be parsed."""


@dataclass
class BVH:
    names: list[str]
    parents: np.ndarray  # (J,) int, -1 for the root
    offsets: np.ndarray  # (J, 3) float64, file units
    channels: list[list[str]]  # per joint, e.g. ["Xposition", ..., "Zrotation", ...]; [] for End Sites
    motion: np.ndarray  # (T, C) float64, channel values in file order
    frame_time: float
    channel_start: list[int] = field(default_factory=list)

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    @property
    def num_frames(self) -> int:
        return int(self.motion.shape[0])

    def index(self, name: str) -> int:
        return self.names.index(name)


def parse_bvh(text: str | bytes) -> BVH:
    """Parse BVH text (or bytes, decoded as Latin-1 so that no byte can fail)."""
    if isinstance(text, bytes):
        text = text.decode("latin-1")
    head, sep, tail = text.partition("MOTION")
    if not sep:
        raise BVHError("no MOTION section")
    tokens = head.split()
    if not tokens or tokens[0] != "HIERARCHY":
        raise BVHError("no HIERARCHY header")
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[list[str]] = []
    stack: list[int] = []
    pending: int | None = None  # joint just declared, waiting for its "{"
    i = 1
    try:
        while i < len(tokens):
            tok = tokens[i]
            if tok in ("ROOT", "JOINT"):
                parent = stack[-1] if stack else -1
                if tok == "ROOT" and names:
                    raise BVHError("more than one ROOT")
                names.append(tokens[i + 1])
                parents.append(parent)
                offsets.append([0.0, 0.0, 0.0])
                channels.append([])
                pending = len(names) - 1
                i += 2
            elif tok == "End":  # "End Site"
                parent = stack[-1]
                names.append(f"{names[parent]}_end")
                parents.append(parent)
                offsets.append([0.0, 0.0, 0.0])
                channels.append([])
                pending = len(names) - 1
                i += 2
            elif tok == "{":
                if pending is None:
                    raise BVHError("unexpected '{'")
                stack.append(pending)
                pending = None
                i += 1
            elif tok == "}":
                stack.pop()
                i += 1
            elif tok == "OFFSET":
                offsets[stack[-1]] = [float(v) for v in tokens[i + 1 : i + 4]]
                i += 4
            elif tok == "CHANNELS":
                n = int(tokens[i + 1])
                channels[stack[-1]] = tokens[i + 2 : i + 2 + n]
                i += 2 + n
            else:
                raise BVHError(f"unexpected token {tok!r} in HIERARCHY")
    except (IndexError, ValueError) as err:
        if isinstance(err, BVHError):
            raise
        raise BVHError(f"malformed HIERARCHY: {err}") from err
    if stack or not names:
        raise BVHError("unbalanced braces or empty hierarchy")
    valid = {"Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation"}
    for ch in channels:
        bad = [c for c in ch if c not in valid]
        if bad:
            raise BVHError(f"unknown channel {bad[0]!r}")

    lines = tail.lstrip().split("\n", 2)
    if len(lines) < 3 or not lines[0].startswith("Frames:") or not lines[1].startswith("Frame Time:"):
        raise BVHError("missing 'Frames:' / 'Frame Time:' lines")
    try:
        n_frames = int(lines[0].split(":")[1])
        frame_time = float(lines[1].split(":")[1])
    except ValueError as err:
        raise BVHError(f"bad frame header: {err}") from err
    n_ch = sum(len(c) for c in channels)
    values = np.fromstring(lines[2], sep=" ") if lines[2].strip() else np.zeros(0)
    if frame_time <= 0 or n_frames <= 0:
        raise BVHError(f"bad frame count {n_frames} or frame time {frame_time}")
    if values.size < n_frames * n_ch:
        # a truncated file: keep the complete frames only
        n_frames = values.size // n_ch
        if n_frames == 0:
            raise BVHError("no complete motion frame")
    motion = values[: n_frames * n_ch].reshape(n_frames, n_ch)
    if not np.all(np.isfinite(motion)):
        raise BVHError("non-finite motion values")
    starts = np.cumsum([0] + [len(c) for c in channels])[:-1].tolist()
    return BVH(names, np.array(parents), np.array(offsets, dtype=np.float64), channels, motion,
               frame_time, starts)


def _axis_rotation(axis: str, angle: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) about one axis by ``angle`` radians (column-vector convention)."""
    c, s = np.cos(angle), np.sin(angle)
    one, zero = np.ones_like(angle), np.zeros_like(angle)
    if axis == "X":
        rows = [[one, zero, zero], [zero, c, -s], [zero, s, c]]
    elif axis == "Y":
        rows = [[c, zero, s], [zero, one, zero], [-s, zero, c]]
    else:
        rows = [[c, -s, zero], [s, c, zero], [zero, zero, one]]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def euler_to_matrix(angles_deg: np.ndarray, order: str) -> np.ndarray:
    """Intrinsic Euler rotation R = R_order[0] @ R_order[1] @ ... for angles ``(..., len(order))`` degrees."""
    rad = np.deg2rad(angles_deg)
    out = None
    for k, axis in enumerate(order):
        r = _axis_rotation(axis, rad[..., k])
        out = r if out is None else out @ r
    if out is None:
        return np.broadcast_to(np.eye(3), angles_deg.shape[:-1] + (3, 3)).copy()
    return out


def bvh_forward_kinematics(bvh: BVH) -> np.ndarray:
    """World positions ``(T, J, 3)`` (file units) of every joint and End Site, vectorised over frames."""
    t = bvh.num_frames
    j = len(bvh.names)
    pos = np.zeros((t, j, 3))
    rot = np.zeros((t, j, 3, 3))
    for k in range(j):  # loop over joints only; every step is vectorised over frames
        chans = bvh.channels[k]
        start = bvh.channel_start[k]
        local_t = np.broadcast_to(bvh.offsets[k], (t, 3)).copy()
        rot_order = ""
        rot_cols = []
        for c_i, name in enumerate(chans):
            col = bvh.motion[:, start + c_i]
            if name.endswith("position"):
                local_t[:, "XYZ".index(name[0])] = col
            else:
                rot_order += name[0]
                rot_cols.append(col)
        if rot_cols:
            local_r = euler_to_matrix(np.stack(rot_cols, axis=-1), rot_order)
        else:
            local_r = np.broadcast_to(np.eye(3), (t, 3, 3))
        p = bvh.parents[k]
        if p < 0:
            pos[:, k] = local_t
            rot[:, k] = local_r
        else:
            pos[:, k] = pos[:, p] + np.einsum("tij,tj->ti", rot[:, p], local_t)
            rot[:, k] = rot[:, p] @ local_r
    return pos
