"""Tests of motion_transition.data.bvh against independent truth: BVH texts written out by hand
here, scipy's Euler conventions, and line numbers counted in the texts themselves."""

from __future__ import annotations

import os
import re
import zipfile

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from motion_transition.data.bvh import files as bvh_files, motion as bvh_motion
from motion_transition.data.skeleton import bone_length_difference
from motion_transition.data.bvh import (BVH, BVHError, BVHSource, format_bvh, from_local_transforms, list_bvh_sources,
                                        local_transforms, parse_bvh, read_bvh, read_bvh_bytes, read_bvh_source,
                                        rotation_order, write_bvh)

POS = ("Xposition", "Yposition", "Zposition")
LAFAN_ROOT = POS + ("Zrotation", "Yrotation", "Xrotation")
LAFAN_JOINT = ("Zrotation", "Yrotation", "Xrotation")
BANDAI = POS + ("Zrotation", "Xrotation", "Yrotation")


# --- building BVH texts by hand --------------------------------------------------------------


def skeleton_text(joints, indent="\t") -> list[str]:
    """HIERARCHY lines for ``joints``: a list of (name, parent, offset, channels, end_site or
    None), parents before children, written depth first the way the files on disk are."""
    children = {i: [] for i in range(-1, len(joints))}
    for i, (_, parent, *_rest) in enumerate(joints):
        children[parent].append(i)
    lines = ["HIERARCHY"]

    def emit(i, depth):
        name, parent, offset, channels, end_site = joints[i]
        pad = indent * depth
        lines.append(f"{pad}{'ROOT' if parent < 0 else 'JOINT'} {name}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}{indent}OFFSET {' '.join(repr(float(v)) for v in offset)}")
        if channels:
            lines.append(f"{pad}{indent}CHANNELS {len(channels)} {' '.join(channels)}")
        for child in children[i]:
            emit(child, depth + 1)
        if end_site is not None:
            lines.extend([f"{pad}{indent}End Site", f"{pad}{indent}{{",
                          f"{pad}{indent}{indent}OFFSET {' '.join(repr(float(v)) for v in end_site)}",
                          f"{pad}{indent}}}"])
        lines.append(f"{pad}}}")

    emit(children[-1][0], 0)
    return lines


def bvh_text(joints, motion, frame_time=1 / 30, number=lambda v: f"{v:.6f}", newline="\n") -> str:
    lines = skeleton_text(joints)
    lines += ["MOTION", f"Frames: {len(motion)}", f"Frame Time: {frame_time!r}"]
    lines += [" ".join(number(v) for v in row) for row in motion]
    return newline.join(lines) + newline


def lafan_joints():
    """A small LaFAN1-style skeleton: root with 6 channels, others ZYX, End Sites on leaves."""
    return [
        ("Hips", -1, (0.0, 90.0, 0.0), LAFAN_ROOT, None),
        ("LeftUpLeg", 0, (10.0, -5.0, 0.5), LAFAN_JOINT, None),
        ("LeftLeg", 1, (0.0, -40.0, 0.0), LAFAN_JOINT, None),
        ("LeftFoot", 2, (0.0, -40.0, 2.0), LAFAN_JOINT, (0.0, -5.0, 12.0)),
        ("Spine", 0, (0.0, 10.0, -1.25), LAFAN_JOINT, None),
        ("Head", 4, (0.0, 30.0, 0.0), LAFAN_JOINT, (0.0, 15.0, 0.0)),
    ]


def bandai_joints():
    """A Bandai-Namco-2-style skeleton: joint_Root above Hips, 6 channels ZXY everywhere."""
    return [
        ("joint_Root", -1, (0.0, 0.0, 0.0), BANDAI, None),
        ("Hips", 0, (4.5925, 91.4895, -427.239), BANDAI, None),
        ("Spine", 1, (15.7357, 0.0, 0.0), BANDAI, (0.0, 0.0, 0.0)),
        ("UpperLeg_L", 1, (-2.19248, -6.46944, 0.0), BANDAI, None),
        ("Toes_L", 3, (11.7543, 0.0, 1.87007e-05), BANDAI, (0.0, 0.0, 0.0)),
    ]


def random_motion(joints, frames, seed=0):
    rng = np.random.default_rng(seed)
    columns = []
    for _, _, offset, channels, _ in joints:
        for name in channels:
            if name.endswith("position"):
                columns.append(offset["XYZ".index(name[0])] + rng.normal(0, 20, frames))
            else:
                columns.append(rng.uniform(-179, 179, frames))
    return np.stack(columns, axis=1)


def write_text(path, text):
    path.write_bytes(text.encode())
    return path


