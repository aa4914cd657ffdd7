"""Writing generated frames onto the hierarchy of the user's own file (the *rig*).

The model works on a compact skeleton: the data set's joints with a folded root (Bandai-Namco-2's
``joint_Root`` composed into ``Hips``, :func:`motion_transition.data.datasets.clip_from_bvh`),
local w-first quaternions and the hip's world position (:mod:`motion_transition.conventions`).
A :class:`Rig` is a file's own layout: its joints (the folded one included), their names,
OFFSETs, End Sites and channel lists (position channels on every joint, any Euler order). The
generated frames are written in it so that forward kinematics of the written file gives the
world positions the model's frames have on the rig's bones:

* the folded root joint keeps the transform its file gives it: frame by frame where the frame
  comes from the file (the context), and held at the last such frame afterwards (generated
  frames and the target). The hip under it gets ``R⁻¹ · hip`` (rotation) and
  ``R⁻¹ · (p_hip − p_R)`` (translation), the inverse of the fold, so the hip's world transform
  is the model's exactly;
* every other joint gets the model's local rotation; a joint's position channels (Bandai-Namco-2
  has them on every joint) get its constant OFFSET, which is what the model's bones are;
* the OFFSETs written are the rig's (the context file's) for every joint, so the root's is the
  file's own rather than the model's (which is the first training file's).

:func:`world_positions` is the forward kinematics of a :class:`~motion_transition.data.bvh.BVH`
record as a BVH reader does it (position channels replace the OFFSET on their axes).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from motion_transition.data import bvh as bvh_io
from motion_transition.data import rotations as rot
from motion_transition.data.bvh.format import rotation_order
from motion_transition.data.skeleton import Skeleton, forward_kinematics_quat


class RigError(ValueError):
    """A file whose hierarchy cannot carry the model's frames; the message says why."""


@dataclass
class Rig:
    """The hierarchy of one BVH file, to write the model's frames in.

    names, parents, offsets (J, 3), channels, end_sites : as in the file (depth-first order).
    folded      : the name of the file's root joint that the data set folds into the hip (the
                  model's joint 0), or ``None`` when the file's root is the hip itself.
    root_quats  : (F, 4) w-first, the folded joint's local rotation at each frame of the file
                  (identity rows and ``F = 0`` when nothing is folded).
    root_translations : (F, 3), its translation (position channels, else its OFFSET).
    source      : the file, for messages.
    """

    names: list[str]
    parents: np.ndarray
    offsets: np.ndarray
    channels: list[tuple[str, ...]]
    end_sites: dict[int, np.ndarray] = field(default_factory=dict)
    folded: str | None = None
    root_quats: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    root_translations: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    source: str = "<memory>"

    @property
    def first_model_joint(self) -> int:
        """The rig joint that is the model's joint 0 (the hip): 1 under a folded root, else 0."""
        return 1 if self.folded else 0

    @property
    def num_joints(self) -> int:
        return len(self.names)

    def model_offsets(self) -> np.ndarray:
        """The rig's OFFSETs of the model's joints (J_model, 3): the bones the written file has."""
        return np.asarray(self.offsets, dtype=np.float64)[self.first_model_joint:]


def rig_from_bvh(bvh: bvh_io.BVH, fold_root: str | None = None) -> Rig:
    """The :class:`Rig` of a parsed file; ``fold_root`` as for
    :func:`~motion_transition.data.datasets.clip_from_bvh` (the name of a root joint the data
    set folds into the hip; ignored when the file's root has another name)."""
    folded = fold_root if fold_root is not None and bvh.names and bvh.names[0] == fold_root else None
    if folded:
        parents = np.asarray(bvh.parents)
        if len(bvh.names) < 2 or parents[1] != 0 or (parents[2:] == 0).any():
            raise RigError(f"{bvh.source}: {folded} must have exactly one child (the hip) to be folded into it")
        quats, translations = bvh_io.local_transforms(bvh)
        root_quats, root_translations = rot.quat_normalize(quats[:, 0]), translations[:, 0]
    else:
        root_quats, root_translations = np.zeros((0, 4)), np.zeros((0, 3))
    return Rig(names=list(bvh.names), parents=np.asarray(bvh.parents, dtype=np.int64),
               offsets=np.asarray(bvh.offsets, dtype=np.float64).copy(), channels=[tuple(c) for c in bvh.channels],
               end_sites={int(j): np.asarray(v, dtype=np.float64) for j, v in bvh.end_sites.items()},
               folded=folded, root_quats=np.asarray(root_quats, dtype=np.float64),
               root_translations=np.asarray(root_translations, dtype=np.float64), source=str(bvh.source))


