"""Reading the project's checkpoint files into models.

A checkpoint is a ``torch.save`` dictionary that carries what rebuilds its model: ``kind``
("manifold" or "sampler"), the skeleton, the model configuration(s) and the weights; a
training checkpoint adds the optimiser, the step, the RNG states and its ``train_config``.
This module sits with the models, below training and inference: both load from here, so that
inference never imports the training loop.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import torch

from motion_transition.data.skeleton import Skeleton
from motion_transition.models.model import ManifoldConfig, MotionManifold, SamplerConfig, TransitionSampler
from motion_transition.util import atomic

# What each kind must hold to be loaded.
REQUIRED_KEYS = {"manifold": ("skeleton", "model_config", "model"),
                 "sampler": ("skeleton", "manifold_config", "manifold", "model_config", "model")}


class CheckpointError(ValueError):
    """A checkpoint file that cannot be loaded; the message names the file and the reason."""


SUMS_FILE = "SHA256SUMS"


def record_release(path) -> str:
    """Enter the file ``path`` with its SHA-256 in ``SHA256SUMS`` beside it (the format
    ``sha256sum -c`` checks), replacing an older entry of the same name; returns the digest."""
    path = Path(path)
    digest = atomic.file_sha256(path)
    sums = path.parent / SUMS_FILE
    entries = {}
    if sums.exists():
        for line in sums.read_text().splitlines():
            if line.strip():
                old_digest, name = line.split(maxsplit=1)
                entries[name.lstrip("*")] = old_digest
    entries[path.name] = digest
    atomic.write_text(sums, "".join(f"{entries[name]}  {name}\n" for name in sorted(entries)))
    return digest


def read_checkpoint(path, kind: str) -> dict:
    """The dictionary saved in the checkpoint file ``path``, on the CPU, checked to be a
    ``kind`` ("manifold" or "sampler") checkpoint with the keys loading needs.

    Raises :class:`CheckpointError` with one line naming the file for a missing path, a
    folder, an empty, truncated or foreign file, and a checkpoint of the other kind.
    """
    path = Path(path)
    if path.is_dir():
        raise CheckpointError(f"{path} is a folder, not a {kind} checkpoint file")
    if not path.exists():
        raise CheckpointError(f"{path} does not exist")
    if path.stat().st_size == 0:
        raise CheckpointError(f"{path} is empty, not a {kind} checkpoint")
    try:
        ckpt = torch.load(path, weights_only=False, map_location="cpu")
    except Exception as err:  # torch.load fails in many ways on truncated or foreign bytes
        detail = str(err).splitlines()[0][:120] if str(err) else "no detail"
        raise CheckpointError(f"{path} cannot be read as a checkpoint ({type(err).__name__}: {detail})") from None
    if not isinstance(ckpt, dict) or "kind" not in ckpt:
        raise CheckpointError(f"{path} is not a checkpoint of this project (no 'kind' entry)")
    if ckpt["kind"] != kind:
        raise CheckpointError(f"{path} is a {ckpt['kind']} checkpoint, not a {kind} checkpoint")
    missing = [key for key in REQUIRED_KEYS[kind] if key not in ckpt]
    if missing:
        raise CheckpointError(f"{path} lacks {', '.join(missing)}: not a complete {kind} checkpoint")
    return ckpt


def config_from(cls, stored: dict):
    """A config dataclass from its stored dict; keys it no longer has are dropped and lists
    become tuples (JSON has no tuples)."""
    known = {f.name for f in dataclasses.fields(cls)}
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in stored.items() if k in known})


def load_manifold(path) -> MotionManifold:
    """The manifold of a manifold checkpoint (training or release), in eval mode on the CPU."""
    ckpt = read_checkpoint(path, "manifold")
    model = MotionManifold(Skeleton.from_dict(ckpt["skeleton"]), config_from(ManifoldConfig, ckpt["model_config"]))
    model.load_state_dict(ckpt["model"])
    model.eval()
    return model


def load_sampler(path) -> TransitionSampler:
    """The sampler of a sampler checkpoint with its frozen manifold, in eval mode on the CPU."""
    ckpt = read_checkpoint(path, "sampler")
    skeleton = Skeleton.from_dict(ckpt["skeleton"])
    manifold = MotionManifold(skeleton, config_from(ManifoldConfig, ckpt["manifold_config"]))
    manifold.load_state_dict(ckpt["manifold"])
    model = TransitionSampler(skeleton, manifold, config_from(SamplerConfig, ckpt["model_config"]))
    # strict=False: the sampler's state holds the frozen manifold's weights too, loaded above.
    model.load_state_dict(ckpt["model"], strict=False)
    model.eval()
    return model
