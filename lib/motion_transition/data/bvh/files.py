"""Reading BVH files: from bytes, text or a path, and every BVH file of a folder or a zip
(:class:`BVHSource`, listed without reading them)."""

from __future__ import annotations

import errno
import json
import os
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

from motion_transition.data.bvh.format import BVH, fail
from motion_transition.data.bvh.header import HeaderError, parse_skeleton
from motion_transition.data.bvh.motion import (MOTION_LINE, line_number, parse_frame_header, parse_motion,
                                               read_header_line)
from motion_transition.util.paths import is_symlink_loop


def read_bvh_bytes(data: bytes, source: str = "<memory>") -> BVH:
    """Parse the bytes of a BVH file (UTF-8 or ASCII); ``source`` names it in errors."""
    if not data.strip():
        raise fail(source, "empty file")
    motion_line = MOTION_LINE.search(data)
    if motion_line is None:
        # Check the start first: a file that is not BVH at all should say so.
        bom = 3 if data.startswith(b"\xef\xbb\xbf") else 0
        first, start, _ = read_header_line(data, bom)
        if first.split()[:1] != ["HIERARCHY"]:
            raise fail(source, f"missing HIERARCHY: the file starts with {first[:80]!r}", line_number(data, start))
        raise fail(source, "missing MOTION section")
    try:
        skeleton = parse_skeleton(data[: motion_line.start()])
    except HeaderError as e:
        raise fail(source, e.message, e.line) from None
    frames, frame_time, start = parse_frame_header(data, motion_line.end(), source)
    width = sum(len(c) for c in skeleton.channels)
    channel_names = [f"{name} {channel}" for name, channels in zip(skeleton.names, skeleton.channels) for channel in channels]
    motion = parse_motion(data, start, frames, width, source, channel_names)
    # Copies: the skeleton is shared through the cache, the BVH is the caller's to change.
    return BVH(
        names=list(skeleton.names),
        parents=skeleton.parents.copy(),
        offsets=skeleton.offsets.copy(),
        channels=list(skeleton.channels),
        end_sites={j: v.copy() for j, v in skeleton.end_sites},
        frame_time=frame_time,
        motion=motion,
        source=source,
    )


def parse_bvh(text: str, source: str = "<memory>") -> BVH:
    """Parse BVH text; ``source`` names it in errors."""
    return read_bvh_bytes(text.encode("utf-8"), source)


