"""Figures for reports/: per-task metric bars, pass-failure reasons, motions drawn with the scene.

The scene is drawn by an injected callable ``scene_plot(ax, task, info)`` on a 3-D axes whose
coordinates are the world's (x, z, y) (plot z is up), so this module needs no sim code. Motions come
from the cells' stored ``joints`` arrays ``(T, 22, 3)``; ``info["length"]`` truncates them.
"""

from __future__ import annotations

import json
import math
import sys
import textwrap
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; never needs a display
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from ..motion.skeleton import FEET, FPS, HEAD, KINEMATIC_CHAIN, LEFT_WRIST, PELVIS  # noqa: E402
from .grid import METHOD_LABELS, METRIC_LABELS, OURS, RATE_METRICS, TABLE_METRICS, TASKS  # noqa: E402
from .store import ResultStore  # noqa: E402

ScenePlot = Callable[[object, str, dict], None]
# failure reasons get distinct non-green colours (green = "ok"; black = the cell raised)
FAILURE_COLORS = [
    "tab:red",
    "tab:orange",
    "tab:purple",
    "tab:brown",
    "tab:pink",
    "tab:gray",
    "tab:olive",
    "tab:cyan",
    "tab:blue",
    "gold",
]
MIC_VARIANTS = OURS  # MIC, its ablations, MIC without warm start and the warm start: never "a baseline"


def _task_rows(tables: dict) -> dict[str, pd.DataFrame]:
    """Per task, the union of its rows over the tables (a shared cell appears once)."""
    frames = [t.data for t in tables.values()]
    if not frames:
        return {}
    all_rows = pd.concat(frames, ignore_index=True).drop_duplicates(["task", "method"])
    return {task: g.reset_index(drop=True) for task, g in all_rows.groupby("task", sort=False)}


def _color(method: str) -> str:
    """MIC red, our other rows (warm start, ablations, MIC without warm start) orange, baselines blue."""
    return "tab:red" if method == "mic" else "tab:orange" if method in OURS else "tab:blue"


