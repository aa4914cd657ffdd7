"""Atomic writes: a file is either its old self or complete, never half-written.

Each writer writes a temporary file in the destination's folder and renames it over the
destination (``os.replace`` is atomic on one file system).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _replace_with(path, write):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    os.close(fd)
    try:
        write(tmp)
        # mkstemp makes the file 0600; a written file gets the mode any new file would get.
        os.chmod(tmp, 0o666 & ~_current_umask())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def write_with(path, write) -> None:
    """``write(tmp)`` writes the file at the temporary path ``tmp``; it then replaces ``path``."""
    _replace_with(path, write)


def torch_save(obj, path) -> None:
    import torch

    _replace_with(path, lambda tmp: torch.save(obj, tmp))


def write_text(path, text: str) -> None:
    _replace_with(path, lambda tmp: Path(tmp).write_text(text))
