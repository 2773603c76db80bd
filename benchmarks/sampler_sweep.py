"""Gait of one prior under a grid of sampler settings (CFG scale x DDIM eta x steps), same prompts and seeds.

    python benchmarks/sampler_sweep.py --prior CKPT --out DIR [--guidance 1.5 2.5 4] [--eta 0 0.5 1] \
        [--steps 10 20]
    python benchmarks/sampler_sweep.py --out DIR --table-only      # re-tabulate DIR's JSONs

Each setting writes ``DIR/sweep_g{guidance}_e{eta}.json`` (``mic_sim.prior.gait_eval``'s result; existing
files are kept, so an interrupted sweep resumes) and ``DIR/README.md`` gets one table built from them.
The gait measures depend on walking speed (a slower walk plants its feet more), so the table keeps the
root speed beside them.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

GROUPS = ("walk_seen", "walk_unseen")
COLS = ("planted_share", "stance_slide", "skating_ratio", "bone_dev_p95", "root_speed")


def table(out: Path) -> str:
    rows = []
    for f in sorted(out.glob("sweep_g*_e*.json")):
        m = re.fullmatch(r"sweep_g(.+)_e(.+)\.json", f.name)
        g, e = float(m.group(1)), float(m.group(2))
        for sk, res in json.loads(f.read_text()).items():
            rows.append((int(sk[4:]), g, e, res))
    rows.sort(key=lambda r: r[:3])
    head = ("| DDIM | CFG | eta | " + " | ".join(f"{c} (seen / unseen)" for c in COLS)
            + " | low: below 0.5 m |")
    lines = [head, "|---|---|---|" + "---|" * (len(COLS) + 1)]
    for s, g, e, res in rows:
        fmt = {c: ".3f" if c == "bone_dev_p95" else ".2f" for c in COLS}
        cells = [" / ".join(format(res[gr][c], fmt[c]) for gr in GROUPS) for c in COLS]
        low = res["low"]["head_below_0.5"]
        lines.append(f"| {s} | {g:g} | {e:g} | " + " | ".join(cells) + f" | {low:.2f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--prior", default=None, help="checkpoint (default: $MIC_SIM_PRIOR or the shipped one)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--guidance", type=float, nargs="+", default=[1.5, 2.5, 4.0])
    ap.add_argument("--eta", type=float, nargs="+", default=[0.0, 0.5, 1.0])
    ap.add_argument("--steps", type=int, nargs="+", default=[10, 20])
    ap.add_argument("--samples", type=int, default=4, help="samples per prompt")
    ap.add_argument("--length", type=int, default=120)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--table-only", action="store_true", help="only rebuild DIR/README.md from its JSONs")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if not args.table_only:
        import torch

        from mic_sim.prior.gait_eval import gait_eval
        from mic_sim.prior.model import load_prior

        torch.set_num_threads(args.threads)
        prior = load_prior(args.prior)
        for g in args.guidance:
            for e in args.eta:
                f = out / f"sweep_g{g:g}_e{e:g}.json"
                if f.exists():
                    continue
                res = gait_eval(prior, args.steps, args.samples, args.length, guidance=g, eta=e)
                f.write_text(json.dumps(res, indent=2))
                print(f"CFG {g:g}, eta {e:g}: done", flush=True)
    md = table(out)
    (out / "README.md").write_text(
        "# Gait under sampler settings\n\nWritten by `python benchmarks/sampler_sweep.py`; every number is "
        "read from the JSONs beside it (`mic_sim.prior.gait_eval`: 4 walking prompts seen in training and 4 "
        "unseen, 4 samples each, 120 rows, fixed seeds).\n\n" + md + "\n")
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
