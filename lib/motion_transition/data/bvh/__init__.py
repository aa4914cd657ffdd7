"""BVH reading and writing, and conversion to and from per-joint local transforms.

A :class:`BVH` holds a file exactly as written (degrees, the file's own channel orders, no
unit or axis change). :func:`local_transforms` turns it into w-first quaternions and
translations (conventions of :mod:`motion_transition.conventions`), and
:func:`from_local_transforms` goes back.

Reading is built for bulk data: the motion block (almost all of a file) is parsed by a
vectorised fast path; a slow line-by-line scan runs only when the fast path sees something it
cannot vouch for, and either parses the file anyway (blank lines, odd number formats) or
raises a :class:`BVHError` naming the file and line.

Every value must be finite, finite once cast to float32, and within ``±MAX_ABS_VALUE``
(1e6: cm for OFFSETs and positions, degrees for rotations); the writer refuses what the reader
would. Every failure raises :class:`BVHError`; its message starts with the source (the file) and,
where one applies, the line number: ``"walk1_subject1.bvh, line 412: expected 69 values,
found 68"``.

The package's modules: :mod:`.format` (the record, errors, channels), :mod:`.header`
(HIERARCHY), :mod:`.motion` (MOTION), :mod:`.files` (reading files, folders and zips),
:mod:`.write` (writing, local transforms). Import the names below from here.
"""

from motion_transition.data.bvh.files import (BVHSource, list_bvh_sources, parse_bvh, read_bvh, read_bvh_bytes,
                                              read_bvh_source)
from motion_transition.data.bvh.format import BVH, CHANNEL_NAMES, BVHError, rotation_order
from motion_transition.data.bvh.write import format_bvh, from_local_transforms, local_transforms, write_bvh

__all__ = ["BVH", "BVHError", "BVHSource", "CHANNEL_NAMES", "format_bvh", "from_local_transforms", "list_bvh_sources",
           "local_transforms", "parse_bvh", "read_bvh", "read_bvh_bytes", "read_bvh_source", "rotation_order", "write_bvh"]
