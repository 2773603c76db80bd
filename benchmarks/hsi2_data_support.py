"""Is HSI-2's motion in a dataset? Head heights of every clip against HSI-2's key frames.

HSI-2 asks for the head above 1.5 m at the first and last frame and below 0.5 m at the middle one
(spec BENCHMARK-REFERENCE §2.2). A prior learns such a motion only if its data has one: this script
lists, over every clip of the prepared dataset's splits (mirrored copies skipped), the clips whose head
goes lowest between two standing frames ("down and up"), and the share of frames with the head below
the key-frame height at all.

    python benchmarks/hsi2_data_support.py --data DATA_DIR [--top 10] [--low 0.5] [--high 1.5]
"""

from __future__ import annotations

import argparse
import os

import numpy as np

HEAD = 15


def down_and_up(head: np.ndarray, high: float) -> float:
    """The lowest head height between a frame above ``high`` and a later frame above ``high`` (inf if the
    clip never stands up again after going down, or never stands)."""
    above = np.flatnonzero(head > high)
    if len(above) < 2:
        return float("inf")
    first, last = above[0], above[-1]
    return float(head[first : last + 1].min()) if last > first else float("inf")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=os.environ.get("MIC_SIM_DATA"), help="prepared dataset folder")
    ap.add_argument("--splits", nargs="+", default=["train", "val", "test"])
    ap.add_argument("--top", type=int, default=10)
    ap.add_argument("--low", type=float, default=0.5, help="HSI-2's mid-frame head height (m)")
    ap.add_argument("--high", type=float, default=1.5, help="HSI-2's first / last frame head height (m)")
    args = ap.parse_args(argv)
    if not args.data:
        ap.error("--data DATA_DIR (or $MIC_SIM_DATA) is required")
    rows, frames, below, below_clips = [], 0, 0, set()
    for split in args.splits:
        path = os.path.join(args.data, f"{split}.npz")
        with np.load(path) as z:
            joints, offsets, ids = z["joints"], z["offsets"], z["ids"]
            mirrored = z["mirrored"] if "mirrored" in z else np.zeros(len(ids), bool)
        if len(offsets) != len(ids) + 1:
            raise SystemExit(f"{path}: {len(offsets)} offsets for {len(ids)} clips")
        for i, cid in enumerate(ids):
            if mirrored[i]:
                continue  # the mirror has the same heights
            head = joints[offsets[i] : offsets[i + 1], HEAD, 1]
            frames += len(head)
            n_low = int((head < args.low).sum())
            below += n_low
            if n_low:
                below_clips.add(f"{split}:{cid}")
            rows.append((down_and_up(head, args.high), split, str(cid), len(head)))
    rows.sort()
    print(f"{len(rows)} clips, {frames} frames (mirrors skipped)")
    print(f"frames with the head below {args.low} m: {below} ({100 * below / max(frames, 1):.2f} %), "
          f"in {len(below_clips)} clips")
    ok = [r for r in rows if r[0] < args.low]
    print(f"clips that go from head > {args.high} m to < {args.low} m and back up: {len(ok)}")
    print("lowest 'down and up' head heights (m):")
    for h, split, cid, n in rows[: args.top]:
        print(f"  {h:6.3f}  {split:5s}  {cid}  ({n} frames)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
