"""Tests of :mod:`motion_transition.data.synthetic`: the files it writes, read back through the
BVH reader, and the physical plausibility of the motion in them (forward kinematics here)."""

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from motion_transition.data import rotations
from motion_transition.data.bvh.write import local_transforms
from motion_transition.data.bvh.files import read_bvh
from motion_transition.data.synthetic_body import JOINT_NAMES, synthetic_end_sites, synthetic_skeleton
from motion_transition.data.synthetic import clip_names, generate_synthetic

REPO = Path(__file__).resolve().parents[1]
ROOT_CHANNELS = ("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation")
JOINT_CHANNELS = ("Zrotation", "Yrotation", "Xrotation")
LAFAN1_NAMES = [
    "Hips", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToe", "RightUpLeg", "RightLeg", "RightFoot",
    "RightToe", "Spine", "Spine1", "Spine2", "Neck", "Head", "LeftShoulder", "LeftArm",
    "LeftForeArm", "LeftHand", "RightShoulder", "RightArm", "RightForeArm", "RightHand",
]
HIPS, L_UPLEG, L_FOOT, L_TOE, R_UPLEG, R_FOOT, R_TOE = 0, 1, 3, 4, 5, 7, 8
FILE_NAME = re.compile(r"^(walk|run|mixed)\d+_subject([1-5])\.bvh$")


# --- fixtures --------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def default_set(tmp_path_factory):
    """The default data set, written once for the module: ``[Path, ...]``."""
    return generate_synthetic(tmp_path_factory.mktemp("synthetic") / "set")


@pytest.fixture(scope="module")
def clips(default_set):
    """Per file: ``(path, bvh, positions (F, J, 3) cm, rotations (F, J, 3, 3))``."""
    return [(path, bvh, *forward_kinematics(bvh)) for path, bvh in ((p, read_bvh(p)) for p in default_set)]


def forward_kinematics(bvh):
    """World joint positions ``(F, J, 3)`` and rotations ``(F, J, 3, 3)`` from the local
    transforms of ``bvh``: ``R_j = R_parent @ r_j``, ``p_j = R_parent @ t_j + p_parent``."""
    quats, translations = local_transforms(bvh)
    local = rotations.quat_to_matrix(quats)
    frames, joints = quats.shape[:2]
    world_r = np.zeros((frames, joints, 3, 3))
    world_p = np.zeros((frames, joints, 3))
    for j, parent in enumerate(bvh.parents):
        if parent < 0:
            world_r[:, j], world_p[:, j] = local[:, j], translations[:, j]
        else:
            world_r[:, j] = world_r[:, parent] @ local[:, j]
            world_p[:, j] = (world_r[:, parent] @ translations[:, j, :, None])[..., 0] + world_p[:, parent]
    return world_p, world_r


def facing(positions):
    """Unwrapped heading ``(F,)`` (radians from +Z towards +X) of the hip: the horizontal
    direction perpendicular to the line between the upper legs (the conventions' rule)."""
    across = positions[:, L_UPLEG] - positions[:, R_UPLEG]
    forward = np.cross(across, [0.0, 1.0, 0.0])
    return np.unwrap(np.arctan2(forward[:, 0], forward[:, 2]))


def kind_of(path):
    return FILE_NAME.match(path.name).group(1)


# --- files -----------------------------------------------------------------------------------


def test_default_set_layout(default_set):
    names = [p.name for p in default_set]
    assert len(names) == 10 and len(set(names)) == 10
    assert all(FILE_NAME.match(n) for n in names), names
    subjects = sorted({int(FILE_NAME.match(n).group(2)) for n in names})
    assert subjects == [1, 2, 3, 4, 5]
    assert sorted(p.name for p in default_set[0].parent.iterdir()) == sorted(names)  # nothing else
    kinds = {FILE_NAME.match(n).group(1) for n in names}
    assert kinds == {"walk", "run", "mixed"}
    test_kinds = {FILE_NAME.match(n).group(1) for n in names if n.endswith("_subject5.bvh")}
    assert test_kinds == {"run", "mixed"}


def test_same_arguments_give_identical_bytes(tmp_path, default_set):
    again = generate_synthetic(tmp_path / "again")
    assert [p.name for p in again] == [p.name for p in default_set]
    for a, b in zip(again, default_set):
        assert a.read_bytes() == b.read_bytes(), a.name


