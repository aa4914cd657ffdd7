"""The BVH record and its channels: :class:`BVH` (a file as written in it), :class:`BVHError`,
and how a joint's channel list maps to a rotation order and value slots."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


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


# The largest magnitude a BVH value may have: 1e6 cm (10 km) for an OFFSET or a position
# channel, 1e6 degrees (2,778 turns) for a rotation channel. No capture comes near either, so
# a value beyond is a damaged or mis-scaled file; refusing it also keeps every value well
# inside float32 (about 3.4e38), the precision the data sets and the models work in.
MAX_ABS_VALUE = 1e6


def channel_kind(channel: str) -> str:
    """``"rotation"`` or ``"position"`` for a channel name ("Hips Xposition"); ``"value"`` for
    anything else (a bare column number)."""
    return next((kind for kind in ("rotation", "position") if channel.endswith(kind)), "value")


def value_problem(value: float, token: str, where: str, kind: str = "value") -> str | None:
    """What is wrong with one parsed value, or ``None``: not finite, not finite once cast to
    float32, or beyond :data:`MAX_ABS_VALUE`. ``token`` is its text, ``where`` says where it
    is ("OFFSET", "frame 2, channel Hips Xposition") and ``kind`` ("OFFSET", "position",
    "rotation" or "value") names the bound's unit."""
    if not np.isfinite(value):
        return f"non-finite value {token!r} in {where}"
    with np.errstate(over="ignore"):  # the overflow is what is being tested for
        overflows = not np.isfinite(np.float32(value))
    if overflows:
        return f"value {token!r} in {where} overflows float32 (largest about 3.4e38)"
    if abs(value) > MAX_ABS_VALUE:
        unit = {"rotation": "degrees", "position": "cm (10 km)", "OFFSET": "cm (10 km)"}.get(kind, "cm or degrees")
        return (f"value {token!r} in {where} is beyond ±{MAX_ABS_VALUE:,.0f} {unit}, the largest {kind} accepted "
                f"(a damaged or mis-scaled file?)")
    return None


def all_plausible(values: np.ndarray) -> bool:
    """Whether every value passes :func:`value_problem` (one vectorised pass: NaN fails both
    comparisons, and the bound lies far inside float32)."""
    return values.size == 0 or bool(values.max() <= MAX_ABS_VALUE and values.min() >= -MAX_ABS_VALUE)


def fail(source: str, message: str, line: int | None = None) -> BVHError:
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


def complete_order(order: str) -> str:
    """A 3-letter Euler order that starts with ``order``: axes without a channel are appended
    (their angle is zero, so where they go does not change the rotation)."""
    return order + "".join(a for a in "XYZ" if a not in order)


def channel_list_problem(names: tuple[str, ...], joint: str) -> str | None:
    """What is wrong with a joint's channel list (unknown or repeated names), or ``None``."""
    for name in names:
        if name not in CHANNEL_NAMES:
            return f"unknown channel name {name!r} in joint {joint!r}"
    if len(set(names)) != len(names):
        return f"a channel is listed twice in joint {joint!r}: {' '.join(names)}"
    return None


@dataclass(frozen=True)
class ChannelLayout:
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


def channel_layout(channels: list[tuple[str, ...]]) -> ChannelLayout:
    num_columns = sum(len(c) for c in channels)
    groups: dict[str, tuple[list[int], list[list[int]]]] = {}
    pos_joints, pos_axes, pos_columns = [], [], []
    first = 0
    for joint, names in enumerate(channels):
        column_of = {name: first + i for i, name in enumerate(names)}
        order = rotation_order(names)
        if order is not None:
            full = complete_order(order)
            joints, columns = groups.setdefault(full, ([], []))
            joints.append(joint)
            columns.append([column_of.get(axis + "rotation", num_columns) for axis in full])
        for name, column in column_of.items():
            if name.endswith("position"):
                pos_joints.append(joint)
                pos_axes.append(_AXIS_INDEX[name[0]])
                pos_columns.append(column)
        first += len(names)
    return ChannelLayout(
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
