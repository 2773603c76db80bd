"""Compiled (numba) per-frame kernels of the simulation check: retargeting's joint chain, hinge
angles and FK (:mod:`mic_sim.sim.retarget`), and the per-step control setpoints (``check._upsample``).

``retarget.py`` states the method in vectorised numpy; these kernels do the same arithmetic frame by
frame in compiled loops, because per frame the work is a few hundred flops on 3x3 matrices and numpy
spends far more on calling than on computing. Vectors and matrices are tuples (3 and 9 floats, row
major) so the inner loops allocate nothing. They agree with the numpy path to ~1e-12
(``tests/test_sim_retarget.py``), not bit for bit: the summation order differs.

numba is optional at run time: without it (``AVAILABLE`` False) retargeting uses the numpy path.
Compiled functions are cached on disk (``cache=True``), so only the first run on a machine compiles.
"""

from __future__ import annotations

import math

import numpy as np

try:  # pragma: no cover - exercised by whichever path the environment has
    from numba import njit

    AVAILABLE = True
except ImportError:  # pragma: no cover
    AVAILABLE = False

    def njit(*args, **kwargs):
        def wrap(fn):
            return fn

        return wrap


_JIT = {"cache": True, "nogil": True}
JACOBI_SWEEPS = 30  # a cap: cyclic Jacobi converges quadratically, it stops at 1e-15 of the scale


@njit(**_JIT)
def _v(a, i):
    return (a[i, 0], a[i, 1], a[i, 2])


@njit(**_JIT)
def _m(a):
    """A (3,3) array view as a row-major 9-tuple."""
    return (a[0, 0], a[0, 1], a[0, 2], a[1, 0], a[1, 1], a[1, 2], a[2, 0], a[2, 1], a[2, 2])


@njit(**_JIT)
def _store(out, M):
    out[0, 0], out[0, 1], out[0, 2] = M[0], M[1], M[2]
    out[1, 0], out[1, 1], out[1, 2] = M[3], M[4], M[5]
    out[2, 0], out[2, 1], out[2, 2] = M[6], M[7], M[8]


@njit(**_JIT)
def _add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@njit(**_JIT)
def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@njit(**_JIT)
def _scale(a, s):
    return (a[0] * s, a[1] * s, a[2] * s)


@njit(**_JIT)
def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(**_JIT)
def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(**_JIT)
def _unit(a):
    n = math.sqrt(_dot(a, a))
    return _scale(a, 1.0 / max(n, 1e-9))


@njit(**_JIT)
def _col(M, j):
    return (M[j], M[3 + j], M[6 + j])


@njit(**_JIT)
def _mv(M, v):
    return (M[0] * v[0] + M[1] * v[1] + M[2] * v[2], M[3] * v[0] + M[4] * v[1] + M[5] * v[2],
            M[6] * v[0] + M[7] * v[1] + M[8] * v[2])


@njit(**_JIT)
def _t(M):
    """The transpose of a 9-tuple matrix."""
    return (M[0], M[3], M[6], M[1], M[4], M[7], M[2], M[5], M[8])


@njit(**_JIT)
def _mm(A, B):
    return (A[0] * B[0] + A[1] * B[3] + A[2] * B[6], A[0] * B[1] + A[1] * B[4] + A[2] * B[7],
            A[0] * B[2] + A[1] * B[5] + A[2] * B[8],
            A[3] * B[0] + A[4] * B[3] + A[5] * B[6], A[3] * B[1] + A[4] * B[4] + A[5] * B[7],
            A[3] * B[2] + A[4] * B[5] + A[5] * B[8],
            A[6] * B[0] + A[7] * B[3] + A[8] * B[6], A[6] * B[1] + A[7] * B[4] + A[8] * B[7],
            A[6] * B[2] + A[7] * B[5] + A[8] * B[8])


@njit(**_JIT)
def _columns(a, b, c):
    """The matrix with columns a, b, c."""
    return (a[0], b[0], c[0], a[1], b[1], c[1], a[2], b[2], c[2])


@njit(**_JIT)
def _rodrigues(k, s, c):
    """I + s K + c K K for the skew matrix K of k (K K = k k^T - |k|^2 I)."""
    kk = _dot(k, k)
    return (1.0 + c * (k[0] * k[0] - kk), -s * k[2] + c * k[0] * k[1], s * k[1] + c * k[0] * k[2],
            s * k[2] + c * k[1] * k[0], 1.0 + c * (k[1] * k[1] - kk), -s * k[0] + c * k[1] * k[2],
            -s * k[1] + c * k[2] * k[0], s * k[0] + c * k[2] * k[1], 1.0 + c * (k[2] * k[2] - kk))


