"""Tests of motion_transition.data.rotations against scipy.spatial.transform.Rotation and
rotations whose result is known by hand.

scipy quaternions are scalar-last (x, y, z, w); ours are w-first, hence ``_to_scipy`` /
``_from_scipy``. scipy's upper-case Euler orders are intrinsic, as BVH channels are.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from motion_transition.data import rotations as rot

ORDERS = ["".join(p) for p in itertools.permutations("XYZ")]


def _to_scipy(q):
    """w-first (..., 4) -> scipy's (x, y, z, w)."""
    return np.concatenate((q[..., 1:], q[..., :1]), axis=-1)


def _from_scipy(q):
    return np.concatenate((q[..., 3:], q[..., :3]), axis=-1)


def _random_rotations(n, seed=0):
    return Rotation.random(n, random_state=seed)


def _same_rotation(qa, qb, atol=1e-6):
    """Quaternions equal up to the sign (q and -q are one rotation)."""
    dots = np.abs(np.sum(np.asarray(qa) * np.asarray(qb), axis=-1))
    return np.allclose(dots, 1.0, atol=atol)


def _axis_angle_quat(axis, angle):
    axis = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    return np.concatenate(([math.cos(angle / 2)], math.sin(angle / 2) * axis))


# --- Euler angles ----------------------------------------------------------------------------


@pytest.mark.parametrize("order", ORDERS)
def test_euler_to_matrix_matches_scipy_intrinsic(order):
    rng = np.random.default_rng(1)
    angles = rng.uniform(-math.pi, math.pi, size=(20, 3))
    expected = Rotation.from_euler(order, angles).as_matrix()
    np.testing.assert_allclose(rot.euler_to_matrix(angles, order), expected, atol=1e-12)


@pytest.mark.parametrize("order", ORDERS)
def test_euler_order_is_the_written_product(order):
    # "ZYX" means Rz(a0) @ Ry(a1) @ Rx(a2): build it from single-axis scipy rotations.
    angles = np.array([0.3, -0.7, 1.1])
    expected = np.eye(3)
    for axis, angle in zip(order, angles):
        expected = expected @ Rotation.from_euler(axis, angle).as_matrix()
    np.testing.assert_allclose(rot.euler_to_matrix(angles, order), expected, atol=1e-12)


@pytest.mark.parametrize("order", ORDERS)
def test_matrix_to_euler_inverts_and_matches_scipy(order):
    rng = np.random.default_rng(2)
    angles = rng.uniform(-math.pi, math.pi, size=(30, 3))
    angles[:, 1] = rng.uniform(-1.4, 1.4, size=30)  # the middle angle's range, away from gimbal lock
    matrices = Rotation.from_euler(order, angles).as_matrix()
    recovered = rot.matrix_to_euler(matrices, order)
    np.testing.assert_allclose(recovered, angles, atol=1e-9)
    np.testing.assert_allclose(recovered, Rotation.from_matrix(matrices).as_euler(order), atol=1e-9)


@pytest.mark.parametrize("order", ORDERS)
def test_euler_quat_round_trip_matches_scipy(order):
    rng = np.random.default_rng(3)
    angles = rng.uniform(-math.pi, math.pi, size=(20, 3))
    q = rot.euler_to_quat(angles, order)
    assert _same_rotation(q, _from_scipy(Rotation.from_euler(order, angles).as_quat()))
    back = rot.quat_to_euler(q, order)
    np.testing.assert_allclose(rot.euler_to_matrix(back, order), rot.euler_to_matrix(angles, order), atol=1e-9)


def test_euler_order_rejects_bad_strings():
    with pytest.raises(ValueError, match="permutation"):
        rot.euler_to_matrix(np.zeros(3), "XXY")


# --- quaternions and matrices ----------------------------------------------------------------


def test_quat_to_matrix_matches_scipy():
    r = _random_rotations(50)
    q = _from_scipy(r.as_quat())
    np.testing.assert_allclose(rot.quat_to_matrix(q), r.as_matrix(), atol=1e-12)


