"""Tests of HumanML3D IK / FK and uniform_skeleton."""

import numpy as np
import pytest
import torch

from mic_sim.motion import (
    CANONICAL_BONE_LENGTHS,
    CANONICAL_OFFSETS,
    RAW_OFFSETS,
    bone_lengths,
    forward_kinematics,
    inverse_kinematics,
    offsets_from_joints,
    uniform_skeleton,
)
from mic_sim.motion import quaternion as Q
from mic_sim.motion.synthetic import synthetic_motion


def rest_pose():
    return forward_kinematics(Q.identity_quat((1, 22)), np.array([[0.0, 0.92, 0.0]]), CANONICAL_OFFSETS)[0]


def test_rest_pose_geometry():
    p = rest_pose()
    assert p[1, 0] > 0 and p[2, 0] < 0  # +X is the body's left
    assert p[10, 2] > p[7, 2]  # feet point forward (+Z)
    np.testing.assert_allclose(bone_lengths(p), CANONICAL_BONE_LENGTHS, atol=1e-12)


def test_rotation_at_k_rotates_bone_ending_at_k():
    p = rest_pose()
    shin = CANONICAL_BONE_LENGTHS[7]
    p[7] = p[4] + [0.0, 0.0, shin]  # left lower leg kicked forward, foot still pointing +Z
    p[10] = p[7] + [0.0, 0.0, CANONICAL_BONE_LENGTHS[10]]
    q = inverse_kinematics(np.stack([p, p, p]), smooth_forward=False)
    np.testing.assert_allclose(q[1, 4], [1, 0, 0, 0], atol=1e-12)  # thigh unchanged
    np.testing.assert_allclose(Q.qrot(q[1, 7], RAW_OFFSETS[7]), [0, 0, 1], atol=1e-12)  # the shin's bone
    # foot: global = identity, so its local rotation undoes the shin's
    np.testing.assert_allclose(Q.qmul(q[1, 7], q[1, 10]), [1, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(q[0, 0], [1, 0, 0, 0])  # frame-0 root quirk


def test_fk_inverts_ik_batched():
    rng = np.random.default_rng(0)
    j = np.stack([synthetic_motion(50, rng, heading0=h) for h in (0.3, 2.9)])
    q = inverse_kinematics(j)
    assert q.shape == (2, 50, 22, 4)
    rec = forward_kinematics(q, j[..., 0, :], offsets_from_joints(j)[:, None])
    np.testing.assert_allclose(rec, j, atol=1e-9)
    rec_t = forward_kinematics(torch.from_numpy(q), torch.from_numpy(j[..., 0, :]),
                               torch.from_numpy(CANONICAL_OFFSETS))
    np.testing.assert_allclose(rec_t.numpy(), rec, atol=1e-9)
    # the root heading quirk does not change positions
    q2 = inverse_kinematics(j, root_identity_frame0=False, hip_order_quirk=False)
    np.testing.assert_allclose(forward_kinematics(q2, j[..., 0, :], CANONICAL_OFFSETS), rec, atol=1e-9)
    assert not np.allclose(q2[:, 0, 0], q[:, 0, 0])


def test_uniform_skeleton_bone_lengths():
    rng = np.random.default_rng(1)
    scales = rng.uniform(0.75, 1.3, size=22)
    src = synthetic_motion(80, rng, offsets=CANONICAL_OFFSETS * scales[:, None]).astype(np.float32)
    out = uniform_skeleton(src)
    assert out.dtype == np.float32 and out.shape == src.shape
    bl = bone_lengths(out.astype(np.float64))
    assert bl.std(0).max() < 1e-6
    np.testing.assert_allclose(bl.mean(0), CANONICAL_BONE_LENGTHS, atol=2e-6)
    # bone directions are kept
    par = [0, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19]
    d_src = src[:, 1:] - src[:, par][:, 1:]
    d_out = out[:, 1:] - out[:, par][:, 1:]
    cos = (d_src * d_out).sum(-1) / np.linalg.norm(d_src, axis=-1) / np.linalg.norm(d_out, axis=-1)
    assert cos.min() > 1 - 1e-5
    # root trajectory scaled by the leg-length ratio: (|off5|+|off8|) target / source
    ratio = (CANONICAL_BONE_LENGTHS[5] + CANONICAL_BONE_LENGTHS[8]) / (
        CANONICAL_BONE_LENGTHS[5] * scales[5] + CANONICAL_BONE_LENGTHS[8] * scales[8])
    np.testing.assert_allclose(out[:, 0], src[:, 0] * ratio, rtol=1e-5, atol=1e-6)
    # batched and the ARCHITECTURE alias
    both = uniform_skeleton(np.stack([src, src]), offsets=CANONICAL_OFFSETS)
    np.testing.assert_allclose(both[1], out, atol=1e-6)


def test_zero_length_bone_raises():
    rng = np.random.default_rng(2)
    j = synthetic_motion(10, rng)
    j[4, 18] = j[4, 16]  # left elbow collapses onto the shoulder
    with pytest.raises(ValueError, match="zero-length bone 16->18 at frames \\[4\\]"):
        inverse_kinematics(j)
    with pytest.raises(ValueError):
        uniform_skeleton(j)
    j[4, 18] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        uniform_skeleton(j)
    with pytest.raises(ValueError):
        uniform_skeleton(np.zeros((5, 21, 3)))
