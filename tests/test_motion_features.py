"""Tests of the 263-D HumanML3D codec: layout, quirks, round trip, torch path, masks."""

from pathlib import Path

import numpy as np
import pytest
import torch

from mic_sim.motion import (
    CANONICAL_OFFSETS,
    FEATURE_SLICES,
    canonicalize,
    decode,
    encode,
    feature_mask,
    forward_kinematics,
    local_vel_slice,
    ric_slice,
    rot6d_slice,
    uniform_skeleton,
)
from mic_sim.motion import quaternion as Q
from mic_sim.motion.retarget import inverse_kinematics
from mic_sim.motion.synthetic import synthetic_motion

FIXTURE = Path(__file__).parent / "fixtures" / "real_clips.npz"
UPPER = [3, 6, 9, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21]


def rest_pose(root_height=0.92):
    quats = Q.identity_quat((1, 22))
    return forward_kinematics(quats, np.array([[0.0, root_height, 0.0]]), CANONICAL_OFFSETS)[0]


def static_clip(pose, T, heading=0.0, step=0.0, origin=(0.3, 0.0, -0.2)):
    """``pose`` turned by ``heading`` about +Y, moving ``step`` m/frame along its facing direction."""
    fwd = np.array([np.sin(heading), 0.0, np.cos(heading)])
    p = Q.qrot(Q.qyaw(np.array(heading)), pose)
    return p[None] + np.asarray(origin) + step * np.arange(T)[:, None, None] * fwd


def twisted_pose(angle=0.7):
    p = rest_pose()
    p[UPPER] = Q.qrot(Q.qyaw(np.array(angle)), p[UPPER] - p[0]) + p[0]
    return p


def test_slices_cover_263():
    covered = np.concatenate([np.arange(263)[s] for s in FEATURE_SLICES.values()])
    assert np.array_equal(np.sort(covered), np.arange(263))
    assert ric_slice(1) == slice(4, 7) and ric_slice(21) == slice(64, 67)
    assert rot6d_slice(21) == slice(187, 193) and local_vel_slice(21) == slice(256, 259)


def test_round_trip_synthetic():
    rng = np.random.default_rng(1)
    for heading0 in (0.0, 2.5, -1.2):
        j = synthetic_motion(100, rng, heading0=heading0, turn_rate=0.6) + np.array([1.0, 0.3, -2.0])
        f = encode(j)
        assert f.shape == (99, 263) and f.dtype == np.float32
        rec = decode(f)
        assert rec.shape == (99, 22, 3)
        err = np.linalg.norm(rec - canonicalize(j)[:-1], axis=-1)
        assert err.mean() < 1e-4 and err.max() < 1e-3


def test_batched_encode_equals_per_clip():
    rng = np.random.default_rng(2)
    clips = np.stack([synthetic_motion(40, rng, heading0=h) for h in (0.0, 1.0, -2.0)])
    fb = encode(clips)
    assert fb.shape == (3, 39, 263)
    for i in range(3):
        np.testing.assert_allclose(fb[i], encode(clips[i]), atol=1e-6)
    np.testing.assert_allclose(decode(fb)[1], decode(fb[1]), atol=1e-6)


@pytest.mark.skipif(not FIXTURE.exists(), reason="tests/fixtures/real_clips.npz not present")
def test_round_trip_real_clips():
    with np.load(FIXTURE) as z:
        keys = sorted(k for k in z.files if k.startswith("joints_"))
        assert keys, "fixture has no joints_<i> arrays"
        for k in keys:
            j = uniform_skeleton(z[k])
            rec = decode(encode(j))
            err = np.linalg.norm(rec - canonicalize(j)[:-1], axis=-1)
            assert err.mean() < 1e-4, k


def test_canonicalize_floor_origin_and_facing():
    heading = 2.2  # facing away from +Z, so the turn matters
    j = static_clip(twisted_pose(), 10, heading, step=0.03) + np.array([0, 0.5, 0])
    c = canonicalize(j)
    assert abs(c[..., 1].min()) < 1e-9
    assert np.allclose(c[0, 0, [0, 2]], 0.0, atol=1e-9)
    # correct (r_hip, l_hip, r_sdr, l_sdr) order: across = (P2 - P1) + (P17 - P16), forward = y x across
    across = (c[0, 2] - c[0, 1]) + (c[0, 17] - c[0, 16])
    fwd = np.cross([0, 1, 0], across)
    assert np.allclose(fwd / np.linalg.norm(fwd), [0, 0, 1], atol=1e-9)
    # the rigid motion is preserved (same relative geometry)
    assert np.allclose(np.linalg.norm(c[3] - c[3, 0], axis=-1), np.linalg.norm(j[3] - j[3, 0], axis=-1))


def test_root_and_ric_channels():
    rng = np.random.default_rng(3)
    j = synthetic_motion(60, rng, heading0=0.4)
    c = canonicalize(j)
    f = encode(c, canonical=True)
    np.testing.assert_allclose(f[:, 3], c[:-1, 0, 1], atol=1e-6)  # root_y = pelvis height
    np.testing.assert_allclose(f, encode(j), atol=1e-5)  # canonical=True skips only canonicalisation


