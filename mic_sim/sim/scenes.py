"""Scene pieces a task adds to the humanoid's world, as plain frozen dataclasses.

Every position and plane here is in MOTION coordinates (y up, metres); ``add_to_spec`` converts once
through :mod:`mic_sim.sim.frames`. A scene is one piece, a :class:`Scene` of several pieces, or None
(floor only). Scene geoms use contype 1 / conaffinity 2, so they touch the humanoid but not each
other; each collidable geom gets a contact sensor (found, min penetration distance) and a collision
deeper than ``SimulationCheck``'s ``collision_depth`` fails the motion with ``collision:<name>``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import mujoco
import numpy as np

from mic_sim.sim.frames import to_mujoco
from mic_sim.sim.humanoid import add_contact_sensor, default_offsets


def _static_geom(spec: mujoco.MjSpec, name: str, kind, *, pos=None, size=None, fromto=None, quat=None,
                 collide: bool = True, rgba=(0.6, 0.6, 0.7, 1.0), parent=None):
    g = (parent or spec.worldbody).add_geom()
    g.name = name
    g.type = kind
    if fromto is not None:
        g.fromto = np.asarray(fromto, dtype=float)
    if pos is not None:
        g.pos = np.asarray(pos, dtype=float)
    if quat is not None:
        g.quat = np.asarray(quat, dtype=float)
    if size is not None:
        s = np.zeros(3)
        s[: len(size)] = size
        g.size = s
    g.contype, g.conaffinity = (1, 2) if collide else (0, 0)
    g.rgba = np.asarray(rgba, dtype=float)
    return g


@dataclass(frozen=True)
class Barrier:
    """A horizontal bar the body must pass under.

    Centre at (x, height, z); the bar runs through the centre along the floor-plane direction at
    ``yaw`` radians from +x towards +z (default: along x, so a walk along z passes under it).
    """

    x: float = 0.0
    z: float = 1.0
    height: float = 1.3
    length: float = 3.0
    radius: float = 0.03
    yaw: float = 0.0
    name: str = "barrier"

    def placements(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """{body name: (pos, quat)} in MuJoCo coordinates: the bar's frame (its z along the bar)."""
        c = np.array([self.x, self.height, self.z])
        u = np.array([np.cos(self.yaw), 0.0, np.sin(self.yaw)]) * self.length / 2
        a, b = to_mujoco(c - u), to_mujoco(c + u)
        quat = np.zeros(4)
        mujoco.mju_quatZ2Vec(quat, b - a)
        return {f"{self.name}_body": ((a + b) / 2, quat)}

    def surface_distance(self, points: np.ndarray) -> np.ndarray:
        """Distances ``(...)`` of points ``(..., 3)`` (motion coords) from the bar's surface."""
        c = np.array([self.x, self.height, self.z])
        u = np.array([np.cos(self.yaw), 0.0, np.sin(self.yaw)])
        d = np.asarray(points, dtype=np.float64) - c
        along = np.clip(d @ u, -self.length / 2, self.length / 2)
        return np.linalg.norm(d - along[..., None] * u, axis=-1) - self.radius

    def canonical(self) -> Barrier:
        """The same bar at the origin: what the compiled model depends on (its pose is per world)."""
        return replace(self, x=0.0, z=0.0, yaw=0.0)

    def add_to_spec(self, spec: mujoco.MjSpec, motion: np.ndarray | None = None) -> tuple[str, ...]:
        body = _placed_body(spec, f"{self.name}_body", *self.placements()[f"{self.name}_body"])
        _static_geom(spec, self.name, mujoco.mjtGeom.mjGEOM_CAPSULE, size=[self.radius, self.length / 2],
                     rgba=(0.9, 0.3, 0.2, 1.0), parent=body)
        add_contact_sensor(spec, self.name, f"contact_{self.name}")
        return (self.name,)

    def resolve(self, joints: np.ndarray) -> Barrier:
        return self


@dataclass(frozen=True)
class Area:
    """The allowed area |x - cx| < hx, |z - cz| < hz; the pelvis or a foot outside it = "left-area".

    Its boundary walls are drawn (no collision): leaving is judged on the simulated body.
    """

    hx: float = 2.0
    hz: float = 2.0
    cx: float = 0.0
    cz: float = 0.0
    name: str = "area"

    def add_to_spec(self, spec: mujoco.MjSpec, motion: np.ndarray | None = None) -> tuple[str, ...]:
        h, t = 0.3, 0.01
        for k, (px, pz, sx, sz) in enumerate((
            (self.cx + self.hx, self.cz, t, self.hz), (self.cx - self.hx, self.cz, t, self.hz),
            (self.cx, self.cz + self.hz, self.hx, t), (self.cx, self.cz - self.hz, self.hx, t),
        )):
            _static_geom(spec, f"{self.name}_edge{k}", mujoco.mjtGeom.mjGEOM_BOX,
                         pos=to_mujoco(np.array([px, h / 2, pz])), size=to_mujoco(np.array([sx, h / 2, sz])),
                         collide=False, rgba=(0.2, 0.7, 0.2, 0.3))
        return ()

    def outside(self, points: np.ndarray) -> np.ndarray:
        """Boolean ``(...)``: points ``(..., 3)`` (motion coords) outside the area."""
        return (np.abs(points[..., 0] - self.cx) >= self.hx) | (np.abs(points[..., 2] - self.cz) >= self.hz)

    def resolve(self, joints: np.ndarray) -> Area:
        return self


