"""The frame representation of the spec's section 1, computed once for every model.

From local quaternions and root positions, :func:`motion_frames` derives (all torch, batched
over leading dims, time on dim -3 / -2 as noted):

* ``hip_rotation``  (..., T, 3, 3) global hip rotation, ``hip_position`` (..., T, 3) in cm;
* ``rot6``          (..., T, J, 6) local 6-D rotations of every joint (row 0 = the hip's global);
* ``lower_positions`` (..., T, 6, 3) the 6 positional leg joints *relative to the hip*, world axes;
* ``positions``     (..., T, J, 3) global joint positions;
* ``contacts``      (..., T, 4) foot/toe contacts (speed below the threshold; frame 0 copies frame 1).

Network inputs are then expressed in the current frame's character frame (conventions):
:func:`heading` gives ``ψ``, :func:`to_character` and :func:`from_character` rotate vectors
between world axes and the character axes of a frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from motion_transition import conventions
from motion_transition.data import rotations as rot
from motion_transition.data.skeleton import Skeleton, facing_direction, forward_kinematics


@dataclass
class MotionFrames:
    hip_rotation: torch.Tensor
    hip_position: torch.Tensor
    rot6: torch.Tensor
    lower_positions: torch.Tensor
    positions: torch.Tensor
    contacts: torch.Tensor

    def __getitem__(self, index) -> "MotionFrames":
        return MotionFrames(*(getattr(self, f)[index] for f in self.__dataclass_fields__))

    def to(self, device) -> "MotionFrames":
        return MotionFrames(*(getattr(self, f).to(device) for f in self.__dataclass_fields__))


def motion_frames(local_quats, root_positions, skeleton: Skeleton,
                  contact_speed: float = conventions.CONTACT_SPEED_CM_PER_FRAME) -> MotionFrames:
    """local_quats (..., T, J, 4), root_positions (..., T, 3) -> :class:`MotionFrames`."""
    local_quats = torch.as_tensor(local_quats, dtype=torch.float32)
    root_positions = torch.as_tensor(root_positions, dtype=torch.float32)
    local_matrix = rot.quat_to_matrix(local_quats)
    global_rot, positions = forward_kinematics(local_matrix, root_positions, skeleton.offsets, skeleton.parents)
    lower = skeleton.lower_positional
    feet = positions[..., skeleton.feet, :]
    speed = torch.linalg.norm(feet[..., 1:, :, :] - feet[..., :-1, :, :], dim=-1)
    speed = torch.cat((speed[..., :1, :], speed), dim=-2)
    return MotionFrames(
        hip_rotation=global_rot[..., 0, :, :],
        hip_position=root_positions,
        rot6=rot.matrix_to_sixd(local_matrix),
        lower_positions=positions[..., lower, :] - positions[..., :1, :],
        positions=positions,
        contacts=(speed < contact_speed).float(),
    )


def heading(hip_rotation, skeleton: Skeleton):
    """Facing angle ``ψ`` (...,) of hip rotations (..., 3, 3)."""
    left, right = skeleton.upper_legs
    d = skeleton.offsets[left] - skeleton.offsets[right]
    return rot.yaw_of_direction(facing_direction(hip_rotation, d))


def to_character(vectors, psi):
    """World-axis vectors (..., K, 3) into the character axes of heading ``psi`` (...,)."""
    c, s = torch.cos(psi)[..., None], torch.sin(psi)[..., None]
    x, y, z = vectors.unbind(-1)
    return torch.stack((c * x - s * z, y, s * x + c * z), dim=-1)


def from_character(vectors, psi):
    """Inverse of :func:`to_character`."""
    c, s = torch.cos(psi)[..., None], torch.sin(psi)[..., None]
    x, y, z = vectors.unbind(-1)
    return torch.stack((c * x + s * z, y, -s * x + c * z), dim=-1)


def rotation_to_character(matrix, psi):
    """World rotation matrices (..., 3, 3) expressed in the character axes: ``Y(ψ)^T R``."""
    return rot.yaw_matrix(-psi) @ matrix


def rotation_from_character(matrix, psi):
    return rot.yaw_matrix(psi) @ matrix


def next_hip_in_current_axes(current, nxt, skeleton: Skeleton):
    """The next frame's hip displacement ``(B, 3)`` (cm) and 6-D hip rotation ``(B, 6)``, both
    in the current frame's character axes: what the manifold's decoder predicts for the hip.
    ``current``, ``nxt``: character states with ``hip_position (B, 3)`` and ``hip_rotation
    (B, 3, 3)`` (:class:`motion_transition.models.model.CharacterState`)."""
    psi = heading(current.hip_rotation, skeleton)
    v = to_character((nxt.hip_position - current.hip_position)[:, None], psi)[:, 0]
    r6 = rot.matrix_to_sixd(rotation_to_character(nxt.hip_rotation, psi))
    return v, r6
