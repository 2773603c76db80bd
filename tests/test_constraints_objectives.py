"""Task objectives: hand-computed loss / C.Err, just-pass / just-fail, batching, gradients via decode."""

import numpy as np
import pytest
import torch

from mic_sim.constraints import (
    AreaConstraint,
    KeyframeHeight,
    KeyframePositions,
    OverheadBarrier,
    PlaneConstraint,
    Scope,
)
from mic_sim.motion.features import decode, feature_mask

T = 20


def still(n=1, t=T, xyz=(0.0, 1.0, 0.0)):
    j = np.zeros((n, t, 22, 3))
    j[...] = xyz
    return j


def test_hsi1_keyframe_height_values_and_thresholds():
    j = still(xyz=(0.0, 1.6, 0.0))
    c = KeyframeHeight([1.6, 1.6 - 0.049, 1.6 + 0.049], length=T)
    assert c.kind == "objective"
    # key frames 0, 10, 19: errors 0, 0.049, 0.049
    assert c.violation(j, [T])[0] == pytest.approx(2 * 0.049 / 3)
    assert c.success(j, [T])[0]
    lt = c.loss(torch.from_numpy(j), [T])
    assert lt.item() == pytest.approx(2 * 0.049**2 + 0.049**2)  # middle frame weighs x2
    assert not KeyframeHeight([1.6, 1.6 - 0.051, 1.6]).success(j, [T])[0]
    # key frames follow the length: L = 15 -> mid 7, end 14
    j[0, 7, 15, 1] = 1.0
    assert KeyframeHeight([1.6, 1.0, 1.6]).violation(j, [15])[0] == pytest.approx(0.0)
    assert KeyframeHeight([1.6, 1.0, 1.6]).violation(j, [T])[0] == pytest.approx(0.6 / 3)
    assert c.scope == Scope(frames=(0, 10, 19), joints=(15,))


def test_hsi1_batched_targets_and_nan_input():
    j = still(n=3, xyz=(0.0, 1.5, 0.0))
    targets = np.array([[1.5, 1.5, 1.5], [1.5, 1.4, 1.5], [1.0, 1.5, 1.5]])
    c = KeyframeHeight(targets)
    np.testing.assert_allclose(c.violation(j), [0.0, 0.1 / 3, 0.5 / 3])
    np.testing.assert_array_equal(c.success(j), [True, False, False])
    j[1, 3, 0, 0] = np.nan
    assert np.isinf(c.violation(j)[1]) and not c.success(j)[1]
    with pytest.raises(ValueError, match="rows"):
        c.violation(still(n=2))
    with pytest.raises(ValueError, match="targets"):
        KeyframeHeight([1.0, 2.0])