def assert_same_bvh(a: BVH, b: BVH, atol=1e-4):
    assert a.names == b.names
    np.testing.assert_array_equal(a.parents, b.parents)
    assert [tuple(c) for c in a.channels] == [tuple(c) for c in b.channels]
    np.testing.assert_allclose(a.offsets, b.offsets, atol=atol, rtol=0)
    assert sorted(a.end_sites) == sorted(b.end_sites)
    for j in a.end_sites:
        np.testing.assert_allclose(a.end_sites[j], b.end_sites[j], atol=atol, rtol=0)
    assert a.frame_time == pytest.approx(b.frame_time, abs=1e-9)
    assert a.motion.shape == b.motion.shape
    np.testing.assert_allclose(a.motion, b.motion, atol=atol, rtol=0)


def scipy_quat_wxyz(degrees, order):
    """Quaternions (w first) of intrinsic Euler angles, by scipy (which returns x, y, z, w)."""
    xyzw = Rotation.from_euler(order.upper(), degrees, degrees=True).as_quat()
    return np.concatenate((xyzw[..., 3:], xyzw[..., :3]), axis=-1)


def assert_same_rotations(q1, q2, atol=1e-9):
    """Equal as rotations: q and -q are the same rotation."""
    dots = np.abs((q1 * q2).sum(-1))
    np.testing.assert_allclose(dots, 1.0, atol=atol)


def matrices(q_wxyz):
    return Rotation.from_quat(np.concatenate((q_wxyz[..., 1:], q_wxyz[..., :1]), axis=-1).reshape(-1, 4)).as_matrix()


# --- parsing ---------------------------------------------------------------------------------


def test_parse_lafan_style_hierarchy_and_motion():
    joints = lafan_joints()
    motion = random_motion(joints, 7)
    bvh = parse_bvh(bvh_text(joints, motion), source="walk1_subject1.bvh")
    assert bvh.names == [j[0] for j in joints]
    np.testing.assert_array_equal(bvh.parents, [j[1] for j in joints])
    assert bvh.parents.dtype == np.int64
    np.testing.assert_array_equal(bvh.offsets, [j[2] for j in joints])
    assert bvh.channels == [j[3] for j in joints]
    assert sorted(bvh.end_sites) == [3, 5]
    np.testing.assert_array_equal(bvh.end_sites[3], [0.0, -5.0, 12.0])
    assert bvh.frame_time == pytest.approx(1 / 30)
    assert bvh.motion.shape == (7, 6 + 5 * 3) and bvh.motion.dtype == np.float64
    # Six decimals in the text: the parse must give the nearest double to each printed value.
    expected = np.array([[float(f"{v:.6f}") for v in row] for row in motion])
    np.testing.assert_array_equal(bvh.motion, expected)
    assert bvh.source == "walk1_subject1.bvh"


@pytest.mark.parametrize(
    "number",
    [
        lambda v: f"{v:.6f}",
        lambda v: repr(float(v)),  # shortest round-trip: mixed numbers of decimals
        lambda v: f"{v:.4e}",  # exponents
        lambda v: f"{v:.0f}",  # integers, no dot at all
        lambda v: f"{v:+.3f}",  # explicit signs
    ],
    ids=["fixed6", "repr", "exponent", "integer", "signed"],
)
def test_any_number_format_parses_to_the_printed_values(number):
    joints = bandai_joints()
    motion = random_motion(joints, 5, seed=3)
    bvh = read_bvh_bytes(bvh_text(joints, motion, number=number).encode(), "x.bvh")
    expected = np.array([[float(number(v)) for v in row] for row in motion])
    np.testing.assert_array_equal(bvh.motion, expected)


def test_layout_variants_parse_the_same():
    joints = lafan_joints()
    motion = random_motion(joints, 6, seed=1)
    plain = parse_bvh(bvh_text(joints, motion))
    crlf = parse_bvh(bvh_text(joints, motion, newline="\r\n"))
    assert_same_bvh(plain, crlf, atol=0)
    # Blank lines between frames, runs of spaces and tabs, no final newline.
    text = bvh_text(joints, motion)
    head, _, rows = text.partition("Frame Time: " + repr(1 / 30) + "\n")
    rows = rows.strip().split("\n")
    messy = head + "Frame Time: " + repr(1 / 30) + "\n\n" + "\n\n".join(r.replace(" ", " \t  ") for r in rows)
    assert_same_bvh(plain, parse_bvh(messy), atol=0)


def test_joint_without_channels_and_frames_zero():
    joints = [
        ("Root", -1, (0.0, 0.0, 0.0), (), None),
        ("Hips", 0, (1.0, 2.0, 3.0), LAFAN_ROOT, (0.0, 1.0, 0.0)),
    ]
    bvh = parse_bvh(bvh_text(joints, np.zeros((0, 6))))
    assert bvh.channels == [(), LAFAN_ROOT]
    assert bvh.motion.shape == (0, 6)


# --- round trips -----------------------------------------------------------------------------


