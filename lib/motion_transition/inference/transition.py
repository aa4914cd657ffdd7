"""The transition API: generate in-between frames with a trained sampler (the eager model;
:class:`~motion_transition.inference.fast.FastGenerator` gives the same frames faster).

Python::

    from motion_transition.inference.transition import TransitionGenerator
    gen = TransitionGenerator.from_checkpoint("checkpoints/bandai-namco-2/sampler.pt")
    out = gen.generate_transition(context, target, n_frames=30)

The command line is :mod:`motion_transition.inference.cli`.
"""

from __future__ import annotations

import numpy as np
import torch

from motion_transition.data import rotations as rot
from motion_transition.data.features import motion_frames
from motion_transition.data.skeleton import Skeleton
from motion_transition.models.checkpoints import load_sampler
from motion_transition.models.model import TransitionSampler, state_positions


class TransitionError(ValueError):
    """A request the generator cannot serve (skeleton mismatch, too few context frames, ...)."""


def continue_signs(quats, previous_quats=None):
    """Quaternions (B, n, J, 4) made sign-continuous along time and, when ``previous_quats``
    (B, J, 4) is given, with the frame before them."""
    if previous_quats is None:
        return rot.quat_fix_sign(quats, 1)
    previous = torch.as_tensor(np.asarray(previous_quats), dtype=quats.dtype)[:, None]
    return rot.quat_fix_sign(torch.cat((previous, quats), dim=1), 1)[:, 1:]


class TransitionGenerator:
    """The eager sampler as a transition generator, on ``device`` (``"auto"``: CUDA when present;
    inputs and outputs are NumPy arrays on the host either way)."""

    def __init__(self, sampler: TransitionSampler, device: str = "cpu"):
        from motion_transition.util.hardware import resolve_device

        self.device = resolve_device(device)
        self.sampler = sampler.eval().to(self.device)
        self.skeleton: Skeleton = sampler.skeleton

    @classmethod
    def from_checkpoint(cls, path, device: str = "cpu") -> "TransitionGenerator":
        return cls(load_sampler(path), device)

    @property
    def context_frames(self) -> int:
        return self.sampler.cfg.context_frames

    def _check(self, context_quats, target_quats, n_frames):
        J = self.skeleton.num_joints
        if n_frames < 1:
            raise TransitionError(f"the transition needs at least 1 frame, got {n_frames}")
        if context_quats.shape[-2] != J or target_quats.shape[-2] != J:
            raise TransitionError(f"the skeleton has {J} joints; context has {context_quats.shape[-2]}, "
                                  f"target {target_quats.shape[-2]}")
        if context_quats.shape[-3] < self.context_frames:
            raise TransitionError(f"the sampler needs {self.context_frames} context frames, got {context_quats.shape[-3]}")

    @torch.no_grad()
    def generate_transition(self, context, target, n_frames: int, seed: int | None = None):
        """Generate ``n_frames`` frames between ``context`` and ``target``.

        context : (local_quats (B, C, J, 4), root_positions (B, C, 3)), C >= context frames;
                  the last ``context_frames`` are used. Unbatched (C, J, 4) / (C, 3) works too.
        target  : (local_quats (B, J, 4), root_positions (B, 3)) — the frame to arrive at,
                  reached one frame after the last generated one.
        seed    : None (the evaluation setting: no target noise, deterministic) or an int, which
                  draws the scheduled target noise ``z_target`` from that seed, giving one of
                  many plausible transitions.
        Returns a dict of NumPy arrays: ``local_quats`` (B, n, J, 4) w-first, ``root_positions``
        (B, n, 3) and ``global_positions`` (B, n, J, 3), in cm.
        """
        cq, cp, tq, tp = (torch.as_tensor(np.asarray(x), dtype=torch.float32, device=self.device)
                          for x in (context[0], context[1], target[0], target[1]))
        unbatched = cq.dim() == 3
        if unbatched:
            cq, cp, tq, tp = cq[None], cp[None], tq[None], tp[None]
        self._check(cq, tq, n_frames)
        C = self.context_frames
        cq, cp = cq[:, -C:], cp[:, -C:]
        # The frames between context and target are never read; the target stands in for them.
        quats = torch.cat((cq, tq[:, None].expand(-1, n_frames + 1, -1, -1)), dim=1)
        roots = torch.cat((cp, tp[:, None].expand(-1, n_frames + 1, -1)), dim=1)
        frames = motion_frames(quats, roots, self.skeleton)
        noise = None
        if seed is not None:
            noise = self.sampler.draw_noise(quats.shape[0], torch.Generator().manual_seed(seed)).to(self.device)
        states = self.sampler.rollout(frames, n_frames, C + n_frames, noise=noise, include_target=False)
        out = self.states_to_arrays(states, previous_quats=cq[:, -1].cpu().numpy())
        if unbatched:
            out = {k: v[0] for k, v in out.items()}
        return out

    def states_to_arrays(self, states, previous_quats=None):
        """Stack rollout states into arrays; ``previous_quats`` (B, J, 4), the last context
        frame, fixes the quaternion signs so the transition continues the context's (q and -q
        are one rotation, but the benchmark's L2Q compares components)."""
        local = torch.stack([rot.sixd_to_matrix(s.rot6) for s in states], dim=1)
        hip = torch.stack([s.hip_rotation for s in states], dim=1)
        local = torch.cat((hip[:, :, None], local[:, :, 1:]), dim=2)
        quats = continue_signs(rot.matrix_to_quat(local).cpu(), previous_quats)
        roots = torch.stack([s.hip_position for s in states], dim=1)
        positions = torch.stack([state_positions(s, self.skeleton) for s in states], dim=1)
        return {"local_quats": quats.numpy(), "root_positions": roots.cpu().numpy(),
                "global_positions": positions.cpu().numpy()}
