"""Tests of motion_transition.data.datasets on tiny BVH files written here: the split and window
rules, the folding of Bandai-Namco-2's joint_Root, the labels, the cache and its manifest,
and a clear error (naming the file, leaving no cache behind) for each kind of bad input.
Also the command line data_prep/build_dataset.py."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from motion_transition.data import datasets
from motion_transition.data import rotations as rot
from motion_transition.data.bvh.format import BVHError
from motion_transition.data.datasets import DataError, build_motion_data, cache_path, load_motion_data

REPO = Path(__file__).resolve().parents[1]
BAD_INPUT = (DataError, BVHError)

POSITION = ("Xposition", "Yposition", "Zposition")
LAFAN_ROTATION = ("Zrotation", "Yrotation", "Xrotation")
BANDAI_ROTATION = ("Zrotation", "Xrotation", "Yrotation")

# (name, parent) in depth-first file order; the 22 joints of LaFAN1.
LAFAN_JOINTS = [
    ("Hips", -1), ("LeftUpLeg", 0), ("LeftLeg", 1), ("LeftFoot", 2), ("LeftToe", 3),
    ("RightUpLeg", 0), ("RightLeg", 5), ("RightFoot", 6), ("RightToe", 7),
    ("Spine", 0), ("Spine1", 9), ("Spine2", 10), ("Neck", 11), ("Head", 12),
    ("LeftShoulder", 11), ("LeftArm", 14), ("LeftForeArm", 15), ("LeftHand", 16),
    ("RightShoulder", 11), ("RightArm", 18), ("RightForeArm", 19), ("RightHand", 20),
]  # fmt: skip
# Bandai-Namco-2: joint_Root above Hips, 22 joints in the file, 21 once folded.
BANDAI_JOINTS = [
    ("joint_Root", -1), ("Hips", 0), ("Spine", 1), ("Chest", 2), ("Neck", 3), ("Head", 4),
    ("Shoulder_L", 3), ("UpperArm_L", 6), ("LowerArm_L", 7), ("Hand_L", 8),
    ("Shoulder_R", 3), ("UpperArm_R", 10), ("LowerArm_R", 11), ("Hand_R", 12),
    ("UpperLeg_L", 1), ("LowerLeg_L", 14), ("Foot_L", 15), ("Toes_L", 16),
    ("UpperLeg_R", 1), ("LowerLeg_R", 18), ("Foot_R", 19), ("Toes_R", 20),
]  # fmt: skip


def _offset(name: str, index: int) -> list[float]:
    """A plausible, non-degenerate offset (cm): left joints at +X, right at -X, legs down."""
    side = 1.0 if ("Left" in name or name.endswith("_L")) else -1.0 if ("Right" in name or name.endswith("_R")) else 0.0
    if "Leg" in name or "Foot" in name or "Toe" in name:
        return [9.0 * side if "Up" in name else 0.5 * side, -40.0 if "Toe" not in name else -4.0, 2.0 if "Toe" in name else 0.0]
    return [12.0 * side, 8.0 + index % 3, 0.5]


def bvh_text(joints, channels, offsets, motion: np.ndarray) -> str:
    """A BVH file: ``joints`` [(name, parent)] depth first, ``channels`` per joint, ``offsets``
    (J, 3), ``motion`` (F, C). Leaves get an End Site."""
    children = {j: [k for k, (_, p) in enumerate(joints) if p == j] for j in range(len(joints))}
    lines = ["HIERARCHY"]

    def emit(j: int, depth: int) -> None:
        pad = "\t" * depth
        name, parent = joints[j]
        lines.extend([f"{pad}{'ROOT' if parent < 0 else 'JOINT'} {name}", f"{pad}{{",
                      f"{pad}\tOFFSET {' '.join(f'{v:.6f}' for v in offsets[j])}",
                      f"{pad}\tCHANNELS {len(channels[j])} {' '.join(channels[j])}"])
        for child in children[j]:
            emit(child, depth + 1)
        if not children[j]:
            lines.extend([f"{pad}\tEnd Site", f"{pad}\t{{", f"{pad}\t\tOFFSET 0.000000 3.000000 0.000000", f"{pad}\t}}"])
        lines.append(f"{pad}}}")

    emit(0, 0)
    lines += ["MOTION", f"Frames: {len(motion)}", "Frame Time: 0.0333333"]
    lines += [" ".join(f"{v:.6f}" for v in row) for row in motion]
    return "\n".join(lines) + "\n"


def lafan_file(frames: int, seed: int = 0, joints=LAFAN_JOINTS) -> str:
    """A LaFAN1-layout file: root with 6 channels, other joints 3 (ZYX), small random angles."""
    rng = np.random.default_rng(seed)
    channels = [POSITION + LAFAN_ROTATION] + [LAFAN_ROTATION] * (len(joints) - 1)
    offsets = np.array([_offset(name, j) for j, (name, _) in enumerate(joints)])
    offsets[0] = [0.0, 90.0, 0.0]
    motion = rng.uniform(-20.0, 20.0, size=(frames, 3 + 3 * len(joints)))
    motion[:, :3] = np.array([2.0, 0.0, 1.0]) * np.arange(frames)[:, None] + [0.0, 90.0, 0.0]
    return bvh_text(joints, channels, offsets, motion)


def write_lafan_set(folder: Path, lengths=(70, 70, 70, 70, 70)) -> Path:
    """``walk1_subject{1..5}.bvh`` with the given frame counts."""
    folder.mkdir(parents=True, exist_ok=True)
    for subject, frames in enumerate(lengths, start=1):
        (folder / f"walk1_subject{subject}.bvh").write_text(lafan_file(frames, seed=subject))
    return folder


def bandai_motion(frames: int, seed: int) -> np.ndarray:
    """(F, 6 J) channel values: positions (cm) then ZXY angles (degrees) per joint."""
    rng = np.random.default_rng(seed)
    motion = np.zeros((frames, 6 * len(BANDAI_JOINTS)))
    offsets = bandai_offsets()
    for j in range(len(BANDAI_JOINTS)):
        motion[:, 6 * j:6 * j + 3] = offsets[j]  # position channels hold the offsets, as in the data set
        motion[:, 6 * j + 3:6 * j + 6] = rng.uniform(-25.0, 25.0, size=(frames, 3))
    # A joint_Root that moves and turns, so that folding it into the hip is really tested.
    motion[:, 0:3] = [[5.0 + f, 0.0, -3.0 + 0.5 * f] for f in range(frames)]
    motion[:, 3:6] = rng.uniform(-60.0, 60.0, size=(frames, 3))
    motion[:, 6:9] = [[1.0, 90.0 + 0.2 * f, 2.0] for f in range(frames)]
    return motion


def bandai_offsets() -> np.ndarray:
    offsets = np.array([_offset(name, j) for j, (name, _) in enumerate(BANDAI_JOINTS)])
    offsets[0], offsets[1] = [0.0, 0.0, 0.0], [0.0, 90.0, 0.0]
    return offsets


def write_bandai_set(folder: Path, takes=(1, 10), frames: int = 12) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    channels = [POSITION + BANDAI_ROTATION] * len(BANDAI_JOINTS)
    for take in takes:
        stem = f"dataset-2_walk_normal_{take:03d}"
        text = bvh_text(BANDAI_JOINTS, channels, bandai_offsets(), bandai_motion(frames, seed=take))
        (folder / f"{stem}.bvh").write_text(text)
        (folder / f"{stem}.json").write_text(json.dumps({"content": 0, "style": 5}))
    return folder


def cache_files(cache_dir: Path) -> list[str]:
    """The cache folder's files, less the lock files builds take turns with."""
    return sorted(p.name for p in cache_dir.iterdir() if p.suffix != ".lock") if cache_dir.exists() else []