def test_arguments_are_honoured(tmp_path):
    small = generate_synthetic(tmp_path / "a", clips_per_subject=3, frames_per_clip=90, seed=7)
    assert len(small) == 15
    assert all(read_bvh(p).motion.shape == (90, 6 + 21 * 3) for p in small)
    other_seed = generate_synthetic(tmp_path / "b", clips_per_subject=1, frames_per_clip=90, seed=8)
    same_seed = {p.name: p for p in small}
    assert all(p.read_bytes() != same_seed[p.name].read_bytes() for p in other_seed)
    # A clip depends on (seed, subject, clip index) only, not on how many clips there are.
    one = generate_synthetic(tmp_path / "c", clips_per_subject=1, frames_per_clip=90, seed=7)
    assert all(p.read_bytes() == same_seed[p.name].read_bytes() for p in one)
    with pytest.raises(ValueError):
        generate_synthetic(tmp_path / "d", clips_per_subject=0)
    assert not (tmp_path / "d").exists()


def test_clip_names_rotate_kinds():
    assert clip_names(1, 2) == [("walk", "walk1_subject1"), ("run", "run1_subject1")]
    assert clip_names(5, 2) == [("run", "run1_subject5"), ("mixed", "mixed1_subject5")]
    assert [stem for _, stem in clip_names(1, 4)] == ["walk1_subject1", "run1_subject1", "mixed1_subject1", "walk2_subject1"]


def test_files_read_back_with_the_lafan1_hierarchy(clips):
    names, parents, offsets = synthetic_skeleton()
    assert names == LAFAN1_NAMES == list(JOINT_NAMES)
    for path, bvh, _, _ in clips:
        assert bvh.names == LAFAN1_NAMES, path.name
        np.testing.assert_array_equal(bvh.parents, parents)
        np.testing.assert_allclose(bvh.offsets, offsets, atol=1e-6)
        assert [tuple(c) for c in bvh.channels] == [ROOT_CHANNELS] + [JOINT_CHANNELS] * 21
        assert sorted(bvh.end_sites) == sorted(synthetic_end_sites()) == [4, 8, 13, 17, 21]
        assert bvh.frame_time == pytest.approx(1 / 30, abs=1e-9)
        assert bvh.motion.shape == (400, 69)


def test_rest_pose_geometry():
    names, parents, offsets = synthetic_skeleton()
    rest = np.zeros((len(names), 3))
    for j, parent in enumerate(parents):
        if parent >= 0:
            rest[j] = rest[parent] + offsets[j]
    hip_height = 95.0  # the pelvis height of a standing character; the toes then rest at 2 cm
    assert rest[L_UPLEG, 0] > 0 > rest[R_UPLEG, 0]  # left leg at +X
    assert rest[L_TOE, 2] > rest[L_FOOT, 2]  # facing +Z
    assert hip_height + rest[L_TOE, 1] == pytest.approx(2.0)
    assert hip_height + rest[L_FOOT, 1] == pytest.approx(8.0)
    assert np.linalg.norm(offsets[2]) == pytest.approx(42.0) and np.linalg.norm(offsets[3]) == pytest.approx(42.0)
    assert rest[names.index("Head"), 1] > 50.0


# --- motion ----------------------------------------------------------------------------------


def test_bone_lengths_are_constant_and_legs_never_overstretch(clips):
    _, parents, offsets = synthetic_skeleton()
    for path, bvh, pos, _ in clips:
        for j, parent in enumerate(parents):
            if parent < 0:
                continue
            length = np.linalg.norm(pos[:, j] - pos[:, parent], axis=-1)
            np.testing.assert_allclose(length, np.linalg.norm(offsets[j]), atol=1e-3, err_msg=f"{path.name} joint {j}")
        for upleg, foot in ((L_UPLEG, L_FOOT), (R_UPLEG, R_FOOT)):
            extension = np.linalg.norm(pos[:, foot] - pos[:, upleg], axis=-1)
            assert extension.max() <= 84.0 + 1e-3, path.name


def test_toes_touch_the_ground_and_nothing_goes_below_it(clips):
    for path, _, pos, _ in clips:
        for toe in (L_TOE, R_TOE):
            assert 0.0 <= pos[:, toe, 1].min() <= 4.0, path.name
        assert pos[..., 1].min() >= -0.5, path.name