def test_known_channels_static_heading():
    """Body facing heading phi, walking straight at s m/frame (canonical=True so the heading stays)."""
    phi, s, T = 1.1, 0.05, 30
    pose = rest_pose()
    j = static_clip(pose, T, phi, step=s)
    f = encode(j, canonical=True).astype(np.float64)
    rel = pose - pose[0] * np.array([1, 0, 1])
    # frames >= 1: heading yaw(-phi) undoes the turn, so ric is the rest pose relative to the root
    np.testing.assert_allclose(f[5, 4:67].reshape(21, 3), rel[1:], atol=1e-6)
    # frame 0 keeps the identity root rotation (quirk): ric is the turned pose
    np.testing.assert_allclose(f[0, 4:67].reshape(21, 3), Q.qrot(Q.qyaw(np.array(phi)), rel)[1:], atol=1e-6)
    # rot_vel[0] is the half angle from identity to yaw(-phi); then no turning
    assert abs(f[0, 0] - (-phi / 2)) < 1e-6
    np.testing.assert_allclose(f[1:, 0], 0.0, atol=1e-6)
    # lin_vel uses the heading of t+1 (so also row 0): straight ahead
    np.testing.assert_allclose(f[:, 1:3], np.tile([0.0, s], (T - 1, 1)), atol=1e-6)
    # local_vel uses the heading of t: row 0 is the global displacement, later rows straight ahead
    lv = f[:, 193:259].reshape(T - 1, 22, 3)
    step0 = s * np.array([np.sin(phi), 0, np.cos(phi)])
    np.testing.assert_allclose(lv[0], np.tile(step0, (22, 1)), atol=1e-6)
    np.testing.assert_allclose(lv[3], np.tile([0.0, 0.0, s], (22, 1)), atol=1e-6)
    np.testing.assert_allclose(f[:, 3], pose[0, 1], atol=1e-6)
    # rot6d: quat[b] = R^-1 qbetween(raw[b], bone) with R starting at the root heading yaw(-phi):
    # the left hip bone is turned by phi, so quat[1] = yaw(phi) yaw(phi); the knee then undoes R = yaw(phi)
    c6 = Q.quaternion_to_cont6d
    np.testing.assert_allclose(f[7, rot6d_slice(1)], c6(Q.qyaw(np.array(2 * phi))), atol=1e-6)
    np.testing.assert_allclose(f[7, rot6d_slice(4)], c6(Q.qyaw(np.array(-phi))), atol=1e-6)
    # frame 0 (identity root): quat[1] = yaw(phi) only
    np.testing.assert_allclose(f[0, rot6d_slice(1)], c6(Q.qyaw(np.array(phi))), atol=1e-6)
    # without the frame-0 quirk there is no spurious turn at row 0
    f2 = encode(j, canonical=True, root_identity_frame0=False)
    assert abs(f2[0, 0]) < 1e-6
    np.testing.assert_allclose(f2[0, 4:67].reshape(21, 3), rel[1:], atol=1e-6)


def test_rot_vel_is_half_angle_of_constant_turn():
    omega, T = 0.02, 240
    pose = rest_pose()
    theta = omega * np.arange(T)
    j = Q.qrot(Q.qyaw(theta)[:, None, :], pose[None])
    f = encode(j, canonical=True).astype(np.float64)
    # away from the Gaussian-filter boundary (truncate 4 sigma = 80 frames) the heading is exact
    np.testing.assert_allclose(f[80:150, 0], -omega / 2, atol=1e-6)


def test_foot_contacts():
    T = 12
    j = static_clip(rest_pose(), T)
    moving = np.arange(T)[:, None] * np.array([0.06, 0.0, 0.0])  # 0.0036 m^2/frame > 0.002
    j[:, [8, 11]] += moving[:, None, :]
    slow = np.arange(T)[:, None] * np.array([0.0, 0.0, np.sqrt(0.0019)])  # just below the threshold
    j[:, [7]] += slow[:, None, :]
    f = encode(j, canonical=True)
    np.testing.assert_array_equal(f[:, 259:263], np.tile([1, 1, 0, 0], (T - 1, 1)))
    f = encode(j, canonical=True, feet_thre=0.0015)
    np.testing.assert_array_equal(f[:, 259:263], np.tile([0, 1, 0, 0], (T - 1, 1)))


def expected_heading(p, quirk):
    a = (p[1] - p[2]) if quirk else (p[2] - p[1])
    across = a + (p[17] - p[16])
    fwd = np.cross([0, 1, 0], across / np.linalg.norm(across))
    return Q.qbetween(fwd / np.linalg.norm(fwd), np.array([0.0, 0, 1]))