# --- LaFAN1 layout: split and windows --------------------------------------------------------


def test_lafan1_split_puts_subject_5_in_test(tmp_path):
    data = build_motion_data("lafan1", write_lafan_set(tmp_path / "lafan"))
    assert [c["name"] for c in data.clips] == [f"walk1_subject{s}.bvh" for s in range(1, 6)]
    assert [c["split"] for c in data.clips] == ["train"] * 4 + ["test"]
    assert data.clips[0]["content"] == "walk" and data.clips[0]["take"] == 1 and data.clips[4]["subject"] == 5
    assert data.skeleton.num_joints == 22 and data.skeleton.names[0] == "Hips"
    assert data.summary() == {"dataset": "lafan1", "clips": 5, "frames": 350, "joints": 22, "train_clips": 4,
                              "train_frames": 280, "test_clips": 1, "test_frames": 70}


def test_window_rule_is_start_plus_window_strictly_below_the_length(tmp_path):
    # Subject 1: 106 frames -> starts 0 and 40 (40 + 65 = 105 < 106); subject 2: 105 frames ->
    # start 0 only (105 is not < 105); subject 3: 66 -> 0; subject 4: exactly 65 -> none.
    data = build_motion_data("lafan1", write_lafan_set(tmp_path / "lafan", lengths=(106, 105, 66, 65, 70)))
    assert data.window_starts("train", 65, 40) == [(0, 0), (0, 40), (1, 0), (2, 0)]
    assert data.window_starts("test", 65, 40) == [(4, 0)]
    assert data.window_starts("test", 70, 40) == []
    quats, roots, clip_of = data.windows("train", 65, 40)
    assert quats.shape == (4, 65, 22, 4) and roots.shape == (4, 65, 3)
    np.testing.assert_array_equal(clip_of, [0, 0, 1, 2])
    clip_quats, clip_roots = data.clip_frames(0)
    np.testing.assert_array_equal(quats[1].numpy(), clip_quats[40:105].numpy())
    np.testing.assert_array_equal(roots[1].numpy(), clip_roots[40:105].numpy())


