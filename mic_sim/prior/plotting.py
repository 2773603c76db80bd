"""Stick-figure plots of generated motions (matplotlib, Agg backend)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from mic_sim.motion.skeleton import KINEMATIC_CHAIN

__all__ = ["plot_motion"]

_CHAIN_COLOURS = ["tab:red", "tab:blue", "black", "tab:orange", "tab:green"]


def plot_motion(
    joints: np.ndarray, path: str | os.PathLike, title: str = "", num_frames: int = 8, fps: float = 20.0
) -> Path:
    """Write a PNG: ``num_frames`` front-view stick figures over time (x horizontal, y up, each centred
    on its root) above a top view of the root and feet trajectories. joints (T, 22, 3)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    j = np.asarray(joints, dtype=np.float64)
    if j.ndim != 3 or j.shape[1:] != (22, 3):
        raise ValueError(f"plot_motion: joints must be (T, 22, 3), got {j.shape}")
    if not np.isfinite(j).all():
        raise ValueError("plot_motion: joints contain NaN/inf")
    t = j.shape[0]
    frames = np.unique(np.linspace(0, t - 1, min(num_frames, t)).round().astype(int))
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(12, 6.5), gridspec_kw={"height_ratios": [1.3, 1]})
    # front view (seen from +z, the frame-0 facing), each figure centred on its root in its own slot
    span = 1.2
    for k, f in enumerate(frames):
        p = j[f] - np.array([j[f, 0, 0], 0.0, j[f, 0, 2]])
        for c, chain in enumerate(KINEMATIC_CHAIN):
            ax1.plot(p[chain, 0] + k * span, p[chain, 1], color=_CHAIN_COLOURS[c % 5], lw=2)
        ax1.text(k * span, -0.12, f"{f / fps:.1f}s", ha="center", fontsize=8)
    ax1.axhline(0, color="grey", lw=0.5)
    ax1.set_aspect("equal")
    ax1.set_xticks([])
    ax1.set_ylabel("height y (m)")
    ax1.set_title(title or "generated motion", fontsize=10)
    ax1.set_ylim(-0.2, max(2.0, j[..., 1].max() + 0.1))
    ax2.plot(j[:, 0, 0], j[:, 0, 2], "k-", label="root")
    ax2.plot(j[:, 10, 0], j[:, 10, 2], color="tab:blue", lw=0.8, label="left foot")
    ax2.plot(j[:, 11, 0], j[:, 11, 2], color="tab:red", lw=0.8, label="right foot")
    ax2.plot(j[0, 0, 0], j[0, 0, 2], "go", label="start")
    ax2.set_aspect("equal", adjustable="datalim")
    ax2.set_xlabel("x (m, left +)")
    ax2.set_ylabel("z (m, forward +)")
    ax2.legend(fontsize=7, loc="best")
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


# (measure, label, the real-walking reference and the bar, drawn as lines)
_GAIT_PANELS = (
    ("planted_share", "planted share ↑", 0.6),
    ("stance_slide", "stance slide ↓", 0.12),
    ("skating_ratio", "skating ratio ↓", 0.30),
    ("bone_dev_p95", "bone deviation p95 ↓", 0.10),
)


def plot_gait_curve(curve: list[dict], path: str | os.PathLike, marks: dict | None = None) -> Path:
    """Gait measures of the EMA prior against training steps, one panel per measure, one line per
    (DDIM steps, prompt group); the dashed line is the target (issue #17's bar). ``marks``
    ``{step: label}`` draws a vertical line at each step (e.g. where a run continues with another recipe)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [c["step"] for c in curve]
    fig, axes = plt.subplots(1, len(_GAIT_PANELS), figsize=(4 * len(_GAIT_PANELS), 3.4))
    # the union of the entries' samplers (a run resumed with --eval-every changed may add one later)
    first = max((c["result"] for c in curve), key=len)
    styles = {}
    for i, sk in enumerate(first):
        for j, group in enumerate(g for g in first[sk] if isinstance(first[sk][g], dict)):
            if group.startswith("walk") or group == "run":
                styles[(sk, group)] = dict(color=f"C{j}", ls="-" if i == len(first) - 1 else ":")
    for ax, (key, label, bar) in zip(axes, _GAIT_PANELS):
        for (sk, group), st in styles.items():
            ys = [c["result"].get(sk, {}).get(group, {}).get(key, np.nan) for c in curve]
            ax.plot(steps, ys, marker="o", ms=3, label=f"{group} {sk}", **st)
        ax.axhline(bar, color="k", ls="--", lw=0.8)
        for step, text in (marks or {}).items():
            ax.axvline(step, color="0.4", lw=0.8)
            ax.annotate(text, (step, 1.0), xycoords=("data", "axes fraction"), fontsize=7, color="0.3",
                        ha="left", va="top", xytext=(3, -3), textcoords="offset points")
        ax.set_title(label, fontsize=10)
        ax.set_xlabel("training step")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    path = Path(path)
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    os.replace(tmp, path)
    return path
