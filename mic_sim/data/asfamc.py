"""Acclaim ASF/AMC reader (HDM05, CMU) with vectorised forward kinematics.

Joints are the **start** points of the ASF bones (the end of the parent bone, or the root position
for the root's children), plus ``<bone>_end`` for every bone end. Lengths are converted to metres
with the ASF ``length`` unit: 1 unit = (1 / length) inch, so metres = value * 0.0254 / length.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .bvh import euler_to_matrix

INCH = 0.0254


class ASFError(ValueError):
    """An ASF or AMC file that cannot be parsed."""


@dataclass
class ASFBone:
    name: str
    direction: np.ndarray  # (3,) unit
    length: float  # file units
    axis: np.ndarray  # (3,) degrees
    axis_order: str  # e.g. "XYZ"
    dof: list[str]  # e.g. ["rx", "ry", "rz"]


@dataclass
class ASF:
    bones: dict[str, ASFBone]
    children: dict[str, list[str]]  # "root" -> [...]
    root_order: list[str]  # e.g. ["TX", "TY", "TZ", "RX", "RY", "RZ"]
    root_axis_order: str
    root_position: np.ndarray
    root_orientation: np.ndarray
    length_unit: float  # the ":units length" value (0.45 for CMU/HDM05)
    degrees: bool

    @property
    def to_metres(self) -> float:
        return INCH / self.length_unit


def _text(data: str | bytes) -> str:
    # HDM05 AMC headers hold a Latin-1 byte; Latin-1 decodes every byte.
    return data.decode("latin-1") if isinstance(data, bytes) else data


def parse_asf(data: str | bytes) -> ASF:
    lines = [ln.split("#", 1)[0].strip() for ln in _text(data).splitlines()]
    lines = [ln for ln in lines if ln]
    section = None
    bones: dict[str, ASFBone] = {}
    children: dict[str, list[str]] = {}
    root_order = ["TX", "TY", "TZ", "RX", "RY", "RZ"]
    root_axis = "XYZ"
    root_pos = np.zeros(3)
    root_ori = np.zeros(3)
    length_unit = 1.0
    degrees = True
    cur: dict | None = None
    try:
        for ln in lines:
            parts = ln.split()
            if ln.startswith(":"):
                section = parts[0][1:]
                if section == "units" and len(parts) > 1:  # single-line units
                    pass
                continue
            if section == "units":
                if parts[0] == "length":
                    length_unit = float(parts[1])
                elif parts[0] == "angle":
                    degrees = parts[1].lower().startswith("deg")
            elif section == "root":
                if parts[0] == "order":
                    root_order = [p.upper() for p in parts[1:]]
                elif parts[0] == "axis":
                    root_axis = parts[1].upper()
                elif parts[0] == "position":
                    root_pos = np.array([float(v) for v in parts[1:4]])
                elif parts[0] == "orientation":
                    root_ori = np.array([float(v) for v in parts[1:4]])
            elif section == "bonedata":
                if parts[0] == "begin":
                    cur = {"dof": []}
                elif parts[0] == "end":
                    if cur is None or "name" not in cur:
                        raise ASFError("bone block without a name")
                    d = np.array(cur["direction"], dtype=np.float64)
                    n = np.linalg.norm(d)
                    bones[cur["name"]] = ASFBone(
                        cur["name"], d / n if n > 0 else d, float(cur.get("length", 0.0)),
                        np.array(cur.get("axis", [0.0, 0.0, 0.0])), cur.get("axis_order", "XYZ"),
                        cur["dof"],
                    )
                    cur = None
                elif cur is not None:
                    key = parts[0]
                    if key == "name":
                        cur["name"] = parts[1]
                    elif key == "direction":
                        cur["direction"] = [float(v) for v in parts[1:4]]
                    elif key == "length":
                        cur["length"] = float(parts[1])
                    elif key == "axis":
                        cur["axis"] = [float(v) for v in parts[1:4]]
                        cur["axis_order"] = parts[4].upper() if len(parts) > 4 else "XYZ"
                    elif key == "dof":
                        cur["dof"] = [p.lower() for p in parts[1:]]
            elif section == "hierarchy":
                if parts[0] in ("begin", "end"):
                    continue
                children.setdefault(parts[0], []).extend(parts[1:])
    except (ValueError, IndexError, KeyError) as err:
        raise ASFError(f"malformed ASF: {err}") from err
    if not bones or "root" not in children:
        raise ASFError("ASF without bones or hierarchy")
    for parent, kids in children.items():
        for k in [parent, *kids]:
            if k != "root" and k not in bones:
                raise ASFError(f"hierarchy names unknown bone {k!r}")
    return ASF(bones, children, root_order, root_axis, root_pos, root_ori, length_unit, degrees)


def parse_amc(data: str | bytes) -> tuple[dict[str, np.ndarray], bool]:
    """Parse an AMC file into ``{bone: (T, n_dof) values}`` and whether angles are degrees."""
    degrees = True
    per_bone: dict[str, list[str]] = {}
    n_frames = 0
    started = False
    for ln in _text(data).splitlines():
        s = ln.strip()
        if not s or s.startswith("#"):
            continue
        if s.startswith(":"):
            if s.upper().startswith(":RADIANS"):
                degrees = False
            continue
        if s.isdigit():
            n_frames += 1
            started = True
            continue
        if not started:
            raise ASFError(f"AMC data before the first frame number: {s[:40]!r}")
        name, _, rest = s.partition(" ")
        per_bone.setdefault(name, []).append(rest)
    if n_frames == 0:
        raise ASFError("AMC without frames")
    counts = {len(v) for v in per_bone.values()}
    n_complete = min(counts) if counts else 0
    if n_complete == 0:
        raise ASFError("AMC without bone values")
    out = {}
    for name, rows in per_bone.items():
        rows = rows[:n_complete]
        try:
            arr = np.fromstring(" ".join(rows), sep=" ")
        except ValueError as err:
            raise ASFError(f"bad AMC values for {name}: {err}") from err
        if arr.size % n_complete:
            raise ASFError(f"inconsistent AMC values for bone {name}")
        out[name] = arr.reshape(n_complete, -1)
    return out, degrees


def _dof_matrix(values: np.ndarray, dofs: list[str], degrees: bool) -> np.ndarray:
    """Rotation from the rotational DOFs applied in their listed order: M = R_last @ ... @ R_first."""
    t = values.shape[0]
    rot_axes = [(k, d[1].upper()) for k, d in enumerate(dofs) if d in ("rx", "ry", "rz")]
    if not rot_axes:
        return np.broadcast_to(np.eye(3), (t, 3, 3))
    ang = np.stack([values[:, k] for k, _ in rot_axes][::-1], axis=-1)
    if not degrees:
        ang = np.rad2deg(ang)
    order = "".join(a for _, a in rot_axes)[::-1]
    return euler_to_matrix(ang, order)


def _axis_matrix(angles: np.ndarray, order: str) -> np.ndarray:
    # ASF "axis ax ay az XYZ": rotate about X first, then Y, then Z (fixed axes): C = Rz @ Ry @ Rx.
    return euler_to_matrix(angles[::-1], order[::-1])


def asf_forward_kinematics(asf: ASF, motion: dict[str, np.ndarray], degrees: bool = True
                           ) -> tuple[list[str], np.ndarray]:
    """Joint names (``root``, bone start points by bone name, ``<bone>_end``) and positions (T, J, 3) m."""
    if "root" not in motion:
        raise ASFError("AMC has no root values")
    root_vals = motion["root"]
    t = root_vals.shape[0]
    if root_vals.shape[1] < len(asf.root_order):
        raise ASFError("AMC root has fewer values than the ASF root order")
    trans = np.zeros((t, 3))
    rot_dofs, rot_cols = [], []
    for k, ch in enumerate(asf.root_order):
        if ch.startswith("T"):
            trans[:, "XYZ".index(ch[1])] = root_vals[:, k]
        else:
            rot_dofs.append("r" + ch[1].lower())
            rot_cols.append(root_vals[:, k])
    c_root = _axis_matrix(asf.root_orientation, asf.root_axis_order)
    m_root = _dof_matrix(np.stack(rot_cols, -1), rot_dofs, degrees) if rot_cols else np.eye(3)[None]
    mats = {"root": c_root @ m_root @ c_root.T}
    ends = {"root": trans + 0.0}
    starts: dict[str, np.ndarray] = {}
    order: list[str] = []
    queue = list(asf.children.get("root", []))
    parent_of = {k: "root" for k in queue}
    while queue:
        b = queue.pop(0)
        order.append(b)
        for k in asf.children.get(b, []):
            parent_of[k] = b
            queue.append(k)
    for b in order:
        bone = asf.bones[b]
        p = parent_of[b]
        c = _axis_matrix(bone.axis, bone.axis_order)
        if bone.dof:
            vals = motion.get(b)
            if vals is None:
                vals = np.zeros((t, len(bone.dof)))
            if vals.shape[0] != t or vals.shape[1] != len(bone.dof):
                raise ASFError(f"AMC values for {b} do not match its DOFs")
            local = c @ _dof_matrix(vals, bone.dof, degrees) @ c.T
        else:
            local = np.broadcast_to(c @ c.T, (t, 3, 3))
        mats[b] = mats[p] @ local
        starts[b] = ends[p]
        ends[b] = ends[p] + bone.length * np.einsum("tij,j->ti", mats[b], bone.direction)
    names = ["root"] + order + [f"{b}_end" for b in order]
    pos = np.stack([ends["root"]] + [starts[b] for b in order] + [ends[b] for b in order], axis=1)
    return names, pos * asf.to_metres


def read_asf_amc(asf_data: str | bytes, amc_data: str | bytes) -> tuple[list[str], np.ndarray]:
    """Parse an ASF + AMC pair and run FK: ``(names, positions (T, J, 3) metres)``."""
    asf = parse_asf(asf_data)
    motion, degrees = parse_amc(amc_data)
    return asf_forward_kinematics(asf, motion, degrees=degrees and asf.degrees)
