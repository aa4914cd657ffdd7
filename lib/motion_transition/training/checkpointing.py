"""A trainer's checkpoints: what one holds (tensors and plain values only, so that it loads
with ``torch.load(weights_only=True)``), writing it atomically, resuming from it exactly, and
exporting the inference weights of a release. :class:`~motion_transition.training.trainer.Trainer`
takes these methods from :class:`CheckpointMixin`."""

from __future__ import annotations

import dataclasses
import json
import random
from pathlib import Path

import numpy as np
import torch

from motion_transition.models import checkpoints
from motion_transition.models.checkpoints import record_release
from motion_transition.training.config import TrainingError
from motion_transition.util import atomic


def numpy_rng_state() -> dict:
    """NumPy's global RNG state as plain values and a tensor (its own tuple holds an ndarray,
    which a weights-only load refuses)."""
    name, keys, position, has_gauss, cached_gaussian = np.random.get_state()
    return {"name": name, "keys": torch.from_numpy(keys.astype(np.int64)), "position": int(position),
            "has_gauss": int(has_gauss), "cached_gaussian": float(cached_gaussian)}


def set_numpy_rng_state(state: dict) -> None:
    """The inverse of :func:`numpy_rng_state`."""
    keys = state["keys"].cpu().numpy().astype(np.uint32)
    np.random.set_state((state["name"], keys, state["position"], state["has_gauss"], state["cached_gaussian"]))