@dataclass(frozen=True)
class Wall:
    """A vertical plane ``A x + B y + C z + D = 0`` (motion coords) the body may not pass through.

    ``side`` = +1 or -1: the allowed half-space is where ``side * (A x + B y + C z + D) > 0``; None
    (default) takes the side of the motion's first-frame pelvis. The other half-space is solid (a
    MuJoCo plane collides as a half-space), so a body that goes through it is caught however fast.
    """

    plane: tuple[float, float, float, float] = (0.0, 0.0, 1.0, -1.0)
    side: int | None = None
    name: str = "wall"
    # the solid surface stands this far (m) behind the plane, away from the allowed side
    offset: float = 0.0
    # humanoid geoms the wall does not stop (a hand that is meant to touch it; its depth is then
    # the task's to judge): they get collision bit 16, which the wall (contype 8) does not match
    exempt: tuple[str, ...] = ()

    def resolve(self, joints: np.ndarray) -> Wall:
        if self.side is not None:
            return self
        A, B, C, D = self.plane
        s = A * joints[0, 0, 0] + B * joints[0, 0, 1] + C * joints[0, 0, 2] + D
        return replace(self, side=1 if s >= 0 else -1)

    def placements(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """{body name: (pos, quat)} in MuJoCo coordinates: the plane's frame, +z into the allowed side."""
        A, B, C, D = (float(v) for v in self.plane)
        n = np.array([A, B, C])
        norm = np.linalg.norm(n)
        if norm < 1e-9:
            raise ValueError(f"Wall plane {self.plane} has no normal")
        side = 1 if self.side is None else int(np.sign(self.side) or 1)
        point = -D * n / norm**2 - side * self.offset * n / norm  # closest to the origin, offset
        quat = np.zeros(4)
        mujoco.mju_quatZ2Vec(quat, to_mujoco(side * n / norm))
        return {f"{self.name}_body": (to_mujoco(point), quat)}

    def surface_distance(self, points: np.ndarray) -> np.ndarray:
        """Distances ``(...)`` of points ``(..., 3)`` (motion coords) from the wall's solid surface
        (negative behind it)."""
        A, B, C, D = (float(v) for v in self.plane)
        n = np.array([A, B, C])
        norm = np.linalg.norm(n)
        side = 1 if self.side is None else int(np.sign(self.side) or 1)
        return side * (np.asarray(points, dtype=np.float64) @ n + D) / norm + self.offset

    def canonical(self) -> Wall:
        """A wall of the same name and size; its plane is set per world."""
        return replace(self, plane=(0.0, 0.0, 1.0, -1.0), side=1)

    def add_to_spec(self, spec: mujoco.MjSpec, motion: np.ndarray | None = None) -> tuple[str, ...]:
        body = _placed_body(spec, f"{self.name}_body", *self.placements()[f"{self.name}_body"])
        g = _static_geom(spec, self.name, mujoco.mjtGeom.mjGEOM_PLANE, size=[5.0, 5.0, 0.05],
                         rgba=(0.5, 0.5, 0.9, 0.5), parent=body)
        if self.exempt:
            # (contype 8, conaffinity 2) still meets every humanoid geom (contype 2) but not bit 16
            g.contype, g.conaffinity = 8, 2
            for name in self.exempt:
                h = spec.geom(name)
                if h is None:
                    raise ValueError(f"Wall.exempt: no geom {name!r} in the model")
                h.contype = 16  # still touches the floor and other pieces (conaffinity 1 unchanged)
        add_contact_sensor(spec, self.name, f"contact_{self.name}")
        return (self.name,)


@dataclass(frozen=True)
class CarriedObject:
    """A 1 kg box on a support at ``p0``, to be carried by the left hand and delivered within
    ``tolerance`` of ``p1`` (motion coords, object centre).

    A weld between the left forearm and the object switches on (an EQ_ACTIVE control) at the first
    frame at which the reference left hand is within ``reach`` of the object (frame 0 included), and
    stays on. Not delivered = reason "not-delivered".

    The support under the object (a column from the floor to p0) collides with the object only, not
    with the humanoid (collision bit 4). HOI-1 specifies no furniture, only p0 and p1, and its p0
    lies 20 cm in front of where every motion starts, above the toes: a solid column there failed
    every HOI-1 motion of every method, unconstrained included, with a foot in the column. The
    support's job is to hold the object at p0 until it is grasped, not to be an obstacle.
    """

    p0: tuple[float, float, float] = (0.3, 0.9, 0.5)
    p1: tuple[float, float, float] = (0.3, 0.9, 2.0)
    mass: float = 1.0
    half_size: float = 0.05
    reach: float = 0.15
    tolerance: float = 0.10
    name: str = "object"

    def resolve(self, joints: np.ndarray) -> CarriedObject:
        return self

    def add_to_spec(self, spec: mujoco.MjSpec, motion: np.ndarray | None = None) -> tuple[str, ...]:
        p0 = to_mujoco(np.asarray(self.p0, dtype=float))
        body = spec.worldbody.add_body()
        body.name = self.name
        body.pos = p0
        body.add_freejoint().name = f"{self.name}_free"
        g = body.add_geom()
        g.name = f"g_{self.name}"
        g.type = mujoco.mjtGeom.mjGEOM_BOX
        g.size = np.full(3, self.half_size)
        g.mass = self.mass
        g.contype, g.conaffinity = 7, 7  # rests on the support (bit 4) and floor, touches the humanoid
        g.rgba = np.array([0.9, 0.8, 0.1, 1.0])
        site = body.add_site()
        site.name = f"s_{self.name}"
        top = p0[2] - self.half_size
        if top > 0.01:
            sup = spec.worldbody.add_body()
            sup.name = f"{self.name}_support_body"
            g = sup.add_geom()
            g.name = f"{self.name}_support"
            g.type = mujoco.mjtGeom.mjGEOM_BOX
            g.pos = np.array([p0[0], p0[1], top / 2])
            g.size = np.array([0.08, 0.08, top / 2])
            g.contype, g.conaffinity = 4, 4  # the object only (see the class docstring)
            g.rgba = np.array([0.5, 0.4, 0.3, 0.3])
        for hand_body in ("left_elbow", "left_shoulder"):
            ex = spec.add_exclude()
            ex.bodyname1, ex.bodyname2 = hand_body, self.name
        eq = spec.add_equality()
        eq.name = f"weld_{self.name}"
        eq.type = mujoco.mjtEq.mjEQ_WELD
        eq.objtype = mujoco.mjtObj.mjOBJ_BODY
        eq.name1, eq.name2 = "left_elbow", self.name
        eq.active = False
        # relpose: the object's centre at the hand (wrist + 6 cm along the forearm), aligned with the
        # forearm; a weak rotational part (torquescale) so the weld mostly carries the object's weight.
        off = default_offsets()
        hand = off[20] * (1.0 + 0.06 / np.linalg.norm(off[20]))
        data = np.zeros(len(eq.data))
        data[3:6], data[6:10], data[10] = hand, (1.0, 0.0, 0.0, 0.0), 0.1
        eq.data = data
        s = spec.add_sensor()
        s.name = f"pos_{self.name}"
        s.type = mujoco.mjtSensor.mjSENS_FRAMEPOS
        s.objtype = mujoco.mjtObj.mjOBJ_SITE
        s.objname = f"s_{self.name}"
        return ()


@dataclass(frozen=True)
class Scene:
    """Several pieces in one world."""

    pieces: tuple = field(default_factory=tuple)

    def resolve(self, joints: np.ndarray) -> Scene:
        return Scene(tuple(p.resolve(joints) for p in self.pieces))


def _placed_body(spec: mujoco.MjSpec, name: str, pos, quat):
    """A static body (no joint) whose pose ``SimulationCheck`` may set per world (``body_pos`` /
    ``body_quat``): its geoms' bounding volumes live in its own frame, so moving the body keeps the
    collision broadphase right (moving a world-body geom would not)."""
    body = spec.worldbody.add_body()
    body.name = name
    body.pos = np.asarray(pos, dtype=float)
    body.quat = np.asarray(quat, dtype=float)
    return body


def canonical(piece):
    """The piece with its per-world placement removed (what a compiled model depends on)."""
    fn = getattr(piece, "canonical", None)
    return fn() if fn is not None else piece


def pieces_of(scene) -> tuple:
    """The pieces of a scene given as None, one piece, or a :class:`Scene`."""
    if scene is None:
        return ()
    if isinstance(scene, Scene):
        return tuple(scene.pieces)
    if isinstance(scene, (Barrier, Area, Wall, CarriedObject)):
        return (scene,)
    raise TypeError(f"not a scene: {scene!r}")
