"""The generator on the fast step: :class:`FastGenerator` gives
:meth:`~motion_transition.inference.transition.TransitionGenerator.generate_transition`'s
frames through a chosen backend (the exact stepper as Python, TorchScript, ONNX, or the
compact float32/int8 graphs of :mod:`motion_transition.inference.realtime`), and can hand a
bound real-time loop to a game. The step and its equality guarantees are described in
:mod:`motion_transition.inference.stepper`."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import torch

from motion_transition.data import rotations as rot
from motion_transition.data.features import motion_frames
from motion_transition.inference.export import (OnnxStepper, TracedStepper, compile_stepper, export_onnx,
                                                script_stepper, trace_stepper)
from motion_transition.inference.realtime import BoundLoop, CompactStepper, export_compact_onnx
from motion_transition.inference.stepper import FastStepper, state_tensors
from motion_transition.inference.transition import TransitionGenerator, continue_signs
from motion_transition.models.checkpoints import load_sampler
from motion_transition.models.model import CharacterState, TransitionSampler

BACKENDS = ("eager", "script", "trace", "compile", "onnx", "compact", "compact-onnx", "compact-int8", "compact-int8-all")
# backends whose step takes no noise input (evaluation-mode inference only)
NOISELESS_BACKENDS = ("onnx", "compact", "compact-onnx", "compact-int8", "compact-int8-all")


class FastGenerator:
    """:class:`~motion_transition.inference.transition.TransitionGenerator`'s ``generate_transition`` on
    the fast stepper. ``backend``: ``"eager"`` (the FastStepper run as Python), ``"script"``
    (``torch.jit.script``), ``"trace"`` (``torch.jit.trace``, one trace per batch size),
    ``"compile"`` (``torch.compile``: minutes of compilation, no faster here and not
    bit-equal), ``"onnx"`` (onnxruntime, ``threads`` intra-op threads; no seeded noise) or
    ``"auto"``: trace, else script, else eager — the order of their batch-1 speed in
    benchmarks/bench_inference.py; all three are bit-equal to the eager model.
    The compact graph of :mod:`motion_transition.inference.realtime` (equal to float32 rounding, no
    seeded noise): ``"compact"`` (run by PyTorch), ``"compact-onnx"`` (float32 weights in
    onnxruntime), ``"compact-int8"`` (int8 weights in onnxruntime but for the products that
    read input features: approximate, the fastest at batch 1 without a measurable cost in the
    benchmark metrics) and ``"compact-int8-all"`` (every large product int8).
    :attr:`backend` names the one in use."""

    def __init__(self, sampler: TransitionSampler, backend: str = "auto", onnx_path=None, threads: int = 1):
        self.sampler = sampler.eval()
        self.skeleton = sampler.skeleton
        self.stepper = FastStepper(self.sampler).eval()
        self.onnx_path, self.threads = None, int(threads)
        if backend == "auto":
            backend, self.step = self._auto()
            self.backend = backend
            return
        if backend not in BACKENDS:
            raise ValueError(f"unknown backend {backend!r}; one of {', '.join(BACKENDS)}")
        self.backend = backend
        if backend == "eager":
            self.step = self.stepper
        elif backend == "script":
            self.step = script_stepper(self.stepper)
        elif backend == "compile":
            self.step = compile_stepper(self.stepper)
        elif backend == "trace":
            self.step = TracedStepper(self.stepper)
        elif backend == "onnx":
            if onnx_path is None:
                onnx_path = self._temporary_onnx_path()
                export_onnx(self.stepper, onnx_path)
            self.step = OnnxStepper(onnx_path, threads=threads)
            self.onnx_path = onnx_path
        else:
            compact = CompactStepper(self.sampler).eval()
            if backend == "compact":
                self.step = compact
            else:
                if onnx_path is None:
                    onnx_path = self._temporary_onnx_path()
                    options = {"compact-onnx": dict(weights="float32"), "compact-int8": dict(weights="int8"),
                               "compact-int8-all": dict(weights="int8", keep_float=())}[backend]
                    export_compact_onnx(compact, onnx_path, **options)
                self.step = OnnxStepper(onnx_path, threads=threads)
                self.onnx_path = onnx_path

    def _temporary_onnx_path(self) -> Path:
        """A fresh folder for this generator's exported step, removed with the generator (or at
        exit): each graph is 10-38 MB, and a study and a test run export dozens."""
        import shutil
        import tempfile
        import weakref

        folder = tempfile.mkdtemp(prefix="fast_inference_")
        weakref.finalize(self, shutil.rmtree, folder, ignore_errors=True)
        return Path(folder) / "stepper.onnx"

    def _auto(self):
        try:
            traced = TracedStepper(self.stepper)
            traced.traced[1] = trace_stepper(self.stepper, 1)
            return "trace", traced
        except Exception as err:  # noqa: BLE001 - fall back cleanly
            warnings.warn(f"torch.jit.trace failed ({type(err).__name__}: {err}); trying torch.jit.script")
        try:
            return "script", script_stepper(self.stepper)
        except Exception as err:  # noqa: BLE001
            warnings.warn(f"torch.jit.script failed ({type(err).__name__}: {err}); using the eager FastStepper")
        return "eager", self.stepper

    @classmethod
    def from_checkpoint(cls, path, **kwargs) -> "FastGenerator":
        return cls(load_sampler(path), **kwargs)

    @property
    def context_frames(self) -> int:
        return self.sampler.cfg.context_frames

    def prepare(self, context, target, n_frames: int):
        """Inputs as TransitionGenerator reads them -> (context states (list, C - 1 of them,
        frames 1 .. C-1), target tensors, batch, unbatched)."""
        cq = torch.as_tensor(np.asarray(context[0]), dtype=torch.float32)
        cp = torch.as_tensor(np.asarray(context[1]), dtype=torch.float32)
        tq = torch.as_tensor(np.asarray(target[0]), dtype=torch.float32)
        tp = torch.as_tensor(np.asarray(target[1]), dtype=torch.float32)
        unbatched = cq.dim() == 3
        if unbatched:
            cq, cp, tq, tp = cq[None], cp[None], tq[None], tp[None]
        TransitionGenerator._check(self, cq, tq, n_frames)
        C = self.context_frames
        cq, cp = cq[:, -C:], cp[:, -C:]
        # Frames are independent in motion_frames: the context plus the target frame suffice.
        frames = motion_frames(torch.cat((cq, tq[:, None]), 1), torch.cat((cp, tp[:, None]), 1), self.skeleton)
        states = [state_tensors(CharacterState.from_frames(frames, i)) for i in range(1, C)]
        target_state = CharacterState.from_frames(frames, C)
        return states, self.stepper.target_tensors(target_state), cq.shape[0], unbatched

    @torch.inference_mode()
    def generate(self, context, target, n_frames: int, seed: int | None = None, return_states: bool = False):
        """Same arguments and result as ``TransitionGenerator.generate_transition``."""
        states, tgt, B, unbatched = self.prepare(context, target, n_frames)
        C = self.context_frames
        target_index = C + n_frames
        noise = None
        if seed is not None:
            if self.backend in NOISELESS_BACKENDS:
                raise ValueError(f"the {self.backend} step has no noise input: seeded transitions need another backend")
            noise = self.sampler.draw_noise(B, torch.Generator().manual_seed(seed))
        kw = {} if noise is None else {"noise": noise}
        h, c = self._warm_up(states, tgt, B, target_index, kw)
        state = states[C - 2]
        out_states, positions = [], []
        for k in range(n_frames):
            dt = torch.full((B,), float(target_index - (C - 1 + k)))
            res = self.step(*state, *tgt, dt, h, c, **kw)
            state, h, c = tuple(res[:6]), res[6], res[7]
            out_states.append(state)
            positions.append(res[8])
        previous = np.asarray(context[0], dtype=np.float32)[..., -1, :, :]
        out = self.arrays(out_states, positions, previous[None] if unbatched else previous)
        if unbatched:
            out = {k: v[0] for k, v in out.items()}
        if return_states:
            return out, out_states
        return out

    def _warm_up(self, states, tgt, B: int, target_index: int, kw: dict):
        """The LSTM state after reading context frames 1 .. C-2 (frame C-1 is the first step's)."""
        h, c = self.sampler.initial_hidden(B)
        observe = self.stepper.observe if self.backend == "compile" else self.step.observe
        for i in range(1, self.context_frames - 1):
            dt = torch.full((B,), float(target_index - i))
            h, c = observe(*states[i - 1], *tgt, dt, h, c, **kw)
        return h, c

    @torch.inference_mode()
    def start_loop(self, context, target, n_frames: int):
        """A :class:`~motion_transition.inference.realtime.BoundLoop` (ONNX backends only) at the start of
        a transition: context read, buffers bound. Call ``loop.step(n_frames + 1 - k)`` for
        frame ``k = 0 .. n_frames - 1`` (the argument is the number of frames from the current
        frame to the target); each returns the joint positions (B, J, 3) of the new frame, the
        frames of :meth:`generate` one by one. ``loop.state()`` gives the full state."""
        if self.onnx_path is None:
            raise ValueError(f"start_loop runs an exported step: use an ONNX backend, not {self.backend!r}")
        states, tgt, B, _ = self.prepare(context, target, n_frames)
        h, c = self._warm_up(states, tgt, B, self.context_frames + n_frames, {})
        loop = BoundLoop(self.onnx_path, batch=B, threads=self.threads)
        loop.start([t.numpy() for t in states[self.context_frames - 2]], [t.numpy() for t in tgt],
                   np.asarray(h), np.asarray(c))
        return loop

    @staticmethod
    def arrays(states, positions, previous_quats=None):
        """TransitionGenerator.states_to_arrays, with the positions already computed."""
        local = rot.sixd_to_matrix(torch.stack([s[2] for s in states], dim=1))
        hip = torch.stack([s[1] for s in states], dim=1)
        local = torch.cat((hip[:, :, None], local[:, :, 1:]), dim=2)
        quats = continue_signs(rot.matrix_to_quat(local), previous_quats)
        roots = torch.stack([s[0] for s in states], dim=1)
        return {"local_quats": quats.numpy(), "root_positions": roots.numpy(),
                "global_positions": torch.stack(positions, dim=1).numpy()}


def generate(sampler: TransitionSampler, context, target, n_frames: int, seed: int | None = None, backend: str = "auto"):
    """One-shot :meth:`FastGenerator.generate` (builds the stepper each call; keep a
    :class:`FastGenerator` to generate many)."""
    return FastGenerator(sampler, backend=backend).generate(context, target, n_frames, seed=seed)


