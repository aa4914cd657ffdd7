"""Parsing the HIERARCHY section of a BVH file into joints, offsets, channels and End Sites."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from motion_transition.data.bvh.format import all_plausible, channel_list_problem, value_problem


class HeaderError(Exception):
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
def parse_skeleton(header: bytes) -> _Skeleton:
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
        bad = next(t for t in tokens if not is_float(t))
        raise HeaderError(f"non-numeric value {bad!r} in {what}", line) from None
    if not all_plausible(values):
        problems = (value_problem(v, t, what, what) for t, v in zip(tokens, values))
        raise HeaderError(next((p for p in problems if p), f"an implausible value in {what}"), line)
    return values


def is_float(token: str) -> bool:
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
                raise HeaderError(f"missing HIERARCHY: the file starts with {line.strip()!r}", line_no)
            seen_hierarchy = True
            continue
        if pending is not None and keyword != "{":
            raise HeaderError(f"expected '{{' after {_describe(pending, h)}, found {line.strip()!r}", line_no)

        if keyword in ("ROOT", "JOINT"):
            name = " ".join(tokens[1:])
            if not name:
                raise HeaderError(f"{keyword} without a name", line_no)
            if keyword == "ROOT" and (stack or h.names):
                raise HeaderError("a second ROOT (only one skeleton per file is supported)", line_no)
            if keyword == "JOINT" and not (stack and isinstance(stack[-1], int)):
                raise HeaderError(f"JOINT {name!r} outside any joint", line_no)
            if name in first_line_of:
                raise HeaderError(f"joint name {name!r} appears twice (first at line {first_line_of[name]})", line_no)
            first_line_of[name] = line_no
            h.names.append(name)
            h.parents.append(stack[-1] if stack else -1)
            h.offsets.append(None)
            h.channels.append(None)
            pending = len(h.names) - 1
        elif keyword == "End":
            if tokens[1:] != ["Site"]:
                raise HeaderError(f"unexpected {line.strip()!r}", line_no)
            if not (stack and isinstance(stack[-1], int)):
                raise HeaderError("End Site outside any joint", line_no)
            if stack[-1] in h.end_sites:
                raise HeaderError(f"a second End Site under joint {h.names[stack[-1]]!r}", line_no)
            pending = ("end", stack[-1])
        elif keyword == "{":
            if pending is None:
                raise HeaderError("unexpected '{' (unbalanced braces)", line_no)
            if len(tokens) > 1:
                raise HeaderError(f"unexpected text after '{{': {line.strip()!r}", line_no)
            stack.append(pending)
            pending = None
        elif keyword == "}":
            if not stack:
                raise HeaderError("unbalanced braces: '}' without a matching '{'", line_no)
            _close_block(stack.pop(), h, line_no)
        elif keyword == "OFFSET":
            if not stack:
                raise HeaderError("OFFSET outside any joint", line_no)
            values = _parse_floats(tokens[1:], "OFFSET", line_no)
            if values.size != 3:
                raise HeaderError(f"OFFSET needs 3 values, found {values.size}", line_no)
            block = stack[-1]
            if isinstance(block, int):
                if h.offsets[block] is not None:
                    raise HeaderError(f"a second OFFSET in joint {h.names[block]!r}", line_no)
                h.offsets[block] = values
            else:
                if block[1] in h.end_sites:
                    raise HeaderError("a second OFFSET in an End Site", line_no)
                h.end_sites[block[1]] = values
        elif keyword == "CHANNELS":
            if not (stack and isinstance(stack[-1], int)):
                raise HeaderError("CHANNELS outside a joint (End Sites have none)", line_no)
            joint = stack[-1]
            if h.channels[joint] is not None:
                raise HeaderError(f"a second CHANNELS line in joint {h.names[joint]!r}", line_no)
            if len(tokens) < 2 or not tokens[1].isdigit():
                raise HeaderError(f"CHANNELS needs a count, found {line.strip()!r}", line_no)
            declared, names = int(tokens[1]), tuple(tokens[2:])
            if declared != len(names):
                listed = f"{len(names)}: {' '.join(names)}"
                raise HeaderError(f"CHANNELS declares {declared} channels but lists {listed}", line_no)
            problem = channel_list_problem(names, h.names[joint])
            if problem:
                raise HeaderError(problem, line_no)
            h.channels[joint] = names
        else:
            raise HeaderError(f"unexpected {line.strip()!r} in HIERARCHY", line_no)

    if not seen_hierarchy:
        raise HeaderError("empty file")
    if pending is not None:
        raise HeaderError(f"expected '{{' after {_describe(pending, h)}", last_line)
    if stack:
        raise HeaderError(f"unbalanced braces: {len(stack)} '{{' not closed before MOTION", last_line + 1)
    if not h.names:
        raise HeaderError("missing ROOT: HIERARCHY has no joint", last_line + 1)
    return h


def _describe(block, h: _Hierarchy) -> str:
    return f"End Site of {h.names[block[1]]!r}" if isinstance(block, tuple) else f"joint {h.names[block]!r}"


def _close_block(block, h: _Hierarchy, line_no: int) -> None:
    if isinstance(block, int):
        if h.offsets[block] is None:
            raise HeaderError(f"joint {h.names[block]!r} has no OFFSET", line_no)
        if h.channels[block] is None:
            h.channels[block] = ()
    elif block[1] not in h.end_sites:
        raise HeaderError(f"End Site of {h.names[block[1]]!r} has no OFFSET", line_no)


# --- motion ----------------------------------------------------------------------------------