def plot_metric_bars(task: str, data: pd.DataFrame, path: Path) -> Path:
    """One panel per metric: bars = ours with their 95 % interval as error bars (Wilson for rates,
    bootstrap of the mean otherwise; ``<metric>_lo`` / ``_hi`` of the table), black ticks = the paper's
    value. Both Pass columns and the degenerate-motion diagnostics (travel, text match) are panels."""
    metrics = [m for m in TABLE_METRICS if m in data]
    fig, axes = plt.subplots(
        1, len(metrics), figsize=(3.0 * len(metrics), 0.35 * len(data) + 1.6), sharey=True
    )
    axes = np.atleast_1d(axes)
    y = np.arange(len(data))
    labels = data["label"] if "label" in data else data["method"]
    colors = [_color(m) for m in data["method"]]
    for ax, m in zip(axes, metrics):
        vals = data[m].astype(float).to_numpy()
        xerr = None
        if f"{m}_lo" in data and f"{m}_hi" in data:
            lo = data[f"{m}_lo"].astype(float).to_numpy()
            hi = data[f"{m}_hi"].astype(float).to_numpy()
            xerr = np.nan_to_num(np.stack([vals - lo, hi - vals]).clip(min=0.0))
        ax.barh(y, np.nan_to_num(vals), color=colors, alpha=0.8, xerr=xerr,
                error_kw={"ecolor": "0.25", "elinewidth": 0.9, "capsize": 2})
        paper_col = m + "_paper"
        if paper_col in data and data[paper_col].notna().any():
            ax.scatter(
                data[paper_col].astype(float), y, marker="|", s=160, color="black", label="paper", zorder=3
            )
        ax.set_title(METRIC_LABELS[m], fontsize=9)
        if m in RATE_METRICS:
            ax.set_xlim(0.0, 1.02)
        ax.grid(axis="x", alpha=0.3)
    axes[0].set_yticks(y, labels)
    axes[0].invert_yaxis()
    if axes[0].get_legend_handles_labels()[0]:
        axes[0].legend(loc="lower right", fontsize=7)
    fig.suptitle(f"{task}: ours (bars, 95 % intervals) vs paper (|)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_pass_reasons(rows: pd.DataFrame, path: Path) -> Path:
    """Per (task, method): the share of each SimulationCheck reason ("ok", "fell", ...) and errors."""
    if not len(rows):
        fig, ax = plt.subplots(figsize=(4, 1.5))
        ax.text(0.5, 0.5, "no cells", ha="center")
        ax.axis("off")
        fig.savefig(path, dpi=100)
        plt.close(fig)
        return path
    counts = (
        rows.assign(reason=rows["pass_reason"].fillna("unknown")).groupby(["task", "method", "reason"]).size()
    )
    share = counts / counts.groupby(level=[0, 1]).transform("sum")
    table = share.unstack("reason", fill_value=0.0)
    reasons = sorted(table.columns, key=lambda r: (r != "ok", r == "error", r))
    task_order = {t: i for i, t in enumerate(TASKS)}
    method_order = {m: i for i, m in enumerate(METHOD_LABELS)}
    idx = sorted(table.index, key=lambda tm: (task_order.get(tm[0], 99), method_order.get(tm[1], 99), tm))
    table = table.loc[idx, reasons]
    labels = [f"{t} · {METHOD_LABELS.get(m, m)}" for t, m in table.index]
    fig, ax = plt.subplots(figsize=(9, 0.28 * len(table) + 1.5))
    left = np.zeros(len(table))
    palette = iter(FAILURE_COLORS * (1 + len(reasons) // len(FAILURE_COLORS)))
    for r in reasons:
        vals = table[r].to_numpy()
        color = "tab:green" if r == "ok" else "black" if r == "error" else next(palette)
        ax.barh(np.arange(len(table)), vals, left=left, label=r, color=color)
        left += vals
    ax.set_yticks(np.arange(len(table)), labels, fontsize=7)
    ax.invert_yaxis()
    ax.set_xlim(0, 1)
    ax.set_xlabel("share of samples")
    ax.legend(bbox_to_anchor=(1.01, 1), loc="upper left", fontsize=7, title="pass reason")
    ax.set_title("Simulation check: pass / failure reasons")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


UNCONSTRAINED = ("mdm",)  # rows that ignore the constraints: drawn for reference, never "the best baseline"


def best_baseline(data: pd.DataFrame) -> str | None:
    """The strongest constrained comparison baseline (not one of our rows, not unconstrained MDM):
    highest Pass, then lowest Unsucc., then lowest C.Err."""
    cand = data[~data["method"].isin(MIC_VARIANTS + UNCONSTRAINED) & data["n"].gt(0)]
    if not len(cand):
        return None
    order = cand.assign(
        _p=-cand["pass"].fillna(-1), _u=cand["unsucc"].fillna(2), _c=cand["c_err"].fillna(np.inf)
    )
    return str(order.sort_values(["_p", "_u", "_c", "method"], kind="stable").iloc[0]["method"])


# --------------------------------------------------------------------------------------------------
# Motions in their scenes: side-view filmstrips (the paper's Figure 3)
# --------------------------------------------------------------------------------------------------

BONES = np.array([(a, b) for chain in KINEMATIC_CHAIN for a, b in zip(chain[:-1], chain[1:])])
BODY_RADIUS, HEAD_RADIUS = 0.05, 0.10  # m: the body as balls on the joints and along the bones
POSE_CMAP = "Blues"  # the poses' colour ramp (light -> dark = time); red is kept for violations
VIOLATION, VIOLATION_CMAP = "#d62728", "Reds"
SCENE_BAR, SCENE_AREA, SCENE_WALL, SCENE_SOLID = "#8c2d04", "#2ca02c", "#1f77b4", "0.45"


@dataclass
class TaskGeometry:
    """What a filmstrip draws of one motion's task, in motion coordinates (y up, metres).

    ``axis`` is the side view's horizontal direction (unit (x, z)) and ``origin`` its zero: a point's
    horizontal plot coordinate is ``u = (p_xz - origin) . axis``. ``bounds`` are the key-frame height
    terms ``(frame, joint, value, op)`` (op "=" target, ">" lower bound, "<" upper bound) and
    ``points`` the key-frame positions ``(label, frame, (x, y, z))``; ``bar`` = (x, z, yaw), ``area`` =
    (cx, cz, hx, hz), ``wall`` = (u of the target plane, u of the solid surface, normal (x, z) into the
    wall, plane value at the origin). ``rule`` says what a red frame means."""

    task: str
    length: int
    axis: np.ndarray
    origin: np.ndarray
    view: str
    rule: str
    key_frames: dict = field(default_factory=dict)
    bounds: tuple = ()
    points: tuple = ()
    bar: tuple | None = None
    area: tuple | None = None
    wall: tuple | None = None
    joint: int | None = None  # the constrained joint, marked with a dot

    def u(self, p: np.ndarray) -> np.ndarray:
        """Horizontal plot coordinate of points ``(..., 3)``."""
        p = np.asarray(p, dtype=np.float64)
        return (p[..., 0] - self.origin[0]) * self.axis[0] + (p[..., 2] - self.origin[1]) * self.axis[1]

    def excess(self, joints: np.ndarray) -> np.ndarray:
        """``(T,)`` metres by which each frame violates the task or its scene beyond the task's
        tolerance (0 where it does not): red frames are those with a positive excess."""
        from .tasks import TOL

        j = np.asarray(joints, dtype=np.float64)[: self.length]
        T = len(j)
        out = np.zeros(T)
        for frame, joint, value, op in self.bounds:
            if frame < T:
                y = j[frame, joint, 1]
                miss = abs(y - value) if op == "=" else (value - y if op == ">" else y - value)
                out[frame] = max(out[frame], miss - TOL)
        for _label, frame, pos in self.points:
            if frame < T:
                out[frame] = max(out[frame], float(np.linalg.norm(j[frame, self.joint] - pos)) - TOL)
        pts, radii = body_points(j)
        if self.bar is not None:
            from .tasks import BAR_HEIGHT, BAR_LENGTH, BAR_RADIUS

            x, z, yaw = self.bar
            d = pts - np.array([x, BAR_HEIGHT, z])
            along = np.array([np.cos(yaw), 0.0, np.sin(yaw)])
            t = np.clip(d @ along, -BAR_LENGTH / 2, BAR_LENGTH / 2)
            gap = np.linalg.norm(d - t[..., None] * along, axis=-1) - BAR_RADIUS - radii
            out = np.maximum(out, (-gap).max(axis=1))
        if self.area is not None:
            cx, cz, hx, hz = self.area
            outside = np.maximum(np.abs(j[..., 0] - cx) - hx, np.abs(j[..., 2] - cz) - hz)
            out = np.maximum(out, outside.max(axis=1) - TOL)
        if self.wall is not None:
            _u_plane, _u_solid, normal, s0 = self.wall
            # signed distance from the target plane, > 0 on the allowed side
            s = s0 - ((pts[..., 0] - self.origin[0]) * normal[0] + (pts[..., 2] - self.origin[1]) * normal[1])
            wrist = s0 - ((j[:, self.joint, 0] - self.origin[0]) * normal[0]
                          + (j[:, self.joint, 2] - self.origin[1]) * normal[1])
            out = np.maximum(out, np.abs(wrist) - TOL)
            from .tasks import WALL_OFFSET

            keep = np.ones(pts.shape[1], dtype=bool)
            keep[self.joint] = False  # the touching hand may reach the solid wall (GEO-1's exempt hand)
            depth = (radii[keep] - (s[:, keep] + WALL_OFFSET)).max(axis=1)
            out = np.maximum(out, depth)
        return np.clip(out, 0.0, None)


def body_points(joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The body as balls: ``(T, P, 3)`` centres (the 22 joints, then 3 points along each bone) and
    ``(P,)`` radii (``HEAD_RADIUS`` for the head, ``BODY_RADIUS`` otherwise)."""
    j = np.asarray(joints, dtype=np.float64)
    a, b = j[:, BONES[:, 0]], j[:, BONES[:, 1]]
    fr = np.array([0.25, 0.5, 0.75])[None, None, :, None]
    along = (a[:, :, None] + (b - a)[:, :, None] * fr).reshape(len(j), -1, 3)
    pts = np.concatenate([j, along], axis=1)
    radii = np.full(pts.shape[1], BODY_RADIUS)
    radii[HEAD] = HEAD_RADIUS
    return pts, radii


def _targets(info: dict) -> dict:
    t = info.get("targets")
    if isinstance(t, str):
        try:
            t = json.loads(t)
        except ValueError:
            t = None
    return t if isinstance(t, dict) else {}


def _unit(v, fallback=(0.0, 1.0)) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-6 else np.asarray(fallback, dtype=np.float64)


def _travel_axis(j: np.ndarray) -> np.ndarray:
    """The pelvis's overall floor-plane travel direction, or its first facing when it stays in place."""
    d = j[-1, PELVIS, [0, 2]] - j[0, PELVIS, [0, 2]]
    if np.linalg.norm(d) >= 0.3:
        return _unit(d)
    h = j[0, 1, [0, 2]] - j[0, 2, [0, 2]]  # left hip - right hip; forward = (-h_z, h_x)
    return _unit([-h[1], h[0]])


def task_geometry(task: str, joints: np.ndarray, info: dict | None = None) -> TaskGeometry:
    """The scene, key frames and view of ``task`` for one evaluated motion ``(L, 22, 3)`` (the cell's
    stored joints) and its cell ``info`` (``targets``); missing targets draw no scene piece."""
    from ..constraints import travel_direction
    from .tasks import BAR_HEIGHT, TOL, WALL_OFFSET, bar_placement

    j = np.asarray(joints, dtype=np.float64)
    L = len(j)
    tg = _targets(info or {})
    origin = j[0, PELVIS, [0, 2]].copy()
    tol = f"{TOL * 100:.0f} cm"
    ends = {0: "start", L // 2: "mid", L - 1: "end"}
    kw: dict = {}
    if task == "HSI-2":
        x, z, yaw = bar_placement(j, L)
        hips = j[L // 2, 1, [0, 2]] - j[L // 2, 2, [0, 2]]
        axis = travel_direction(j[:, PELVIS][:, [0, 2]], L, 5, hips_xz=hips)
        hi, lo = float(tg.get("head_high", 1.5)), float(tg.get("head_low", 0.5))
        fmax = float(tg.get("foot_max", 0.0))
        kw = dict(bar=(x, z, yaw), key_frames=ends, joint=HEAD,
                  bounds=((0, HEAD, hi, ">"), (L - 1, HEAD, hi, ">"), (L // 2, HEAD, lo, "<"),
                          (L // 2, FEET[0], fmax, "<"), (L // 2, FEET[1], fmax, "<")),
                  view="side view along the travel at the bar (the bar seen end-on)",
                  rule=f"the body ({BODY_RADIUS * 100:.0f} cm balls, head {HEAD_RADIUS * 100:.0f} cm) meets "
                       f"the {BAR_HEIGHT:.1f} m bar, or a key frame misses its head / foot bound by more "
                       f"than {tol}")
    elif task == "HSI-1" and "head_heights" in tg:
        h = [float(v) for v in tg["head_heights"]]
        axis = _travel_axis(j)
        kw = dict(key_frames=ends, joint=HEAD,
                  bounds=tuple((f, HEAD, v, "=") for f, v in zip((0, L // 2, L - 1), h)),
                  view="side view along the travel",
                  rule=f"the head misses its key-frame height by more than {tol}")
    elif task == "HSI-3" and "center" in tg:
        (cx, cz), (hx, hz) = tg["center"], tg.get("half_size", (1.0, 1.0))
        axis = _travel_axis(j)
        kw = dict(area=(float(cx), float(cz), float(hx), float(hz)), view="side view along the travel",
                  rule=f"a joint is more than {tol} outside the area")
    elif task == "GEO-1" and "plane" in tg:
        A, B, C, D = (float(v) for v in tg["plane"])
        norm = float(np.linalg.norm([A, B, C]))
        side = 1.0 if A * j[0, PELVIS, 0] + B * j[0, PELVIS, 1] + C * j[0, PELVIS, 2] + D >= 0 else -1.0
        axis = _unit(-side * np.array([A, C]))  # from the allowed side into the wall
        s0 = side * (A * origin[0] + C * origin[1] + D + B * float(j[0, PELVIS, 1])) / norm
        kw = dict(wall=(s0, s0 + WALL_OFFSET, axis, s0), joint=LEFT_WRIST,
                  view="side view along the wall (the wall seen edge-on, on the right)",
                  rule=f"the left wrist is more than {tol} off the wall's plane, or a body part is past the "
                       "solid wall")
    elif task == "HOI-1" and "p0" in tg:
        p0, p1 = (np.asarray(tg[k], dtype=np.float64) for k in ("p0", "p1"))
        axis = _unit((p1 - p0)[[0, 2]], fallback=_travel_axis(j))
        kw = dict(points=(("p0", 0, p0), ("p1", L - 1, p1)),
                  key_frames={0: "grasp at p0", L - 1: "deliver at p1"},
                  joint=LEFT_WRIST, view="side view along p0 -> p1",
                  rule=f"the left wrist is more than {tol} from p0 at the first frame or from p1 at the last")
    else:
        axis = _travel_axis(j)
        kw = dict(view="side view along the travel", rule="no constraint to draw")
    return TaskGeometry(task=task, length=L, axis=np.asarray(axis, dtype=np.float64), origin=origin, **kw)


def pick_frames(L: int, n: int, keys=(), excess: np.ndarray | None = None) -> list[int]:
    """``n`` frames spread over [0, L), the key frames replacing the nearest of them, and the worst
    violating frame too when none of the picks violates."""
    picks = sorted({int(round(v)) for v in np.linspace(0, L - 1, max(2, min(n, L)))})
    want = [int(k) for k in keys if 0 <= int(k) < L]
    if excess is not None and np.any(excess > 0) and not np.any(excess[picks] > 0):
        want.append(int(np.argmax(excess)))
    for k in want:
        if k in picks:
            continue
        free = [i for i, p in enumerate(picks) if p not in want]
        if not free:
            picks.append(k)
        else:
            picks[min(free, key=lambda i: abs(picks[i] - k))] = k
        picks = sorted(set(picks))
    return picks


@dataclass
class Strip:
    """A filmstrip's layout: per drawn frame its shift (m added to its true horizontal place) and its
    slot ``[lo, hi]`` in plot coordinates; the scene is drawn in each slot at that slot's shift."""

    frames: list
    shifts: np.ndarray
    lo: np.ndarray
    hi: np.ndarray

    @property
    def extent(self) -> tuple[float, float]:
        return float(self.lo[0]), float(self.hi[-1])


def strip_layout(U: np.ndarray, frames: list[int], gap: float = 0.12, pad: float = 0.45) -> Strip:
    """Shift the frames apart along the strip: each keeps its true place (``U``: ``(T, 22)`` horizontal
    joint coordinates) unless it would overlap the frame before, then it is pushed right just enough
    (shifts never decrease, so time reads left to right)."""
    shifts, left, right = [], [], []
    s, prev_hi = 0.0, -np.inf
    for t in frames:
        lo, hi = float(U[t].min()), float(U[t].max())
        s = max(s, prev_hi + gap - lo)
        shifts.append(s)
        left.append(lo + s)
        right.append(hi + s)
        prev_hi = hi + s
    left, right = np.array(left), np.array(right)
    cuts = (right[:-1] + left[1:]) / 2
    return Strip(list(frames), np.array(shifts), np.r_[left[0] - pad, cuts], np.r_[cuts, right[-1] + pad])


def _pose_colors(n: int, bad: np.ndarray | None = None) -> np.ndarray:
    """``(n, 4)`` RGBA of n poses in time order: light to dark blue, and light to dark red for the
    ``bad`` ones (a violated frame still shows when it is)."""
    ramp = np.linspace(0.45, 0.95, n)
    out = plt.get_cmap(POSE_CMAP)(ramp)
    if bad is not None and np.any(bad):
        out[bad] = plt.get_cmap(VIOLATION_CMAP)(0.55 + 0.4 * ramp[bad])
    return out


def _area_interval(geom: TaskGeometry, pelvis_xz: np.ndarray, u_pelvis: float) -> tuple[float, float] | None:
    """The u-interval of the area along the view line through a frame's pelvis (None: it misses)."""
    cx, cz, hx, hz = geom.area
    lo, hi = -np.inf, np.inf
    for c, h, q, a in ((cx, hx, pelvis_xz[0], geom.axis[0]), (cz, hz, pelvis_xz[1], geom.axis[1])):
        if abs(a) < 1e-9:
            if abs(q - c) >= h:
                return None
            continue
        t1, t2 = sorted(((c - h - q) / a, (c + h - q) / a))
        lo, hi = max(lo, t1), min(hi, t2)
    return (u_pelvis + lo, u_pelvis + hi) if lo < hi else None


def draw_side_scene(ax, geom: TaskGeometry, joints: np.ndarray, strip: Strip, top: float) -> None:
    """The scene at its true place relative to each drawn frame, clipped to the frame's slot."""
    from .tasks import BAR_HEIGHT, BAR_RADIUS

    for k, t in enumerate(strip.frames):
        s, lo, hi = strip.shifts[k], strip.lo[k], strip.hi[k]
        if geom.area is not None:
            iv = _area_interval(geom, joints[t, PELVIS, [0, 2]], float(geom.u(joints[t, PELVIS])))
            if iv is not None:
                a, b = max(lo, iv[0] + s), min(hi, iv[1] + s)
                if a < b:
                    ax.fill_between([a, b], -0.04, 0.0, color=SCENE_AREA, alpha=0.35, lw=0, zorder=1)
                for e in iv:
                    if lo <= e + s <= hi:
                        ax.plot([e + s, e + s], [0, top], color=SCENE_AREA, lw=1.4, ls="--", zorder=1)
        if geom.wall is not None:
            u_plane, u_solid = geom.wall[0] + s, geom.wall[1] + s
            if lo <= u_plane <= hi:
                ax.plot([u_plane, u_plane], [0, top], color=SCENE_WALL, lw=1.4, ls="--", zorder=1)
            if u_solid <= hi:
                a = max(lo, u_solid)
                ax.fill_between([a, hi], 0, top, color=SCENE_SOLID, alpha=0.25, lw=0, hatch="//",
                                zorder=0)
        if geom.bar is not None:
            xb = float(geom.u(np.array([geom.bar[0], 0.0, geom.bar[1]]))) + s
            if lo <= xb <= hi or t == geom.length // 2:
                ax.add_patch(plt.Circle((xb, BAR_HEIGHT), max(BAR_RADIUS, 0.045), color=SCENE_BAR, zorder=4))
        for f, joint, value, op in geom.bounds:
            if f == t and joint == HEAD:
                x = joints[t, HEAD]
                xc = float(geom.u(x)) + s
                ax.plot([xc - 0.25, xc + 0.25], [value, value], color="black", lw=1.3, zorder=3)
                txt = f"{value:.2f}" if op == "=" else ("\u2265" if op == ">" else "\u2264") + f"{value:.1f}"
                ax.text(xc - 0.25, value + 0.03, txt, fontsize=6.5, va="bottom", ha="left", zorder=6)
        for label, f, pos in geom.points:
            if f == t:
                xp = float(geom.u(pos)) + s
                if label == "p0":
                    ax.plot([xp, xp], [0, pos[1] - 0.05], color="#8c6d31", lw=3, alpha=0.5, zorder=1)
                    ax.add_patch(plt.Rectangle((xp - 0.05, pos[1] - 0.05), 0.1, 0.1, color="gold", ec="k",
                                               lw=0.6, zorder=4))
                else:
                    ax.plot([xp], [pos[1]], marker="*", ms=12, color="gold", mec="k", mew=0.6, zorder=4)
                ax.text(xp, pos[1] + 0.09, label, fontsize=8, ha="center", zorder=6)
        if k and abs(strip.shifts[k] - strip.shifts[k - 1]) > 0.01:
            ax.plot([lo, lo], [-0.05, top], color="0.6", lw=0.8, ls=":", zorder=0)


def draw_filmstrip(ax, geom: TaskGeometry, joints: np.ndarray, frames: list[int], excess: np.ndarray,
                   fps: float = FPS) -> Strip:
    """Side view of ``joints`` at ``frames`` in the task's scene: poses coloured by time, red where
    ``excess`` > 0, the constrained joint dotted, the time (and key frame) under each pose."""
    from matplotlib.collections import LineCollection

    U, Y = geom.u(joints), joints[..., 1]
    strip = strip_layout(U, frames)
    top = max(2.0, float(Y[frames].max()) + 0.15)
    ax.axhline(0.0, color="0.3", lw=1.0, zorder=1)
    draw_side_scene(ax, geom, joints, strip, top)
    colors = _pose_colors(len(frames), excess[frames] > 0)
    for k, t in enumerate(frames):
        bad = excess[t] > 0
        c = colors[k]
        x = U[t] + strip.shifts[k]
        a, b = BONES[:, 0], BONES[:, 1]
        seg = np.stack([np.c_[x[a], Y[t, a]], np.c_[x[b], Y[t, b]]], 1)
        ax.add_collection(LineCollection(seg, colors=[c], linewidths=2.4 if bad else 1.8, zorder=5,
                                         capstyle="round"))
        ax.plot([x[HEAD]], [Y[t, HEAD]], "o", ms=7, color=c, zorder=5)
        if geom.joint is not None and geom.joint != HEAD:
            ax.plot([x[geom.joint]], [Y[t, geom.joint]], "o", ms=4.5, color="white", mec="black", mew=1.0,
                    zorder=6)
        label = f"{t / fps:.1f} s"
        if t in geom.key_frames:
            label += f"\n{geom.key_frames[t]}"
        ax.text(U[t, PELVIS] + strip.shifts[k], -0.08, label, fontsize=7, ha="center", va="top",
                color=VIOLATION if bad else "0.15")
    ax.set_ylim(-0.42, top + 0.05)
    ax.set_yticks(np.arange(0.0, top + 0.01, 0.5))
    ax.set_xticks([])
    ax.grid(axis="y", alpha=0.25)
    ax.set_ylabel("height (m)", fontsize=8)
    ax.tick_params(labelsize=7)
    for side in ("top", "right"):
        ax.spines[side].set_visible(False)
    return strip


def draw_top_view(ax, geom: TaskGeometry, joints: np.ndarray, frames: list[int], excess: np.ndarray,
                  scene_plot: ScenePlot | None = None, info: dict | None = None) -> None:
    """The path from above (x, z): the pelvis path, red where a frame violates, the drawn frames as
    dots, the constrained joint's path thin, the scene, and an arrow for the side view's direction."""
    from matplotlib.collections import LineCollection

    from .tasks import BAR_LENGTH

    pel = joints[:, PELVIS][:, [0, 2]]
    pts = [pel]
    seg = np.stack([pel[:-1], pel[1:]], 1)
    bad = (excess[:-1] > 0) | (excess[1:] > 0)
    ax.add_collection(LineCollection(seg, colors=np.where(bad[:, None], [[0.84, 0.15, 0.16, 1]],
                                                          [[0.45, 0.45, 0.45, 1]]), linewidths=1.6, zorder=3))
    if geom.joint is not None and geom.joint != HEAD:
        jp = joints[:, geom.joint][:, [0, 2]]
        ax.plot(jp[:, 0], jp[:, 1], color="0.2", lw=0.7, ls="-", alpha=0.6, zorder=2)
        pts.append(jp)
    colors = _pose_colors(len(frames), excess[frames] > 0)
    for k, t in enumerate(frames):
        ax.plot(*pel[t], "o", ms=5, color=colors[k], mec="k", mew=0.4, zorder=4)
    if geom.bar is not None:
        x, z, yaw = geom.bar
        d = np.array([np.cos(yaw), np.sin(yaw)]) * BAR_LENGTH / 2
        ax.plot([x - d[0], x + d[0]], [z - d[1], z + d[1]], color=SCENE_BAR, lw=2.5, zorder=2)
        pts.append(np.array([[x, z]]))
    if geom.area is not None:
        cx, cz, hx, hz = geom.area
        ax.add_patch(plt.Rectangle((cx - hx, cz - hz), 2 * hx, 2 * hz, fc=SCENE_AREA, alpha=0.15,
                                   ec=SCENE_AREA, lw=1.4, ls="--", zorder=1))
        pts.append(np.array([[cx - hx, cz - hz], [cx + hx, cz + hz]]))
    for label, _f, pos in geom.points:
        ax.plot(pos[0], pos[2], "s" if label == "p0" else "*", ms=8 if label == "p0" else 11, color="gold",
                mec="k", mew=0.6, zorder=5)
        ax.annotate(label, (pos[0], pos[2]), textcoords="offset points", xytext=(5, 4), fontsize=7)
        pts.append(pos[[0, 2]][None])
    allp = np.concatenate(pts)
    lo, hi = allp.min(0), allp.max(0)
    c, r = (lo + hi) / 2, max(float((hi - lo).max()) / 2 + 0.35, 0.8)
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    if geom.wall is not None:
        # the plane's line and the solid surface behind it, across the view
        normal = geom.wall[2]
        tangent = np.array([-normal[1], normal[0]])
        for u, style in ((geom.wall[0], dict(color=SCENE_WALL, ls="--", lw=1.4)),
                         (geom.wall[1], dict(color=SCENE_SOLID, ls="-", lw=1.0))):
            p = geom.origin + normal * u
            ends = np.array([p - tangent * 4 * r, p + tangent * 4 * r])
            ax.plot(ends[:, 0], ends[:, 1], zorder=1, **style)
        solid = np.array([ends[0], ends[1], ends[1] + normal * 4 * r, ends[0] + normal * 4 * r])
        ax.add_patch(plt.Polygon(solid, fc=SCENE_SOLID, alpha=0.25, hatch="//", lw=0, zorder=0))
    start = pel[0]
    ax.annotate("", xy=start + geom.axis * 0.6 * r, xytext=start,
                arrowprops=dict(arrowstyle="->", color="0.35", lw=1.0), zorder=6)
    if scene_plot is not None:
        scene_plot(ax, geom.task, info or {})
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)", fontsize=7, labelpad=1)
    ax.set_ylabel("z (m)", fontsize=7, labelpad=1)
    ax.tick_params(labelsize=6)
    ax.set_title("top view", fontsize=7, pad=2)


def _row_info(row) -> dict:
    return {str(k)[5:]: v for k, v in row.items() if str(k).startswith("info_")}


def load_motions(task: str, methods: list[str], rows: pd.DataFrame, store: ResultStore,
                 n_samples: int) -> list[tuple[int, dict]]:
    """``[(sample, {method: (joints (L, 22, 3), cell row)})]``: the first ``n_samples`` samples every
    method has a finished cell with stored joints for."""
    sel = rows[(rows["task"] == task) & rows["method"].isin(methods) & (rows["status"] == "ok")]
    by_method = {m: sel[sel["method"] == m].set_index("sample") for m in methods}
    common = sorted(set.intersection(*(set(g.index) for g in by_method.values()))) if by_method else []
    out = []
    for s in common:
        got = {}
        for m in methods:
            row = by_method[m].loc[s]
            if isinstance(row, pd.DataFrame):  # several configs of one cell: the first
                row = row.iloc[0]
            arr = store.load_arrays(row["key"]).get("joints")
            if arr is None or arr.ndim != 3 or arr.shape[1:] != (22, 3) or not np.isfinite(arr).all():
                break
            length = _row_info(row).get("length")
            if length is not None and not (isinstance(length, float) and math.isnan(length)):
                arr = arr[: int(length)]
            got[m] = (np.asarray(arr, dtype=np.float64), row)
        if len(got) == len(methods):
            out.append((int(s), got))
        if len(out) >= n_samples:
            break
    return out


def _flag(v) -> bool | None:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return None
    return bool(v)


def _verdict(row) -> str:
    """C.Err, task, simulation check and Pass of one cell, in words."""
    parts = []
    c = row.get("c_err")
    if c is not None and not (isinstance(c, float) and math.isnan(c)):
        parts.append(f"C.Err {float(c):.3f} m")
    success, sim = _flag(row.get("success")), _flag(row.get("sim_passed"))
    if success is not None:
        parts.append("task met" if success else "task missed")
    reason = _row_info(row).get("sim_reason") or row.get("pass_reason")
    if sim is not None:
        parts.append("check passed" if sim else f"check failed ({reason})")
    if success is not None and sim is not None:
        parts.append("Pass: yes" if success and sim else "Pass: no")
    return " · ".join(parts)


def _label_of(m: str) -> str:
    return METHOD_LABELS.get(m, m)


def plot_motions(
    task: str,
    methods: list[str],
    rows: pd.DataFrame,
    store: ResultStore,
    path: Path,
    n_samples: int = 2,
    scene_plot: ScenePlot | None = None,
    n_frames: int = 8,
    note: str = "",
) -> Path | None:
    """Side-view filmstrips in the style of the paper's Figure 3: one row per (sample, method), the
    same samples for every method, each row the motion's poses spread along its path in the task's
    scene (red: the frames that violate a constraint) beside its path seen from above."""
    motions = load_motions(task, methods, rows, store, n_samples)
    if not motions:
        return None
    panels = []
    for s, got in motions:
        for m in methods:
            joints, row = got[m]
            info = _row_info(row)
            geom = task_geometry(task, joints, info)
            excess = geom.excess(joints)
            frames = pick_frames(len(joints), n_frames, geom.key_frames, excess)
            strip = strip_layout(geom.u(joints), frames)
            panels.append((s, m, joints, row, info, geom, excess, frames, strip))
    span = max(p[8].extent[1] - p[8].extent[0] for p in panels) + 0.3
    height = max(2.2, max(float(p[2][..., 1][p[7]].max()) + 0.2 for p in panels)) + 0.47
    # inches: every row has the same scale (metres per inch), so rows compare at a glance
    W, left, side_w, gap, top_w = 15.0, 0.55, 11.3, 0.45, 2.45
    ax_h = float(np.clip(side_w * height / span, 1.5, 3.2))
    span = max(span, side_w * height / ax_h)  # a short strip: the same scale cap, the rest left empty
    text = (f"Red: {panels[0][5].rule}. Frames are spread along the motion and keep their true place along "
            "the view unless they would overlap the frame before; then they are pushed right (dotted line), "
            f"and the scene is drawn where it is relative to each frame. {note}").strip()
    lines = textwrap.wrap(text, 205)
    head_h, legend_h = 0.6 + 0.14 * len(lines), 0.75
    # a row's title: two lines where a sample starts (its prompt), one otherwise
    row_hs = [ax_h + (0.62 if k == 0 or panels[k][0] != panels[k - 1][0] else 0.36)
              for k in range(len(panels))]
    H = head_h + sum(row_hs) + legend_h
    fig = plt.figure(figsize=(W, H))
    y = H - head_h
    for i, (s, m, joints, row, info, geom, excess, frames, _strip) in enumerate(panels):
        y -= row_hs[i]
        ax = fig.add_axes((left / W, y / H, side_w / W, ax_h / H))
        strip = draw_filmstrip(ax, geom, joints, frames, excess)
        lo = strip.extent[0] - 0.15
        ax.set_xlim(lo, lo + span)
        ax.set_aspect("equal")
        ax.set_anchor("W")
        ax.plot([lo + span - 1.1, lo + span - 0.1], [-0.33, -0.33], color="k", lw=1.5)  # scale bar
        ax.text(lo + span - 0.6, -0.36, "1 m", fontsize=6.5, ha="center", va="top")
        nbad = int((excess > 0).sum())
        title = f"{_label_of(m)}:  {_verdict(row)}  ({nbad} of {len(joints)} frames violate)"
        if i == 0 or panels[i - 1][0] != s:
            prompt = str(info.get("prompt", ""))
            title = f"sample {s}, prompt \u201c{prompt[:120]}\u201d\n" + title
        ax.set_title(title, fontsize=9, loc="left", pad=3)
        t_side = min(ax_h, top_w)
        top = fig.add_axes(((left + side_w + gap) / W, (y + (ax_h - t_side) / 2) / H, top_w / W, t_side / H))
        draw_top_view(top, geom, joints, frames, excess, scene_plot, info)
    geom0 = panels[0][5]
    fig.text(left / W, 1 - 0.5 / H, "\n".join(lines), fontsize=8, va="top")
    best = [m for m in methods[1:] if m not in UNCONSTRAINED]
    vs = f" vs the best baseline ({_label_of(best[0])})" if best else ""
    ref = " and unconstrained MDM" if any(m in UNCONSTRAINED for m in methods[1:]) else ""
    fig.text(0.5, 1 - 0.12 / H, f"{task}: MIC{vs}{ref} \u2014 {geom0.view}", fontsize=13, ha="center",
             va="top")
    fig.legend(handles=_legend_handles(geom0), loc="lower center", ncol=5, fontsize=8, frameon=False,
               bbox_to_anchor=(0.5, 0.08 / H))
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _legend_handles(geom: TaskGeometry) -> list:
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    from .tasks import BAR_HEIGHT, WALL_OFFSET

    c = _pose_colors(3)
    h = [Line2D([], [], color=c[0], lw=2, label="pose, early"),
         Line2D([], [], color=c[2], lw=2, label="pose, late"),
         Line2D([], [], color=VIOLATION, lw=2.4, label="constraint violated at this frame"),
         Line2D([], [], color="0.45", lw=1.6, label="pelvis path (top view)")]
    if geom.bar is not None:
        h.append(Line2D([], [], color=SCENE_BAR, marker="o", ls="-", lw=2.5,
                        label=f"bar, {BAR_HEIGHT:.1f} m high (end-on in the side view)"))
    if geom.area is not None:
        h.append(Patch(fc=SCENE_AREA, alpha=0.35, ec=SCENE_AREA, ls="--", label="allowed area and its edges"))
    if geom.wall is not None:
        h.append(Line2D([], [], color=SCENE_WALL, ls="--", lw=1.4,
                        label="wall's target plane (left wrist on it)"))
        h.append(Patch(fc=SCENE_SOLID, alpha=0.3, hatch="//",
                       label=f"solid wall ({WALL_OFFSET * 100:.0f} cm behind)"))
    if geom.points:
        h.append(Line2D([], [], color="gold", marker="s", mec="k", ls="", label="object at p0 (first frame)"))
        h.append(Line2D([], [], color="gold", marker="*", ms=10, mec="k", ls="",
                        label="target p1 (last frame)"))
    if any(j == HEAD for _f, j, _v, _o in geom.bounds):
        h.append(Line2D([], [], color="black", lw=1.2, label="head target / bound at a key frame"))
    if geom.joint is not None and geom.joint != HEAD:
        h.append(Line2D([], [], color="white", marker="o", mec="black", ls="",
                        label="left wrist (constrained)"))
    h.append(Line2D([], [], color="0.6", ls=":", label="frames pushed apart here"))
    return h


# --------------------------------------------------------------------------------------------------
# The simulated humanoid in the task's scene (the paper's Figure 4)
# --------------------------------------------------------------------------------------------------


def _sim_scene(task: str, joints: np.ndarray, info: dict):
    """The simulation scene the cell's check ran in (the task's scene policy for these joints and
    targets), or None (floor only) where the targets are missing."""
    from .tasks import get_task

    tg = {k: np.asarray(v, dtype=np.float64) if isinstance(v, list) else v
          for k, v in _targets(info).items()}
    try:
        spec = get_task(task).scene_spec(tg, {"length": len(joints)})
    except (KeyError, TypeError, ValueError):
        return None
    return spec.build(joints)


def simulate_motion(task: str, joints: np.ndarray, info: dict):
    """(scene, result): the cell's simulation check again, with the simulated qpos kept."""
    from ..sim import SimulationCheck

    scene = _sim_scene(task, joints, info)
    check = SimulationCheck(scene=scene, record_qpos=True)
    return scene, check.calibration, check(np.asarray(joints, dtype=np.float32)[None])[0]


def plot_simulation(
    task: str,
    methods: list[str],
    rows: pd.DataFrame,
    store: ResultStore,
    path: Path,
    n_frames: int = 6,
    size: tuple[int, int] = (256, 320),
) -> Path | None:
    """The paper's Figure 4 for one task: the MuJoCo humanoid tracking each row's motion of the first
    shared sample in the task's scene (re-simulated from the stored joints, rendered offscreen), a few
    frames per row; the first frame at which the check fails is framed in red (thick), frames at which
    the tracked body violates the task in red (thin). Raises ``mic_sim.sim.render.NoGL`` without GL."""
    from ..sim import render as R

    motions = load_motions(task, methods, rows, store, 1)
    if not motions:
        return None
    s, got = motions[0]
    strips = []
    for m in methods:
        joints, row = got[m]
        info = _row_info(row)
        scene, cal, res = simulate_motion(task, joints, info)
        if "qpos" not in res.diagnostics:  # not simulated (invalid input): nothing to draw
            continue
        fail = R.first_failing_frame(res, cal, scene)
        geom = task_geometry(task, joints, info)
        tracked = res.tracked_joints
        if tracked is not None and len(tracked) and np.isfinite(tracked).all():
            excess = geom.excess(np.asarray(tracked, dtype=np.float64))
        else:
            excess = np.zeros(len(joints))
        excess = np.r_[excess, np.zeros(max(0, len(joints) - len(excess)))]
        frames = pick_frames(len(joints), n_frames, [fail] if fail is not None else [], excess)
        while len(frames) > n_frames + 1:  # the failing frame and one violating frame at most on top
            frames.pop(len(frames) // 2 if frames[len(frames) // 2] != fail else len(frames) // 2 + 1)
        images = R.render_frames(joints, res, frames, scene=scene, size=size, reference=False)
        strips.append((m, row, res, fail, excess, frames, [sim for _ref, sim in images]))
    if not strips:
        return None
    k = max(len(st[5]) for st in strips)
    h, w = strips[0][6][0].shape[:2]
    W = max(k * w / 100 + 0.5, 10.0)
    row_h = h / 100 + 0.72  # the row's title, the frames' titles, the pictures, a gap
    H = row_h * len(strips) + 0.95
    fig = plt.figure(figsize=(W, H))
    for i, (m, row, res, fail, excess, frames, imgs) in enumerate(strips):
        y0 = H - 0.95 - row_h * (i + 1) + 0.1  # the pictures' lower edge
        stored = _row_info(row).get("sim_reason")
        again = "" if stored in (None, res.reason) else f" (stored cell: {stored})"
        tracked = _flag(row.get("passed"))
        verdict = R.verdict_text(res) + again
        if tracked is not None:
            verdict += " \u00b7 Pass (tracked): " + ("yes" if tracked else "no")
        fig.text(0.25 / W, (y0 + h / 100 + 0.3) / H, f"{_label_of(m)}: {verdict}", fontsize=10.5,
                 va="bottom", color="black" if res.passed else "#b01010")
        for c, (t, img) in enumerate(zip(frames, imgs)):
            ax = fig.add_axes(((0.25 + c * w / 100) / W, y0 / H, (w / 100 - 0.04) / W, (h / 100) / H))
            ax.imshow(img)
            ax.set_xticks([])
            ax.set_yticks([])
            first, bad = t == fail, excess[t] > 0
            for spine in ax.spines.values():
                spine.set_color(VIOLATION if first or bad else "0.6")
                spine.set_linewidth(4.5 if first else 2.0 if bad else 0.8)
            label = f"{t / FPS:.1f} s"
            if first:
                label += f" \u00b7 first failure ({res.reason})"
            elif bad:
                label += " \u00b7 task violated"
            ax.set_title(label, fontsize=8, pad=4, color=VIOLATION if first or bad else "black")
    prompt = str(_row_info(strips[0][1]).get("prompt", ""))
    fig.text(0.5, 1 - 0.1 / H, f"{task} in physical simulation, sample {s}: \u201c{prompt[:100]}\u201d",
             fontsize=12, ha="center", va="top")
    fig.text(0.5, 1 - 0.45 / H,
             "\n".join(textwrap.wrap(
                 "The MuJoCo humanoid (orange) tracking each row's motion in the task's scene, its reference "
                 "as a green ghost; re-simulated from the stored joints at report time. Thick red frame: the "
                 "first frame at which the simulation check fails; thin red: the tracked body violates the "
                 "task there.",
                 int(W * 14))), fontsize=8, ha="center", va="top")
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def write_plots(
    tables: dict,
    rows: pd.DataFrame,
    store: ResultStore,
    out_dir: Path,
    scene_plot: ScenePlot | None = None,
    n_samples: int = 2,
    render: bool = True,
    log: Callable[[str], None] | None = None,
) -> dict[str, Path]:
    """Every figure into ``out_dir/figures``: per task the metric bars, the motions' filmstrips
    (``motions_<task>.png``) and, with ``render``, the simulated humanoid (``simulation_<task>.png``;
    skipped with one line to ``log``, default stderr, where no OpenGL context can be had), and the
    pass / failure reasons over every task."""
    log = log or (lambda msg: print(msg, file=sys.stderr))
    out_dir = Path(out_dir)
    fig_dir = out_dir / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    written = {}
    for task, data in _task_rows(tables).items():
        written[f"bars_{task}"] = plot_metric_bars(task, data, fig_dir / f"metrics_{task}.png")
        if "mic" not in set(data["method"]):
            continue
        best = best_baseline(data)  # None when the tables hold no baseline for this task
        methods = ["mic"] + ([best] if best else [])
        shown = methods + [m for m in UNCONSTRAINED if m in set(data["method"])]
        note = ("Best baseline: the constrained comparison row with the highest Pass, then the lowest "
                "Unsucc., then the lowest C.Err. on this task. Samples: the first the rows share.")
        p = plot_motions(task, shown, rows, store, fig_dir / f"motions_{task}.png", n_samples, scene_plot,
                         note=note)
        if p is not None:
            written[f"motions_{task}"] = p
        if render:
            try:
                from ..sim.render import NoGL  # sets MUJOCO_GL=egl where the user chose no backend
            except ImportError as err:  # mujoco's GL bindings could not load
                log(f"reports: simulation figures skipped: no OpenGL ({err}); --no-render skips them quietly")
                render = False
                continue
            try:
                p = plot_simulation(task, methods, rows, store, fig_dir / f"simulation_{task}.png")
            except NoGL as err:
                log(f"reports: simulation figures skipped: {err}; --no-render skips them quietly")
                render = False
                continue
            if p is not None:
                written[f"simulation_{task}"] = p
    written["pass_reasons"] = plot_pass_reasons(rows, fig_dir / "pass_reasons.png")
    return written
