"""DeepMimic humanoid3d reference motions (JSON frames + the character file) with forward kinematics.

Character file (``data/characters/humanoid3d.txt``): ``Skeleton.Joints`` lists per joint ``ID``, ``Name``,
``Type`` (``none`` for the root, ``spherical``, ``revolute``, ``fixed``), ``Parent`` and the attach offset
``AttachX/Y/Z`` (metres, in the parent's frame); ``BodyDefs`` lists the collision bodies attached to each
joint. Motion file: ``{"Loop": ..., "Frames": [[dt, root xyz, root quat wxyz, per joint in ID order: a
quaternion (w, x, y, z) for a spherical joint, one angle (rad) about the joint's z axis for a revolute one,
nothing for a fixed one], ...]}``; ``dt`` is the time from a frame to the next (0 on the last).

DeepMimic's world is y up with the character facing +x, so its right is +z. The reader turns it into the
HumanML3D axes (y up, facing +Z, the body's left +X): (x, y, z) -> (-z, y, x), a proper rotation.

Besides the joints, two kinds of **sites** are computed, because DeepMimic has no toe or head joint:
``<ankle>_toe``, the front bottom edge of the ankle's foot box (middle of its width), and ``neck_head``, the
centre of the sphere the neck joint drives. Both come from the character file's ``BodyDefs``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

# DeepMimic (x fwd, y up, z right) -> HumanML3D-style (x left, y up, z fwd): p' = (-z, y, x).
TO_HUMANML3D = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
PARAMS_PER_TYPE = {"none": 7, "spherical": 4, "revolute": 1, "fixed": 0}


class DeepMimicError(ValueError):
    """A DeepMimic character or motion file that cannot be used."""


@dataclass
class DMJoint:
    name: str
    type: str
    parent: int  # index into the joint list, -1 for the root
    attach: np.ndarray  # (3,) metres in the parent's frame


@dataclass
class DMCharacter:
    joints: list[DMJoint]
    sites: dict[str, tuple[int, np.ndarray]]  # site name -> (joint index, offset (3,) in that joint's frame)

    @property
    def frame_size(self) -> int:
        return 1 + sum(PARAMS_PER_TYPE[j.type] for j in self.joints)


def _json(data: str | bytes, what: str):
    try:
        return json.loads(data.decode("utf-8") if isinstance(data, bytes) else data)
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise DeepMimicError(f"{what} is not valid JSON: {err}") from err


def parse_character(data: str | bytes) -> DMCharacter:
    """The skeleton and the toe / head sites of a DeepMimic character file."""
    doc = _json(data, "character file")
    try:
        raw = doc["Skeleton"]["Joints"]
        joints = []
        for k, j in enumerate(raw):
            if int(j["ID"]) != k:
                raise DeepMimicError(f"joint {j.get('Name')!r} has ID {j['ID']}, expected {k} (IDs in order)")
            if any(float(j.get(f"AttachTheta{a}", 0.0)) != 0.0 for a in "XYZ"):
                raise DeepMimicError(f"joint {j['Name']!r}: non-zero AttachTheta is not supported")
            typ = str(j["Type"])
            if typ not in PARAMS_PER_TYPE or (typ == "none") != (k == 0):
                raise DeepMimicError(f"joint {j['Name']!r}: unsupported type {typ!r}")
            parent = int(j["Parent"])
            if not (parent < k and (parent >= 0) == (k > 0)):
                raise DeepMimicError(f"joint {j['Name']!r}: parent {parent} does not precede it")
            joints.append(DMJoint(str(j["Name"]), typ, parent,
                                  np.array([float(j[f"Attach{a}"]) for a in "XYZ"])))
        bodies = {str(b["Name"]): b for b in doc.get("BodyDefs", [])}
    except (KeyError, TypeError, ValueError) as err:
        if isinstance(err, DeepMimicError):
            raise
        raise DeepMimicError(f"malformed character file: {type(err).__name__}: {err}") from err
    if not joints:
        raise DeepMimicError("character file without joints")
    names = [j.name for j in joints]
    sites: dict[str, tuple[int, np.ndarray]] = {}
    for k, name in enumerate(names):
        body = bodies.get(name)
        try:
            if name.endswith("_ankle"):
                if body is None or body.get("Shape") != "box":
                    raise DeepMimicError(f"{name}: no foot box in BodyDefs to place the toe")
                centre = np.array([float(body[f"Attach{a}"]) for a in "XYZ"])
                half = 0.5 * np.array([float(body["Param0"]), float(body["Param1"]), float(body["Param2"])])
                # the front (+x: the foot's forward axis) bottom (-y) edge, in the middle of the width
                sites[f"{name}_toe"] = (k, centre + np.array([half[0], -half[1], 0.0]))
            elif name == "neck":
                if body is None or body.get("Shape") != "sphere":
                    raise DeepMimicError("neck: no head sphere in BodyDefs to place the head")
                sites["neck_head"] = (k, np.array([float(body[f"Attach{a}"]) for a in "XYZ"]))
        except (KeyError, TypeError, ValueError) as err:
            if isinstance(err, DeepMimicError):
                raise
            raise DeepMimicError(f"malformed body of {name}: {err}") from err
    return DMCharacter(joints, sites)


def parse_motion(data: str | bytes, character: DMCharacter) -> tuple[np.ndarray, np.ndarray]:
    """Frame times (T,) in seconds from 0 and the pose values (T, frame_size - 1) of a motion file."""
    doc = _json(data, "motion file")
    frames = doc.get("Frames") if isinstance(doc, dict) else None
    if not isinstance(frames, list) or len(frames) < 2:
        raise DeepMimicError("motion file without at least 2 Frames")
    size = character.frame_size
    bad = [k for k, f in enumerate(frames) if not isinstance(f, list) or len(f) != size]
    if bad:
        raise DeepMimicError(f"frame {bad[0]} does not have {size} values (character: "
                             f"{len(character.joints)} joints)")
    try:
        arr = np.array(frames, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise DeepMimicError(f"non-numeric frame values: {err}") from err
    if not np.all(np.isfinite(arr)):
        raise DeepMimicError("non-finite frame values")
    dt = arr[:-1, 0]
    if np.any(dt <= 0):
        raise DeepMimicError(f"frame {int(np.flatnonzero(dt <= 0)[0])} has duration {dt[dt <= 0][0]} <= 0")
    times = np.concatenate([[0.0], np.cumsum(dt)])
    return times, arr[:, 1:]


def _quat_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) w, x, y, z -> (..., 3, 3), normalised as DeepMimic does on loading (the shoulders of
    ``humanoid3d_roll.txt`` are stored with norms 0.81-0.99); raises on near-zero quaternions."""
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n < 0.5):
        raise DeepMimicError(f"degenerate quaternion (norm {float(n.min()):.3f})")
    w, x, y, z = np.moveaxis(q / n, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def _z_rotation(angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    one, zero = np.ones_like(angle), np.zeros_like(angle)
    return np.stack([np.stack([c, -s, zero], -1), np.stack([s, c, zero], -1),
                     np.stack([zero, zero, one], -1)], -2)


def deepmimic_forward_kinematics(character: DMCharacter, poses: np.ndarray) -> tuple[list[str], np.ndarray]:
    """Joint and site names, world positions ``(T, J + S, 3)`` in DeepMimic's own axes (metres)."""
    t = poses.shape[0]
    n = len(character.joints)
    pos = np.zeros((t, n, 3))
    rot = np.zeros((t, n, 3, 3))
    col = 0
    for k, j in enumerate(character.joints):
        if j.type == "none":
            pos[:, k] = poses[:, 0:3]
            rot[:, k] = _quat_matrix(poses[:, 3:7])
            col = 7
            continue
        if j.type == "spherical":
            local = _quat_matrix(poses[:, col:col + 4])
        elif j.type == "revolute":  # DeepMimic's revolute joints turn about their local z axis
            local = _z_rotation(poses[:, col])
        else:
            local = np.broadcast_to(np.eye(3), (t, 3, 3))
        col += PARAMS_PER_TYPE[j.type]
        p = j.parent
        pos[:, k] = pos[:, p] + rot[:, p] @ j.attach
        rot[:, k] = rot[:, p] @ local
    names = [j.name for j in character.joints]
    site_pos = []
    for name, (k, off) in character.sites.items():
        names.append(name)
        site_pos.append(pos[:, k] + rot[:, k] @ off)
    if site_pos:
        pos = np.concatenate([pos, np.stack(site_pos, axis=1)], axis=1)
    return names, pos


def resample_poses(character: DMCharacter, times: np.ndarray, poses: np.ndarray, grid: np.ndarray
                   ) -> np.ndarray:
    """Poses at the times ``grid``: linear in the root position and the revolute angles, slerp in the
    quaternions (so that FK keeps every bone rigid)."""
    idx = np.clip(np.searchsorted(times, grid, side="right") - 1, 0, len(times) - 2)
    w = ((grid - times[idx]) / (times[idx + 1] - times[idx]))[:, None]
    a, b = poses[idx], poses[idx + 1]
    out = a + w * (b - a)
    col = 0
    for j in character.joints:
        if j.type in ("none", "spherical"):
            q0 = 3 if j.type == "none" else 0
            sl = slice(col + q0, col + q0 + 4)
            qa = a[:, sl] / np.linalg.norm(a[:, sl], axis=1, keepdims=True)
            qb = b[:, sl] / np.linalg.norm(b[:, sl], axis=1, keepdims=True)
            dot = np.sum(qa * qb, axis=1, keepdims=True)
            qb = np.where(dot < 0, -qb, qb)
            theta = np.arccos(np.clip(np.abs(dot), 0.0, 1.0))
            sin = np.sin(theta)
            small = sin < 1e-6
            safe = np.where(small, 1.0, sin)
            wa = np.where(small, 1 - w, np.sin((1 - w) * theta) / safe)
            wb = np.where(small, w, np.sin(w * theta) / safe)
            out[:, sl] = wa * qa + wb * qb
        col += PARAMS_PER_TYPE[j.type]
    return out


def read_deepmimic(character: str | bytes, motion: str | bytes) -> tuple[list[str], np.ndarray, float]:
    """Character + motion file -> names, positions ``(T, J, 3)`` in metres on HumanML3D axes, fps.

    When the file's frame durations differ (``humanoid3d_roll.txt`` holds one frame of about twice the
    length), the poses are resampled onto a uniform grid at the median frame duration (``resample_poses``).
    """
    char = parse_character(character)
    times, poses = parse_motion(motion, char)
    dt = np.diff(times)
    step = float(np.median(dt))
    if np.max(np.abs(dt - step)) > 1e-6:
        grid = np.arange(int(np.floor(times[-1] / step + 1e-6)) + 1) * step
        poses = resample_poses(char, times, poses, grid)
    names, pos = deepmimic_forward_kinematics(char, poses)
    pos = pos @ TO_HUMANML3D.T
    fps = 1.0 / step
    if abs(fps - round(fps)) < 1e-3 * fps:  # dt is written rounded (0.016666 s): 60 fps
        fps = float(round(fps))
    return names, pos, fps