def test_local_quaternions_are_unit_and_sign_continuous(tmp_path):
    data = build_motion_data("lafan1", write_lafan_set(tmp_path / "lafan"))
    q = data.local_quats.numpy()
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-5)
    for c in range(data.num_clips):
        s, e = data.clip_starts[c], data.clip_starts[c + 1]
        assert (np.sum(q[s + 1:e] * q[s:e - 1], axis=-1) >= 0).all()


# --- Bandai-Namco-2: split, folding, labels --------------------------------------------------


def test_bandai_split_by_take_and_labels(tmp_path):
    data = build_motion_data("bandai-namco-2", write_bandai_set(tmp_path / "bandai", takes=(1, 9, 10, 20)))
    splits = {c["take"]: c["split"] for c in data.clips}
    assert splits == {1: "train", 9: "train", 10: "test", 20: "test"}
    for clip in data.clips:
        assert (clip["content"], clip["style"]) == ("walk", "normal")
        assert (clip["content_id"], clip["style_id"]) == (0, 5)


def test_bandai_joint_root_is_folded_into_the_hip(tmp_path):
    frames = 12
    data = build_motion_data("bandai-namco-2", write_bandai_set(tmp_path / "bandai", takes=(1,), frames=frames))
    skeleton = data.skeleton
    file_names = [name for name, _ in BANDAI_JOINTS]
    assert skeleton.num_joints == 21 and skeleton.names == file_names[1:]
    # Parents refer to the same joints by name as in the file, the hip being the root now.
    for j, name in enumerate(skeleton.names[1:], start=1):
        file_parent = BANDAI_JOINTS[file_names.index(name)][1]
        assert skeleton.names[skeleton.parents[j]] == file_names[file_parent]
    np.testing.assert_allclose(skeleton.offsets[1:], bandai_offsets()[2:])
    assert [skeleton.names[j] for j in skeleton.toes] == ["Toes_L", "Toes_R"]

    motion = bandai_motion(frames, seed=1)
    root_rotation = Rotation.from_euler("ZXY", motion[:, 3:6], degrees=True)
    hip_rotation = Rotation.from_euler("ZXY", motion[:, 9:12], degrees=True)
    # The hip's world transform is joint_Root's composed with the hip's own.
    expected_position = motion[:, 0:3] + root_rotation.apply(motion[:, 6:9])
    expected_rotation = (root_rotation * hip_rotation).as_matrix()
    np.testing.assert_allclose(data.root_positions.numpy(), expected_position, atol=1e-3)
    np.testing.assert_allclose(rot.quat_to_matrix(data.local_quats[:, 0].numpy()), expected_rotation, atol=1e-5)
    # The other joints keep their own local rotations.
    spine = Rotation.from_euler("ZXY", motion[:, 15:18], degrees=True).as_matrix()
    np.testing.assert_allclose(rot.quat_to_matrix(data.local_quats[:, 1].numpy()), spine, atol=1e-5)


