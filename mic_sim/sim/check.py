"""SimulationCheck: is a batch of motions physically plausible for our humanoid?

Per motion: retarget the joints to humanoid qpos (:mod:`mic_sim.sim.retarget`), track the reference
with joint ``pid`` servos plus a bounded 6-DoF root residual servo (the "hand of god", its setpoint a
mocap refsite that carries the reference root pose), all as per-step controls (CTRL | EQ_ACTIVE |
MOCAP_POS | MOCAP_QUAT) of one ``mujoco.batch.Batch.rollout`` per scene structure: no Python per
physics step. Motions of different lengths are padded (last frame held) and masked.

Verdict terms (each a statistic divided by its calibrated threshold; pass = every ratio < 1):
- physics: "fell" (max over frames of the mean body error to the reference), "residual-exceeded"
  (95th percentile over frames of |F_res| / m g or |T_res|, the fraction of steps the bound is
  saturated, or the mean fraction of joint servos at their torque limit);
- geometric (PhysDiff-style, on the retargeted reference's box soles and joints): "penetration" (mean
  depth of the lowest point below the floor), "floating" (mean height of the lowest point above it),
  "skating" (lower-quartile speed of the slowest foot in floor contact, on 3-frame smoothed
  positions); "residual-exceeded" also covers the balance term (the reference's zero-moment point
  outside the feet's support area, as the torque m g d it would take);
- ballistic: "flight" (while no body point is within ``airborne_height`` of the floor or of a scene
  piece, and the simulated body touches no scene piece, nothing but gravity acts on the body, so the
  reference's centre of mass must follow a free-fall parabola, vertical acceleration -g, horizontal
  velocity constant; the statistic is the largest RMS distance, over the airborne intervals, of the
  centre of mass from the best such parabola; both read from the reference's own joints). A hover, a
  slow fall or a flight longer than its height allows (an interval of duration tau implies an
  excursion of about g tau^2 / 8) fails it;
- discrete: "invalid-input", "diverged", "collision:<geom>", "left-area", "not-delivered".
The reason is the first failure in this order: invalid, diverged, collision, left-area, then the most
violated kinematic term (penetration, floating, flight, skating) if its ratio is >= 1 and at least half
the largest physics ratio, else the most violated term overall, then not-delivered. When floating and
flight both fail, a body airborne in more than half of its frames is "floating", else "flight" (the
flight statistic grows with the square of the time in the air, so the ratios do not compare).
``score`` = the largest ratio (continuous; >= 1 on failure, inf for invalid / diverged).
"""

from __future__ import annotations

import copy
import json
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from importlib import resources
from pathlib import Path

import mujoco
import mujoco.batch
import numpy as np
from scipy.ndimage import uniform_filter1d

from mic_sim.motion import skeleton as sk
from mic_sim.sim import kernels
from mic_sim.sim.frames import to_motion, to_mujoco
from mic_sim.sim.humanoid import (
    BODY_JOINTS,
    JOINT_SURFACE_DEPTH,
    LEAF_JOINTS,
    MASS_FRACTION,
    TOTAL_MASS,
    HumanoidConfig,
    HumanoidModel,
    build_spec,
    compile_model,
    foot_box,
    sole_corners,
)
from mic_sim.sim.retarget import Retargeted, assemble_qpos, retarget_many
from mic_sim.sim.scenes import Area, CarriedObject, Scene, canonical, pieces_of

CALIBRATION_FILE = "calibration.json"
CONTINUOUS_TERMS = ("fell", "residual-exceeded", "penetration", "floating", "flight", "skating")
VEL_LIMITS = (25.0, 8.0, 15.0)  # joint rad/s, root m/s, root rad/s
REASON_ORDER = ("penetration", "floating", "flight", "skating", "fell", "residual-exceeded")
GEOMETRIC_TERMS, PHYSICS_TERMS = REASON_ORDER[:4], REASON_ORDER[4:]
GRAVITY = 9.81
# Compiled models by (config, scene pieces): tasks build one SimulationCheck per sample.
_MODEL_CACHE: dict = {}
_POOLS: dict = {}


def _pool(workers: int) -> ThreadPoolExecutor:
    """A process-wide thread pool per size (the check is called thousands of times in sampling)."""
    if workers not in _POOLS:
        _POOLS[workers] = ThreadPoolExecutor(workers, thread_name_prefix="mic-sim-check")
    return _POOLS[workers]


@dataclass
class Calibration:
    """Thresholds of the verdict terms (see the module docstring) and the controller settings."""

    # Defaults = the shipped calibration (assets/calibration.json, 300 train clips, 2026-12-13),
    # rounded; they apply only when that file is missing.
    fell_error: float = 0.205  # m, max per-frame mean body error
    residual_force: float = 1.68  # p95 |F_res| / (m g)
    residual_torque: float = 560.0  # p95 |T_res|, Nm
    residual_saturation: float = 0.02  # fraction of steps with a residual axis at its bound
    penetration: float = 0.03  # m, mean depth below the floor
    floating: float = 0.048  # m, mean height of the lowest point above the floor
    skating: float = 0.585  # m/s, lower quartile of the slowest low foot's speed
    flight: float = 0.03  # m, largest RMS distance of an airborne interval's CoM from free fall
    # m: the body is airborne when its lowest point is this far above the floor (and no part is near
    # a scene piece). Not calibrated: mocap floors drift, and real walks (przestr) have their lowest
    # point 4-7.5 cm up for a second; every real clip above 8 cm for 3+ frames jumps or climbs.
    airborne_height: float = 0.08
    collision_depth: float = 0.002  # m, soft-contact penetration into a scene geom that counts as a collision
    contact_height: float = 0.03  # m, a sole this close to the floor is "in contact" (skating)
    joint_saturation: float = 0.0107  # mean fraction of joint servos at their torque limit
    balance_torque: float = 96.9  # Nm, median m g x (ZMP distance outside the support area)
    residual_force_bound: float = 3.0  # m g per axis (the servo's forcerange)
    residual_torque_bound: float = 1000.0  # Nm per axis
    source: str = "built-in defaults (= shipped calibration, rounded)"

    @classmethod
    def load(cls, path: str | Path | None = None) -> Calibration:
        """From ``path``, else the package's ``assets/calibration.json``, else the defaults."""
        if path is None:
            ref = resources.files("mic_sim.sim") / "assets" / CALIBRATION_FILE
            if not ref.is_file():
                return cls()
            text = ref.read_text()
        else:
            text = Path(path).read_text()
        data = json.loads(text)
        data = data.get("thresholds", data)
        known = {k: v for k, v in data.items() if k in cls.__dataclass_fields__}
        return cls(**known)

    def save(self, path: str | Path, extra: dict | None = None) -> None:
        out = {"thresholds": asdict(self)}
        out.update(extra or {})
        Path(path).write_text(json.dumps(out, indent=2))


