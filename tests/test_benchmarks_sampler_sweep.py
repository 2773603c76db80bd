"""benchmarks/sampler_sweep.py: one gait_eval per sampler setting, resumable, tabulated from its JSONs."""

from __future__ import annotations

import json

from _scripts import benchmark_script
from test_prior_gait_eval import _tiny_prior


def _module():
    return benchmark_script("sampler_sweep")


def test_sampler_sweep_runs_each_setting_once_and_tabulates(tmp_path, monkeypatch):
    import mic_sim.prior.model as model

    prior = _tiny_prior()
    monkeypatch.setattr(model, "load_prior", lambda *a, **k: prior)
    mod = _module()
    argv = ["--out", str(tmp_path), "--guidance", "1", "2.5", "--eta", "0", "--steps", "2",
            "--samples", "1", "--length", "16", "--threads", "1"]
    assert mod.main(argv) == 0
    files = sorted(p.name for p in tmp_path.glob("sweep_*.json"))
    assert files == ["sweep_g1_e0.json", "sweep_g2.5_e0.json"]
    a, b = (json.loads((tmp_path / f).read_text())["ddim2"] for f in files)
    a.pop("wall_s"), b.pop("wall_s")
    assert a != b  # the guidance reached the sampler
    # an interrupted sweep resumes: existing settings are not sampled again
    stamp = (tmp_path / files[0]).stat().st_mtime_ns
    assert mod.main(argv + ["--eta", "0", "1"]) == 0
    assert (tmp_path / files[0]).stat().st_mtime_ns == stamp
    assert len(list(tmp_path.glob("sweep_*.json"))) == 4
    md = (tmp_path / "README.md").read_text()
    rows = [line for line in md.splitlines() if line.startswith("| 2 |")]
    assert len(rows) == 4 and "| 2 | 2.5 | 1 |" in md
