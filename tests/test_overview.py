"""The data-set description of notebook 00 against counts made by hand on the synthetic set
(5 clips of 200 frames: subjects 1-4 train, subject 5 test)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from motion_transition.data import overview


def test_clip_table_and_split_counts(data):
    clips = overview.clip_table(data)
    assert len(clips) == 5 and (clips["frames"] == 200).all()
    assert list(clips["split"]).count("test") == 1
    table = overview.split_table(data, clips)
    # starts 0, 40, 80, 120 (start + 65 < 200); 160 + 65 is past the end
    assert table.loc["test", "windows 65 @ 40"] == 4
    assert table.loc["train", "windows 65 @ 40"] == 16
    # starts 0, 20, ..., 140 (140 + 50 = 190 < 200; 160 + 50 = 210 is not)
    assert table.loc["total", "windows 50 @ 20"] == 5 * 8
    assert table.loc["total", "frames"] == 1000 and table.loc["total", "duration (min)"] == round(1000 / 30 / 60, 1)


def test_per_label_sums_to_the_clip_table(data):
    clips = overview.clip_table(data)
    content = overview.per_label(clips, "content")
    assert content["clips total"].sum() == 5 and content["frames total"].sum() == 1000
    assert (content["clips train"] + content["clips test"] == content["clips total"]).all()


def test_pick_clip_prefers_a_test_walk_and_finds_a_named_clip(data):
    first = data.clips[0]["name"]
    assert overview.pick_clip(data, first) == 0
    assert overview.pick_clip(data, first[: -len(".bvh")]) == 0
    assert data.clips[overview.pick_clip(data)]["split"] == "test"
    with pytest.raises(ValueError, match="no clip 'absent'"):
        overview.pick_clip(data, "absent")


def test_the_rest_pose_frame_is_the_least_rotated(data):
    planted = int(data.clip_starts[2]) + 17
    saved = data.local_quats[planted].clone()
    try:
        data.local_quats[planted, 1:] = torch.tensor([1.0, 0.0, 0.0, 0.0])
        assert overview.rest_pose_frame(data) == (planted, 2, 17)
    finally:
        data.local_quats[planted] = saved


def test_joint_groups(data):
    sk = data.skeleton
    groups = [overview.joint_group(sk, j) for j in range(sk.num_joints)]
    assert groups[0] == "hip" and groups.count("lower") == len(sk.lower)
    assert np.all([groups[j] == "upper" for j in sk.upper])
