"""Our own MJCF humanoid on the canonical 22-joint skeleton, built with ``mujoco.MjSpec``.

One body per skeleton joint that has children (17 bodies); the leaf joints (toes, head, wrists) are
sites in their parent body. Every non-root body has a hinge triplet (3 rotational dofs) whose middle
axis is the bone's own axis, so the Euler decomposition meets gimbal lock only at a 90-degree bone
twist, which the swing-based retarget never asks for. Capsule limbs, box feet, sphere head and hands,
70 kg split by anthropometric segment fractions (de Leva 1996). No SMPL-derived geometry.

Actuation (all entering as per-step controls of one ``rollout`` call):
- a ``pid`` servo per hinge with inputs "pos vel ff" (kp / kv from PHC's gains), force-limited;
- a bounded 6-DoF root residual ("hand of god"): six ``pid`` servos ("pos vel") on a pelvis site,
  measured in the frame of a mocap ``refsite`` that carries the reference root pose; their forces are
  read back through ``actuatorfrc`` sensors, and their ``forcerange`` is the bound.

All coordinates here are MuJoCo's (z up, x forward, y left); see :mod:`mic_sim.sim.frames`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from mic_sim.motion import skeleton as sk
from mic_sim.sim.frames import to_mujoco

BODY_JOINTS: tuple[int, ...] = (0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 12, 13, 14, 16, 17, 18, 19)
LEAF_JOINTS: tuple[int, ...] = (10, 11, 15, 20, 21)
# The one child of each single-child body (its bone sets the body's swing).
SINGLE_CHILD = {1: 4, 2: 5, 3: 6, 4: 7, 5: 8, 6: 9, 7: 10, 8: 11, 12: 15, 13: 16, 14: 17,
                16: 18, 17: 19, 18: 20, 19: 21}
# Bodies whose rigid frame is fixed by several children: pelvis (hips, spine1), spine3 (neck, collars).
MULTI_CHILD = {0: (1, 2, 3), 9: (12, 13, 14)}
SHAPE_JOINTS: tuple[int, ...] = (1, 2, 3, 12, 13, 14)  # their offsets are fitted per motion
HINGE_BODIES: tuple[int, ...] = BODY_JOINTS[1:]

# Hinge order per body (intrinsic, as MuJoCo composes the joints of one body); the middle axis is the
# bone axis. Lower-case letters are body-frame axes in MuJoCo coordinates.
AXIS_ORDER = {j: "xzy" for j in HINGE_BODIES}
AXIS_ORDER.update({7: "yxz", 8: "yxz", 13: "xyz", 14: "xyz"})

_D = np.pi / 180.0
# Joint ranges (degrees) per axis letter; generous, anatomically oriented. In MuJoCo coordinates a
# positive rotation about y swings a downward bone backwards, about x towards +y (the body's left).
_RANGES = {
    "hip": {"x": (-80, 80), "z": (-80, 80), "y": (-180, 80)},
    "knee": {"x": (-45, 45), "z": (-60, 60), "y": (-15, 170)},
    "ankle": {"y": (-80, 80), "x": (-60, 60), "z": (-70, 70)},
    "spine": {"x": (-70, 70), "z": (-70, 70), "y": (-80, 80)},
    "neck": {"x": (-80, 80), "z": (-90, 90), "y": (-90, 90)},
    "collar": {"x": (-60, 60), "y": (-60, 60), "z": (-60, 60)},
    "shoulder": {"x": (-179, 179), "z": (-120, 120), "y": (-179, 179)},
    "elbow": {"x": (-80, 80), "z": (-150, 150), "y": (-170, 20)},
}
_GROUP = {1: "hip", 2: "hip", 4: "knee", 5: "knee", 7: "ankle", 8: "ankle", 3: "spine", 6: "spine",
          9: "spine", 12: "neck", 13: "collar", 14: "collar", 16: "shoulder", 17: "shoulder",
          18: "elbow", 19: "elbow"}
# PHC / ProtoMotions SMPL gains (kp; kd = kp / 10) and torque limits (Nm).
_GAINS = {"hip": (800, 500), "knee": (800, 500), "ankle": (800, 500), "spine": (1000, 500),
          "neck": (500, 250), "collar": (500, 300), "shoulder": (500, 300), "elbow": (500, 150)}

# Capsule / sphere radii (m) of the segments' geoms.
SEGMENT_RADIUS = {"pelvis": 0.095, "spine1": 0.085, "spine2": 0.09, "chest": 0.11, "collar": 0.045,
                  "neck": 0.045, "head": 0.1, "upper_arm": 0.048, "forearm": 0.04, "hand": 0.045,
                  "thigh": 0.07, "shank": 0.05}
# Depth of the body surface below each joint when that part rests on the floor: the radius of the
# segment the joint sits in (hips in the thighs, knees in the shanks, wrists in the hands, ...).
# The feet are boxes (``foot_box``); their entries are unused.
JOINT_SURFACE_DEPTH = np.array([SEGMENT_RADIUS[s] for s in (
    "pelvis", "thigh", "thigh", "spine1", "shank", "shank", "spine2", "shank", "shank", "chest",
    "shank", "shank", "neck", "collar", "collar", "head", "upper_arm", "upper_arm", "forearm", "forearm",
    "hand", "hand")])

TOTAL_MASS = 70.0
# de Leva (1996) segment mass fractions, split over our geoms; they sum to 1.
MASS_FRACTION = {"pelvis": 0.142, "spine1": 0.070, "spine2": 0.069, "chest": 0.196, "collar": 0.010,
                 "neck": 0.020, "head": 0.061, "upper_arm": 0.028, "forearm": 0.016, "hand": 0.006,
                 "thigh": 0.100, "shank": 0.0465, "foot": 0.0145}

# Anatomical rest directions (motion coordinates) of the single-child bones; they differ from
# RAW_OFFSETS for the head (up, not forward), the collar bones (sideways, not down) and the toes
# (forward and down to the floor).
FOOT_REST_PITCH = 0.47  # rad: ankle above the toe joint by L_foot * sin(pitch) ~ 6.5 cm standing


def default_offsets() -> np.ndarray:
    """Rest offsets ``(22, 3)`` of each joint in its parent's body frame, MuJoCo coordinates, metres.

    Bone lengths are :data:`CANONICAL_BONE_LENGTHS`. The pelvis and spine3 children (``SHAPE_JOINTS``)
    get a typical human layout here; :func:`mic_sim.sim.retarget.fit_shape` refits them per motion.
    """
    lengths = sk.CANONICAL_BONE_LENGTHS
    dirs = sk.RAW_OFFSETS.copy()
    dirs[15] = (0.0, 1.0, 0.0)
    dirs[16], dirs[17] = (1.0, 0.0, 0.0), (-1.0, 0.0, 0.0)  # collar -> shoulder runs sideways
    # Typical layout (motion coordinates): hips below and beside the pelvis, spine1 up and back,
    # neck up and back, collars up and out.
    dirs[1] = (0.58, -0.80, -0.15)
    dirs[2] = (-0.58, -0.80, -0.15)
    dirs[3] = (0.0, 0.95, -0.30)
    dirs[12] = (0.0, 0.98, -0.15)
    dirs[13] = (0.55, 0.83, -0.05)
    dirs[14] = (-0.55, 0.83, -0.05)
    dirs[10] = dirs[11] = (0.0, -np.sin(FOOT_REST_PITCH), np.cos(FOOT_REST_PITCH))
    dirs /= np.maximum(np.linalg.norm(dirs, axis=1, keepdims=True), 1e-12)
    return to_mujoco(dirs * lengths[:, None])


@dataclass(frozen=True)
class HumanoidConfig:
    """Physics and controller settings of the tracking humanoid."""

    timestep: float = 0.01
    # A stiff root servo keeps the body on the reference (the non-learned joint PD cannot balance a
    # walk by itself); how much it has to push is the plausibility signal.
    residual_kp_force: float = 5000.0  # N/m
    residual_kp_torque: float = 1500.0  # Nm/rad
    residual_force_bound: float = 3.0  # per axis, in units of body weight m*g
    residual_torque_bound: float = 1000.0  # Nm per axis
    gain_scale: float = 2.0  # x PHC gains (measured: halves the deep-squat residual)
    integral_rate: float = 4.0  # ki / kp (1/s) of the joint servos: integral action removes gravity sag
    armature: float = 0.2  # kg m^2 per hinge: keeps dt = 0.01 stable on 3 cm jitter (0.1 diverges)
    joint_damping: float = 1.0
    friction: float = 1.0
    solver_iterations: int = 30
    floor_solref: tuple[float, float] = (0.05, 1.0)  # contact time constant (s) and damping ratio


@dataclass
class HumanoidModel:
    """A compiled humanoid (+ scene) and the addresses the check needs."""

    model: mujoco.MjModel
    config: HumanoidConfig
    hinge_qpos: np.ndarray  # (16, 3) qpos address of each body's hinge triplet, in AXIS_ORDER
    hinge_dof: np.ndarray  # (16, 3)
    joint_ctrl: np.ndarray  # (16, 3) ctrl address of the pos input of each hinge's pid (vel +1, ff +2)
    residual_ctrl: np.ndarray  # (6,) ctrl address of the pos input of each residual servo (vel +1)
    joint_actuators: np.ndarray  # (48,) actuator ids of the joint servos
    joint_range: np.ndarray  # (16, 3, 2) rad
    shape_body: np.ndarray  # (6,) body ids of SHAPE_JOINTS
    sensor_joints: slice  # sensordata slice of the 22 framepos sensors (66,)
    sensor_residual: slice  # (6,) residual actuator forces
    sensor_floor: slice  # (4,) floor contact: found, net force (contact frame)
    scene_sensors: dict[str, slice] = field(default_factory=dict)  # geom name -> (found, dist)
    object_sensor: slice | None = None  # framepos of a carried object
    mass: float = 0.0
    weight: float = 0.0  # m * g, N


def foot_box(toe: np.ndarray, sole_depth: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(centre, half sizes) of a foot box in its ankle body frame, given the toe offset ``toe``.

    The sole lies ``sole_depth`` below the ankle (default: at the toe joint's level, as HumanML3D puts
    the floor at the lowest foot joint), from 6 cm behind the ankle to 3 cm past the toe joint; the
    box top is 2.5 cm below the ankle.
    """
    sole = float(toe[2]) if sole_depth is None else -float(sole_depth)
    top = max(-0.025, sole + 0.02)
    x0, x1 = -0.06, float(toe[0]) + 0.03
    return (np.array([(x0 + x1) / 2, 0.0, (sole + top) / 2]),
            np.array([(x1 - x0) / 2, 0.045, max((top - sole) / 2, 0.01)]))


