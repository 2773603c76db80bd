"""Stitched stand -> floor -> stand clips (mic_sim/data/stitch.py): alignment, the rigid cross-fade, the cut
search, the floor lift, and the build's handling of missing pieces."""

from __future__ import annotations

import numpy as np
import pytest

from mic_sim.data import stitch as S
from mic_sim.data.process import encode_window
from mic_sim.motion import quaternion as Q
from mic_sim.motion.features import canonicalize, face_z_rotation
from mic_sim.motion.skeleton import CANONICAL_OFFSETS, bone_lengths
from mic_sim.motion.synthetic import synthetic_motion

CANON_LENGTHS = np.linalg.norm(CANONICAL_OFFSETS, axis=-1)[1:]


def _clip(n, seed, **kw):
    return canonicalize(synthetic_motion(n, np.random.default_rng(seed), **kw))


def _moved(j, yaw, dx, dz):
    q = Q.qyaw(np.array(yaw))
    return Q.qrot(np.broadcast_to(q, j.shape[:-1] + (4,)), j) + np.array([dx, 0.0, dz])


def test_align_puts_frame0_on_the_previous_frame():
    a, b = _clip(30, 0), _moved(_clip(30, 1, heading0=0.7), 2.0, 3.0, -1.0)
    out = S.align(a[-1], b)
    np.testing.assert_allclose(out[0, 0, [0, 2]], a[-1, 0, [0, 2]], atol=1e-9)
    np.testing.assert_allclose(out[..., 1], b[..., 1], atol=1e-9)  # heights kept
    f_prev = Q.qrot(Q.qinv(face_z_rotation(a[-1])), np.array([0.0, 0.0, 1.0]))
    f_out = Q.qrot(Q.qinv(face_z_rotation(out[0])), np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(f_out, f_prev, atol=1e-9)
    # a rigid motion of the piece: its own shape is unchanged
    np.testing.assert_allclose(np.linalg.norm(out[5] - out[0], axis=-1), np.linalg.norm(b[5] - b[0], axis=-1),
                               atol=1e-9)


def test_join_keeps_pieces_outside_the_blend_and_bones_rigid_inside():
    a, b = _clip(50, 2), _clip(40, 3, heading0=1.2)
    blend = 8
    out = S.join([a, b], blend)
    assert out.shape == (50 + 40 - blend, 22, 3)
    np.testing.assert_allclose(out[: 50 - blend], a[: 50 - blend], atol=1e-9)
    np.testing.assert_allclose(out[50:], S.align(a[-blend], b)[blend:], atol=1e-9)
    np.testing.assert_allclose(bone_lengths(out)[:, 1:], np.broadcast_to(CANON_LENGTHS, (len(out), 21)),
                               atol=1e-6)
    # the cross-fade is continuous: no step larger than the pieces' own fastest step
    step = np.linalg.norm(np.diff(out, axis=0), axis=-1).max(-1)
    own = max(np.linalg.norm(np.diff(x, axis=0), axis=-1).max() for x in (a, b))
    assert step.max() <= own * 1.5


def test_smoothstep_weights_rise_inside_0_1():
    w = S.smoothstep_weights(8)
    assert np.all(np.diff(w) > 0) and w[0] > 0 and w[-1] < 1
    np.testing.assert_allclose(w + w[::-1], 1.0)


def test_blend_of_a_pose_with_itself_is_that_pose():
    a = _clip(10, 4)
    np.testing.assert_allclose(S.blend_poses(a, a), a, atol=1e-9)


def test_best_cut_finds_the_matching_pose():
    a = _clip(60, 5)
    b = _moved(a[32:], 1.0, 2.0, 0.5)  # the same motion, from frame 32, elsewhere
    i, k = S.best_cut(a, b, search=20, blend=8)
    assert i - k == 32  # every such pair is the same pose: any of them is a perfect cut
    assert S.pose_distance(a[i], b[k]) < 1e-9
    out = S.join([a, b], 8, search=20)
    assert len(out) == len(a)  # the join is the original motion again
    np.testing.assert_allclose(out - out[0, 0] * [1, 0, 1], a - a[0, 0] * [1, 0, 1], atol=1e-6)
    # a worse cut costs more
    assert S.pose_distance(a[i], b[k + 5]) > 0.01


def test_lift_out_of_floor_is_local():
    j = np.zeros((30, 22, 3))
    j[..., 1] = 0.5
    j[10, 3, 1] = -0.05
    out = S.lift_out_of_floor(j, ramp=4)
    assert out[10, :, 1].min() == pytest.approx(0.0)
    np.testing.assert_allclose(out[10, 0, 1] - 0.5, 0.05)
    np.testing.assert_allclose(out[12, 0, 1] - 0.5, 0.05 * (1 - 2 / 5))
    np.testing.assert_allclose(out[:5], j[:5])
    np.testing.assert_allclose(out[15:], j[15:])


def _result(stem, phase, joints):
    return {"ok": True, "stem": stem, "windows": [(0, False, joints, None, phase)]}


def _encode(joints, start, phase):
    return [(w.start, w.mirrored, w.joints, w.features, w.phase) for w in encode_window(joints, start, phase)]


def test_build_stitches_skips_with_the_missing_piece_and_builds_the_rest():
    st = S.Stitch("toy", (S.Piece("A", "p", 0.0, 2.0), S.Piece("B", "q")), ("walks and walks",), blend=6,
                  search=4)
    a, b = _clip(60, 6), _clip(50, 7)
    out, skipped = S.build_stitches([_result("A", "p", a)], _encode, stitches=(st,))
    assert out == [] and len(skipped) == 1
    assert skipped[0]["reason"] == "stitch: pieces not in this build: B/q [0 s, end)"
    out, skipped = S.build_stitches([_result("A", "p", a), _result("B", "q", b)], _encode, stitches=(st,))
    assert skipped == []
    (r,) = out
    assert r["take"] == "lowmotion/stitched/toy" and r["stitched"] and r["source"] == "lowmotion"
    assert [w[1] for w in r["windows"]] == [False, True]  # and its mirror
    joints = r["windows"][0][2]
    assert 40 + 50 - 6 - 2 * 4 <= len(joints) <= 40 + 50 - 6
    np.testing.assert_allclose(joints[0, 0, [0, 2]], 0.0, atol=1e-6)  # canonical
    assert joints[..., 1].min() == pytest.approx(0.0, abs=1e-6)
    # too long for one window: skipped with the reason, not a crash
    _, skipped = S.build_stitches([_result("A", "p", a), _result("B", "q", b)], _encode, stitches=(st,),
                                  max_frames=50)
    assert "more than one window" in skipped[0]["reason"]


def test_every_stitch_has_captions():
    rng = np.random.default_rng(0)
    for st in S.STITCHES:
        caps = S.stitch_captions(st.name, rng)
        assert len(caps) >= 3 and all(c.endswith(".") for c in caps)
    with pytest.raises(KeyError):
        S.stitch_captions("nope", rng)