@dataclass
class SimResult:
    """The verdict on one motion. ``tracked_joints`` (T,22,3) are the simulated body's joints in
    motion coordinates (y up); None for invalid input. ``diagnostics`` holds per-frame arrays and the
    scalar statistics behind the verdict (``stats``)."""

    passed: bool
    reason: str
    score: float
    diagnostics: dict = field(default_factory=dict)
    tracked_joints: np.ndarray | None = None


def _invalid(msg: str) -> SimResult:
    return SimResult(False, "invalid-input", float("inf"), {"error": msg}, None)


def _quat_to_mat(q: np.ndarray) -> np.ndarray:
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def _rotvec(M: np.ndarray) -> np.ndarray:
    """Rotation vectors ``(...,3)`` of rotation matrices ``M (...,3,3)`` (closed-form log map).

    Near a half turn the skew part vanishes and the closed form loses precision; those (rare: two
    frames apart a body never turns that far) go through scipy."""
    from scipy.spatial.transform import Rotation

    tr = M[..., 0, 0] + M[..., 1, 1] + M[..., 2, 2]
    angle = np.arccos(np.clip(0.5 * (tr - 1.0), -1.0, 1.0))
    skew = np.stack([M[..., 2, 1] - M[..., 1, 2], M[..., 0, 2] - M[..., 2, 0],
                     M[..., 1, 0] - M[..., 0, 1]], axis=-1)
    small = angle < 1e-6
    f = np.where(small, 0.5 + angle ** 2 / 12.0, angle / (2.0 * np.sin(np.where(small, 1.0, angle))))
    out = skew * f[..., None]
    far = angle > 3.0
    if np.any(far):
        out[far] = Rotation.from_matrix(M[far]).as_rotvec()
    return out


def _angular_velocity(R: np.ndarray, fps: float) -> np.ndarray:
    """World angular velocity ``(n,T,3)`` of rotations ``R (n,T,3,3)`` by central differences
    (one-sided at the ends)."""
    T = R.shape[1]
    nxt, prv = np.minimum(np.arange(T) + 1, T - 1), np.maximum(np.arange(T) - 1, 0)
    span = (nxt - prv).clip(min=1) / fps
    d = _rotvec(R[:, nxt] @ np.swapaxes(R[:, prv], -1, -2))
    return d / span[:, None]


def _upsample(X: np.ndarray, k: int, out: np.ndarray | None = None) -> np.ndarray:
    """Per-step setpoints ``(n, (T-1) k, d)`` of per-frame ``X (n, T, d)``: linear interpolation at
    the END of each physics step (step s of frame f ends at t = f + (s+1)/k frames). Written into
    ``out`` (e.g. a strided view of the control array) when given, without temporaries of that size."""
    w = (np.arange(1, k + 1) / k)[:, None]
    n, T, d = X.shape
    if out is None:
        out = np.empty((n, (T - 1) * k, d))
    if kernels.AVAILABLE and X.dtype == np.float64 and out.dtype == np.float64:
        kernels.upsample_into(out, X, k)
        return out
    v = out.view()
    v.shape = (n, T - 1, k, d)  # raises rather than silently writing into a copy
    np.multiply(X[:, :-1, None], 1.0 - w, out=v)
    v += X[:, 1:, None] * w
    return out


def _upsample_into(a: np.ndarray, idx, X: np.ndarray, k: int) -> None:
    """``a[..., idx] = _upsample(X, k)``, written in place when ``idx`` is evenly spaced."""
    cols = _columns(idx)
    if isinstance(cols, slice):
        _upsample(X, k, out=a[..., cols])
    else:
        a[..., cols] = _upsample(X, k)


def _columns(idx) -> slice | np.ndarray:
    """``idx`` as a basic slice when it is an arithmetic progression (a strided view: writing into
    it is a plain copy, much faster than a fancy-indexed scatter), else the index array."""
    idx = np.asarray(idx).ravel()
    if idx.size > 1:
        step = idx[1] - idx[0]
        if step > 0 and np.all(np.diff(idx) == step):
            return slice(int(idx[0]), int(idx[-1]) + 1, int(step))
    return idx


# Segment centres (midpoints of joint pairs) and mass fractions for the reference's centre of mass.
_SEGMENTS = (
    ((0, 0), "pelvis"), ((3, 6), "spine1"), ((6, 9), "spine2"), ((9, 9), "chest"), ((13, 16), "collar"),
    ((14, 17), "collar"), ((12, 15), "neck"), ((15, 15), "head"), ((16, 18), "upper_arm"),
    ((17, 19), "upper_arm"), ((18, 20), "forearm"), ((19, 21), "forearm"), ((20, 20), "hand"),
    ((21, 21), "hand"), ((1, 4), "thigh"), ((2, 5), "thigh"), ((4, 7), "shank"), ((5, 8), "shank"),
    ((7, 10), "foot"), ((8, 11), "foot"),
)
_COM_A = np.array([a for (a, _), _ in _SEGMENTS])
_COM_B = np.array([b for (_, b), _ in _SEGMENTS])
_COM_W = np.array([MASS_FRACTION[n] for _, n in _SEGMENTS])
_COM_W = _COM_W / _COM_W.sum()


