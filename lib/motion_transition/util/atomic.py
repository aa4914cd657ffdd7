"""Atomic writes (a file is either its old self or complete, never half-written) and the one
file hash of the project (SHA-256, what releases and caches record).

Each writer writes a temporary file in the destination's folder and renames it over the
destination (``os.replace`` is atomic on one file system).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import tempfile
from pathlib import Path


def current_umask() -> int:
    """The process umask (reading it means setting it; it is set straight back)."""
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
        os.chmod(tmp, 0o666 & ~current_umask())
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
    _replace_with(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))


def write_bytes(path, data: bytes) -> None:
    _replace_with(path, lambda tmp: Path(tmp).write_bytes(data))


def file_sha256(path) -> str:
    """The SHA-256 of a file's bytes, as hex (what a release lists beside its checkpoint)."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


class LockHeld(RuntimeError):
    """:func:`exclusive` with ``wait=False`` found the lock held by another process."""


@contextlib.contextmanager
def exclusive(lock_path, wait: bool = True):
    """Hold an exclusive lock on ``lock_path`` (created when missing) for the ``with`` block, so
    that processes building the same file take turns: the second finds the first's result.
    With ``wait=False`` a lock another process holds raises :class:`LockHeld` at once.

    An advisory ``flock``: it is released when the holder exits or is killed. Where the
    platform has no ``fcntl`` (Windows) the block runs unlocked.
    """
    lock_path = Path(lock_path)
    lock_path.parent.mkdir(parents=True, exist_ok=True)
    try:
        import fcntl
    except ImportError:
        fcntl = None
    with open(lock_path, "a") as handle:
        if fcntl is not None:
            try:
                fcntl.flock(handle.fileno(), fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
            except BlockingIOError:
                raise LockHeld(f"{lock_path} is held by another process") from None
        try:
            yield
        finally:
            if fcntl is not None:
                fcntl.flock(handle.fileno(), fcntl.LOCK_UN)


def remove_stranded(path) -> list[Path]:
    """Delete the temporary files that a killed writer of ``path`` left beside it (this
    module's ``NAME.*.tmp``) and return them. Call it only while no other process writes
    ``path``, that is inside :func:`exclusive`."""
    path = Path(path)
    if not path.parent.is_dir():
        return []
    stranded = sorted(path.parent.glob(f"{path.name}.*.tmp"))
    for tmp in stranded:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
    return stranded


def swap_in_folder(staging, published) -> None:
    """Replace the folder ``published`` by the complete folder ``staging`` with two renames on
    one file system, so a reader finds the old folder or the new one, never a mixture."""
    staging, published = Path(staging), Path(published)
    published.parent.mkdir(parents=True, exist_ok=True)
    old = published.with_name(published.name + ".replaced")
    if old.exists():
        shutil.rmtree(old)
    if published.exists():
        os.replace(published, old)
    shutil.move(str(staging), str(published))
    if old.exists():
        shutil.rmtree(old)
