"""BVH reading and writing, and conversion to and from per-joint local transforms.

A :class:`BVH` holds a file exactly as written (degrees, the file's own channel orders, no
unit or axis change). :func:`local_transforms` turns it into w-first quaternions and
translations (conventions of :mod:`motion_transition.conventions`), and
:func:`from_local_transforms` goes back.

Reading is built for bulk data: the motion block (almost all of a file) is parsed by a
vectorised fast path; a slow line-by-line scan runs only when the fast path sees something it
cannot vouch for, and either parses the file anyway (blank lines, odd number formats) or
raises a :class:`BVHError` naming the file and line.

Every failure raises :class:`BVHError`; its message starts with the source (the file) and,
where one applies, the line number: ``"walk1_subject1.bvh, line 412: expected 69 values,
found 68"``.
"""

from __future__ import annotations

import functools
import json
import os
import re
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from motion_transition import rotations


class BVHError(ValueError):
    """A BVH file that cannot be read; the message names the file (and line where it applies)."""


@dataclass
class BVH:
    """One BVH file, as written in it (no unit or axis conversion).

    names      : joint names in file order (End Sites are not joints), length J.
    parents    : (J,) int64, parent index of each joint, -1 for the root; parents precede children.
    offsets    : (J, 3) float64, each joint's OFFSET.
    channels   : per joint, its channel names in file order, e.g.
                 ("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation").
    end_sites  : joint index -> (3,) float64 OFFSET of the End Site below that joint.
    frame_time : seconds per frame.
    motion     : (F, C) float64 raw channel values in file order, C = sum of channel counts;
                 rotations in degrees.
    source     : where it was read from (used in error messages).
    """

    names: list[str]
    parents: np.ndarray
    offsets: np.ndarray
    channels: list[tuple[str, ...]]
    end_sites: dict[int, np.ndarray]
    frame_time: float
    motion: np.ndarray
    source: str = "<memory>"


_AXIS_INDEX = {"X": 0, "Y": 1, "Z": 2}
CHANNEL_NAMES = frozenset(a + kind for a in "XYZ" for kind in ("position", "rotation"))


def _fail(source: str, message: str, line: int | None = None) -> BVHError:
    """The error to raise, its message prefixed by the source and (if given) the 1-based line."""
    where = source if line is None else f"{source}, line {line}"
    return BVHError(f"{where}: {message}")


# --- channels --------------------------------------------------------------------------------


def rotation_order(channels) -> str | None:
    """The axes of a joint's rotation channels in file order, e.g.
    ``("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation") -> "ZXY"``
    (meaning ``R = Rz @ Rx @ Ry``); ``None`` when the joint has no rotation channel.

    A joint with one or two rotation channels gives a one- or two-letter string.
    """
    order = "".join(name[0] for name in channels if name.endswith("rotation"))
    return order or None


def _complete_order(order: str) -> str:
    """A 3-letter Euler order that starts with ``order``: axes without a channel are appended
    (their angle is zero, so where they go does not change the rotation)."""
    return order + "".join(a for a in "XYZ" if a not in order)


def _channel_list_problem(names: tuple[str, ...], joint: str) -> str | None:
    """What is wrong with a joint's channel list (unknown or repeated names), or ``None``."""
    for name in names:
        if name not in CHANNEL_NAMES:
            return f"unknown channel name {name!r} in joint {joint!r}"
    if len(set(names)) != len(names):
        return f"a channel is listed twice in joint {joint!r}: {' '.join(names)}"
    return None


@dataclass(frozen=True)
class _ChannelLayout:
    """Where each joint's channels sit in the motion columns, grouped for vectorised use.

    rotation_groups : complete 3-letter order -> (joints (G,), columns (G, 3)); a column equal
                      to ``num_columns`` stands for an axis without a channel (angle 0).
    position_joints, position_axes, position_columns : (P,) each, one entry per position channel.
    """

    num_columns: int
    rotation_groups: dict[str, tuple[np.ndarray, np.ndarray]]
    position_joints: np.ndarray
    position_axes: np.ndarray
    position_columns: np.ndarray


def _channel_layout(channels: list[tuple[str, ...]]) -> _ChannelLayout:
    num_columns = sum(len(c) for c in channels)
    groups: dict[str, tuple[list[int], list[list[int]]]] = {}
    pos_joints, pos_axes, pos_columns = [], [], []
    first = 0
    for joint, names in enumerate(channels):
        column_of = {name: first + i for i, name in enumerate(names)}
        order = rotation_order(names)
        if order is not None:
            full = _complete_order(order)
            joints, columns = groups.setdefault(full, ([], []))
            joints.append(joint)
            columns.append([column_of.get(axis + "rotation", num_columns) for axis in full])
        for name, column in column_of.items():
            if name.endswith("position"):
                pos_joints.append(joint)
                pos_axes.append(_AXIS_INDEX[name[0]])
                pos_columns.append(column)
        first += len(names)
    return _ChannelLayout(
        num_columns=num_columns,
        rotation_groups={
            order: (np.array(j, dtype=np.int64), np.array(c, dtype=np.int64).reshape(-1, 3))
            for order, (j, c) in groups.items()
        },
        position_joints=np.array(pos_joints, dtype=np.int64),
        position_axes=np.array(pos_axes, dtype=np.int64),
        position_columns=np.array(pos_columns, dtype=np.int64),
    )


