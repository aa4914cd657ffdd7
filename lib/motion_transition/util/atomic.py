"""Atomic writes (a file is either its old self or complete, never half-written) and the one
file hash of the project (SHA-256, what releases and caches record).

Each writer writes a temporary file in the destination's folder and renames it over the
destination (``os.replace`` is atomic on one file system). A rename replaces whatever has the
name, so a writer first checks what is there (:func:`writable_destination`): a regular file
or a new name is replaced; a symlink is followed, and the file it points to is replaced (the
link stays a link); a folder, a device, a FIFO or a socket is refused, never replaced.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import stat
import tempfile
from pathlib import Path


class DestinationError(ValueError):
    """A path that a writer must not or cannot write; the message names it and why."""


def current_umask() -> int:
    """The process umask (reading it means setting it; it is set straight back)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _follow_link(path: Path) -> Path:
    """Where a symlink at ``path`` leads (a dangling link: the file it would create)."""
    try:
        return path.resolve(strict=False)
    except (RuntimeError, OSError):  # Python 3.11 raises RuntimeError on a loop, later ones OSError
        raise DestinationError(f"cannot write {path}: it is a symlink loop") from None


def creation_problem(folder) -> str | None:
    """Why a new file cannot be made in the existing ``folder``, or ``None``: found by making
    (and removing) one, as a writer will. Permission bits alone would not do: root passes them,
    yet cannot write on a read-only mount, in an immutable folder or in ``/proc``."""
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".write-check-", suffix=".tmp")
    except OSError as err:
        return err.strerror or str(err)
    os.close(fd)
    os.remove(probe)
    return None


def _existing_ancestor(path: Path) -> Path:
    for place in path.parents:
        if os.path.lexists(place):
            return place
    return Path(".")


def writable_destination(path) -> Path:
    """The file that an atomic write to ``path`` replaces: ``path`` itself, or the target of a
    symlink at ``path``. Raises :class:`DestinationError`, naming ``path``, for a folder, a
    special file (device, FIFO, socket), a symlink loop, a place inside something that is not a
    folder, or a folder this process cannot write; call it before the work whose result is
    written, so that a bad destination costs nothing."""
    path = Path(path)
    target = _follow_link(path) if path.is_symlink() else path
    try:
        info = os.stat(target)
    except FileNotFoundError:
        info = None
    except NotADirectoryError:
        info = None  # a parent is a file: said below
    except OSError as err:
        raise DestinationError(f"cannot write {path}: {err.strerror}") from None
    if info is not None:
        if stat.S_ISDIR(info.st_mode):
            raise DestinationError(f"cannot write {path}: it is a folder")
        if not stat.S_ISREG(info.st_mode):
            raise DestinationError(f"cannot write {path}: it is a special file (a FIFO, device or socket), "
                                   f"which a write must not replace; name a regular file")
    ancestor = _existing_ancestor(target)
    if not ancestor.is_dir():
        raise DestinationError(f"cannot write {path}: {ancestor} is not a folder")
    problem = creation_problem(ancestor)
    if problem:
        raise DestinationError(f"cannot write {path}: the folder {ancestor} cannot be written ({problem})")
    return target


def _replace_with(path, write):
    target = writable_destination(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=target.name + ".", suffix=".tmp")
    except OSError as err:  # an immutable or read-only folder that os.access (as root) let through
        raise DestinationError(f"cannot write {path}: {err.strerror or err}") from None
    os.close(fd)
    try:
        write(tmp)
        # mkstemp makes the file 0600; a written file gets the mode any new file would get.
        os.chmod(tmp, 0o666 & ~current_umask())
        try:
            # Checked again at the last moment: the name may have become a FIFO or a folder
            # while the file was written.
            writable_destination(path)
            os.replace(tmp, target)
        except OSError as err:
            raise DestinationError(f"cannot write {path}: {err.strerror or err}") from None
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
    one file system, so that the folder, whenever it is there, is a whole one: the old or the
    new, never a mixture (a reader looking between the two renames finds none).

    Swappers of one folder take turns: the renames happen under :func:`exclusive` on
    :func:`swap_lock_path`, and each moves the folder it displaces into a scratch folder of its
    own (``.NAME.*.swap.tmp`` beside it), so two processes publishing one folder at once both
    succeed, the later one's folder staying. A ``staging`` on another file system is copied
    beside ``published`` first; ``staging`` is gone once the swap is done. When the second
    rename fails, the old folder is put back and the error raised.
    """
    staging, published = Path(staging), Path(published)
    published.parent.mkdir(parents=True, exist_ok=True)
    scratch = Path(tempfile.mkdtemp(dir=published.parent, prefix=f".{published.name}.", suffix=".swap.tmp"))
    try:
        incoming = _on_the_file_system_of(staging, published.parent, scratch / "incoming")
        displaced = scratch / "displaced"
        with exclusive(swap_lock_path(published)):
            had_one = os.path.lexists(published)
            if had_one:
                os.replace(published, displaced)
            try:
                os.replace(incoming, published)
            except OSError:
                if had_one:
                    os.replace(displaced, published)  # the old folder back, as it was
                raise
        if incoming != staging:
            shutil.rmtree(staging)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)  # outside the lock: the next swapper need not wait


def swap_lock_path(published) -> Path:
    """The lock file that :func:`swap_in_folder` holds while it swaps ``published``: a hidden
    sibling, named ``*.tmp`` so that git ignores it in a committed reports folder. It stays
    after the swap (removing a lock file that another process may be waiting on would let a
    third take a lock of its own)."""
    published = Path(published)
    return published.with_name(f".{published.name}.swap-lock.tmp")


def _on_the_file_system_of(folder: Path, place: Path, copy: Path) -> Path:
    """``folder`` itself when it is on the file system of ``place`` (so a rename can move it
    there), else its copy at ``copy`` (which must be on that file system)."""
    if os.stat(folder).st_dev == os.stat(place).st_dev:
        return folder
    shutil.copytree(folder, copy, symlinks=True)
    return copy
