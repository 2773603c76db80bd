"""Pictures of a simulation check, drawn offscreen with MuJoCo's ``Renderer``.

``render_result(joints, result, out, scene=...)`` draws one motion's reference (the retargeted
humanoid, blue) and the simulated body (orange, with the reference as a translucent green ghost) side
by side: a filmstrip PNG of a few frames spread along the motion, the first failing frame framed in
red, the verdict in the title; or, for a ``.gif`` / ``.mp4`` name, a video of every frame (GIF with
pillow, MP4 with imageio-ffmpeg). The result must come from ``SimulationCheck(record_qpos=True)``,
which keeps the simulated body's qpos.

Headless Linux renders through EGL (Mesa's will do): when ``MUJOCO_GL`` is unset this module asks for
it (also when mujoco was imported before with its default, GLFW, which needs a display). Where no GL
can be had, :class:`NoGL` says what to install.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

if sys.platform.startswith("linux"):
    _GL_WAS_SET = "MUJOCO_GL" in os.environ
    os.environ.setdefault("MUJOCO_GL", "egl")
else:  # pragma: no cover
    _GL_WAS_SET = True

import mujoco  # noqa: E402

from mic_sim.motion import skeleton as sk  # noqa: E402
from mic_sim.sim.humanoid import (  # noqa: E402
    BODY_JOINTS,
    LEAF_JOINTS,
    HumanoidConfig,
    build_spec,
    compile_model,
    foot_box,
)
from mic_sim.sim.retarget import assemble_qpos, retarget  # noqa: E402
from mic_sim.sim.scenes import Area, CarriedObject, Scene, pieces_of  # noqa: E402

SUFFIXES = (".png", ".gif", ".mp4")
INSTALL_HINT = ("on Linux install Mesa's EGL (Debian/Ubuntu: apt-get install libegl1 libgl1-mesa-dri) "
                "and run with MUJOCO_GL=egl, or use MUJOCO_GL=osmesa with libosmesa6")
REFERENCE_RGBA = (0.35, 0.55, 0.85, 1.0)
SIMULATED_RGBA = (0.95, 0.55, 0.2, 1.0)
GHOST_RGBA = (0.2, 0.8, 0.3, 0.3)
FAIL_RGB = (220, 30, 30)


class NoGL(RuntimeError):
    """No OpenGL context for offscreen rendering; the message says what to install."""


def _renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    """``mujoco.Renderer`` on EGL when the user did not choose a backend (``MUJOCO_GL``)."""
    try:
        if _GL_WAS_SET or os.environ.get("MUJOCO_GL") != "egl":
            return mujoco.Renderer(model, height, width)
        from mujoco.rendering.classic import gl_context

        if getattr(gl_context, "GLContext", None) is not None and "egl" in gl_context.GLContext.__module__:
            return mujoco.Renderer(model, height, width)
        # mujoco was imported before MUJOCO_GL was set, with the GLFW default: hand it EGL's context
        from mujoco.egl import GLContext

        saved = gl_context.GLContext
        gl_context.GLContext = GLContext
        try:
            return mujoco.Renderer(model, height, width)
        finally:
            gl_context.GLContext = saved
    except Exception as err:  # noqa: BLE001 - any failure to get a GL context means "no GL here"
        raise NoGL(f"no OpenGL for offscreen rendering ({' '.join(str(err).split())[:160]}); "
                   f"{INSTALL_HINT}") from None


def first_failing_frame(result, calibration, scene=None) -> int | None:
    """The first frame at which the verdict's reason shows (None for a pass, or a reason judged over
    the whole motion only, such as skating)."""
    d, reason = result.diagnostics, result.reason
    if reason == "ok" or not d:
        return None

    def first(mask) -> int | None:
        hits = np.flatnonzero(np.asarray(mask))
        return int(hits[0]) if hits.size else None

    cal = calibration
    if reason == "flight":
        frames = d.get("flight_frames", [])
        return int(frames[0]) if len(frames) else None
    if reason == "fell":
        err = d["tracking_error"]
        return first(err > cal.fell_error) if first(err > cal.fell_error) is not None else int(np.argmax(err))
    if reason == "floating":
        low = d["lowest_point"]
        return first(low > cal.floating) if first(low > cal.floating) is not None else int(np.argmax(low))
    if reason == "penetration":
        low = d["lowest_point"]
        return first(-low > cal.penetration) if first(-low > cal.penetration) is not None \
            else int(np.argmin(low))
    if reason == "residual-exceeded":
        over = (d["residual_force"] > cal.residual_force) | (d["residual_torque"] > cal.residual_torque)
        return first(over) if first(over) is not None else \
            int(np.argmax(d["residual_force"] / cal.residual_force))
    if reason.startswith("collision:"):
        return first(d.get(f"penetration:{reason.split(':', 1)[1]}", []) > cal.collision_depth)
    if reason == "left-area" and result.tracked_joints is not None:
        pts = result.tracked_joints[:, [0, 7, 8, 10, 11]]
        out = np.zeros(len(pts), dtype=bool)
        for a in pieces_of(scene):
            if isinstance(a, Area):
                out |= a.outside(pts).any(axis=1)
        return first(out)
    if reason == "diverged" and result.tracked_joints is not None:
        return first(~np.isfinite(result.tracked_joints).all(axis=(1, 2)))
    if reason == "not-delivered" and result.tracked_joints is not None:
        return len(result.tracked_joints) - 1
    return None


class _Stage:
    """The humanoid and the motion's scene in a model with a floor grid and lights, the body shaped
    as the check shaped it (per-motion offsets and foot boxes), and the two bodies' qpos."""

    def __init__(self, joints: np.ndarray, result, scene, width: int, height: int):
        x = np.asarray(joints, dtype=np.float64)
        if "qpos" not in result.diagnostics:
            raise ValueError("render: the result has no qpos; run SimulationCheck(record_qpos=True)")
        pieces = pieces_of(Scene(pieces_of(scene)).resolve(x)) if scene is not None else ()
        cfg = HumanoidConfig()
        spec = build_spec(cfg)
        geoms, obj = [], None
        for piece in pieces:
            geoms += list(piece.add_to_spec(spec))
            if isinstance(piece, CarriedObject):
                obj = f"pos_{piece.name}"
        _dress(spec, width, height)
        self.hm = compile_model(spec, cfg, tuple(geoms), obj)
        m = self.model = self.hm.model
        r = retarget(x, self.hm.joint_range)
        names = sk.JOINT_NAMES
        for j in BODY_JOINTS[1:]:
            m.body_pos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, names[j])] = r.offsets[j]
        for j in LEAF_JOINTS:
            m.site_pos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"s_{names[j]}")] = r.offsets[j]
        for k, (side, toe) in enumerate((("l", 10), ("r", 11))):
            gid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"g_foot_{side}")
            m.geom_pos[gid], m.geom_size[gid] = foot_box(r.offsets[toe], r.sole_depth[k])
        self.ref_qpos = assemble_qpos(r, self.hm.hinge_qpos, m.nq, m.qpos0)
        self.sim_qpos = np.asarray(result.diagnostics["qpos"], dtype=np.float64)
        pelvis = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "pelvis")
        self.body_geoms = np.flatnonzero(_in_subtree(m, pelvis))
        self.ref, self.sim = mujoco.MjData(m), mujoco.MjData(m)
        self.root = r.root_pos
        self.azimuth = _side_azimuth(r.root_pos, r.root_quat[0])
        self.renderer = _renderer(m, height, width)
        self.opt = mujoco.MjvOption()
        self.pert = mujoco.MjvPerturb()

    def _pose(self, data, qpos) -> bool:
        if not np.all(np.isfinite(qpos)):
            return False
        data.qpos[:] = qpos
        mujoco.mj_forward(self.model, data)
        return True

    def _camera(self, t: int) -> mujoco.MjvCamera:
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        sim_root = self.sim_qpos[t, :3] if np.all(np.isfinite(self.sim_qpos[t, :3])) else self.root[t]
        cam.lookat[:] = [(self.root[t, 0] + sim_root[0]) / 2, (self.root[t, 1] + sim_root[1]) / 2, 0.85]
        cam.distance = 3.6 + 0.5 * float(np.linalg.norm(self.root[t, :2] - sim_root[:2]))
        cam.azimuth, cam.elevation = self.azimuth, -8.0
        return cam

    def frame(self, t: int, reference: bool = True) -> tuple[np.ndarray | None, np.ndarray]:
        """RGB images (reference, simulated with the reference as a ghost) of frame t; the reference
        image is None when ``reference`` is False (half the rendering)."""
        m, rend = self.model, self.renderer
        cam = self._camera(t)
        self._pose(self.ref, self.ref_qpos[t])
        ref_img = None
        if reference:
            m.geom_rgba[self.body_geoms] = REFERENCE_RGBA
            rend.update_scene(self.ref, cam)
            ref_img = rend.render().copy()
        m.geom_rgba[self.body_geoms] = SIMULATED_RGBA
        if not self._pose(self.sim, self.sim_qpos[t]):  # diverged: the ghost alone
            m.geom_rgba[self.body_geoms, 3] = 0.0
            self._pose(self.sim, self.ref_qpos[t])
        rend.update_scene(self.sim, cam)
        scn = rend.scene
        n0 = scn.ngeom
        mujoco.mjv_addGeoms(m, self.ref, self.opt, self.pert, int(mujoco.mjtCatBit.mjCAT_DYNAMIC), scn)
        for g in range(n0, scn.ngeom):
            scn.geoms[g].rgba[:] = GHOST_RGBA
        sim_img = rend.render().copy()
        return ref_img, sim_img

    def close(self) -> None:
        self.renderer.close()


