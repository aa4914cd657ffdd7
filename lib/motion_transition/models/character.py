"""One frame of a batch of characters in world terms, and how deltas predicted in a frame's
character axes move it: the kinematic bookkeeping the manifold, the sampler and RTN share
(conventions: 6-D rotations, cm, y up; positions of the positional leg joints hip-relative in
world axes)."""

from __future__ import annotations

from dataclasses import dataclass, fields

import torch

from motion_transition.data import rotations as rot
from motion_transition.data.features import from_character, rotation_from_character
from motion_transition.data.skeleton import Skeleton, forward_kinematics


@dataclass
class CharacterState:
    """One frame of a batch of characters, in world terms.

    hip_position (B, 3), hip_rotation (B, 3, 3), rot6 (B, J, 6) local 6-D rotations (row 0
    unused: the hip is ``hip_rotation``), lower_positions (B, 6, 3) hip-relative world-axis
    positions of the positional leg joints, hip_velocity (B, 3) and lower_velocity (B, 6, 3)
    the displacements that produced this frame (world axes).
    """

    hip_position: torch.Tensor
    hip_rotation: torch.Tensor
    rot6: torch.Tensor
    lower_positions: torch.Tensor
    hip_velocity: torch.Tensor
    lower_velocity: torch.Tensor

    @classmethod
    def from_frames(cls, frames, i: int) -> "CharacterState":
        """Frame ``i`` (>= 1) of :class:`~motion_transition.data.features.MotionFrames` (B, T, ...)."""
        return cls(
            hip_position=frames.hip_position[:, i],
            hip_rotation=frames.hip_rotation[:, i],
            rot6=frames.rot6[:, i],
            lower_positions=frames.lower_positions[:, i],
            hip_velocity=frames.hip_position[:, i] - frames.hip_position[:, i - 1],
            lower_velocity=frames.lower_positions[:, i] - frames.lower_positions[:, i - 1],
        )

    def detach(self) -> "CharacterState":
        return CharacterState(*(getattr(self, f.name).detach() for f in fields(self)))


def blend_states(a: CharacterState, b: CharacterState, use_a) -> CharacterState:
    """Per-sample choice between two states (``use_a`` (B,) bool): scheduled sampling."""
    out = []
    for f in fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        mask = use_a.view((-1,) + (1,) * (x.dim() - 1))
        out.append(torch.where(mask, x, y))
    return CharacterState(*out)


def advance(state: CharacterState, psi, skeleton: Skeleton, hip_velocity_c, hip_rot6_c, lower_velocity_c,
            lower_rot6, upper_rot6=None) -> CharacterState:
    """The next frame from quantities predicted in the current frame's character axes.

    hip_velocity_c (B, 3) and hip_rot6_c (B, 6): the next hip displacement and rotation in
    frame ``i``'s axes; lower_velocity_c (B, 6, 3): next hip-relative leg displacements in
    the same axes; lower_rot6 (B, 8, 6) and upper_rot6 (B, |U|, 6): next local rotations
    (``None`` keeps the upper body).
    """
    hip_velocity = from_character(hip_velocity_c[:, None], psi)[:, 0]
    lower_velocity = from_character(lower_velocity_c, psi)
    hip_rotation = rotation_from_character(rot.sixd_to_matrix(hip_rot6_c), psi)
    rot6 = state.rot6.clone()
    rot6[:, skeleton.lower] = lower_rot6
    if upper_rot6 is not None:
        rot6[:, skeleton.upper] = upper_rot6
    rot6[:, 0] = rot.matrix_to_sixd(hip_rotation)
    return CharacterState(
        hip_position=state.hip_position + hip_velocity,
        hip_rotation=hip_rotation,
        rot6=rot6,
        lower_positions=state.lower_positions + lower_velocity,
        hip_velocity=hip_velocity,
        lower_velocity=lower_velocity,
    )


def state_positions(state: CharacterState, skeleton: Skeleton):
    """Global joint positions (B, J, 3) of a state by FK of its rotations (cm)."""
    local = rot.sixd_to_matrix(state.rot6)
    local = torch.cat((state.hip_rotation[:, None], local[:, 1:]), dim=1)
    _, pos = forward_kinematics(local, state.hip_position, skeleton.offsets, skeleton.parents)
    return pos


def with_fk_legs(previous: CharacterState, nxt: CharacterState, skeleton: Skeleton) -> CharacterState:
    """``nxt`` with its leg positions (and their displacements from ``previous``) replaced by
    forward kinematics of its rotations: the next frame of a model that predicts the legs'
    rotations only (RTN, a rotation-based manifold)."""
    lower_positions = state_positions(nxt, skeleton)[:, skeleton.lower_positional] - nxt.hip_position[:, None]
    return CharacterState(nxt.hip_position, nxt.hip_rotation, nxt.rot6, lower_positions, nxt.hip_velocity,
                          lower_positions - previous.lower_positions)
