"""HSI-2's Pass with and without the bar: re-check a results store's HSI-2 motions.

Our HSI-2 scene lays a 1.0 m bar across the direction of travel at each motion's mid-frame pelvis
(``mic_sim.bench.tasks``), so Pass needs the body to travel under it. ProgMoGen's evaluation has no
barrier geometry (spec BENCHMARK-REFERENCE §2.2) and the paper does not describe one; this script
reports, per row, Pass in our bar scene next to Pass with the floor only (the simulation check in the
empty scene AND task success on the tracked motion), plus the reasons and the pelvis travel between
the mid frame and each end.

    python benchmarks/hsi2_floor_only.py RESULTS_DIR/RUN [--json OUT]

Reads the run's ``run.json`` for its configuration; simulates nothing but the floor-only check.
"""

from __future__ import annotations

import argparse
import collections
import json
from pathlib import Path

import numpy as np

from mic_sim.bench.grid import BenchConfig, build_grid
from mic_sim.bench.hooks import cell_samples
from mic_sim.bench.store import ResultStore
from mic_sim.motion.skeleton import PELVIS
from mic_sim.sim import SimulationCheck


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="a results run directory (holds run.json, cells/, arrays/)")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--tables", nargs="+", default=None,
                    help="tables whose HSI-2 cells to re-check (default: the run's last invocation's)")
    args = ap.parse_args(argv)
    cfg = json.loads((args.run / "run.json").read_text())["config"]
    cfg["tables"] = tuple(args.tables or cfg["tables"])
    config = BenchConfig(**cfg)
    store = ResultStore(args.run)
    cells = {c.key: c for c in build_grid(config) if c.task == "HSI-2"}
    check = SimulationCheck(scene=None)
    rows: dict = collections.defaultdict(lambda: collections.defaultdict(list))
    for key, cell in sorted(cells.items()):
        rec = store.read(key)
        if rec is None or rec.get("status") != "ok":
            continue
        task, samples = cell_samples(cell.config)
        sample = samples[cell.sample]
        joints = store.load_arrays(key)["joints"].astype(np.float64)
        L = len(joints)
        passed, _ = task.passes(joints[None], np.array([L]), [sample],
                                make_check=lambda scene: check)  # floor only
        res = check(joints[None].astype(np.float32))[0]
        pel = joints[:, PELVIS][:, [0, 2]]
        m = L // 2
        r = rows[cell.method]
        r["bar_pass"].append(bool(rec["metrics"]["passed"]))
        r["floor_pass"].append(bool(passed[0]))
        r["success"].append(bool(rec["metrics"]["success"]))
        r["bar_reason"].append(rec.get("pass_reason"))
        r["floor_reason"].append("ok" if passed[0] else res.reason if not res.passed
                                 else "task-failed")
        r["travel"].append(float(min(np.linalg.norm(pel[m] - pel[0]),
                                     np.linalg.norm(pel[m] - pel[-1]))))
    out = {}
    print(f"{'row':<22} {'n':>3} {'success':>8} {'Pass bar':>9} {'Pass floor':>11}  "
          "travel (min of mid-start, mid-end; median m)  floor-only reasons")
    for method, r in sorted(rows.items()):
        n = len(r["bar_pass"])
        reasons = collections.Counter(r["floor_reason"])
        out[method] = {"n": n, "success": int(sum(r["success"])), "pass_bar": int(sum(r["bar_pass"])),
                       "pass_floor": int(sum(r["floor_pass"])),
                       "travel_median": float(np.median(r["travel"])), "floor_reasons": dict(reasons),
                       "bar_reasons": dict(collections.Counter(r["bar_reason"]))}
        print(f"{method:<22} {n:>3} {sum(r['success']):>8} {sum(r['bar_pass']):>9} "
              f"{sum(r['floor_pass']):>11}  {np.median(r['travel']):.2f}  {dict(reasons)}")
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
