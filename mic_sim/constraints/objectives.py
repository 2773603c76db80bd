"""Objective constraints of the benchmark tasks (differentiable torch losses on global joints).

Formulas from spec BENCHMARK-REFERENCE §2 (ProgMoGen eval configs): ``loss`` is the reference
optimisation loss, ``error`` the reference C.Err of one sample (metres), ``success_torch`` the success
rule (§3.4; HSI-1 is the reference rule, the others are MIC's "C.Err < tau" with tau = 0.05 m).

Frames: key frames 0, L//2, L-1 follow each motion's length L. Whole-sequence constraints (area,
plane) average over the first L frames by default; ``all_frames=True`` reproduces the reference,
which also counts the padding frames of its fixed 196-frame samples (§8.2).
"""

from __future__ import annotations

import numpy as np

from ..motion.skeleton import FEET, HEAD, LEFT_WRIST
from .base import ObjectiveConstraint, Scope, as_lengths_torch

KEYFRAME_NAMES = ("start", "mid", "end")


def _check(joints):
    import torch

    if not isinstance(joints, torch.Tensor):
        raise TypeError(f"expected joints as a torch.Tensor, got {type(joints).__name__}")
    if joints.ndim != 4 or tuple(joints.shape[-2:]) != (22, 3):
        raise ValueError(f"expected (N, T, 22, 3) joints, got {tuple(joints.shape)}")
    return joints


def keyframe_indices(keyframe, lengths):
    """Frame index per motion for ``"start"`` (0), ``"mid"`` (L//2), ``"end"`` (L-1) or an int."""
    import torch

    if keyframe == "start":
        return torch.zeros_like(lengths)
    if keyframe == "mid":
        return lengths // 2
    if keyframe == "end":
        return lengths - 1
    if isinstance(keyframe, (int, np.integer)):
        idx = torch.full_like(lengths, int(keyframe))
        if bool((idx >= lengths).any()) or int(keyframe) < 0:
            raise ValueError(f"key frame {keyframe} outside some motion's length")
        return idx
    raise ValueError(f"unknown key frame {keyframe!r}; use 'start', 'mid', 'end' or an int")