def read_bvh(path) -> BVH:
    """Read a ``.bvh`` file; its path is the ``source``."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise fail(str(path), "no such file") from None
    except IsADirectoryError:
        raise fail(str(path), "is a folder, not a BVH file (see list_bvh_sources)") from None
    except OSError as e:
        if e.errno == errno.ELOOP:
            raise fail(str(path), "is a symbolic link loop (following it leads back to itself)") from None
        raise fail(str(path), f"cannot read: {e.strerror or e}") from None
    return read_bvh_bytes(data, str(path))


# --- sources: folders and zips ---------------------------------------------------------------

_open_zips: dict[tuple[str, int], tuple[tuple[int, int], zipfile.ZipFile]] = {}


def _open_zip(path: str) -> zipfile.ZipFile:
    """One open ZipFile per zip and per process, reopened if the file changed.

    Reopening per read would re-parse the central directory every time (thousands of
    entries); sharing a handle across a fork would share its file offset, so the cache is
    keyed by process id.
    """
    stat = os.stat(path)
    stamp = (stat.st_mtime_ns, stat.st_size)
    key = (path, os.getpid())
    cached = _open_zips.get(key)
    if cached is None or cached[0] != stamp:
        if cached is not None:
            cached[1].close()
        _open_zips[key] = (stamp, zipfile.ZipFile(path))
    return _open_zips[key][1]


@dataclass(frozen=True)
class BVHSource:
    """One BVH file inside a folder or a zip, not yet read.

    name      : the file's basename, e.g. "walk1_subject1.bvh".
    member    : its path inside the folder or zip, "/"-separated, e.g. "data/walk1_subject1.bvh".
    size      : its size in bytes (uncompressed).
    container : the folder or zip it lies in.
    in_zip    : whether ``container`` is a zip.
    crc32     : in a zip, the CRC-32 of its content that the zip's directory records (a content
                key that costs no read); ``None`` in a folder.
    mtime_ns  : in a folder, its modification time in nanoseconds; ``None`` in a zip.
    """

    name: str
    member: str
    size: int
    container: str
    in_zip: bool
    crc32: int | None = None
    mtime_ns: int | None = None

    @property
    def source(self) -> str:
        """How errors name it: a file path, or ``zip_path:member``."""
        return self._where(self.member)

    def _where(self, member: str) -> str:
        return f"{self.container}:{member}" if self.in_zip else str(Path(self.container) / member)

    def read_bytes(self) -> bytes:
        return self._read(self.member)

    def open_json_sibling(self) -> dict | None:
        """The JSON file with the same stem beside it (``data/X.bvh`` -> ``data/X.json``),
        parsed; ``None`` when there is none."""
        member = self.member[: -len(".bvh")] + ".json"
        text = self._read(member, missing_ok=True)
        if text is None:
            return None
        try:
            return json.loads(text)
        except ValueError as e:
            raise fail(self._where(member), f"invalid JSON: {e}") from None

    def _read(self, member: str, missing_ok: bool = False) -> bytes | None:
        where = self._where(member)
        try:
            if self.in_zip:
                return _open_zip(self.container).read(member)
            return (Path(self.container) / member).read_bytes()
        except (KeyError, FileNotFoundError):
            if missing_ok:
                return None
            raise fail(where, "no such file") from None
        except (OSError, zipfile.BadZipFile, zlib.error, EOFError) as e:
            raise fail(where, f"cannot read: {e}") from None


def _is_bvh_name(name: str) -> bool:
    return name.lower().endswith(".bvh")


def list_bvh_sources(path) -> list[BVHSource]:
    """The BVH files in a folder (recursively) or a ``.zip`` (without extracting it), sorted by
    their path inside it; a single ``.bvh`` path gives a list of one.

    Raises :class:`~motion_transition.data.bvh.format.BVHError` for a missing path, an unreadable zip, or when no BVH file is found.
    """
    path = Path(path)
    if not path.exists():
        raise fail(str(path), "is a symbolic link loop (following it leads back to itself)" if is_symlink_loop(path)
                   else "no such file or folder")
    if path.is_dir():
        sources = []
        for p in path.rglob("*"):
            if p.is_file() and _is_bvh_name(p.name):
                stat = p.stat()
                sources.append(BVHSource(p.name, p.relative_to(path).as_posix(), stat.st_size, str(path), in_zip=False,
                                         mtime_ns=stat.st_mtime_ns))
        where = "this folder (searched recursively)"
    elif path.suffix.lower() == ".zip":
        try:
            infos = _open_zip(str(path)).infolist()
        except (zipfile.BadZipFile, OSError) as e:
            raise fail(str(path), f"not a readable zip: {e}") from None
        sources = [
            BVHSource(info.filename.rsplit("/", 1)[-1], info.filename, info.file_size, str(path), in_zip=True,
                      crc32=info.CRC)
            for info in infos
            # __MACOSX/ holds Finder metadata ("._X.bvh"), not motion.
            if not info.is_dir() and _is_bvh_name(info.filename) and not info.filename.startswith("__MACOSX/")
        ]
        where = "this zip"
    elif _is_bvh_name(path.name):
        stat = path.stat()
        return [BVHSource(path.name, path.name, stat.st_size, str(path.parent), in_zip=False, mtime_ns=stat.st_mtime_ns)]
    else:
        raise fail(str(path), "not a folder, a .zip or a .bvh file")
    if not sources:
        raise fail(str(path), f"no BVH files in {where}")
    return sorted(sources, key=lambda s: s.member)


def read_bvh_source(src: BVHSource) -> BVH:
    """Read and parse one :class:`BVHSource`."""
    return read_bvh_bytes(src.read_bytes(), src.source)


# --- writing ---------------------------------------------------------------------------------
