"""Writing BVH files (six decimals, the layout the fast reader expects) and converting between a
:class:`~motion_transition.data.bvh.format.BVH` and per-joint local transforms (w-first
quaternions and translations, :mod:`motion_transition.conventions`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from motion_transition.data import rotations
from motion_transition.data.bvh.format import (MAX_ABS_VALUE, BVH, all_plausible, channel_layout,
                                              channel_list_problem, fail)
from motion_transition.util import atomic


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


def _unwritable_value(bvh: BVH) -> str | None:
    """What in ``bvh`` the reader would refuse (a value that is not finite or beyond
    :data:`~motion_transition.data.bvh.format.MAX_ABS_VALUE`), in one line; ``None`` when
    nothing: so that a written file always reads back."""
    motion = np.asarray(bvh.motion, dtype=np.float64)
    if not all_plausible(motion):
        refused = ~(np.abs(motion) <= MAX_ABS_VALUE)  # NaN compares False: refused too
        frame, column = (int(i) for i in np.argwhere(refused)[0])
        channels = [f"{name} {channel}" for name, names in zip(bvh.names, bvh.channels) for channel in names]
        channel = channels[column] if column < len(channels) else f"column {column + 1}"
        return (f"{int(refused.sum())} motion values are not finite or beyond ±{MAX_ABS_VALUE:,.0f}, "
                f"the first {motion[frame, column]:g} in frame {frame}, channel {channel}")
    for what, values in [("OFFSET", bvh.offsets)] + [("End Site OFFSET", v) for v in bvh.end_sites.values()]:
        if not all_plausible(np.asarray(values, dtype=np.float64)):
            return f"an {what} is not finite or beyond ±{MAX_ABS_VALUE:,.0f} cm"
    return None


def format_bvh(bvh: BVH) -> str:
    """The BVH text of ``bvh`` (tab indentation, End Site blocks, six decimals).

    Joints are written depth first; when ``bvh`` lists them in another (parents-first)
    order, the motion columns are permuted with them, so reading the text back gives the
    joints in depth-first order. Values the reader refuses (not finite, beyond
    :data:`~motion_transition.data.bvh.format.MAX_ABS_VALUE`) raise a ``BVHError`` instead.
    """
    problem = _unwritable_value(bvh)
    if problem:
        raise fail(bvh.source, f"refusing to write a file the reader would refuse: {problem}")
    parents = np.asarray(bvh.parents)
    if int((parents < 0).sum()) != 1:
        raise fail(bvh.source, f"expected exactly one root joint, found {int((parents < 0).sum())}")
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
    """Write ``bvh`` to ``path`` atomically (:mod:`motion_transition.util.atomic`), so a
    failure never leaves a half file."""
    path = Path(path)
    text = format_bvh(bvh).encode("utf-8")  # before touching the disk: a bad BVH writes nothing
    atomic.write_bytes(path, text)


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
    layout = channel_layout(bvh.channels)
    if motion.shape[1] != layout.num_columns:
        raise fail(bvh.source, f"motion has {motion.shape[1]} columns, the channels need {layout.num_columns}")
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
        raise fail(source, f"{joints} names but parents {parents.shape}, offsets {offsets.shape}, "
                            f"{len(channels)} channel lists")
    if quats.ndim != 3 or quats.shape[1:] != (joints, 4) or translations.shape != quats.shape[:2] + (3,):
        raise fail(source, f"expected quats (F, {joints}, 4) and translations (F, {joints}, 3), "
                            f"got {quats.shape} and {translations.shape}")
    if joints and (parents[0] != -1 or (parents[1:] >= np.arange(1, joints)).any() or (parents[1:] < 0).any()):
        raise fail(source, "parents must be -1 for joint 0 and precede each child")
    if len(set(names)) != joints:
        raise fail(source, "a joint name appears twice")
    for name, joint_channels in zip(names, channels):
        problem = channel_list_problem(joint_channels, name)
        if problem:
            raise fail(source, problem)

    layout = channel_layout(channels)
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