def test_matrix_to_quat_matches_scipy_with_nonnegative_w():
    # Rotations by nearly pi (w close to 0) exercise the branches that avoid dividing by w.
    rng = np.random.default_rng(4)
    axes = rng.normal(size=(10, 3))
    half_turns = Rotation.from_rotvec(axes / np.linalg.norm(axes, axis=1, keepdims=True) * (math.pi - 1e-4))
    r = Rotation.concatenate([_random_rotations(50), half_turns, Rotation.from_rotvec(np.zeros((1, 3)))])
    q = rot.matrix_to_quat(r.as_matrix())
    assert (q[..., 0] >= 0).all()
    assert _same_rotation(q, _from_scipy(r.as_quat()), atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-12)


def test_quat_mul_composes_like_matrices():
    a, b = _random_rotations(20, seed=5), _random_rotations(20, seed=6)
    qa, qb = _from_scipy(a.as_quat()), _from_scipy(b.as_quat())
    product = rot.quat_mul(qa, qb)  # b first, then a
    np.testing.assert_allclose(rot.quat_to_matrix(product), a.as_matrix() @ b.as_matrix(), atol=1e-12)


def test_quat_rotate_and_conjugate_match_scipy():
    r = _random_rotations(20, seed=7)
    q = _from_scipy(r.as_quat())
    v = np.random.default_rng(7).normal(size=(20, 3))
    np.testing.assert_allclose(rot.quat_rotate(q, v), r.apply(v), atol=1e-12)
    np.testing.assert_allclose(rot.quat_rotate(rot.quat_conjugate(q), r.apply(v)), v, atol=1e-12)


# --- 6-D rotations ---------------------------------------------------------------------------


def test_sixd_is_the_first_two_columns_and_round_trips():
    m = _random_rotations(30, seed=8).as_matrix()
    r6 = rot.matrix_to_sixd(m)
    np.testing.assert_array_equal(r6[:, :3], m[:, :, 0])
    np.testing.assert_array_equal(r6[:, 3:], m[:, :, 1])
    np.testing.assert_allclose(rot.sixd_to_matrix(r6), m, atol=1e-12)
    q = _from_scipy(_random_rotations(30, seed=8).as_quat())
    assert _same_rotation(rot.sixd_to_quat(rot.quat_to_sixd(q)), q)


def test_gram_schmidt_of_a_hand_picked_vector():
    # a along +X (scaled), b with a +X component to remove: the result is the identity.
    r6 = np.array([2.0, 0.0, 0.0, 1.0, 3.0, 0.0])
    np.testing.assert_allclose(rot.sixd_to_matrix(r6), np.eye(3), atol=1e-12)


