"""Reading the project's checkpoint files into models, safely.

A checkpoint is a ``torch.save`` dictionary that carries what rebuilds its model: ``kind``
("manifold" or "sampler"), the skeleton, the model configuration(s) and the weights; a
training checkpoint adds the optimiser, the step, the RNG states and its ``train_config``.
Everything in it is a tensor or a plain value (str, int, float, bool, None, list, tuple,
dict), so it loads with ``torch.load(weights_only=True)``: a pickle can name any Python
callable, and loading a file that names one runs it. A file that needs more than plain values
is refused, with the command that converts a file its owner trusts
(:mod:`motion_transition.checkpoint_convert`).

This module sits with the models, below training and inference: both load from here, so that
inference never imports the training loop.
"""

from __future__ import annotations

import dataclasses
import pickle
import typing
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


CONVERT_COMMAND = "python -m motion_transition.checkpoint_convert"


# The objects besides tensors and plain values that this project's older checkpoints held (the
# torch version; in training checkpoints, NumPy's RNG state): a file naming only these converts.
OLDER_FORMAT_GLOBALS = ("torch.torch_version.TorchVersion", "numpy.")


def _unsafe_global(err: Exception) -> str | None:
    """The global a weights-only load refused (``"torch.torch_version.TorchVersion"``,
    ``"posix.system"``), if that is why it failed."""
    for line in str(err).splitlines():
        if "GLOBAL " in line and ("Unsupported global" in line or "unsupported GLOBAL" in line):
            return line.split("GLOBAL ", 1)[1].split()[0]
    return None


def safe_load(path, map_location="cpu", what: str = "checkpoint"):
    """``torch.load(path, weights_only=True)``: tensors and plain values only, so that no code
    in the file runs. A file that names any other Python object raises :class:`CheckpointError`
    naming it (and, for an object this project's older files held, the command that converts
    the file); unreadable bytes raise it too."""
    path = Path(path)
    try:
        return torch.load(path, weights_only=True, map_location=map_location)
    except pickle.UnpicklingError as err:
        name = _unsafe_global(err)
        if name is None:
            raise CheckpointError(f"{path} cannot be read as a {what} ({_first_line(err)})") from None
        if name.startswith(OLDER_FORMAT_GLOBALS):
            raise CheckpointError(
                f"{path} holds a Python object ({name}), not only tensors and plain values; refused. It is in "
                f"this project's older format, which converts without running anything: "
                f"{CONVERT_COMMAND} {path}") from None
        raise CheckpointError(f"{path} names {name}, which no checkpoint of this project holds; refused "
                              f"(loading it would run that code)") from None
    except Exception as err:  # torch.load fails in many ways on truncated or foreign bytes
        raise CheckpointError(f"{path} cannot be read as a {what} ({type(err).__name__}: {_first_line(err)})") from None


def _first_line(err: Exception) -> str:
    return str(err).splitlines()[0][:120] if str(err) else "no detail"


def verify_release(path) -> None:
    """Check ``path`` against the ``SHA256SUMS`` beside it, when that file lists it: a released
    checkpoint that was altered (or swapped) raises :class:`CheckpointError`."""
    path = Path(path)
    sums = path.parent / SUMS_FILE
    if not sums.is_file():
        return
    for line in sums.read_text().splitlines():
        parts = line.split(maxsplit=1)
        if len(parts) == 2 and parts[1].lstrip("*") == path.name:
            digest = atomic.file_sha256(path)
            if digest != parts[0]:
                raise CheckpointError(f"{path} does not match its SHA-256 in {sums} ({digest[:12]}... against "
                                      f"{parts[0][:12]}...): the file was changed after its release; refused")
            return


def origin_sha256(path) -> str:
    """The SHA-256 of the checkpoint file ``path`` as it was first written: the file's own, or,
    for a file :mod:`motion_transition.checkpoint_convert` rewrote into the current format
    (the same weights in other bytes), the older file's, which it records. What names a model's
    weights in records computed from it (a sweep's input fingerprint)."""
    digest = atomic.file_sha256(path)
    try:
        ckpt = safe_load(path)
    except CheckpointError:  # not a checkpoint this project can read: its bytes are all it is
        return digest
    if isinstance(ckpt, dict) and isinstance(ckpt.get("converted_from_sha256"), str):
        return ckpt["converted_from_sha256"]
    return digest


def read_checkpoint(path, kind: str) -> dict:
    """The dictionary saved in the checkpoint file ``path``, on the CPU, checked to be a
    ``kind`` ("manifold" or "sampler") checkpoint with the keys loading needs, loaded with
    :func:`safe_load` after :func:`verify_release`.

    Raises :class:`CheckpointError` with one line naming the file for a missing path, a
    folder, an empty, truncated, foreign, altered or unsafe file, and a checkpoint of the
    other kind.
    """
    path = Path(path)
    if path.is_dir():
        raise CheckpointError(f"{path} is a folder, not a {kind} checkpoint file")
    if not path.exists():
        raise CheckpointError(f"{path} does not exist")
    if not path.is_file():
        raise CheckpointError(f"{path} is not a regular file, not a {kind} checkpoint")
    if path.stat().st_size == 0:
        raise CheckpointError(f"{path} is empty, not a {kind} checkpoint")
    verify_release(path)
    ckpt = safe_load(path, what=f"{kind} checkpoint")
    if not isinstance(ckpt, dict) or "kind" not in ckpt:
        raise CheckpointError(f"{path} is not a checkpoint of this project (no 'kind' entry)")
    if ckpt["kind"] != kind:
        raise CheckpointError(f"{path} is a {ckpt['kind']} checkpoint, not a {kind} checkpoint")
    missing = [key for key in REQUIRED_KEYS[kind] if key not in ckpt]
    if missing:
        raise CheckpointError(f"{path} lacks {', '.join(missing)}: not a complete {kind} checkpoint")
    return ckpt