@njit(**_JIT)
def _swing(a, b):
    """Minimal rotation taking unit a onto unit b (Rodrigues; a half turn for opposite vectors)."""
    c = _dot(a, b)
    if c < -1.0 + 1e-6:
        perp = _cross(a, (1.0, 0.0, 0.0))
        if math.sqrt(_dot(perp, perp)) < 1e-6:
            perp = _cross(a, (0.0, 1.0, 0.0))
        p = _unit(perp)
        return (2 * p[0] * p[0] - 1, 2 * p[0] * p[1], 2 * p[0] * p[2], 2 * p[1] * p[0], 2 * p[1] * p[1] - 1,
                2 * p[1] * p[2], 2 * p[2] * p[0], 2 * p[2] * p[1], 2 * p[2] * p[2] - 1)
    return _rodrigues(_cross(a, b), 1.0, 1.0 / (1.0 + c))


@njit(**_JIT)
def _bend_twist(S, d1, lower, sign, lo, hi):
    """``retarget._bend_twist`` for one frame (``lo``/``hi``: sines of the blend's bends)."""
    n = _scale(_cross(d1, _unit(lower)), sign)
    w = min(max((math.sqrt(_dot(n, n)) - lo) / (hi - lo), 0.0), 1.0)
    n = _unit(_sub(n, _scale(d1, _dot(n, d1))))
    y = _col(S, 1)
    phi = math.atan2(_dot(_cross(y, n), d1), _dot(y, n)) * w
    return _mm(_rodrigues(d1, math.sin(phi), 1.0 - math.cos(phi)), S)


@njit(**_JIT)
def _kabsch(rest, data, m):
    """Rotation best mapping the first ``m`` rest vectors ``(k,3)`` onto data ``(k,3)``: the optimum
    of Kabsch's problem by Horn's quaternion method (the unit eigenvector of the largest eigenvalue
    of a symmetric 4x4, by cyclic Jacobi sweeps). Same rotation as the SVD solution, also for
    coplanar vectors (the pelvis's hips and spine lie nearly in one plane); a LAPACK SVD per frame
    cost 10x more than the whole rest of the chain."""
    S = np.zeros((3, 3))
    for k in range(m):
        for i in range(3):
            for j in range(3):
                S[i, j] += rest[k, i] * data[k, j]
    A = np.empty((4, 4))
    A[0, 0] = S[0, 0] + S[1, 1] + S[2, 2]
    A[1, 1] = S[0, 0] - S[1, 1] - S[2, 2]
    A[2, 2] = -S[0, 0] + S[1, 1] - S[2, 2]
    A[3, 3] = -S[0, 0] - S[1, 1] + S[2, 2]
    A[0, 1] = A[1, 0] = S[1, 2] - S[2, 1]
    A[0, 2] = A[2, 0] = S[2, 0] - S[0, 2]
    A[0, 3] = A[3, 0] = S[0, 1] - S[1, 0]
    A[1, 2] = A[2, 1] = S[0, 1] + S[1, 0]
    A[1, 3] = A[3, 1] = S[2, 0] + S[0, 2]
    A[2, 3] = A[3, 2] = S[1, 2] + S[2, 1]
    V = np.eye(4)
    scale = 0.0
    for i in range(4):
        for j in range(4):
            scale = max(scale, abs(A[i, j]))
    for _ in range(JACOBI_SWEEPS):
        off = 0.0
        for i in range(3):
            for j in range(i + 1, 4):
                off = max(off, abs(A[i, j]))
        if off <= 1e-15 * scale:
            break
        for p in range(3):
            for q in range(p + 1, 4):
                apq = A[p, q]
                if abs(apq) <= 1e-300:
                    continue
                theta = (A[q, q] - A[p, p]) / (2.0 * apq)
                t = (1.0 if theta >= 0 else -1.0) / (abs(theta) + math.sqrt(theta * theta + 1.0))
                c = 1.0 / math.sqrt(t * t + 1.0)
                s = t * c
                for k in range(4):  # A <- J^T A J, V <- V J
                    akp, akq = A[k, p], A[k, q]
                    A[k, p], A[k, q] = c * akp - s * akq, s * akp + c * akq
                for k in range(4):
                    apk, aqk = A[p, k], A[q, k]
                    A[p, k], A[q, k] = c * apk - s * aqk, s * apk + c * aqk
                for k in range(4):
                    vkp, vkq = V[k, p], V[k, q]
                    V[k, p], V[k, q] = c * vkp - s * vkq, s * vkp + c * vkq
    best = 0
    for i in range(1, 4):
        if A[i, i] > A[best, best]:
            best = i
    w, x, y, z = V[0, best], V[1, best], V[2, best], V[3, best]
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y))


