"""Checking the paths a command line is given before it does any work, so that a destination
that cannot be written is refused in one line naming it, not by a traceback about a temporary
file once all the compute is done.

Each check raises :class:`PathProblem` (a ``ValueError``), its message starting with the
option and the path: ``"--out results/a.bvh: results is a file, not a folder"``.
"""

from __future__ import annotations

import errno
import os
from pathlib import Path

from motion_transition.util import atomic
from motion_transition.util.atomic import creation_problem


class PathProblem(ValueError):
    """A path given on the command line that cannot serve; the message names the option and the path."""


def is_symlink_loop(path) -> bool:
    """Whether following ``path`` (or a link on the way to it) leads round in a circle."""
    try:
        os.stat(path)
    except OSError as err:
        return err.errno == errno.ELOOP
    return False


def check_folder_option(path, option: str) -> None:
    """Refuse a folder option (``--build-dir``, ``--reports-dir``) that is a symbolic link loop,
    or a path that exists and is not a folder, in one line naming the option."""
    if is_symlink_loop(path):
        raise PathProblem(f"{option} {path} is a symbolic link loop (following it leads back to itself)")
    if os.path.lexists(path) and not os.path.isdir(path):
        raise PathProblem(f"{option} {path} is not a folder")


def check_folder_options(folders: dict) -> None:
    """:func:`check_folder_option` for each ``{option: path}`` given (None: not given)."""
    for option, folder in folders.items():
        if folder is not None:
            check_folder_option(folder, option)


def check_input(path, option: str) -> None:
    """Refuse an input that is a symbolic link loop (the readers name the other problems:
    a missing file, a folder, bytes they cannot parse)."""
    if is_symlink_loop(path):
        raise PathProblem(f"{option} {path} is a symbolic link loop (following it leads back to itself)")


def _nearest_existing(path: Path) -> Path:
    """``path`` or its nearest ancestor that exists (as a link, a file or a folder)."""
    for place in (path, *path.parents):
        if os.path.lexists(place):
            return place
    return Path(".")


def check_output_folder(folder, option: str, shown=None, create: bool = False) -> None:
    """Refuse a folder that cannot receive a new file: one that is a file or a link loop, one
    inside a file, one this process may not write in, or (unless ``create``: a writer that
    makes missing folders) one that does not exist. ``shown`` is the path the message names
    (the destination file), the folder by default."""
    folder = Path(folder)
    shown = folder if shown is None else shown
    if is_symlink_loop(folder):
        raise PathProblem(f"{option} {shown}: the folder {folder} is a symbolic link loop")
    if folder.is_dir():
        problem = creation_problem(folder)
        if problem:
            raise PathProblem(f"{option} {shown}: cannot write in the folder {folder} ({problem})")
        return
    place = _nearest_existing(folder)
    if not place.is_dir():
        what = "a symbolic link loop" if is_symlink_loop(place) else "a file, not a folder"
        raise PathProblem(f"{option} {shown}: {place} is {what}")
    if not create:
        raise PathProblem(f"{option} {shown}: the folder {folder} does not exist")
    if not os.access(place, os.W_OK | os.X_OK):
        raise PathProblem(f"{option} {shown}: the folder {folder} cannot be made, {place} is not writable")


def check_output_file(path, option: str, example_name: str, create_folders: bool = False) -> None:
    """Refuse a destination file that the atomic writers would refuse
    (:func:`motion_transition.util.atomic.writable_destination`: a folder, a symbolic link
    loop, a special file such as a FIFO or a device, a place inside a file or in a folder that
    cannot be written), or whose folder is missing (unless ``create_folders``), naming
    ``option``. A symlink is followed, as the writers follow it."""
    path = Path(path)
    if is_symlink_loop(path):
        raise PathProblem(f"{option} {path} is a symbolic link loop (following it leads back to itself)")
    if path.is_dir():
        raise PathProblem(f"{option} {path} is a folder; give a file name such as {path / example_name}")
    target = Path(os.path.realpath(path)) if path.is_symlink() else path
    check_output_folder(target.parent, option, shown=path, create=create_folders)
    try:
        atomic.writable_destination(path)  # what is left: a special file, where the folder is fine
    except atomic.DestinationError as err:
        reason = str(err).split(": ", 1)[-1]
        raise PathProblem(f"{option} {path} is not a regular file ({reason})" if "special file" in reason
                          else f"{option} {path}: {reason}") from None


def same_file(a, b) -> bool:
    """Whether ``a`` and ``b`` name one file (through links too); compared by path where one
    of them does not exist."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.realpath(a) == os.path.realpath(b)
