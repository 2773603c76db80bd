"""What one denoiser call costs with the official MDM's network against the shipped prior's, on this machine.

The official network (``OFFICIAL_MDM_CONFIG``: 512-d, 8 layers, 4 heads, 17.9 M parameters, no frame
mask) is built with random weights: the cost does not depend on the values. Each call is one
classifier-free-guided x0 prediction (``cfg_x0``: conditional and unconditional in one batch), as
every DDIM step of every row makes, at ``--frames`` rows for batches of ``--batch`` motions (1: one
motion per cell; 16: MIC's M = 16 candidates). Calls are interleaved, repeat by repeat, and the
ratio of each repeat's pair is reported (median and range), since this machine's speed drifts.

    python benchmarks/official_mdm_speed.py [--threads 1] [--frames 120 196] [--batch 1 16] [--json OUT]

The README's "Reproducing the paper" section scales the CPU protocol's measured per-motion times by
this ratio; that scaling is an extrapolation (the other parts of a cell do not change with the
network).
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np
import torch

from mic_sim.prior.denoiser import OFFICIAL_MDM_CONFIG, Denoiser, cfg_x0
from mic_sim.prior.model import load_prior


def _time_call(den, x, t, emb, lengths, backward: bool) -> float:
    x = x.clone().requires_grad_(backward)
    t0 = time.perf_counter()
    if backward:
        cfg_x0(den, x, t, emb, 2.5, lengths).square().sum().backward()
    else:
        with torch.no_grad():
            cfg_x0(den, x, t, emb, 2.5, lengths)
    return time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--frames", type=int, nargs="+", default=[120, 196])
    ap.add_argument("--batch", type=int, nargs="+", default=[1, 16])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--backward", action="store_true", help="also time forward + backward (warm start, DNO)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    ours = load_prior()
    nets = {"shipped": ours.denoiser.eval(), "official": Denoiser(OFFICIAL_MDM_CONFIG).eval()}
    params = {k: sum(p.numel() for p in n.parameters()) for k, n in nets.items()}
    rows = []
    for frames in args.frames:
        for b in args.batch:
            for backward in ([False, True] if args.backward else [False]):
                x = torch.randn(b, frames, 263)
                t = torch.full((b,), 500)
                lengths = torch.full((b,), frames)
                times = {k: [] for k in nets}
                for n in nets.values():  # warm-up
                    mask = lengths if n.config.mask_frames else None
                    _time_call(n, x, t, torch.randn(b, n.config.text_dim), mask, backward)
                for _ in range(args.repeats):
                    for k, n in nets.items():
                        emb = torch.randn(b, n.config.text_dim)
                        times[k].append(_time_call(n, x, t, emb, lengths if n.config.mask_frames else None,
                                                   backward))
                ratio = np.array(times["official"]) / np.array(times["shipped"])
                row = {"frames": frames, "batch": b, "backward": backward,
                       "shipped_s": float(np.median(times["shipped"])),
                       "official_s": float(np.median(times["official"])),
                       "ratio_median": float(np.median(ratio)),
                       "ratio_range": [float(ratio.min()), float(ratio.max())]}
                rows.append(row)
                print(f"frames {frames:3d} batch {b:2d} {'fwd+bwd' if backward else 'forward'}: shipped "
                      f"{row['shipped_s'] * 1e3:7.1f} ms, official {row['official_s'] * 1e3:7.1f} ms, ratio "
                      f"{row['ratio_median']:.1f}x [{ratio.min():.1f}, {ratio.max():.1f}]")
    out = {"threads": args.threads, "params": params, "machine": platform.processor() or platform.machine(),
           "torch": torch.__version__, "rows": rows}
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
