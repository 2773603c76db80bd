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

REASONS = ("fell", "penetration", "skating", "collision:barrier")


def _rng(cell) -> np.random.Generator:
    return np.random.default_rng([cell.seed, zlib.crc32(cell.method.encode())])


def bench_cell(cell) -> dict:
    extra = cell.config.get("extra", {})
    # a slow cell for the kill / Ctrl-C tests; from the environment so that it does not enter the config hash
    time.sleep(float(os.environ.get("MIC_SIM_FAKE_SLEEP", 0)))
    if [cell.method, cell.sample] in extra.get("fail", []):
        raise ValueError(f"fake failure in {cell.method} sample {cell.sample}")
    if [cell.method, cell.sample] in extra.get("crash", []):
        os._exit(3)  # a worker that dies without a Python exception (like a segfault)
    rng = _rng(cell)
    T = 30
    steps = rng.normal(scale=0.01, size=(T, 22, 3)).astype(np.float32)
    joints = np.cumsum(steps, axis=0) + np.linspace(0, 1.6, 22, dtype=np.float32)[None, :, None] * [0, 1, 0]
    acc = np.linalg.norm(joints[2:] - 2 * joints[1:-1] + joints[:-2], axis=-1)
    c_err = float(rng.exponential(0.05))
    passed = bool(rng.random() < 0.7)
    return {
        "metrics": {
            "skating": float(rng.uniform(0, 0.3)),
            "max_acc": float(acc.max()),
            "c_err": c_err,
            "success": c_err < 0.05,
            "passed": passed,
        },
        "pass_reason": "ok" if passed else str(rng.choice(REASONS)),
        "timings": {"generate_s": 0.001 * (1 + cell.sample), "method_simulation_s": 0.0004,
                    "method_denoiser_s": 0.0002 * (1 + cell.sample)},
        "arrays": {"joints": joints.astype(np.float32), "embedding": rng.normal(size=8).astype(np.float32)},
        "info": {"length": T - 2 - cell.sample % 3, "prompt": f"a person walks ({cell.task})"},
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
    ax.plot([-1, 1], [0, 0], [1.3, 1.3], color="k")


def test_fake_cell_is_a_function_of_the_cell():
    from mic_sim.bench.grid import BenchConfig, build_grid

    cells = build_grid(BenchConfig(tables=("table4",), samples=2))
    a, b = bench_cell(cells[0]), bench_cell(cells[0])
    assert a["metrics"] == b["metrics"]
    assert bench_cell(cells[1])["metrics"] != a["metrics"]
