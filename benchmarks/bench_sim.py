"""Speed benchmark of the simulation check, in one run on ``--threads`` (default 2) threads.

Reports (1) the raw batched stepping rate of our humanoid (``mujoco.batch.Batch.rollout``, servos
holding a standing pose, nothing recorded but time), (1b) the same for the check's own controls on
these motions (the physics it cannot avoid), (2) the check's effective rate on 16 motions x 196
frames (physics steps / wall time of ``SimulationCheck.__call__``, retargeting, control preparation
and evaluation included) with its split per part, and (3) the ratios, for each timestep asked for.
The three are measured interleaved, repeat by repeat; besides the best of each, the ratios of each
repeat's own measurements (taken seconds apart) are printed as median and range, since this
machine's speed drifts by 2x within minutes.

    python benchmarks/bench_sim.py [--dt 0.01 0.005] [--repeats 3] [--json OUT]

(4) the HSI-2 case of 16 motions with a differently placed bar each: one shared model against one
model per placement (the baseline), as a speed-up ratio.

Motions: the first 16 clips of ``tests/fixtures/real_clips.npz`` cut or padded to 196 frames when
that file exists, else synthetic squats. Goals: check >= 0.8 x raw, 16 x 196 frames <= 1 s.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from dataclasses import replace
from pathlib import Path

import mujoco
import mujoco.batch
import numpy as np

from mic_sim.sim import SimulationCheck
from mic_sim.sim.check import Calibration
from mic_sim.sim.humanoid import HumanoidConfig, build_humanoid
from mic_sim.sim.retarget import assemble_qpos, retarget
from mic_sim.sim.synthetic import squat

N, T = 16, 196
FIXTURE = Path(__file__).resolve().parents[1] / "tests" / "fixtures" / "real_clips.npz"


def motions() -> tuple[np.ndarray, str]:
    if FIXTURE.is_file():
        z = np.load(FIXTURE)
        keys = sorted((k for k in z.files if k.startswith("joints_")), key=lambda s: int(s.split("_")[-1]))
        clips = [z[k] for k in keys]
        out = []
        for c in (clips * N)[:N]:
            reps = int(np.ceil(T / len(c)))
            out.append(np.concatenate([c] * reps)[:T] if len(c) < T else c[:T])
        if len(out) == N:
            desc = f"{FIXTURE.name} ({len(clips)} clips cycled to {N}, each cut/tiled to {T} frames)"
            return np.stack(out).astype(np.float32), desc
    return np.stack([squat(T, phase=0.4 * i) for i in range(N)]), "synthetic squats"


def raw_rate(dt: float, threads: int, repeats: int) -> float:
    cfg = HumanoidConfig(timestep=dt)
    hm = build_humanoid(cfg)
    m = hm.model
    r = retarget(squat(2, depth=0.0), hm.joint_range)
    nstep = (T - 1) * int(round(1 / (20 * dt)))
    ctrl = np.zeros(m.nu)
    ctrl[hm.joint_ctrl.ravel()] = r.angles[0].ravel()
    control = np.concatenate([ctrl, r.root_pos[0], r.root_quat[0]])
    spec = int(mujoco.mjtState.mjSTATE_CTRL) | int(mujoco.mjtState.mjSTATE_MOCAP_POS) | int(
        mujoco.mjtState.mjSTATE_MOCAP_QUAT)
    batch = mujoco.batch.Batch(m, N, nthread=threads)
    q0 = assemble_qpos(r, hm.hinge_qpos, m.nq)[0]
    best = np.inf
    for _ in range(repeats):
        batch.reset()
        batch.bind("qpos")[:] = q0
        t0 = time.perf_counter()
        batch.rollout(nstep, np.broadcast_to(control, (N, nstep, control.size)), control_spec=spec,
                      record=(mujoco.mjtState.mjSTATE_TIME,))
        best = min(best, time.perf_counter() - t0)
    return N * nstep / best


def check_rates(x: np.ndarray, dt: float, threads: int, repeats: int) -> dict:
    """The check on ``x`` and two raw baselines, interleaved repeat by repeat (the machines are noisy,
    so each ratio compares timings taken seconds apart), best of ``repeats`` each:
    - standing: :func:`raw_rate`'s batched rollout of servos holding a standing pose;
    - same work: the check's own batch and per-step controls for these motions rolled out with
      nothing recorded but time (the physics the check cannot avoid; the rest is its overhead)."""
    cal = Calibration.load()
    chk = SimulationCheck(calibration=cal, config=replace(HumanoidConfig(), timestep=dt), nthread=threads)
    chk(x[:2])  # compile the model outside the timing
    hm = chk._model_for(None)
    members = [(i, np.asarray(m, dtype=np.float64), ()) for i, m in enumerate(x)]
    rets = chk._retarget([m for _, m, _ in members], hm.joint_range)
    nstep = (T - 1) * chk.substeps
    best = {"check": np.inf, "same_work": np.inf}
    stand = 0.0
    parts = {}
    paired = {"standing": [], "same_work": []}  # per repeat: check rate / baseline rate, seconds apart
    for _ in range(repeats):
        stand_i = raw_rate(dt, threads, 1)
        stand = max(stand, stand_i)
        batch, nstep, control, spec, _obj = chk._prepare(hm, (), members, rets)
        t0 = time.perf_counter()
        batch.rollout(nstep, control, control_spec=spec, record=(mujoco.mjtState.mjSTATE_TIME,))
        same_i = time.perf_counter() - t0
        best["same_work"] = min(best["same_work"], same_i)
        t0 = time.perf_counter()
        res = chk(x)
        wall = time.perf_counter() - t0
        if wall < best["check"]:
            best["check"], parts = wall, dict(chk.timing)
        rate_i = N * nstep / wall
        paired["standing"].append(rate_i / stand_i)
        paired["same_work"].append(same_i / wall)
    steps = N * nstep
    return {"raw_steps_per_s": stand, "same_work_steps_per_s": steps / best["same_work"],
            "check_steps_per_s": steps / best["check"], "check_wall_s": best["check"],
            "same_work_wall_s": best["same_work"], "split_s": parts,
            "paired_ratio_standing": paired["standing"], "paired_ratio_same_work": paired["same_work"],
            "reasons": [r.reason for r in res]}


def placed_scene_ratio(x: np.ndarray, threads: int, repeats: int) -> tuple[float, float]:
    """Seconds for the 16 motions with one HSI-2-style bar each (a different pose per motion):
    (shared: one model, poses set per world; baseline: one compiled model and rollout per pose, the
    path before placeable pieces). Fresh model caches for both, so compiles are counted."""
    from mic_sim.sim import Barrier
    from mic_sim.sim import check as check_mod

    bars = [Barrier(x=0.1 * i, z=1.0 + 0.05 * i, height=1.0, yaw=0.2 * i) for i in range(N)]

    def timed() -> float:
        best = np.inf
        for _ in range(repeats):
            check_mod._MODEL_CACHE.clear()
            t0 = time.perf_counter()
            SimulationCheck(scene=bars, nthread=threads)(x)
            best = min(best, time.perf_counter() - t0)
        return best

    shared = timed()
    original = Barrier.canonical
    Barrier.canonical = lambda self: self  # every pose its own model: the old behaviour
    try:
        separate = timed()
    finally:
        Barrier.canonical = original
    return shared, separate


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dt", type=float, nargs="+", default=[0.01, 0.005])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    x, source = motions()
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    print(f"mujoco {mujoco.__version__}, {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} CPUs visible, threads={args.threads}, load avg {load}")
    print(f"motions: {source}; {N} x {T} frames at 20 fps")
    rows = []
    for dt in args.dt:
        r = check_rates(x, dt, args.threads, args.repeats)
        r["dt"] = dt
        r["ratio"] = r["check_steps_per_s"] / r["raw_steps_per_s"]
        r["ratio_same_work"] = r["check_steps_per_s"] / r["same_work_steps_per_s"]
        rows.append(r)
        split = ", ".join(f"{k} {v:.3f}" for k, v in r["split_s"].items())
        print(f"dt={dt:.3f}: raw batched (standing) {r['raw_steps_per_s']:9.0f} steps/s | same work, "
              f"nothing recorded {r['same_work_steps_per_s']:9.0f} steps/s | check "
              f"{r['check_steps_per_s']:9.0f} steps/s ({r['check_wall_s']:.3f} s for {N}x{T}: {split})")
        ps, pw = np.array(r["paired_ratio_standing"]), np.array(r["paired_ratio_same_work"])
        print(f"           ratio check/standing {r['ratio']:.2f}, check/same work "
              f"{r['ratio_same_work']:.2f} (best of each) | paired per repeat, median [min-max]: "
              f"standing {np.median(ps):.2f} [{ps.min():.2f}-{ps.max():.2f}], same work "
              f"{np.median(pw):.2f} [{pw.min():.2f}-{pw.max():.2f}]")
        print("           "
              f"goals (paired medians): ratio>=0.8 {'met' if np.median(ps) >= 0.8 else 'NOT met'} "
              f"(standing), {'met' if np.median(pw) >= 0.8 else 'NOT met'} (same work); "
              f"<=1 s {'met' if r['check_wall_s'] <= 1.0 else 'NOT met'}")
    shared, separate = placed_scene_ratio(x, args.threads, args.repeats)
    print(f"per-motion bar poses (HSI-2): shared model {shared:.3f} s vs one model per pose "
          f"{separate:.3f} s for {N}x{T} (compiles included) | speed-up {separate / shared:.1f}x")
    if args.json:
        args.json.write_text(json.dumps({"source": source, "load": load, "rows": rows,
                                         "placed_scene_s": {"shared": shared, "separate": separate}},
                                        indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