@pytest.mark.parametrize("make_joints", [lafan_joints, bandai_joints], ids=["lafan", "bandai"])
def test_read_write_read_round_trip(tmp_path, make_joints):
    joints = make_joints()
    motion = random_motion(joints, 11, seed=2)
    original = read_bvh(write_text(tmp_path / "a.bvh", bvh_text(joints, motion, number=lambda v: repr(float(v)))))
    write_bvh(original, tmp_path / "b.bvh")
    again = read_bvh(tmp_path / "b.bvh")
    assert_same_bvh(original, again, atol=1e-4)
    # The values were written with all digits: compare to the truth, not just to ourselves.
    np.testing.assert_allclose(again.motion, motion, atol=1e-4, rtol=0)
    np.testing.assert_allclose(again.offsets, [j[2] for j in joints], atol=1e-4, rtol=0)


def test_format_bvh_layout():
    joints = lafan_joints()
    text = format_bvh(parse_bvh(bvh_text(joints, random_motion(joints, 3))))
    lines = text.split("\n")
    assert lines[0] == "HIERARCHY" and lines[1] == "ROOT Hips"
    assert "\tJOINT LeftUpLeg" in lines and "\t\t\tEnd Site" in lines
    assert "\tCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation" in lines
    motion_at = lines.index("MOTION")
    assert lines[motion_at + 1] == "Frames: 3"
    assert lines[motion_at + 2].startswith("Frame Time: 0.0333")
    assert len(lines[motion_at + 3].split()) == 21
    assert text.endswith("\n") and text.count("{") == text.count("}")


def test_format_writes_depth_first_and_moves_motion_columns():
    # Joints listed breadth first (parents still first): A, B (child of A), C (child of root),
    # D (child of B). A file must list D right after B.
    names = ["R", "A", "C", "B", "D"]
    parents = np.array([-1, 0, 0, 1, 3])
    channels = [LAFAN_ROOT, ("Xrotation",), ("Yrotation",), ("Zrotation",), ("Xposition",)]
    motion = np.array([[1, 2, 3, 4, 5, 6, 7, 8, 9, 10]], dtype=float)
    bvh = BVH(names, parents, np.zeros((5, 3)), channels, {4: np.ones(3)}, 0.05, motion)
    again = parse_bvh(format_bvh(bvh))
    assert again.names == ["R", "A", "B", "D", "C"]
    np.testing.assert_array_equal(again.parents, [-1, 0, 1, 2, 0])
    np.testing.assert_array_equal(again.motion, [[1, 2, 3, 4, 5, 6, 7, 9, 10, 8]])
    assert list(again.end_sites) == [3]


