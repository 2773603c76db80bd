"""Ready-made criterion constraints and their differentiable surrogates.

- :class:`SuccessCriterion`: a task's binary success check (e.g. "all key-frame errors < 5 cm");
  surrogate = the task objective.
- :class:`FootSkatingCriterion`: the reference skating rule on contact + speed (§3.1) with a maximum
  ratio; surrogate = :class:`SoftFootSkating`.
- :class:`ZoneEntryCriterion`: "enter a zone at most k times" (an event count, paper Fig. 1);
  surrogate = :class:`SoftZoneEntries`.
- :class:`SimulationCheckCriterion`: the black-box MuJoCo check (``mic_sim.sim.SimulationCheck``,
  imported lazily); no surrogate unless the task gives one.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable

import numpy as np

from ..motion.skeleton import FEET, FPS, PELVIS
from .base import (
    Constraint,
    CriterionConstraint,
    ObjectiveConstraint,
    Scope,
    as_joints_batch,
    as_lengths,
    as_lengths_torch,
)
from .rules import SKATE_HEIGHT, SKATE_SPEED, SKATE_WINDOW, foot_skating_ratio, zone_entries

DEFAULT_MAX_SKATING = 0.1  # our choice: about the unconstrained-MDM level (0.09, spec §3.6)


class SuccessCriterion(CriterionConstraint):
    """Binary success check of an objective: violation = 0 on success, else the objective's error."""

    def __init__(self, objective: ObjectiveConstraint, name: str | None = None):
        if not isinstance(objective, ObjectiveConstraint):
            raise TypeError("SuccessCriterion wraps an ObjectiveConstraint")
        self.objective = objective
        self.name = name or f"{objective.name}-success"

    @property
    def scope(self) -> Scope:
        return self.objective.scope

    def violation(self, joints, lengths=None) -> np.ndarray:
        ok = self.objective.success(joints, lengths)
        v = self.objective.violation(joints, lengths)
        # a failed sample always has a strictly positive violation, even if its error rounds to 0
        return np.where(ok, 0.0, np.maximum(v, 1e-6))

    def success(self, joints, lengths=None) -> np.ndarray:
        return self.objective.success(joints, lengths)

    def surrogate(self) -> ObjectiveConstraint:
        return self.objective

    def repeat_interleave(self, m: int) -> SuccessCriterion:
        return SuccessCriterion(self.objective.repeat_interleave(m), self.name)


