"""`mic-sim bench`'s protocol settings on the command line."""

from __future__ import annotations

import pytest

from mic_sim.bench import bench_cli
from mic_sim.bench.grid import BenchConfig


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
