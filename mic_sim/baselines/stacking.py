"""Stack per-sample constraints into batch constraints (row i = sample i), through the interface only.

Tasks define constraints per sample (each with its own targets and scene); methods run batches. A
:class:`StackedConstraint` evaluates sample i's constraint on its block of rows: one row per motion,
or ``m`` consecutive rows after ``repeat_interleave(m)`` (motion-major candidates, where sample i's
constraint is itself ``repeat_interleave(m)``-ed). The scope is the union of the samples' scopes.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..constraints.base import Scope

__all__ = ["StackedConstraint", "stack_constraints"]


def _union(values) -> tuple[int, ...] | None:
    if any(v is None for v in values):
        return None
    return tuple(sorted({int(x) for v in values for x in v}))


class StackedConstraint:
    """Sample i's constraint on rows [i*m, (i+1)*m) (``m`` = rows per sample, 1 unless repeated)."""

    def __init__(self, parts: Sequence, rows_per_sample: int = 1):
        parts = list(parts)
        if not parts:
            raise ValueError("StackedConstraint needs at least one constraint")
        kinds = {getattr(p, "kind", None) for p in parts}
        if len(kinds) != 1 or kinds - {"objective", "criterion"}:
            raise ValueError(f"stacked constraints must share one kind, got {sorted(map(str, kinds))}")
        self.parts, self.m = parts, int(rows_per_sample)
        self.kind = kinds.pop()
        self.name = parts[0].name
        self.uses_simulation = any(getattr(p, "uses_simulation", False) for p in parts)

    @property
    def scope(self) -> Scope:
        scopes = [p.scope for p in self.parts]
        return Scope(frames=_union([s.frames for s in scopes]), joints=_union([s.joints for s in scopes]))

    def row_scopes(self) -> list[Scope]:
        """One scope per row (sample i's scope on its ``m`` rows)."""
        return [p.scope for p in self.parts for _ in range(self.m)]

    def _blocks(self, n: int):
        if n != len(self.parts) * self.m:
            raise ValueError(f"{self.name}: {n} motions for {len(self.parts)} samples x {self.m} rows")
        return [slice(i * self.m, (i + 1) * self.m) for i in range(len(self.parts))]

    @staticmethod
    def _lens(lengths, sl):
        if lengths is None:
            return None
        if hasattr(lengths, "detach"):
            lengths = lengths.detach().cpu().numpy()
        return np.asarray(lengths)[sl]

    def _numpy(self, fn_name: str, joints, lengths) -> np.ndarray:
        j = np.asarray(joints)
        if j.ndim == 3:
            j = j[None]
        return np.concatenate(
            [
                np.asarray(getattr(p, fn_name)(j[sl], self._lens(lengths, sl)))
                for p, sl in zip(self.parts, self._blocks(j.shape[0]))
            ]
        )

    def violation(self, joints, lengths=None) -> np.ndarray:
        return self._numpy("violation", joints, lengths).astype(np.float64)

    def success(self, joints, lengths=None) -> np.ndarray:
        return self._numpy("success", joints, lengths).astype(bool)

    def loss(self, joints, lengths=None):
        if self.kind != "objective":
            raise AttributeError(f"{self.name}: a criterion has no loss()")
        import torch

        return torch.cat(
            [
                p.loss(joints[sl], self._lens(lengths, sl))
                for p, sl in zip(self.parts, self._blocks(joints.shape[0]))
            ]
        )

    def surrogate(self):
        if self.kind != "criterion":
            return None
        subs = [p.surrogate() if callable(getattr(p, "surrogate", None)) else None for p in self.parts]
        return None if any(s is None for s in subs) else StackedConstraint(subs, self.m)

    def repeat_interleave(self, m: int) -> StackedConstraint:
        parts = [p.repeat_interleave(m) if m > 1 else p for p in self.parts]
        return StackedConstraint(parts, self.m * int(m))

    def __repr__(self) -> str:
        return f"StackedConstraint(name={self.name!r}, kind={self.kind!r}, samples={len(self.parts)})"


def stack_constraints(per_sample: Sequence[Sequence]) -> list[StackedConstraint]:
    """K batch constraints from n samples' constraint lists (each of the same K, in the same order)."""
    per_sample = [list(c) for c in per_sample]
    if not per_sample:
        raise ValueError("no samples")
    k = len(per_sample[0])
    if any(len(c) != k for c in per_sample):
        raise ValueError("every sample must have the same number of constraints")
    out = []
    for j in range(k):
        parts = [c[j] for c in per_sample]
        names = {p.name for p in parts}
        if len(names) != 1:
            raise ValueError(f"constraint {j} differs in name across samples: {sorted(names)}")
        out.append(StackedConstraint(parts))
    return out