# --- the cache -------------------------------------------------------------------------------


def test_cache_is_written_with_a_manifest_and_reused(tmp_path, monkeypatch):
    folder = write_lafan_set(tmp_path / "lafan")
    cache_dir = tmp_path / "cache"
    first = load_motion_data("lafan1", folder, cache_dir=cache_dir)
    cache = cache_path("lafan1", folder, cache_dir)
    assert cache_files(cache_dir) == sorted([cache.name, cache.with_suffix(".manifest.json").name])
    manifest = json.loads(cache.with_suffix(".manifest.json").read_text())
    assert [(f["member"], f["size"], f["mtime_ns"]) for f in manifest["files"]] == [
        (p.name, p.stat().st_size, p.stat().st_mtime_ns) for p in sorted(folder.glob("*.bvh"))]
    assert [f["sha256"] for f in manifest["files"]] == [
        hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.glob("*.bvh"))]
    assert manifest["code_version"] == first.manifest["code_version"]
    assert manifest["summary"]["clips"] == 5 and "build_seconds" in manifest and "built_at" in manifest

    def no_rebuild(*args, **kwargs):
        raise AssertionError("the cache should have been reused")

    monkeypatch.setattr(datasets, "build_motion_data", no_rebuild)
    again = load_motion_data("lafan1", folder, cache_dir=cache_dir)
    np.testing.assert_array_equal(again.local_quats.numpy(), first.local_quats.numpy())
    assert again.clips == first.clips and again.skeleton.same_hierarchy(first.skeleton)


def test_cache_is_rebuilt_when_a_file_changes_size(tmp_path, capsys):
    folder = write_lafan_set(tmp_path / "lafan")
    cache_dir = tmp_path / "cache"
    assert load_motion_data("lafan1", folder, cache_dir=cache_dir).clip_length(4) == 70
    (folder / "walk1_subject5.bvh").write_text(lafan_file(80, seed=5))
    data = load_motion_data("lafan1", folder, cache_dir=cache_dir, verbose=True)
    assert data.clip_length(4) == 80
    assert "stale" in capsys.readouterr().out
    manifest = json.loads(cache_path("lafan1", folder, cache_dir).with_suffix(".manifest.json").read_text())
    assert manifest["summary"]["test_frames"] == 80


def _same_size_edit(path: Path) -> None:
    """Change one digit of ``path``'s last motion value, keeping its size and mtime's second."""
    text = path.read_text()
    cut = text.rstrip().rfind(".") + 1
    digit = "1" if text[cut] != "1" else "2"
    path.write_text(text[:cut] + digit + text[cut + 1:])


def test_a_same_size_edit_of_a_folder_file_rebuilds_the_cache_and_says_which(tmp_path, capsys):
    folder = write_lafan_set(tmp_path / "lafan")
    first = load_motion_data("lafan1", folder, cache_dir=tmp_path / "cache")
    edited = folder / "walk1_subject5.bvh"
    size = edited.stat().st_size
    _same_size_edit(edited)
    assert edited.stat().st_size == size
    data = load_motion_data("lafan1", folder, cache_dir=tmp_path / "cache")
    assert "walk1_subject5.bvh changed content (same size)" in capsys.readouterr().out
    assert not np.array_equal(data.local_quats.numpy(), first.local_quats.numpy())