def barrier_motion(mid_head=0.45, lfoot=0.0, rfoot=0.0):
    j = still(xyz=(0.0, 1.6, 0.0))
    j[0, :, [10, 11], 1] = 0.0
    j[0, T // 2, 15, 1] = mid_head
    j[0, T // 2, 10, 1] = lfoot
    j[0, T // 2, 11, 1] = rfoot
    return j


def test_hsi2_overhead_barrier_hinges():
    c = OverheadBarrier()
    assert c.violation(barrier_motion())[0] == 0.0 and c.success(barrier_motion())[0]
    # head 0.149 above 0.5 at the mid frame -> 0.149 / 3 = 0.0497 (pass); 0.151 -> 0.0503 (fail)
    assert c.violation(barrier_motion(0.649))[0] == pytest.approx(0.149 / 3)
    assert c.success(barrier_motion(0.649))[0] and not c.success(barrier_motion(0.651))[0]
    # one foot 9 cm up: 0.09 / 2 = 0.045 (pass); both feet: 0.09 (fail)
    assert c.success(barrier_motion(lfoot=0.09))[0]
    assert c.violation(barrier_motion(lfoot=0.09, rfoot=0.09))[0] == pytest.approx(0.09)
    assert not c.success(barrier_motion(lfoot=0.09, rfoot=0.09))[0]
    # standing too low at the start: relu(1.5 - 1.2) / 3 = 0.1
    j = barrier_motion()
    j[0, 0, 15, 1] = 1.2
    assert c.loss(torch.from_numpy(j)).item() == pytest.approx(0.1)


def test_hsi3_area_mean_hinge_and_max_rule():
    c = AreaConstraint()
    j = still(xyz=(0.5, 1.0, 0.3))
    assert c.violation(j)[0] == 0.0 and c.success(j)[0]
    j[0, 4, 20, 0] = 1.049
    # one (joint, frame) 0.049 out: mean hinge = 0.049 / (T * 22) / 4; largest = 0.049 -> pass
    assert c.violation(j)[0] == pytest.approx(0.049 / (T * 22) / 4)
    assert c.success(j)[0]
    j[0, 4, 20, 2] = -1.051
    assert not c.success(j)[0]
    assert c.violation(j)[0] == pytest.approx((0.049 + 0.051) / (T * 22) / 4)
    # frames past L are ignored unless all_frames (the reference's 196-frame protocol)
    k = still(xyz=(0.5, 1.0, 0.3))
    k[0, 15:, :, 0] = 3.0
    assert c.violation(k, [15])[0] == 0.0 and c.success(k, [15])[0]
    ca = AreaConstraint(all_frames=True)
    assert ca.violation(k, [15])[0] == pytest.approx(2.0 * 5 / T / 4)
    assert not ca.success(k, [15])[0]


def test_geo1_plane_distance_and_unnormalised_loss():
    c = PlaneConstraint([1.0, 0.0, 0.0, -1.0])  # wall x = 1
    j = still(xyz=(1.04, 1.0, 0.0))
    assert c.violation(j)[0] == pytest.approx(0.04) and c.success(j)[0]
    assert not c.success(still(xyz=(1.06, 1.0, 0.0)))[0]
    # tilted wall x + z = 2 (normal not unit): distance = |r| / sqrt(2), loss = mean r^2
    c2 = PlaneConstraint([1.0, 0.0, 1.0, -2.0])
    j2 = still(xyz=(1.03, 0.5, 1.03))
    assert c2.violation(j2)[0] == pytest.approx(0.06 / np.sqrt(2))
    assert c2.loss(torch.from_numpy(j2)).item() == pytest.approx(0.06**2)
    # only the left wrist counts
    j2[:, :, 0] = 10.0
    assert c2.violation(j2)[0] == pytest.approx(0.06 / np.sqrt(2))


def test_hoi1_two_keyframe_rms():
    p0, p1 = np.array([0.0, 0.5, 0.2]), np.array([2.0, 0.5, 0.2])
    c = KeyframePositions(np.concatenate([p0, p1]), length=T)
    j = still()
    j[0, 0, 20] = p0 + [0.03, 0.0, 0.0399]  # 0.0499 away
    j[0, T - 1, 20] = p1 + [0.0, 0.03, 0.0]
    d0 = np.hypot(0.03, 0.0399)
    assert c.violation(j, [T])[0] == pytest.approx(np.sqrt((d0**2 + 0.03**2) / 2))
    assert c.loss(torch.from_numpy(j), [T]).item() == pytest.approx((d0**2 + 0.03**2) / 2)
    assert c.success(j, [T])[0]
    j[0, 0, 20] = p0 + [0.03, 0.0, 0.0401]  # 0.0501 away -> fail
    assert not c.success(j, [T])[0]
    assert c.scope.frames == (0, T - 1)


@pytest.mark.parametrize("make", [
    lambda: KeyframeHeight([1.0, 0.5, 1.0]),
    lambda: OverheadBarrier(),
    lambda: AreaConstraint(half_size=(0.05, 0.05)),
    lambda: PlaneConstraint([1.0, 0.0, 0.3, -0.5]),
    lambda: KeyframePositions([0.0, 0.5, 0.2, 1.0, 0.5, 0.2]),
])
def test_losses_differentiable_through_decode(make):
    gen = torch.Generator().manual_seed(0)
    feats = (0.1 * torch.randn(2, 30, 263, generator=gen, dtype=torch.float64))
    feats[..., 3] += 0.9  # root height
    feats.requires_grad_(True)
    lengths = [30, 22]
    c = make()
    loss = c.loss(decode(feats), lengths)
    assert loss.shape == (2,)
    loss.sum().backward()
    g = feats.grad
    assert torch.isfinite(g).all() and g.abs().sum() > 0
    # rows past each length cannot move a frame inside it (decode is causal)
    assert g[1, 22:].abs().max() == 0
    # violation (numpy) equals error (torch) on the decoded joints
    with torch.no_grad():
        j = decode(feats)
        np.testing.assert_allclose(c.violation(j.numpy(), lengths), c.error(j, lengths).numpy(), rtol=1e-6)
    # finite-difference check of one entry of the loss gradient
    i = tuple(int(x) for x in torch.nonzero(g[0].abs() > 1e-6)[0])
    eps = 1e-6
    with torch.no_grad():
        fp, fm = feats.clone(), feats.clone()
        fp[(0,) + i] += eps
        fm[(0,) + i] -= eps
        fd = (c.loss(decode(fp), lengths)[0] - c.loss(decode(fm), lengths)[0]) / (2 * eps)
    assert fd.item() == pytest.approx(g[(0,) + i].item(), rel=1e-4, abs=1e-8)


def test_scope_feature_mask_matches_motion_feature_mask():
    s = KeyframeHeight([1, 1, 1], length=20).scope
    np.testing.assert_array_equal(s.feature_mask(30), feature_mask(30, [0, 10, 19], [15]))
    m = s.feature_mask(30)
    assert m.shape == (30, 263) and m[10].any() and not m[11].any()
    assert AreaConstraint().scope.feature_mask(5).all()
    # key frames beyond F rows are dropped, not an error
    assert not Scope(frames=(40,), joints=(15,)).feature_mask(30).any()
    with pytest.raises(ValueError):
        Scope(joints=(22,))


def test_composite_objective_sums_and_requires_all():
    from mic_sim.constraints import CompositeObjective

    a = KeyframeHeight([1.0, 1.0, 1.0], length=T)
    b = PlaneConstraint([1.0, 0.0, 0.0, -1.0])
    c = CompositeObjective([a, b], weights=[1.0, 2.0])
    j = still(xyz=(1.04, 1.0, 0.0))
    assert c.violation(j)[0] == pytest.approx(2 * 0.04)
    assert c.loss(torch.from_numpy(j)).item() == pytest.approx(2 * 0.04**2)
    assert c.success(j)[0]
    j[0, :, 15, 1] = 1.2
    assert not c.success(j)[0]  # the height part fails
    assert c.scope == Scope(frames=None, joints=(15, 20))
    with pytest.raises(ValueError):
        CompositeObjective([])


def _walker(t=41, head_y=1.6, speed=0.05):
    """Every joint on a vertical line over the pelvis (x = 0), walking along +z; the head at head_y."""
    j = np.zeros((1, t, 22, 3))
    j[..., 2] = (np.arange(t) * speed)[None, :, None]
    j[..., 1] = np.linspace(0.0, head_y, 22)[None, None, :]
    j[:, :, 15, 1] = head_y
    return j


def test_bar_clearance_hand_computed_depth():
    from mic_sim.constraints import BarClearance

    bar = BarClearance(height=1.0, radius=0.03, body_radius=0.10, head_radius=0.15)
    j = _walker()
    # Mid frame 20: the bar plane is z = 1.0 (the pelvis there); every point is on it (s = 0), so the
    # side escape is 0.03 + r and the upward one y + r - 0.97: the head's min(1.6 + 0.15 - 0.97,
    # 0.18) = 0.18 is the deepest. Frames whose |s| >= 0.03 + 0.15 are clear.
    err = bar.error(torch.tensor(j))
    assert float(err[0]) == pytest.approx(0.18, abs=1e-9)
    dep = bar.depth(torch.tensor(j))[0].numpy()
    s = np.abs(np.arange(41) * 0.05 - 1.0)
    assert np.all(dep[s >= 0.18 + 1e-9] == 0)
    assert dep[20, 15] == pytest.approx(0.18)
    # the same body crouched below the bar's underside less the margins: clear everywhere
    low = _walker(head_y=0.97 - 0.15 - 1e-3)
    assert float(bar.error(torch.tensor(low))[0]) == 0.0
    assert bool(bar.success(low)[0]) and not bool(bar.success(j)[0])


def test_bar_clearance_gradient_ducks_or_steps_aside():
    from mic_sim.constraints import BarClearance

    bar = BarClearance(height=1.0, radius=0.03)
    j = _walker(head_y=1.05)
    j[:, :, 15, 2] += 0.12  # the head leans 12 cm ahead of the pelvis: sideways escape is shorter
    x = torch.tensor(j, requires_grad=True)
    bar.loss(x).backward()
    g = x.grad[0, 20, 15]
    # head at frame 20: s = 0.12, up = 1.05 + 0.15 - 0.97 = 0.23, side = 0.18 - 0.12 = 0.06 -> the loss
    # pushes it further ahead (descent direction +z), not down
    assert float(g[2]) < 0 and float(g[1]) == 0
    j2 = _walker(head_y=1.0)  # a head 3 cm above the underside on the bar plane: duck
    x2 = torch.tensor(j2, requires_grad=True)
    bar.loss(x2).backward()
    assert float(x2.grad[0, 20, 15, 1]) > 0


def test_travel_direction_is_the_bar_policy():
    from mic_sim.bench.tasks import bar_placement
    from mic_sim.constraints import travel_direction

    rng = np.random.default_rng(0)
    j = np.cumsum(rng.normal(size=(60, 22, 3)) * 0.05, axis=0)
    d = travel_direction(j[:, 0][:, [0, 2]], 60, hips_xz=j[30, 1, [0, 2]] - j[30, 2, [0, 2]])
    _, _, yaw = bar_placement(j, 60)
    # the bar runs along (cos yaw, sin yaw) = (-dz, dx)
    assert np.allclose([np.cos(yaw), np.sin(yaw)], [-d[1], d[0]])


def test_bar_clearance_lead_widens_the_slab():
    from mic_sim.constraints import BarClearance

    j = torch.tensor(_walker())  # walking 5 cm per frame; the bar plane at z = 1.0 (frame 20)
    narrow = BarClearance(body_radius=0.10, head_radius=0.15).depth(j)[0].amax(dim=1).numpy()
    wide = BarClearance(body_radius=0.10, head_radius=0.15, lead=0.3).depth(j)[0].amax(dim=1).numpy()
    s = np.abs(np.arange(41) * 0.05 - 1.0)
    assert np.all(narrow[s >= 0.18 + 1e-9] == 0)
    # with the lead the head must be low out to |s| < 0.03 + 0.15 + 0.3 = 0.48
    assert np.all(wide[s < 0.48 - 1e-9] > 0) and np.all(wide[s >= 0.48 + 1e-9] == 0)
    # frame 11: s = 0.45, only the head's ball (0.15) reaches: depth = 0.48 - 0.45 (side < up)
    assert wide[11] == pytest.approx(0.03, abs=1e-9)
