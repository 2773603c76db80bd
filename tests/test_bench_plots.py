"""The report's motion figures: side-view filmstrips in the task's scene (the paper's Figure 3) and the
simulated humanoid rendered offscreen (its Figure 4), on a tiny store of synthetic motions."""

from __future__ import annotations

import numpy as np
import pytest

from mic_sim.bench import plots
from mic_sim.bench.store import ResultStore
from mic_sim.motion.skeleton import HEAD, LEFT_WRIST, PELVIS
from mic_sim.sim.synthetic import squat, walk_through

TARGETS = {
    "HSI-1": {"head_heights": [1.6, 1.2, 1.6]},
    "HSI-2": {"head_high": 1.5, "head_low": 0.5, "foot_max": 0.0},
    "HSI-3": {"center": [0.0, 0.0], "half_size": [1.0, 1.0]},
    "GEO-1": {"plane": [1.0, 0.0, 0.0, -0.6]},
    "HOI-1": {"p0": [0.0, 0.5, 0.2], "p1": [1.0, 0.5, 0.2]},
}
T = 40


def _motions() -> dict[str, np.ndarray]:
    # MIC crouches in place, MDM (unconstrained) walks 2 m along +z (out of HSI-3's area), DNO in between
    return {"mic": squat(T, depth=1.0), "dno": walk_through(T, speed=0.4), "mdm": walk_through(T, speed=1.0)}


def _store(tmp_path) -> ResultStore:
    store = ResultStore(tmp_path / "res")
    for task, targets in TARGETS.items():
        for method, joints in _motions().items():
            key = f"{task}__{method}__00000__abc"
            reason = "left-area" if method == "mdm" else "ok"
            store.write({"key": key, "task": task, "method": method, "sample": 0, "seed": 1,
                         "config_hash": "abc", "status": "ok", "pass_reason": reason,
                         "metrics": {"c_err": 0.01 if method == "mic" else 0.4, "success": method == "mic",
                                     "sim_passed": method != "mdm", "passed": method == "mic"},
                         "info": {"length": T, "prompt": f"a person walks ({task})", "targets": targets,
                                  "sim_reason": reason}},
                        {"joints": joints})
    return store


def _red(path) -> int:
    from PIL import Image

    img = np.asarray(Image.open(path).convert("RGB")).astype(int)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return int(((r > 120) & (r > 2 * g) & (r > 2 * b)).sum())