def _in_subtree(m: mujoco.MjModel, root: int) -> np.ndarray:
    """Boolean ``(ngeom,)``: the geoms of the bodies in ``root``'s subtree."""
    inside = np.zeros(m.nbody, dtype=bool)
    for b in range(m.nbody):
        a = b
        while a > 0 and a != root:
            a = m.body_parentid[a]
        inside[b] = a == root
    return inside[m.geom_bodyid]


def _side_azimuth(root_pos: np.ndarray, quat0: np.ndarray) -> float:
    """Camera azimuth (deg) looking at the motion from its side: across the pelvis's travel, or
    across its first facing when it stays in place."""
    travel = root_pos[-1, :2] - root_pos[0, :2]
    if np.linalg.norm(travel) < 0.3:
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, np.asarray(quat0, dtype=np.float64))
        travel = R.reshape(3, 3)[:2, 0]  # the pelvis's forward axis
    return float(np.degrees(np.arctan2(travel[1], travel[0]))) + 90.0


def _dress(spec: mujoco.MjSpec, width: int, height: int) -> None:
    """A checker floor, a light and an offscreen buffer of the picture's size."""
    spec.visual.global_.offwidth = max(int(spec.visual.global_.offwidth), width)
    spec.visual.global_.offheight = max(int(spec.visual.global_.offheight), height)
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    tex = spec.add_texture()
    tex.name, tex.type = "grid", mujoco.mjtTexture.mjTEXTURE_2D
    tex.builtin = mujoco.mjtBuiltin.mjBUILTIN_CHECKER
    tex.width = tex.height = 512
    tex.rgb1, tex.rgb2 = [0.82, 0.82, 0.8], [0.68, 0.68, 0.66]
    sky = spec.add_texture()
    sky.name, sky.type = "sky", mujoco.mjtTexture.mjTEXTURE_SKYBOX
    sky.builtin = mujoco.mjtBuiltin.mjBUILTIN_GRADIENT
    sky.width = sky.height = 256
    sky.rgb1, sky.rgb2 = [0.95, 0.96, 0.98], [0.75, 0.8, 0.88]
    mat = spec.add_material()
    mat.name = "grid"
    textures = list(mat.textures)
    textures[int(mujoco.mjtTextureRole.mjTEXROLE_RGB)] = "grid"
    mat.textures = textures
    mat.texrepeat, mat.texuniform = [1.0, 1.0], True
    floor = spec.geom("floor")
    floor.material = "grid"
    floor.size = np.array([30.0, 30.0, 0.05])
    light = spec.worldbody.add_light()
    light.type = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
    light.pos, light.dir = [0.0, 0.0, 5.0], [0.15, 0.1, -1.0]
    light.diffuse, light.castshadow = [0.6, 0.6, 0.6], True  # the shadow shows how high a body is


