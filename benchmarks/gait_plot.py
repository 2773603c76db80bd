"""Does it walk? Toe heights, toe and pelvis speeds, and toes ahead of the pelvis over time.

    python benchmarks/gait_plot.py --out FILE.png [--data DATA_DIR] PRIOR [PRIOR ...]

One column per prior (sample 0 of "a person walks forward.", 120 rows, DDIM 50, seed 0) and, with
``--data``, a first column with a real test walk. A walking motion shows alternating toe lifts, each
toe's speed dropping to zero while it carries the body, and the toes swinging ahead of the pelvis
in turn; a gliding one does not.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch


def _columns(args):
    from mic_sim.prior.model import load_prior

    cols = []
    if args.data:
        from mic_sim.data.dataset import MotionDataset
        from mic_sim.motion.features import decode

        ds = MotionDataset(args.data, "test")
        k = next(i for i in range(len(ds))
                 if any(c.endswith(("walks forward.", "walks straight ahead.")) for c in ds.captions[i])
                 and ds.lengths[i] >= 120)
        cols.append((f"real: {ds.ids[k]}", decode(ds[k].features[:120].astype(np.float64))))
    labels = args.labels or [f"{Path(p).parent.name}/{Path(p).name}" for p in args.priors]
    if len(labels) != len(args.priors):
        raise SystemExit(f"--labels: {len(labels)} labels for {len(args.priors)} priors")
    for p, label in zip(args.priors, labels):
        prior = load_prior(p)
        with torch.no_grad():
            x = prior.sample([args.prompt], 120, args.seed, steps=50)
        joints = prior.to_joints(x).numpy()[0].astype(np.float64)
        cols.append((label, joints))
    return cols


def main(argv=None) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("priors", nargs="+")
    ap.add_argument("--out", required=True)
    ap.add_argument("--data", default=None)
    ap.add_argument("--prompt", default="a person walks forward.")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--labels", nargs="+", default=None, help="column titles, one per prior")
    args = ap.parse_args(argv)
    torch.set_num_threads(2)
    cols = _columns(args)
    fig, ax = plt.subplots(3, len(cols), figsize=(4.5 * len(cols), 7.5), sharex=True, squeeze=False)
    for c, (name, a) in enumerate(cols):
        t = np.arange(len(a)) / 20.0
        ax[0, c].plot(t, a[:, 10, 1], label="left toe")
        ax[0, c].plot(t, a[:, 11, 1], label="right toe")
        ax[0, c].axhline(0.05, color="k", lw=0.5)
        ax[0, c].set_title(name, fontsize=9)
        v = np.linalg.norm(np.diff(a[:, :, [0, 2]], axis=0), axis=-1) * 20
        ax[1, c].plot(t[1:], v[:, 10], label="left toe")
        ax[1, c].plot(t[1:], v[:, 11], label="right toe")
        ax[1, c].plot(t[1:], v[:, 0], "k", label="pelvis")
        ax[1, c].axhline(0.3, color="r", lw=0.5)
        ax[1, c].set_ylim(0, 5)
        d = a[-1, 0, [0, 2]] - a[0, 0, [0, 2]]
        d = d / max(np.linalg.norm(d), 1e-6)
        ax[2, c].plot(t, (a[:, [10, 11]][:, :, [0, 2]] - a[:, None, 0, [0, 2]]) @ d)
        ax[2, c].set_xlabel("time (s)")
    ax[0, 0].set_ylabel("toe height (m)")
    ax[1, 0].set_ylabel("ground speed (m/s)")
    ax[2, 0].set_ylabel("toe ahead of pelvis (m)")
    ax[0, 0].legend(fontsize=7)
    ax[1, 0].legend(fontsize=7)
    fig.suptitle(f'"{args.prompt}"  (red line: the 0.3 m/s of a planted toe; black: 5 cm)', fontsize=10)
    fig.tight_layout()
    fig.savefig(args.out, dpi=70)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
