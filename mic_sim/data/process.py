"""Source joints -> canonical 20 fps windows (HumanML3D processing, spec MDM-HUMANML3D-REFERENCE §1.2, §1.4).

Order per take: repair coincident joints, resample to 20 fps (cubic interpolation: 30 fps does not
divide), retarget onto the canonical skeleton (``uniform_skeleton``), crop into windows, canonicalise
each window (floor y=0, frame-0 root at the xz origin, face +Z), mirror, encode to 263-d features.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from mic_sim.motion.features import canonicalize, encode
from mic_sim.motion.retarget import uniform_skeleton
from mic_sim.motion.skeleton import FPS, MAX_FRAMES, mirror_joints

from .rigs import check_bones, repair_coincident

MIN_FEATURE_ROWS = 40  # HumanML3D keeps 40 <= length (feature rows)
WINDOW = MAX_FRAMES + 1  # joint frames of a full window: 196 feature rows
STRIDE = 98


@dataclass
class Window:
    start: int  # first frame (20 fps) of the window in the take
    joints: np.ndarray  # (T, 22, 3) float32, canonical
    features: np.ndarray  # (T-1, 263) float32
    mirrored: bool
    phase: str | None = None  # the phase the window was cut from (``process_take(phases=...)``)


def phase_spans(n_frames: int, seg_t0: float, start_s: float, stop_s: float | None,
                min_frames: int = MIN_FEATURE_ROWS + 1, window: int = WINDOW, stride: int = STRIDE
                ) -> list[tuple[int, int]]:
    """``(start, stop)`` 20 fps frame windows of a segment (first frame at ``seg_t0`` s of the source file)
    inside the phase ``[start_s, stop_s]`` (seconds of the source file; ``stop_s`` None = to the end).

    The phase is clipped to the segment and windowed like a take (``window_starts``): none if fewer than
    ``min_frames`` frames of it fall in the segment.
    """
    k0 = max(0, int(np.ceil((start_s - seg_t0) * FPS - 1e-6)))
    k1 = n_frames if stop_s is None else min(n_frames, int(np.floor((stop_s - seg_t0) * FPS + 1e-6)) + 1)
    if k1 - k0 < min_frames:
        return []
    return [(k0 + a, k0 + b) for a, b in window_starts(k1 - k0, window, stride, min_frames)]


def resample(joints: np.ndarray, fps_in: float, fps_out: float = FPS) -> np.ndarray:
    """Resample ``(T, ...)`` from ``fps_in`` to ``fps_out`` by cubic-spline interpolation in time.

    Output frame k sits at time k / fps_out, for every k with k / fps_out <= (T - 1) / fps_in. When
    fps_in / fps_out is an integer this equals taking every k-th frame (HumanML3D's stride).
    """
    x = np.asarray(joints, dtype=np.float64)
    t_in = x.shape[0]
    if t_in < 2:
        raise ValueError("resample: need at least 2 frames")
    duration = (t_in - 1) / fps_in
    n_out = int(np.floor(duration * fps_out + 1e-6)) + 1
    pos = np.arange(n_out) * (fps_in / fps_out)  # output times in input-frame units
    ratio = fps_in / fps_out
    if abs(ratio - round(ratio)) < 1e-6:
        return x[np.round(pos).astype(int)].copy()
    flat = x.reshape(t_in, -1)
    spline = CubicSpline(np.arange(t_in), flat, axis=0)
    return spline(pos).reshape((n_out,) + x.shape[1:])


def window_starts(n_frames: int, window: int = WINDOW, stride: int = STRIDE,
                  min_frames: int = MIN_FEATURE_ROWS + 1) -> list[tuple[int, int]]:
    """``(start, stop)`` windows of at most ``window`` frames covering a take of ``n_frames``.

    Takes shorter than ``min_frames`` give none; a take that fits gives one; longer ones give windows
    every ``stride`` frames plus one aligned to the end, so no tail is lost.
    """
    if n_frames < min_frames:
        return []
    if n_frames <= window:
        return [(0, n_frames)]
    starts = list(range(0, n_frames - window + 1, stride))
    if starts[-1] + window < n_frames:
        starts.append(n_frames - window)
    return [(s, s + window) for s in starts]


def trim_glitch_frames(joints: np.ndarray, fps: float, factor: float = 3.0, floor_speed: float = 5.0,
                       margin_s: float = 0.05, max_trim_s: float = 0.5) -> tuple[np.ndarray, int, int]:
    """Trim leading/trailing frames whose fastest joint moves implausibly fast.

    Frame k counts as a glitch when max_j |P[k+1, j] - P[k, j]| * fps exceeds ``max(factor * median,
    floor_speed)`` m/s (median over the clip). This catches the iClone rest/T-pose frame 0 in
    007_03..007_12 (a 2-3 m jump, SOURCES.md §2.2) and the first ~4 frames of the CMU Daz files, which
    blend in from another pose at 20-30 m/s. After a trimmed run, ``margin_s`` more seconds are dropped.
    Returns the trimmed joints and the counts trimmed at the start and at the end.
    """
    t = joints.shape[0]
    if t < 4:
        return joints, 0, 0
    v = np.linalg.norm(joints[1:] - joints[:-1], axis=-1).max(axis=-1) * fps  # (T-1,)
    thr = max(factor * float(np.median(v)), floor_speed)
    max_trim = int(max_trim_s * fps)
    margin = int(np.ceil(margin_s * fps))
    head = 0
    while head < min(max_trim, v.size) and v[head] > thr:
        head += 1
    tail = 0
    while tail < min(max_trim, v.size - head) and v[v.size - 1 - tail] > thr:
        tail += 1
    head = head + margin if head else 0
    tail = tail + margin if tail else 0
    if head + tail >= t - 2:
        return joints, 0, 0
    return joints[head: t - tail], head, tail


def split_at_glitches(joints: np.ndarray, fps: float, factor: float = 4.0, floor_speed: float = 15.0,
                      margin_s: float = 0.05) -> list[tuple[int, int]]:
    """``(start, stop)`` frame ranges of a take cut at interior glitches (single-frame jumps).

    A transition k -> k+1 whose fastest joint exceeds ``max(factor * median, floor_speed)`` m/s is a
    glitch (e.g. CMU 03_02 / iClone 003_02 jump 20-40 m/s mid-take); the take is cut there and
    ``margin_s`` seconds are dropped on both sides. A take without glitches gives ``[(0, T)]``.
    """
    t = joints.shape[0]
    if t < 4:
        return [(0, t)]
    v = np.linalg.norm(joints[1:] - joints[:-1], axis=-1).max(axis=-1) * fps
    thr = max(factor * float(np.median(v)), floor_speed)
    bad = np.flatnonzero(v > thr)
    if bad.size == 0:
        return [(0, t)]
    margin = int(np.ceil(margin_s * fps))
    segs, start = [], 0
    for k in bad:
        stop = k + 1 - margin  # frames start..k are before the jump
        if stop - start >= 2:
            segs.append((start, stop))
        start = max(start, k + 1 + margin)
    if t - start >= 2:
        segs.append((start, t))
    return segs


def encode_window(canon: np.ndarray, start: int, phase: str | None = None,
                  mirror: bool = True) -> list[Window]:
    """A canonical window ``(T, 22, 3)`` (and its mirror) encoded to features; ValueError if non-finite."""
    canon = np.asarray(canon, dtype=np.float32)
    variants = [(canon, False)]
    if mirror:
        variants.append((mirror_joints(canon).astype(np.float32), True))
    out = []
    for jj, m in variants:
        feats = encode(jj.astype(np.float64), canonical=True)
        if not np.all(np.isfinite(feats)):
            raise ValueError("non-finite features")
        out.append(Window(start, jj, feats.astype(np.float32), m, phase))
    return out


def process_take(joints_m: np.ndarray, fps: float, mirror: bool = True, min_rows: int = MIN_FEATURE_ROWS,
                 phases: list[tuple[float, float | None, str]] | None = None) -> tuple[list[Window], dict]:
    """Source SMPL-22 joints in metres ``(T, 22, 3)`` at ``fps`` -> canonical windows (+ mirrors).

    Glitch frames at the ends are trimmed and the take is cut at interior glitches; segments of fewer
    than ``min_rows + 1`` frames at 20 fps are dropped (HumanML3D keeps >= 40 rows). ``Window.start`` is
    the window's first frame at 20 fps counted from the (trimmed) take start.
    ``phases`` = ``[(start_s, stop_s, name), ...]`` (seconds of the source file, before trimming; ``stop_s``
    None = the end): each phase is windowed on its own (``phase_spans``; phases may overlap) and its windows
    carry ``phase = name``; without it the whole take is windowed.
    Returns the windows and info (frames at 20 fps, repairs, frames trimmed at start/end, segments, and
    with ``phases`` the phases that gave no window).
    Raises ValueError with a reason when the take cannot be used.
    """
    j = np.asarray(joints_m, dtype=np.float64)
    if j.ndim != 3 or j.shape[1:] != (22, 3):
        raise ValueError(f"expected (T, 22, 3) joints, got {j.shape}")
    if not np.all(np.isfinite(j)):
        raise ValueError("non-finite joint positions")
    j, head, tail = trim_glitch_frames(j, fps)
    j, repairs = repair_coincident(j)
    check_bones(j)
    segments = split_at_glitches(j, fps)
    out: list[Window] = []
    frames20 = []
    used_phases: set[str] = set()
    for a, b in segments:
        j20 = resample(j[a:b], fps)
        frames20.append(int(j20.shape[0]))
        if phases is None:
            spans = [(s, e, None) for s, e in window_starts(j20.shape[0], min_frames=min_rows + 1)]
        else:
            seg_t0 = (head + a) / fps
            spans = [(s, e, name) for p0, p1, name in phases
                     for s, e in phase_spans(j20.shape[0], seg_t0, p0, p1, min_frames=min_rows + 1)]
            used_phases.update(name for _, _, name in spans)
        if not spans:
            continue
        offset = int(round(a / fps * FPS))
        retargeted = uniform_skeleton(j20)
        for s, e, name in spans:
            canon = canonicalize(retargeted[s:e]).astype(np.float32)
            out.extend(encode_window(canon, offset + s, name, mirror))
    info = {"frames_20fps": int(sum(frames20)), "repairs": repairs, "trimmed_frames": [head, tail],
            "segments": len(segments)}
    if phases is not None:
        info["phases_without_window"] = [name for _, _, name in phases if name not in used_phases]
    if not out:
        detail = f"{frames20} frames at 20 fps" if len(frames20) > 1 else f"{sum(frames20)} frames at 20 fps"
        raise ValueError(f"too short: {detail} (< {min_rows + 1})")
    return out, info