def moving_average(x: np.ndarray, size: int) -> np.ndarray:
    """Moving average over axis 0 with edge padding: out[t] = mean(x[t - size//2 : t - size//2 + size]).

    One C call (``uniform_filter1d``, mode "nearest") instead of a Python loop over the columns;
    equal to ``np.convolve(np.pad(v, (size//2, size-1-size//2), "edge"), ones/size, "valid")``."""
    if size <= 1:
        return np.asarray(x, dtype=np.float64).copy()
    return uniform_filter1d(np.asarray(x, dtype=np.float64), size, axis=0, mode="nearest")


# m: a non-foot joint's centre above the body surface, for penetration and floating. Deliberately less
# than the segments' radii (JOINT_SURFACE_DEPTH, used for balance's support): mocap joints sit near the
# skin (a wrist on the floor at 1 cm), and with 5 cm real clips lying or on their hands read as sunk.
LIMB_DEPTH = 0.02
_OTHER_JOINTS = [j for j in range(sk.NUM_JOINTS) if j not in (7, 8, 10, 11)]
_OTHER_DEPTH = JOINT_SURFACE_DEPTH[_OTHER_JOINTS]


def _feet_and_points(ret: Retargeted):
    """Sole corners ``(T,2,4,3)`` and the heights ``(T,K)`` of every body point (the 8 sole corners,
    then the other joints less ``LIMB_DEPTH``)."""
    P, R = ret.positions, ret.rotations
    soles = sole_corners(ret.offsets, ret.sole_depth)
    feet = np.einsum("tkij,kcj->tkci", R[:, [7, 8]], soles) + P[:, [7, 8], None]  # (T,2,4,3)
    pts = np.concatenate([feet[..., 2].reshape(len(P), -1), P[:, _OTHER_JOINTS, 2] - LIMB_DEPTH], axis=1)
    return feet, pts


def first_frame_lowest_point(ret: Retargeted) -> float:
    """Height of the lowest body point at frame 0 (unsmoothed), for the start pose."""
    return float(_feet_and_points(ret.head(1))[1].min())


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """The ``[start, end)`` frame ranges of the True runs of a boolean ``mask (T,)``."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    edges = np.flatnonzero(m[1:] != m[:-1])
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2])]


def ballistic_fit(com: np.ndarray, fps: float = sk.FPS) -> np.ndarray:
    """Per-frame distances ``(n,)`` of a centre-of-mass path ``com (n,3)`` (MuJoCo coords, z up) from
    the free-fall parabola that fits it best (least squares: free start point and velocity, vertical
    acceleration -g, no horizontal acceleration). Zero for n <= 2 (two points fit any parabola)."""
    n = len(com)
    if n <= 2:
        return np.zeros(n)
    t = np.arange(n) / fps
    y = np.array(com, dtype=np.float64)
    y[:, 2] += 0.5 * GRAVITY * t * t  # free fall adds -g t^2 / 2: what is left must be linear in t
    tc = t - t.mean()
    yc = y - y.mean(axis=0)
    slope = (tc @ yc) / (tc @ tc)
    return np.linalg.norm(yc - tc[:, None] * slope, axis=-1)


def flight_terms(com: np.ndarray, low: np.ndarray, cal: Calibration, fps: float = sk.FPS,
                 supported: np.ndarray | None = None) -> dict:
    """The ballistic test of the reference's airborne intervals (MuJoCo coords).

    ``com (T,3)``: the reference's centre of mass; ``low (T,)``: the height of its lowest body point;
    ``supported (T,)``: frames held by something other than the floor (a scene piece near the
    reference or touching the simulated body). A frame is airborne when ``low > airborne_height`` and
    it is not supported; over each run of airborne frames the centre of mass must be in free fall.
    ``flight`` = the largest RMS distance from free fall over the runs (m)."""
    air = low > cal.airborne_height
    if supported is not None:
        air &= ~np.asarray(supported, dtype=bool)
    err = np.zeros(len(low))
    intervals = []
    for s, e in runs(air):
        d = ballistic_fit(com[s:e], fps)
        err[s:e] = d
        intervals.append((s, e, float(np.sqrt(np.mean(d * d)))))
    worst = max(intervals, key=lambda iv: iv[2], default=(0, 0, 0.0))
    return {"flight": worst[2], "intervals": intervals, "airborne": air, "ballistic_error": err,
            "longest_flight_s": max((e - s for s, e, _ in intervals), default=0) / fps}


def centre_and_lowest(P: np.ndarray, sole_depth: np.ndarray, humanoid_low: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Centre of mass ``(T,3)`` of joints ``P (T,22,3)`` (MuJoCo coords) and the height ``(T,)`` of the
    lowest body point, for the flight test (``humanoid_low``: the retargeted humanoid's, unsmoothed).

    The centre of mass comes from the joints themselves; the lowest point is the lower of two
    readings: the retargeted humanoid's (box soles, other joints less ``LIMB_DEPTH``) and the joints'
    own (heels ``sole_depth`` below the ankles, toes at their joints). Neither alone will do: on a
    jittery motion retargeting's unwrapped, clipped hinge angles can fold the humanoid's legs up while
    the joints stand on the floor, and in some sources the toe joint stands 2-5 cm above the floor
    where the humanoid's sole lies on it."""
    com = np.einsum("j,tjd->td", _COM_W, 0.5 * (P[:, _COM_A] + P[:, _COM_B]))
    depth = np.full(sk.NUM_JOINTS, LIMB_DEPTH)
    depth[[10, 11]] = 0.0
    depth[[7, 8]] = sole_depth
    return com, np.minimum((P[..., 2] - depth).min(axis=1), humanoid_low)


