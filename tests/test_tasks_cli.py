"""`mic-sim tasks list/show/freeze` end to end (shipped task data; a PNG plot)."""

import pytest

from mic_sim.bench.commands import plot_task
from mic_sim.bench.tasks import get_task
from mic_sim.cli import main


def is_png(path):
    return path.is_file() and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 10_000


def test_tasks_show_hsi3_prints_and_plots(tmp_path, capsys):
    png = tmp_path / "hsi3.png"
    assert main(["tasks", "show", "hsi3", "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    assert "HSI3" in out and "constraints per sample" in out and "plot:" in out and "scene: area" in out
    assert is_png(png)


def test_plot_every_task(tmp_path):
    for name in ("hsi1", "hsi2", "geo1", "hoi1"):
        t = get_task(name)
        assert is_png(plot_task(t, t.samples(8), tmp_path / f"{name}.png"))


def test_tasks_list(capsys):
    assert main(["tasks", "list"]) == 0
    out = capsys.readouterr().out
    assert all(n in out for n in ("hsi1", "hsi2", "hsi3", "geo1", "hoi1"))


def test_tasks_show_unknown_task(capsys):
    # a user error: one line naming the tasks, exit status 2, no traceback
    with pytest.raises(SystemExit) as stop:
        main(["tasks", "show", "nope", "--plot", "none"])
    err = capsys.readouterr().err.strip().splitlines()
    assert stop.value.code == 2 and len(err) == 1 and "invalid choice: 'nope'" in err[0] and "hsi3" in err[0]
    with pytest.raises(ValueError, match="unknown task"):  # the library call still raises
        get_task("nope")
