"""Expected hours of the paper protocol (``mic-sim bench run --protocol paper``) from per-motion times.

    python benchmarks/paper_hours.py TIMING_CSV [--workers N]     # times measured at the paper's settings
    python benchmarks/paper_hours.py reports/timing.csv --from-cpu --network-ratio 11   # extrapolated

``TIMING_CSV`` is a run's ``timing.csv`` (``mic_sim.bench.report``): per row, the mean seconds per motion
and its parts (denoiser, backward, constraints, simulation, check, other). The paper protocol's cell
counts per row come from the grid itself (``BenchConfig(protocol="paper")``: 6,976 cells, 5,440 of them
HSI-1's). Hours = sum over rows of cells x seconds per motion / workers (cells are independent).

Without ``--from-cpu`` the times are used as they are: measure them at the paper's settings on the
target machine, e.g. ``mic-sim bench run --protocol paper --samples 1 --run probe --out probe``, whose
``probe/timing.csv`` this script then multiplies out. That is the number to trust.

``--from-cpu`` instead scales a CPU-protocol run's parts to the paper's settings, an extrapolation with
these factors: the DDIM chain 10 -> 100 steps (x10 on denoiser, backward and constraint time; DNO keeps
its own 10-step chain and 100 iterations, x1); the network (x ``--network-ratio``, the official MDM's
cost per call over the shipped prior's, ``benchmarks/official_mdm_speed.py``) on denoiser and backward
time; the simulation criterion queried on every one of 100 steps instead of 2 of 10 (x50) for MIC's
rows and Baselines B-D; check and other time unchanged. Rows absent from the file are listed, not
guessed.
"""

from __future__ import annotations

import argparse
import csv
from collections import Counter

from mic_sim.bench.grid import MIC_ROWS, TABLES, BenchConfig, build_grid

SIM_ROWS = set(MIC_ROWS) | {"baseline_b", "baseline_c", "baseline_d"}


def paper_cells() -> Counter:
    return Counter(c.method for c in build_grid(BenchConfig(protocol="paper", tables=tuple(TABLES))))


def scaled(row: dict, method: str, network_ratio: float) -> float:
    part = {k: float(row.get(k) or 0.0) for k in ("denoiser_s", "backward_s", "constraints_s", "simulation_s",
                                                   "check_s", "other_s")}
    chain = 1.0 if method == "dno" else 10.0
    sim = 50.0 if method in SIM_ROWS else 1.0
    return ((part["denoiser_s"] + part["backward_s"]) * chain * network_ratio + part["constraints_s"] * chain
            + part["simulation_s"] * sim + part["check_s"] + part["other_s"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("timing_csv")
    ap.add_argument("--from-cpu", action="store_true", help="scale a CPU-protocol run (see the docstring)")
    ap.add_argument("--network-ratio", type=float, default=1.0,
                    help="with --from-cpu: official MDM / shipped prior cost per denoiser call")
    ap.add_argument("--workers", type=int, default=1, help="cells run in parallel (processes, GPUs, nodes)")
    args = ap.parse_args(argv)
    with open(args.timing_csv, newline="") as f:
        rows = {r["method"]: r for r in csv.DictReader(f) if r.get("method")}
    cells = paper_cells()
    total, missing = 0.0, []
    print("| row | paper cells | s / motion | hours |")
    print("|---|---|---|---|")
    for method, n in sorted(cells.items(), key=lambda kv: -kv[1]):
        row = rows.get(method)
        if row is None:
            missing.append(f"{method} ({n} cells)")
            continue
        s = scaled(row, method, args.network_ratio) if args.from_cpu else float(row["per_motion_mean_s"])
        hours = n * s / 3600 / args.workers
        total += hours
        print(f"| {row.get('label') or method} | {n} | {s:.1f} | {hours:.1f} |")
    print(f"\ntotal: {total:.0f} h over {sum(cells.values())} cells with {args.workers} worker(s)"
          + (" (extrapolated from the CPU protocol)" if args.from_cpu else ""))
    if missing:
        print("not in the timing file (not counted): " + ", ".join(missing))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
