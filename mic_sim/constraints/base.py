"""The one constraint interface shared by objectives and criteria (docs/ARCHITECTURE.md, constraints/).

A constraint has a ``name``, a ``kind`` ("objective" | "criterion"), a ``scope`` (the frames and joints
it concerns, convertible to the diagonal mask M_k over the 263-d features of the control allocator,
Eqs. 12-13) and two evaluations on joints ``(N, T, 22, 3)`` numpy with ``lengths (N,)``; the violation
is the paper's constraint evaluator v_d (energy E in Eq. 9, c~ = max(0, v_d) in Eq. 11):

- ``violation(joints, lengths) -> (N,) float >= 0`` (0 = satisfied; inf for non-finite input),
- ``success(joints, lengths) -> (N,) bool``.

An :class:`ObjectiveConstraint` adds a differentiable torch ``loss(joints, lengths) -> (N,)``. A
:class:`CriterionConstraint` promises only evaluation (a rule, an event count, a black-box program) and
may offer ``surrogate()``: a differentiable stand-in objective used by gradient-only baselines. The
surrogate belongs to the task definition, not to a method.

Targets stored on a constraint may have a leading batch axis (one row per motion) or none (shared by
all N motions being evaluated, e.g. MIC's candidate states for one sample); they broadcast.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from ..motion.skeleton import NUM_JOINTS

KINDS = ("objective", "criterion")


@dataclass(frozen=True)
class Scope:
    """Frames (feature rows = joint frames) and joints a constraint concerns; None = all.

    ``frames`` may hold negative indices (counted from the end of the F rows), as numpy does.
    """

    frames: tuple[int, ...] | None = None
    joints: tuple[int, ...] | None = None

    def __post_init__(self):
        if self.joints is not None:
            bad = [j for j in self.joints if not 0 <= int(j) < NUM_JOINTS]
            if bad:
                raise ValueError(f"Scope: joint indices out of range 0..21: {bad}")

    def feature_mask(self, num_frames: int) -> np.ndarray:
        """Boolean ``(num_frames, 263)`` mask of the feature channels in scope (for Eqs. 12-13)."""
        from ..motion.features import feature_mask

        frames = None if self.frames is None else [f for f in self.frames if -num_frames <= f < num_frames]
        if frames is not None and not frames:
            return np.zeros((num_frames, 263), dtype=bool)
        return feature_mask(num_frames, frames, self.joints)


def as_joints_batch(joints, name: str = "joints") -> np.ndarray:
    """Check joints ``(N, T, 22, 3)`` (a single ``(T, 22, 3)`` gets N = 1); return float64 numpy."""
    a = np.asarray(joints, dtype=np.float64)
    if a.ndim == 3:
        a = a[None]
    if a.ndim != 4 or a.shape[-2:] != (NUM_JOINTS, 3) or a.shape[1] < 1:
        raise ValueError(f"{name}: expected (N, T, 22, 3) joints, got shape {np.shape(joints)}")
    return a


def as_lengths(lengths, n: int, t: int) -> np.ndarray:
    """Check lengths ``(N,)`` ints in 1..T (None = T for every motion)."""
    if lengths is None:
        return np.full(n, t, dtype=np.int64)
    arr = np.asarray(lengths)
    if arr.ndim == 0:
        arr = np.full(n, int(arr))
    if arr.shape != (n,):
        raise ValueError(f"lengths: expected shape ({n},), got {arr.shape}")
    if not np.all(np.equal(np.mod(arr, 1), 0)):
        raise ValueError(f"lengths must be integers, got {arr}")
    arr = arr.astype(np.int64)
    if arr.min() < 1 or arr.max() > t:
        raise ValueError(f"lengths must lie in 1..{t} (the padded frame count), "
                         f"got min {arr.min()} max {arr.max()}")
    return arr


def as_lengths_torch(lengths, n: int, t: int, device):
    """Torch counterpart of :func:`as_lengths` (returns a long tensor on ``device``)."""
    import torch

    if isinstance(lengths, torch.Tensor):
        lengths = lengths.detach().cpu().numpy()
    return torch.as_tensor(as_lengths(lengths, n, t), device=device)


def valid_frame_mask(lengths: np.ndarray, t: int) -> np.ndarray:
    """``(N, T)`` bool, True on the first ``lengths[i]`` frames."""
    return np.arange(t)[None, :] < np.asarray(lengths)[:, None]


class Constraint(ABC):
    """Base of every constraint: name, kind, scope, violation, success (see module docstring)."""

    name: str = "constraint"
    kind: str = "criterion"
    uses_simulation: bool = False  # True for black-box physics checks (timed separately by callers)
    _batched: tuple[str, ...] = ()  # attributes that may hold per-motion target rows (N, k)

    def repeat_interleave(self, m: int) -> Constraint:
        """A copy whose per-motion target rows are each repeated ``m`` times, for evaluating ``m``
        motion-major candidates per motion in one call (shared targets are simply kept)."""
        import copy

        out = copy.copy(self)
        for attr in self._batched:
            v = getattr(self, attr)
            if isinstance(v, np.ndarray) and v.ndim == 2:
                setattr(out, attr, np.repeat(v, int(m), axis=0))
        return out

    @property
    @abstractmethod
    def scope(self) -> Scope:
        """Frames and joints this constraint concerns."""

    @abstractmethod
    def violation(self, joints, lengths=None) -> np.ndarray:
        """``(N,)`` float64 >= 0; 0 = satisfied; inf where the input is not finite."""

    @abstractmethod
    def success(self, joints, lengths=None) -> np.ndarray:
        """``(N,)`` bool."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, kind={self.kind!r})"


class ObjectiveConstraint(Constraint):
    """A constraint with a differentiable torch loss.

    Subclasses implement ``loss`` (the optimisation objective, as the reference defines it),
    ``error`` (the per-sample error in metres whose numpy value is ``violation``) and
    ``success_torch``. All three take joints ``(N, T, 22, 3)`` torch and ``lengths``.
    """

    kind = "objective"

    @abstractmethod
    def loss(self, joints, lengths=None):
        """Differentiable ``(N,)`` torch loss."""

    @abstractmethod
    def error(self, joints, lengths=None):
        """``(N,)`` torch error (>= 0) that ``violation`` reports."""

    @abstractmethod
    def success_torch(self, joints, lengths=None):
        """``(N,)`` torch bool."""

    def _eval_numpy(self, fn, joints, lengths, fill):
        import torch

        j = as_joints_batch(joints)
        lens = as_lengths(lengths, j.shape[0], j.shape[1])
        finite = np.isfinite(j).all(axis=(1, 2, 3))
        with torch.no_grad():
            out = fn(torch.from_numpy(np.nan_to_num(j)), lens).cpu().numpy()
        out = np.where(finite, out, fill)
        return out

    def violation(self, joints, lengths=None) -> np.ndarray:
        v = self._eval_numpy(self.error, joints, lengths, np.inf).astype(np.float64)
        return np.maximum(v, 0.0)

    def success(self, joints, lengths=None) -> np.ndarray:
        return self._eval_numpy(self.success_torch, joints, lengths, False).astype(bool)


class CriterionConstraint(Constraint):
    """A constraint that is only evaluated (numpy), possibly with a differentiable ``surrogate()``."""

    kind = "criterion"

    def surrogate(self) -> ObjectiveConstraint | None:
        """Differentiable stand-in for gradient-only methods, or None when the criterion offers none."""
        return None
