"""The U-Net's (B, T, C) channels-last forward against the plain (B, C, T) Conv1d forward it replaced.

Both compute the same function (``test_fast_layout_computes_the_reference_function`` in
``tests/test_prior_unet.py``, whose ``_reference_forward`` is the baseline here). Times one denoiser
call at the sampler's shape (a CFG batch of 2 x 16 motions x 196 frames), the two alternating, and
prints the paired ratio baseline / ours.

    python benchmarks/bench_unet_layout.py [--prior PATH] [--threads 1] [--repeats 12]
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]


def _reference():
    spec = importlib.util.spec_from_file_location("test_prior_unet", ROOT / "tests" / "test_prior_unet.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod._reference_forward


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--prior", default=str(ROOT / "mic_sim/prior/checkpoints/default.pt"))
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=12)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--frames", type=int, default=196)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    from mic_sim.prior.model import MotionPrior

    net = MotionPrior.load(args.prior).denoiser.eval()
    if net.config.arch != "unet":
        raise SystemExit(f"{args.prior} is not a U-Net prior")
    ref = _reference()
    g = torch.Generator().manual_seed(0)
    b, f = args.batch, args.frames
    x = torch.randn(b, f, net.config.nfeats, generator=g)
    t = torch.randint(0, 1000, (b,), generator=g)
    emb = torch.randn(b, net.config.text_dim, generator=g)
    keep = torch.ones(b, dtype=torch.bool)
    lengths = torch.full((b,), f)
    ours, base = [], []
    with torch.inference_mode():
        err = (net(x, t, emb, keep, lengths) - ref(net, x, t, emb, lengths)).abs().max().item()
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            ref(net, x, t, emb, lengths)
            base.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            net(x, t, emb, keep, lengths)
            ours.append(time.perf_counter() - t0)
    ratios = sorted(a / o for a, o in zip(base, ours))
    q = lambda p: ratios[min(len(ratios) - 1, int(p * len(ratios)))]  # noqa: E731
    print(f"batch {b} x {f} frames, {args.threads} thread(s), {args.repeats} paired repeats, "
          f"max |difference| {err:.1e}")
    print(f"(B, C, T) baseline: median {statistics.median(base):.3f} s; ours (B, T, C): "
          f"median {statistics.median(ours):.3f} s")
    print(f"baseline / ours, paired: median {statistics.median(ratios):.2f}x "
          f"[p10 {q(0.1):.2f}, p90 {q(0.9):.2f}]")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
