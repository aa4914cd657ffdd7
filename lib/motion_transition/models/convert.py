"""Converting an older checkpoint (``python -m motion_transition.checkpoint_convert OLD.pt
[--out NEW.pt]``, whose entry point calls :func:`main`): rewrite a checkpoint
that an older version of this project saved into the current format, which holds only tensors
and plain values (:mod:`motion_transition.models.checkpoints`).

Older files held three kinds of Python object besides those: the torch version as
``torch.torch_version.TorchVersion`` (a ``str`` subclass), and in training checkpoints NumPy's
RNG state as an ``ndarray``. This command loads with ``weights_only=True`` too, allowing only
those classes, so a file that names anything else (``os.system``, say) is refused here as well:
converting never runs a file's code. Without ``--out`` the file is replaced (atomically); a
released file's ``SHA256SUMS`` entry is updated when the file is listed there.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from motion_transition.models import checkpoints
from motion_transition.util import atomic


def _older_format_classes() -> list:
    """The classes older checkpoints of this project hold, which construct data and call nothing
    else: a weights-only load may build them."""
    from torch.torch_version import TorchVersion

    multiarray = getattr(np, "_core", np.core).multiarray
    return [TorchVersion, multiarray._reconstruct, np.ndarray, np.dtype, type(np.dtype(np.uint32)),
            type(np.dtype(np.int64))]


def _plain(value):
    """``value`` with the older objects replaced by tensors and plain values."""
    from torch.torch_version import TorchVersion

    if isinstance(value, TorchVersion):
        return str(value)
    if isinstance(value, np.ndarray):
        return torch.from_numpy(np.ascontiguousarray(value))
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)) and not torch.is_tensor(value):
        return type(value)(_plain(v) for v in value)
    return value


def convert(ckpt: dict, source_sha256: str | None = None) -> dict:
    """The current format of a checkpoint dictionary an older version saved; ``source_sha256``
    (the older file's SHA-256) is kept as ``converted_from_sha256``, so that what was computed
    from the older file (a sweep's record of its manifold) still names these same weights
    (:func:`motion_transition.models.checkpoints.origin_sha256`)."""
    rng = ckpt.get("rng")
    converted = _plain({k: v for k, v in ckpt.items() if k != "rng"})
    if source_sha256 and "converted_from_sha256" not in converted:
        converted["converted_from_sha256"] = source_sha256
    if isinstance(rng, dict):
        rng = dict(rng)
        state = rng.get("numpy")
        if isinstance(state, tuple):  # (name, keys, position, has_gauss, cached_gaussian)
            name, keys, position, has_gauss, cached = state
            rng["numpy"] = {"name": name, "keys": torch.from_numpy(np.asarray(keys).astype(np.int64)),
                            "position": int(position), "has_gauss": int(has_gauss), "cached_gaussian": float(cached)}
        converted["rng"] = _plain(rng)
    return converted


def load_older(path) -> dict:
    """A checkpoint in the older format, loaded without running code (see the module's text):
    a file that names anything else is refused by the same weights-only load."""
    path = Path(path)
    try:
        with torch.serialization.safe_globals(_older_format_classes()):
            return checkpoints.safe_load(path)
    except checkpoints.CheckpointError as err:
        raise checkpoints.CheckpointError(f"{err}; not converted") from None


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m motion_transition.checkpoint_convert",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoint", help="a checkpoint an older version of the project saved")
    parser.add_argument("--out", help="where to write the converted file (default: replace CHECKPOINT)")
    args = parser.parse_args(argv)
    source = Path(args.checkpoint)
    out = Path(args.out) if args.out else source
    try:
        if not source.is_file():
            raise checkpoints.CheckpointError(f"{source} is not a regular file")
        atomic.writable_destination(out)
        ckpt = load_older(source)
        if not isinstance(ckpt, dict) or "kind" not in ckpt:
            raise checkpoints.CheckpointError(f"{source} is not a checkpoint of this project (no 'kind' entry)")
        atomic.torch_save(convert(ckpt, atomic.file_sha256(source)), out)
        checkpoints.safe_load(out)  # the converted file loads the safe way
        sums = out.parent / checkpoints.SUMS_FILE
        if sums.is_file() and any(line.split(maxsplit=1)[-1].lstrip("*") == out.name
                                  for line in sums.read_text().splitlines() if line.strip()):
            digest = checkpoints.record_release(out)
            print(f"{sums}: {out.name} is now {digest}")
    except (checkpoints.CheckpointError, atomic.DestinationError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"converted {source} -> {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