# --- hierarchy -------------------------------------------------------------------------------


class _HeaderError(Exception):
    """A problem in the HIERARCHY text, raised without the source so that parses can be
    cached across files; the reader adds the source. ``line`` is 1-based or ``None``."""

    def __init__(self, message: str, line: int | None):
        super().__init__(message)
        self.message, self.line = message, line


@dataclass
class _Hierarchy:
    """The skeleton while it is being parsed (offsets and channels are filled in as found)."""

    names: list[str]
    parents: list[int]
    offsets: list[np.ndarray | None]
    channels: list[tuple[str, ...] | None]
    end_sites: dict[int, np.ndarray]


@dataclass(frozen=True)
class _Skeleton:
    """A parsed hierarchy, read-only so one cached parse can serve every file that shares it."""

    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    end_sites: tuple[tuple[int, np.ndarray], ...]


def _read_only(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


@functools.lru_cache(maxsize=256)
def _parse_skeleton(header: bytes) -> _Skeleton:
    """Parse (once per distinct text) the bytes before the MOTION line.

    A data set repeats one header in thousands of files and the Python-level parse of it
    costs about as much as the vectorised parse of the motion, hence the cache.
    """
    h = _parse_hierarchy(header.decode("utf-8-sig", errors="replace"))
    return _Skeleton(
        names=tuple(h.names),
        parents=_read_only(np.array(h.parents, dtype=np.int64)),
        offsets=_read_only(np.stack(h.offsets).astype(np.float64)),
        channels=tuple(c if c is not None else () for c in h.channels),
        end_sites=tuple((j, _read_only(v)) for j, v in h.end_sites.items()),
    )


def _parse_floats(tokens: list[str], what: str, line: int) -> np.ndarray:
    try:
        values = np.array([float(t) for t in tokens], dtype=np.float64)
    except ValueError:
        bad = next(t for t in tokens if not _is_float(t))
        raise _HeaderError(f"non-numeric value {bad!r} in {what}", line) from None
    if not np.isfinite(values).all():
        bad = next(t for t, v in zip(tokens, values) if not np.isfinite(v))
        raise _HeaderError(f"non-finite value {bad!r} in {what}", line)
    return values


def _is_float(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _parse_hierarchy(header: str) -> _Hierarchy:
    """Parse the HIERARCHY section (the text before the MOTION line), one keyword per line.

    The ``stack`` holds the open ``{`` blocks: a joint index, or ``("end", joint)`` for an End
    Site; ``pending`` is the block a ROOT/JOINT/End Site line announced and whose ``{`` must
    come next.
    """
    h = _Hierarchy([], [], [], [], {})
    first_line_of: dict[str, int] = {}
    stack: list = []
    pending = None
    seen_hierarchy = False
    last_line = 0
    for line_no, line in enumerate(header.split("\n"), start=1):
        tokens = line.split()
        if not tokens:
            continue
        last_line = line_no
        keyword = tokens[0]
        if not seen_hierarchy:
            if keyword != "HIERARCHY":
                raise _HeaderError(f"missing HIERARCHY: the file starts with {line.strip()!r}", line_no)
            seen_hierarchy = True
            continue
        if pending is not None and keyword != "{":
            raise _HeaderError(f"expected '{{' after {_describe(pending, h)}, found {line.strip()!r}", line_no)

        if keyword in ("ROOT", "JOINT"):
            name = " ".join(tokens[1:])
            if not name:
                raise _HeaderError(f"{keyword} without a name", line_no)
            if keyword == "ROOT" and (stack or h.names):
                raise _HeaderError("a second ROOT (only one skeleton per file is supported)", line_no)
            if keyword == "JOINT" and not (stack and isinstance(stack[-1], int)):
                raise _HeaderError(f"JOINT {name!r} outside any joint", line_no)
            if name in first_line_of:
                raise _HeaderError(f"joint name {name!r} appears twice (first at line {first_line_of[name]})", line_no)
            first_line_of[name] = line_no
            h.names.append(name)
            h.parents.append(stack[-1] if stack else -1)
            h.offsets.append(None)
            h.channels.append(None)
            pending = len(h.names) - 1
        elif keyword == "End":
            if tokens[1:] != ["Site"]:
                raise _HeaderError(f"unexpected {line.strip()!r}", line_no)
            if not (stack and isinstance(stack[-1], int)):
                raise _HeaderError("End Site outside any joint", line_no)
            if stack[-1] in h.end_sites:
                raise _HeaderError(f"a second End Site under joint {h.names[stack[-1]]!r}", line_no)
            pending = ("end", stack[-1])
        elif keyword == "{":
            if pending is None:
                raise _HeaderError("unexpected '{' (unbalanced braces)", line_no)
            if len(tokens) > 1:
                raise _HeaderError(f"unexpected text after '{{': {line.strip()!r}", line_no)
            stack.append(pending)
            pending = None
        elif keyword == "}":
            if not stack:
                raise _HeaderError("unbalanced braces: '}' without a matching '{'", line_no)
            _close_block(stack.pop(), h, line_no)
        elif keyword == "OFFSET":
            if not stack:
                raise _HeaderError("OFFSET outside any joint", line_no)
            values = _parse_floats(tokens[1:], "OFFSET", line_no)
            if values.size != 3:
                raise _HeaderError(f"OFFSET needs 3 values, found {values.size}", line_no)
            block = stack[-1]
            if isinstance(block, int):
                if h.offsets[block] is not None:
                    raise _HeaderError(f"a second OFFSET in joint {h.names[block]!r}", line_no)
                h.offsets[block] = values
            else:
                if block[1] in h.end_sites:
                    raise _HeaderError("a second OFFSET in an End Site", line_no)
                h.end_sites[block[1]] = values
        elif keyword == "CHANNELS":
            if not (stack and isinstance(stack[-1], int)):
                raise _HeaderError("CHANNELS outside a joint (End Sites have none)", line_no)
            joint = stack[-1]
            if h.channels[joint] is not None:
                raise _HeaderError(f"a second CHANNELS line in joint {h.names[joint]!r}", line_no)
            if len(tokens) < 2 or not tokens[1].isdigit():
                raise _HeaderError(f"CHANNELS needs a count, found {line.strip()!r}", line_no)
            declared, names = int(tokens[1]), tuple(tokens[2:])
            if declared != len(names):
                listed = f"{len(names)}: {' '.join(names)}"
                raise _HeaderError(f"CHANNELS declares {declared} channels but lists {listed}", line_no)
            problem = _channel_list_problem(names, h.names[joint])
            if problem:
                raise _HeaderError(problem, line_no)
            h.channels[joint] = names
        else:
            raise _HeaderError(f"unexpected {line.strip()!r} in HIERARCHY", line_no)

    if not seen_hierarchy:
        raise _HeaderError("empty file")
    if pending is not None:
        raise _HeaderError(f"expected '{{' after {_describe(pending, h)}", last_line)
    if stack:
        raise _HeaderError(f"unbalanced braces: {len(stack)} '{{' not closed before MOTION", last_line + 1)
    if not h.names:
        raise _HeaderError("missing ROOT: HIERARCHY has no joint", last_line + 1)
    return h


def _describe(block, h: _Hierarchy) -> str:
    return f"End Site of {h.names[block[1]]!r}" if isinstance(block, tuple) else f"joint {h.names[block]!r}"


def _close_block(block, h: _Hierarchy, line_no: int) -> None:
    if isinstance(block, int):
        if h.offsets[block] is None:
            raise _HeaderError(f"joint {h.names[block]!r} has no OFFSET", line_no)
        if h.channels[block] is None:
            h.channels[block] = ()
    elif block[1] not in h.end_sites:
        raise _HeaderError(f"End Site of {h.names[block[1]]!r} has no OFFSET", line_no)


# --- motion ----------------------------------------------------------------------------------

_MOTION_LINE = re.compile(rb"^[ \t]*MOTION[ \t]*\r?$", re.MULTILINE)
_WHITESPACE = np.zeros(256, dtype=bool)
_WHITESPACE[list(b" \t\r\n\v\f")] = True
_POWERS_OF_TEN = 10.0 ** np.arange(16)
_EXACT_INT = 2**53  # integers below this are exact in float64, so one division rounds correctly


def _line_number(data: bytes, offset: int) -> int:
    """1-based line number of byte ``offset`` in ``data``."""
    return data.count(b"\n", 0, offset) + 1


def _read_header_line(data: bytes, pos: int) -> tuple[str, int, int]:
    """The next non-blank line at or after byte ``pos``: (text, its line start, the position
    after it). At the end of the data the text is empty."""
    while pos < len(data):
        end = data.find(b"\n", pos)
        end = len(data) if end < 0 else end + 1
        text = data[pos:end].decode("utf-8", errors="replace").strip()
        if text:
            return text, pos, end
        pos = end
    return "", pos, pos


def _parse_frame_header(data: bytes, pos: int, source: str) -> tuple[int, float, int]:
    """Parse the ``Frames:`` and ``Frame Time:`` lines after MOTION.

    Returns (frames, frame_time, byte position of the motion block).
    """
    text, start, pos = _read_header_line(data, pos)
    key, _, value = text.partition(":")
    if key.strip() != "Frames":
        found = repr(text) if text else "the end of the file"
        raise _fail(source, f"expected 'Frames:' after MOTION, found {found}", _line_number(data, start))
    if not value.strip().isdigit():
        raise _fail(source, f"Frames: needs a whole number, found {value.strip()!r}", _line_number(data, start))
    frames = int(value)

    text, start, pos = _read_header_line(data, pos)
    key, _, value = text.partition(":")
    if key.strip() != "Frame Time":
        found = repr(text) if text else "the end of the file"
        raise _fail(source, f"expected 'Frame Time:' after Frames:, found {found}", _line_number(data, start))
    try:
        frame_time = float(value)
    except ValueError:
        raise _fail(source, f"non-numeric Frame Time {value.strip()!r}", _line_number(data, start)) from None
    if not (frame_time > 0 and np.isfinite(frame_time)):
        raise _fail(source, f"Frame Time must be a positive finite number, found {value.strip()!r}",
                    _line_number(data, start))
    return frames, frame_time, pos


def _rows_are_lines(anchors: np.ndarray, newlines: np.ndarray, frames: int, width: int) -> bool:
    """Whether the sorted token positions ``anchors`` (one per value) fall ``width`` to a line
    on exactly ``frames`` lines separated by the sorted ``newlines`` (O(frames) work).

    Each newline must lie after the last value of one row and before the first of the next.
    """
    if anchors.size != frames * width or newlines.size != frames - 1:
        return False
    rows = anchors.reshape(frames, width)
    return bool((rows[:-1, -1] < newlines).all() and (newlines < rows[1:, 0]).all())


def _parse_fixed_decimals(block: bytes, frames: int, width: int) -> np.ndarray | None:
    """Fast path for the common layout where every value has the same number ``k`` of
    decimals (``%f`` writers: LaFAN1, Bandai-Namco-2): drop the dots, parse integers (several
    times faster than NumPy's float parser) and divide by ``10**k``.

    Integers below 2**53 and ``10**k`` are exact doubles, so the one division rounds exactly
    like a correct ``strtod``: the result is bit-identical to a float parse.

    ``block`` has no leading or trailing whitespace. Returns ``(frames, width)`` or ``None``
    when the block is not of that layout (or is malformed), leaving the decision to slower paths.
    """
    first_dot = block.find(b".")
    if first_dot < 0:
        return None
    decimals = 0
    while first_dot + 1 + decimals < len(block) and 48 <= block[first_dot + 1 + decimals] <= 57:
        decimals += 1
    if not 1 <= decimals <= 15:
        return None

    data = np.frombuffer(block, dtype=np.uint8)
    dots = np.flatnonzero(data == ord("."))
    if dots.size != frames * width or dots[-1] + decimals + 1 != data.size:
        return None
    # Every dot followed by exactly `decimals` digits and then whitespace: so each dot ends its
    # own token, and with as many dots as values, every token is one "[sign]int.frac" value.
    for k in range(1, decimals + 1):
        if not ((data[dots + k] - ord("0")) <= 9).all():  # uint8 wraps below '0'
            return None
    # (Control bytes pass this test but then fail the integer parse.)
    if not (data[dots[:-1] + decimals + 1] <= ord(" ")).all():
        return None
    # The integer parser reads "- 5" as -5; a sign must touch its digits. (The block ends in
    # a digit, checked above, so signs + 1 stays inside it.)
    for sign in (b"-", b"+"):
        if sign in block:  # a fast byte search spares the full pass for '+'
            signs = np.flatnonzero(data == ord(sign))
            if (data[signs + 1] <= ord(" ")).any():
                return None
    if not _rows_are_lines(dots, np.flatnonzero(data == ord("\n")), frames, width):
        return None
    try:
        integers = np.fromstring(block.translate(None, b"."), dtype=np.int64, sep=" ")
    except ValueError:  # a token that is not an integer once its dot is gone
        return None
    if integers.size != frames * width or integers.max() >= _EXACT_INT or integers.min() <= -_EXACT_INT:
        return None
    return (integers / _POWERS_OF_TEN[decimals]).reshape(frames, width)


def _parse_any_numbers(block: bytes, frames: int, width: int) -> np.ndarray | None:
    """Vectorised path for any number format (exponents, mixed decimals): split and convert
    in one call, then check the line structure from the token start positions.

    ``block`` has no leading or trailing whitespace. Returns ``(frames, width)`` or ``None``.
    """
    try:
        values = np.array(block.split(), dtype=np.float64)
    except ValueError:
        return None
    if values.size != frames * width:
        return None
    space = _WHITESPACE[np.frombuffer(block, dtype=np.uint8)]
    starts = np.flatnonzero(space[:-1] & ~space[1:]) + 1
    starts = np.concatenate(([0], starts))
    newlines = np.flatnonzero(np.frombuffer(block, dtype=np.uint8) == ord("\n"))
    if not _rows_are_lines(starts, newlines, frames, width):
        return None
    return values.reshape(frames, width)


def _scan_motion_lines(block: bytes, frames: int, width: int, first_line: int, source: str,
                       channel_names=None) -> np.ndarray:
    """Slow, line-by-line parse of the motion block: raises a :class:`BVHError` at the first
    bad line (a non-finite value named by its frame and channel), or returns ``(frames, width)``
    when the block is fine after all (blank lines between frames, number formats the fast paths
    leave alone)."""
    rows = []
    last_line = first_line - 1  # the last non-blank line seen
    for line_no, line in enumerate(block.decode("utf-8", errors="replace").split("\n"), start=first_line):
        tokens = line.split()
        if not tokens:
            continue
        last_line = line_no
        if len(rows) == frames:
            raise _fail(source, f"more frame lines than 'Frames: {frames}' declares", line_no)
        if len(tokens) != width:
            raise _fail(source, f"expected {width} values, found {len(tokens)}", line_no)
        try:
            row = [float(t) for t in tokens]
        except ValueError:
            bad = next(t for t in tokens if not _is_float(t))
            raise _fail(source, f"non-numeric value {bad!r} in motion", line_no) from None
        if not np.isfinite(row).all():
            column = int(np.flatnonzero(~np.isfinite(row))[0])
            channel = channel_names[column] if channel_names else f"column {column + 1}"
            raise _fail(source, f"non-finite value {tokens[column]!r} in frame {len(rows)}, channel {channel}", line_no)
        rows.append(row)
    if len(rows) < frames:
        raise _fail(
            source,
            f"the file ends after {len(rows)} of the {frames} frames that 'Frames:' declares (truncated?)",
            last_line + 1,
        )
    return np.array(rows, dtype=np.float64).reshape(frames, width)


def _parse_motion(data: bytes, start: int, frames: int, width: int, source: str, channel_names=None) -> np.ndarray:
    """Parse the motion block ``data[start:]`` into ``(frames, width)`` float64; a non-finite
    value (nan, inf) is an error naming its line, frame and channel."""
    if width == 0:
        # No channels: a frame is an empty line, which no one can count; trust Frames:.
        return np.zeros((frames, 0), dtype=np.float64)
    raw = data[start:]
    block = raw.strip()
    if frames > 0 and block:
        for fast_path in (_parse_fixed_decimals, _parse_any_numbers):
            values = fast_path(block, frames, width)
            if values is not None and np.isfinite(values).all():
                return values
            if values is not None:
                break  # the line scan below names the first non-finite value
    first_line = _line_number(data, start)
    return _scan_motion_lines(raw, frames, width, first_line, source, channel_names)


# --- reading ---------------------------------------------------------------------------------


def read_bvh_bytes(data: bytes, source: str = "<memory>") -> BVH:
    """Parse the bytes of a BVH file (UTF-8 or ASCII); ``source`` names it in errors."""
    if not data.strip():
        raise _fail(source, "empty file")
    motion_line = _MOTION_LINE.search(data)
    if motion_line is None:
        # Check the start first: a file that is not BVH at all should say so.
        bom = 3 if data.startswith(b"\xef\xbb\xbf") else 0
        first, start, _ = _read_header_line(data, bom)
        if first.split()[:1] != ["HIERARCHY"]:
            raise _fail(source, f"missing HIERARCHY: the file starts with {first[:80]!r}", _line_number(data, start))
        raise _fail(source, "missing MOTION section")
    try:
        skeleton = _parse_skeleton(data[: motion_line.start()])
    except _HeaderError as e:
        raise _fail(source, e.message, e.line) from None
    frames, frame_time, start = _parse_frame_header(data, motion_line.end(), source)
    width = sum(len(c) for c in skeleton.channels)
    channel_names = [f"{name} {channel}" for name, channels in zip(skeleton.names, skeleton.channels) for channel in channels]
    motion = _parse_motion(data, start, frames, width, source, channel_names)
    # Copies: the skeleton is shared through the cache, the BVH is the caller's to change.
    return BVH(
        names=list(skeleton.names),
        parents=skeleton.parents.copy(),
        offsets=skeleton.offsets.copy(),
        channels=list(skeleton.channels),
        end_sites={j: v.copy() for j, v in skeleton.end_sites},
        frame_time=frame_time,
        motion=motion,
        source=source,
    )


def parse_bvh(text: str, source: str = "<memory>") -> BVH:
    """Parse BVH text; ``source`` names it in errors."""
    return read_bvh_bytes(text.encode("utf-8"), source)


def read_bvh(path) -> BVH:
    """Read a ``.bvh`` file; its path is the ``source``."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise _fail(str(path), "no such file") from None
    except IsADirectoryError:
        raise _fail(str(path), "is a folder, not a BVH file (see list_bvh_sources)") from None
    except OSError as e:
        raise _fail(str(path), f"cannot read: {e.strerror or e}") from None
    return read_bvh_bytes(data, str(path))


# --- sources: folders and zips ---------------------------------------------------------------

_open_zips: dict[tuple[str, int], tuple[tuple[int, int], zipfile.ZipFile]] = {}


def _open_zip(path: str) -> zipfile.ZipFile:
    """One open ZipFile per zip and per process, reopened if the file changed.

    Reopening per read would re-parse the central directory every time (thousands of
    entries); sharing a handle across a fork would share its file offset, so the cache is
    keyed by process id.
    """
    stat = os.stat(path)
    stamp = (stat.st_mtime_ns, stat.st_size)
    key = (path, os.getpid())
    cached = _open_zips.get(key)
    if cached is None or cached[0] != stamp:
        if cached is not None:
            cached[1].close()
        _open_zips[key] = (stamp, zipfile.ZipFile(path))
    return _open_zips[key][1]


@dataclass(frozen=True)
class BVHSource:
    """One BVH file inside a folder or a zip, not yet read.

    name      : the file's basename, e.g. "walk1_subject1.bvh".
    member    : its path inside the folder or zip, "/"-separated, e.g. "data/walk1_subject1.bvh".
    size      : its size in bytes (uncompressed).
    container : the folder or zip it lies in.
    in_zip    : whether ``container`` is a zip.
    crc32     : in a zip, the CRC-32 of its content that the zip's directory records (a content
                key that costs no read); ``None`` in a folder.
    mtime_ns  : in a folder, its modification time in nanoseconds; ``None`` in a zip.
    """

    name: str
    member: str
    size: int
    container: str
    in_zip: bool
    crc32: int | None = None
    mtime_ns: int | None = None

    @property
    def source(self) -> str:
        """How errors name it: a file path, or ``zip_path:member``."""
        return self._where(self.member)

    def _where(self, member: str) -> str:
        return f"{self.container}:{member}" if self.in_zip else str(Path(self.container) / member)

    def read_bytes(self) -> bytes:
        return self._read(self.member)

    def open_json_sibling(self) -> dict | None:
        """The JSON file with the same stem beside it (``data/X.bvh`` -> ``data/X.json``),
        parsed; ``None`` when there is none."""
        member = self.member[: -len(".bvh")] + ".json"
        text = self._read(member, missing_ok=True)
        if text is None:
            return None
        try:
            return json.loads(text)
        except ValueError as e:
            raise _fail(self._where(member), f"invalid JSON: {e}") from None

    def _read(self, member: str, missing_ok: bool = False) -> bytes | None:
        where = self._where(member)
        try:
            if self.in_zip:
                return _open_zip(self.container).read(member)
            return (Path(self.container) / member).read_bytes()
        except (KeyError, FileNotFoundError):
            if missing_ok:
                return None
            raise _fail(where, "no such file") from None
        except (OSError, zipfile.BadZipFile, zlib.error, EOFError) as e:
            raise _fail(where, f"cannot read: {e}") from None


def _is_bvh_name(name: str) -> bool:
    return name.lower().endswith(".bvh")


def list_bvh_sources(path) -> list[BVHSource]:
    """The BVH files in a folder (recursively) or a ``.zip`` (without extracting it), sorted by
    their path inside it; a single ``.bvh`` path gives a list of one.

    Raises :class:`BVHError` for a missing path, an unreadable zip, or when no BVH file is found.
    """
    path = Path(path)
    if not path.exists():
        raise _fail(str(path), "no such file or folder")
    if path.is_dir():
        sources = []
        for p in path.rglob("*"):
            if p.is_file() and _is_bvh_name(p.name):
                stat = p.stat()
                sources.append(BVHSource(p.name, p.relative_to(path).as_posix(), stat.st_size, str(path), in_zip=False,
                                         mtime_ns=stat.st_mtime_ns))
        where = "this folder (searched recursively)"
    elif path.suffix.lower() == ".zip":
        try:
            infos = _open_zip(str(path)).infolist()
        except (zipfile.BadZipFile, OSError) as e:
            raise _fail(str(path), f"not a readable zip: {e}") from None
        sources = [
            BVHSource(info.filename.rsplit("/", 1)[-1], info.filename, info.file_size, str(path), in_zip=True,
                      crc32=info.CRC)
            for info in infos
            # __MACOSX/ holds Finder metadata ("._X.bvh"), not motion.
            if not info.is_dir() and _is_bvh_name(info.filename) and not info.filename.startswith("__MACOSX/")
        ]
        where = "this zip"
    elif _is_bvh_name(path.name):
        stat = path.stat()
        return [BVHSource(path.name, path.name, stat.st_size, str(path.parent), in_zip=False, mtime_ns=stat.st_mtime_ns)]
    else:
        raise _fail(str(path), "not a folder, a .zip or a .bvh file")
    if not sources:
        raise _fail(str(path), f"no BVH files in {where}")
    return sorted(sources, key=lambda s: s.member)


def read_bvh_source(src: BVHSource) -> BVH:
    """Read and parse one :class:`BVHSource`."""
    return read_bvh_bytes(src.read_bytes(), src.source)


# --- writing ---------------------------------------------------------------------------------


def _format_numbers(values) -> str:
    # Six decimals: 1e-6 cm / 1e-6 degree, far inside the 1e-4 round-trip budget, and the
    # fixed layout that the fast reader path expects.
    return " ".join(f"{v:.6f}" for v in values)


def _depth_first_order(parents: np.ndarray) -> list[int]:
    """Joints in the order a BVH file lists them (depth first, children in index order)."""
    children: dict[int, list[int]] = {}
    for joint, parent in enumerate(parents.tolist()):
        children.setdefault(parent, []).append(joint)
    order, todo = [], list(reversed(children.get(-1, [])))
    while todo:
        joint = todo.pop()
        order.append(joint)
        todo.extend(reversed(children.get(joint, [])))
    return order


def format_bvh(bvh: BVH) -> str:
    """The BVH text of ``bvh`` (tab indentation, End Site blocks, six decimals).

    Joints are written depth first; when ``bvh`` lists them in another (parents-first)
    order, the motion columns are permuted with them, so reading the text back gives the
    joints in depth-first order.
    """
    parents = np.asarray(bvh.parents)
    if int((parents < 0).sum()) != 1:
        raise _fail(bvh.source, f"expected exactly one root joint, found {int((parents < 0).sum())}")
    order = _depth_first_order(parents)
    depth = np.zeros(len(parents), dtype=np.int64)
    for joint in order:
        depth[joint] = depth[parents[joint]] + 1 if parents[joint] >= 0 else 0

    lines = ["HIERARCHY"]
    open_joints: list[int] = []  # the chain of joints whose '}' is still to come

    def close_until(level: int) -> None:
        while len(open_joints) > level:
            joint = open_joints.pop()
            indent = "\t" * depth[joint]
            if joint in bvh.end_sites:
                lines.extend([f"{indent}\tEnd Site", f"{indent}\t{{",
                              f"{indent}\t\tOFFSET {_format_numbers(bvh.end_sites[joint])}", f"{indent}\t}}"])
            lines.append(f"{indent}}}")

    for joint in order:
        close_until(int(depth[joint]))
        indent = "\t" * depth[joint]
        keyword = "ROOT" if parents[joint] < 0 else "JOINT"
        lines += [f"{indent}{keyword} {bvh.names[joint]}", f"{indent}{{",
                  f"{indent}\tOFFSET {_format_numbers(bvh.offsets[joint])}"]
        if bvh.channels[joint]:
            lines.append(f"{indent}\tCHANNELS {len(bvh.channels[joint])} {' '.join(bvh.channels[joint])}")
        open_joints.append(joint)
    close_until(0)

    first_column = np.cumsum([0] + [len(c) for c in bvh.channels])
    columns = np.concatenate(
        [np.arange(first_column[j], first_column[j + 1]) for j in order] + [np.zeros(0, dtype=np.int64)]
    ).astype(np.int64)
    motion = np.asarray(bvh.motion, dtype=np.float64)[:, columns]
    lines += ["MOTION", f"Frames: {motion.shape[0]}", f"Frame Time: {bvh.frame_time:.10g}"]
    row_format = " ".join(["%.6f"] * motion.shape[1])
    lines += [row_format % tuple(row) for row in motion.tolist()]
    return "\n".join(lines) + "\n"


def write_bvh(bvh: BVH, path) -> None:
    """Write ``bvh`` to ``path`` atomically: the text goes to a temporary file in the same
    folder, which then replaces ``path`` in one step, so a failure never leaves a half file."""
    path = Path(path)
    text = format_bvh(bvh).encode("utf-8")  # before touching the disk: a bad BVH writes nothing
    temporary = path.parent / f".{path.name}.{os.getpid()}.{os.urandom(4).hex()}.tmp"
    try:
        # os.open with 0o666 lets the umask set the permissions, as for any new file.
        fd = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        with os.fdopen(fd, "wb") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise


# --- local transforms ------------------------------------------------------------------------


def local_transforms(bvh: BVH) -> tuple[np.ndarray, np.ndarray]:
    """Each joint's parent-relative rotation and translation at every frame.

    Returns ``quats (F, J, 4)`` w-first float64 and ``translations (F, J, 3)`` float64 (cm,
    as in the file). A rotation comes from the joint's own Euler channels in their file order
    (degrees; ``Zrotation Xrotation Yrotation`` is ``Rz @ Rx @ Ry``), identity for a joint
    without rotation channels. A translation takes the joint's position channels where it has
    them (matched by axis name, any order) and its OFFSET on the other axes.
    """
    motion = np.asarray(bvh.motion, dtype=np.float64)
    frames, joints = motion.shape[0], len(bvh.names)
    layout = _channel_layout(bvh.channels)
    if motion.shape[1] != layout.num_columns:
        raise _fail(bvh.source, f"motion has {motion.shape[1]} columns, the channels need {layout.num_columns}")
    # A trailing zero column stands in for the angle of an axis without a channel.
    padded = np.concatenate((motion, np.zeros((frames, 1))), axis=1)

    quats = np.zeros((frames, joints, 4), dtype=np.float64)
    quats[..., 0] = 1.0
    for order, (group, columns) in layout.rotation_groups.items():
        angles = np.radians(padded[:, columns])  # (F, G, 3)
        quats[:, group] = rotations.euler_to_quat(angles, order)

    translations = np.broadcast_to(np.asarray(bvh.offsets, dtype=np.float64), (frames, joints, 3)).copy()
    translations[:, layout.position_joints, layout.position_axes] = motion[:, layout.position_columns]
    return quats, translations


def from_local_transforms(
    names,
    parents,
    offsets,
    channels,
    quats,
    translations,
    frame_time: float,
    end_sites=None,
    source: str = "<memory>",
) -> BVH:
    """Build a :class:`BVH` from local transforms: the inverse of :func:`local_transforms`.

    names (J,), parents (J,) (parents first, -1 for the root), offsets (J, 3), channels (per
    joint, channel names in the order to write), quats (F, J, 4) w-first, translations
    (F, J, 3). Each joint's rotation channels get the Euler decomposition in its own order
    (degrees); position channels get the matching axis of its translation. A joint's
    rotation is dropped when it has no rotation channel, and its translation when it has no
    position channel (the OFFSET stands for it). With only one or two rotation channels the
    angle about a missing axis is dropped too.
    """
    names = list(names)
    parents = np.asarray(parents, dtype=np.int64)
    offsets = np.asarray(offsets, dtype=np.float64)
    channels = [tuple(c) for c in channels]
    quats = np.asarray(quats, dtype=np.float64)
    translations = np.asarray(translations, dtype=np.float64)
    joints = len(names)
    if parents.shape != (joints,) or offsets.shape != (joints, 3) or len(channels) != joints:
        raise _fail(source, f"{joints} names but parents {parents.shape}, offsets {offsets.shape}, "
                            f"{len(channels)} channel lists")
    if quats.ndim != 3 or quats.shape[1:] != (joints, 4) or translations.shape != quats.shape[:2] + (3,):
        raise _fail(source, f"expected quats (F, {joints}, 4) and translations (F, {joints}, 3), "
                            f"got {quats.shape} and {translations.shape}")
    if joints and (parents[0] != -1 or (parents[1:] >= np.arange(1, joints)).any() or (parents[1:] < 0).any()):
        raise _fail(source, "parents must be -1 for joint 0 and precede each child")
    if len(set(names)) != joints:
        raise _fail(source, "a joint name appears twice")
    for name, joint_channels in zip(names, channels):
        problem = _channel_list_problem(joint_channels, name)
        if problem:
            raise _fail(source, problem)

    layout = _channel_layout(channels)
    frames = quats.shape[0]
    padded = np.zeros((frames, layout.num_columns + 1), dtype=np.float64)
    for order, (group, columns) in layout.rotation_groups.items():
        padded[:, columns] = np.degrees(rotations.quat_to_euler(quats[:, group], order))
    padded[:, layout.position_columns] = translations[:, layout.position_joints, layout.position_axes]
    return BVH(
        names=names,
        parents=parents,
        offsets=offsets,
        channels=channels,
        end_sites={int(j): np.asarray(v, dtype=np.float64) for j, v in (end_sites or {}).items()},
        frame_time=float(frame_time),
        motion=padded[:, :-1],  # the last column collected the angles of missing axes
        source=source,
    )