def geometric_terms(ret: Retargeted, cal: Calibration, fps: float = sk.FPS) -> dict:
    """PhysDiff-style penetration / floating / skating and balance of a retargeted reference (MuJoCo
    coords).

    Heights use the box soles of the feet and the other joints less ``LIMB_DEPTH``."""
    P = ret.positions
    feet, pts = _feet_and_points(ret)
    sole_z = feet[..., 2].min(axis=2)  # (T, 2)
    # Heights of every point are smoothed over 5 frames before the minimum is taken: the minimum of
    # many noisy points is biased low, which would read a jittery motion as a penetrating one.
    low = moving_average(pts, min(5, len(P))).min(axis=1)
    depth = np.clip(-low, 0.0, None)
    height = np.clip(low, 0.0, None)
    # Skating: speed of each foot's centre (ankle-toe midpoint) while its sole is near the floor,
    # on 3-frame moving averages so that jitter reads less as sliding.
    centre = 0.5 * (P[:, [7, 8], :2] + P[:, [10, 11], :2])  # (T, 2, 2)
    T = len(P)
    smooth = moving_average(centre, min(3, T))
    vel = np.gradient(smooth, 1.0 / fps, axis=0) if T > 1 else np.zeros_like(smooth)
    speed = np.linalg.norm(vel, axis=-1)  # (T, 2)
    # Per frame, the slowest of the feet near the floor: in natural motion one foot is planted
    # whenever any is low (swing feet skim the floor fast), so only sliding keeps this high. The
    # lower quartile over frames ignores the short stances of running blurred by the smoothing.
    contact = sole_z < cal.contact_height
    any_low = contact.any(axis=1)
    slowest = np.where(contact, speed, np.inf).min(axis=1)[any_low]
    skate = float(np.percentile(slowest, 25)) if slowest.size >= 5 else 0.0
    # Balance (a kinematic stand-in for the inverse-dynamics root residual): the zero-moment point of
    # the reference's centre of mass must lie in the support area of the body on the floor; outside,
    # only an external torque m g d could hold the body (a lean, an impossible stance). The support
    # is every part on the floor, not only the soles: a body lying, sitting, kneeling or on its hands
    # rests there (with the soles only, every real "lies down" clip failed this term).
    com = np.einsum("j,tjd->td", _COM_W, 0.5 * (P[:, _COM_A] + P[:, _COM_B]))
    com_s = moving_average(com, min(5, T))
    if T > 2:
        acc = np.gradient(np.gradient(com_s, 1.0 / fps, axis=0), 1.0 / fps, axis=0)
    else:
        acc = np.zeros_like(com_s)
    zmp = com_s[:, :2] - com_s[:, 2:3] / 9.81 * acc[:, :2]
    # A part is on the floor when the surface of its segment (the joint less the segment's radius)
    # is within contact height: generous for the torso on purpose (penetration and floating use the
    # smaller LIMB_DEPTH, since a radius too large there would read as sinking).
    support = np.concatenate([feet[..., :2].reshape(T, 8, 2), P[:, _OTHER_JOINTS, :2]], axis=1)  # (T, K, 2)
    on = np.concatenate([feet[..., 2].reshape(T, 8), P[:, _OTHER_JOINTS, 2] - _OTHER_DEPTH], axis=1) \
        < cal.contact_height  # (T, K)
    balance = np.zeros(T)
    lo = np.where(on[..., None], support, np.inf).min(axis=1) - 0.02
    hi = np.where(on[..., None], support, -np.inf).max(axis=1) + 0.02
    has = on.any(axis=1)
    outside = np.linalg.norm(np.maximum(lo - zmp, 0.0) + np.maximum(zmp - hi, 0.0), axis=-1)
    balance[has] = outside[has]
    bal = float(np.median(balance[has])) * TOTAL_MASS * 9.81 if has.sum() >= 5 else 0.0
    return {
        "penetration": float(depth.mean()), "floating": float(height.mean()), "skating": skate,
        "balance_torque": bal,
        "per_frame": {"lowest_point": low, "lowest_point_raw": pts.min(axis=1), "foot_speed": speed,
                      "foot_contact": contact},
    }


def _near_scene(pieces, joints: np.ndarray, height: float) -> np.ndarray | None:
    """Frames ``(T,)`` in which a joint of ``joints (T,22,3)`` (motion coords) is within ``height`` of
    a scene piece's surface (pieces with ``surface_distance``), or None without such pieces."""
    fns = [p.surface_distance for p in pieces if hasattr(p, "surface_distance")]
    if not fns:
        return None
    return np.any([fn(joints).min(axis=1) - LIMB_DEPTH < height for fn in fns], axis=0)


