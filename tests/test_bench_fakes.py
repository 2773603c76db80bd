"""Fake bench hooks (a stand-in for mic_sim.bench.tasks) used by the test_bench_* tests.

Spawned workers import this module by name, so the tests put tests/ on sys.path (pytest does).
The fake cell is a deterministic function of the cell: its metrics come from a random walk seeded
by (sample seed, method), like a real cell whose noise comes from the sample's seed.
"""

from __future__ import annotations

import os
import time
import zlib

import numpy as np

from mic_sim.bench.grid import warm_start_key
from mic_sim.bench.store import array_digest

REASONS = ("fell", "penetration", "skating", "collision:barrier")
FAIL_ONCE: set[tuple[str, int]] = set()


def _rng(cell, *more) -> np.random.Generator:
    return np.random.default_rng([cell.seed, zlib.crc32(cell.method.encode()), *more])


def _warm_start(cell) -> tuple[dict, int]:
    """(info, seed part) of the shared warm start a dependent cell reads from ``cell.inputs``: the fake
    metrics depend on the x_T read, as a real cell's do."""
    key = warm_start_key(cell.config, cell.sample)
    if key is None:
        return {}, 0
    noise = cell.inputs[key]["noise"]  # KeyError: the runner did not attach the stored warm start
    return ({"warm_start_key": key, "warm_start_sha256": array_digest(noise)},
            zlib.crc32(np.ascontiguousarray(noise, np.float32).tobytes()))


def bench_cell(cell) -> dict:
    extra = cell.config.get("extra", {})
    pid_dir = os.environ.get("MIC_SIM_FAKE_PIDS")  # the orphan test: which processes run cells
    if pid_dir:
        open(os.path.join(pid_dir, f"{os.getpid()}.pid"), "w").close()
    # a slow cell for the kill / Ctrl-C tests; from the environment so that it does not enter the config hash
    time.sleep(float(os.environ.get("MIC_SIM_FAKE_SLEEP", 0)))
    if [cell.method, cell.sample] in extra.get("fail", []):
        raise ValueError(f"fake failure in {cell.method} sample {cell.sample}")
    if (cell.method, cell.sample) in FAIL_ONCE:  # in-process (serial) runs: fails once, then works
        FAIL_ONCE.discard((cell.method, cell.sample))
        raise ValueError(f"fake one-off failure in {cell.method} sample {cell.sample}")
    if [cell.method, cell.sample] in extra.get("crash", []):
        os._exit(3)  # a worker that dies without a Python exception (like a segfault)
    ws_info, ws_part = _warm_start(cell)
    rng = _rng(cell, ws_part)
    T = 30
    steps = rng.normal(scale=0.01, size=(T, 22, 3)).astype(np.float32)
    joints = np.cumsum(steps, axis=0) + np.linspace(0, 1.6, 22, dtype=np.float32)[None, :, None] * [0, 1, 0]
    acc = np.linalg.norm(joints[2:] - 2 * joints[1:-1] + joints[:-2], axis=-1)
    c_err = float(rng.exponential(0.05))
    sim_passed = bool(rng.random() < 0.8)
    passed = sim_passed and bool(rng.random() < 0.8)
    length = T - 2 - cell.sample % 3
    travel = float(np.linalg.norm(np.diff(joints[:length, 0, [0, 2]], axis=0), axis=-1).sum())
    arrays = {"joints": joints.astype(np.float32), "embedding": rng.normal(size=8).astype(np.float32)}
    if cell.method == "warm_start":
        arrays["noise"] = rng.normal(size=(length, 7)).astype(np.float32)
    return {
        "metrics": {
            "skating": float(rng.uniform(0, 0.3)),
            "max_acc": float(acc.max()),
            "c_err": c_err,
            "success": c_err < 0.05,
            "passed": passed,
            "sim_passed": sim_passed,
            "root_travel": travel,
            "root_speed": travel / (length - 1) * 20,
            "text_match": float(rng.uniform(0.2, 0.6)),
        },
        "pass_reason": "ok" if passed else ("task-failed-on-tracked-motion" if sim_passed
                                            else str(rng.choice(REASONS))),
        "timings": {"generate_s": 0.001 * (1 + cell.sample), "method_simulation_s": 0.0004,
                    "method_denoiser_s": 0.0002 * (1 + cell.sample)},
        "arrays": arrays,
        "info": {"length": length, "prompt": f"a person walks ({cell.task})", **ws_info},
    }


def bench_set_metrics(task, method, rows, load_arrays) -> dict:
    emb = np.stack([load_arrays(k)["embedding"] for k in rows["key"]])
    return {"fid": float((emb.mean(0) ** 2).sum()), "diversity": float(emb.std()), "r_prec_top3": 0.5}


def bench_method_meta(method: str) -> dict:
    if method == "dno":
        return {"deviations": ["10 DDIM steps in the differentiable chain (fake note)."]}
    return {}


def bench_task_meta(task: str) -> dict:
    if task == "HSI-2":
        return {"deviations": ["success threshold defined by us: C.Err < 0.05 (fake note)."]}
    return {}


SCENE_CALLS: list[str] = []


def bench_scene_plot(ax, task, info) -> None:
    SCENE_CALLS.append(task)
    ax.plot([-1, 1], [0, 0], color="k")  # the motion figure's top view: world (x, z)


def test_fake_cell_is_a_function_of_the_cell():
    from mic_sim.bench.grid import BenchConfig, build_grid

    cells = [c for c in build_grid(BenchConfig(tables=("table4",), samples=2)) if not c.deps]
    a, b = bench_cell(cells[0]), bench_cell(cells[0])
    assert a["metrics"] == b["metrics"]
    assert bench_cell(cells[1])["metrics"] != a["metrics"]