class SoftFootSkating(ObjectiveConstraint):
    """Differentiable stand-in for foot skating: mean_t,foot c_t * relu(v_t - 0.5) (m/s).

    c_t = sigmoid((0.05 - y_t)/s) * sigmoid((0.05 - y_{t+1})/s) is a soft two-frame contact with
    sharpness s = 1 cm; v_t the horizontal foot speed. success = the hard ratio <= max_ratio (torch
    replica of the rule, with the 5-frame zero-padded moving average).
    """

    def __init__(self, max_ratio: float = DEFAULT_MAX_SKATING, sharpness: float = 0.01,
                 name: str = "foot-skating-soft"):
        self.max_ratio, self.sharpness, self.name = float(max_ratio), float(sharpness), name

    @property
    def scope(self) -> Scope:
        return Scope(frames=None, joints=tuple(FEET))

    def _parts(self, joints, lengths):
        import torch

        j = joints
        lens = as_lengths_torch(lengths, j.shape[0], j.shape[1], j.device)
        p = j[:, :, list(FEET)]
        v = FPS * (p[:, 1:, :, [0, 2]] - p[:, :-1, :, [0, 2]]).pow(2).sum(-1).add(1e-12).sqrt()
        valid = (torch.arange(j.shape[1] - 1, device=j.device)[None] < (lens - 1)[:, None]).to(j.dtype)
        return p, v, valid, lens

    def loss(self, joints, lengths=None):
        import torch

        p, v, valid, _ = self._parts(joints, lengths)
        y = p[..., 1]
        c = torch.sigmoid((SKATE_HEIGHT - y[:, :-1]) / self.sharpness) * torch.sigmoid(
            (SKATE_HEIGHT - y[:, 1:]) / self.sharpness)
        per = (c * torch.relu(v - SKATE_SPEED)).mean(-1)  # (N, T-1)
        return (per * valid).sum(1) / valid.sum(1).clamp_min(1)

    def error(self, joints, lengths=None):
        return self.loss(joints, lengths)

    def ratio_torch(self, joints, lengths=None):
        """Hard skating ratio (the §3.1 rule) in torch, no gradient."""
        import torch

        with torch.no_grad():
            p, v, valid, lens = self._parts(joints, lengths)
            v = v * valid[..., None]
            k = torch.ones(1, 1, SKATE_WINDOW, dtype=v.dtype, device=v.device) / SKATE_WINDOW
            n, tm1, nf = v.shape
            vbar = torch.nn.functional.conv1d(v.permute(0, 2, 1).reshape(n * nf, 1, tm1), k,
                                              padding=SKATE_WINDOW // 2).reshape(n, nf, tm1).permute(0, 2, 1)
            y = p[..., 1]
            contact = (y[:, :-1] < SKATE_HEIGHT) & (y[:, 1:] < SKATE_HEIGHT)
            skate = (contact & (v > SKATE_SPEED) & (vbar > SKATE_SPEED)).any(-1) & (valid > 0)
            return skate.sum(1).to(v.dtype) / (lens - 1).clamp_min(1).to(v.dtype)

    def success_torch(self, joints, lengths=None):
        return self.ratio_torch(joints, lengths) <= self.max_ratio


class FootSkatingCriterion(CriterionConstraint):
    """Foot skating as a rule: ratio of skating transitions (§3.1) at most ``max_ratio``.

    violation = max(0, ratio - max_ratio); success iff ratio <= max_ratio.
    """

    def __init__(self, max_ratio: float = DEFAULT_MAX_SKATING, name: str = "foot-skating"):
        if not 0 <= max_ratio <= 1:
            raise ValueError(f"max_ratio must be in [0, 1], got {max_ratio}")
        self.max_ratio, self.name = float(max_ratio), name

    @property
    def scope(self) -> Scope:
        return Scope(frames=None, joints=tuple(FEET))

    def ratio(self, joints, lengths=None) -> np.ndarray:
        j = as_joints_batch(joints)
        finite = np.isfinite(j).all(axis=(1, 2, 3))
        return np.where(finite, foot_skating_ratio(np.nan_to_num(j), lengths), np.inf)

    def violation(self, joints, lengths=None) -> np.ndarray:
        return np.maximum(self.ratio(joints, lengths) - self.max_ratio, 0.0)

    def success(self, joints, lengths=None) -> np.ndarray:
        return self.ratio(joints, lengths) <= self.max_ratio

    def surrogate(self) -> ObjectiveConstraint:
        return SoftFootSkating(self.max_ratio)


class SoftZoneEntries(ObjectiveConstraint):
    """Differentiable entry count: s_t = sigmoid((r - d_t)/tau); E = s_0 + sum_t relu(s_t - s_{t-1}).

    loss = error = relu(E - k) (number of excess entries, soft); success = the hard count <= k.
    """

    def __init__(self, center, radius: float, max_entries: int, joint: int = PELVIS, tau: float = 0.05,
                 name: str = "zone-entries-soft"):
        self.center = tuple(float(c) for c in center)
        self.radius, self.max_entries = float(radius), int(max_entries)
        self.joint, self.tau = int(joint), float(tau)
        self.name = name

    @property
    def scope(self) -> Scope:
        return Scope(frames=None, joints=(self.joint,))

    def soft_entries(self, joints, lengths=None):
        import torch

        j = joints
        lens = as_lengths_torch(lengths, j.shape[0], j.shape[1], j.device)
        c = j.new_tensor(self.center)
        d = (j[:, :, self.joint, [0, 2]] - c).pow(2).sum(-1).add(1e-12).sqrt()
        valid = (torch.arange(j.shape[1], device=j.device)[None] < lens[:, None]).to(j.dtype)
        s = torch.sigmoid((self.radius - d) / self.tau) * valid
        return s[:, 0] + (torch.relu(s[:, 1:] - s[:, :-1]) * valid[:, 1:]).sum(1)

    def hard_entries(self, joints, lengths=None):
        import torch

        with torch.no_grad():
            j = joints
            lens = as_lengths_torch(lengths, j.shape[0], j.shape[1], j.device)
            d = (j[:, :, self.joint, [0, 2]] - j.new_tensor(self.center)).pow(2).sum(-1).sqrt()
            valid = torch.arange(j.shape[1], device=j.device)[None] < lens[:, None]
            inside = (d < self.radius) & valid
            return inside[:, 0].long() + (inside[:, 1:] & ~inside[:, :-1]).sum(1)

    def loss(self, joints, lengths=None):
        import torch

        return torch.relu(self.soft_entries(joints, lengths) - self.max_entries)

    def error(self, joints, lengths=None):
        return self.loss(joints, lengths)

    def success_torch(self, joints, lengths=None):
        return self.hard_entries(joints, lengths) <= self.max_entries


class ZoneEntryCriterion(CriterionConstraint):
    """Enter a disc zone (ground projection of ``joint``) at most ``max_entries`` times (paper Fig. 1).

    violation = max(0, entries - k) (an event count); success iff entries <= k.
    """

    def __init__(self, center, radius: float, max_entries: int = 1, joint: int = PELVIS,
                 name: str = "zone-entries"):
        if radius <= 0 or max_entries < 0:
            raise ValueError("ZoneEntryCriterion: radius > 0 and max_entries >= 0 required")
        self.center = tuple(float(c) for c in center)
        if len(self.center) != 2:
            raise ValueError("ZoneEntryCriterion: center is (x, z)")
        self.radius, self.max_entries = float(radius), int(max_entries)
        self.joint, self.name = int(joint), name

    @property
    def scope(self) -> Scope:
        return Scope(frames=None, joints=(self.joint,))

    def entries(self, joints, lengths=None) -> np.ndarray:
        return zone_entries(joints, lengths, self.center, self.radius, self.joint)

    def violation(self, joints, lengths=None) -> np.ndarray:
        j = as_joints_batch(joints)
        finite = np.isfinite(j).all(axis=(1, 2, 3))
        v = np.maximum(self.entries(np.nan_to_num(j), lengths) - self.max_entries, 0).astype(np.float64)
        return np.where(finite, v, np.inf)

    def success(self, joints, lengths=None) -> np.ndarray:
        return self.violation(joints, lengths) == 0

    def surrogate(self) -> ObjectiveConstraint:
        return SoftZoneEntries(self.center, self.radius, self.max_entries, self.joint)


class SimulationCheckCriterion(CriterionConstraint):
    """The physics check as a black-box criterion: success = passed; violation = 0 if passed, else
    max(score, ``fail_floor``) (the check's continuous score, lower is better).

    ``check``: a callable ``(joints (N,T,22,3), lengths) -> list[SimResult]``; by default
    ``mic_sim.sim.SimulationCheck(scene).check``, built lazily on first use. The last call's results are
    cached (keyed by the input bytes), so ``violation`` then ``success`` on the same motions simulate once.
    """

    uses_simulation = True

    def __init__(self, scene=None, check: Callable | None = None, name: str = "simulation-check",
                 surrogate: ObjectiveConstraint | None = None, fail_floor: float = 1e-3):
        self.scene, self._check, self.name = scene, check, name
        self._surrogate, self.fail_floor = surrogate, float(fail_floor)
        self._cache_key, self._cache = None, None

    @property
    def scope(self) -> Scope:
        return Scope(frames=None, joints=None)

    def _checker(self) -> Callable:
        if self._check is None:
            from ..sim import SimulationCheck  # lazy: sim pulls in MuJoCo

            self._check = SimulationCheck(scene=self.scene).check
        return self._check

    def results(self, joints, lengths=None) -> list:
        """The SimResult list for these motions (cached for the last input)."""
        j = as_joints_batch(joints).astype(np.float32)
        lens = as_lengths(lengths, j.shape[0], j.shape[1])
        key = hashlib.sha1(j.tobytes() + lens.tobytes()).hexdigest()
        if key != self._cache_key:
            res = list(self._checker()(j, lens))
            if len(res) != j.shape[0]:
                raise RuntimeError(f"{self.name}: check returned {len(res)} results for {j.shape[0]} motions")
            self._cache_key, self._cache = key, res
        return self._cache

    def violation(self, joints, lengths=None) -> np.ndarray:
        res = self.results(joints, lengths)
        out = []
        for r in res:
            score = float(getattr(r, "score", np.inf))
            score = score if np.isfinite(score) else np.inf
            out.append(0.0 if r.passed else max(score, self.fail_floor))
        return np.asarray(out, dtype=np.float64)

    def success(self, joints, lengths=None) -> np.ndarray:
        return np.array([bool(r.passed) for r in self.results(joints, lengths)], dtype=bool)

    def surrogate(self) -> ObjectiveConstraint | None:
        return self._surrogate

    def repeat_interleave(self, m: int) -> SimulationCheckCriterion:
        return self  # one scene for every candidate; the result cache stays shared


def constraint_kinds(constraints: list[Constraint]) -> dict[str, list[Constraint]]:
    """Split a list of constraints by kind (``{"objective": [...], "criterion": [...]}``)."""
    out: dict[str, list[Constraint]] = {"objective": [], "criterion": []}
    for c in constraints:
        if c.kind not in out:
            raise ValueError(f"constraint {c.name!r} has unknown kind {c.kind!r}")
        out[c.kind].append(c)
    return out