def sole_corners(offsets: np.ndarray, sole_depth: np.ndarray | None = None) -> np.ndarray:
    """Bottom corners ``(2, 4, 3)`` of the left / right soles in their ankle body frames: the foot
    box's heel corners and, at the front, the sole under the toe joint. The box's 3 cm past the toe
    joint stands for the toes, which bend: on a foot pointing down (kneeling, lying prone) its rigid
    tip would read as the reference sinking into the floor while the data's toe joint is above it."""
    out = np.zeros((2, 4, 3))
    for k, toe in enumerate((10, 11)):
        c, h = foot_box(offsets[toe], None if sole_depth is None else sole_depth[k])
        x = (c[0] - h[0], float(offsets[toe][0]))
        out[k] = [[x[i], c[1] + sy * h[1], c[2] - h[2]] for i in (0, 1) for sy in (-1, 1)]
    return out


def _add_geom(body, kind, mass, *, fromto=None, size=None, pos=None, name=None):
    g = body.add_geom()
    g.type = kind
    if fromto is not None:
        g.fromto = np.asarray(fromto, dtype=float)
    if size is not None:
        s = np.zeros(3)
        s[: len(size)] = size
        g.size = s
    if pos is not None:
        g.pos = np.asarray(pos, dtype=float)
    g.mass = mass * TOTAL_MASS
    g.contype, g.conaffinity = 2, 1  # touches the scene (contype 1 / conaffinity 2), never itself
    g.condim = 3
    if name:
        g.name = name
    return g


