"""Property tests of mic_sim.motion.quaternion (numpy and torch)."""

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from mic_sim.motion import quaternion as Q

finite = st.floats(-10, 10, allow_nan=False, allow_infinity=False)
vec3 = arrays(np.float64, (3,), elements=finite).filter(lambda v: np.linalg.norm(v) > 1e-3)
quat = arrays(np.float64, (4,), elements=finite).filter(lambda q: np.linalg.norm(q) > 1e-3).map(
    lambda q: q / np.linalg.norm(q))
vec6 = arrays(np.float64, (6,), elements=finite).filter(
    lambda c: np.linalg.norm(c[:3]) > 1e-2
    and np.linalg.norm(np.cross(c[:3], c[3:])) > 1e-2 * np.linalg.norm(c[:3]))
SETTINGS = settings(max_examples=60, deadline=None)


def same_rot(q, r, atol=1e-9):
    return np.allclose(q, r, atol=atol) or np.allclose(q, -r, atol=atol)


@SETTINGS
@given(quat, vec3)
def test_qrot_preserves_norm_and_matches_matrix(q, v):
    w = Q.qrot(q, v)
    assert np.isclose(np.linalg.norm(w), np.linalg.norm(v), rtol=1e-9)
    assert np.allclose(Q.matrix_from_q(q) @ v, w, atol=1e-9)


@SETTINGS
@given(quat, quat, quat, vec3)
def test_qmul_associative_and_composes_rotations(a, b, c, v):
    assert np.allclose(Q.qmul(Q.qmul(a, b), c), Q.qmul(a, Q.qmul(b, c)), atol=1e-9)
    # Hamilton convention: (a b) v = a (b v), i.e. b is applied first.
    assert np.allclose(Q.qrot(Q.qmul(a, b), v), Q.qrot(a, Q.qrot(b, v)), atol=1e-8)


@SETTINGS
@given(quat, vec3)
def test_qinv(q, v):
    assert np.allclose(Q.qmul(q, Q.qinv(q)), [1, 0, 0, 0], atol=1e-12)
    assert np.allclose(Q.qrot(Q.qinv(q), Q.qrot(q, v)), v, atol=1e-8)


@SETTINGS
@given(vec3, vec3)
def test_qbetween_maps_direction(v0, v1):
    q = Q.qbetween(v0, v1)
    assert np.isclose(np.linalg.norm(q), 1.0)
    assert np.allclose(Q.qrot(q, v0 / np.linalg.norm(v0)), v1 / np.linalg.norm(v1), atol=1e-7)
    # antiparallel: the formula degenerates, the fallback must still map v0 onto -v0
    qa = Q.qbetween(v0, -v0)
    assert np.allclose(Q.qrot(qa, v0), -v0, atol=1e-7 * np.linalg.norm(v0))


def test_qbetween_antiparallel_horizontal_is_yaw_and_zero_is_identity():
    for v in ([0, 0, -1.0], [-1.0, 0, 0], [0.6, 0, -0.8]):
        q = Q.qbetween(np.array(v), -np.array(v))
        assert abs(q[1]) < 1e-12 and abs(q[3]) < 1e-12  # rotation about Y only
    assert np.allclose(Q.qbetween(np.zeros(3), np.ones(3)), [1, 0, 0, 0])


def test_known_values():
    q90 = Q.qyaw(np.pi / 2)  # +90 deg about +Y maps +Z to +X (right-handed)
    assert np.allclose(Q.qrot(q90, [0, 0, 1.0]), [1, 0, 0], atol=1e-12)
    assert np.allclose(q90, [np.cos(np.pi / 4), 0, np.sin(np.pi / 4), 0])
    qx = Q.qfrom_axis_angle(np.array([np.pi / 2, 0, 0]))
    assert np.allclose(Q.qrot(qx, [0, 1.0, 0]), [0, 0, 1], atol=1e-12)
    c6 = Q.quaternion_to_cont6d(q90)
    m = Q.matrix_from_q(q90)
    assert np.allclose(c6, np.concatenate([m[:, 0], m[:, 1]]))  # columns, not rows
    assert np.allclose(m[:, 0], Q.qrot(q90, [1.0, 0, 0]))


