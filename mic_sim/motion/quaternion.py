"""(w, x, y, z) Hamilton quaternions and 6-D rotations for numpy and torch.

Every function takes numpy arrays or torch tensors (same type out) and broadcasts over leading dims.
torch is never imported here: a tensor can only exist if the caller already imported torch, so
numpy-only users (e.g. ``mic_sim.sim``) do not pull it in. Conventions follow HumanML3D's
``common/quaternion.py``: ``qrot(q, v) = M(q) v``; the 6-D form is the first two COLUMNS of M.
"""

from __future__ import annotations

import sys

import numpy as np

_EPS = 1e-12


def is_torch(x) -> bool:
    """True when ``x`` is a torch tensor (without importing torch)."""
    torch = sys.modules.get("torch")
    return torch is not None and isinstance(x, torch.Tensor)


def _xp(x):
    return sys.modules["torch"] if is_torch(x) else np


def _stack(xs, axis=-1):
    return sys.modules["torch"].stack(xs, dim=axis) if is_torch(xs[0]) else np.stack(xs, axis=axis)


def _cat(xs, axis=-1):
    return sys.modules["torch"].cat(xs, dim=axis) if is_torch(xs[0]) else np.concatenate(xs, axis=axis)


def _where(cond, a, b):
    return sys.modules["torch"].where(cond, a, b) if is_torch(a) else np.where(cond, a, b)


def _clamp_min(x, lo):
    return x.clamp(min=lo) if is_torch(x) else np.maximum(x, lo)


def _as_pair(a, b):
    """Make ``b`` the same kind (and, for torch, dtype/device) as ``a`` when mixed."""
    if is_torch(a) and not is_torch(b):
        b = sys.modules["torch"].as_tensor(np.asarray(b), dtype=a.dtype, device=a.device)
    elif is_torch(b) and not is_torch(a):
        a = sys.modules["torch"].as_tensor(np.asarray(a), dtype=b.dtype, device=b.device)
    elif not is_torch(a):
        a, b = np.asarray(a), np.asarray(b)
    return a, b


def _const(like, values):
    """A constant array/tensor of ``values`` matching ``like``'s kind, dtype and device."""
    if is_torch(like):
        return sys.modules["torch"].as_tensor(values, dtype=like.dtype, device=like.device)
    return np.asarray(values, dtype=np.result_type(like.dtype, np.float32))


def _check_last(x, n, name):
    if x.shape[-1] != n:
        raise ValueError(f"{name}: last dim must be {n}, got shape {tuple(x.shape)}")


def cross(a, b):
    """Cross product over the last axis, broadcasting (written out so numpy and torch agree)."""
    a, b = _as_pair(a, b)
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    return _stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx])


def dot(a, b):
    """Dot product over the last axis (no keepdim)."""
    a, b = _as_pair(a, b)
    return (a * b).sum(-1)


def norm(v, keepdims: bool = False):
    """Euclidean norm over the last axis."""
    n = ((v * v).sum(-1)) ** 0.5 if not is_torch(v) else (v * v).sum(-1).sqrt()
    return n[..., None] if keepdims else n


def normalize(v, eps: float = _EPS):
    """``v / |v|`` over the last axis; a zero vector stays zero (no NaN, no division by zero)."""
    return v / _clamp_min(norm(v, keepdims=True), eps)


def identity_quat(shape=(), like=None):
    """Identity quaternions of shape ``shape + (4,)``, numpy or (if ``like`` is a tensor) torch."""
    if like is not None and is_torch(like):
        torch = sys.modules["torch"]
        q = torch.zeros(tuple(shape) + (4,), dtype=like.dtype, device=like.device)
        q[..., 0] = 1.0
        return q
    q = np.zeros(tuple(shape) + (4,))
    q[..., 0] = 1.0
    return q


def qnormalize(q, eps: float = _EPS):
    """Unit quaternion ``q / |q|``."""
    _check_last(q, 4, "qnormalize")
    return normalize(q, eps)


