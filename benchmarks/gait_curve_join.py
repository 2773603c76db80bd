"""Join the gait curves of chained training runs into one figure (the model card's gait_curve_run10_16).

    python benchmarks/gait_curve_join.py RUN_A/gait_curve.json RUN_B/gait_curve.json --names run10 run11 \
        --out mic_sim/prior/checkpoints/gait_curve_run10_16.png [--label r11 ...] [--offsets 0 8036 ...]

Each later run continues the previous one with ``--init-from``: its steps are shifted by the previous
run's offset plus the step its checkpoint's ``info["init_from"]["step"]`` records (or ``--offsets``, needed
when a run without a curve sits between two), and a vertical line marks where it starts. Writes the
joined JSON beside the PNG (entries keep their run's name under ``run``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from mic_sim.prior.plotting import plot_gait_curve


def join(curves: list[list[dict]], names: list[str], offsets: list[int]) -> list[dict]:
    out = []
    for curve, name, off in zip(curves, names, offsets):
        out += [dict(e, step=e["step"] + off, run=name) for e in curve]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("curves", nargs="+", help="gait_curve.json of each run, in training order")
    ap.add_argument("--names", nargs="+", required=True)
    ap.add_argument("--offsets", nargs="+", type=int, default=None,
                    help="step at which each run starts (default: 0, then each run's init_from step, "
                         "read from prior.pt beside its curve)")
    ap.add_argument("--label", nargs="*", default=None, help="text at each later run's start line")
    ap.add_argument("--out", required=True, help="the PNG; the joined JSON goes beside it")
    args = ap.parse_args(argv)
    if len(args.names) != len(args.curves):
        raise SystemExit("one --names entry per curve")
    offsets = args.offsets
    if offsets is None:
        import torch

        offsets = [0]
        for c in args.curves[1:]:  # each run starts where its parent (the previous curve) was at init_from
            ck = torch.load(Path(c).with_name("prior.pt"), map_location="cpu", weights_only=False)
            offsets.append(offsets[-1] + int(ck["info"]["init_from"]["step"]))
    curves = [json.loads(Path(c).read_text()) for c in args.curves]
    joined = join(curves, args.names, offsets)
    labels = args.label or [f"{n} starts" for n in args.names[1:]]
    marks = dict(zip(offsets[1:], labels))
    out = Path(args.out)
    out.with_suffix(".json").write_text(json.dumps(joined, indent=1))
    plot_gait_curve(joined, out, marks=marks)
    print(f"wrote {out} and {out.with_suffix('.json')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