def test_violations_per_frame_follow_the_task_geometry():
    crouch, walk = squat(T, depth=1.0), walk_through(T, speed=1.0)
    # HSI-2: the bar stands at the mid-frame pelvis, 1 m up: a body crouching in place meets it
    geom = plots.task_geometry("HSI-2", crouch, {"targets": TARGETS["HSI-2"]})
    assert geom.bar is not None and set(geom.key_frames) == {0, T // 2, T - 1}
    assert (geom.excess(crouch) > 0).any()
    # HSI-3: walking out of |z| < 1 violates from the frame the body crosses the edge (+ 5 cm)
    geom = plots.task_geometry("HSI-3", walk, {"targets": TARGETS["HSI-3"]})
    bad = geom.excess(walk) > 0
    outside = np.abs(walk[..., 2]).max(axis=1) > 1.05
    assert (bad == outside).all() and bad[-1] and not bad[0]
    # GEO-1: the left wrist's distance from the plane x = 0.6, beyond 5 cm
    geom = plots.task_geometry("GEO-1", crouch, {"targets": TARGETS["GEO-1"]})
    off = np.abs(crouch[:, LEFT_WRIST, 0] - 0.6) - 0.05
    assert np.all(geom.excess(crouch) >= off - 1e-6)
    assert geom.axis @ np.array([1.0, 0.0]) > 0.99  # the view looks along the wall, the wall on the right
    # HOI-1 and HSI-1 are judged at their key frames only
    for task in ("HOI-1", "HSI-1"):
        geom = plots.task_geometry(task, crouch, {"targets": TARGETS[task]})
        ex = geom.excess(crouch)
        assert set(np.flatnonzero(ex)) <= set(geom.key_frames)
    geom = plots.task_geometry("HSI-1", crouch, {"targets": TARGETS["HSI-1"]})
    assert geom.excess(crouch)[0] == pytest.approx(max(0.0, abs(crouch[0, HEAD, 1] - 1.6) - 0.05))
    # missing targets: no scene piece, no violation
    assert not plots.task_geometry("GEO-1", crouch, {}).excess(crouch).any()


def test_strip_layout_spreads_frames_without_overlap_and_keeps_true_spacing_when_it_can():
    crouch, walk = squat(T, depth=1.0), walk_through(T, speed=2.0)
    for joints, moves in ((crouch, False), (walk, True)):
        geom = plots.task_geometry("HSI-1", joints, {})
        U = geom.u(joints)
        frames = plots.pick_frames(T, 5, (0, T // 2, T - 1))
        assert {0, T // 2, T - 1} <= set(frames) and len(frames) == 5
        strip = plots.strip_layout(U, frames)
        right = [U[t].max() + s for t, s in zip(frames, strip.shifts)]
        left = [U[t].min() + s for t, s in zip(frames, strip.shifts)]
        assert all(lo > hi for lo, hi in zip(left[1:], right[:-1]))  # no two poses overlap
        assert np.all(np.diff(strip.shifts) >= 0) and np.all(strip.lo[1:] == strip.hi[:-1])
        # walking 2 m/s spreads the poses by itself: no shift; crouching in place needs them
        assert (strip.shifts.max() == 0) == moves
    assert geom.u(walk[:, PELVIS])[-1] == pytest.approx(2.0 * (T - 1) / 20, abs=0.01)


def test_filmstrips_of_every_task_on_a_fake_store(tmp_path):
    from PIL import Image

    store = _store(tmp_path)
    rows = store.dataframe()
    calls = []
    for task in TARGETS:
        path = tmp_path / f"motions_{task}.png"
        out = plots.plot_motions(task, ["mic", "mdm"], rows, store, path, n_samples=1, n_frames=4,
                                 scene_plot=lambda ax, task, info: calls.append(task))
        assert out == path and path.stat().st_size > 20_000
        w, h = Image.open(path).size
        assert w >= 1400 and h >= 500
    assert calls == [t for t in TARGETS for _ in range(2)]  # once per row, on its top view
    # HSI-3: MDM walks out of the area, so its poses are red (the legend's red line alone is ~100 px)
    assert _red(tmp_path / "motions_HSI-3.png") > 1500
    # nothing to draw: no common sample
    assert plots.plot_motions("HSI-3", ["mic", "realign"], rows, store, tmp_path / "none.png") is None


def test_write_plots_without_gl_skips_the_simulation_figures_with_one_line(tmp_path, monkeypatch):
    R = pytest.importorskip("mic_sim.sim.render", reason="mujoco's GL bindings do not load here")

    store = _store(tmp_path)
    rows = store.dataframe()
    data = rows[rows.task == "HSI-3"].assign(n=1, label=rows["method"], unsucc=0.0, **{"pass": 0.0})

    class Tables:
        def __init__(self, data):
            self.data = data

    def no_gl(*a, **k):
        raise R.NoGL(f"no OpenGL for offscreen rendering (test); {R.INSTALL_HINT}")

    monkeypatch.setattr(plots, "plot_simulation", no_gl)
    # the figures themselves are drawn in the other tests; here only what write_plots does without GL
    monkeypatch.setattr(plots, "plot_metric_bars", lambda task, data, path: path)
    monkeypatch.setattr(plots, "plot_pass_reasons", lambda rows, path: path)
    monkeypatch.setattr(plots, "plot_motions", lambda task, methods, rows, store, path, *a, **k: path)
    lines = []
    written = plots.write_plots({"t": Tables(data)}, rows, store, tmp_path / "rep", log=lines.append)
    assert len(lines) == 1 and "simulation figures skipped" in lines[0] and "libegl1" in lines[0]
    assert "motions_HSI-3" in written and "simulation_HSI-3" not in written
    lines.clear()
    monkeypatch.setattr(plots, "plot_simulation", lambda *a, **k: pytest.fail("render=False renders"))
    plots.write_plots({"t": Tables(data)}, rows, store, tmp_path / "rep", render=False, log=lines.append)
    assert not lines


def test_simulation_figure_renders_the_humanoid_in_the_scene(tmp_path):
    from PIL import Image

    R = pytest.importorskip("mic_sim.sim.render", reason="mujoco's GL bindings do not load here")

    store = _store(tmp_path)
    path = tmp_path / "simulation_HSI-3.png"
    try:
        out = plots.plot_simulation("HSI-3", ["mdm"], store.dataframe(), store, path, n_frames=2,
                                    size=(128, 160))
    except R.NoGL as err:
        pytest.skip(f"no OpenGL here: {err}")
    assert out == path
    img = np.asarray(Image.open(path).convert("RGB"))
    assert img.shape[0] > 200 and img.shape[1] > 250 and img.std() > 10
    # MDM walks out of the area: the check fails and the first failing frame is framed in red
    assert _red(path) > 300