def _field_types(cls) -> dict:
    return typing.get_type_hints(cls)


def _check_value(path, section: str, name: str, value, expected):
    """A stored config value of the type its dataclass field declares (an int where a float is
    declared is a float; a bool is never an int), or :class:`CheckpointError` naming the field."""
    if expected is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if expected is tuple and isinstance(value, (list, tuple)):
        return tuple(value)
    if expected is int and isinstance(value, bool) or not isinstance(value, expected):
        wanted = getattr(expected, "__name__", str(expected))
        raise CheckpointError(f"{path}: {section}.{name} is {value!r} ({type(value).__name__}), "
                              f"not a {wanted}; the checkpoint's config was edited or is damaged")
    return value


def config_from(cls, stored: dict, path="checkpoint", section: str = "model_config"):
    """A config dataclass from its stored dict, each value checked against its field's type;
    keys it no longer has are dropped and lists become tuples (JSON has no tuples)."""
    if not isinstance(stored, dict):
        raise CheckpointError(f"{path}: {section} is a {type(stored).__name__}, not a dictionary")
    types = _field_types(cls)
    known = {f.name for f in dataclasses.fields(cls)}
    values = {k: _check_value(path, section, k, v, types[k]) for k, v in stored.items() if k in known}
    return cls(**values)


def load_weights(path, module: torch.nn.Module, state: dict, section: str, ignore_prefix: str = "") -> None:
    """``module.load_state_dict(state)`` strictly (``ignore_prefix``: keys loaded apart, such as a
    sampler's frozen manifold), every tensor finite; :class:`CheckpointError` names what is
    missing, unexpected, of the wrong shape or not finite."""
    if not isinstance(state, dict) or not all(torch.is_tensor(v) for v in state.values()):
        raise CheckpointError(f"{path}: {section} is not a dictionary of tensors")
    expected = {k: v for k, v in module.state_dict().items() if not (ignore_prefix and k.startswith(ignore_prefix))}
    missing = sorted(expected.keys() - state.keys())
    unexpected = sorted(state.keys() - expected.keys())
    if missing or unexpected:
        problems = []
        if missing:
            problems.append(f"missing {_key_summary(missing)}")
        if unexpected:
            problems.append(f"unexpected {_key_summary(unexpected)}")
        raise CheckpointError(f"{path}: {section} does not match its model ({'; '.join(problems)})")
    for key, tensor in state.items():
        if tuple(tensor.shape) != tuple(expected[key].shape):
            raise CheckpointError(f"{path}: {section}.{key} has shape {tuple(tensor.shape)}, the model built from the "
                                  f"checkpoint's config wants {tuple(expected[key].shape)}; was its config edited?")
        if tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
            bad = int((~torch.isfinite(tensor)).sum())
            raise CheckpointError(f"{path}: {section}.{key} holds {bad} non-finite values (NaN or inf); refused")
    module.load_state_dict(state, strict=not ignore_prefix)


def _key_summary(keys: list[str], shown: int = 4) -> str:
    """``lstm.* (8 tensors), out.weight``: keys grouped by their first name."""
    groups: dict[str, list[str]] = {}
    for key in keys:
        groups.setdefault(key.split(".")[0], []).append(key)
    parts = [f"{g}.* ({len(v)} tensors)" if len(v) > 1 else v[0] for g, v in groups.items()]
    more = f", {len(parts) - shown} more" if len(parts) > shown else ""
    return ", ".join(parts[:shown]) + more


def _skeleton_from(path, stored) -> Skeleton:
    try:
        return Skeleton.from_dict(stored)
    except Exception as err:  # a hand-edited skeleton fails in from_dict's own checks
        raise CheckpointError(f"{path}: its skeleton cannot be rebuilt ({type(err).__name__}: {_first_line(err)})") from None


def load_manifold(path) -> MotionManifold:
    """The manifold of a manifold checkpoint (training or release), in eval mode on the CPU."""
    ckpt = read_checkpoint(path, "manifold")
    model = MotionManifold(_skeleton_from(path, ckpt["skeleton"]), config_from(ManifoldConfig, ckpt["model_config"], path))
    load_weights(path, model, ckpt["model"], "model")
    model.eval()
    return model


def load_sampler(path) -> TransitionSampler:
    """The sampler of a sampler checkpoint with its frozen manifold, in eval mode on the CPU."""
    ckpt = read_checkpoint(path, "sampler")
    skeleton = _skeleton_from(path, ckpt["skeleton"])
    manifold = MotionManifold(skeleton, config_from(ManifoldConfig, ckpt["manifold_config"], path, "manifold_config"))
    load_weights(path, manifold, ckpt["manifold"], "manifold")
    model = TransitionSampler(skeleton, manifold, config_from(SamplerConfig, ckpt["model_config"], path))
    # The sampler's own weights; its state also lists the frozen manifold's, loaded above.
    load_weights(path, model, ckpt["model"], "model", ignore_prefix="manifold.")
    model.eval()
    return model
