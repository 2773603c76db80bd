"""Goal relaxation transforms (GEO-1 plane fit + rigid map, HOI-1 relaxed segment + similarity)."""

import numpy as np
import pytest

from mic_sim.constraints import (
    KeyframePositions,
    PlaneConstraint,
    apply_rigid,
    fit_vertical_plane,
    goal_rigid_transform,
    plane_rigid_transform,
    relax_plane_goal,
    relax_segment_goal,
    relaxed_segment_goal,
)
from mic_sim.constraints.geometry import yaw_rotation


def test_fit_vertical_plane_exact():
    z = np.linspace(-1, 1, 30)
    pts = np.stack([2 - 0.5 * z, np.linspace(0.5, 1.5, 30), z], axis=1)  # x + 0.5 z - 2 = 0
    np.testing.assert_allclose(fit_vertical_plane(pts), [1, 0, 0.5, -2], atol=1e-12)


def test_plane_transform_maps_plane_onto_target():
    rng = np.random.default_rng(0)
    for _ in range(20):
        f = np.array([1.0, 0.0, rng.normal(), rng.normal()])
        g = np.array([1.0, 0.0, rng.normal() * 3, rng.normal()])
        r, t = plane_rigid_transform(f, g)
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(r[1], [0, 1, 0], atol=1e-12)
        # points on plane f land on plane g
        z, y = rng.normal(size=5), rng.normal(size=5)
        p = np.stack([-(f[2] * z + f[3]), y, z], axis=1)
        q = p @ r.T + t
        np.testing.assert_allclose(q @ g[:3] + g[3], 0, atol=1e-9)


def test_relax_plane_goal_zeroes_geo1_error_for_a_planar_wrist():
    # wrist moves on the wall x = 0.3 (any height); target wall from the reference draw (r=2, theta=1)
    r0, th = 2.0, 1.0
    x0, z0 = r0 * np.cos(th) + 1e-5, r0 * np.sin(th)
    target = np.array([1.0, 0.0, z0 / x0, -(x0**2 + z0**2) / x0])
    t = 25
    j = np.zeros((1, t, 22, 3))
    j[0, :, 20] = np.stack([np.full(t, 0.3), np.linspace(0.8, 1.2, t), np.linspace(-0.5, 0.7, t)], axis=1)
    j[0, :, 0] = [0.0, 0.9, 0.0]
    c = PlaneConstraint(target)
    assert c.violation(j)[0] > 0.5
    out = relax_plane_goal(j, [t], target)
    assert c.violation(out)[0] == pytest.approx(0.0, abs=1e-5)
    # rigid: pairwise distances kept, heights kept
    np.testing.assert_allclose(np.linalg.norm(out[0, :, 20] - out[0, :, 0], axis=-1),
                               np.linalg.norm(j[0, :, 20] - j[0, :, 0], axis=-1), atol=1e-5)
    np.testing.assert_allclose(out[..., 1], j[..., 1], atol=1e-6)


def test_hoi1_relaxed_goal_and_similarity():
    p0, p1 = np.array([0.0, 0.5, 0.2]), np.array([2.0, 0.5, 0.2])
    # predicted wrist segment: same centre, turned by 90 degrees
    q0, q1 = np.array([1.0, 0.3, -0.8]), np.array([1.0, 0.9, 1.2])
    relaxed = relaxed_segment_goal(p0, p1, q0, q1)
    np.testing.assert_allclose(relaxed, [[1.0, 0.5, -0.8], [1.0, 0.5, 1.2]], atol=1e-12)
    r, t = goal_rigid_transform(relaxed, np.stack([p0, p1]))
    np.testing.assert_allclose(apply_rigid(relaxed, r, t), np.stack([p0, p1]), atol=1e-6)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-9)  # same lengths -> pure rotation


def test_relax_segment_goal_rotates_the_motion_onto_the_targets():
    targets = np.array([0.0, 0.5, 0.2, 2.0, 0.5, 0.2])
    t = 30
    # wrist moves along the target segment rotated by 0.7 rad about its centre (1, *, 0.2)
    rot = yaw_rotation(0.7)
    centre = np.array([1.0, 0.0, 0.2])
    a = (np.array([0.0, 0.5, 0.2]) - centre) @ rot.T + centre
    b = (np.array([2.0, 0.5, 0.2]) - centre) @ rot.T + centre
    j = np.zeros((2, t, 22, 3))
    j[:, :, 20] = a + np.linspace(0, 1, t)[:, None] * (b - a)
    lengths = [t, t]
    c = KeyframePositions(targets)
    assert c.violation(j, lengths).min() > 0.5
    out = relax_segment_goal(j, lengths, targets)
    np.testing.assert_allclose(c.violation(out, lengths), 0.0, atol=1e-5)
    # a prediction with no XZ extent is left as is
    k = np.zeros((1, t, 22, 3))
    np.testing.assert_allclose(relax_segment_goal(k, [t], targets), k)
