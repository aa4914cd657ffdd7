"""Skeletons, joint groups and batched forward kinematics (torch).

A :class:`Skeleton` is the hierarchy shared by every clip of a data set. Joint groups follow
the spec (section 1) and :mod:`motion_transition.conventions`: ``hip`` is joint 0, ``lower``
the 8 leg joints (left upper leg, lower leg, foot, toe, then the right side), ``upper`` the
rest.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from motion_transition.data import rotations as rot

# The leg joints of the skeletons the study reads, in the order of ``Skeleton.lower``.
LOWER_BODY_NAMES = {
    "lafan1": ("LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToe", "RightUpLeg", "RightLeg", "RightFoot", "RightToe"),
    "bandai-namco-2": ("UpperLeg_L", "LowerLeg_L", "Foot_L", "Toes_L", "UpperLeg_R", "LowerLeg_R", "Foot_R", "Toes_R"),
}


# A clip's bones must match the model's to 10 % of the model's length or 2 cm, whichever is
# larger: the written BVH carries the model's offsets, so motion captured on a body of another
# size (or written in another unit) would drive the model's body with steps it does not fit,
# while the small differences between two captures of one character stay well inside.
BONE_LENGTH_TOLERANCE = 0.10
BONE_LENGTH_TOLERANCE_CM = 2.0
# Bones shorter than this (in the model) are left out of the measured scale: their ratio is noise.
SCALE_MIN_BONE_CM = 1.0
# Length units BVH files are written in, as the ratio of their numbers to the same length in cm.
LENGTH_UNIT_RATIOS = {"metres": 0.01, "decimetres": 0.1, "millimetres": 10.0, "inches": 1 / 2.54, "feet": 1 / 30.48}


class SkeletonError(ValueError):
    """A hierarchy the study cannot use (unknown joints, a missing leg joint, ...)."""


@dataclass
class Skeleton:
    """names (J,), parents (J,) with parents[0] = -1, offsets (J, 3) in cm, and the joint groups.

    ``lower`` lists the 8 leg joints (see module docstring); ``upper`` the others except the
    hip. ``end_sites`` maps a joint index to its End Site offset (kept for writing BVH).
    """

    names: list[str]
    parents: np.ndarray
    offsets: np.ndarray
    lower: list[int] = field(default_factory=list)
    end_sites: dict[int, np.ndarray] = field(default_factory=dict)

    def __post_init__(self):
        self.parents = np.asarray(self.parents, dtype=np.int64)
        self.offsets = np.asarray(self.offsets, dtype=np.float64)
        if self.parents[0] != -1 or any(p >= j for j, p in enumerate(self.parents) if j > 0):
            raise SkeletonError("joints must be ordered so that every parent precedes its children, root first")
        if not self.lower:
            self.lower = find_lower_body(self.names)

    @property
    def num_joints(self) -> int:
        return len(self.names)

    @property
    def upper(self) -> list[int]:
        lower = set(self.lower)
        return [j for j in range(1, self.num_joints) if j not in lower]

    @property
    def lower_positional(self) -> list[int]:
        """The 6 leg joints carried as positions (``p_L``, ``v_L``): all but the upper legs."""
        return [self.lower[i] for i in (1, 2, 3, 5, 6, 7)]

    @property
    def feet(self) -> list[int]:
        """Foot and toe joints, left then right: the joints with contact labels."""
        return [self.lower[i] for i in (2, 3, 6, 7)]

    @property
    def toes(self) -> list[int]:
        return [self.lower[3], self.lower[7]]

    @property
    def upper_legs(self) -> tuple[int, int]:
        return self.lower[0], self.lower[4]

    def lower_body_edges(self) -> list[tuple[int, int]]:
        """(joint, parent) pairs inside the hip and legs: the bones of ``L_bone``."""
        return [(j, int(self.parents[j])) for j in self.lower]

    def bone_lengths(self) -> np.ndarray:
        return np.linalg.norm(self.offsets, axis=-1)

    def same_hierarchy(self, other: "Skeleton") -> bool:
        return self.names == other.names and np.array_equal(self.parents, other.parents)

    def to_dict(self) -> dict:
        return {
            "names": list(self.names),
            "parents": self.parents.tolist(),
            "offsets": self.offsets.tolist(),
            "lower": list(self.lower),
            "end_sites": {int(k): np.asarray(v).tolist() for k, v in self.end_sites.items()},
        }

    @classmethod
    def from_dict(cls, d: dict) -> "Skeleton":
        return cls(
            names=list(d["names"]),
            parents=np.asarray(d["parents"]),
            offsets=np.asarray(d["offsets"]),
            lower=list(d["lower"]),
            end_sites={int(k): np.asarray(v) for k, v in d.get("end_sites", {}).items()},
        )


def bone_scale(offsets, expected_offsets) -> float:
    """The median ratio of bone lengths, ``offsets`` over ``expected_offsets`` (both (J, 3),
    joint 0 left out: its offset is the root's place, not a bone), over the bones of at least
    :data:`SCALE_MIN_BONE_CM` in the expected skeleton; 1.0 when it has none."""
    lengths = np.linalg.norm(np.asarray(offsets, dtype=np.float64)[1:], axis=-1)
    expected = np.linalg.norm(np.asarray(expected_offsets, dtype=np.float64)[1:], axis=-1)
    measured = expected >= SCALE_MIN_BONE_CM
    return float(np.median(lengths[measured] / expected[measured])) if measured.any() else 1.0


def _times(ratio: float) -> str:
    """``0.01 -> "100× shorter"``, ``10 -> "10× longer"``."""
    return f"{1 / ratio:.3g}× shorter" if ratio < 1 else f"{ratio:.3g}× longer"


def bone_length_difference(names, offsets, expected_offsets) -> str | None:
    """``None`` when every bone of ``offsets`` (J, 3) is as long as in ``expected_offsets``
    (the model's, cm) to :data:`BONE_LENGTH_TOLERANCE` or :data:`BONE_LENGTH_TOLERANCE_CM`,
    whichever is larger; else what differs, in one line: a unit when the measured scale is
    within 5 % of one (``"this file looks like metres (bones 100× shorter than the model's)"``),
    a uniform scale, or the bone that differs most. ``names`` (J,) name the joints."""
    lengths = np.linalg.norm(np.asarray(offsets, dtype=np.float64)[1:], axis=-1)
    expected = np.linalg.norm(np.asarray(expected_offsets, dtype=np.float64)[1:], axis=-1)
    allowed = np.maximum(BONE_LENGTH_TOLERANCE * expected, BONE_LENGTH_TOLERANCE_CM)
    wrong = np.abs(lengths - expected) > allowed
    if not wrong.any():
        return None
    tolerance = f"{BONE_LENGTH_TOLERANCE:.0%} or {BONE_LENGTH_TOLERANCE_CM:g} cm"
    ratio = bone_scale(offsets, expected_offsets)
    if ratio <= 0:
        return f"its bones have no length (the model's are cm long; tolerance {tolerance})"
    measured = f"bones {_times(ratio)} than the model's, measured ratio {ratio:.4g}"
    for unit, unit_ratio in LENGTH_UNIT_RATIOS.items():
        if abs(ratio / unit_ratio - 1) < 0.05:
            return f"this file looks like {unit} ({measured}); the model works in centimetres: convert it first"
    if not (np.abs(lengths - ratio * expected) > ratio * allowed).any():
        return f"its {measured}, every bone alike (another length unit, or a character of another size?)"
    worst = int(np.argmax(np.abs(lengths - expected) / allowed))
    return (f"{int(wrong.sum())} of {len(expected)} bone lengths differ from the model's by more than {tolerance}; "
            f"the most: {names[worst + 1]} is {lengths[worst]:.3g} long, the model's {expected[worst]:.3g} cm")


def hierarchy_difference(skeleton: "Skeleton", expected: "Skeleton") -> str | None:
    """``None`` when ``skeleton`` can stand for ``expected`` (the same joint names and parents,
    bones of the same lengths: :func:`bone_length_difference`); else what differs, in one line."""
    if skeleton.names != expected.names:
        differ = [f"{a!r} (expected {b!r})" for a, b in zip(skeleton.names, expected.names) if a != b]
        extra = skeleton.num_joints - expected.num_joints
        count = f"; {abs(extra)} joints {'more' if extra > 0 else 'fewer'} than the model's" if extra else ""
        shown = f"joint names differ: {', '.join(differ[:5])}" + (" ..." if len(differ) > 5 else "") if differ else ""
        return (shown + count).lstrip("; ")
    if not np.array_equal(skeleton.parents, expected.parents):
        j = int(np.flatnonzero(skeleton.parents != expected.parents)[0])
        parent, model_parent = (expected.names[int(p)] for p in (skeleton.parents[j], expected.parents[j]))
        return f"the parent of joint {skeleton.names[j]!r} is {parent!r}, the model's is {model_parent!r}"
    return bone_length_difference(skeleton.names, skeleton.offsets, expected.offsets)


def find_lower_body(names: list[str]) -> list[int]:
    """Indices of the 8 leg joints, recognised from the known naming schemes."""
    for scheme in LOWER_BODY_NAMES.values():
        if all(n in names for n in scheme):
            return [names.index(n) for n in scheme]
    raise SkeletonError(
        "cannot find the 8 leg joints; expected the names of one of "
        + "; ".join(f"{k}: {', '.join(v)}" for k, v in LOWER_BODY_NAMES.items())
        + f" — the file has: {', '.join(names)}"
    )


def depth_levels(parents: np.ndarray) -> list[np.ndarray]:
    """The joints grouped by depth below the root, root level excluded: level ``k`` holds the
    joints ``k + 1`` bones from the root, so FK can run level by level (all of a level at once)."""
    depth = np.zeros(len(parents), dtype=np.int64)
    for j in range(1, len(parents)):
        depth[j] = depth[parents[j]] + 1
    return [np.flatnonzero(depth == d) for d in range(1, depth.max() + 1)]


def forward_kinematics(local_rotations, root_positions, offsets, parents):
    """Global rotations and positions from local ones.

    local_rotations : (..., J, 3, 3) parent-relative rotation matrices.
    root_positions  : (..., 3) hip position in the world, cm.
    offsets         : (J, 3) or (..., J, 3) joint offsets (row 0 is ignored).
    parents         : (J,) parent indices.
    Returns (global_rotations (..., J, 3, 3), global_positions (..., J, 3)).

    Joints are processed one tree depth at a time, so the Python loop runs over the depth
    (about 7) rather than the joint count.
    """
    parents = np.asarray(parents)
    offsets = torch.as_tensor(offsets, dtype=local_rotations.dtype, device=local_rotations.device)
    offsets = offsets.expand(local_rotations.shape[:-2] + (3,))
    global_rot = [None] * len(parents)
    global_pos = [None] * len(parents)
    global_rot[0] = local_rotations[..., 0, :, :]
    global_pos[0] = root_positions
    rot_stack = local_rotations[..., :1, :, :]
    pos_stack = root_positions[..., None, :]
    index = {0: 0}
    for level in depth_levels(parents):
        parent_slots = [index[int(parents[j])] for j in level]
        parent_rot = rot_stack[..., parent_slots, :, :]
        parent_pos = pos_stack[..., parent_slots, :]
        level_rot = parent_rot @ local_rotations[..., level, :, :]
        level_pos = (parent_rot @ offsets[..., level, :, None])[..., 0] + parent_pos
        for k, j in enumerate(level):
            index[int(j)] = rot_stack.shape[-3] + k
        rot_stack = torch.cat((rot_stack, level_rot), dim=-3)
        pos_stack = torch.cat((pos_stack, level_pos), dim=-2)
    order = [index[j] for j in range(len(parents))]
    return rot_stack[..., order, :, :], pos_stack[..., order, :]


def forward_kinematics_quat(local_quats, root_positions, offsets, parents):
    """Quaternion form of :func:`forward_kinematics`: (..., J, 4) w-first in, global quats
    (..., J, 4) and positions (..., J, 3) out. Accepts NumPy (returns NumPy).

    Global quaternions are composed by quaternion products (not through matrices), so their
    signs stay continuous wherever the local ones are, as the benchmark's L2Q requires.
    """
    as_numpy = isinstance(local_quats, np.ndarray)
    q = torch.as_tensor(local_quats)
    p = torch.as_tensor(root_positions, dtype=q.dtype)
    parents = np.asarray(parents)
    offsets = torch.as_tensor(offsets, dtype=q.dtype).expand(q.shape[:-1] + (3,))
    gq = [None] * len(parents)
    gp = [None] * len(parents)
    gq[0], gp[0] = q[..., 0, :], p
    for j in range(1, len(parents)):
        parent = parents[j]
        gq[j] = rot.quat_mul(gq[parent], q[..., j, :])
        gp[j] = rot.quat_rotate(gq[parent], offsets[..., j, :]) + gp[parent]
    gq, gp = torch.stack(gq, dim=-2), torch.stack(gp, dim=-2)
    if as_numpy:
        return gq.numpy(), gp.numpy()
    return gq, gp


def inverse_kinematics_quat(global_quats, global_positions, parents):
    """Local quaternions and root positions from global ones (inverse of the FK above):
    (..., J, 4), (..., J, 3) -> (..., J, 4), (..., 3)."""
    parents = np.asarray(parents)
    parent_q = global_quats[..., parents[1:], :]
    local = rot.quat_mul(rot.quat_conjugate(parent_q), global_quats[..., 1:, :])
    local = np.concatenate((global_quats[..., :1, :], local), axis=-2) if isinstance(local, np.ndarray) else torch.cat(
        (global_quats[..., :1, :], local), dim=-2
    )
    return local, global_positions[..., 0, :]


def facing_direction(hip_rotation, left_minus_right_local, up_axis: int = 1):
    """Horizontal unit direction the character faces, from the hip rotation alone.

    hip_rotation           : (..., 3, 3) global hip rotation.
    left_minus_right_local : (3,) left upper-leg offset minus right upper-leg offset, in the
                             hip's frame.
    Returns (..., 3) with a zero Y component: ``cross(left - right, up)`` (conventions).
    """
    d = torch.as_tensor(left_minus_right_local, dtype=hip_rotation.dtype, device=hip_rotation.device)
    lateral = (hip_rotation @ d[:, None])[..., 0]
    forward = torch.stack((-lateral[..., 2], torch.zeros_like(lateral[..., 0]), lateral[..., 0]), dim=-1)
    return forward / torch.linalg.norm(forward, dim=-1, keepdim=True).clamp_min(1e-8)


def facing_angle(hip_rotation, skeleton: Skeleton):
    """Heading ``ψ`` (...,) in radians (from +Z towards +X) of the hip rotation (..., 3, 3)."""
    left, right = skeleton.upper_legs
    d = skeleton.offsets[left] - skeleton.offsets[right]
    return rot.yaw_of_direction(facing_direction(hip_rotation, d))