@njit(**_JIT)
def chain_frames(P, OFF, parents, bodies, kind, child, aim, bend_g, bend_sign, bend_lo, bend_hi, multi):
    """World rotations ``(T,22,3,3)`` of every body, frame by frame (``retarget_many``'s chain loop).

    Per body in ``bodies`` order (pelvis first): ``kind`` 0 = several children (``multi[j]`` their
    indices, -1 padded: Kabsch), 1 = a foot, 2 = a single child (swing, then the bend twist when
    ``bend_g[j]`` >= 0); ``aim[j]`` >= 0 aims past the child at that grandchild."""
    T = P.shape[0]
    Rw = np.zeros((T, 22, 3, 3))
    pos = np.zeros((22, 3))
    rest = np.empty((3, 3))
    data = np.empty((3, 3))
    for t in range(T):
        p, off = P[t], OFF[t]
        for b in range(bodies.shape[0]):
            j = bodies[b]
            par = parents[j]
            if par < 0:
                pj = _v(p, j)
            else:
                pj = _add(_v(pos, par), _mv(_m(Rw[t, par]), _v(off, j)))
            pos[j, 0], pos[j, 1], pos[j, 2] = pj
            if kind[j] == 0:
                m = 0
                while m < multi.shape[1] and multi[j, m] >= 0:
                    c = multi[j, m]
                    for i in range(3):
                        rest[m, i] = off[c, i]
                        data[m, i] = p[c, i] - pj[i]
                    m += 1
                _store(Rw[t, j], _kabsch(rest, data, m))
                continue
            c = child[j]
            if aim[j] >= 0:
                v = _unit(_sub(_v(p, aim[j]), pj))
                d = _unit(_add(_v(off, c), _v(off, aim[j])))
            else:
                v = _unit(_sub(_v(p, c), pj))
                d = _unit(_v(off, c))
            Rp = _m(Rw[t, par])
            if kind[j] == 1:
                h = (Rp[1], Rp[4], 0.0)
                if math.sqrt(_dot(h, h)) <= 1e-3:
                    h = _col(Rp, 1)
                lat = _unit(_sub(h, _scale(v, _dot(h, v))))
                ey = (0.0, 1.0, 0.0)
                G = _columns(v, lat, _cross(v, lat))
                H = _columns(d, ey, _cross(d, ey))
                R = _mm(G, _t(H))
            else:
                R = _mm(Rp, _swing(d, _mv(_t(Rp), v)))
                g = bend_g[j]
                if g >= 0:
                    R = _bend_twist(R, v, _sub(_v(p, g), _v(p, c)), bend_sign[j], bend_lo[j], bend_hi[j])
            _store(Rw[t, j], R)
    return Rw


@njit(**_JIT)
def local_euler(Rw, hinge, parents, ax):
    """Hinge angles ``(T,B,3)`` of the bodies ``hinge`` (``retarget.intrinsic_euler`` of each body's
    rotation relative to its parent); ``ax[b]`` = (i, j, k, parity) of its axis order."""
    T, B = Rw.shape[0], hinge.shape[0]
    out = np.empty((T, B, 3))
    for t in range(T):
        for b in range(B):
            j = hinge[b]
            L = _mm(_t(_m(Rw[t, parents[j]])), _m(Rw[t, j]))
            i, jj, k, s = ax[b, 0], ax[b, 1], ax[b, 2], float(ax[b, 3])
            out[t, b, 1] = math.asin(min(max(s * L[3 * i + k], -1.0), 1.0))
            out[t, b, 0] = math.atan2(-s * L[3 * jj + k], L[3 * k + k])
            out[t, b, 2] = math.atan2(-s * L[3 * i + jj], L[3 * i + i])
    return out


@njit(**_JIT)
def _axis_rotation(axis, angle):
    c, s = math.cos(angle), math.sin(angle)
    if axis == 0:
        return (1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
    if axis == 1:
        return (c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)
    return (c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)


@njit(**_JIT)
def fk_frames(root_pos, root_rot, angles, OFF, parents, body_of, orders):
    """``retarget.fk``: positions ``(T,22,3)`` and rotations ``(T,22,3,3)``; ``body_of[j]`` = the
    hinge index of joint j (-1: no hinges), ``orders[b]`` its three axis indices."""
    T = root_pos.shape[0]
    p = np.zeros((T, 22, 3))
    R = np.zeros((T, 22, 3, 3))
    for t in range(T):
        p[t, 0] = root_pos[t]
        R[t, 0] = root_rot[t]
        for j in range(1, 22):
            par = parents[j]
            Rp = _m(R[t, par])
            q = _add(_v(p[t], par), _mv(Rp, _v(OFF[t], j)))
            p[t, j, 0], p[t, j, 1], p[t, j, 2] = q
            b = body_of[j]
            if b >= 0:
                a = angles[t, b]
                L = _mm(_mm(_axis_rotation(orders[b, 0], a[0]), _axis_rotation(orders[b, 1], a[1])),
                        _axis_rotation(orders[b, 2], a[2]))
                _store(R[t, j], _mm(Rp, L))
            else:
                _store(R[t, j], Rp)
    return p, R


@njit(**_JIT)
def upsample_into(out, X, k):
    """``check._upsample``: out[n, f*k + s, c] = X[n, f, c] (1 - w_s) + X[n, f+1, c] w_s with
    w_s = (s+1)/k, the same operations in the same order (bit for bit), in one pass over ``out``
    (a strided view of the control array)."""
    n, T, d = X.shape
    for s in range(k):
        w = (s + 1) / k
        u = 1.0 - w
        for b in range(n):
            for f in range(T - 1):
                row = f * k + s
                for c in range(d):
                    out[b, row, c] = X[b, f, c] * u + X[b, f + 1, c] * w
