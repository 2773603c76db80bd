"""``--executor ray`` on a real Ray cluster: ``ray start --head`` on 127.0.0.1 with 2 CPUs, the bench CLI as
its driver (``--ray-address``), the fake cells of test_bench_fakes. The tables equal the process
executor's, and a driver killed mid-run (SIGKILL) resumes on rerun.

Marked ``ray``: the default suite skips it (tests/conftest.py); ``tox -e ray`` runs it."""

from __future__ import annotations

import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.ray
ray = pytest.importorskip("ray")

from mic_sim.bench.executors import ProcessExecutor  # noqa: E402
from mic_sim.bench.grid import BenchConfig  # noqa: E402
from mic_sim.bench.report import build_tables, tables_equal  # noqa: E402
from mic_sim.bench.runner import run_bench  # noqa: E402
from mic_sim.bench.store import ResultStore  # noqa: E402

TESTS = Path(__file__).resolve().parent
TABLES = ("table3", "table4", "table5")
SAMPLES = 4
CELLS = 44  # 11 rows of HSI-2 (with the shared warm start) x 4 samples


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ray_cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "ray.scripts.scripts", *args]


@pytest.fixture(scope="module")
def cluster():
    """A one-node Ray cluster of its own (own temp dir, port and auth token), stopped by process group."""
    tmp = tempfile.mkdtemp(prefix="mic-ray-")  # short: Ray's socket paths live under it
    port = _free_port()
    env = dict(
        os.environ,
        RAY_AUTH_TOKEN=secrets.token_hex(32),  # Ray >= 2.61 starts clusters with token authentication
        RAY_USAGE_STATS_ENABLED="0",
        # the cluster's workers import the fake hooks, and their cells sleep so the driver can be killed
        PYTHONPATH=os.pathsep.join(p for p in (str(TESTS), os.environ.get("PYTHONPATH", "")) if p),
        MIC_SIM_FAKE_SLEEP="0.3",
        OMP_NUM_THREADS="1",
    )
    log = open(Path(tmp) / "ray_start.log", "w+")
    proc = subprocess.Popen(
        _ray_cli("start", "--head", "--node-ip-address=127.0.0.1", f"--port={port}", "--num-cpus=2",
                 "--include-dashboard=false", f"--temp-dir={tmp}", "--disable-usage-stats", "--block"),
        env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 180
        while "Ray runtime started" not in Path(log.name).read_text():
            if proc.poll() is not None or time.monotonic() > deadline:
                pytest.fail(f"ray start failed:\n{Path(log.name).read_text()[-3000:]}")
            time.sleep(0.5)
        yield {"address": f"127.0.0.1:{port}", "env": env}
    finally:
        # every process of this cluster is in the `ray start --block` process group
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()
        log.close()
        shutil.rmtree(tmp, ignore_errors=True)


def _cmd(results: Path, address: str, cfg_json: Path) -> list[str]:
    return [sys.executable, "-m", "mic_sim.bench.bench_cli", "run", "--hooks", "test_bench_fakes",
            "--tables", ",".join(TABLES), "--samples", str(SAMPLES), "--protocol", "paper",
            "--results", str(results), "--run", "ray", "--executor", "ray", "--ray-address", address,
            "--no-progress", "--no-report", "--config-json", str(cfg_json)]


def test_ray_cluster_gives_the_process_executors_tables_and_resumes_a_killed_driver(cluster, tmp_path):
    cfg_json = tmp_path / "cfg.json"
    cfg_json.write_text(json.dumps({"note": "ray test"}))
    results = tmp_path / "results"
    cells_dir = results / "ray" / "cells"
    cmd = _cmd(results, cluster["address"], cfg_json)
    driver = subprocess.Popen(cmd, env=cluster["env"], start_new_session=True,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 180
    while driver.poll() is None and time.monotonic() < deadline:
        if cells_dir.exists() and len(list(cells_dir.glob("*.json"))) >= 6:
            break
        time.sleep(0.05)
    assert driver.poll() is None, f"the run ended before it could be killed: {driver.communicate()}"
    os.killpg(driver.pid, signal.SIGKILL)  # the driver dies; the cluster drops its tasks
    driver.wait()
    stored = len(list(cells_dir.glob("*.json")))
    assert 6 <= stored < CELLS
    out = subprocess.run(cmd, env=cluster["env"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    summary = f"{CELLS}/{CELLS} cells stored ({CELLS - stored} new, {stored} resumed, 0 new errors)"
    assert summary in out.stdout, out.stdout

    cfg = BenchConfig(tables=TABLES, samples=SAMPLES, extra={"note": "ray test"})
    with ProcessExecutor(workers=2) as ex:
        s = run_bench(cfg, "test_bench_fakes:bench_cell", tmp_path / "process", executor=ex, progress=False)
    assert s.computed == CELLS and s.errors == 0
    on_ray = build_tables(ResultStore(results / "ray"), cfg)
    on_pool = build_tables(ResultStore(tmp_path / "process"), cfg)
    assert all(t.data["n"].eq(SAMPLES).all() for t in on_ray.values())
    assert tables_equal(on_ray, on_pool)  # every mean, rate and interval, to the last bit
