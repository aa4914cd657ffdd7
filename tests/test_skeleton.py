"""Tests of motion_transition.data.skeleton: forward kinematics against positions worked out by
hand, the two FK forms against each other, IK against FK, the facing angle of known hip
yaws, and the recognition of the leg joints."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from motion_transition.data import rotations as rot
from motion_transition.data import synthetic
from motion_transition.data.skeleton import (
    LOWER_BODY_NAMES,
    Skeleton,
    SkeletonError,
    facing_angle,
    find_lower_body,
    forward_kinematics,
    forward_kinematics_quat,
    inverse_kinematics_quat,
)

# A 3-joint arm along +X: shoulder (root), elbow 10 cm out, hand 8 cm further.
ARM_PARENTS = np.array([-1, 0, 1])
ARM_OFFSETS = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [8.0, 0.0, 0.0]])
SHOULDER = np.array([1.0, 2.0, 3.0])


def _quat(axis, degrees):
    axis = np.asarray(axis, dtype=np.float64)
    half = math.radians(degrees) / 2
    return np.concatenate(([math.cos(half)], math.sin(half) * axis / np.linalg.norm(axis)))


def _arm_quats(shoulder, elbow):
    return np.stack((shoulder, elbow, _quat([1, 0, 0], 0)))[None]  # (1 frame, 3 joints, 4)


def _fk_positions(local_quats, root, offsets=ARM_OFFSETS, parents=ARM_PARENTS):
    """Positions from the matrix form of FK, for NumPy inputs."""
    m = torch.as_tensor(rot.quat_to_matrix(local_quats))
    _, p = forward_kinematics(m, torch.as_tensor(root), offsets, parents)
    return p.numpy()


# --- forward kinematics on the hand-built arm ------------------------------------------------


def test_arm_at_rest_lies_along_its_offsets():
    q = _arm_quats(_quat([0, 0, 1], 0), _quat([0, 0, 1], 0))
    expected = SHOULDER + np.array([[0, 0, 0], [10, 0, 0], [18, 0, 0]])
    np.testing.assert_allclose(_fk_positions(q, SHOULDER[None])[0], expected, atol=1e-12)


def test_arm_raised_90_degrees_at_the_shoulder():
    # Rz(90) turns +X into +Y: the whole straight arm points up.
    q = _arm_quats(_quat([0, 0, 1], 90), _quat([0, 0, 1], 0))
    expected = SHOULDER + np.array([[0, 0, 0], [0, 10, 0], [0, 18, 0]])
    np.testing.assert_allclose(_fk_positions(q, SHOULDER[None])[0], expected, atol=1e-12)
    _, p = forward_kinematics_quat(q, SHOULDER[None], ARM_OFFSETS, ARM_PARENTS)
    np.testing.assert_allclose(p[0], expected, atol=1e-12)


def test_arm_raised_at_the_shoulder_and_bent_at_the_elbow():
    # Elbow Ry(90) sends the forearm's +X to -Z in the upper arm's frame; the shoulder's
    # Rz(90) leaves Z alone, so the hand is 8 cm along -Z from the elbow.
    q = _arm_quats(_quat([0, 0, 1], 90), _quat([0, 1, 0], 90))
    expected = SHOULDER + np.array([[0, 0, 0], [0, 10, 0], [0, 10, -8]])
    np.testing.assert_allclose(_fk_positions(q, SHOULDER[None])[0], expected, atol=1e-12)
    gq, p = forward_kinematics_quat(q, SHOULDER[None], ARM_OFFSETS, ARM_PARENTS)
    np.testing.assert_allclose(p[0], expected, atol=1e-12)
    # The hand's global rotation is the product along the chain: Rz(90) @ Ry(90).
    expected_rotation = Rotation.from_euler("ZY", [90, 90], degrees=True).as_matrix()
    np.testing.assert_allclose(rot.quat_to_matrix(gq[0, 2]), expected_rotation, atol=1e-12)


def test_matrix_fk_returns_global_rotations_and_ignores_the_root_offset():
    q = _arm_quats(_quat([0, 0, 1], 90), _quat([0, 1, 0], 90))
    offsets = ARM_OFFSETS.copy()
    offsets[0] = [100.0, 100.0, 100.0]  # the root is placed by root_positions alone
    m = torch.as_tensor(rot.quat_to_matrix(q))
    global_rot, p = forward_kinematics(m, torch.as_tensor(SHOULDER[None]), offsets, ARM_PARENTS)
    np.testing.assert_allclose(p[0, 0].numpy(), SHOULDER, atol=1e-12)
    np.testing.assert_allclose(global_rot[0, 1].numpy(), m[0, 0].numpy() @ m[0, 1].numpy(), atol=1e-12)


# --- the two FK forms, IK --------------------------------------------------------------------


def _random_tree_motion(batch=(2, 5), seed=0):
    """Random local quats (*batch, J, 4) and roots (*batch, 3) on the synthetic 22-joint tree,
    whose joints of one depth are not contiguous (a test of FK's per-depth bookkeeping)."""
    names, parents, offsets = synthetic.synthetic_skeleton()
    rng = np.random.default_rng(seed)
    q = rng.normal(size=batch + (len(names), 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    roots = rng.normal(scale=50.0, size=batch + (3,))
    return q, roots, offsets, parents


def test_matrix_and_quaternion_fk_agree_on_a_tree():
    q, roots, offsets, parents = _random_tree_motion()
    gq, gp = forward_kinematics_quat(q, roots, offsets, parents)
    m = torch.as_tensor(rot.quat_to_matrix(q))
    global_rot, positions = forward_kinematics(m, torch.as_tensor(roots), offsets, parents)
    np.testing.assert_allclose(positions.numpy(), gp, atol=1e-9)
    np.testing.assert_allclose(global_rot.numpy(), rot.quat_to_matrix(gq), atol=1e-12)


def test_fk_matches_a_joint_by_joint_loop():
    q, roots, offsets, parents = _random_tree_motion(batch=(3,), seed=1)
    m = rot.quat_to_matrix(q)
    gr, gp = np.zeros_like(m), np.zeros(q.shape[:-1] + (3,))
    gr[:, 0], gp[:, 0] = m[:, 0], roots
    for j in range(1, len(parents)):
        p = parents[j]
        gr[:, j] = gr[:, p] @ m[:, j]
        gp[:, j] = np.einsum("bij,j->bi", gr[:, p], offsets[j]) + gp[:, p]
    _, positions = forward_kinematics(torch.as_tensor(m), torch.as_tensor(roots), offsets, parents)
    np.testing.assert_allclose(positions.numpy(), gp, atol=1e-9)


def test_quaternion_fk_keeps_array_types():
    q, roots, offsets, parents = _random_tree_motion(batch=(2,))
    gq, gp = forward_kinematics_quat(q, roots, offsets, parents)
    assert isinstance(gq, np.ndarray) and isinstance(gp, np.ndarray)
    tq, tp = forward_kinematics_quat(torch.as_tensor(q), torch.as_tensor(roots), offsets, parents)
    assert isinstance(tq, torch.Tensor) and isinstance(tp, torch.Tensor)
    np.testing.assert_allclose(tp.numpy(), gp)


@pytest.mark.parametrize("as_torch", [False, True])
def test_inverse_kinematics_inverts_fk(as_torch):
    q, roots, offsets, parents = _random_tree_motion()
    if as_torch:
        q, roots = torch.as_tensor(q), torch.as_tensor(roots)
    gq, gp = forward_kinematics_quat(q, roots, offsets, parents)
    local, root = inverse_kinematics_quat(gq, gp, parents)
    local, root, q, roots = (np.asarray(x) for x in (local, root, q, roots))
    np.testing.assert_allclose(root, roots, atol=1e-12)
    # Quaternion products keep signs, so IK gives back the very quaternions, not just rotations.
    np.testing.assert_allclose(local, q, atol=1e-12)


# --- facing ----------------------------------------------------------------------------------


def _legged_skeleton(scheme="lafan1"):
    """Hip, the 8 leg joints of ``scheme`` and a spine: left leg at +X, right at -X, so the
    rest pose faces +Z (cross(left - right, up) = +Z)."""
    legs = LOWER_BODY_NAMES[scheme]
    names = ["Hips", *legs, "Spine"]
    parents = [-1, 0, 1, 2, 3, 0, 5, 6, 7, 0]
    down, forward = [0.0, -40.0, 0.0], [0.0, -5.0, 12.0]
    offsets = [[0, 0, 0], [9, 0, 0], down, down, forward, [-9, 0, 0], down, down, forward, [0, 10, 0]]
    return Skeleton(names=names, parents=np.array(parents), offsets=np.array(offsets, dtype=np.float64))


@pytest.mark.parametrize("yaw_degrees", [0.0, 30.0, 90.0, -120.0, 179.0])
def test_facing_angle_of_a_hip_turned_by_a_known_yaw(yaw_degrees):
    skeleton = _legged_skeleton()
    yaw = math.radians(yaw_degrees)
    hip = torch.as_tensor(Rotation.from_euler("Y", yaw).as_matrix())
    assert float(facing_angle(hip, skeleton)) == pytest.approx(yaw, abs=1e-9)
    # Tilting the hip forward or back about its own left-right axis does not change the heading.
    tilted = torch.as_tensor(Rotation.from_euler("YX", [yaw, 0.6]).as_matrix())
    assert float(facing_angle(tilted, skeleton)) == pytest.approx(yaw, abs=1e-9)


def test_facing_angle_is_batched():
    skeleton = _legged_skeleton("bandai-namco-2")
    yaws = np.array([-1.0, 0.0, 0.5, 2.0])
    hips = torch.as_tensor(Rotation.from_euler("Y", yaws[:, None]).as_matrix()).reshape(2, 2, 3, 3)
    np.testing.assert_allclose(facing_angle(hips, skeleton).numpy(), yaws.reshape(2, 2), atol=1e-9)


# --- joint groups ----------------------------------------------------------------------------


@pytest.mark.parametrize("scheme", sorted(LOWER_BODY_NAMES))
def test_find_lower_body_for_each_naming_scheme(scheme):
    legs = list(LOWER_BODY_NAMES[scheme])
    # Interleave other joints and reverse the legs, so the indices are not simply 1..8.
    names = ["Hips", "Spine", *reversed(legs), "Head"]
    found = find_lower_body(names)
    assert [names[j] for j in found] == legs
    assert found[0] == names.index(legs[0])


def test_find_lower_body_error_names_what_is_expected_and_what_is_there():
    names = ["Hips", "LeftUpLeg", "LeftKnee", "Spine"]
    with pytest.raises(SkeletonError) as err:
        find_lower_body(names)
    message = str(err.value)
    assert "LeftToe" in message and "Toes_L" in message  # both known schemes are listed
    assert "LeftKnee" in message  # and the names the file has


def test_skeleton_groups():
    skeleton = _legged_skeleton()
    assert skeleton.lower == list(range(1, 9))
    assert skeleton.upper == [9]
    assert skeleton.lower_positional == [2, 3, 4, 6, 7, 8]
    assert skeleton.feet == [3, 4, 7, 8]
    assert skeleton.toes == [4, 8]
    assert skeleton.upper_legs == (1, 5)
    assert skeleton.lower_body_edges()[0] == (1, 0)


def test_skeleton_round_trips_through_a_dict_and_checks_parent_order():
    skeleton = _legged_skeleton()
    skeleton.end_sites = {4: np.array([0.0, 0.0, 3.0])}
    again = Skeleton.from_dict(skeleton.to_dict())
    assert again.same_hierarchy(skeleton)
    np.testing.assert_array_equal(again.offsets, skeleton.offsets)
    np.testing.assert_array_equal(again.end_sites[4], [0.0, 0.0, 3.0])
    with pytest.raises(SkeletonError, match="parent"):
        Skeleton(names=["a", "b", "c"], parents=np.array([-1, 2, 0]), offsets=np.zeros((3, 3)), lower=[0])
