"""Tests of the generic BVH data set (``--dataset bvh``, motion_transition.data.generic_bvh) on
BVH folders written here, of skeletons other than the study's: a Mixamo-like one (15 joints,
namespaced names, Euler orders ZXY and ZYX, joints with rotation channels only or none) and one
with names no pattern knows (read with a skeleton map). The joints found and the forward
kinematics of a frame, the clear errors, resampling, the split rules, zips, the cache, and, when
the shared Bandai-Namco-2 zip is at hand, agreement with the named loader on its first files."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from motion_transition.data import datasets, generic_bvh
from motion_transition.data import rotations as rot
from motion_transition.data.bvh.format import BVHError
from motion_transition.data.datasets import DataError, build_motion_data, cache_path, load_motion_data
from motion_transition.data.generic_bvh import BVHOptions, find_leg_joints, parse_split_rule
from motion_transition.data.skeleton import forward_kinematics_quat

REPO = Path(__file__).resolve().parents[1]
BANDAI_ZIP = REPO.parent / "shared" / "data" / "bandai-namco-2" / "data.zip"

POS = ("Xposition", "Yposition", "Zposition")
ZXY = ("Zrotation", "Xrotation", "Yrotation")
ZYX = ("Zrotation", "Yrotation", "Xrotation")

# (name, parent, channels, offset) in depth-first file order.
MIXAMO = [
    ("mixamorig:Hips", -1, POS + ZXY, (0.0, 0.0, 0.0)),
    ("mixamorig:Spine", 0, POS + ZYX, (0.0, 10.0, 0.0)),  # position channels on a non-root joint
    ("mixamorig:Head", 1, ZYX, (0.0, 50.0, 0.0)),
    ("mixamorig:LeftArm", 1, ZYX, (15.0, 40.0, 0.0)),
    ("mixamorig:RightArm", 1, ZYX, (-15.0, 40.0, 0.0)),
    ("mixamorig:LeftUpLeg", 0, ZXY, (9.0, -4.0, 0.0)),
    ("mixamorig:LeftLeg", 5, ZYX, (0.0, -40.0, 0.0)),
    ("mixamorig:LeftFoot", 6, ZXY, (0.0, -38.0, 0.0)),
    ("mixamorig:LeftToeBase", 7, ZYX, (0.0, -6.0, 12.0)),
    ("mixamorig:LeftToe_End", 8, (), (0.0, 0.0, 5.0)),  # no channels at all
    ("mixamorig:RightUpLeg", 0, ZXY, (-9.0, -4.0, 0.0)),
    ("mixamorig:RightLeg", 10, ZYX, (0.0, -40.0, 0.0)),
    ("mixamorig:RightFoot", 11, ZXY, (0.0, -38.0, 0.0)),
    ("mixamorig:RightToeBase", 12, ZYX, (0.0, -6.0, 12.0)),
    ("mixamorig:RightToe_End", 13, (), (0.0, 0.0, 5.0)),
]
MIXAMO_LEGS = ("mixamorig:LeftUpLeg", "mixamorig:LeftLeg", "mixamorig:LeftFoot", "mixamorig:LeftToeBase",
               "mixamorig:RightUpLeg", "mixamorig:RightLeg", "mixamorig:RightFoot", "mixamorig:RightToeBase")
# A rig whose names no pattern knows; "world" sits above the hip "body" and is folded into it.
ODD = [
    ("world", -1, POS + ZYX, (0.0, 0.0, 0.0)),
    ("body", 0, ZXY, (0.0, 95.0, 0.0)),
    ("torso", 1, ZYX, (0.0, 12.0, 0.0)),
    ("legA_1", 1, ZYX, (8.0, -5.0, 0.0)),
    ("legA_2", 3, ZYX, (0.0, -42.0, 0.0)),
    ("legA_3", 4, ZYX, (0.0, -40.0, 0.0)),
    ("legA_4", 5, ("Xrotation",), (0.0, -5.0, 11.0)),  # one rotation channel
    ("legB_1", 1, ZYX, (-8.0, -5.0, 0.0)),
    ("legB_2", 7, ZYX, (0.0, -42.0, 0.0)),
    ("legB_3", 8, ZYX, (0.0, -40.0, 0.0)),
    ("legB_4", 9, ("Xrotation",), (0.0, -5.0, 11.0)),
]
ODD_MAP = {"left_upper_leg": "legA_1", "left_lower_leg": "legA_2", "left_foot": "legA_3", "left_toe": "legA_4",
           "right_upper_leg": "legB_1", "right_lower_leg": "legB_2", "right_foot": "legB_3", "right_toe": "legB_4"}


def bvh_text(joints, motion: np.ndarray, frame_time: float = 1 / 30) -> str:
    """A BVH file of ``joints`` [(name, parent, channels, offset)] and ``motion`` (F, C)."""
    children = {j: [k for k, joint in enumerate(joints) if joint[1] == j] for j in range(len(joints))}
    lines = ["HIERARCHY"]

    def emit(j: int, depth: int) -> None:
        pad = "\t" * depth
        name, parent, channels, offset = joints[j]
        lines.extend([f"{pad}{'ROOT' if parent < 0 else 'JOINT'} {name}", f"{pad}{{",
                      f"{pad}\tOFFSET {' '.join(f'{v:.6f}' for v in offset)}"])
        if channels:
            lines.append(f"{pad}\tCHANNELS {len(channels)} {' '.join(channels)}")
        for child in children[j]:
            emit(child, depth + 1)
        if not children[j]:
            lines.extend([f"{pad}\tEnd Site", f"{pad}\t{{", f"{pad}\t\tOFFSET 0.000000 2.000000 0.000000", f"{pad}\t}}"])
        lines.append(f"{pad}}}")

    emit(0, 0)
    lines += ["MOTION", f"Frames: {len(motion)}", f"Frame Time: {frame_time:.7f}"]
    lines += [" ".join(f"{v:.6f}" for v in row) for row in motion]
    return "\n".join(lines) + "\n"


def columns(joints) -> dict[tuple[str, str], int]:
    """(joint name, channel) -> motion column."""
    out, first = {}, 0
    for name, _, channels, _ in joints:
        for i, channel in enumerate(channels):
            out[(name, channel)] = first + i
        first += len(channels)
    return out


def random_motion(joints, frames: int, seed: int) -> np.ndarray:
    """(F, C): angles within ±30 degrees, positions walking along +X from their offsets."""
    rng = np.random.default_rng(seed)
    cols = columns(joints)
    motion = rng.uniform(-30.0, 30.0, size=(frames, len(cols)))
    for name, _, channels, offset in joints:
        for axis, channel in enumerate(POS):
            if channel in channels:
                motion[:, cols[(name, channel)]] = offset[axis] + rng.uniform(-1.0, 1.0, frames)
    if (joints[0][0], "Xposition") in cols:
        motion[:, cols[(joints[0][0], "Xposition")]] = 2.0 * np.arange(frames)
        motion[:, cols[(joints[0][0], "Yposition")]] = 90.0
    return motion


def write_set(folder: Path, joints=MIXAMO, stems=("walk_01",), frames=60, frame_time=1 / 30, seed=0) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for k, stem in enumerate(stems):
        (folder / f"{stem}.bvh").write_text(bvh_text(joints, random_motion(joints, frames, seed + k), frame_time))
    return folder


def axis_matrix(axis: str, degrees: float) -> np.ndarray:
    c, s = math.cos(math.radians(degrees)), math.sin(math.radians(degrees))
    return {"X": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]), "Y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "Z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]


def euler_matrix(joint, row: np.ndarray, cols) -> np.ndarray:
    """The written-order product of a joint's rotation channels (BVH: ``Zrotation Xrotation
    Yrotation`` is Rz @ Rx @ Ry), computed here apart from the library."""
    name, _, channels, _ = joint
    matrix = np.eye(3)
    for channel in channels:
        if channel.endswith("rotation"):
            matrix = matrix @ axis_matrix(channel[0], row[cols[(name, channel)]])
    return matrix


# --- (a) joints found by name, and the forward kinematics of a frame --------------------------


def test_mixamo_joints_are_found_by_name_and_fk_matches_the_hand_computed_pose(tmp_path, capsys):
    motion = random_motion(MIXAMO, 60, seed=3)
    cols = columns(MIXAMO)
    # Frame 0 by hand: hip at (10, 90, -5) turned 90 degrees about Y, the left thigh 90 degrees
    # about X, the rest of the left leg straight.
    motion[0, :] = 0.0
    motion[0, [cols[("mixamorig:Hips", a)] for a in POS]] = [10.0, 90.0, -5.0]
    motion[0, cols[("mixamorig:Hips", "Yrotation")]] = 90.0
    motion[0, cols[("mixamorig:LeftUpLeg", "Xrotation")]] = 90.0
    motion[0, [cols[("mixamorig:Spine", a)] for a in POS]] = [0.0, 10.0, 0.0]
    folder = tmp_path / "mixamo"
    folder.mkdir()
    (folder / "walk_01.bvh").write_text(bvh_text(MIXAMO, motion))
    data = build_motion_data("bvh", folder)
    skeleton = data.skeleton
    assert skeleton.num_joints == 15 and skeleton.names[0] == "mixamorig:Hips"
    assert [skeleton.names[j] for j in skeleton.lower] == list(MIXAMO_LEGS)  # ToeBase, not Toe_End
    out = capsys.readouterr().out
    assert "bvh: hip mixamorig:Hips" in out
    assert data.manifest["bvh"]["joints"]["left_toe"] == "mixamorig:LeftToeBase"

    _, positions = forward_kinematics_quat(data.local_quats[0].double().numpy(), data.root_positions[0].double().numpy(),
                                           skeleton.offsets, skeleton.parents)
    by_name = dict(zip(skeleton.names, positions))
    # Ry(90) takes (x, y, z) to (z, y, -x); Rx(90) takes the leg's -Y to -Z.
    expected = {"mixamorig:LeftUpLeg": (10, 86, -14), "mixamorig:LeftLeg": (-30, 86, -14),
                "mixamorig:LeftFoot": (-68, 86, -14), "mixamorig:LeftToeBase": (-74, 74, -14)}
    for name, position in expected.items():
        np.testing.assert_allclose(by_name[name], position, atol=1e-3)

    # Frame 7 (random angles in both Euler orders): the chain composed joint by joint.
    row = motion[7]
    joint_of = {j[0]: j for j in MIXAMO}
    world_rotation = euler_matrix(joint_of["mixamorig:Hips"], row, cols)
    world_position = row[[cols[("mixamorig:Hips", a)] for a in POS]]
    _, positions = forward_kinematics_quat(data.local_quats[7].double().numpy(), data.root_positions[7].double().numpy(),
                                           skeleton.offsets, skeleton.parents)
    by_name = dict(zip(skeleton.names, positions))
    for name in MIXAMO_LEGS[:4] + ("mixamorig:LeftToe_End",):
        world_position = world_position + world_rotation @ np.asarray(joint_of[name][3])
        world_rotation = world_rotation @ euler_matrix(joint_of[name], row, cols)
        np.testing.assert_allclose(by_name[name], world_position, atol=2e-3)
    # The spine's position channels wander up to 1 cm from its OFFSET: the bone keeps its OFFSET,
    # and the departure is reported.
    np.testing.assert_allclose(by_name["mixamorig:Spine"] - by_name["mixamorig:Hips"],
                               euler_matrix(joint_of["mixamorig:Hips"], row, cols) @ np.asarray(joint_of["mixamorig:Spine"][3]),
                               atol=2e-3)
    assert list(data.manifest["bvh"]["moved_joints"]) == ["mixamorig:Spine"]
    assert "the position channels of 1 joint leave their OFFSET" in out


def _hierarchy(pairs, upper_legs):
    """names, parents and offsets of [(name, parent name)], the two upper legs either side."""
    names = [n for n, _ in pairs]
    parents = [-1] + [names.index(p) for _, p in pairs[1:]]
    offsets = np.tile([0.0, -10.0, 0.0], (len(names), 1))
    offsets[names.index(upper_legs[0])] = [10.0, 0.0, 0.0]
    offsets[names.index(upper_legs[1])] = [-10.0, 0.0, 0.0]
    return names, parents, offsets


def _leg(parent, *names):
    return [(n, p) for n, p in zip(names, (parent,) + names[:-1])]


# scheme -> (joints as (name, parent name), the hip, the left leg, the right leg).
SCHEMES = {
    "lafan1": ([("Hips", None)] + _leg("Hips", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToe")
               + _leg("Hips", "RightUpLeg", "RightLeg", "RightFoot", "RightToe") + [("Spine", "Hips")], "Hips",
               ("LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToe"), ("RightUpLeg", "RightLeg", "RightFoot", "RightToe")),
    "bandai": ([("joint_Root", None), ("Hips", "joint_Root")] + _leg("Hips", "UpperLeg_L", "LowerLeg_L", "Foot_L", "Toes_L")
               + _leg("Hips", "UpperLeg_R", "LowerLeg_R", "Foot_R", "Toes_R"), "Hips",
               ("UpperLeg_L", "LowerLeg_L", "Foot_L", "Toes_L"), ("UpperLeg_R", "LowerLeg_R", "Foot_R", "Toes_R")),
    "cmu": ([("Hips", None)] + _leg("Hips", "LHipJoint", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase")
            + _leg("Hips", "RHipJoint", "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase"), "Hips",
            ("LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase"), ("RightUpLeg", "RightLeg", "RightFoot", "RightToeBase")),
    "mixamo": ([("mixamorig:Hips", None)]
               + _leg("mixamorig:Hips", *(f"mixamorig:Left{p}" for p in ("UpLeg", "Leg", "Foot", "ToeBase", "Toe_End")))
               + _leg("mixamorig:Hips", *(f"mixamorig:Right{p}" for p in ("UpLeg", "Leg", "Foot", "ToeBase", "Toe_End"))),
               "mixamorig:Hips", MIXAMO_LEGS[:4], MIXAMO_LEGS[4:]),
    "unreal": ([("root", None), ("pelvis", "root")] + _leg("pelvis", "thigh_l", "calf_l", "foot_l", "ball_l")
               + [("thigh_twist_01_l", "thigh_l")] + _leg("pelvis", "thigh_r", "calf_r", "foot_r", "ball_r"), "pelvis",
               ("thigh_l", "calf_l", "foot_l", "ball_l"), ("thigh_r", "calf_r", "foot_r", "ball_r")),
    "prefix": ([("Pelvis", None)] + _leg("Pelvis", "L_Thigh", "L_Calf", "L_Foot", "L_Toe")
               + _leg("Pelvis", "R_Thigh", "R_Calf", "R_Foot", "R_Toe"), "Pelvis",
               ("L_Thigh", "L_Calf", "L_Foot", "L_Toe"), ("R_Thigh", "R_Calf", "R_Foot", "R_Toe")),
    "biped": ([("Bip01", None), ("Bip01 Pelvis", "Bip01"), ("Bip01 Spine", "Bip01 Pelvis")]
              + _leg("Bip01 Spine", "Bip01 L Thigh", "Bip01 L Calf", "Bip01 L Foot", "Bip01 L Toe0", "Bip01 L Toe0Nub")
              + _leg("Bip01 Spine", "Bip01 R Thigh", "Bip01 R Calf", "Bip01 R Foot", "Bip01 R Toe0"), "Bip01 Pelvis",
              ("Bip01 L Thigh", "Bip01 L Calf", "Bip01 L Foot", "Bip01 L Toe0"),
              ("Bip01 R Thigh", "Bip01 R Calf", "Bip01 R Foot", "Bip01 R Toe0")),
    "camel-case": ([("root", None)] + _leg("root", "LThigh", "LKnee", "LAnkle", "LToe")
                   + _leg("root", "RThigh", "RKnee", "RAnkle", "RToe"), "root",
                   ("LThigh", "LKnee", "LAnkle", "LToe"), ("RThigh", "RKnee", "RAnkle", "RToe")),
    "old-style": ([("Hips", None)] + _leg("Hips", "LeftHip", "LeftKnee", "LeftAnkle", "LeftToe")
                  + _leg("Hips", "RightHip", "RightKnee", "RightAnkle", "RightToe"), "Hips",
                  ("LeftHip", "LeftKnee", "LeftAnkle", "LeftToe"), ("RightHip", "RightKnee", "RightAnkle", "RightToe")),
}


@pytest.mark.parametrize("scheme", sorted(SCHEMES))
def test_the_common_naming_schemes_are_recognised(scheme):
    pairs, hip, left, right = SCHEMES[scheme]
    names, parents, offsets = _hierarchy(pairs, (left[0], right[0]))
    legs = find_leg_joints(names, parents, offsets, f"{scheme}.bvh")
    assert legs.lower == tuple(left) + tuple(right) and legs.hip == hip


# --- (b) a skeleton map for names no pattern knows -----------------------------------------------


def test_unknown_names_need_a_skeleton_map_which_then_reads_them(tmp_path):
    folder = write_set(tmp_path / "odd", joints=ODD)
    with pytest.raises(DataError) as err:
        build_motion_data("bvh", folder)
    message = str(err.value)
    assert "walk_01.bvh" in message and "left upper leg" in message and "--skeleton-map" in message
    assert "legA_1" in message  # the joints it saw

    mapping = tmp_path / "map.json"
    mapping.write_text(json.dumps({"hip": "body", **ODD_MAP}))
    data = build_motion_data("bvh", folder, options=BVHOptions(skeleton_map=str(mapping)))
    skeleton = data.skeleton
    assert skeleton.names[0] == "body" and skeleton.num_joints == len(ODD) - 1  # "world" folded into the hip
    assert [skeleton.names[j] for j in skeleton.lower] == list(ODD_MAP.values())
    motion = random_motion(ODD, 60, seed=0)
    cols = columns(ODD)
    for f in (0, 33):
        world = euler_matrix(ODD[0], motion[f], cols)
        hip = world @ euler_matrix(ODD[1], motion[f], cols)
        np.testing.assert_allclose(data.root_positions[f].numpy(),
                                   motion[f, :3] + world @ np.asarray(ODD[1][3]), atol=1e-3)
        np.testing.assert_allclose(rot.quat_to_matrix(data.local_quats[f, 0].double().numpy()), hip, atol=1e-5)

    # A map of the legs alone: the hip is where they meet.
    mapping.write_text(json.dumps(ODD_MAP))
    data = build_motion_data("bvh", folder, options=BVHOptions(skeleton_map=str(mapping)))
    assert data.skeleton.names[0] == "body" and data.manifest["bvh"]["found_by"]["hip"] == "where the legs meet"


@pytest.mark.parametrize("content, expected", [
    ({"left_toe": "nope"}, "'nope', which the file does not have"),
    ({"left_knee": "legA_2"}, "unknown keys left_knee"),
    ({"left_toe": "legA_4", "right_toe": "legA_4"}, "given for two roles"),
    ([1, 2], "expected a JSON object"),
])
def test_a_bad_skeleton_map_is_named(tmp_path, content, expected):
    folder = write_set(tmp_path / "odd", joints=ODD)
    mapping = tmp_path / "map.json"
    mapping.write_text(json.dumps(content))
    with pytest.raises(DataError, match=expected):
        build_motion_data("bvh", folder, options=BVHOptions(skeleton_map=str(mapping)))


def test_a_root_with_a_second_child_cannot_be_folded(tmp_path):
    joints = [("world", -1, POS + ZYX, (0.0, 0.0, 0.0)), ("prop", 0, ZYX, (50.0, 0.0, 0.0))] + [
        (name, parent + 1, channels, offset) for name, parent, channels, offset in ODD[1:]]
    joints[2] = ("body", 0, ZXY, (0.0, 95.0, 0.0))
    folder = write_set(tmp_path / "odd", joints=joints)
    mapping = tmp_path / "map.json"
    mapping.write_text(json.dumps(ODD_MAP))
    with pytest.raises(DataError, match=r"walk_01\.bvh: the joints above the hip body \(world, prop\) must form one "
                                        r"chain.*body hangs off world"):
        build_motion_data("bvh", folder, options=BVHOptions(skeleton_map=str(mapping)))


# --- (c) a missing toe -----------------------------------------------------------------------------


def test_a_skeleton_without_toes_is_a_clear_error(tmp_path):
    kept = [k for k, joint in enumerate(MIXAMO) if "Toe" not in joint[0]]  # the toes are leaves
    no_toes = [(name, kept.index(parent) if parent >= 0 else -1, channels, offset)
               for name, parent, channels, offset in (MIXAMO[k] for k in kept)]
    folder = write_set(tmp_path / "no-toes", joints=no_toes)
    with pytest.raises(DataError) as err:
        build_motion_data("bvh", folder)
    message = str(err.value)
    assert "walk_01.bvh" in message and "left toe" in message and "--skeleton-map" in message
    assert "mixamorig:LeftFoot" in message and "a toe joint below each foot" in message


# --- (d) frame rates ---------------------------------------------------------------------------------


@pytest.mark.parametrize("fps", [60, 120])
def test_a_multiple_of_30_fps_keeps_every_kth_frame(tmp_path, capsys, fps):
    step = fps // 30
    motion = random_motion(MIXAMO, 60 * step, seed=4)
    fast, slow = tmp_path / "fast", tmp_path / "slow"
    fast.mkdir(), slow.mkdir()
    (fast / "run_01.bvh").write_text(bvh_text(MIXAMO, motion, frame_time=1 / fps))
    (slow / "run_01.bvh").write_text(bvh_text(MIXAMO, motion[::step]))
    resampled, reference = build_motion_data("bvh", fast), build_motion_data("bvh", slow)
    assert resampled.clip_length(0) == 60 == reference.clip_length(0)  # of 60 * step frames
    np.testing.assert_array_equal(resampled.local_quats.numpy(), reference.local_quats.numpy())
    np.testing.assert_array_equal(resampled.root_positions.numpy(), reference.root_positions.numpy())
    assert resampled.manifest["bvh"]["resampled"] == [{"name": "run_01.bvh", "fps": pytest.approx(fps, rel=1e-3),
                                                       "keep_every": step}]
    assert resampled.summary()["resampled_clips"] == 1 and reference.summary()["resampled_clips"] == 0
    assert f"1 file at {fps} fps resampled to 30 fps (1 frame in {step} kept): run_01.bvh" in capsys.readouterr().out


@pytest.mark.parametrize("fps", [24, 25, 50])
def test_another_frame_rate_is_refused_naming_the_file_and_rate(tmp_path, fps):
    folder = write_set(tmp_path / "film", stems=("take_1", "take_2"), frame_time=1 / fps)
    with pytest.raises(DataError, match=rf"take_1\.bvh: {fps} fps"):
        build_motion_data("bvh", folder)


# --- (e) one clip, short clips, nothing left ------------------------------------------------------


def test_one_clip_and_a_short_clip_that_is_skipped_and_listed(tmp_path, capsys):
    folder = write_set(tmp_path / "one", stems=("dance_7",), frames=51)  # 51: one 50-frame window
    data = build_motion_data("bvh", folder)
    assert data.num_clips == 1 and data.clips[0]["split"] == "train" and len(data.window_starts("train", 50, 25)) == 1
    write_set(folder, stems=("dance_8",), frames=50, seed=5)  # no window: skipped
    capsys.readouterr()
    data = build_motion_data("bvh", folder)
    assert [c["name"] for c in data.clips] == ["dance_7.bvh"]
    assert data.manifest["bvh"]["skipped"] == [{"name": "dance_8.bvh", "frames": 50}]
    assert data.summary()["skipped_clips"] == 1
    out = capsys.readouterr().out
    assert "skipped 1 clip too short for a 50-frame training window" in out and "dance_8.bvh (50 frames)" in out
    assert build_motion_data("bvh", folder, options=BVHOptions(window=20)).num_clips == 2


def test_every_clip_too_short_or_no_bvh_at_all_is_an_error(tmp_path):
    folder = write_set(tmp_path / "short", stems=("a_1", "a_2"), frames=30)
    with pytest.raises(DataError, match=r"every clip is too short for a 50-frame training window.*at most 30"):
        build_motion_data("bvh", folder)
    (tmp_path / "empty").mkdir()
    with pytest.raises((DataError, BVHError), match="no BVH files"):
        build_motion_data("bvh", tmp_path / "empty")


# --- (f) splits and clip fields ------------------------------------------------------------------------


def test_the_default_split_is_every_tenth_file_and_a_regex_split(tmp_path):
    stems = [f"walk_{k:02d}" for k in range(12)]
    folder = write_set(tmp_path / "many", stems=stems, frames=52)
    data = build_motion_data("bvh", folder)
    assert [data.clips[c]["name"] for c in data.clip_indices("test")] == ["walk_09.bvh"]  # position 9: i % 10 == 9
    assert data.clips[3] == {"name": "walk_03.bvh", "member": "walk_03.bvh", "content": "walk", "style": "",
                             "subject": 0, "take": 3, "split": "train"}
    every3 = build_motion_data("bvh", folder, options=BVHOptions(split="every:3"))
    assert [c["take"] for c in every3.clips if c["split"] == "test"] == [2, 5, 8, 11]
    regex = build_motion_data("bvh", folder, options=BVHOptions(split=r"regex:_0[14]\.bvh$"))
    assert [c["take"] for c in regex.clips if c["split"] == "test"] == [1, 4]
    assert all(c["split"] == "train" for c in build_motion_data("bvh", folder, options=BVHOptions(split="none")).clips)


@pytest.mark.parametrize("rule", ["every:0", "every:x", "regex:", "regex:(", "tenth", "every"])
def test_a_bad_split_rule_is_refused(rule):
    with pytest.raises(DataError, match="--split"):
        parse_split_rule(rule)


@pytest.mark.parametrize("name, content, take", [("walk_03.bvh", "walk", 3), ("Run-12.bvh", "Run", 12),
                                                 ("jump.bvh", "jump", 0), ("007.bvh", "007", 7),
                                                 ("turn left 2.bvh", "turn left", 2)])
def test_clip_content_is_the_stem_without_its_number(name, content, take):
    info = generic_bvh.clip_info(name, "train")
    assert (info["content"], info["take"], info["style"], info["subject"]) == (content, take, "", 0)


# --- (g) a zip is the folder -----------------------------------------------------------------------------


def test_a_zip_of_the_folder_gives_the_same_data(tmp_path):
    folder = write_set(tmp_path / "set", stems=[f"jog_{k}" for k in range(3)], frames=55)
    archive = tmp_path / "set.zip"
    with zipfile.ZipFile(archive, "w") as z:
        for path in sorted(folder.iterdir()):
            z.write(path, path.name)
    options = BVHOptions(split="every:2")
    from_zip, from_folder = build_motion_data("bvh", archive, options=options), build_motion_data("bvh", folder, options=options)
    np.testing.assert_array_equal(from_zip.local_quats.numpy(), from_folder.local_quats.numpy())
    np.testing.assert_array_equal(from_zip.root_positions.numpy(), from_folder.root_positions.numpy())
    assert from_zip.clips == from_folder.clips and from_zip.skeleton.to_dict() == from_folder.skeleton.to_dict()


# --- (h) the cache -----------------------------------------------------------------------------------------


def test_the_cache_is_reused_and_rebuilt_when_the_map_or_the_split_changes(tmp_path, monkeypatch, capsys):
    folder = write_set(tmp_path / "odd", joints=ODD, stems=("a_1", "a_2"))
    mapping, cache_dir = tmp_path / "map.json", tmp_path / "cache"
    mapping.write_text(json.dumps(ODD_MAP))
    options = BVHOptions(skeleton_map=str(mapping))
    first = load_motion_data("bvh", folder, cache_dir=cache_dir, options=options)
    cache = cache_path("bvh", folder, cache_dir)
    manifest = json.loads(cache.with_suffix(".manifest.json").read_text())
    assert manifest["bvh"]["found_by"]["hip"] == "where the legs meet" and manifest["bvh_options"]["split"] == "every:10"
    builds = []
    real_build = datasets.build_motion_data
    monkeypatch.setattr(datasets, "build_motion_data", lambda *a, **k: builds.append(a) or real_build(*a, **k))
    again = load_motion_data("bvh", folder, cache_dir=cache_dir, options=options)
    assert builds == [] and again.clips == first.clips

    mapping.write_text(json.dumps({"hip": "body", **ODD_MAP}))  # same joints, other content
    capsys.readouterr()
    rebuilt = load_motion_data("bvh", folder, cache_dir=cache_dir, options=options)
    assert len(builds) == 1 and "the skeleton map changed" in capsys.readouterr().out
    assert rebuilt.manifest["bvh"]["found_by"]["hip"] == "skeleton map"
    load_motion_data("bvh", folder, cache_dir=cache_dir, options=options)
    assert len(builds) == 1

    split = BVHOptions(skeleton_map=str(mapping), split="every:2")
    assert load_motion_data("bvh", folder, cache_dir=cache_dir, options=split).clips[1]["split"] == "test"
    assert len(builds) == 2 and "the split rule changed (every:10 -> every:2)" in capsys.readouterr().out


def test_options_are_only_for_the_bvh_data_set(tmp_path):
    with pytest.raises(DataError, match="for --dataset bvh"):
        generic_bvh.options_for("lafan1", skeleton_map="map.json")
    assert generic_bvh.options_for("lafan1") is None
    # the notebooks pass the default rule whatever the data set: for a named one it is no rule
    assert generic_bvh.options_for("lafan1", "", "every:10") is None
    with pytest.raises(DataError, match="for --dataset bvh"):
        generic_bvh.options_for("lafan1", "", "every:2")
    assert generic_bvh.options_for("bvh", None, None) == BVHOptions()
    assert generic_bvh.options_for("bvh", "", "regex:^test/") == BVHOptions(split="regex:^test/")
    with pytest.raises(DataError, match="for --dataset bvh"):
        build_motion_data("lafan1", tmp_path, options=BVHOptions())


def test_the_default_window_is_the_training_window():
    from motion_transition.training.config import TrainConfig, config_problems

    assert generic_bvh.TRAINING_WINDOW == TrainConfig().window
    assert TrainConfig(dataset="bvh", skeleton_map="m.json").data_options() == BVHOptions(skeleton_map="m.json")
    assert TrainConfig().data_options() is None
    assert [p.field for p in config_problems({"dataset": "lafan1", "skeleton_map": "m.json"})] == ["skeleton_map"]
    assert [p.field for p in config_problems({"dataset": "bvh", "bvh_split": "tenth"})] == ["bvh_split"]
    assert config_problems({"dataset": "bvh", "bvh_split": "regex:_1"}) == []


def test_build_dataset_command_line_reads_a_bvh_folder(tmp_path):
    folder = write_set(tmp_path / "odd", joints=ODD, stems=("a_1", "a_2", "a_3"))
    mapping = tmp_path / "map.json"
    mapping.write_text(json.dumps(ODD_MAP))
    script = str(REPO / "data_prep" / "build_dataset.py")
    done = subprocess.run([sys.executable, script, "--dataset", "bvh", "--data", str(folder), "--skeleton-map",
                           str(mapping), "--split", "every:3", "--cache-dir", str(tmp_path / "cache")],
                          capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "bvh: hip body" in done.stdout and "3 clips" in done.stdout and "test :     1 clips" in done.stdout
    done = subprocess.run([sys.executable, script, "--dataset", "bvh", "--data", str(folder), "--cache-dir",
                           str(tmp_path / "cache")], capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert done.returncode == 1 and "--skeleton-map" in done.stderr and len(done.stderr.strip().splitlines()) == 1


# --- the Bandai-Namco-2 files read as a generic set ------------------------------------------------------


@pytest.mark.skipif(not BANDAI_ZIP.is_file(), reason="the shared Bandai-Namco-2 zip is not here")
def test_bandai_files_read_as_bvh_equal_the_named_loader(tmp_path):
    with zipfile.ZipFile(BANDAI_ZIP) as source, zipfile.ZipFile(tmp_path / "part.zip", "w") as part:
        members = sorted(n for n in source.namelist() if n.endswith(".bvh"))[:40]
        for member in members:
            part.writestr(member, source.read(member))
            if member[:-4] + ".json" in source.namelist():  # the labels beside each clip
                part.writestr(member[:-4] + ".json", source.read(member[:-4] + ".json"))
    archive = tmp_path / "part.zip"
    bandai = build_motion_data("bandai-namco-2", archive)
    test_rule = r"regex:_\d\d0\.bvh$"  # Bandai's test split: take numbers divisible by 10
    everything = build_motion_data("bvh", archive, options=BVHOptions(split=test_rule, window=1))
    np.testing.assert_array_equal(everything.local_quats.numpy(), bandai.local_quats.numpy())
    np.testing.assert_array_equal(everything.root_positions.numpy(), bandai.root_positions.numpy())
    np.testing.assert_array_equal(everything.clip_starts, bandai.clip_starts)
    assert [c["split"] for c in everything.clips] == [c["split"] for c in bandai.clips]
    assert everything.skeleton.to_dict() == bandai.skeleton.to_dict()

    generic = build_motion_data("bvh", archive, options=BVHOptions(split=test_rule))  # the 50-frame window
    kept = [c for c in range(bandai.num_clips) if bandai.clip_length(c) > 50]
    assert [c["name"] for c in generic.clips] == [bandai.clips[c]["name"] for c in kept] and kept
    for split in ("train", "test"):
        g_quats, g_roots, g_clip = generic.windows(split, 50, 25)
        b_quats, b_roots, b_clip = bandai.windows(split, 50, 25)
        np.testing.assert_array_equal(g_quats.numpy(), b_quats.numpy())
        np.testing.assert_array_equal(g_roots.numpy(), b_roots.numpy())
        assert [generic.clips[c]["name"] for c in g_clip] == [bandai.clips[c]["name"] for c in b_clip]
    assert generic.window_starts("test", 50, 25)  # take 040 has a test window