def test_a_touched_but_unchanged_file_keeps_the_cache(tmp_path, monkeypatch):
    folder = write_lafan_set(tmp_path / "lafan")
    load_motion_data("lafan1", folder, cache_dir=tmp_path / "cache")
    touched = folder / "walk1_subject2.bvh"
    os.utime(touched, ns=(touched.stat().st_atime_ns, touched.stat().st_mtime_ns + 5_000_000_000))

    def no_rebuild(*args, **kwargs):
        raise AssertionError("same bytes: the cache should have been reused")

    monkeypatch.setattr(datasets, "build_motion_data", no_rebuild)
    load_motion_data("lafan1", folder, cache_dir=tmp_path / "cache")


def test_a_same_size_edit_inside_a_zip_rebuilds_the_cache(tmp_path, capsys):
    folder = write_lafan_set(tmp_path / "lafan")
    archive = tmp_path / "lafan1.zip"

    def pack():
        with zipfile.ZipFile(archive, "w") as z:
            for path in sorted(folder.iterdir()):
                z.write(path, f"lafan1/{path.name}")

    pack()
    first = load_motion_data("lafan1", archive, cache_dir=tmp_path / "cache")
    _same_size_edit(folder / "walk1_subject1.bvh")
    pack()
    data = load_motion_data("lafan1", archive, cache_dir=tmp_path / "cache")
    assert "lafan1/walk1_subject1.bvh changed content (CRC-32)" in capsys.readouterr().out
    assert not np.array_equal(data.local_quats.numpy(), first.local_quats.numpy())