def resolve_keyframes(keyframes, length: int) -> tuple[int, ...]:
    """Concrete frame indices of ``keyframes`` for one length L (for scopes and plots)."""
    out = []
    for k in keyframes:
        out.append({"start": 0, "mid": length // 2, "end": length - 1}.get(k, k))
    return tuple(int(f) for f in out)


def _gather(joints, frames, joint: int):
    """joints (N, T, 22, 3), frames (N,) long -> (N, 3) positions of ``joint``."""
    import torch

    n = joints.shape[0]
    return joints[torch.arange(n, device=joints.device), frames, joint]


def _targets(targets: np.ndarray, n: int, like):
    import torch

    t = torch.as_tensor(np.asarray(targets), dtype=like.dtype, device=like.device)
    if t.ndim == 1:
        t = t[None].expand(n, -1)
    if t.shape[0] != n:
        raise ValueError(f"targets have {t.shape[0]} rows for {n} motions")
    return t


def _frame_mask(lengths, t: int, all_frames: bool, like):
    import torch

    if all_frames:
        return torch.ones((lengths.shape[0], t), dtype=like.dtype, device=like.device)
    return (torch.arange(t, device=like.device)[None, :] < lengths[:, None]).to(like.dtype)


def _batch_targets(targets, width: int, name: str) -> np.ndarray:
    arr = np.asarray(targets, dtype=np.float64)
    if arr.shape[-1] != width or arr.ndim not in (1, 2):
        raise ValueError(f"{name}: targets must be ({width},) or (N, {width}), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name}: targets must be finite")
    return arr


class KeyframeHeight(ObjectiveConstraint):
    """HSI-1: height (y) of one joint at key frames equals targets.

    loss = sum_k w_k (y(t_k) - h_k)^2 with w = (1, 2, 1) for (0, L//2, L-1) (the middle frame weighs
    x2, §2.1); error = mean_k |y(t_k) - h_k| (m); success iff every |error_k| < tol.
    """

    _batched = ("targets",)

    def __init__(self, targets, joint: int = HEAD, keyframes=KEYFRAME_NAMES, weights=(1.0, 2.0, 1.0),
                 tol: float = 0.05, length: int | None = None, name: str = "hsi1-head-height"):
        self.keyframes = tuple(keyframes)
        self.targets = _batch_targets(targets, len(self.keyframes), name)
        if len(weights) != len(self.keyframes):
            raise ValueError(f"{name}: {len(weights)} weights for {len(self.keyframes)} key frames")
        self.weights = tuple(float(w) for w in weights)
        self.joint, self.tol, self.length, self.name = int(joint), float(tol), length, name

    @property
    def scope(self) -> Scope:
        frames = None if self.length is None else resolve_keyframes(self.keyframes, int(self.length))
        return Scope(frames=frames, joints=(self.joint,))

    def _residuals(self, joints, lengths):
        j = _check(joints)
        lens = as_lengths_torch(lengths, j.shape[0], j.shape[1], j.device)
        y = [_gather(j, keyframe_indices(k, lens), self.joint)[:, 1] for k in self.keyframes]
        import torch

        return torch.stack(y, dim=1) - _targets(self.targets, j.shape[0], j)

    def loss(self, joints, lengths=None):
        r = self._residuals(joints, lengths)
        w = r.new_tensor(self.weights)
        return (w * r**2).sum(dim=1)

    def error(self, joints, lengths=None):
        return self._residuals(joints, lengths).abs().mean(dim=1)

    def success_torch(self, joints, lengths=None):
        return (self._residuals(joints, lengths).abs() < self.tol).all(dim=1)


class OverheadBarrier(ObjectiveConstraint):
    """HSI-2 (ProgMoGen "overhead barrier", §2.2): hinge terms in metres, not squared.

    loss_head = [relu(1.5 - y_head(0)) + relu(1.5 - y_head(L-1)) + relu(y_head(L//2) - 0.5)] / 3,
    loss_foot = [relu(y_lfoot(L//2) - 0) + relu(y_rfoot(L//2) - 0)] / 2; loss = error = their sum
    (the reference C.Err); success iff error < tol.
    """

    def __init__(self, head_high: float = 1.5, head_low: float = 0.5, foot_max: float = 0.0,
                 tol: float = 0.05, length: int | None = None, name: str = "hsi2-overhead-barrier"):
        self.head_high, self.head_low, self.foot_max = float(head_high), float(head_low), float(foot_max)
        self.tol, self.length, self.name = float(tol), length, name

    @property
    def scope(self) -> Scope:
        frames = None if self.length is None else resolve_keyframes(KEYFRAME_NAMES, int(self.length))
        return Scope(frames=frames, joints=(HEAD,) + tuple(FEET))

    def loss(self, joints, lengths=None):
        import torch

        j = _check(joints)
        lens = as_lengths_torch(lengths, j.shape[0], j.shape[1], j.device)
        t0, tm, te = (keyframe_indices(k, lens) for k in KEYFRAME_NAMES)
        relu = torch.relu
        head = (relu(self.head_high - _gather(j, t0, HEAD)[:, 1])
                + relu(self.head_high - _gather(j, te, HEAD)[:, 1])
                + relu(_gather(j, tm, HEAD)[:, 1] - self.head_low)) / 3
        foot = (relu(_gather(j, tm, FEET[0])[:, 1] - self.foot_max)
                + relu(_gather(j, tm, FEET[1])[:, 1] - self.foot_max)) / 2
        return head + foot

    def error(self, joints, lengths=None):
        return self.loss(joints, lengths)

    def success_torch(self, joints, lengths=None):
        return self.loss(joints, lengths) < self.tol


class AreaConstraint(ObjectiveConstraint):
    """HSI-3 limited area (§2.3): every joint inside |x - cx| < hx, |z - cz| < hz on every frame.

    loss = error = [mean relu(x-cx-hx) + mean relu(cx-hx-x) + mean relu(z-cz-hz) + mean relu(cz-hz-z)] / 4
    over joints and frames; success iff the largest violation over joints and frames < tol.
    """

    def __init__(self, center=(0.0, 0.0), half_size=(1.0, 1.0), joints=None, tol: float = 0.05,
                 all_frames: bool = False, name: str = "hsi3-limited-area"):
        self.center = tuple(float(c) for c in center)
        self.half_size = tuple(float(h) for h in half_size)
        if len(self.center) != 2 or len(self.half_size) != 2 or min(self.half_size) <= 0:
            raise ValueError(f"{name}: center (cx, cz) and positive half_size (hx, hz) expected")
        self.joints = None if joints is None else tuple(int(j) for j in joints)
        self.tol, self.all_frames, self.name = float(tol), bool(all_frames), name

    @property
    def scope(self) -> Scope:
        return Scope(frames=None, joints=self.joints)

    def _hinges(self, joints, lengths):
        import torch

        j = _check(joints)
        lens = as_lengths_torch(lengths, j.shape[0], j.shape[1], j.device)
        if self.joints is not None:
            j = j[:, :, list(self.joints)]
        (cx, cz), (hx, hz) = self.center, self.half_size
        x, z = j[..., 0], j[..., 2]
        h = torch.stack([torch.relu(x - cx - hx), torch.relu(cx - hx - x),
                         torch.relu(z - cz - hz), torch.relu(cz - hz - z)], dim=-1)  # (N, T, J, 4)
        return h, _frame_mask(lens, j.shape[1], self.all_frames, j)

    def loss(self, joints, lengths=None):
        h, m = self._hinges(joints, lengths)
        per = (h * m[:, :, None, None]).sum(dim=(1, 2)) / (m.sum(dim=1)[:, None] * h.shape[2])
        return per.mean(dim=1)

    def error(self, joints, lengths=None):
        return self.loss(joints, lengths)

    def max_violation(self, joints, lengths=None):
        """``(N,)`` torch: largest hinge over joints and (counted) frames."""
        h, m = self._hinges(joints, lengths)
        return (h.amax(dim=(2, 3)) * m).amax(dim=1)

    def success_torch(self, joints, lengths=None):
        return self.max_violation(joints, lengths) < self.tol


class PlaneConstraint(ObjectiveConstraint):
    """GEO-1 (§2.4): one joint (left wrist) on the plane A x + B y + C z + D = 0 on every frame.

    loss = mean_t (A x + B y + C z + D)^2 (unnormalised residual, as the reference);
    error = mean_t |A x + B y + C z + D| / ||(A, B, C)|| (m); success iff error < tol.
    """

    _batched = ("plane",)

    def __init__(self, plane, joint: int = LEFT_WRIST, tol: float = 0.05, all_frames: bool = False,
                 name: str = "geo1-wall"):
        self.plane = _batch_targets(plane, 4, name)
        if np.any(np.linalg.norm(np.atleast_2d(self.plane)[:, :3], axis=1) < 1e-9):
            raise ValueError(f"{name}: plane normal (A, B, C) must be non-zero")
        self.joint, self.tol, self.all_frames, self.name = int(joint), float(tol), bool(all_frames), name

    @property
    def scope(self) -> Scope:
        return Scope(frames=None, joints=(self.joint,))

    def _residual(self, joints, lengths):
        j = _check(joints)
        lens = as_lengths_torch(lengths, j.shape[0], j.shape[1], j.device)
        p = _targets(self.plane, j.shape[0], j)  # (N, 4)
        pos = j[:, :, self.joint]  # (N, T, 3)
        r = (pos * p[:, None, :3]).sum(-1) + p[:, None, 3]
        return r, p[:, :3].norm(dim=1), _frame_mask(lens, j.shape[1], self.all_frames, j)

    def loss(self, joints, lengths=None):
        r, _, m = self._residual(joints, lengths)
        return (r**2 * m).sum(1) / m.sum(1)

    def error(self, joints, lengths=None):
        r, norm, m = self._residual(joints, lengths)
        return (r.abs() * m).sum(1) / m.sum(1) / norm

    def success_torch(self, joints, lengths=None):
        return self.error(joints, lengths) < self.tol


class KeyframePositions(ObjectiveConstraint):
    """HOI-1 (§2.5): one joint (left wrist) at p0 on frame 0 and at p1 on frame L-1.

    loss = (||p(0) - p0||^2 + ||p(L-1) - p1||^2) / 2; error = sqrt(loss) (the RMS of the two
    distances, m); success iff both distances < tol.
    """

    _batched = ("targets",)

    def __init__(self, targets, joint: int = LEFT_WRIST, tol: float = 0.05, length: int | None = None,
                 name: str = "hoi1-wrist-keyframes"):
        self.targets = _batch_targets(targets, 6, name)
        self.joint, self.tol, self.length, self.name = int(joint), float(tol), length, name

    @property
    def scope(self) -> Scope:
        frames = None if self.length is None else (0, int(self.length) - 1)
        return Scope(frames=frames, joints=(self.joint,))

    def squared_distances(self, joints, lengths=None):
        """``(N, 2)`` torch squared distances at frame 0 and frame L-1."""
        import torch

        j = _check(joints)
        lens = as_lengths_torch(lengths, j.shape[0], j.shape[1], j.device)
        t = _targets(self.targets, j.shape[0], j)
        d0 = _gather(j, keyframe_indices("start", lens), self.joint) - t[:, :3]
        d1 = _gather(j, keyframe_indices("end", lens), self.joint) - t[:, 3:]
        return torch.stack([(d0**2).sum(-1), (d1**2).sum(-1)], dim=1)

    def distances(self, joints, lengths=None):
        """``(N, 2)`` torch distances at frame 0 and frame L-1."""
        return self.squared_distances(joints, lengths).sqrt()

    def loss(self, joints, lengths=None):
        return self.squared_distances(joints, lengths).mean(dim=1)

    def error(self, joints, lengths=None):
        return self.loss(joints, lengths).sqrt()

    def success_torch(self, joints, lengths=None):
        return (self.distances(joints, lengths) < self.tol).all(dim=1)


def travel_direction(pelvis_xz, length: int, half_window: int = 5, hips_xz=None) -> np.ndarray:
    """Unit floor-plane travel direction ``(2,)`` (x, z) of one motion at its mid frame L//2: the pelvis
    displacement over frames L//2 +- ``half_window``; if that is under 1 mm, the whole clip's; if that
    too, the normal of the hip axis ``hips_xz`` (left hip minus right hip at L//2). The HSI-2 bar lies
    across this direction (``mic_sim.bench.tasks.bar_placement`` is built on it)."""
    pel = np.asarray(pelvis_xz, dtype=np.float64)
    L = max(1, min(int(length), len(pel)))
    m = L // 2
    d = pel[min(L - 1, m + half_window)] - pel[max(0, m - half_window)]
    if np.linalg.norm(d) < 1e-3:
        d = pel[L - 1] - pel[0]
    if np.linalg.norm(d) < 1e-3:
        h = np.array([1.0, 0.0]) if hips_xz is None else np.asarray(hips_xz, dtype=np.float64)
        d = np.array([-h[1], h[0]])
    n = np.linalg.norm(d)
    return d / n if n > 0 else np.array([0.0, 1.0])


class BarClearance(ObjectiveConstraint):
    """HSI-2 scene surrogate (our addition, not ProgMoGen's or the paper's): pass *under* the bar.

    The bar of our HSI-2 scene (``mic_sim.bench.tasks``) lies at height ``height`` (radius
    ``radius``) through the motion's own pelvis (x, z) at L//2, across its direction of travel there
    (:func:`travel_direction`, held fixed for the gradient; the bar's centre moves with the pelvis).
    Body points are the 22 joints and the 21 bone midpoints, each a ball of ``body_radius`` (the
    head ``head_radius``: our humanoid's head sphere sits 5 cm above the head joint). A point whose
    ball reaches above the bar's underside while horizontally over the bar is in the slab the bar
    sweeps upwards; its depth is how far it must move to leave it, down or sideways:

        depth = min(relu(y + r - (height - radius)), relu(radius + r - |s|)),

    s = the point's horizontal distance from the bar's vertical plane, ``lead`` (m) widening the
    slab on both sides (so a body ducks before it reaches the bar). The bar's 3 m length is taken
    as infinite (bodies stay within about 1 m of their pelvis). loss = mean over the motion's frames
    of the summed depth; error = the largest depth (m); success iff error < tol.
    """

    def __init__(self, height: float = 1.0, radius: float = 0.03, body_radius: float = 0.10,
                 head_radius: float = 0.15, tol: float = 0.01, half_window: int = 5, lead: float = 0.0,
                 name: str = "hsi2-bar-clearance"):
        self.height, self.radius, self.lead = float(height), float(radius), float(lead)
        self.body_radius, self.head_radius = float(body_radius), float(head_radius)
        self.tol, self.half_window, self.name = float(tol), int(half_window), name

    @property
    def scope(self) -> Scope:
        return Scope(frames=None, joints=None)

    def depth(self, joints, lengths=None):
        """Per frame and point depths ``(N, T, 43)`` (0 on padding frames)."""
        import torch

        from ..motion.skeleton import PARENTS, PELVIS

        j = _check(joints)
        n, t = j.shape[:2]
        lens = as_lengths_torch(lengths, n, t, j.device)
        par = list(PARENTS[1:])
        pts = torch.cat([j, 0.5 * (j[:, :, 1:] + j[:, :, par])], dim=2)  # (N, T, 43, 3)
        r = torch.full((pts.shape[2],), self.body_radius, dtype=j.dtype, device=j.device)
        r[HEAD] = self.head_radius
        pel = j[:, :, PELVIS][..., [0, 2]].detach().cpu().numpy()
        hips = (j[:, :, 1] - j[:, :, 2])[..., [0, 2]].detach().cpu().numpy()
        lens_np = lens.cpu().numpy()
        d = np.stack([travel_direction(pel[i], int(lens_np[i]), self.half_window,
                                       hips[i, int(lens_np[i]) // 2]) for i in range(n)])
        d = torch.as_tensor(d, dtype=j.dtype, device=j.device)
        centre = _gather(j, lens // 2, PELVIS)[:, [0, 2]]  # (N, 2), with its gradient
        s = ((pts[..., [0, 2]] - centre[:, None, None]) * d[:, None, None]).sum(-1)
        up = torch.relu(pts[..., 1] + r - (self.height - self.radius))
        side = torch.relu(self.radius + r + self.lead - s.abs())
        depth = torch.minimum(up, side)
        return depth * _frame_mask(lens, t, False, j)[..., None]

    def loss(self, joints, lengths=None):
        dep = self.depth(joints, lengths)
        lens = as_lengths_torch(lengths, dep.shape[0], dep.shape[1], dep.device)
        return dep.sum(dim=(1, 2)) / lens.to(dep.dtype)

    def error(self, joints, lengths=None):
        return self.depth(joints, lengths).amax(dim=(1, 2))

    def success_torch(self, joints, lengths=None):
        return self.error(joints, lengths) < self.tol


class CompositeObjective(ObjectiveConstraint):
    """Weighted sum of objectives: loss = sum_k w_k loss_k, error = sum_k w_k error_k, success = all.

    The scope is the union (frames None if any part spans all frames). Used e.g. as the surrogate of a
    simulation check (task objective + soft foot skating).
    """

    def __init__(self, parts, weights=None, name: str = "composite"):
        self.parts = list(parts)
        if not self.parts or not all(isinstance(p, ObjectiveConstraint) for p in self.parts):
            raise ValueError("CompositeObjective needs at least one ObjectiveConstraint")
        self.weights = [1.0] * len(self.parts) if weights is None else [float(w) for w in weights]
        if len(self.weights) != len(self.parts):
            raise ValueError("CompositeObjective: one weight per part")
        self.name = name

    @property
    def scope(self) -> Scope:
        scopes = [p.scope for p in self.parts]
        frames = joints = None
        if all(s.frames is not None for s in scopes):
            frames = tuple(sorted({f for s in scopes for f in s.frames}))
        if all(s.joints is not None for s in scopes):
            joints = tuple(sorted({j for s in scopes for j in s.joints}))
        return Scope(frames=frames, joints=joints)

    def loss(self, joints, lengths=None):
        return sum(w * p.loss(joints, lengths) for w, p in zip(self.weights, self.parts))

    def error(self, joints, lengths=None):
        return sum(w * p.error(joints, lengths) for w, p in zip(self.weights, self.parts))

    def repeat_interleave(self, m: int) -> CompositeObjective:
        return CompositeObjective([p.repeat_interleave(m) for p in self.parts], self.weights, self.name)

    def success_torch(self, joints, lengths=None):
        out = self.parts[0].success_torch(joints, lengths)
        for p in self.parts[1:]:
            out = out & p.success_torch(joints, lengths)
        return out