def test_hip_order_quirk():
    pose = twisted_pose(0.7)
    j = static_clip(pose, 8)
    for quirk in (True, False):
        q = inverse_kinematics(j, hip_order_quirk=quirk)
        assert np.allclose(q[3, 0], expected_heading(pose, quirk), atol=1e-9)
    assert not np.allclose(expected_heading(pose, True), expected_heading(pose, False), atol=1e-2)
    rng = np.random.default_rng(4)
    m = synthetic_motion(50, rng)
    fa = encode(m)
    fb = encode(m, hip_order_quirk=False)
    assert np.abs(fa[:, 4:67] - fb[:, 4:67]).max() > 1e-2
    assert np.abs(fa[:, 67:193] - fb[:, 67:193]).max() > 1e-2
    # the positions it describes are the same: decode undoes the heading
    np.testing.assert_allclose(decode(fa), decode(fb), atol=1e-5)


def test_decode_torch_matches_numpy_and_gradcheck():
    rng = np.random.default_rng(5)
    f = encode(synthetic_motion(30, rng, heading0=0.8)).astype(np.float64)
    out_np = decode(f)
    out_t = decode(torch.from_numpy(f))
    assert isinstance(out_t, torch.Tensor)
    np.testing.assert_allclose(out_t.numpy(), out_np, atol=1e-10)
    out_t32 = decode(torch.from_numpy(f.astype(np.float32))[None].repeat(2, 1, 1))
    assert out_t32.shape == (2, 29, 22, 3) and out_t32.dtype == torch.float32
    np.testing.assert_allclose(out_t32[1].numpy(), out_np, atol=1e-5)
    x = torch.from_numpy(rng.normal(scale=0.1, size=(2, 3, 263))).requires_grad_(True)
    assert torch.autograd.gradcheck(decode, (x,))
    decode(x).pow(2).sum().backward()
    g = x.grad
    assert torch.all(g[..., 67:259] == 0) and torch.all(g[..., 259:] == 0)  # rot6d, vel, foot unused
    assert torch.any(g[..., 4:67] != 0) and torch.any(g[..., 0:4] != 0)


def test_decode_semantics():
    f = np.zeros((3, 263))
    f[:, 3] = 0.9
    f[:, 4:7] = [0.1, 0.8, 0.2]
    f[:, 0] = [np.pi / 4, 0.0, 0.0]  # half angle: frames >= 1 are turned by pi/2
    f[:, 1:3] = [0.0, 1.0]
    d = decode(f)
    # the displacement of row t is in the heading of t+1 (turned): +Z in that frame is -X globally
    np.testing.assert_allclose(d[:, 0], [[0, 0.9, 0], [-1, 0.9, 0], [-2, 0.9, 0]], atol=1e-12)
    np.testing.assert_allclose(d[0, 1], [0.1, 0.8, 0.2], atol=1e-12)
    turned = Q.qrot(Q.qyaw(np.array(-np.pi / 2)), np.array([0.1, 0.8, 0.2]))
    np.testing.assert_allclose(d[1, 1] - d[1, 0] * [1, 0, 1], turned, atol=1e-12)
    f[0, 1:3] = [1.0, 0.0]
    np.testing.assert_allclose(decode(f)[1, 0], [0, 0.9, 1], atol=1e-12)
    assert decode(f[:1]).shape == (1, 22, 3)
    with pytest.raises(ValueError):
        decode(np.zeros((3, 262)))


def test_feature_mask():
    m = feature_mask(5, frames=[2], joints=[7], include_root=False)
    assert m.shape == (5, 263) and m.dtype == bool
    assert not m[[0, 1, 3, 4]].any()
    expected = np.zeros(263, bool)
    expected[[22, 23, 24]] = True  # ric of joint 7: 4 + 3*6
    expected[103:109] = True  # rot6d: 67 + 6*6
    expected[214:217] = True  # local_vel: 193 + 3*7
    expected[259] = True  # l_ankle contact
    np.testing.assert_array_equal(m[2], expected)
    m = feature_mask(4, joints=[0])
    np.testing.assert_array_equal(np.nonzero(m[0])[0], [0, 1, 2, 3, 193, 194, 195])
    assert feature_mask(4, joints=[11])[0, 262]
    assert feature_mask(4, joints=[5], include_root=True)[0, :4].all()
    assert not feature_mask(4, joints=[5], include_root=False)[0, :4].any()
    assert feature_mask(3).all()
    with pytest.raises(ValueError):
        feature_mask(3, joints=[22])
    with pytest.raises(ValueError):
        feature_mask(3, frames=[3])


def test_feature_mask_ric_matches_decode_dependence():
    """Perturbing joint j's masked channels at frame t moves only joint j at frame t in decode."""
    rng = np.random.default_rng(6)
    f = encode(synthetic_motion(8, rng)).astype(np.float64)
    base = decode(f)
    for jt in (1, 7, 15, 21):
        m = feature_mask(len(f), frames=[3], joints=[jt], include_root=False)
        g = f + 0.05 * m
        moved = np.abs(decode(g) - base).max(-1) > 1e-9
        expected = np.zeros_like(moved)
        expected[3, jt] = True
        np.testing.assert_array_equal(moved, expected)