def test_write_is_atomic(tmp_path, monkeypatch):
    joints = lafan_joints()
    bvh = parse_bvh(bvh_text(joints, random_motion(joints, 4)))
    target = tmp_path / "out.bvh"
    target.write_text("old contents")

    def failing_replace(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", failing_replace)
    # An OSError, or the atomic writer's one-line DestinationError (a ValueError) naming it.
    with pytest.raises((OSError, ValueError), match="disk full"):
        write_bvh(bvh, target)
    assert target.read_text() == "old contents"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.bvh"]
    monkeypatch.undo()

    # A BVH that cannot be formatted writes nothing at all.
    broken = BVH(bvh.names, np.full(len(bvh.names), -1), bvh.offsets, bvh.channels, {}, 0.1, bvh.motion)
    with pytest.raises(BVHError):
        write_bvh(broken, tmp_path / "never.bvh")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.bvh"]

    write_bvh(bvh, target)
    assert_same_bvh(read_bvh(target), bvh)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.bvh"]


# --- conversions -----------------------------------------------------------------------------


def test_rotation_order():
    assert rotation_order(BANDAI) == "ZXY"
    assert rotation_order(LAFAN_ROOT) == "ZYX"
    assert rotation_order(("Yrotation", "Xposition", "Xrotation", "Zrotation")) == "YXZ"
    assert rotation_order(POS) is None
    assert rotation_order(()) is None


@pytest.mark.parametrize("make_joints", [lafan_joints, bandai_joints], ids=["lafan", "bandai"])
def test_local_transforms_match_scipy(make_joints):
    joints = make_joints()
    bvh = parse_bvh(bvh_text(joints, random_motion(joints, 9, seed=4)))
    quats, translations = local_transforms(bvh)
    frames, num_joints = bvh.motion.shape[0], len(joints)
    assert quats.shape == (frames, num_joints, 4) and quats.dtype == np.float64
    assert translations.shape == (frames, num_joints, 3) and translations.dtype == np.float64
    column = 0
    for j, (_, _, offset, channels, _) in enumerate(joints):
        values = {name: bvh.motion[:, column + i] for i, name in enumerate(channels)}
        column += len(channels)
        order = "".join(n[0] for n in channels if n.endswith("rotation"))
        angles = np.stack([values[a + "rotation"] for a in order], axis=-1)
        assert_same_rotations(quats[:, j], scipy_quat_wxyz(angles, order))
        expected_t = np.stack(
            [values.get(a + "position", np.full(frames, offset[i])) for i, a in enumerate("XYZ")], axis=-1
        )
        np.testing.assert_allclose(translations[:, j], expected_t, atol=1e-12)


def test_local_transforms_of_known_rotations():
    # Zrotation 90 then the others zero: +X goes to +Y.
    joints = [("Hips", -1, (1.0, 2.0, 3.0), ("Zposition", "Xrotation", "Xposition", "Zrotation", "Yrotation"), None),
              ("Chest", 0, (0.0, 10.0, 0.0), (), (0.0, 1.0, 0.0))]
    motion = np.array([[7.0, 0.0, 5.0, 90.0, 0.0], [0.0, 30.0, 0.0, 45.0, -20.0]])
    quats, translations = local_transforms(parse_bvh(bvh_text(joints, motion)))
    np.testing.assert_allclose(matrices(quats[0, 0])[0] @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    assert_same_rotations(quats[1, 0], scipy_quat_wxyz(np.array([30.0, 45.0, -20.0]), "XZY"))
    # Position channels by axis name (written Z, X); Y is not a channel, so it is the OFFSET.
    np.testing.assert_allclose(translations[:, 0], [[5.0, 2.0, 7.0], [0.0, 2.0, 0.0]])
    # No channels at all: identity rotation, OFFSET translation.
    np.testing.assert_allclose(quats[:, 1], [[1, 0, 0, 0]] * 2)
    np.testing.assert_allclose(translations[:, 1], [[0.0, 10.0, 0.0]] * 2)


def test_partial_rotation_channels():
    joints = [("Hips", -1, (0.0, 0.0, 0.0), ("Yrotation", "Xrotation"), None)]
    motion = np.array([[30.0, -50.0]])
    quats, _ = local_transforms(parse_bvh(bvh_text(joints, motion)))
    assert_same_rotations(quats[0, 0], scipy_quat_wxyz(np.array([30.0, -50.0]), "YX"))


@pytest.mark.parametrize("make_joints", [lafan_joints, bandai_joints], ids=["lafan", "bandai"])
def test_from_local_transforms_inverts_local_transforms(make_joints):
    joints = make_joints()
    frames = 13
    rng = np.random.default_rng(5)
    xyzw = Rotation.random(frames * len(joints), random_state=6).as_quat().reshape(frames, len(joints), 4)
    quats = np.concatenate((xyzw[..., 3:], xyzw[..., :3]), axis=-1)
    translations = rng.normal(0, 30, (frames, len(joints), 3))
    names = [j[0] for j in joints]
    parents = [j[1] for j in joints]
    offsets = np.array([j[2] for j in joints])
    channels = [j[3] for j in joints]
    end_sites = {j: np.array(e[4]) for j, e in enumerate(joints) if e[4] is not None}
    built = from_local_transforms(names, parents, offsets, channels, quats, translations, 1 / 30, end_sites)
    assert built.motion.shape == (frames, sum(len(c) for c in channels))
    back_q, back_t = local_transforms(built)
    np.testing.assert_allclose(matrices(back_q), matrices(quats), atol=1e-9)
    has_position = np.array([any(n.endswith("position") for n in c) for c in channels])
    np.testing.assert_allclose(back_t[:, has_position], translations[:, has_position], atol=1e-9)
    offsets_only = back_t[:, ~has_position]
    np.testing.assert_allclose(offsets_only, np.broadcast_to(offsets[~has_position], offsets_only.shape))
    # And through a file: six decimals of degrees keep rotations within ~1e-7.
    again_q, again_t = local_transforms(parse_bvh(format_bvh(built)))
    np.testing.assert_allclose(matrices(again_q), matrices(quats), atol=1e-6)
    np.testing.assert_allclose(again_t[:, has_position], translations[:, has_position], atol=1e-5)


def test_from_local_transforms_rebuilds_a_parsed_file():
    joints = bandai_joints()
    bvh = parse_bvh(bvh_text(joints, random_motion(joints, 4, seed=8)))
    quats, translations = local_transforms(bvh)
    rebuilt = from_local_transforms(bvh.names, bvh.parents, bvh.offsets, bvh.channels, quats, translations,
                                    bvh.frame_time, bvh.end_sites, source="rebuilt.bvh")
    assert rebuilt.source == "rebuilt.bvh"
    q2, t2 = local_transforms(rebuilt)
    np.testing.assert_allclose(matrices(q2), matrices(quats), atol=1e-9)
    np.testing.assert_allclose(t2, translations, atol=1e-9)


def test_from_local_transforms_rejects_bad_shapes():
    with pytest.raises(BVHError, match=r"^made\.bvh: expected quats"):
        from_local_transforms(["A"], [-1], np.zeros((1, 3)), [LAFAN_ROOT], np.zeros((2, 2, 4)),
                              np.zeros((2, 2, 3)), 0.1, source="made.bvh")
    with pytest.raises(BVHError, match="unknown channel name 'Wrotation'"):
        from_local_transforms(["A"], [-1], np.zeros((1, 3)), [("Wrotation",)], np.zeros((2, 1, 4)),
                              np.zeros((2, 1, 3)), 0.1)


# --- errors ----------------------------------------------------------------------------------

NAME = "walk1_subject1.bvh"


def good_text(frames=4):
    joints = lafan_joints()
    return bvh_text(joints, random_motion(joints, frames, seed=9))


def line_of(text, needle, nth=0):
    """1-based number of the nth line of ``text`` that contains ``needle``."""
    hits = [i + 1 for i, line in enumerate(text.split("\n")) if needle in line]
    return hits[nth]


def replace_line(text, line_no, new):
    lines = text.split("\n")
    lines[line_no - 1] = new
    return "\n".join(lines)


def expect_error(text, message, line=None):
    """The text fails to parse with ``message``, prefixed by the file and the line."""
    where = re.escape(NAME) + (f", line {line}" if line is not None else "")
    with pytest.raises(BVHError, match=f"^{where}: .*{message}"):
        parse_bvh(text, source=NAME)


def test_error_empty_file():
    expect_error("", "empty file")
    expect_error(" \n\n\t\n", "empty file")


def test_error_missing_hierarchy():
    text = good_text()
    expect_error(text.replace("HIERARCHY\n", "\n", 1), "missing HIERARCHY", line=2)


def test_error_missing_root():
    text = "HIERARCHY\nMOTION\nFrames: 0\nFrame Time: 0.033333\n"
    expect_error(text, "missing ROOT", line=2)


def test_error_missing_motion():
    text = good_text()
    expect_error(text.split("MOTION")[0], "missing MOTION")


def test_error_unbalanced_braces():
    text = good_text()
    # One '}' too many before MOTION.
    motion_line = line_of(text, "MOTION")
    lines = text.split("\n")
    extra = "\n".join(lines[: motion_line - 1] + ["}"] + lines[motion_line - 1:])
    expect_error(extra, "unbalanced braces", line=motion_line)
    # One '}' missing: the last one before MOTION.
    missing = "\n".join(lines[: motion_line - 2] + lines[motion_line - 1:])
    expect_error(missing, "unbalanced braces: 1 '{' not closed", line=motion_line - 1)


def test_error_channels_count_mismatch():
    text = good_text()
    n = line_of(text, "CHANNELS 3", nth=1)
    short = replace_line(text, n, "\t\tCHANNELS 3 Zrotation Yrotation")
    expect_error(short, "CHANNELS declares 3 channels but lists 2", line=n)
    wordy = replace_line(text, n, "\t\tCHANNELS three Zrotation Yrotation Xrotation")
    expect_error(wordy, "CHANNELS needs a count", line=n)


def test_error_unknown_channel():
    text = good_text()
    n = line_of(text, "CHANNELS 3", nth=2)
    unknown = replace_line(text, n, "\t\t\tCHANNELS 3 Zrotation Yrotation Wrotation")
    expect_error(unknown, "unknown channel name 'Wrotation'", line=n)


def test_error_non_numeric_offset():
    text = good_text()
    n = line_of(text, "OFFSET", nth=3)
    expect_error(replace_line(text, n, "\t\t\tOFFSET 1.0 abc 2.0"), "non-numeric value 'abc' in OFFSET", line=n)
    expect_error(replace_line(text, n, "\t\t\tOFFSET 1.0 2.0"), "OFFSET needs 3 values, found 2", line=n)


def test_error_non_numeric_motion_value():
    text = good_text()
    n = line_of(text, "Frame Time") + 3
    bad = text.split("\n")[n - 1].split()
    bad[5] = "1.2.3"
    expect_error(replace_line(text, n, " ".join(bad)), "non-numeric value '1.2.3'", line=n)
    bad[5] = "nope"
    expect_error(replace_line(text, n, " ".join(bad)), "non-numeric value 'nope'", line=n)


def test_error_wrong_value_count():
    text = good_text()
    n = line_of(text, "Frame Time") + 2
    row = text.split("\n")[n - 1].split()
    expect_error(replace_line(text, n, " ".join(row[:-1])), "expected 21 values, found 20", line=n)
    expect_error(replace_line(text, n, " ".join(row + ["0.5"])), "expected 21 values, found 22", line=n)
    # One value moved to the next line: the total is right but two lines are wrong.
    next_row = text.split("\n")[n].split()
    moved = replace_line(replace_line(text, n, " ".join(row[:-1])), n + 1, " ".join([row[-1]] + next_row))
    expect_error(moved, "expected 21 values, found 20", line=n)


def test_error_truncated_file():
    text = good_text(frames=6)
    lines = text.rstrip("\n").split("\n")
    short = "\n".join(lines[:-2]) + "\n"  # two frame lines fewer than Frames: 6
    expect_error(short, "ends after 4 of the 6 frames", line=len(lines) - 1)
    cut = text[: text.rstrip("\n").rfind(" ", 0, len(text) - 40)]  # cut in the middle of the last line
    expect_error(cut, "expected 21 values, found", line=len(lines))
    # More frame lines than declared is an error too.
    longer = text + lines[-1] + "\n"
    expect_error(longer, "more frame lines than 'Frames: 6'", line=len(lines) + 1)


def test_error_frames_header():
    text = good_text()
    n = line_of(text, "Frames:")
    expect_error(replace_line(text, n, "Frames: many"), "Frames: needs a whole number", line=n)
    expect_error(replace_line(text, n + 1, "Frame Time: soon"), "non-numeric Frame Time", line=n + 1)
    cut = text[: text.index("Frame Time")]
    expect_error(cut, "expected 'Frame Time:' after Frames:, found the end of the file", line=cut.count("\n") + 1)


def test_error_duplicate_joint_name():
    text = good_text()
    first = line_of(text, "JOINT LeftLeg")
    n = line_of(text, "JOINT Spine")
    twice = text.replace("JOINT Spine", "JOINT LeftLeg")
    expect_error(twice, f"joint name 'LeftLeg' appears twice \\(first at line {first}\\)", line=n)


def test_error_other_hierarchy_problems():
    text = good_text()
    n = line_of(text, "JOINT Spine")
    lines = text.split("\n")
    no_brace = "\n".join(lines[:n] + lines[n + 1:])  # drop the '{' after JOINT Spine
    expect_error(no_brace, "expected '\\{' after joint 'Spine'", line=n + 1)
    expect_error(text.replace("\tJOINT Spine", "\tBONE Spine"), "unexpected 'BONE Spine'", line=n)


def test_error_messages_start_with_the_file_path(tmp_path):
    path = write_text(tmp_path / NAME, good_text().replace("CHANNELS 3 Zrotation", "CHANNELS 3 Qrotation", 1))
    with pytest.raises(BVHError) as error:
        read_bvh(path)
    assert str(error.value).startswith(f"{path}, line ")
    with pytest.raises(BVHError, match=f"^{re.escape(str(tmp_path / 'absent.bvh'))}: no such file"):
        read_bvh(tmp_path / "absent.bvh")
    with pytest.raises(BVHError, match="no such file or folder"):
        list_bvh_sources(tmp_path / "absent")


def test_error_no_bvh_files(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "notes.txt").write_text("not motion")
    with pytest.raises(BVHError, match=f"^{re.escape(str(empty))}: no BVH files in"):
        list_bvh_sources(empty)
    archive = tmp_path / "other.zip"
    with zipfile.ZipFile(archive, "w") as z:
        z.writestr("data/readme.json", "{}")
    with pytest.raises(BVHError, match=f"^{re.escape(str(archive))}: no BVH files in"):
        list_bvh_sources(archive)


def test_error_in_zip_member_names_zip_and_member(tmp_path):
    archive = tmp_path / "set.zip"
    with zipfile.ZipFile(archive, "w") as z:
        z.writestr("data/bad.bvh", good_text().replace("Frames: 4", "Frames: 9"))
    (src,) = list_bvh_sources(archive)
    with pytest.raises(BVHError, match=r"set\.zip:data/bad\.bvh, line \d+: the file ends after 4 of the 9 frames"):
        read_bvh_source(src)


# --- folders and zips ------------------------------------------------------------------------


def make_data_set(root, to_zip=None):
    """Three BVH files (two in data/, one in nested/), a json label beside one, a stray file."""
    files = {}
    for i, (member, make_joints) in enumerate(
        [
            ("data/walk_002.bvh", lafan_joints),
            ("data/walk_001.bvh", bandai_joints),
            ("nested/deep/run.BVH", lafan_joints),
        ]
    ):
        joints = make_joints()
        files[member] = bvh_text(joints, random_motion(joints, 3 + i, seed=i)).encode()
    files["data/walk_001.json"] = b'{"content": 0, "style": 5}'
    files["data/readme.txt"] = b"not a bvh"
    if to_zip is None:
        for member, data in files.items():
            (root / member).parent.mkdir(parents=True, exist_ok=True)
            (root / member).write_bytes(data)
    else:
        with zipfile.ZipFile(to_zip, "w", compression=zipfile.ZIP_DEFLATED) as z:
            for member, data in files.items():
                z.writestr(member, data)
    return files


def test_folder_and_zip_give_the_same_data(tmp_path):
    folder = tmp_path / "set"
    folder.mkdir()
    files = make_data_set(folder)
    archive = tmp_path / "set.zip"
    make_data_set(None, to_zip=archive)

    from_folder = list_bvh_sources(folder)
    from_zip = list_bvh_sources(archive)
    expected_members = ["data/walk_001.bvh", "data/walk_002.bvh", "nested/deep/run.BVH"]
    assert [s.member for s in from_folder] == expected_members
    assert [s.member for s in from_zip] == expected_members
    assert [s.name for s in from_zip] == ["walk_001.bvh", "walk_002.bvh", "run.BVH"]
    assert all(isinstance(s, BVHSource) for s in from_zip)
    for a, b in zip(from_folder, from_zip):
        assert a.size == b.size == len(files[a.member])
        assert a.read_bytes() == b.read_bytes() == files[a.member]
        assert_same_bvh(read_bvh_source(a), read_bvh_source(b), atol=0)
    assert read_bvh_source(from_zip[0]).source == f"{archive}:data/walk_001.bvh"
    assert read_bvh_source(from_folder[0]).source == str(folder / "data" / "walk_001.bvh")
    # Nothing was extracted next to the zip.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["set", "set.zip"]


def test_json_sibling(tmp_path):
    folder = tmp_path / "set"
    folder.mkdir()
    make_data_set(folder)
    archive = tmp_path / "set.zip"
    make_data_set(None, to_zip=archive)
    for sources in (list_bvh_sources(folder), list_bvh_sources(archive)):
        labelled, unlabelled, _ = sources
        assert labelled.open_json_sibling() == {"content": 0, "style": 5}
        assert unlabelled.open_json_sibling() is None


def test_single_file_source(tmp_path):
    path = write_text(tmp_path / "one.bvh", good_text())
    (src,) = list_bvh_sources(path)
    assert src.name == "one.bvh" and src.size == path.stat().st_size
    assert_same_bvh(read_bvh_source(src), read_bvh(path), atol=0)


def _read_all_in_child(archive):
    data = [s.read_bytes() for s in list_bvh_sources(archive)]
    return [pid for _, pid in bvh_files._open_zips], data


@pytest.mark.skipif("fork" not in __import__("multiprocessing").get_all_start_methods(), reason="needs fork")
def test_zip_is_reopened_after_fork(tmp_path):
    # A ZipFile handle inherited through fork shares its file offset with the parent, so
    # concurrent reads would interleave; each process must open its own.
    import multiprocessing

    archive = tmp_path / "set.zip"
    make_data_set(None, to_zip=archive)
    expected = [s.read_bytes() for s in list_bvh_sources(archive)]
    with multiprocessing.get_context("fork").Pool(2) as pool:
        results = pool.map(_read_all_in_child, [str(archive)] * 4)
    for _, data in results:
        assert data == expected
    child_pids = {pid for pids, _ in results for pid in pids} - {os.getpid()}
    assert child_pids, "children should have opened the zip themselves"


# --- the parse paths agree -------------------------------------------------------------------


def motion_block(text):
    return text.split("Frame Time: ", 1)[1].split("\n", 1)[1].strip().encode()


@pytest.mark.parametrize("decimals", [1, 6, 9])
def test_fast_and_slow_paths_agree_bit_for_bit(decimals):
    joints = bandai_joints()
    motion = random_motion(joints, 20, seed=decimals)
    motion[0, :3] = [-0.0, 0.0, -1e-7]  # signs of zero and values that print as zero
    block = motion_block(bvh_text(joints, motion, number=lambda v: f"{v:.{decimals}f}"))
    width = motion.shape[1]
    fixed = bvh_motion._parse_fixed_decimals(block, 20, width)
    general = bvh_motion._parse_any_numbers(block, 20, width)
    slow = bvh_motion._scan_motion_lines(block, 20, width, 1, "x.bvh")
    assert fixed is not None and general is not None
    np.testing.assert_array_equal(fixed, slow)
    np.testing.assert_array_equal(general, slow)


@pytest.mark.parametrize(
    "damage",
    [
        lambda row: row.replace(" -", " - ", 1),  # a sign cut off its digits
        lambda row: row.replace(".", ".x", 1),
        lambda row: row.replace(".", "..", 1),
        lambda row: row.replace(" ", " . ", 1),  # a lone dot
        lambda row: row + " 7",  # an extra value without a dot
        lambda row: row.replace(" ", "\x00", 1),
    ],
    ids=["split-sign", "letter", "double-dot", "lone-dot", "extra-int", "nul"],
)
def test_damage_is_never_parsed_silently(damage):
    joints = lafan_joints()
    motion = random_motion(joints, 5, seed=11)
    motion[2, 4] = -abs(motion[2, 4]) - 1  # make sure row 2 has a negative value after a space
    text = bvh_text(joints, motion)
    n = line_of(text, "Frame Time") + 3
    damaged = replace_line(text, n, damage(text.split("\n")[n - 1]))
    with pytest.raises(BVHError, match=f"^{re.escape(NAME)}, line {n}: "):
        parse_bvh(damaged, source=NAME)


def test_error_nan_in_a_frame_names_the_line_frame_and_channel():
    text = good_text()
    n = line_of(text, "Frame Time") + 3   # the third frame: frame 2
    values = text.split("\n")[n - 1].split()
    values[4] = "nan"                     # the root's second rotation channel
    joints = lafan_joints()
    channel = f"{joints[0][0]} {LAFAN_ROOT[4]}"
    expect_error(replace_line(text, n, " ".join(values)), f"non-finite value 'nan' in frame 2, channel {channel}", line=n)
    values[4] = "-inf"
    expect_error(replace_line(text, n, " ".join(values)), "non-finite value '-inf' in frame 2", line=n)


def test_error_infinite_frame_time_and_offset():
    text = good_text()
    n = line_of(text, "Frame Time")
    expect_error(replace_line(text, n, "Frame Time: inf"), "Frame Time must be a positive finite number", line=n)
    m = line_of(text, "OFFSET", nth=2)
    expect_error(replace_line(text, m, "\t\tOFFSET 1.0 nan 2.0"), "non-finite value 'nan' in OFFSET", line=m)


def metre_scale(joints, motion):
    """The same clip written in metres: every OFFSET (End Sites too) and position channel x 0.01."""
    scaled = [(name, parent, tuple(0.01 * v for v in offset), channels,
               None if end is None else tuple(0.01 * v for v in end)) for name, parent, offset, channels, end in joints]
    positions = [name.endswith("position") for *_, channels, _ in joints for name in channels]
    return scaled, np.where(positions, 0.01 * motion, motion)


def float32_overflow(joints, motion, rng):
    """The clip with one value (a motion value, or an OFFSET) that float64 holds but float32 does not."""
    joints, motion = [list(j) for j in joints], motion.copy()
    big = float(rng.choice([1e39, -3.5e38, 1e300]))
    if rng.random() < 0.8:
        motion[int(rng.integers(0, len(motion))), int(rng.integers(0, motion.shape[1]))] = big
    else:
        joint = int(rng.integers(0, len(joints)))
        offset = list(joints[joint][2])
        offset[int(rng.integers(0, 3))] = big
        joints[joint][2] = tuple(offset)
    return [tuple(j) for j in joints], motion


def test_fuzzed_files_read_or_fail_with_a_bvh_error_naming_the_file():
    # Truncations, swapped and dropped tokens, random bytes, huge numbers, values beyond
    # float32 and whole files in metres: each mutated file either reads, to values that are
    # finite in float32 and inside the reader's bound, or raises BVHError with the file's name;
    # never another exception. Overflows always fail; metre files always read, scaled.
    rng = np.random.default_rng(2026)
    joints = lafan_joints()
    base_motion = random_motion(joints, 6, seed=9)
    base = bvh_text(joints, base_motion).encode()
    tokens = base.split(b" ")
    outcomes = {"read": 0, "error": 0}
    for k in range(350):
        kind = k % 7
        name = f"fuzz_{k:03d}.bvh"
        if kind == 0:
            data = base[: int(rng.integers(0, len(base)))]
        elif kind == 1:
            t = list(tokens)
            i, j = rng.integers(0, len(t), 2)
            t[i], t[j] = t[j], t[i]
            data = b" ".join(t)
        elif kind == 2:
            t = list(tokens)
            del t[int(rng.integers(0, len(t)))]
            data = b" ".join(t)
        elif kind == 3:
            data = bytearray(base)
            for i in rng.integers(0, len(data), 8):
                data[i] = int(rng.integers(0, 256))
            data = bytes(data)
        elif kind == 4:
            t = list(tokens)
            t[int(rng.integers(0, len(t)))] = rng.choice([b"1e308", b"-1e309", b"9" * 40, b"0x1F", b"1e-400"])
            data = b" ".join(t)
        elif kind == 5:
            data = bvh_text(*float32_overflow(joints, base_motion, rng)).encode()
            with pytest.raises(BVHError, match=f"^{re.escape(name)}, line \\d+: .*overflows float32"):
                read_bvh_bytes(data, source=name)
        else:
            motion = random_motion(joints, 6, seed=int(rng.integers(0, 1000)))
            metres, metre_motion = metre_scale(joints, motion)
            data = bvh_text(metres, metre_motion).encode()
            parsed = read_bvh_bytes(data, source=name)
            centimetres = read_bvh_bytes(bvh_text(joints, motion).encode(), source=name)
            np.testing.assert_allclose(parsed.offsets, 0.01 * centimetres.offsets, atol=1e-6)
            np.testing.assert_allclose(parsed.motion, metre_motion, atol=1e-6)
            assert "looks like metres (bones 100× shorter than the model's" in bone_length_difference(
                parsed.names, parsed.offsets, centimetres.offsets)
        try:
            parsed = read_bvh_bytes(data, source=name)
            outcomes["read"] += 1
        except BVHError as error:
            assert name in str(error), str(error)
            outcomes["error"] += 1
            continue
        for values in [parsed.motion, parsed.offsets, *parsed.end_sites.values()]:
            assert np.isfinite(values.astype(np.float32)).all() and np.abs(values).max(initial=0) <= 1e6, name
    assert outcomes["error"] > 100 and outcomes["read"] > 0, outcomes
