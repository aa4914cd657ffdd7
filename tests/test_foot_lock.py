"""Foot-contact clean-up (``inference.foot_lock``): two-bone IK against the geometry of a known
chain, and on a clip whose planted foot drifts, the feet held with nothing else changed and no
joint jumping."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from motion_transition.data.skeleton import forward_kinematics_quat
from motion_transition.inference.foot_lock import foot_contacts, hold_weights, lock_feet, two_bone_ik
from test_rtn import synthetic_skeleton

PARENTS = np.array([-1, 0, 1])
OFFSETS = np.array([[0.0, 0.0, 0.0], [0.0, -40.0, 0.0], [0.0, -38.0, 0.0]])


def _wxyz(rotation: Rotation) -> np.ndarray:
    x, y, z, w = rotation.as_quat().T
    return np.stack((w, x, y, z), axis=-1)


def _chain(root_rotation, knee_rotation):
    local = np.stack((_wxyz(root_rotation), _wxyz(knee_rotation), _wxyz(Rotation.identity())))
    g, p = forward_kinematics_quat(local, np.zeros(3), OFFSETS, PARENTS)
    return local, np.asarray(g), np.asarray(p)


@pytest.mark.parametrize("target", [[5.0, -60.0, 10.0], [-12.0, -70.0, -3.0], [20.0, -45.0, 25.0]])
def test_two_bone_ik_puts_the_ankle_on_a_reachable_target_and_keeps_the_bones(target):
    local, g, p = _chain(Rotation.from_euler("x", 0.4) * Rotation.from_euler("z", 0.1), Rotation.from_euler("x", -0.8))
    target = np.array(target)
    root, knee = two_bone_ik(g[0], g[1], local[0], local[1], p[0], p[1], p[2], target)
    solved = local.copy()
    solved[0], solved[1] = root, knee
    _, positions = forward_kinematics_quat(solved, np.zeros(3), OFFSETS, PARENTS)
    positions = np.asarray(positions)
    np.testing.assert_allclose(positions[2], target, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(positions[1] - positions[0]), 40.0, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(positions[2] - positions[1]), 38.0, atol=1e-9)


def test_two_bone_ik_leaves_a_chain_already_on_target_as_it_was_and_straightens_toward_a_far_one():
    local, g, p = _chain(Rotation.from_euler("x", 0.3), Rotation.from_euler("x", -0.7))
    root, knee = two_bone_ik(g[0], g[1], local[0], local[1], p[0], p[1], p[2], p[2].copy())
    assert abs(abs(np.dot(root, local[0])) - 1) < 1e-9 and abs(abs(np.dot(knee, local[1])) - 1) < 1e-9
    far = np.array([0.0, -200.0, 0.0])
    root, knee = two_bone_ik(g[0], g[1], local[0], local[1], p[0], p[1], p[2], far)
    solved = local.copy()
    solved[0], solved[1] = root, knee
    _, positions = forward_kinematics_quat(solved, np.zeros(3), OFFSETS, PARENTS)
    ankle = np.asarray(positions)[2]
    assert np.linalg.norm(ankle) == pytest.approx(78.0, abs=1e-3)   # straight, pointing at the target
    assert ankle[1] < -77.9


def test_contacts_follow_the_metric_s_height_and_speed():
    toes = np.zeros((6, 3))
    toes[:, 0] = [0.0, 0.2, 0.4, 3.0, 6.0, 6.1]   # slow, slow, fast, fast, slow
    toes[5, 1] = 4.0                                # but lifted at the last frame
    assert foot_contacts(toes, toe_height=0.0).tolist() == [True, True, True, False, False, False]


def test_the_hold_fades_after_a_contact_and_before_the_target():
    contacts = np.array([True, True, True, False, False, False, False, False, False, False])
    weight, anchor = hold_weights(contacts, start=1, end=9, blend_frames=3)
    assert weight[0] == 0 and weight[9] == 0               # context and target untouched
    # Held where the last context frame (0) left it, the contact having begun there.
    assert weight[1] == weight[2] == 1 and anchor[1] == anchor[2] == 0
    assert 0 < weight[4] < weight[3] < 1 and weight[5] == 0
    assert (anchor[weight == 0] == -1).all()
    late = np.array([False, False, False, True, True, False, False, False, False, False])
    weight, anchor = hold_weights(late, start=1, end=9, blend_frames=3)
    assert anchor[3] == anchor[4] == 3   # a contact inside the transition: where it touched down
    # Before the target the hold fades out: at end - 1 a third of the way, at end - 3 not yet.
    held = np.ones(10, bool)
    weight, _ = hold_weights(held, start=1, end=9, blend_frames=3)
    assert weight[6] == 1 and 0 < weight[8] < weight[7] < 1


def test_a_drifting_planted_foot_is_held_and_nothing_else_moves():
    sk = synthetic_skeleton()
    T, start, end = 30, 10, 25
    q = np.zeros((T, sk.num_joints, 4))
    q[..., 0] = 1.0
    # Knees a little bent, so the legs have a plane to bend in.
    for side in (sk.lower[:4], sk.lower[4:]):
        q[:, side[0]] = _wxyz(Rotation.from_euler("x", -0.2))
        q[:, side[1]] = _wxyz(Rotation.from_euler("x", 0.4))
        q[:, side[2]] = _wxyz(Rotation.from_euler("x", -0.2))
    root = np.zeros((T, 3))
    _, p0 = forward_kinematics_quat(q[:1], root[:1], sk.offsets, sk.parents)
    root[:, 1] = -np.asarray(p0)[0, sk.toes, 1].min()       # toes on the ground
    root[:, 0] = 0.15 * np.arange(T)                       # the whole body creeps 0.15 cm a frame
    # Moving faster than the hip-speed limit: no foot is held, and a motion that keeps its pace
    # onto the target is not eased either (but for round-off).
    unchanged, unchanged_root, none = lock_feet(q, root, sk, start, end, toe_height=0.0, blend_frames=3,
                                                hip_speed_limit=0.1)
    assert not none.any()
    np.testing.assert_allclose(unchanged, q, atol=1e-12)
    np.testing.assert_allclose(unchanged_root, root, atol=1e-12)
    locked, root_out, contacts = lock_feet(q, root, sk, start, end, toe_height=0.0, blend_frames=3, hip_speed_limit=1.0)
    assert contacts[start:end].all()
    _, before = forward_kinematics_quat(q, root, sk.offsets, sk.parents)
    _, after = forward_kinematics_quat(locked, root_out, sk.offsets, sk.parents)
    before, after = np.asarray(before), np.asarray(after)
    toes = after[:, sk.toes]
    # Held where the last context frame left them (the contact began in the context).
    held = slice(start, end - 3)
    drift = np.linalg.norm(toes[held] - toes[start - 1], axis=-1).max()
    assert drift < 0.05, drift
    np.testing.assert_array_equal(locked[:start], q[:start])
    np.testing.assert_array_equal(locked[end:], q[end:])
    not_legs = [j for j in range(sk.num_joints) if j not in sk.lower]
    np.testing.assert_allclose(after[:, not_legs], before[:, not_legs], atol=1e-9)
    # No joint jumps: the drift held back is given back over the fade before the target, at
    # most 1.5x its mean rate there (the smoothstep's steepest slope) above the clip's own step.
    steps = np.linalg.norm(np.diff(after, axis=0), axis=-1)
    held_back = 0.15 * (end - start)
    assert steps.max() <= np.linalg.norm(np.diff(before, axis=0), axis=-1).max() + 1.5 * held_back / 3 + 1e-6


def test_a_standing_character_whose_transition_creeps_keeps_its_feet_where_context_and_target_put_them():
    sk = synthetic_skeleton()
    T, start, end = 24, 10, 22
    q = np.zeros((T, sk.num_joints, 4))
    q[..., 0] = 1.0
    for side in (sk.lower[:4], sk.lower[4:]):
        q[:, side[0]] = _wxyz(Rotation.from_euler("x", -0.2))
        q[:, side[1]] = _wxyz(Rotation.from_euler("x", 0.4))
        q[:, side[2]] = _wxyz(Rotation.from_euler("x", -0.2))
    root = np.zeros((T, 3))
    _, p0 = forward_kinematics_quat(q[:1], root[:1], sk.offsets, sk.parents)
    root[:, 1] = -np.asarray(p0)[0, sk.toes, 1].min()
    # Context and target stand still; the generated frames creep forward and sway.
    k = np.arange(end - start)
    root[start:end, 0] = 0.2 * k
    root[start:end, 2] = 0.1 * np.sin(k)
    locked, root_out, _ = lock_feet(q, root, sk, start, end, toe_height=0.0, blend_frames=4)
    _, after = forward_kinematics_quat(locked, root_out, sk.offsets, sk.parents)
    toes = np.asarray(after)[:, sk.toes]
    assert np.linalg.norm(toes - toes[0], axis=-1).max() < 1e-3


def test_drift_sources_measure_hip_and_toe_paths_by_hand():
    from types import SimpleNamespace

    from motion_transition.evaluation.experiments import drift_sources

    sk = synthetic_skeleton()
    T, c, n = 20, 10, 5
    q = np.zeros((1, T, sk.num_joints, 4))
    q[..., 0] = 1.0
    root = np.zeros((1, T, 3))
    root[0, :, 0] = np.arange(T) * 1.0          # the whole body glides 1 cm a frame along x
    bench = SimpleNamespace(skeleton=sk, context=c, local_quats=q, root_positions=root)

    def still(local_quats, root_positions, context, length):   # a method that stops dead
        return (np.repeat(local_quats[:, context - 1:context], length, 1),
                np.repeat(root_positions[:, context - 1:context], length, 1))

    table = drift_sources(bench, {"still": still}, lengths=(n,)).set_index("method")
    truth, stopped = table.loc["ground_truth"], table.loc["still"]
    assert truth["hip"] == pytest.approx(n) and truth["toes (world)"] == pytest.approx(n)
    assert truth["toes (relative to the hip)"] == pytest.approx(0.0, abs=1e-9)
    assert stopped[["hip", "toes (world)", "toes (relative to the hip)"]].abs().max() < 1e-9


@pytest.mark.parametrize("hip_speed_limit", [None, 1.0, 0.1])
def test_the_frame_by_frame_clean_up_gives_the_whole_clip_s_frames(hip_speed_limit):
    from motion_transition.inference.foot_lock import FootLockStream

    sk = synthetic_skeleton()
    rng = np.random.default_rng(3)
    T, start, end = 30, 10, 26
    q = np.zeros((T, sk.num_joints, 4))
    q[..., 0] = 1.0
    for side in (sk.lower[:4], sk.lower[4:]):
        q[:, side[0]] = _wxyz(Rotation.from_euler("x", (-0.2 + 0.05 * rng.standard_normal(T))[:, None]))
        q[:, side[1]] = _wxyz(Rotation.from_euler("x", (0.4 + 0.05 * rng.standard_normal(T))[:, None]))
        q[:, side[2]] = _wxyz(Rotation.from_euler("x", (-0.2 + 0.05 * rng.standard_normal(T))[:, None]))
    root = np.zeros((T, 3))
    _, p0 = forward_kinematics_quat(q[:1], root[:1], sk.offsets, sk.parents)
    root[:, 1] = -np.asarray(p0)[0, sk.toes, 1].min() + np.abs(0.8 * rng.standard_normal(T))
    root[:, 0] = np.cumsum(0.3 * rng.random(T))
    whole, whole_root, _ = lock_feet(q, root, sk, start, end, blend_frames=3, hip_speed_limit=hip_speed_limit)
    stream = FootLockStream(sk, q[:start], root[:start], q[end], root[end], end - start, blend_frames=3,
                            hip_speed_limit=hip_speed_limit)
    frames = [stream.step(q[i], root[i]) for i in range(start, end)]
    np.testing.assert_allclose(np.stack([f[0] for f in frames]), whole[start:end], atol=1e-9)
    np.testing.assert_allclose(np.stack([f[1] for f in frames]), whole_root[start:end], atol=1e-9)
    if hip_speed_limit is None:
        assert np.abs(whole[start:end] - q[start:end]).max() > 1e-3   # the clean-up had work to do
    with pytest.raises(ValueError, match="one too many"):
        stream.step(q[end], root[end])


def test_the_last_frames_are_eased_onto_the_target_by_the_ramp_and_a_motion_on_course_is_left_alone():
    from motion_transition.inference.arrival import arrival_ramp, ease_frame_by_frame

    sk = synthetic_skeleton()
    T, start, end, blend = 20, 8, 18, 4
    arm = 5  # a joint above the legs
    angles = 0.05 * np.arange(T)                     # the arm turns 0.05 rad a frame about z
    q = np.zeros((T, sk.num_joints, 4))
    q[..., 0] = 1.0
    q[:, arm] = _wxyz(Rotation.from_euler("z", angles[:, None]))
    root = np.stack([0.5 * np.arange(T), np.full(T, 90.0), np.zeros(T)], axis=-1)
    eased_q, eased_root = ease_frame_by_frame(q, root, start, end, blend)
    np.testing.assert_allclose(eased_q, q, atol=1e-12)          # on course: it lands on the target
    np.testing.assert_allclose(eased_root, root, atol=1e-12)
    # The target 3 cm further along x and its arm 0.2 rad further: every one of the last frames
    # keeps its pace, so each is short of it by the same amount and gets the ramp's share.
    target_q, target_root = q.copy(), root.copy()
    target_root[end, 0] += 3.0
    target_q[end, arm] = _wxyz(Rotation.from_euler("z", angles[end] + 0.2))
    eased_q, eased_root = ease_frame_by_frame(target_q, target_root, start, end, blend)
    ramp = arrival_ramp(T, end, blend)
    assert ramp[end - 1] == pytest.approx(1 - (3 * 0.25 ** 2 - 2 * 0.25 ** 3))   # smoothstep by hand
    np.testing.assert_allclose(eased_root[start:end, 0] - root[start:end, 0], 3.0 * ramp[start:end], atol=1e-9)
    turned = Rotation.from_quat(eased_q[start:end, arm][:, [1, 2, 3, 0]]).as_euler("xyz")[:, 2]
    np.testing.assert_allclose(turned - angles[start:end], 0.2 * ramp[start:end], atol=1e-9)
    np.testing.assert_array_equal(eased_q[end:], target_q[end:])
    np.testing.assert_array_equal(eased_q[:end - blend], target_q[:end - blend])


# --- the real-time clean-up's own arithmetic, against the broadcasting functions it mirrors ---


def _unit_quats(rng, n):
    q = rng.standard_normal((n, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def test_the_one_frame_ik_gives_the_broadcasting_ik_s_rotations_bent_straight_or_on_target():
    from motion_transition.inference.foot_lock import _two_bone_ik_frame

    rng = np.random.default_rng(7)
    cases = [(Rotation.from_rotvec(0.5 * rng.standard_normal(3)), Rotation.from_euler("x", -rng.uniform(0.1, 1.5)),
              rng.uniform(-30, 30, 3) + [0.0, -60.0, 0.0]) for _ in range(20)]
    cases.append((Rotation.from_rotvec([0.3, 0.6, -0.2]), Rotation.identity(), np.array([3.0, -70.0, 5.0])))  # straight
    for root_rotation, knee_rotation, target in cases:
        local, g, p = _chain(root_rotation, knee_rotation)
        for goal in (target, p[2].copy(), p[0] + 2.0 * (p[2] - p[0])):   # anywhere, where it is, on its line
            expected = two_bone_ik(g[0], g[1], local[0], local[1], p[0], p[1], p[2], goal)
            got = _two_bone_ik_frame(*(tuple(x) for x in (g[0], g[1], local[0], local[1], p[0], p[1], p[2], goal)))
            np.testing.assert_allclose(np.array(got), np.array(expected), atol=1e-12)


def test_the_one_frame_ease_gives_eased_frame_s_pose():
    from motion_transition.inference.arrival import eased_frame
    from motion_transition.inference.foot_lock import _eased_pose

    rng = np.random.default_rng(11)
    J = 22
    for frames_left, weight in ((1, 0.84375), (2, 0.5), (3, 0.15625), (7, 0.01)):
        quats, target = _unit_quats(rng, J), _unit_quats(rng, J)
        previous = quats + 0.05 * rng.standard_normal((J, 4))
        previous /= np.linalg.norm(previous, axis=-1, keepdims=True)
        previous[:3] = quats[:3]             # joints that did not turn: an identity step
        previous[3:6] = -previous[3:6]       # the same rotations of the other sign
        root, previous_root, target_root = rng.standard_normal((3, 3)) * 50
        expected = eased_frame(quats, previous, root, previous_root, target, target_root, frames_left, weight)
        got = _eased_pose(quats, previous, root, previous_root, target, target_root, frames_left, weight)
        np.testing.assert_allclose(got[0], expected[0], atol=1e-12)
        np.testing.assert_allclose(got[1], expected[1], atol=1e-9)


def test_the_stream_s_kinematics_visit_the_legs_and_what_they_hang_from_and_agree_with_the_skeleton_s():
    from motion_transition.inference.foot_lock import _chain_kinematics, _leg_chain

    sk = synthetic_skeleton()
    chain = _leg_chain(sk, (sk.lower[:4], sk.lower[4:]))
    assert [joint for joint, _, _ in chain] == [0] + list(sk.lower)
    rng = np.random.default_rng(5)
    local, root = _unit_quats(rng, sk.num_joints), rng.standard_normal(3) * 20
    gq, gp = (np.asarray(x) for x in forward_kinematics_quat(local, root, sk.offsets, sk.parents))
    rotations, positions = _chain_kinematics(chain, local.tolist(), tuple(root))
    for joint, _, _ in chain:
        np.testing.assert_allclose(rotations[joint], gq[joint], atol=1e-13)
        np.testing.assert_allclose(positions[joint], gp[joint], atol=1e-11)


def _walk(sk, rng, T):
    """Each leg in turn planted (a little jitter) and lifted (hip and knee bent), the hip going
    and nearly stopping, the body turning and bobbing."""
    t = np.arange(T)
    q = np.zeros((T, sk.num_joints, 4))
    q[..., 0] = 1.0
    for phase, side in zip((0.0, np.pi), (sk.lower[:4], sk.lower[4:])):
        lift = np.maximum(np.sin(0.3 * t + phase), 0.0) ** 2
        q[:, side[0]] = _wxyz(Rotation.from_euler("x", (-0.2 - 0.5 * lift + 0.003 * rng.standard_normal(T))[:, None]))
        q[:, side[1]] = _wxyz(Rotation.from_euler("x", (0.4 + 1.0 * lift + 0.003 * rng.standard_normal(T))[:, None]))
        q[:, side[2]] = _wxyz(Rotation.from_euler("xz", np.stack((-0.2 + 0.003 * rng.standard_normal(T),
                                                                   0.003 * rng.standard_normal(T)), axis=-1)))
    arms = [j for j in range(1, sk.num_joints) if j not in sk.lower]
    q[:, arms] = _wxyz(Rotation.from_rotvec(0.1 * rng.standard_normal((T * len(arms), 3)))).reshape(T, len(arms), 4)
    q[:, 0] = _wxyz(Rotation.from_euler("y", (0.005 * t)[:, None]))
    root = np.zeros((T, 3))
    _, p0 = forward_kinematics_quat(q[:1], root[:1], sk.offsets, sk.parents)
    root[:, 1] = -np.asarray(p0)[0, sk.toes, 1].min() + np.abs(0.3 * rng.standard_normal(T))
    root[:, 0] = np.cumsum(np.where(np.sin(0.1 * t) > 0, 0.6, 0.1) * rng.random(T))
    return q, root


@pytest.mark.parametrize("ease", [True, False])
@pytest.mark.parametrize("blend_frames", [3, 5])
def test_the_frame_by_frame_clean_up_follows_the_whole_clip_through_a_walk_of_changing_contacts(ease, blend_frames):
    from motion_transition.inference.foot_lock import FootLockStream

    sk = synthetic_skeleton()
    rng = np.random.default_rng(blend_frames)
    T, start, end = 70, 10, 66
    q, root = _walk(sk, rng, T)
    for hip_speed_limit in (None, 0.3):
        whole, whole_root, contacts = lock_feet(q, root, sk, start, end, blend_frames=blend_frames,
                                                hip_speed_limit=hip_speed_limit, ease=ease)
        assert (np.diff(contacts[start:end].astype(int), axis=0) != 0).sum() >= 4   # feet touch down and lift off
        stream = FootLockStream(sk, q[:start], root[:start], q[end], root[end], end - start, blend_frames=blend_frames,
                                hip_speed_limit=hip_speed_limit, ease=ease)
        frames = [stream.step(q[i], root[i]) for i in range(start, end)]
        np.testing.assert_allclose(np.stack([f[0] for f in frames]), whole[start:end], atol=1e-9)
        np.testing.assert_allclose(np.stack([f[1] for f in frames]), whole_root[start:end], atol=1e-9)
        assert np.abs(whole[start:end] - q[start:end]).max() > 1e-3


def test_the_stream_refuses_legs_that_are_not_chains():
    from motion_transition.data.skeleton import Skeleton
    from motion_transition.inference.foot_lock import FootLockStream

    sk = synthetic_skeleton()
    lower = list(sk.lower)
    lower[1], lower[2] = lower[2], lower[1]     # knee and foot swapped
    bad = Skeleton(names=sk.names, parents=sk.parents, offsets=sk.offsets, lower=lower)
    q = np.zeros((3, sk.num_joints, 4))
    q[..., 0] = 1.0
    with pytest.raises(ValueError, match="chains"):
        FootLockStream(bad, q[:2], np.zeros((2, 3)), q[2], np.zeros(3), 5)
