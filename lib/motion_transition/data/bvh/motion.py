"""Parsing the MOTION section: the frame header, then the numbers of every frame by a
vectorised fast path, with a line-by-line scan that parses what the fast path cannot vouch for
or names the line that is wrong."""

from __future__ import annotations

import re

import numpy as np

from motion_transition.data.bvh.format import all_plausible, channel_kind, fail, value_problem
from motion_transition.data.bvh.header import is_float

MOTION_LINE = re.compile(rb"^[ \t]*MOTION[ \t]*\r?$", re.MULTILINE)
_WHITESPACE = np.zeros(256, dtype=bool)
_WHITESPACE[list(b" \t\r\n\v\f")] = True
_POWERS_OF_TEN = 10.0 ** np.arange(16)
_EXACT_INT = 2**53  # integers below this are exact in float64, so one division rounds correctly


def line_number(data: bytes, offset: int) -> int:
    """1-based line number of byte ``offset`` in ``data``."""
    return data.count(b"\n", 0, offset) + 1


def read_header_line(data: bytes, pos: int) -> tuple[str, int, int]:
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


def parse_frame_header(data: bytes, pos: int, source: str) -> tuple[int, float, int]:
    """Parse the ``Frames:`` and ``Frame Time:`` lines after MOTION.

    Returns (frames, frame_time, byte position of the motion block).
    """
    text, start, pos = read_header_line(data, pos)
    key, _, value = text.partition(":")
    if key.strip() != "Frames":
        found = repr(text) if text else "the end of the file"
        raise fail(source, f"expected 'Frames:' after MOTION, found {found}", line_number(data, start))
    if not value.strip().isdigit():
        raise fail(source, f"Frames: needs a whole number, found {value.strip()!r}", line_number(data, start))
    frames = int(value)

    text, start, pos = read_header_line(data, pos)
    key, _, value = text.partition(":")
    if key.strip() != "Frame Time":
        found = repr(text) if text else "the end of the file"
        raise fail(source, f"expected 'Frame Time:' after Frames:, found {found}", line_number(data, start))
    try:
        frame_time = float(value)
    except ValueError:
        raise fail(source, f"non-numeric Frame Time {value.strip()!r}", line_number(data, start)) from None
    if not (frame_time > 0 and np.isfinite(frame_time)):
        raise fail(source, f"Frame Time must be a positive finite number, found {value.strip()!r}",
                    line_number(data, start))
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


def _row_problem(row: list[float], tokens: list[str], frame: int, channel_names=None) -> str:
    """The message for the first value of a frame's ``row`` (one that
    :func:`~motion_transition.data.bvh.format.all_plausible` refused) that is not finite, or too
    large, naming its frame and channel (its column without ``channel_names``)."""
    channels = channel_names or [f"column {column + 1}" for column in range(len(row))]
    problems = (value_problem(value, token, f"frame {frame}, channel {channel}", channel_kind(channel))
                for value, token, channel in zip(row, tokens, channels))
    return next((p for p in problems if p), f"an implausible value in frame {frame}")


def _scan_motion_lines(block: bytes, frames: int, width: int, first_line: int, source: str,
                       channel_names=None) -> np.ndarray:
    """Slow, line-by-line parse of the motion block: raises a
    :class:`~motion_transition.data.bvh.format.BVHError` at the first bad line (a value that is
    not finite, overflows float32 or is too large is named by its frame and channel), or returns
    ``(frames, width)`` when the block is fine after all (blank lines between frames, number
    formats the fast paths leave alone)."""
    rows = []
    last_line = first_line - 1  # the last non-blank line seen
    for line_no, line in enumerate(block.decode("utf-8", errors="replace").split("\n"), start=first_line):
        tokens = line.split()
        if not tokens:
            continue
        last_line = line_no
        if len(rows) == frames:
            raise fail(source, f"more frame lines than 'Frames: {frames}' declares", line_no)
        if len(tokens) != width:
            raise fail(source, f"expected {width} values, found {len(tokens)}", line_no)
        try:
            row = [float(t) for t in tokens]
        except ValueError:
            bad = next(t for t in tokens if not is_float(t))
            raise fail(source, f"non-numeric value {bad!r} in motion", line_no) from None
        if not all_plausible(np.array(row)):
            raise fail(source, _row_problem(row, tokens, len(rows), channel_names), line_no)
        rows.append(row)
    if len(rows) < frames:
        raise fail(
            source,
            f"the file ends after {len(rows)} of the {frames} frames that 'Frames:' declares (truncated?)",
            last_line + 1,
        )
    return np.array(rows, dtype=np.float64).reshape(frames, width)


def parse_motion(data: bytes, start: int, frames: int, width: int, source: str, channel_names=None) -> np.ndarray:
    """Parse the motion block ``data[start:]`` into ``(frames, width)`` float64; a value that
    is not finite (nan, inf), overflows float32 or exceeds
    :data:`~motion_transition.data.bvh.format.MAX_ABS_VALUE` is an error naming its line, frame
    and channel."""
    if width == 0:
        # No channels: a frame is an empty line, which no one can count; trust Frames:.
        return np.zeros((frames, 0), dtype=np.float64)
    raw = data[start:]
    block = raw.strip()
    if frames > 0 and block:
        for fast_path in (_parse_fixed_decimals, _parse_any_numbers):
            values = fast_path(block, frames, width)
            if values is not None and all_plausible(values):
                return values
            if values is not None:
                break  # the line scan below names the first value that is not finite or too large
    first_line = line_number(data, start)
    return _scan_motion_lines(raw, frames, width, first_line, source, channel_names)


# --- reading ---------------------------------------------------------------------------------