def _shrink(a, b, ra, rb):
    """Segment a->b shortened by ra at a and rb at b (capsule ends stay off the joints)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = b - a
    n = np.linalg.norm(d)
    if n < 1e-9:
        return np.concatenate([a, b])
    u = d / n
    return np.concatenate([a + u * min(ra, 0.4 * n), b - u * min(rb, 0.4 * n)])


def build_spec(config: HumanoidConfig | None = None, offsets: np.ndarray | None = None) -> mujoco.MjSpec:
    """The humanoid alone (floor included, no scene pieces) as an ``MjSpec``."""
    cfg = config or HumanoidConfig()
    off = default_offsets() if offsets is None else np.asarray(offsets, dtype=float)
    spec = mujoco.MjSpec()
    spec.modelname = "mic_sim_humanoid"
    spec.option.timestep = cfg.timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.iterations = cfg.solver_iterations
    spec.option.ls_iterations = 10
    spec.compiler.degree = False

    floor = spec.worldbody.add_geom()
    floor.name = "floor"
    floor.type = mujoco.mjtGeom.mjGEOM_PLANE
    floor.size = np.array([0.0, 0.0, 0.05])
    floor.friction = np.array([cfg.friction, 0.005, 0.0001])
    floor.contype, floor.conaffinity = 1, 2
    floor.solref = np.array(cfg.floor_solref)
    floor.priority = 1  # the floor's contact parameters win
    bodies = {}
    names = sk.JOINT_NAMES
    pelvis = spec.worldbody.add_body()
    pelvis.name = "pelvis"
    pelvis.pos = np.array([0.0, 0.0, 1.0])
    pelvis.add_freejoint().name = "root"
    bodies[0] = pelvis
    for j in BODY_JOINTS[1:]:
        parent = bodies[sk.PARENTS[j]]
        b = parent.add_body()
        b.name = names[j]
        b.pos = off[j]
        bodies[j] = b
        group = _GROUP[j]
        for axis in AXIS_ORDER[j]:
            h = b.add_joint()
            h.name = f"{names[j]}_{axis}"
            h.type = mujoco.mjtJoint.mjJNT_HINGE
            h.axis = np.eye(3)["xyz".index(axis)]
            lo, hi = _RANGES[group][axis]
            h.range = np.array([lo * _D, hi * _D])
            h.limited = mujoco.mjtLimited.mjLIMITED_TRUE
            h.armature = cfg.armature
            h.damping = np.array([cfg.joint_damping, 0.0, 0.0])

    G = mujoco.mjtGeom
    f = MASS_FRACTION
    _add_geom(pelvis, G.mjGEOM_CAPSULE, f["pelvis"], fromto=[-0.01, 0.06, -0.03, -0.01, -0.06, -0.03],
              size=[SEGMENT_RADIUS["pelvis"]], name="g_pelvis")
    _add_geom(bodies[3], G.mjGEOM_CAPSULE, f["spine1"], fromto=_shrink([0, 0, 0], off[6], 0.03, 0.01),
              size=[SEGMENT_RADIUS["spine1"]], name="g_spine1")
    _add_geom(bodies[6], G.mjGEOM_CAPSULE, f["spine2"], fromto=[0, 0, 0, 0, 0, 0.06],
              size=[SEGMENT_RADIUS["spine2"]], name="g_spine2")
    _add_geom(bodies[9], G.mjGEOM_CAPSULE, f["chest"], fromto=[-0.01, 0.08, 0.07, -0.01, -0.08, 0.07],
              size=[SEGMENT_RADIUS["chest"]], name="g_chest")
    for j, side in ((13, "l"), (14, "r")):
        tip = off[16 if j == 13 else 17]
        _add_geom(bodies[j], G.mjGEOM_CAPSULE, f["collar"], fromto=_shrink([0, 0, 0], tip, 0.02, 0.04),
                  size=[SEGMENT_RADIUS["collar"]], name=f"g_collar_{side}")
    _add_geom(bodies[12], G.mjGEOM_CAPSULE, f["neck"], fromto=_shrink([0, 0, 0], off[15], 0.0, 0.03),
              size=[SEGMENT_RADIUS["neck"]], name="g_neck")
    _add_geom(bodies[12], G.mjGEOM_SPHERE, f["head"], pos=off[15] + np.array([0.02, 0.0, 0.05]),
              size=[SEGMENT_RADIUS["head"]], name="g_head")
    for side, (sh, el, wr) in (("l", (16, 18, 20)), ("r", (17, 19, 21))):
        _add_geom(bodies[sh], G.mjGEOM_CAPSULE, f["upper_arm"],
                  fromto=_shrink([0, 0, 0], off[el], 0.03, 0.03),
                  size=[SEGMENT_RADIUS["upper_arm"]], name=f"g_upper_arm_{side}")
        _add_geom(bodies[el], G.mjGEOM_CAPSULE, f["forearm"], fromto=_shrink([0, 0, 0], off[wr], 0.03, 0.02),
                  size=[SEGMENT_RADIUS["forearm"]], name=f"g_forearm_{side}")
        u = off[wr] / max(np.linalg.norm(off[wr]), 1e-9)
        _add_geom(bodies[el], G.mjGEOM_SPHERE, f["hand"], pos=off[wr] + 0.06 * u,
                  size=[SEGMENT_RADIUS["hand"]], name=f"g_hand_{side}")
    for side, (hp, kn, an, toe) in (("l", (1, 4, 7, 10)), ("r", (2, 5, 8, 11))):
        _add_geom(bodies[hp], G.mjGEOM_CAPSULE, f["thigh"], fromto=_shrink([0, 0, 0], off[kn], 0.04, 0.04),
                  size=[SEGMENT_RADIUS["thigh"]], name=f"g_thigh_{side}")
        _add_geom(bodies[kn], G.mjGEOM_CAPSULE, f["shank"], fromto=_shrink([0, 0, 0], off[an], 0.03, 0.05),
                  size=[SEGMENT_RADIUS["shank"]], name=f"g_shank_{side}")
        pos, size = foot_box(off[toe])
        _add_geom(bodies[an], G.mjGEOM_BOX, f["foot"], pos=pos, size=size, name=f"g_foot_{side}")

    # One site per skeleton joint (tracked positions) plus the residual's site and mocap refsite.
    for j in range(sk.NUM_JOINTS):
        if j in bodies:
            s = bodies[j].add_site()
            s.pos = np.zeros(3)
        else:
            s = bodies[sk.PARENTS[j]].add_site()
            s.pos = off[j]
        s.name = f"s_{names[j]}"
        s.size = np.array([0.01, 0, 0])
    root_site = pelvis.add_site()
    root_site.name = "root_site"
    ref = spec.worldbody.add_body()
    ref.name = "root_ref"
    ref.mocap = True
    ref.pos = np.array([0.0, 0.0, 1.0])
    ref_site = ref.add_site()
    ref_site.name = "root_ref_site"

    for j in HINGE_BODIES:
        kp, lim = _GAINS[_GROUP[j]]
        kp = kp * cfg.gain_scale
        for axis in AXIS_ORDER[j]:
            a = spec.add_actuator()
            a.name = f"pd_{names[j]}_{axis}"
            a.target = f"{names[j]}_{axis}"
            a.trntype = mujoco.mjtTrn.mjTRN_JOINT
            if cfg.integral_rate > 0:
                ki = kp * cfg.integral_rate
                a.set_to_pid(kp=kp, kv=kp / 10.0, ki=ki, imax=lim / ki, ctrlspec=7)
            else:
                a.set_to_pid(kp=kp, kv=kp / 10.0, ctrlspec=7)
            a.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
            a.forcerange = np.array([-lim, lim])
    spec_mass = TOTAL_MASS
    weight = spec_mass * 9.81
    for k in range(6):
        a = spec.add_actuator()
        a.name = f"residual_{'xyz'[k % 3]}_{'force' if k < 3 else 'torque'}"
        a.trntype = mujoco.mjtTrn.mjTRN_SITE
        a.target = "root_site"
        a.refsite = "root_ref_site"
        gear = np.zeros(6)
        gear[k] = 1.0
        a.gear = gear
        kp = cfg.residual_kp_force if k < 3 else cfg.residual_kp_torque
        a.set_to_pid(kp=kp, dampratio=1.0, ctrlspec=3)
        bound = cfg.residual_force_bound * weight if k < 3 else cfg.residual_torque_bound
        a.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        a.forcerange = np.array([-bound, bound])

    for j in range(sk.NUM_JOINTS):
        s = spec.add_sensor()
        s.name = f"pos_{names[j]}"
        s.type = mujoco.mjtSensor.mjSENS_FRAMEPOS
        s.objtype = mujoco.mjtObj.mjOBJ_SITE
        s.objname = f"s_{names[j]}"
    for k in range(6):
        s = spec.add_sensor()
        s.name = f"frc_residual_{k}"
        s.type = mujoco.mjtSensor.mjSENS_ACTUATORFRC
        s.objtype = mujoco.mjtObj.mjOBJ_ACTUATOR
        s.objname = f"residual_{'xyz'[k % 3]}_{'force' if k < 3 else 'torque'}"
    add_contact_sensor(spec, "floor", "contact_floor", data="found force", reduce="netforce")
    return spec


_CONTACT_DATA = {"found": 1, "force": 2, "torque": 4, "dist": 8}
_CONTACT_REDUCE = {"none": 0, "mindist": 1, "maxforce": 2, "netforce": 3}


def add_contact_sensor(spec: mujoco.MjSpec, geom: str, name: str, data: str = "found dist",
                       reduce: str = "mindist") -> None:
    """A contact sensor between scene geom ``geom`` and the humanoid (subtree of the pelvis)."""
    s = spec.add_sensor()
    s.name = name
    s.type = mujoco.mjtSensor.mjSENS_CONTACT
    s.objtype = mujoco.mjtObj.mjOBJ_GEOM
    s.objname = geom
    s.reftype = mujoco.mjtObj.mjOBJ_XBODY
    s.refname = "pelvis"
    bits = sum(_CONTACT_DATA[d] for d in data.split())
    s.intprm = np.array([bits, _CONTACT_REDUCE[reduce], 1] + [0] * (len(s.intprm) - 3), dtype=np.int32)


def _sensor_slice(model: mujoco.MjModel, name: str, count: int = 1) -> slice:
    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, name)
    if i < 0:
        raise KeyError(name)
    start = int(model.sensor_adr[i])
    end = int(model.sensor_adr[i + count - 1] + model.sensor_dim[i + count - 1])
    return slice(start, end)


def compile_model(spec: mujoco.MjSpec, config: HumanoidConfig, scene_geoms: tuple[str, ...] = (),
                  object_sensor: str | None = None) -> HumanoidModel:
    """Compile ``spec`` and collect the addresses of hinges, controls and sensors."""
    m = spec.compile()
    names = sk.JOINT_NAMES
    hq = np.zeros((len(HINGE_BODIES), 3), dtype=np.int64)
    hd = np.zeros_like(hq)
    jc = np.zeros_like(hq)
    ja = np.zeros(hq.size, dtype=np.int64)
    rng = np.zeros((len(HINGE_BODIES), 3, 2))
    for b, j in enumerate(HINGE_BODIES):
        for k, axis in enumerate(AXIS_ORDER[j]):
            jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{names[j]}_{axis}")
            hq[b, k] = m.jnt_qposadr[jid]
            hd[b, k] = m.jnt_dofadr[jid]
            rng[b, k] = m.jnt_range[jid]
            aid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, f"pd_{names[j]}_{axis}")
            jc[b, k] = m.actuator_ctrladr[aid]
            ja[3 * b + k] = aid
    res_names = [f"residual_{'xyz'[k % 3]}_{'force' if k < 3 else 'torque'}" for k in range(6)]
    rc = np.array([m.actuator_ctrladr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, nm)]
                   for nm in res_names], dtype=np.int64)
    shape_body = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, names[j]) for j in SHAPE_JOINTS])
    mass = float(m.body_subtreemass[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "pelvis")])
    hm = HumanoidModel(
        model=m, config=config, hinge_qpos=hq, hinge_dof=hd, joint_ctrl=jc, residual_ctrl=rc,
        joint_actuators=ja,
        joint_range=rng, shape_body=shape_body,
        sensor_joints=_sensor_slice(m, f"pos_{names[0]}", sk.NUM_JOINTS),
        sensor_residual=_sensor_slice(m, "frc_residual_0", 6),
        sensor_floor=_sensor_slice(m, "contact_floor"),
        mass=mass, weight=mass * float(-m.opt.gravity[2]),
    )
    for g in scene_geoms:
        hm.scene_sensors[g] = _sensor_slice(m, f"contact_{g}")
    if object_sensor is not None:
        hm.object_sensor = _sensor_slice(m, object_sensor)
    return hm


def build_humanoid(config: HumanoidConfig | None = None) -> HumanoidModel:
    """The default humanoid on a floor, compiled."""
    cfg = config or HumanoidConfig()
    return compile_model(build_spec(cfg), cfg)


def export_mjcf(path, config: HumanoidConfig | None = None) -> str:
    """Write the default humanoid's MJCF (generated from the spec) to ``path``; return the XML."""
    spec = build_spec(config)
    spec.compile()
    xml = spec.to_xml()
    with open(path, "w") as fh:
        fh.write(xml)
    return xml