def _frames(L: int, n: int, fail: int | None) -> list[int]:
    """n frames spread over [0, L): the first failing frame replaces the nearest of them."""
    picks = sorted({int(round(v)) for v in np.linspace(0, L - 1, min(n, L))})
    if fail is not None and fail not in picks:
        picks[int(np.argmin([abs(p - fail) for p in picks]))] = fail
        picks = sorted(set(picks))
    return picks


def render_frames(joints: np.ndarray, result, frames, scene=None, size: tuple[int, int] = (320, 384),
                  reference: bool = True) -> list[tuple[np.ndarray | None, np.ndarray]]:
    """RGB images ``(reference, simulated with the reference as a ghost)`` of the given ``frames`` of
    ``result`` (of ``SimulationCheck(record_qpos=True)`` on ``joints (T,22,3)`` in ``scene``), each
    ``size`` = (width, height), for pictures composed elsewhere (the benchmark's report); the
    reference images are None when ``reference`` is False. Raises :class:`NoGL` when no OpenGL
    context can be had."""
    width, height = (int(v) // 16 * 16 for v in size)
    stage = _Stage(joints, result, scene, width, height)
    try:
        return [stage.frame(int(t), reference) for t in frames]
    finally:
        stage.close()


def verdict_text(result) -> str:
    return "passed" if result.passed else f"FAILED: {result.reason} (score {result.score:.2f})"


def render_result(joints: np.ndarray, result, out: str | Path, scene=None, calibration=None,
                  title: str | None = None, n_frames: int = 6, size: tuple[int, int] = (320, 384),
                  fps: float = sk.FPS) -> Path:
    """Draw ``result`` (of ``SimulationCheck(record_qpos=True)`` on ``joints (T,22,3)``, motion coords,
    in ``scene``) to ``out``: a filmstrip ``.png`` of ``n_frames`` frames, or a ``.gif`` / ``.mp4``
    video of every frame. ``size`` = (width, height) of one picture. Raises :class:`NoGL` when no
    OpenGL context can be had."""
    from mic_sim.sim.check import Calibration

    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in SUFFIXES:
        raise ValueError(f"render: {out} must end in one of {', '.join(SUFFIXES)}")
    if suffix == ".mp4":
        _need_ffmpeg()
    cal = calibration or Calibration.load()
    width, height = (int(v) // 16 * 16 for v in size)
    stage = _Stage(joints, result, scene, width, height)
    fail = first_failing_frame(result, cal, scene)
    head = f"{title}: " if title else ""
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        if suffix == ".png":
            picks = _frames(len(stage.ref_qpos), n_frames, fail)
            images = [stage.frame(t) for t in picks]
            _filmstrip(images, picks, fail, f"{head}{verdict_text(result)}", out, fps)
        else:
            _video(stage, result, fail, f"{head}{verdict_text(result)}", out, fps)
    finally:
        stage.close()
    return out


def _filmstrip(images, picks, fail, title: str, out: Path, fps: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = len(picks)
    h, w = images[0][0].shape[:2]
    fig, axes = plt.subplots(2, k, figsize=(k * w / 100 + 0.6, 2 * h / 100 + 0.9), squeeze=False)
    for c, (t, (ref, sim)) in enumerate(zip(picks, images)):
        for r, img in enumerate((ref, sim)):
            ax = axes[r, c]
            ax.imshow(img)
            ax.set_xticks([])
            ax.set_yticks([])
            bad = t == fail
            for spine in ax.spines.values():
                spine.set_color("#dc1e1e" if bad else "#999999")
                spine.set_linewidth(4 if bad else 0.8)
        label = f"frame {t} ({t / fps:.2f} s)"
        axes[0, c].set_title(label + ("\nfirst failure" if t == fail else "\n"), fontsize=9,
                             color="#dc1e1e" if t == fail else "black")
    axes[0, 0].set_ylabel("reference", fontsize=10)
    axes[1, 0].set_ylabel("simulated (green: reference)", fontsize=10)
    fig.suptitle(title, fontsize=12, color="black" if title.endswith("passed") else "#b01010")
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    fig.savefig(out, dpi=100)
    plt.close(fig)


def _label(img: np.ndarray, text: str, bad: bool) -> np.ndarray:
    from PIL import Image, ImageDraw

    pic = Image.fromarray(img)
    draw = ImageDraw.Draw(pic)
    draw.rectangle([0, 0, pic.width, 22], fill=(255, 255, 255))
    draw.text((6, 5), text, fill=FAIL_RGB if bad else (0, 0, 0))
    if bad:
        draw.rectangle([0, 0, pic.width - 1, pic.height - 1], outline=FAIL_RGB, width=4)
    return np.asarray(pic)


def _video(stage: _Stage, result, fail, title: str, out: Path, fps: float) -> None:
    flight = set(np.asarray(result.diagnostics.get("flight_frames", []), dtype=int).tolist())
    frames = []
    for t in range(len(stage.ref_qpos)):
        ref, sim = stage.frame(t)
        bad = fail is not None and (t >= fail if result.reason != "flight" else t in flight)
        ref = _label(ref, f"reference  frame {t} ({t / fps:.2f} s)", False)
        sim = _label(sim, f"simulated  {title}" if bad or t == 0 else "simulated (green: reference)", bad)
        frames.append(np.concatenate([ref, sim], axis=1))
    if out.suffix.lower() == ".gif":
        from PIL import Image

        pics = [Image.fromarray(f) for f in frames]
        pics[0].save(out, save_all=True, append_images=pics[1:], duration=int(round(1000 / fps)), loop=0)
        return
    import imageio_ffmpeg

    h, w = frames[0].shape[:2]
    writer = imageio_ffmpeg.write_frames(str(out), (w, h), fps=fps, macro_block_size=16)
    writer.send(None)
    for f in frames:
        writer.send(np.ascontiguousarray(f))
    writer.close()


def _need_ffmpeg() -> None:
    try:
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        from mic_sim.errors import UserError

        raise UserError("writing .mp4 needs imageio-ffmpeg (pip install 'mic-sim[video]', or pip install "
                        "imageio-ffmpeg); .png and .gif need nothing more") from None


__all__ = ["SUFFIXES", "NoGL", "render_result", "render_frames", "first_failing_frame"]