@pytest.mark.parametrize("damage", ["truncated", "empty", "foreign"])
def test_a_damaged_cache_is_rebuilt_not_a_traceback(tmp_path, capsys, damage):
    folder = write_lafan_set(tmp_path / "lafan")
    first = load_motion_data("lafan1", folder, cache_dir=tmp_path / "cache")
    cache = cache_path("lafan1", folder, tmp_path / "cache")
    if damage == "truncated":
        cache.write_bytes(cache.read_bytes()[: cache.stat().st_size // 2])
    elif damage == "empty":
        cache.write_bytes(b"")
    else:
        import torch

        torch.save([1, 2, 3], cache)
    data = load_motion_data("lafan1", folder, cache_dir=tmp_path / "cache")
    out = capsys.readouterr().out
    assert f"cache {cache}" in out and "rebuilding" in out
    np.testing.assert_array_equal(data.local_quats.numpy(), first.local_quats.numpy())
    assert load_motion_data("lafan1", folder, cache_dir=tmp_path / "cache").clips == first.clips


def test_a_temp_file_stranded_by_a_killed_build_is_removed(tmp_path, capsys):
    folder = write_lafan_set(tmp_path / "lafan")
    cache = cache_path("lafan1", folder, tmp_path / "cache")
    cache.parent.mkdir(parents=True)
    stranded = cache.parent / f"{cache.name}.k1ll3d.tmp"
    stranded.write_bytes(b"half a cache")
    load_motion_data("lafan1", folder, cache_dir=tmp_path / "cache")
    assert not stranded.exists() and f"removed {stranded}" in capsys.readouterr().out
    assert cache_files(tmp_path / "cache") == sorted([cache.name, cache.with_suffix(".manifest.json").name])


def test_two_first_time_builds_of_the_synthetic_set_at_once_both_succeed(tmp_path):
    script = ("import sys; from motion_transition.data.datasets import load_motion_data; "
              "d = load_motion_data('synthetic', sys.argv[1], cache_dir=sys.argv[2]); print(len(d.local_quats))")
    runs = [subprocess.Popen([sys.executable, "-c", script, str(tmp_path / "synthetic"), str(tmp_path / "cache")],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    results = [run.communicate(timeout=300) + (run.returncode,) for run in runs]
    assert all(code == 0 for _, _, code in results), [err for _, err, _ in results]
    frames = {out.strip().splitlines()[-1] for out, _, _ in results}
    assert len(frames) == 1
    assert not list(tmp_path.glob(".synthetic.*.tmp")) and not list((tmp_path / "cache").glob("*.tmp"))


# --- bad input: a clear error naming the file, and no cache ----------------------------------


def _break_motion_line(text: str, frame: int, edit) -> str:
    """``text`` with the motion line of ``frame`` (0-based) replaced by ``edit(values)``."""
    lines = text.splitlines()
    first = lines.index("MOTION") + 3
    lines[first + frame] = edit(lines[first + frame].split())
    return "\n".join(lines) + "\n"


def _truncate(text: str) -> str:
    """``text`` cut in the middle of motion line 30 of the 70 that its header announces."""
    lines = text.splitlines()
    first = lines.index("MOTION") + 3
    return "\n".join(lines[:first + 30] + [lines[first + 30][: len(lines[first + 30]) // 2]])


def _drop_frames(text: str) -> str:
    """``text`` with whole motion lines, but 30 of the 70 frames its header announces."""
    lines = text.splitlines()
    return "\n".join(lines[: lines.index("MOTION") + 3 + 30]) + "\n"


# problem -> (how to break a 70-frame LaFAN1-layout file, what the error must say).
BROKEN_FILES = {
    "truncated": (_truncate, "expected 69 values, found 35"),
    "frames missing": (_drop_frames, "30 of the 70 frames"),
    "one value missing": (lambda text: _break_motion_line(text, 12, lambda v: " ".join(v[:-1])),
                          "expected 69 values, found 68"),
    "not a number": (lambda text: _break_motion_line(text, 7, lambda v: " ".join(v[:5] + ["abc"] + v[6:])),
                     "non-numeric value 'abc'"),
}


@pytest.mark.parametrize("problem", sorted(BROKEN_FILES))
def test_a_broken_file_is_named_and_leaves_no_cache(tmp_path, problem):
    folder = write_lafan_set(tmp_path / "lafan")
    broken = folder / "walk1_subject3.bvh"
    edit, expected = BROKEN_FILES[problem]
    broken.write_text(edit(broken.read_text()))
    cache_dir = tmp_path / "cache"
    with pytest.raises(BAD_INPUT) as err:
        load_motion_data("lafan1", folder, cache_dir=cache_dir)
    assert "walk1_subject3.bvh" in str(err.value) and expected in str(err.value)
    assert cache_files(cache_dir) == []


def test_a_broken_motion_line_is_named_by_its_line_number(tmp_path):
    folder = write_lafan_set(tmp_path / "lafan")
    broken = folder / "walk1_subject2.bvh"
    text = BROKEN_FILES["one value missing"][0](broken.read_text())
    broken.write_text(text)
    line = text.splitlines().index("MOTION") + 3 + 12 + 1  # 1-based
    with pytest.raises(BAD_INPUT, match=rf"walk1_subject2\.bvh.*line {line}"):
        build_motion_data("lafan1", folder)


def test_a_file_with_another_hierarchy_is_named(tmp_path):
    folder = write_lafan_set(tmp_path / "lafan")
    fewer_joints = LAFAN_JOINTS[:-1]  # no RightHand
    (folder / "walk1_subject4.bvh").write_text(lafan_file(70, seed=4, joints=fewer_joints))
    cache_dir = tmp_path / "cache"
    with pytest.raises(DataError, match=r"walk1_subject4\.bvh.*hierarchy differs"):
        load_motion_data("lafan1", folder, cache_dir=cache_dir)
    assert cache_files(cache_dir) == []


def test_an_empty_folder_is_an_error(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(BAD_INPUT, match="no BVH files"):
        load_motion_data("lafan1", tmp_path / "empty", cache_dir=tmp_path / "cache")
    assert cache_files(tmp_path / "cache") == []


def test_a_missing_path_is_an_error(tmp_path):
    with pytest.raises(DataError, match="does not exist") as err:
        load_motion_data("bandai-namco-2", tmp_path / "nowhere.zip", cache_dir=tmp_path / "cache")
    assert "nowhere.zip" in str(err.value)
    assert cache_files(tmp_path / "cache") == []


def test_a_zip_without_bvh_files_is_an_error(tmp_path):
    archive = tmp_path / "data.zip"
    with zipfile.ZipFile(archive, "w") as z:
        z.writestr("data/README.txt", "no motion here")
    with pytest.raises(BAD_INPUT, match="no BVH files") as err:
        load_motion_data("lafan1", archive, cache_dir=tmp_path / "cache")
    assert "data.zip" in str(err.value)
    assert cache_files(tmp_path / "cache") == []


def test_a_zip_of_bvh_files_is_read_like_a_folder(tmp_path):
    folder = write_bandai_set(tmp_path / "bandai")
    archive = tmp_path / "data.zip"
    with zipfile.ZipFile(archive, "w") as z:
        for path in sorted(folder.iterdir()):
            z.write(path, f"data/{path.name}")
    from_zip, from_folder = build_motion_data("bandai-namco-2", archive), build_motion_data("bandai-namco-2", folder)
    np.testing.assert_array_equal(from_zip.local_quats.numpy(), from_folder.local_quats.numpy())
    assert from_zip.clips == from_folder.clips


# --- the command line ------------------------------------------------------------------------


def _build_dataset(*args, cwd):
    return subprocess.run([sys.executable, str(REPO / "data_prep" / "build_dataset.py"), *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, timeout=120)


def test_build_dataset_command_line(tmp_path):
    folder = write_lafan_set(tmp_path / "lafan")
    done = _build_dataset("--dataset", "lafan1", "--data", folder, "--cache-dir", tmp_path / "cache", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "5 clips" in done.stdout and "built in" in done.stdout
    assert cache_path("lafan1", folder, tmp_path / "cache").is_file()

    (folder / "walk1_subject5.bvh").write_text(BROKEN_FILES["not a number"][0](lafan_file(70, seed=5)))
    done = _build_dataset("--dataset", "lafan1", "--data", folder, "--cache-dir", tmp_path / "cache2", cwd=tmp_path)
    assert done.returncode == 1
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "walk1_subject5.bvh" in lines[0] and "non-numeric value 'abc'" in lines[0]
    assert cache_files(tmp_path / "cache2") == []


def test_heldout_content_split_holds_whole_classes_out_of_training(tmp_path):
    from motion_transition.data.datasets import HELDOUT_CONTENT, DataError, load_motion_data, with_heldout_content
    from motion_transition.data.synthetic import generate_synthetic

    generate_synthetic(tmp_path / "set", clips_per_subject=2, frames_per_clip=120)
    data = load_motion_data("synthetic", tmp_path / "set", cache_dir=tmp_path / "cache")
    contents = sorted({c["content"] for c in data.clips})
    held = contents[:1]
    split = with_heldout_content(data, held)
    for before, after in zip(data.clips, split.clips):
        if before["content"] in held:
            assert after["split"] == "test"
        else:
            assert after["split"] == {"train": "train", "test": "unused"}[before["split"]]
    assert split.clip_indices("test") and all(split.clips[c]["content"] in held for c in split.clip_indices("test"))
    assert with_heldout_content(split, held).clips == split.clips          # idempotent
    assert [c["split"] for c in data.clips].count("unused") == 0              # the original is untouched
    with pytest.raises(DataError, match="not in the data set"):
        with_heldout_content(data, ["moonwalk"])
    assert HELDOUT_CONTENT["bandai-namco-2"] == ("run", "walk-turn-left", "wave-both-hands")


def test_a_cache_build_reports_its_progress_file_by_file(tmp_path):
    import io

    from motion_transition.util.progress import Progress

    folder = write_lafan_set(tmp_path / "lafan")
    calls = []
    load_motion_data("lafan1", folder, cache_dir=tmp_path / "cache", progress=lambda *call: calls.append(call))
    assert [c[:2] for c in calls] == [(k, 5) for k in range(6)]
    assert calls[0][2] == "walk1_subject1.bvh" and calls[-1][2] == "files read"
    stream = io.StringIO()
    printer = Progress("building", 1, every_s=0.0, stream=stream)
    load_motion_data("lafan1", folder, cache_dir=tmp_path / "cache", rebuild=True, progress=printer)
    lines = stream.getvalue().splitlines()
    assert lines[0].startswith("building: 0/5 (0 %) walk1_subject1.bvh")
    assert lines[-1].startswith("building: 5/5 (100 %) files read")