def test_gram_schmidt_projects_a_perturbed_vector_onto_rotations():
    rng = np.random.default_rng(9)
    m = _random_rotations(40, seed=9).as_matrix()
    r6 = rot.matrix_to_sixd(m) * rng.uniform(0.5, 2.0, size=(40, 1)) + rng.normal(scale=0.05, size=(40, 6))
    out = rot.sixd_to_matrix(r6)
    np.testing.assert_allclose(out @ np.swapaxes(out, -1, -2), np.broadcast_to(np.eye(3), out.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(out), 1.0, atol=1e-12)
    a, b = r6[:, :3], r6[:, 3:]
    # First column: a, normalised. Second: in the plane of a and b, on b's side of a.
    np.testing.assert_allclose(out[:, :, 0], a / np.linalg.norm(a, axis=1, keepdims=True), atol=1e-12)
    np.testing.assert_allclose(np.einsum("ni,ni->n", np.cross(a, b), out[:, :, 2]) / np.linalg.norm(np.cross(a, b), axis=1),
                               1.0, atol=1e-12)
    assert (np.einsum("ni,ni->n", out[:, :, 1], b) > 0).all()
    # Small perturbations stay close to the rotation they came from.
    assert np.abs(out - m).max() < 0.3


# --- signs and interpolation -----------------------------------------------------------------


@pytest.mark.parametrize("dim", [0, 1])
def test_quat_fix_sign_makes_consecutive_dots_positive_and_keeps_rotations(dim):
    rng = np.random.default_rng(10)
    # A smooth rotation sequence (10 frames x 3 joints) with random sign flips.
    angles = np.linspace(0, 2.5, 10)[:, None] + np.arange(3)[None]
    q = np.stack([[_axis_angle_quat([1, 2, 3 + j], a) for j, a in enumerate(row)] for row in angles])
    flipped = q * rng.choice([-1.0, 1.0], size=q.shape[:-1] + (1,))
    if dim == 1:
        flipped = np.swapaxes(flipped, 0, 1)
    fixed = rot.quat_fix_sign(flipped, dim)
    along_time = np.swapaxes(fixed, 0, 1) if dim == 1 else fixed
    dots = np.sum(along_time[1:] * along_time[:-1], axis=-1)
    assert (dots > 0).all()
    np.testing.assert_allclose(np.abs(np.sum(fixed * flipped, axis=-1)), 1.0, atol=1e-12)
    np.testing.assert_allclose(rot.quat_to_matrix(fixed), rot.quat_to_matrix(flipped), atol=1e-12)
    # The first frame is the reference and keeps its sign.
    first = fixed[0] if dim == 0 else fixed[:, 0]
    np.testing.assert_array_equal(first, flipped[0] if dim == 0 else flipped[:, 0])


def test_slerp_endpoints():
    q0 = _from_scipy(_random_rotations(5, seed=11).as_quat())
    q1 = _from_scipy(_random_rotations(5, seed=12).as_quat())
    np.testing.assert_allclose(rot.quat_slerp(q0, q1, 0.0), q0, atol=1e-12)
    assert _same_rotation(rot.quat_slerp(q0, q1, 1.0), q1, atol=1e-12)


def test_slerp_midpoint_of_a_quarter_turn_is_an_eighth_turn():
    identity = np.array([1.0, 0.0, 0.0, 0.0])
    quarter = _axis_angle_quat([0, 0, 1], math.pi / 2)
    np.testing.assert_allclose(rot.quat_slerp(identity, quarter, 0.5), _axis_angle_quat([0, 0, 1], math.pi / 4),
                               atol=1e-12)
    # At a third of the way, a third of the angle (constant angular speed).
    np.testing.assert_allclose(rot.quat_slerp(identity, quarter, 1 / 3), _axis_angle_quat([0, 0, 1], math.pi / 6),
                               atol=1e-12)


def test_slerp_takes_the_short_arc():
    identity = np.array([1.0, 0.0, 0.0, 0.0])
    # -q of a quarter turn is the same rotation; the long way round would pass through 135 degrees.
    negated_quarter = -_axis_angle_quat([0, 1, 0], math.pi / 2)
    mid = rot.quat_slerp(identity, negated_quarter, 0.5)
    assert _same_rotation(mid, _axis_angle_quat([0, 1, 0], math.pi / 4), atol=1e-12)
    angle = 2 * math.acos(min(1.0, abs(float(mid[0]))))
    assert angle == pytest.approx(math.pi / 4)


def test_slerp_of_nearly_equal_quaternions_is_finite():
    q0 = _axis_angle_quat([1, 0, 0], 0.3)
    q1 = _axis_angle_quat([1, 0, 0], 0.3 + 1e-9)
    out = rot.quat_slerp(q0, q1, np.linspace(0, 1, 5))
    assert np.isfinite(out).all()
    np.testing.assert_allclose(out, np.broadcast_to(q0, out.shape), atol=1e-8)


# --- array types -----------------------------------------------------------------------------


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_numpy_in_numpy_out_keeps_dtype(dtype):
    q = _from_scipy(_random_rotations(4, seed=13).as_quat()).astype(dtype)
    m = rot.quat_to_matrix(q)
    assert isinstance(m, np.ndarray) and m.dtype == dtype and m.shape == (4, 3, 3)
    for out in (rot.matrix_to_quat(m), rot.quat_mul(q, q), rot.quat_slerp(q, q[::-1].copy(), dtype(0.5)),
                rot.quat_fix_sign(q, 0), rot.matrix_to_sixd(m), rot.sixd_to_matrix(rot.matrix_to_sixd(m)),
                rot.euler_to_matrix(np.zeros((4, 3), dtype), "ZYX")):
        assert isinstance(out, np.ndarray) and out.dtype == dtype


def test_torch_in_torch_out():
    q = torch.as_tensor(_from_scipy(_random_rotations(4, seed=14).as_quat()))
    m = rot.quat_to_matrix(q)
    assert isinstance(m, torch.Tensor) and m.dtype == torch.float64
    for out in (rot.matrix_to_quat(m), rot.quat_mul(q, q), rot.quat_slerp(q, q.flip(0), 0.5), rot.quat_fix_sign(q, 0),
                rot.sixd_to_matrix(rot.matrix_to_sixd(m)), rot.euler_to_matrix(torch.zeros(4, 3), "XYZ"),
                rot.quat_between(torch.ones(4, 3), torch.eye(3)[[0, 1, 2, 0]])):
        assert isinstance(out, torch.Tensor)
    # Gradients flow through the torch path (the model trains through these functions).
    r6 = torch.randn(3, 6, dtype=torch.float64, requires_grad=True)
    rot.sixd_to_matrix(r6).sum().backward()
    assert r6.grad is not None and torch.isfinite(r6.grad).all()


# --- quat_between and yaw --------------------------------------------------------------------


def test_quat_between_maps_u_onto_v_by_the_shortest_arc():
    rng = np.random.default_rng(15)
    u, v = rng.normal(size=(20, 3)) * 3.0, rng.normal(size=(20, 3)) * 0.5
    q = rot.quat_between(u, v)
    u_hat = u / np.linalg.norm(u, axis=1, keepdims=True)
    v_hat = v / np.linalg.norm(v, axis=1, keepdims=True)
    np.testing.assert_allclose(rot.quat_rotate(q, u_hat), v_hat, atol=1e-12)
    # Shortest arc: the rotation angle is the angle between u and v (axis perpendicular to both).
    angle = 2 * np.arccos(np.clip(np.abs(q[:, 0]), 0, 1))
    np.testing.assert_allclose(angle, np.arccos(np.clip(np.sum(u_hat * v_hat, axis=1), -1, 1)), atol=1e-7)
    np.testing.assert_allclose(np.sum(q[:, 1:] * u, axis=1), 0.0, atol=1e-12)


def test_quat_between_known_and_equal_directions():
    q = rot.quat_between(np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
    np.testing.assert_allclose(q, _axis_angle_quat([0, 0, 1], math.pi / 2), atol=1e-12)
    np.testing.assert_allclose(rot.quat_between(np.array([0.0, 2.0, 0.0]), np.array([0.0, 5.0, 0.0])),
                               [1.0, 0.0, 0.0, 0.0], atol=1e-12)


def test_yaw_maps_plus_z_towards_plus_x():
    np.testing.assert_allclose(rot.yaw_matrix(np.array([math.pi / 2]))[0] @ [0.0, 0.0, 1.0], [1.0, 0.0, 0.0],
                               atol=1e-12)
    np.testing.assert_allclose(rot.yaw_of_direction(np.array([[0.0, 0.0, 1.0], [1.0, 5.0, 0.0], [0.0, 0.0, -2.0]])),
                               [0.0, math.pi / 2, math.pi], atol=1e-12)


def test_zero_dimensional_numpy_input_keeps_its_shape():
    assert rot.yaw_matrix(np.array(0.5)).shape == (3, 3)


def test_quat_between_opposite_directions_is_a_half_turn():
    u = np.array([1.0, 0.0, 0.0])
    q = rot.quat_between(u, -u)
    np.testing.assert_allclose(rot.quat_rotate(q, u), -u, atol=1e-12)


def test_fix_sign_keeps_a_single_frame():
    from motion_transition.data import rotations as rot

    q = torch.tensor([[[0.0, 0.0, 0.0, -1.0], [1.0, 0.0, 0.0, 0.0]]])   # (T=1, J=2, 4)
    assert torch.equal(rot.quat_fix_sign(q, 0), q)
    two = torch.tensor([[[1.0, 0.0, 0.0, 0.0]], [[-1.0, 0.0, 0.0, 0.0]]])
    assert torch.equal(rot.quat_fix_sign(two, 0), torch.tensor([[[1.0, 0.0, 0.0, 0.0]], [[1.0, 0.0, 0.0, 0.0]]]))
