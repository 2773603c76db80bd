"""Criteria: foot skating rule, zone entries, simulation check (stand-in), success check, surrogates."""

from dataclasses import dataclass

import numpy as np
import pytest
import torch

from mic_sim.constraints import (
    FootSkatingCriterion,
    KeyframeHeight,
    SimulationCheckCriterion,
    SoftFootSkating,
    SuccessCriterion,
    ZoneEntryCriterion,
    constraint_kinds,
)


def sliding(t=11, step=0.03, height=0.01):
    j = np.zeros((1, t, 22, 3))
    j[0, :, 11, 1] = 0.3
    j[0, :, 10, 1] = height
    j[0, :, 10, 0] = step * np.arange(t)
    return j


def test_foot_skating_criterion_rule():
    c = FootSkatingCriterion(max_ratio=0.5)
    assert c.kind == "criterion"
    j = sliding()  # ratio 0.6 (see test_metrics_quality)
    assert c.violation(j)[0] == pytest.approx(0.1) and not c.success(j)[0]
    assert FootSkatingCriterion(max_ratio=0.6).success(j)[0]
    assert FootSkatingCriterion(0.0).violation(sliding(height=0.2))[0] == 0.0
    bad = j.copy()
    bad[0, 2, 3, 1] = np.inf
    assert np.isinf(c.violation(bad)[0]) and not c.success(bad)[0]
    with pytest.raises(ValueError):
        FootSkatingCriterion(1.5)


def test_soft_skating_surrogate_tracks_the_rule():
    s = FootSkatingCriterion(0.5).surrogate()
    assert isinstance(s, SoftFootSkating) and s.kind == "objective"
    fast, lifted = torch.from_numpy(sliding()), torch.from_numpy(sliding(height=0.3))
    assert s.loss(lifted).item() < 1e-6 < s.loss(fast).item()
    # torch replica of the hard ratio equals the numpy rule
    assert s.ratio_torch(fast).item() == pytest.approx(0.6)
    rng = np.random.default_rng(1)
    j = np.zeros((4, 30, 22, 3))
    j[:, :, [10, 11], 1] = rng.uniform(0, 0.08, (4, 30, 2))
    j[:, :, [10, 11], 0] = np.cumsum(rng.uniform(-0.06, 0.06, (4, 30, 2)), axis=1)
    lens = [30, 20, 9, 3]
    np.testing.assert_allclose(s.ratio_torch(torch.from_numpy(j), lens).numpy(),
                               FootSkatingCriterion().ratio(j, lens), atol=1e-12)
    x = fast.clone().requires_grad_(True)
    s.loss(x).sum().backward()
    assert x.grad[0, :, 10, 0].abs().sum() > 0  # slowing the sliding foot lowers the loss


def zone_walk():
    # pelvis walks x = -2 .. 2 and back: crosses the disc |(x, z)| < 0.5 twice
    x = np.concatenate([np.linspace(-2, 2, 21), np.linspace(2, -2, 21)[1:]])
    j = np.zeros((1, len(x), 22, 3))
    j[0, :, 0, 0] = x
    return j


def test_zone_entries_counts_events():
    j = zone_walk()
    c1 = ZoneEntryCriterion(center=(0.0, 0.0), radius=0.5, max_entries=1)
    assert c1.entries(j)[0] == 2
    assert c1.violation(j)[0] == 1.0 and not c1.success(j)[0]
    assert ZoneEntryCriterion((0.0, 0.0), 0.5, max_entries=2).success(j)[0]
    # only the first L frames count: the first pass only
    assert c1.entries(j, [21])[0] == 1 and c1.success(j, [21])[0]
    # starting inside counts as an entry
    assert c1.entries(j[:, 10:21])[0] == 1
    # a zone off the path is never entered
    assert ZoneEntryCriterion((0.0, 3.0), 0.5, 0).success(j)[0]


def test_zone_entries_surrogate():
    j = torch.from_numpy(zone_walk())
    s = ZoneEntryCriterion((0.0, 0.0), 0.5, max_entries=1).surrogate()
    assert s.success_torch(j).item() is False
    assert s.loss(j).item() == pytest.approx(1.0, abs=0.15)  # about one excess (soft) entry
    assert s.loss(j[:, :21]).item() < 0.15
    x = j.clone().requires_grad_(True)
    s.loss(x).sum().backward()
    assert torch.isfinite(x.grad).all() and x.grad[0, :, 0].abs().sum() > 0


@dataclass
class FakeResult:
    passed: bool
    reason: str
    score: float
    diagnostics: dict
    tracked_joints: np.ndarray


class StandIn:
    """Passes motions whose pelvis stays above 0.5 m; counts calls."""

    def __init__(self):
        self.calls = 0

    def __call__(self, joints, lengths):
        self.calls += 1
        out = []
        for j, L in zip(joints, lengths):
            low = float(np.maximum(0.5 - j[:L, 0, 1], 0).max())
            out.append(FakeResult(low == 0, "ok" if low == 0 else "fell", low, {}, j))
        return out


def test_simulation_check_criterion_with_stand_in():
    check = StandIn()
    c = SimulationCheckCriterion(check=check)
    j = np.zeros((3, 10, 22, 3))
    j[:, :, 0, 1] = 0.9
    j[1, 5, 0, 1] = 0.2
    j[2, 5, 0, 1] = 0.4999999
    np.testing.assert_array_equal(c.success(j), [True, False, False])
    v = c.violation(j)
    assert v[0] == 0.0 and v[1] == pytest.approx(0.3) and v[2] == pytest.approx(c.fail_floor)
    assert check.calls == 1  # violation after success on the same motions reuses the results
    assert c.results(j)[1].reason == "fell"
    c.success(j[:2])
    assert check.calls == 2
    assert c.surrogate() is None and c.kind == "criterion"
    bad = SimulationCheckCriterion(check=lambda j, L: [])
    with pytest.raises(RuntimeError, match="0 results"):
        bad.success(j)


def test_success_criterion_wraps_objective():
    obj = KeyframeHeight([1.0, 1.0, 1.0])
    c = SuccessCriterion(obj)
    j = np.zeros((2, 10, 22, 3))
    j[0, :, 15, 1] = 1.01
    j[1, :, 15, 1] = 1.2
    np.testing.assert_array_equal(c.success(j), [True, False])
    np.testing.assert_allclose(c.violation(j), [0.0, 0.2])
    assert c.surrogate() is obj and c.scope == obj.scope
    kinds = constraint_kinds([obj, c])
    assert kinds["objective"] == [obj] and kinds["criterion"] == [c]


def test_repeat_interleave_keeps_per_motion_targets_aligned():
    obj = KeyframeHeight(np.array([[1.0, 1.0, 1.0], [1.5, 1.5, 1.5]]))
    j = np.zeros((2, 10, 22, 3))
    j[0, :, 15, 1], j[1, :, 15, 1] = 1.0, 1.5
    cand = np.repeat(j, 3, axis=0)  # 3 candidates per motion, motion-major
    rep = obj.repeat_interleave(3)
    assert rep.targets.shape == (6, 3) and obj.targets.shape == (2, 3)
    np.testing.assert_allclose(rep.violation(cand), 0.0)
    sc = SuccessCriterion(obj).repeat_interleave(3)
    assert sc.success(cand).all()
    shared = KeyframeHeight([1.0, 1.0, 1.0])
    assert shared.repeat_interleave(4).targets.shape == (3,)
    sim = SimulationCheckCriterion(check=StandIn())
    assert sim.uses_simulation and sim.repeat_interleave(3) is sim and not obj.uses_simulation
