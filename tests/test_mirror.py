"""Mirroring against independent truth: partners from names, the identity of mirroring twice,
and forward kinematics of the mirrored motion against the reflected positions of the partner
joints, on the synthetic skeleton and on a skeleton whose right limbs point the other way."""

import numpy as np
import pytest

from motion_transition.data import mirror
from motion_transition.data.skeleton import Skeleton, forward_kinematics_quat


def test_partners_are_read_from_the_names():
    names = ["Hips", "LeftUpLeg", "RightUpLeg", "Spine", "Shoulder_L", "Shoulder_R", "LThigh", "RThigh", "l_hand", "r_hand"]
    assert mirror.mirror_pairs(names) == [0, 2, 1, 3, 5, 4, 7, 6, 9, 8]
    with pytest.raises(ValueError, match="LeftFoot"):
        mirror.mirror_pairs(["Hips", "LeftFoot", "RightHand"])


def random_motion(skeleton, frames=20, seed=0):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(frames, len(skeleton.names), 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return q.astype(np.float32), rng.normal(scale=50.0, size=(frames, 3)).astype(np.float32)


def check(skeleton):
    q, p = random_motion(skeleton)
    mq, mp = mirror.mirror_motion(q, p, skeleton)
    qq, pp = mirror.mirror_motion(mq, mp, skeleton)
    # The same rotations (a quaternion and its negative are one rotation) and the same positions.
    assert np.abs(np.abs((qq * q).sum(-1)) - 1.0).max() < 1e-5 and np.abs(pp - p).max() < 1e-4
    pairs = mirror.mirror_pairs(skeleton.names)
    _, positions = forward_kinematics_quat(q, p, skeleton.offsets, skeleton.parents)
    _, mirrored = forward_kinematics_quat(mq, mp, skeleton.offsets, skeleton.parents)
    expected = positions[:, pairs] * np.array([-1.0, 1.0, 1.0])
    assert np.abs(mirrored - expected).max() < 1e-3


def test_mirror_of_the_synthetic_skeleton(data):
    assert mirror.symmetry_error(data.skeleton) == pytest.approx(0.0, abs=1e-6)
    check(data.skeleton)


def test_mirror_of_a_skeleton_with_behaviour_mirrored_limbs():
    # As in Bandai-Namco-2: the hips are lateral along Y, the chest along Z, the right limbs'
    # bones point along -X where the left ones point along +X.
    names = ["Hips", "Spine", "Chest", "Head", "Shoulder_L", "Hand_L", "Shoulder_R", "Hand_R",
             "UpperLeg_L", "LowerLeg_L", "Foot_L", "Toes_L", "UpperLeg_R", "LowerLeg_R", "Foot_R", "Toes_R"]
    parents = [-1, 0, 1, 2, 2, 4, 2, 6, 0, 8, 9, 10, 0, 12, 13, 14]
    offsets = np.array([[0, 90, 0], [15, 0, 0], [9, 0, 0], [16, 0, 0], [13, 0, 5], [25, 0, 0], [13, 0, -5], [-25, 0, 0],
                        [-2, -6, 0], [40, 0, 0], [41, 0, 0], [12, 0, 0], [-2, 6, 0], [-40, 0, 0], [-41, 0, 0],
                        [-12, 0, 0]], dtype=float)
    lower = [8, 9, 10, 11, 12, 13, 14, 15]
    skeleton = Skeleton(names, parents, offsets, lower=lower)
    assert mirror.symmetry_error(skeleton) == pytest.approx(0.0)
    check(skeleton)