def test_low_toes_are_planted(clips):
    for path, _, pos, _ in clips:
        for toe in (L_TOE, R_TOE):
            height = pos[1:, toe, 1]
            speed = np.linalg.norm(np.diff(pos[:, toe, [0, 2]], axis=0), axis=-1)  # cm/frame
            low = height < 4.0
            assert low.mean() > 0.25, path.name  # a foot spends a good part of the gait on the ground
            assert np.mean(speed[low] < 1.0) > 0.8, path.name
            assert np.median(speed[low]) < 0.05, path.name


def test_feet_alternate_and_swing_feet_lift(clips):
    for path, _, pos, _ in clips:
        for toe in (L_TOE, R_TOE):
            height = pos[:, toe, 1]
            lifts = np.diff((height > 4.0).astype(int)) == 1
            assert lifts.sum() >= 4, path.name  # several steps per clip
            assert height.max() > 6.0, path.name


def test_hips_travel_like_walking_and_running(clips):
    for path, _, pos, _ in clips:
        hips = pos[:, HIPS]
        step = np.linalg.norm(np.diff(hips[:, [0, 2]], axis=0), axis=-1)
        mean_speed = step.mean() * 30.0  # cm/s
        # Speed over 1 s windows: robust to the sway and bob within a stride.
        window = np.linalg.norm(hips[30:, [0, 2]] - hips[:-30, [0, 2]], axis=-1)  # cm per second
        kind = kind_of(path)
        if kind == "walk":  # walking (80-160 cm/s) with stops
            assert 30.0 < mean_speed < 170.0, (path.name, mean_speed)
            assert 70.0 < window.max() < 200.0, path.name
        elif kind == "run":  # running (250-400 cm/s), perhaps slowing to a walk
            assert 150.0 < mean_speed < 420.0, (path.name, mean_speed)
            assert window.max() > 240.0, path.name
        else:
            assert 30.0 < mean_speed < 420.0, (path.name, mean_speed)
            assert window.max() > 70.0, path.name
        assert 60.0 < hips[:, 1].min() and hips[:, 1].max() < 97.0, path.name


def test_walk_and_mixed_clips_stop_and_stand(clips):
    for path, _, pos, _ in clips:
        if kind_of(path) == "run":
            continue
        hips = pos[:, HIPS, [0, 2]]
        # Some full second in which the hips move less than 10 cm: the character has stopped.
        window = np.linalg.norm(hips[30:] - hips[:-30], axis=-1)
        assert window.min() < 10.0, path.name


def test_heading_turns_both_ways(clips):
    rates = []
    for path, _, pos, _ in clips:
        heading = np.degrees(facing(pos))
        assert np.ptp(heading) > 30.0, path.name
        rates.append((heading[30:] - heading[:-30]))  # degrees per second
    rates = np.concatenate(rates)
    assert rates.max() > 20.0 and rates.min() < -20.0


def test_arms_swing_opposite_the_legs(clips):
    for path, _, pos, rot in clips:
        if kind_of(path) == "walk" or kind_of(path) == "run":
            # In the hip's heading frame: forward position of the left hand vs. the left foot.
            heading = facing(pos)
            forward = np.stack([np.sin(heading), np.zeros_like(heading), np.cos(heading)], -1)
            hand = ((pos[:, 17] - pos[:, HIPS]) * forward).sum(-1)
            foot = ((pos[:, L_FOOT] - pos[:, HIPS]) * forward).sum(-1)
            moving = np.linalg.norm(np.gradient(pos[:, HIPS, [0, 2]], axis=0), axis=-1) > 2.0
            corr = np.corrcoef(hand[moving], foot[moving])[0, 1]
            assert corr < -0.3, (path.name, corr)


def test_command_line(tmp_path):
    out = tmp_path / "cli"
    result = subprocess.run(
        [sys.executable, str(REPO / "data_prep" / "make_synthetic.py"), str(out), "--clips-per-subject", "1",
         "--frames", "60", "--seed", "3"],
        capture_output=True, text=True, check=True,
    )
    files = sorted(p.name for p in out.iterdir())
    assert len(files) == 5
    assert all(name in result.stdout for name in files)
    expected = generate_synthetic(tmp_path / "api", clips_per_subject=1, frames_per_clip=60, seed=3)
    assert all((out / p.name).read_bytes() == p.read_bytes() for p in expected)
