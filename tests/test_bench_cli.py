"""`mic-sim bench` as a tool (issue #19): where each run's reports go, the protocol settings on the
command line, and workers that stop when the bench's parent process is killed."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mic_sim.bench import bench_cli
from mic_sim.bench.grid import BenchConfig

TESTS = Path(__file__).resolve().parent


def _run(argv: list[str]) -> int:
    return bench_cli.main(argv)


def test_quick_writes_its_own_folder_not_over_the_full_reports(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    common = ["--hooks", "test_bench_fakes", "--tables", "table4", "--results", str(tmp_path / "res"),
              "--no-plots"]
    assert _run(["run", *common, "--quick", "--executor", "serial", "--no-progress"]) == 0
    assert (tmp_path / "reports" / "quick" / "table4.md").exists()
    assert not (tmp_path / "reports" / "table4.md").exists()
    # `bench report` of the quick run goes there too; --out always wins
    (tmp_path / "reports" / "quick" / "table4.md").unlink()
    assert _run(["report", *common, "--quick"]) == 0
    assert (tmp_path / "reports" / "quick" / "table4.md").exists()
    assert _run(["report", *common, "--quick", "--out", str(tmp_path / "elsewhere")]) == 0
    assert (tmp_path / "elsewhere" / "table4.md").exists()
    assert not (tmp_path / "reports" / "table4.md").exists()


def _args(argv):
    parser = bench_cli.argparse.ArgumentParser()
    bench_cli.register_bench(parser.add_subparsers(dest="c"))
    return parser.parse_args(["run", *argv])


def test_protocol_settings_from_flags_and_config_json(tmp_path):
    cfg = bench_cli._config_from_args(_args(["--samples", "HSI-2=16,hsi-3=32", "--sim-stride", "1",
                                             "--sim-window", "0,1", "--steps", "50"]))
    assert cfg.n_samples("HSI-2") == 16 and cfg.n_samples("HSI-3") == 32 and cfg.n_samples("GEO-1") == 4
    assert cfg.n_steps() == 50 and cfg.simulation_schedule() == {"window": [0.0, 1.0], "stride": 1}
    assert cfg.method_config("mic")["config"]["simulation_stride"] == 1
    assert any("every DDIM step" in n for n in cfg.protocol_notes())
    js = tmp_path / "c.json"
    js.write_text('{"samples": {"HOI-1": 8}, "steps": 20, "simulation": {"stride": 2}, "other": 1}')
    cfg = bench_cli._config_from_args(_args(["--config-json", str(js)]))
    assert cfg.n_samples("HOI-1") == 8 and cfg.n_steps() == 20 and cfg.extra == {"other": 1}
    assert cfg.simulation_schedule() == {"window": [0.0, 0.6], "stride": 2}
    assert any("one step in 2" in n or "every 2nd step" in n for n in cfg.protocol_notes())
    with pytest.raises(SystemExit):
        _args(["--samples", "HSI-9=3"])
    with pytest.raises(SystemExit):
        _args(["--sim-window", "0.7,0.2"])
    # the target protocol for a faster prior: selectable, not the default
    target = BenchConfig(protocol="cpu_target")
    assert target.n_steps() == 50 and target.n_samples("HSI-3") == 16
    assert target.simulation_schedule() == {"window": [0.0, 1.0], "stride": 1}
    assert bench_cli._config_from_args(_args([])).protocol == "cpu"


def _alive(pid: int) -> bool:
    """Running (a zombie, dead but not yet reaped by its new parent, counts as stopped)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False
    except OSError:  # no /proc: ask the kernel
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        return True


def _kill_parent_and_wait(proc, pids_dir: Path, n: int) -> None:
    """Wait for ``n`` worker pid files, SIGKILL ``proc`` alone (as `kill -9 PID` does) and require every
    worker to be gone within 10 s; whatever the test started is killed at the end."""
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and len(list(pids_dir.glob("*.pid"))) < n:
            time.sleep(0.05)
        workers = [int(p.stem) for p in pids_dir.glob("*.pid")]
        assert len(workers) == n and all(_alive(w) for w in workers), "workers did not start"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and any(_alive(w) for w in workers):
            time.sleep(0.05)
        assert not any(_alive(w) for w in workers), "orphaned workers kept computing"
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # the test's own session: whatever is still there
        except ProcessLookupError:
            pass


@pytest.mark.skipif(sys.platform == "win32", reason="kill -9 of a parent is a POSIX test")
def test_bench_workers_stop_when_the_bench_is_killed(tmp_path):
    """End to end: `mic-sim bench run` with two pool workers mid-cell; kill -9 the bench alone."""
    pids = tmp_path / "pids"
    pids.mkdir()
    cmd = [sys.executable, "-m", "mic_sim.bench.bench_cli", "run", "--hooks", "test_bench_fakes",
           "--tables", "table4", "--samples", "20", "--protocol", "paper", "--results", str(tmp_path / "res"),
           "--workers", "2", "--no-progress", "--no-report"]
    env = dict(os.environ, MIC_SIM_FAKE_SLEEP="30", MIC_SIM_FAKE_PIDS=str(pids),
               PYTHONPATH=os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.Popen(cmd, env=env, start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    _kill_parent_and_wait(proc, pids, 2)


ORPHAN = """
import multiprocessing as mp, os, sys, time
from mic_sim.bench.executors import _worker_init

def child(parent, out):
    _worker_init(1, parent)  # what every pool worker runs first
    open(os.path.join(out, f"{os.getpid()}.pid"), "w").close()
    time.sleep(60)

if __name__ == "__main__":
    mp.get_context("spawn").Process(target=child, args=(os.getpid(), sys.argv[1])).start()
    time.sleep(60)
"""


@pytest.mark.skipif(sys.platform == "win32", reason="kill -9 of a parent is a POSIX test")
def test_the_portable_fallback_alone_stops_an_orphan(tmp_path):
    """Without prctl (other platforms), the worker's thread that polls its parent pid ends it."""
    script, pids = tmp_path / "orphan.py", tmp_path / "pids"
    script.write_text(ORPHAN)
    pids.mkdir()
    env = dict(os.environ, MIC_SIM_NO_PDEATHSIG="1")
    proc = subprocess.Popen([sys.executable, str(script), str(pids)], env=env, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _kill_parent_and_wait(proc, pids, 1)


def test_tox_bench_does_not_force_the_reports_folder():
    """`tox -e bench -- --quick` must write reports/quick/, as the README says: an `--out reports` in tox.ini
    would win over --quick and overwrite the committed full-run reports (it did until session 12)."""
    import configparser

    ini = configparser.ConfigParser(interpolation=None)
    ini.read(Path(__file__).parents[1] / "tox.ini")
    command = ini["testenv:bench"]["commands"]
    assert "bench run" in command and "--out" not in command and "--reports" not in command