@SETTINGS
@given(quat)
def test_matrix_quaternion_round_trip(q):
    m = Q.matrix_from_q(q)
    assert np.allclose(m @ m.T, np.eye(3), atol=1e-9) and np.isclose(np.linalg.det(m), 1.0)
    assert same_rot(Q.qfrom_matrix(m), q, atol=1e-8)
    assert np.allclose(Q.cont6d_to_matrix(Q.matrix_to_cont6d(m)), m, atol=1e-9)
    assert same_rot(Q.cont6d_to_quaternion(Q.quaternion_to_cont6d(q)), q, atol=1e-8)


@SETTINGS
@given(vec6)
def test_cont6d_to_matrix_is_rotation(c):
    m = Q.cont6d_to_matrix(c)
    assert np.allclose(m.T @ m, np.eye(3), atol=1e-8) and np.isclose(np.linalg.det(m), 1.0)
    assert np.allclose(m[:, 0], c[:3] / np.linalg.norm(c[:3]))  # first column = normalised c[0:3]
    assert abs(m[:, 2] @ c[3:]) < 1e-8 * np.linalg.norm(c[3:]) + 1e-12  # c[3:6] lies in the x-y plane


@SETTINGS
@given(quat, quat, st.floats(0, 1))
def test_qslerp(a, b, t):
    assert same_rot(Q.qslerp(a, b, 0.0), a, 1e-7)
    assert same_rot(Q.qslerp(a, b, 1.0), b, 1e-7)
    # the angle travelled is t times the full angle
    full = 2 * np.arccos(min(1.0, abs(a @ b)))
    part = 2 * np.arccos(min(1.0, abs(a @ Q.qslerp(a, b, t))))
    assert abs(part - t * full) < 1e-5


def test_numpy_torch_agree_and_batched():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(3, 5, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    r = rng.normal(size=(5, 4))
    v = rng.normal(size=(3, 5, 3))
    w = rng.normal(size=(3, 5, 3))
    c = rng.normal(size=(3, 5, 6))
    t = torch.from_numpy
    cases = [
        (Q.qmul, (q, r)), (Q.qrot, (q, v)), (Q.qinv, (q,)), (Q.qnormalize, (q * 3,)), (Q.qbetween, (v, w)),
        (Q.matrix_from_q, (q,)), (Q.qfrom_matrix, (Q.matrix_from_q(q),)), (Q.quaternion_to_cont6d, (q,)),
        (Q.cont6d_to_matrix, (c,)), (Q.qfrom_axis_angle, (v,)), (Q.qyaw, (v[..., 0],)),
        (Q.qslerp, (q, q[::-1].copy(), 0.3)),
    ]
    for fn, args in cases:
        out_np = fn(*args)
        out_t = fn(*[t(a) if isinstance(a, np.ndarray) else a for a in args])
        assert isinstance(out_np, np.ndarray) and isinstance(out_t, torch.Tensor), fn.__name__
        assert out_t.dtype == torch.float64
        np.testing.assert_allclose(out_t.numpy(), out_np, atol=1e-10, err_msg=fn.__name__)
    # batching: the batched result equals the per-element one
    assert np.allclose(Q.qrot(q, v)[1, 2], Q.qrot(q[1, 2], v[1, 2]))


def test_torch_gradients_finite_at_degenerate_inputs():
    v0 = torch.tensor([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0]], dtype=torch.float64, requires_grad=True)
    v1 = torch.tensor([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0]], dtype=torch.float64)
    Q.qbetween(v0, v1).sum().backward()
    assert torch.isfinite(v0.grad).all()
    q = torch.randn(4, 4, dtype=torch.float64, requires_grad=True)
    torch.autograd.gradcheck(lambda x: Q.qrot(Q.qnormalize(x), torch.ones(4, 3, dtype=torch.float64)), (q,))


def test_bad_shapes_raise():
    with pytest.raises(ValueError):
        Q.qmul(np.zeros(3), np.zeros(4))
    with pytest.raises(ValueError):
        Q.qrot(np.array([1.0, 0, 0, 0]), np.zeros(4))
    with pytest.raises(ValueError):
        Q.qfrom_matrix(np.eye(4))
