"""The training data as the loop reads it: windows as tensors (with their mirror images), the
ground-truth states at chosen frames, and the z-scoring statistics both networks take from the
training split."""

from __future__ import annotations

import numpy as np
import torch

from motion_transition.data import rotations as rot
from motion_transition.data.datasets import MotionData
from motion_transition.data.features import (MotionFrames, heading, motion_frames, next_hip_in_current_axes,
                                             rotation_to_character, to_character)
from motion_transition.data.mirror import mirror_motion
from motion_transition.models.model import CharacterState, MotionManifold, TransitionSampler
from motion_transition.training.config import TrainingError


def training_frames(data: MotionData, window: int, offset: int, mirror: bool = False) -> MotionFrames:
    """The training windows as :class:`MotionFrames`, followed by their mirror images when ``mirror``."""
    q, p, _ = data.windows("train", window, offset)
    if len(q) == 0:
        raise TrainingError(f"{data.name}: no training windows of {window} frames")
    if mirror:
        mq, mp = mirror_motion(q, p, data.skeleton)
        q, p = np.concatenate((q, mq)), np.concatenate((p, mp))
    return motion_frames(q, p, data.skeleton)


def states_at(frames: MotionFrames, t, w=None) -> CharacterState:
    """Ground-truth states at time indices ``t`` (>= 1; frame ``t - 1`` gives the velocities).

    With ``w`` (window index per element, same shape as ``t``) one state per (w, t) pair;
    without it, every window at every ``t``, flattened to one batch (windows first).
    """
    if w is None:
        def pick(x, i):
            return x[:, i].flatten(0, 1)
    else:
        def pick(x, i):
            return x[w, i]
    f = frames
    return CharacterState(pick(f.hip_position, t), pick(f.hip_rotation, t), pick(f.rot6, t), pick(f.lower_positions, t),
                          pick(f.hip_position, t) - pick(f.hip_position, t - 1),
                          pick(f.lower_positions, t) - pick(f.lower_positions, t - 1))


def manifold_statistics(model: MotionManifold, frames: MotionFrames):
    """Set the manifold's z-scoring buffers from ground-truth steps of the training windows."""
    sk = model.skeleton
    with torch.no_grad():
        T = frames.hip_position.shape[1]
        cur = states_at(frames, torch.arange(1, T - 1))
        nxt = states_at(frames, torch.arange(2, T))
        cond, psi = model.condition(cur)
        v_h, _ = next_hip_in_current_axes(cur, nxt, sk)
        out = model.step_targets(cur, nxt, psi)
        model.cond_norm.set(cond.mean(0), cond.std(0))
        model.hip_velocity_norm.set(v_h.mean(0), v_h.std(0))
        model.out_norm.set(out.mean(0), out.std(0))


def sampler_statistics(model: TransitionSampler, frames: MotionFrames, generator: torch.Generator, max_gap: int,
                       samples: int = 20000):
    """Set the sampler's z-scoring buffers from random (frame, target) pairs of the training windows."""
    sk = model.skeleton
    W, T = frames.hip_position.shape[:2]
    with torch.no_grad():
        w = torch.randint(0, W, (samples,), generator=generator)
        i = torch.randint(1, max(2, T - max_gap), (samples,), generator=generator)
        gap = torch.randint(1, max_gap + 1, (samples,), generator=generator)
        t = (i + gap).clamp(max=T - 1)

        cur, tgt, nxt = states_at(frames, i, w), states_at(frames, t, w), states_at(frames, (i + 1).clamp(max=T - 1), w)
        psi = heading(cur.hip_rotation, sk)
        p_l = to_character(cur.lower_positions, psi).flatten(1)
        model.lower_position_norm.set(p_l.mean(0), p_l.std(0))
        s, g, o, _ = model.encoder_inputs(cur, tgt)
        model.state_norm.set(s.mean(0), s.std(0))
        model.target_norm.set(g.mean(0), g.std(0))
        model.offset_norm.set(o.mean(0), o.std(0))
        v_h, r6_next = next_hip_in_current_axes(cur, nxt, sk)
        r6_cur = rot.matrix_to_sixd(rotation_to_character(cur.hip_rotation, psi))
        parts = [v_h]
        if model.predicts_upper:
            parts.append((nxt.rot6[:, sk.upper] - cur.rot6[:, sk.upper]).flatten(1))
        parts.append(r6_next - r6_cur)
        if getattr(model, "direct", False):  # RTN predicts the leg rotations' change too
            parts.append((nxt.rot6[:, sk.lower] - cur.rot6[:, sk.lower]).flatten(1))
        out = torch.cat(parts, -1)
        model.out_norm.set(out.mean(0), out.std(0))


