"""Figures for reports/: per-task metric bars, pass-failure reasons, motions drawn with the scene.

The scene is drawn by an injected callable ``scene_plot(ax, task, info)`` on a 3-D axes whose
coordinates are the world's (x, z, y) (plot z is up), so this module needs no sim code. Motions come
from the cells' stored ``joints`` arrays ``(T, 22, 3)``; ``info["length"]`` truncates them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; never needs a display
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from ..motion.skeleton import KINEMATIC_CHAIN  # noqa: E402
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


def best_baseline(data: pd.DataFrame) -> str | None:
    """The strongest comparison baseline (not one of our rows): highest Pass, then lowest Unsucc., then
    lowest C.Err."""
    cand = data[~data["method"].isin(MIC_VARIANTS) & data["n"].gt(0)]
    if not len(cand):
        return None
    order = cand.assign(
        _p=-cand["pass"].fillna(-1), _u=cand["unsucc"].fillna(2), _c=cand["c_err"].fillna(np.inf)
    )
    return str(order.sort_values(["_p", "_u", "_c", "method"], kind="stable").iloc[0]["method"])


def draw_stick_figure(ax, joints: np.ndarray, n_poses: int = 8, cmap: str = "viridis") -> None:
    """Poses at ``n_poses`` evenly spaced frames, coloured by time, plus the root path (Fig. 3 style)."""
    T = joints.shape[0]
    frames = np.unique(np.linspace(0, T - 1, num=min(n_poses, T)).round().astype(int))
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    colors = plt.get_cmap(cmap)(np.linspace(0.1, 0.9, len(frames)))
    bones = np.array([(a, b) for chain in KINEMATIC_CHAIN for a, b in zip(chain[:-1], chain[1:])])
    # one collection per axes: (poses x bones) segments in plot coordinates (x, z, y)
    seg = joints[frames][:, bones][..., [0, 2, 1]].reshape(-1, 2, 3)
    ax.add_collection3d(Line3DCollection(seg, colors=np.repeat(colors, len(bones), axis=0), linewidths=1.2))
    root = joints[:, 0]
    ax.plot(root[:, 0], root[:, 2], np.zeros(T), color="gray", lw=0.8, ls="--")


def _set_equal_3d(ax, pts: np.ndarray) -> None:
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    c, r = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 0.5)
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[2] - r, c[2] + r)
    ax.set_zlim(0, max(2 * r, float(hi[1]) + 0.1))


def plot_motions(
    task: str,
    methods: list[str],
    rows: pd.DataFrame,
    store: ResultStore,
    path: Path,
    n_samples: int = 3,
    scene_plot: ScenePlot | None = None,
) -> Path | None:
    """A grid: one row per method, one column per sample (the same samples for every method)."""
    sel = rows[(rows["task"] == task) & rows["method"].isin(methods) & (rows["status"] == "ok")]
    by_method = {m: sel[sel["method"] == m].set_index("sample") for m in methods}
    common = sorted(set.intersection(*(set(g.index) for g in by_method.values()))) if by_method else []
    motions: dict[tuple[str, int], tuple[np.ndarray, dict]] = {}
    for s in common:
        got = {}
        for m in methods:
            key = by_method[m].loc[s, "key"]
            arr = store.load_arrays(key).get("joints")
            if arr is None or arr.ndim != 3 or arr.shape[1:] != (22, 3):
                break
            info = {k[5:]: v for k, v in by_method[m].loc[s].items() if str(k).startswith("info_")}
            length = info.get("length")
            if length is not None and not (isinstance(length, float) and math.isnan(length)):
                arr = arr[: int(length)]
            got[m] = (arr, info)
        if len(got) == len(methods):
            motions.update({(m, s): v for m, v in got.items()})
        if len({s for _, s in motions}) >= n_samples:
            break
    samples = sorted({s for _, s in motions})
    if not samples:
        return None
    fig = plt.figure(figsize=(3.6 * len(samples), 3.4 * len(methods)))
    for i, m in enumerate(methods):
        for j, s in enumerate(samples):
            ax = fig.add_subplot(len(methods), len(samples), i * len(samples) + j + 1, projection="3d")
            joints, info = motions[(m, s)]
            if scene_plot is not None:
                scene_plot(ax, task, info)
            draw_stick_figure(ax, joints)
            _set_equal_3d(ax, joints.reshape(-1, 3))
            passed = by_method[m].loc[s, "passed"] if "passed" in by_method[m] else None
            reason = by_method[m].loc[s, "pass_reason"]
            ax.set_title(f"{METHOD_LABELS.get(m, m)} · sample {s}\npass={passed} ({reason})", fontsize=8)
            ax.set_xlabel("x")
            ax.set_ylabel("z")
            ax.set_zlabel("y")
            ax.view_init(elev=15, azim=-60)
            ax.tick_params(labelsize=6)
    vs = f" vs best baseline ({METHOD_LABELS.get(methods[-1], methods[-1])})" if len(methods) > 1 else ""
    fig.suptitle(f"{task}: MIC{vs}")
    fig.subplots_adjust(left=0.02, right=0.98, bottom=0.03, top=0.9, wspace=0.05, hspace=0.15)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_plots(
    tables: dict,
    rows: pd.DataFrame,
    store: ResultStore,
    out_dir: Path,
    scene_plot: ScenePlot | None = None,
    n_samples: int = 3,
) -> dict[str, Path]:
    out_dir = Path(out_dir)
    fig_dir = out_dir / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    written = {}
    for task, data in _task_rows(tables).items():
        written[f"bars_{task}"] = plot_metric_bars(task, data, fig_dir / f"metrics_{task}.png")
        if "mic" in set(data["method"]):
            best = best_baseline(data)  # None when the tables hold no baseline for this task
            methods = ["mic"] + ([best] if best else [])
            p = plot_motions(
                task, methods, rows, store, fig_dir / f"motions_{task}.png", n_samples, scene_plot
            )
            if p is not None:
                written[f"motions_{task}"] = p
    written["pass_reasons"] = plot_pass_reasons(rows, fig_dir / "pass_reasons.png")
    return written