class SimulationCheck:
    """Physics check of motions ``(N,T,22,3)`` (motion coords) for a scene.

    ``scene``: None (floor), a piece / :class:`Scene` for every motion, or a list with one entry per
    motion. ``calibration``: a :class:`Calibration`, a path, or None for the shipped one.
    ``record_qpos``: also keep the simulated body's per-frame qpos in ``diagnostics["qpos"]`` ``(T, nq)``
    (what :mod:`mic_sim.sim.render` draws; off by default, it costs memory).
    After a call, ``timing`` holds its wall seconds per part (retarget, prepare, rollout, evaluate).
    """

    def __init__(self, scene=None, calibration=None, config: HumanoidConfig | None = None,
                 nthread: int = 2, fps: float = sk.FPS, feedforward: bool = False, record_qpos: bool = False):
        self.scene = scene
        self.record_qpos = record_qpos
        self.feedforward = feedforward
        if isinstance(calibration, Calibration):
            self.calibration = calibration
        else:
            self.calibration = Calibration.load(calibration)
        cal = self.calibration
        base = config or HumanoidConfig()
        self.config = HumanoidConfig(**{**asdict(base), "residual_force_bound": cal.residual_force_bound,
                                        "residual_torque_bound": cal.residual_torque_bound})
        self.nthread = nthread
        self.fps = float(fps)
        sub = 1.0 / (self.fps * self.config.timestep)
        if abs(sub - round(sub)) > 1e-6:
            raise ValueError("timestep must divide the frame period")
        self.substeps = int(round(sub))
        self.timing: dict[str, float] = {}

    def check(self, joints, lengths=None) -> list[SimResult]:
        """Same as calling the check."""
        return self(joints, lengths)

    # -- models -------------------------------------------------------------------------------
    def _model_for(self, scene) -> HumanoidModel:
        key = (self.config, tuple(pieces_of(scene)))
        if key not in _MODEL_CACHE:
            spec = build_spec(self.config)
            geoms: list[str] = []
            obj = None
            for piece in key[1]:
                geoms += list(piece.add_to_spec(spec))
                if isinstance(piece, CarriedObject):
                    obj = f"pos_{piece.name}"
            if len(_MODEL_CACHE) > 64:  # scenes vary per sample; keep the cache bounded
                _MODEL_CACHE.clear()
            _MODEL_CACHE[key] = compile_model(spec, self.config, tuple(geoms), obj)
        return _MODEL_CACHE[key]

    # -- public -------------------------------------------------------------------------------
    def __call__(self, joints, lengths=None) -> list[SimResult]:
        try:
            arr = np.asarray(joints, dtype=np.float64)
        except (TypeError, ValueError) as err:
            return [_invalid(f"joints are not numbers ({err}); expected an array (N,T,22,3) or (T,22,3)")]
        if arr.ndim == 3:
            arr = arr[None]
        if arr.ndim != 4:
            return [_invalid(f"joints of shape {arr.shape}; expected (N,T,22,3) or (T,22,3)")]
        N, T = arr.shape[:2]
        if arr.shape[2:] != (sk.NUM_JOINTS, 3):
            return [_invalid(f"joints of shape {arr.shape}; expected 22 joints x 3 coordinates per frame")
                    for _ in range(N)]
        if lengths is None:
            lens = np.full(N, T, dtype=np.int64)
        else:
            lens = np.asarray(lengths).astype(np.int64).reshape(-1)
            if lens.shape != (N,):
                return [_invalid(f"{lens.size} lengths for {N} motions; expected one length per motion")
                        for _ in range(N)]
        scenes = self.scene if isinstance(self.scene, list) else [self.scene] * N
        if len(scenes) != N:
            raise ValueError(f"{len(scenes)} scenes for {N} motions")

        results: list[SimResult | None] = [None] * N
        items = []
        for i in range(N):
            L = int(lens[i])
            if L < 2 or L > T:
                results[i] = _invalid(f"needs at least 2 frames, got {L}" if L < 2 else
                                      f"length {L} is more than the {T} frames given")
                continue
            x = arr[i, :L]
            if not np.all(np.isfinite(x)):
                f = int(np.argwhere(~np.isfinite(x))[0, 0])
                results[i] = _invalid(f"NaN or Inf in the joints (first at frame {f}); every coordinate "
                                      "must be a finite number")
                continue
            if np.abs(x).max() > 1e3:
                results[i] = _invalid(f"joint coordinates up to {np.abs(x).max():.3g}; expected metres")
                continue
            scene = scenes[i]
            if scene is not None:
                scene = (scene if isinstance(scene, Scene) else Scene(pieces_of(scene))).resolve(x)
            items.append((i, x, scene))
        # Motions share one compiled model (and one batched rollout) when their scenes differ only in
        # where rigid static pieces stand (the HSI-2 bar is placed per motion): those poses are set
        # per world below, so MIC's candidates do not each compile a model and roll out alone.
        self.timing = dict.fromkeys(("retarget", "prepare", "rollout", "evaluate"), 0.0)
        groups: dict = {}
        for i, x, scene in items:
            pieces = tuple(pieces_of(scene))
            groups.setdefault(tuple(canonical(p) for p in pieces), []).append((i, x, pieces))
        for key, members in groups.items():
            hm = self._model_for(Scene(key) if key else None)
            for i, res in self._run_group(hm, key, members):
                results[i] = res
        return results  # type: ignore[return-value]

    def _clock(self, part: str, t0: float) -> float:
        now = time.perf_counter()
        self.timing[part] += now - t0
        return now

    # -- the batched rollout ----------------------------------------------------------------------
    def _run_group(self, hm: HumanoidModel, pieces: tuple, members: list):
        t0 = time.perf_counter()
        rets = self._retarget([x for _, x, _ in members], hm.joint_range)
        t0 = self._clock("retarget", t0)
        prep = self._prepare(hm, pieces, members, rets)
        t0 = self._clock("prepare", t0)
        batch, nstep, control, control_spec, obj = prep
        m = hm.model
        out = {
            "sensordata": np.full((len(rets), nstep, m.nsensordata), np.nan),
            mujoco.mjtState.mjSTATE_TIME: np.full((len(rets), nstep, 1), np.nan),
            "actuator_force": np.full((len(rets), nstep, m.nactuator), np.nan),
        }
        record = ("sensordata", mujoco.mjtState.mjSTATE_TIME, "actuator_force")
        q0 = None
        if self.record_qpos:
            q0 = np.array(batch.bind("qpos"))
            out["qpos"] = np.full((len(rets), nstep, m.nq), np.nan)
            record += ("qpos",)
        failed = set()
        try:
            batch.rollout(nstep, control, control_spec=control_spec, record=record, out=out)
        except mujoco.batch.SimulationError as err:
            failed = {int(i) for i in err.ids}
        t0 = self._clock("rollout", t0)
        sd, tm = out["sensordata"], out[mujoco.mjtState.mjSTATE_TIME][..., 0]
        # Joint servos at their torque limit (jitter drives them there; natural motion rarely does).
        limit = m.actuator_forcerange[hm.joint_actuators, 1]
        jsat = (np.abs(out["actuator_force"][..., hm.joint_actuators]) >= 0.98 * limit).mean(axis=-1)

        area_pieces = [p for p in pieces if isinstance(p, Area)]
        for b, ((i, x, _), r) in enumerate(zip(members, rets)):
            res = self._evaluate(hm, r, x, sd[b], tm[b], jsat[b], b in failed, area_pieces, obj,
                                 members[b][2])
            if q0 is not None:
                idx = np.arange(1, len(x)) * self.substeps - 1
                res.diagnostics["qpos"] = np.concatenate([q0[b][None], out["qpos"][b][idx]])
            t0 = self._clock("evaluate", t0)
            yield i, res

    def _retarget(self, motions: list, joint_range: np.ndarray) -> list[Retargeted]:
        """:func:`retarget_many` in ``nthread`` interleaved chunks on a thread pool: the compiled
        kernels (and numpy's array operations) release the GIL, so the chunks overlap; small batches
        stay serial."""
        chunks = min(self.nthread, len(motions) // 4)
        if chunks < 2:
            return retarget_many(motions, joint_range)
        parts = [list(range(c, len(motions), chunks)) for c in range(chunks)]
        done = list(_pool(chunks).map(lambda idx: retarget_many([motions[i] for i in idx], joint_range),
                                      parts))
        out: list = [None] * len(motions)
        for idx, rets in zip(parts, done):
            for i, r in zip(idx, rets):
                out[i] = r
        return out

    def _prepare(self, hm: HumanoidModel, pieces: tuple, members: list, rets: list[Retargeted]):
        """The batch (initial state, per-world shapes and scene poses) and the per-step controls of
        one group: ``(batch, nstep, control, control_spec, carried object or None)``."""
        m = hm.model
        fps, k = self.fps, self.substeps
        n = len(members)
        Ls = [len(x) for _, x, _ in members]
        Tm = max(Ls)
        nstep = (Tm - 1) * k
        nh = hm.hinge_qpos.size

        # Reference arrays, padded by holding the last frame (zero velocity beyond it).
        ang = np.zeros((n, Tm, nh))
        rpos = np.zeros((n, Tm, 3))
        rquat = np.zeros((n, Tm, 4))
        rrot = np.zeros((n, Tm, 3, 3))
        for b, (r, L) in enumerate(zip(rets, Ls)):
            ang[b, :L], ang[b, L:] = r.angles.reshape(L, nh), r.angles[-1].reshape(nh)
            rpos[b, :L], rpos[b, L:] = r.root_pos, r.root_pos[-1]
            rquat[b, :L], rquat[b, L:] = r.root_quat, r.root_quat[-1]
            rrot[b, :L], rrot[b, L:] = r.rotations[:, 0], r.rotations[-1, 0]
        angv, rvel, romg = np.zeros_like(ang), np.zeros_like(rpos), np.zeros_like(rpos)
        for L in sorted(set(Ls)):  # finite differences over each motion's own frames, by length
            g = [b for b, Lb in enumerate(Ls) if Lb == L]
            angv[g, :L] = np.gradient(ang[g, :L], 1.0 / fps, axis=1)
            rvel[g, :L] = np.gradient(rpos[g, :L], 1.0 / fps, axis=1)
            romg[g, :L] = _angular_velocity(rrot[g, :L], fps)

        # Velocity setpoints are bounded: finite differences of a jittery reference would otherwise
        # kick light segments hard enough to blow the simulation up (a human never exceeds these).
        np.clip(angv, -VEL_LIMITS[0], VEL_LIMITS[0], out=angv)
        np.clip(rvel, -VEL_LIMITS[1], VEL_LIMITS[1], out=rvel)
        np.clip(romg, -VEL_LIMITS[2], VEL_LIMITS[2], out=romg)

        # One control array, written column block by column block (strided views, no concatenation):
        # [actuator ctrl | equality active | mocap pos | mocap quat], MuJoCo's control_spec order.
        obj = next((p for p in pieces if isinstance(p, CarriedObject)), None)
        spec_bits = [mujoco.mjtState.mjSTATE_CTRL]
        if m.neq:
            spec_bits.append(mujoco.mjtState.mjSTATE_EQ_ACTIVE)
        spec_bits += [mujoco.mjtState.mjSTATE_MOCAP_POS, mujoco.mjtState.mjSTATE_MOCAP_QUAT]
        width = m.nu + m.neq + 7
        control = np.zeros((n, nstep, width))
        ctrl = control[..., :m.nu]
        jc = hm.joint_ctrl.ravel()
        _upsample_into(ctrl, jc, ang, k)
        _upsample_into(ctrl, jc + 1, angv, k)
        if self.feedforward:
            ff = self._feedforward(hm, rets, Ls, Tm, ang, angv, rpos, rquat, rvel, romg)
            _upsample_into(ctrl, jc + 2, ff, k)
        m_pos = control[..., m.nu + m.neq:m.nu + m.neq + 3]
        m_quat = control[..., m.nu + m.neq + 3:]
        _upsample(rpos, k, out=m_pos)
        q = _upsample(rquat, k)
        q /= np.linalg.norm(q, axis=-1, keepdims=True)
        m_quat[:] = q
        Rref = _quat_to_mat(q)  # (n, nstep, 3, 3)
        rc = hm.residual_ctrl
        ctrl[..., _columns(rc[:3] + 1)] = np.einsum("nsji,nsj->nsi", Rref, _upsample(rvel, k))
        ctrl[..., _columns(rc[3:] + 1)] = np.einsum("nsji,nsj->nsi", Rref, _upsample(romg, k))
        if m.neq and obj is not None:
            eq = control[..., m.nu:m.nu + m.neq]
            hand0 = np.asarray(obj.p0)
            for b, r in enumerate(rets):
                hand = to_motion(r.positions[:, sk.LEFT_WRIST])
                near = np.nonzero(np.linalg.norm(hand - hand0, axis=-1) <= obj.reach)[0]
                if near.size:
                    eq[b, max(int(near[0]) * k - 1, 0):, 0] = 1.0
        control_spec = 0
        for bit in spec_bits:
            control_spec |= int(bit)

        batch = mujoco.batch.Batch(m, n, nthread=self.nthread)
        batch.reset()
        qpos0 = np.stack([assemble_qpos(r, hm.hinge_qpos, m.nq, m.qpos0)[0] for r in rets])
        # Start no deeper than the floor: an initial penetration would explode the soft contacts.
        for b, r in enumerate(rets):
            qpos0[b, 2] += max(0.0, -first_frame_lowest_point(r))
        qvel0 = np.zeros((n, m.nv))
        qvel0[:, 0:3] = rvel[:, 0]
        # free joint: body-frame angular velocity
        qvel0[:, 3:6] = np.einsum("nji,nj->ni", rrot[:, 0], romg[:, 0])
        qvel0[:, 6:] = 0.0
        qvel0[:, hm.hinge_dof.ravel()] = angv[:, 0]
        batch.bind("qpos")[:] = qpos0
        batch.bind("qvel")[:] = qvel0
        batch.bind("mocap_pos")[:, 0] = rpos[:, 0]
        batch.bind("mocap_quat")[:, 0] = rquat[:, 0]
        body_pos = batch.expand("body_pos")
        site_pos = batch.expand("site_pos")
        names = sk.JOINT_NAMES
        for j in BODY_JOINTS[1:]:
            bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, names[j])
            body_pos[:, bid] = np.stack([r.offsets[j] for r in rets])
        for j in LEAF_JOINTS:
            sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"s_{names[j]}")
            site_pos[:, sid] = np.stack([r.offsets[j] for r in rets])
        # The foot boxes follow each motion's foot pitch (bounding volumes too, for the broadphase).
        geom_pos, geom_size = batch.expand("geom_pos"), batch.expand("geom_size")
        rbound, aabb = batch.expand("geom_rbound"), batch.expand("geom_aabb")
        for k, (side, toe) in enumerate((("l", 10), ("r", 11))):
            gid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"g_foot_{side}")
            for b, r in enumerate(rets):
                geom_pos[b, gid], geom_size[b, gid] = foot_box(r.offsets[toe], r.sole_depth[k])
                rbound[b, gid] = np.linalg.norm(geom_size[b, gid])
                aabb[b, gid] = np.concatenate([np.zeros(3), geom_size[b, gid]])

        self._place_pieces(batch, m, [own for _, _, own in members], body_pos)
        return batch, nstep, control, control_spec, obj

    @staticmethod
    def _place_pieces(batch, m, scenes: list[tuple], body_pos: np.ndarray) -> None:
        """Per-world pose of every placeable scene body (``placements()``: bars, walls).
        ``body_pos``: the batch's already expanded (live) per-world body positions."""
        body_quat = None
        for b, pieces in enumerate(scenes):
            for piece in pieces:
                fn = getattr(piece, "placements", None)
                for name, (pos, quat) in (fn() if fn is not None else {}).items():
                    if body_quat is None:
                        body_quat = batch.expand("body_quat")
                    bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
                    body_pos[b, bid], body_quat[b, bid] = pos, quat

    def _feedforward(self, hm, rets, Ls, Tm, ang, angv, rpos, rquat, rvel, romg) -> np.ndarray:
        """Joint torques ``(n, Tm, 48)`` of floating-body inverse dynamics of each reference.

        ``mj_inverse`` with contacts off: exact for a swinging limb (whose dynamics do not involve
        the floor), while a stance leg's ground support is left to the PD + integral servo."""
        m = hm.model
        fps = self.fps
        mi = copy.copy(m)
        mi.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        d = mujoco.MjData(mi)
        names = sk.JOINT_NAMES
        bids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, names[j]) for j in BODY_JOINTS[1:]]
        out = np.zeros((len(rets), Tm, hm.hinge_qpos.size))
        dof = hm.hinge_dof.ravel()
        for b, (r, L) in enumerate(zip(rets, Ls)):
            for bid, j in zip(bids, BODY_JOINTS[1:]):
                mi.body_pos[bid] = r.offsets[j]
            qpos = assemble_qpos(r, hm.hinge_qpos, m.nq, m.qpos0)
            qvel = np.zeros((L, m.nv))
            qvel[:, 0:3] = rvel[b, :L]
            qvel[:, 3:6] = np.einsum("tji,tj->ti", r.rotations[:, 0], romg[b, :L])
            qvel[:, dof] = angv[b, :L]
            qacc = np.gradient(qvel, 1.0 / fps, axis=0)
            for t in range(L):
                d.qpos[:], d.qvel[:], d.qacc[:] = qpos[t], qvel[t], qacc[t]
                mujoco.mj_inverse(mi, d)
                out[b, t] = d.qfrc_inverse[dof]
            out[b, L:] = 0.0
        return out

    def _evaluate(self, hm, r, x, sd, tm, jsat, failed, areas, obj, pieces=()) -> SimResult:
        """The verdict on one motion: ``r`` its retargeted reference, ``x (L,22,3)`` its joints (motion
        coords), ``sd`` / ``tm`` its recorded sensors / times, ``pieces`` its own (placed) scene."""
        cal, k, dt = self.calibration, self.substeps, self.config.timestep
        L = len(x)
        ns = (L - 1) * k
        idx = np.arange(1, L) * k - 1  # the record after the step that ends at frame f
        sdv = sd[:ns]
        diag: dict = {}
        diverged = failed or not np.all(np.isfinite(sdv)) or not np.isfinite(tm[ns - 1]) \
            or abs(tm[ns - 1] - ns * dt) > 0.5 * dt
        sim = np.concatenate([r.positions[:1], sd[idx, hm.sensor_joints].reshape(L - 1, 22, 3)])
        tracked = to_motion(sim).astype(np.float32)
        if diverged:
            diag["stats"] = {}
            return SimResult(False, "diverged", float("inf"), diag, tracked)
        err = np.linalg.norm(sim - r.positions, axis=-1).mean(axis=1)
        res = sdv[:, hm.sensor_residual].reshape(L - 1, k, 6)
        f_step = np.linalg.norm(res[..., :3], axis=-1) / hm.weight
        t_step = np.linalg.norm(res[..., 3:], axis=-1)
        f_frame = np.concatenate([[0.0], f_step.mean(axis=1)])
        t_frame = np.concatenate([[0.0], t_step.mean(axis=1)])
        bounds = np.array([cal.residual_force_bound * hm.weight] * 3 + [cal.residual_torque_bound] * 3)
        saturated = (np.abs(res) >= 0.98 * bounds).any(axis=-1)
        floor = sdv[:, hm.sensor_floor]
        contacts = np.concatenate([[0.0], floor[idx, 0]])
        # Support other than the floor, for the flight test: the simulated body touching a scene piece,
        # or the reference near one.
        supported = np.zeros(L, dtype=bool)
        for sl in hm.scene_sensors.values():
            supported[1:] |= sdv[idx, sl.start] > 0
        near = _near_scene(pieces, x, cal.airborne_height)
        if near is not None:
            supported |= near
        geo = geometric_terms(r, cal, self.fps)
        com, low = centre_and_lowest(to_mujoco(x), r.sole_depth, geo["per_frame"]["lowest_point_raw"])
        fl = flight_terms(com, low, cal, self.fps,
                          supported if supported.any() else None)
        air = fl["airborne"]
        long_air = np.zeros(L, dtype=bool)
        for s, e, _ in fl["intervals"]:
            long_air[s:e] = e - s >= 3
        stats = {
            "max_body_error": float(err.max()),
            "mean_body_error": float(err.mean()),
            "residual_force_p95": float(np.percentile(f_frame[1:], 95)),
            "residual_torque_p95": float(np.percentile(t_frame[1:], 95)),
            "residual_saturation": float(saturated.mean()),
            "joint_saturation": float(np.nan_to_num(jsat[:ns]).mean()),
            "penetration": geo["penetration"],
            "floating": geo["floating"],
            "skating": geo["skating"],
            "flight": fl["flight"],
            "longest_flight_s": fl["longest_flight_s"],
            # a diagnostic: no external force may act on a body in the air
            "airborne_residual_force": float(f_frame[long_air].mean()) if long_air.any() else 0.0,
            "balance_torque": geo["balance_torque"],
            "max_range_violation": float(r.range_violation.max()),
        }
        ratios = {
            "fell": stats["max_body_error"] / cal.fell_error,
            "residual-exceeded": max(stats["residual_force_p95"] / cal.residual_force,
                                     stats["residual_torque_p95"] / cal.residual_torque,
                                     stats["balance_torque"] / cal.balance_torque,
                                     stats["joint_saturation"] / cal.joint_saturation,
                                     stats["residual_saturation"] / cal.residual_saturation),
            "penetration": stats["penetration"] / cal.penetration,
            "floating": stats["floating"] / cal.floating,
            "skating": stats["skating"] / cal.skating,
            "flight": stats["flight"] / cal.flight,
        }
        bad_flight = [(s, e) for s, e, rms in fl["intervals"] if rms >= cal.flight]
        diag.update({
            "tracking_error": err.astype(np.float32),
            "residual_force": f_frame.astype(np.float32),
            "residual_torque": t_frame.astype(np.float32),
            "contacts": contacts.astype(np.float32),
            "lowest_point": geo["per_frame"]["lowest_point"].astype(np.float32),
            "airborne": air.astype(np.float32),
            "ballistic_error": fl["ballistic_error"].astype(np.float32),
            # [start, end, RMS distance from free fall (m)] of every airborne interval
            "flight_intervals": [[s, e, rms] for s, e, rms in fl["intervals"]],
            # the frames of the intervals that fail the flight test
            "flight_frames": np.concatenate([np.arange(s, e) for s, e in bad_flight]).astype(np.int32)
            if bad_flight else np.zeros(0, dtype=np.int32),
            "stats": stats,
            "ratios": ratios,
        })
        score = max(ratios.values())
        reason = "ok"
        # Discrete failures first: they say what a task's scene did to the motion.
        for g, sl in hm.scene_sensors.items():
            found, dist = sdv[:, sl][:, 0], sdv[:, sl][:, 1]
            depth = np.where(found > 0, -dist, 0.0)
            diag[f"penetration:{g}"] = np.concatenate([[0.0], depth[idx]]).astype(np.float32)
            if depth.max() > cal.collision_depth:
                stats[f"collision_depth:{g}"] = float(depth.max())
                # Mean depth over frames / threshold: a diagnostic, not part of the score (the body
                # is stopped by the piece, so depth saturates at about 1 cm and does not grade how far
                # the reference goes through it; tried as a score term for HSI-2, it did not help).
                stats[f"collision_extent:{g}"] = float(depth[idx].mean() / cal.collision_depth)
                if reason == "ok":
                    reason = f"collision:{g}"
        if reason == "ok" and areas:
            pts = tracked[:, [0, 7, 8, 10, 11]]
            if any(a.outside(pts).any() for a in areas):
                reason = "left-area"
        if reason == "ok" and score >= 1.0:
            # A failing kinematic term names the failure unless a physics term is far more violated
            # (it says what is wrong; physics says that something is): e.g. a dragged body both skates
            # and needs residual force, a jittery one needs saturated servos and dips into the floor.
            # Both floating and flight failing: a body in the air for most of its frames is floating,
            # one in the air for a part of the motion is in flight.
            named = list(REASON_ORDER)
            if ratios["floating"] >= 1.0 and ratios["flight"] >= 1.0:
                named.remove("flight" if air.mean() > 0.5 else "floating")
            geo = max((t for t in GEOMETRIC_TERMS if t in named), key=lambda t: ratios[t])
            phys = max(PHYSICS_TERMS, key=lambda t: ratios[t])
            reason = geo if ratios[geo] >= 1.0 and ratios[geo] >= 0.5 * ratios[phys] else \
                max(named, key=lambda t: ratios[t])
        if obj is not None and hm.object_sensor is not None:
            opos = to_motion(sd[idx, hm.object_sensor])
            diag["object_pos"] = np.concatenate([[np.asarray(obj.p0)], opos]).astype(np.float32)
            miss = float(np.linalg.norm(opos[-1] - np.asarray(obj.p1)))
            stats["delivery_error"] = miss
            if reason == "ok" and miss > obj.tolerance:
                reason = "not-delivered"
        if reason != "ok":
            score = max(score, 1.0)
        return SimResult(reason == "ok", reason, float(score), diag, tracked)