def rig_problem(rig: Rig, skeleton: Skeleton) -> str | None:
    """Why ``rig`` cannot carry the frames of a model on ``skeleton``, in one line, or ``None``:
    other joints (names, parents) below its folded root, a hip without all three position
    channels, or a joint the model rotates that has fewer than three rotation channels (its
    motion could not be written)."""
    first = rig.first_model_joint
    names = rig.names[first:]
    parents = np.asarray(rig.parents[first:]) - first
    if names != list(skeleton.names) or not np.array_equal(parents, skeleton.parents):
        return f"{rig.source}: its joints are not the model's ({', '.join(skeleton.names[:3])}, ...)"
    hip_axes = {c[0] for c in rig.channels[first] if c.endswith("position")}
    if hip_axes != {"X", "Y", "Z"}:
        return (f"{rig.source}: joint {names[0]!r} (the hip) has no position channel on "
                f"{', '.join(sorted({'X', 'Y', 'Z'} - hip_axes))}: it could not carry the generated root motion")
    for name, channels in zip(names, rig.channels[first:]):
        order = rotation_order(channels) or ""
        if len(order) < 3:
            listed = " ".join(channels) or "none"
            return (f"{rig.source}: joint {name!r} has {len(order)} rotation channels ({listed}), "
                    f"too few to hold the generated rotation")
    return None


def rig_transforms(rig: Rig, local_quats, root_positions, root_frames=None) -> tuple[np.ndarray, np.ndarray]:
    """The rig's local rotations (F, J_rig, 4) and translations (F, J_rig, 3) for the model's
    frames ``local_quats (F, J, 4)`` and hip world positions ``root_positions (F, 3)``.

    ``root_frames`` (F,) int: for each frame, the frame of the rig's file whose folded-root
    transform it keeps (``-1``: the file's last frame); by default the last frame for every
    frame. Ignored when nothing is folded.
    """
    local_quats = np.asarray(local_quats, dtype=np.float64)
    root_positions = np.asarray(root_positions, dtype=np.float64)
    frames = local_quats.shape[0]
    first = rig.first_model_joint
    quats = np.zeros((frames, rig.num_joints, 4))
    quats[..., 0] = 1.0
    translations = np.broadcast_to(rig.offsets, (frames, rig.num_joints, 3)).copy()
    quats[:, first:] = local_quats
    if rig.folded:
        index = np.full(frames, -1, dtype=np.int64) if root_frames is None else np.asarray(root_frames, dtype=np.int64)
        root_q, root_p = rig.root_quats[index], rig.root_translations[index]
        inverse = rot.quat_conjugate(root_q)
        quats[:, 0], translations[:, 0] = root_q, root_p
        quats[:, 1] = rot.quat_mul(inverse, local_quats[:, 0])
        translations[:, 1] = rot.quat_rotate(inverse, root_positions - root_p)
    else:
        translations[:, 0] = root_positions
    return rot.quat_fix_sign(rot.quat_normalize(quats), 0), translations


def rig_bvh(rig: Rig, local_quats, root_positions, frame_time: float, root_frames=None, source: str | None = None):
    """The :class:`~motion_transition.data.bvh.BVH` record of the model's frames on ``rig``
    (:func:`rig_transforms`), in the rig's hierarchy, channel lists, Euler orders and OFFSETs."""
    quats, translations = rig_transforms(rig, local_quats, root_positions, root_frames)
    return bvh_io.from_local_transforms(rig.names, rig.parents, rig.offsets, rig.channels, quats, translations,
                                        frame_time, end_sites=rig.end_sites, source=source or rig.source)


def world_positions(bvh: bvh_io.BVH) -> np.ndarray:
    """World positions (F, J, 3) of every joint of a BVH record, by forward kinematics of its
    channels: each joint's translation is its position channels where it has them, its OFFSET
    on the other axes (the reading of :func:`~motion_transition.data.bvh.local_transforms`)."""
    quats, translations = bvh_io.local_transforms(bvh)
    _, positions = forward_kinematics_quat(quats, translations[:, 0], translations, np.asarray(bvh.parents))
    return positions


def model_world_positions(local_quats, root_positions, offsets, parents) -> np.ndarray:
    """World positions (F, J, 3) of the model's frames on bones ``offsets (J, 3)`` (float64)."""
    _, positions = forward_kinematics_quat(np.asarray(local_quats, dtype=np.float64),
                                           np.asarray(root_positions, dtype=np.float64),
                                           np.asarray(offsets, dtype=np.float64), np.asarray(parents))
    return positions