def qinv(q):
    """Inverse of a unit quaternion (negate x, y, z)."""
    _check_last(q, 4, "qinv")
    return q * _const(q, [1.0, -1.0, -1.0, -1.0])


def qmul(q, r):
    """Hamilton product ``q * r`` (apply r first, then q)."""
    q, r = _as_pair(q, r)
    _check_last(q, 4, "qmul")
    _check_last(r, 4, "qmul")
    w1, x1, y1, z1 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    w2, x2, y2, z2 = r[..., 0], r[..., 1], r[..., 2], r[..., 3]
    return _stack([
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ])


def qrot(q, v):
    """Rotate vectors ``v (..., 3)`` by unit quaternions ``q (..., 4)``: v + 2(w u×v + u×(u×v))."""
    q, v = _as_pair(q, v)
    _check_last(q, 4, "qrot")
    _check_last(v, 3, "qrot")
    u = q[..., 1:]
    uv = cross(u, v)
    uuv = cross(u, uv)
    return v + 2.0 * (q[..., :1] * uv + uuv)


def qbetween(v0, v1, eps: float = 1e-8):
    """Shortest-arc unit quaternion rotating the direction of ``v0`` onto that of ``v1``.

    normalise([|v0||v1| + v0.v1, v0 x v1]) as in HumanML3D. Two cases that formula leaves undefined
    are handled: antiparallel inputs get a 180-degree turn about an axis orthogonal to v0 (about +Y
    for horizontal vectors, which keeps headings yaw-only), and a zero-length input gives the identity.
    """
    v0, v1 = _as_pair(v0, v1)
    _check_last(v0, 3, "qbetween")
    _check_last(v1, 3, "qbetween")
    v0, v1 = v0 + 0.0 * v1, v1 + 0.0 * v0  # broadcast both to a common shape
    nn = norm(v0) * norm(v1)
    w = nn + dot(v0, v1)
    q = _cat([w[..., None], cross(v0, v1)])
    # Antiparallel: axis = v0 x X, or v0 x Z when v0 is along X.
    ax = cross(v0, _const(v0, [1.0, 0.0, 0.0]))
    az = cross(v0, _const(v0, [0.0, 0.0, 1.0]))
    use_z = (norm(ax) < 1e-6 * _clamp_min(norm(v0), _EPS))[..., None]
    axis = normalize(_where(use_z, az, ax))
    flip = _cat([w[..., None] * 0.0, axis])
    # |(w, v0 x v1)| = nn * 2 cos(angle/2): below eps * nn the direction of v0 x v1 is roundoff.
    anti = ((norm(q) <= eps * nn) & (nn > 0))[..., None]
    q = _where(anti, flip, q)
    zero = (nn <= 0)[..., None]
    q = _where(zero, identity_quat(like=q) + 0.0 * q, q)
    return qnormalize(q)


def matrix_from_q(q):
    """Rotation matrices ``(..., 3, 3)`` of quaternions (normalised first), ``M @ v == qrot(q, v)``."""
    _check_last(q, 4, "matrix_from_q")
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    two_s = 2.0 / _clamp_min((q * q).sum(-1), _EPS)
    rows = [
        1 - two_s * (y * y + z * z), two_s * (x * y - z * w), two_s * (x * z + y * w),
        two_s * (x * y + z * w), 1 - two_s * (x * x + z * z), two_s * (y * z - x * w),
        two_s * (x * z - y * w), two_s * (y * z + x * w), 1 - two_s * (x * x + y * y),
    ]
    m = _stack(rows)
    return m.reshape(tuple(q.shape[:-1]) + (3, 3))


