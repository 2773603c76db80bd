"""`mic-sim check FILE --render OUT`: MuJoCo's offscreen renderer draws the reference and the simulated
body side by side (skipped where no OpenGL context can be had)."""

import numpy as np
import pytest

from mic_sim.sim import SimulationCheck
from mic_sim.sim.synthetic import squat


def _hover(T: int = 24) -> np.ndarray:
    x = squat(T, depth=0.1)
    x[8:20, :, 1] += 0.25
    return x


@pytest.fixture(scope="module")
def checked():
    x = _hover()
    return x, SimulationCheck(record_qpos=True)(x[None])[0]


def test_render_filmstrip_png(checked, tmp_path):
    from PIL import Image

    from mic_sim.sim import render as R

    x, res = checked
    assert res.reason == "flight" and res.diagnostics["qpos"].shape[0] == len(x)
    first = int(res.diagnostics["flight_frames"][0])
    assert R.first_failing_frame(res, SimulationCheck().calibration) == first
    out = tmp_path / "strip.png"
    try:
        R.render_result(x, res, out, n_frames=3, size=(160, 192), title="tiny hover")
    except R.NoGL as err:
        pytest.skip(f"no OpenGL here: {err}")
    img = np.asarray(Image.open(out).convert("RGB"))
    assert img.shape[0] > 300 and img.shape[1] > 400
    assert img.std() > 10  # a picture, not a blank canvas
    # the failing column's red frame is drawn
    red = (img[..., 0] > 200) & (img[..., 1] < 60) & (img[..., 2] < 60)
    assert red.sum() > 500


def test_render_gif_from_the_command(tmp_path, capsys):
    from PIL import Image

    from mic_sim.cli import main
    from mic_sim.sim import render as R

    np.save(tmp_path / "m.npy", _hover(12))
    out = tmp_path / "m.gif"
    try:
        R._renderer(SimulationCheck()._model_for(None).model, 32, 32).close()
    except R.NoGL as err:
        pytest.skip(f"no OpenGL here: {err}")
    assert main(["check", str(tmp_path / "m.npy"), "--render", str(out)]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    gif = Image.open(out)
    assert gif.n_frames == 12 and gif.size == (2 * 320, 384)  # reference | simulated, every frame


def test_no_gl_is_one_line_saying_what_to_install(monkeypatch, tmp_path, capsys):
    from mic_sim.cli import main
    from mic_sim.sim import render as R

    def no_gl(*a, **k):
        raise R.NoGL(f"no OpenGL for offscreen rendering (test); {R.INSTALL_HINT}")

    monkeypatch.setattr(R, "_renderer", no_gl)
    np.save(tmp_path / "m.npy", squat(6, depth=0.1))
    assert main(["check", str(tmp_path / "m.npy"), "--render", str(tmp_path / "x.png")]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "render skipped" in err[0] and "apt-get install libegl1" in err[0]
    assert not (tmp_path / "x.png").exists()