class CheckpointMixin:
    """The checkpoint methods of the trainer (which provides the model, optimiser, generator,
    step, stage, elapsed time, loss scales and paths they read)."""

    def state_dict(self, inference_only: bool = False) -> dict:
        model_state = {k: v for k, v in self.model.state_dict().items()
                       if not (self.config.kind == "sampler" and k.startswith("manifold."))}
        ckpt = {
            "kind": self.config.kind,
            "precision": self.precision,
            "train_config": dataclasses.asdict(self.config),
            "model_config": dataclasses.asdict(self.model.cfg),
            "skeleton": self.skeleton.to_dict(),
            "dataset": self.data.name,
            "step": self.step,
            "stage": self.stage,
            "elapsed_seconds": self.elapsed,
            "loss_scales": self.loss_scales,
            "model": model_state,
            "torch_version": str(torch.__version__),  # a plain str: TorchVersion is a class to unpickle
        }
        if getattr(self, "finetune", None):   # what a fine-tune started from (training/finetune.py)
            ckpt["init"] = self.finetune.record
        if self.config.kind == "sampler":
            ckpt["manifold"] = self.model.manifold.state_dict()
            ckpt["manifold_config"] = dataclasses.asdict(self.model.manifold.cfg)
        if not inference_only:
            ckpt["optimizer"] = self.optimizer.state_dict()
            ckpt["rng"] = {"torch": torch.get_rng_state(), "generator": self.generator.get_state(),
                           "numpy": numpy_rng_state(), "python": random.getstate()}
        return ckpt

    def save_checkpoint(self):
        if self.is_main:
            atomic.torch_save(self.state_dict(), self.checkpoint_path)
        self._barrier()

    # Fields that may change between a run and its resumption without changing what is trained.
    # A run may move between machines (device, threads) and in or out of compilation (the same
    # operations, fused), but not between precisions: that changes what is computed.
    BOOKKEEPING = {"run_dir", "data_path", "max_minutes", "stop_at_step", "checkpoint_every", "log_every", "threads",
                   "progress", "iterations", "manifold_checkpoint", "device", "compile_step"}
    # The manifold's settings that only stage 2 reads: a checkpoint still in stage 1 may be
    # resumed with others, so that two stage-2 recipes can share one stage 1.
    STAGE2_ONLY = {"stage2_iterations", "stage2_lr", "warmup_epochs"}

    def load_checkpoint(self):
        try:
            ckpt = checkpoints.safe_load(self.checkpoint_path, map_location=self.device, what="training checkpoint")
        except checkpoints.CheckpointError as err:
            raise TrainingError(str(err)) from None
        self._take_weights(ckpt, self.checkpoint_path)
        self.optimizer.load_state_dict(ckpt["optimizer"])
        self.step, self.stage, self.elapsed = ckpt["step"], ckpt["stage"], ckpt["elapsed_seconds"]
        self.loss_scales = ckpt["loss_scales"]
        torch.set_rng_state(ckpt["rng"]["torch"].cpu())
        self.generator.set_state(ckpt["rng"]["generator"].cpu())
        set_numpy_rng_state(ckpt["rng"]["numpy"])
        random.setstate(ckpt["rng"]["python"])
        if self.is_main:
            self._truncate_log(self.step)

    def restore_release(self, release_path, log_csv) -> dict:
        """Take a finished run back from what the repository keeps of it, without training: the
        weights, step, stage, training time and loss scales of its release ``release_path`` (made
        by :meth:`export` from a run of these same settings, which is checked as a resume is), and
        its training log ``log_csv`` (the copy a report committed), written as this run's log. So a
        report can be rendered again with no run folder. The run folder gets the log only; a
        later :meth:`run` starts from scratch, never from a release (it has no optimiser state)."""
        release_path, log_csv = Path(release_path), Path(log_csv)
        try:
            ckpt = checkpoints.safe_load(release_path, map_location=self.device, what="release")
        except checkpoints.CheckpointError as err:
            raise TrainingError(str(err)) from None
        self._take_weights(ckpt, release_path)
        if not log_csv.is_file():
            raise TrainingError(f"{log_csv}: the committed training log of {release_path} is missing")
        raw = log_csv.read_bytes()  # written back byte for byte (the trainer's log ends its lines with CRLF)
        header, *rows = raw.decode("utf-8").splitlines()
        if "step" not in header.split(",") or not rows:
            raise TrainingError(f"{log_csv}: not a training log (no 'step' column, or no rows)")
        last = int(float(rows[-1].split(",")[header.split(",").index("step")]))
        if last > ckpt["step"]:
            raise TrainingError(f"{log_csv}: logs step {last}, past its release's step {ckpt['step']}: "
                                f"not the log of {release_path}")
        self.step, self.stage, self.elapsed = ckpt["step"], ckpt["stage"], ckpt["elapsed_seconds"]
        self.loss_scales = ckpt["loss_scales"]
        if self.is_main:
            atomic.write_bytes(self.log_path, raw)
        return {"restored_from": str(release_path), "step": self.step, "finished": self.step >= self.total_iterations,
                "elapsed_seconds": self.elapsed, "release_sha256": atomic.file_sha256(release_path)}

    def _take_weights(self, ckpt: dict, source: Path):
        """Load ``ckpt``'s weights into the model after checking it is of this run's kind and
        settings (those that may differ without changing what is trained aside)."""
        if ckpt["kind"] != self.config.kind:
            raise TrainingError(f"{source}: a {ckpt['kind']} checkpoint, not a {self.config.kind} one")
        current = json.loads(json.dumps(dataclasses.asdict(self.config)))
        stored = json.loads(json.dumps(ckpt["train_config"]))
        # Model settings compare with their defaults filled in: {} and the defaults are the same run.
        current["model"] = json.loads(json.dumps(dataclasses.asdict(self.config.model_config())))
        stored["model"] = json.loads(json.dumps(ckpt["model_config"]))
        # A model setting since removed (read by nothing) is not a difference either.
        stored["model"] = {k: v for k, v in stored["model"].items() if k in current["model"]}
        # A model setting added since, left at its default, is the model the checkpoint has.
        defaults = json.loads(json.dumps(dataclasses.asdict(type(self.config.model_config())())))
        stored["model"].update({k: v for k, v in current["model"].items()
                                if k not in stored["model"] and v == defaults.get(k)})
        # A field the checkpoint does not know was added later, at its default: not a difference.
        ignored = set(self.BOOKKEEPING)
        if ckpt["kind"] == "manifold" and ckpt["step"] <= stored.get("stage1_iterations", 0):
            ignored |= self.STAGE2_ONLY   # not yet used: stage 2 may start from here with other settings
        differ = sorted(k for k in current if k not in ignored and k in stored and current[k] != stored[k])
        if differ:
            raise TrainingError(f"{source} was trained with other settings ({', '.join(differ)}); "
                                f"use another run_dir or the same settings")
        try:
            if "manifold" in ckpt:
                checkpoints.load_weights(source, self.model.manifold, ckpt["manifold"], "manifold")
            checkpoints.load_weights(source, self.model, ckpt["model"], "model",
                                     ignore_prefix="manifold." if self.config.kind == "sampler" else "")
        except checkpoints.CheckpointError as err:
            raise TrainingError(str(err)) from None

    def export(self, path, inference_only: bool = True) -> str:
        """Write a release checkpoint (weights, configs, statistics; no optimiser), enter it in
        the ``SHA256SUMS`` beside it, and return its SHA-256."""
        state = self.state_dict(inference_only=inference_only)
        if self.device.type != "cpu":
            state = _to_cpu(state)
        atomic.torch_save(state, Path(path))
        return record_release(path)


def _to_cpu(obj):
    if torch.is_tensor(obj):
        return obj.cpu()
    if isinstance(obj, dict):
        return {k: _to_cpu(v) for k, v in obj.items()}
    return obj