def qfrom_matrix(m):
    """Unit quaternions (w >= 0) of rotation matrices ``(..., 3, 3)``; numerically stable branch choice."""
    if m.shape[-2:] != (3, 3):
        raise ValueError(f"qfrom_matrix: expected (..., 3, 3), got {tuple(m.shape)}")
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    sq = _stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22])
    q_abs = _clamp_min(sq, 0.0) ** 0.5
    # Row k is the quaternion scaled by 4 q_k; divide by the largest |q_k| (Shepperd's method).
    cands = _stack([
        _stack([q_abs[..., 0] ** 2, m21 - m12, m02 - m20, m10 - m01]),
        _stack([m21 - m12, q_abs[..., 1] ** 2, m10 + m01, m02 + m20]),
        _stack([m02 - m20, m10 + m01, q_abs[..., 2] ** 2, m12 + m21]),
        _stack([m10 - m01, m20 + m02, m21 + m12, q_abs[..., 3] ** 2]),
    ], axis=-2)
    cands = cands / (2.0 * _clamp_min(q_abs, 0.1))[..., None]
    best = q_abs.argmax(-1)
    if is_torch(m):
        idx = best[..., None, None].expand(tuple(best.shape) + (1, 4))
        q = cands.gather(-2, idx)[..., 0, :]
    else:
        q = np.take_along_axis(cands, best[..., None, None], axis=-2)[..., 0, :]
    q = q * _where(q[..., :1] < 0, -1.0 + 0.0 * q[..., :1], 1.0 + 0.0 * q[..., :1])
    return qnormalize(q)


def matrix_to_cont6d(m):
    """6-D rotation: the first two COLUMNS of ``m (..., 3, 3)`` concatenated -> ``(..., 6)``."""
    return _cat([m[..., :, 0], m[..., :, 1]])


def quaternion_to_cont6d(q):
    """Quaternions ``(..., 4)`` -> 6-D rotations ``(..., 6)`` (HumanML3D ``quaternion_to_cont6d``)."""
    return matrix_to_cont6d(matrix_from_q(q))


def cont6d_to_matrix(c):
    """6-D -> rotation matrix: x = n(c[0:3]); z = n(x × c[3:6]); y = z × x; M = [x y z] as columns."""
    _check_last(c, 6, "cont6d_to_matrix")
    x = normalize(c[..., 0:3])
    z = normalize(cross(x, c[..., 3:6]))
    y = cross(z, x)
    return _stack([x, y, z], axis=-1)


def cont6d_to_quaternion(c):
    """6-D rotations ``(..., 6)`` -> unit quaternions ``(..., 4)``."""
    return qfrom_matrix(cont6d_to_matrix(c))


def qyaw(angle):
    """Quaternions of rotations by ``angle`` (rad) about +Y: (cos a/2, 0, sin a/2, 0)."""
    xp = _xp(angle)
    half = angle * 0.5
    zero = half * 0.0
    return _stack([xp.cos(half), zero, xp.sin(half), zero])


def qfrom_axis_angle(aa):
    """Quaternions from axis-angle vectors ``(..., 3)`` (direction = axis, norm = angle in rad)."""
    _check_last(aa, 3, "qfrom_axis_angle")
    xp = _xp(aa)
    angle = norm(aa, keepdims=True)
    axis = normalize(aa)
    return _cat([xp.cos(angle * 0.5), xp.sin(angle * 0.5) * axis])


def qslerp(q0, q1, t):
    """Spherical interpolation between unit quaternions (shortest path); ``t`` broadcasts on leading dims."""
    q0, q1 = _as_pair(q0, q1)
    xp = _xp(q0)
    d = dot(q0, q1)
    q1 = q1 * _where(d < 0, -1.0 + 0.0 * d, 1.0 + 0.0 * d)[..., None]
    d = d * _where(d < 0, -1.0 + 0.0 * d, 1.0 + 0.0 * d)
    t = _as_pair(q0, t)[1][..., None]
    d = d.clip(-1.0, 1.0) if not is_torch(d) else d.clamp(-1.0, 1.0)
    theta = xp.arccos(d)[..., None]
    s = xp.sin(theta)
    small = s < 1e-6
    s_safe = _where(small, 1.0 + 0.0 * s, s)
    a = _where(small, 1.0 - t + 0.0 * s, xp.sin((1.0 - t) * theta) / s_safe)
    b = _where(small, t + 0.0 * s, xp.sin(t * theta) / s_safe)
    return qnormalize(a * q0 + b * q1)
