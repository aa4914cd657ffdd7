"""The transition API: generate in-between frames with a trained sampler (the eager model;
:class:`~motion_transition.inference.fast.FastGenerator` gives the same frames faster).

Python::

    from motion_transition.inference.transition import TransitionGenerator
    gen = TransitionGenerator.from_checkpoint("checkpoints/bandai-namco-2/sampler.pt")
    out = gen.generate_transition(context, target, n_frames=30)

The command line is :mod:`motion_transition.inference.cli`.
"""

from __future__ import annotations

import contextlib
import itertools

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


def trained_lengths(path) -> tuple[int, int] | None:
    """The shortest and longest transitions (frames) the sampler of checkpoint ``path`` was
    trained on, from its ``train_config``; ``None`` where the file does not say.

    Read memory-mapped and weights-only: only the small dictionaries are read, not the weights
    (which :func:`~motion_transition.models.checkpoints.load_sampler` has already checked)."""
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True, mmap=True)
        config = ckpt.get("train_config") or {}
        lengths = int(config["min_transition"]), int(config["max_transition"])
    except Exception:  # an older or foreign layout: the lengths are unknown, nothing more
        return None
    return lengths if 1 <= lengths[0] <= lengths[1] else None


@contextlib.contextmanager
def counting_steps(sampler: TransitionSampler, on_step):
    """Call ``on_step()`` after every step of ``sampler`` in the ``with`` block.

    The rollout has no per-step callback; its LSTM cell runs exactly once a step (warm-up and
    generation alike), so a forward hook on it counts the steps without touching the model.
    """
    handle = sampler.lstm.register_forward_hook(lambda *_: on_step())
    try:
        yield
    finally:
        handle.remove()


class TransitionGenerator:
    """The eager sampler as a transition generator, on ``device`` (``"auto"``: CUDA when present;
    inputs and outputs are NumPy arrays on the host either way). ``lengths``: the (shortest,
    longest) transitions it was trained on, when known (:func:`trained_lengths`)."""

    def __init__(self, sampler: TransitionSampler, device: str = "cpu", lengths: tuple[int, int] | None = None):
        from motion_transition.util.hardware import resolve_device

        self.device = resolve_device(device)
        self.sampler = sampler.eval().to(self.device)
        self.skeleton: Skeleton = sampler.skeleton
        self.trained_lengths = lengths

    @classmethod
    def from_checkpoint(cls, path, device: str = "cpu") -> "TransitionGenerator":
        return cls(load_sampler(path), device, trained_lengths(path))

    @property
    def context_frames(self) -> int:
        return self.sampler.cfg.context_frames

    def range_warning(self, n_frames: int) -> str | None:
        """Why a transition of ``n_frames`` lies outside what the sampler was trained for, in
        one line, or ``None`` when it lies inside: outside the trained lengths (when known), or
        longer than the time-embedding clamp (beyond it every frame's time to arrival looks
        alike to the network, so nothing steers it home in time)."""
        cfg = self.sampler.cfg
        clamp = float(cfg.time_embedding_clamp or 0.0) if cfg.time_embedding else 0.0
        lengths = self.trained_lengths
        outside_lengths = lengths is not None and not lengths[0] <= n_frames <= lengths[1]
        beyond_clamp = clamp > 0 and n_frames > clamp
        if not (outside_lengths or beyond_clamp):
            return None
        reasons = []
        if lengths is not None:
            reasons.append(f"trained on transitions of {lengths[0]}-{lengths[1]} frames")
        if clamp > 0:
            reasons.append(f"its time-to-arrival embedding is clamped at {clamp:g} frames")
        return (f"{n_frames} is outside what the sampler was trained for ({'; '.join(reasons)}): "
                f"expect drift, such as the hips rising off the ground or the target missed")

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
    def generate_transition(self, context, target, n_frames: int, seed: int | None = None, progress=None):
        """Generate ``n_frames`` frames between ``context`` and ``target``.

        context : (local_quats (B, C, J, 4), root_positions (B, C, 3)), C >= context frames;
                  the last ``context_frames`` are used. Unbatched (C, J, 4) / (C, 3) works too.
        target  : (local_quats (B, J, 4), root_positions (B, 3)) — the frame to arrive at,
                  reached one frame after the last generated one.
        seed    : None (the evaluation setting: no target noise, deterministic) or an int, which
                  draws the scheduled target noise ``z_target`` from that seed, giving one of
                  many plausible transitions.
        progress: None or ``progress(done, total)``, called after every generated frame
                  (``total = n_frames``), e.g. :class:`~motion_transition.util.progress.Progress`.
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
        steps = itertools.count(1 - (C - 2))  # the first C - 2 steps warm up on the context

        def frame_done():
            done = next(steps)
            if done > 0:
                progress(done, n_frames)

        with counting_steps(self.sampler, frame_done) if progress is not None else contextlib.nullcontext():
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
