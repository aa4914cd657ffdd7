"""Build (or check) the tensor cache of a data set from its BVH files.

    python data_prep/build_dataset.py --dataset lafan1|bandai-namco-2|synthetic|bvh --data PATH
        [--skeleton-map MAP.json] [--split RULE] [--cache-dir build/cache] [--rebuild]

``PATH`` is a folder or a zip of BVH files (for ``synthetic``, a folder that is generated when
missing). ``bvh`` reads any BVH files of one skeleton: ``--skeleton-map`` names its hip and leg
joints where their names are not recognised, ``--split`` says which files are test (``every:N``,
default ``every:10``; ``regex:PATTERN``; ``none``); see
:mod:`motion_transition.data.generic_bvh`.

A cache whose manifest still matches the source files and the reading code (and, for ``bvh``,
the map's content and the split rule) is reused, which validates it; ``--rebuild`` rebuilds it
anyway. Prints the data set's summary and the
build time. On input that cannot be read, prints one line naming the file and what is wrong,
and exits with status 1 (no cache file is written then).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from motion_transition.data.bvh.format import BVHError
from motion_transition.conventions import FPS
from motion_transition.data.datasets import DATASETS, DataError, cache_path, load_motion_data
from motion_transition.data.generic_bvh import options_for
from motion_transition.util.progress import Progress
from motion_transition.data.skeleton import SkeletonError


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--dataset", required=True, choices=DATASETS, help="which data set the files are")
    parser.add_argument("--data", required=True, type=Path, help="folder or .zip of the BVH files")
    parser.add_argument("--skeleton-map", type=Path, default=None, metavar="MAP.json",
                        help="bvh only: a JSON object naming the hip and leg joints (keys hip, left_upper_leg, "
                             "left_lower_leg, left_foot, left_toe, right_...); default: found by name")
    parser.add_argument("--split", default=None, metavar="RULE",
                        help="bvh only: which files are test: every:N (files N-1, 2N-1, ... by sorted path; "
                             "default every:10), regex:PATTERN (files whose path matches), none (all train)")
    parser.add_argument("--cache-dir", type=Path, default=Path("build/cache"), help="default: %(default)s")
    parser.add_argument("--rebuild", action="store_true", help="rebuild even when the cache is up to date")
    return parser.parse_args(argv)


def _cache_stamp(path: Path):
    """(mtime in ns, size) of the cache file, None when absent: a change means it was written."""
    try:
        stat = path.stat()
    except FileNotFoundError:
        return None
    return stat.st_mtime_ns, stat.st_size


def describe(summary: dict) -> list[str]:
    """The lines of the summary printout: totals, then one line per split."""
    lines = [f"{summary['dataset']}: {summary['clips']} clips, {summary['frames']} frames "
             f"({summary['frames'] / FPS / 60:.1f} min at {FPS} fps), {summary['joints']} joints"]
    for split in ("train", "test"):
        lines.append(f"  {split:5s}: {summary[f'{split}_clips']:5d} clips, {summary[f'{split}_frames']:8d} frames")
    if "skipped_clips" in summary:  # a bvh set
        lines.append(f"  {summary['resampled_clips']} files resampled to {FPS} fps, {summary['skipped_clips']} clips "
                     "skipped as too short (listed in the manifest)")
    return lines


def main(argv=None) -> int:
    args = parse_args(argv)
    cache = cache_path(args.dataset, args.data, args.cache_dir)
    before = _cache_stamp(cache)
    t0 = time.perf_counter()
    try:
        options = options_for(args.dataset, args.skeleton_map, args.split)
        data = load_motion_data(args.dataset, args.data, cache_dir=args.cache_dir, rebuild=args.rebuild,
                                progress=Progress(f"building the {args.dataset} cache", 1), options=options)
    except (DataError, BVHError, SkeletonError) as err:
        # One line, whatever the message holds, so that scripts can grep it.
        print(f"build_dataset: error: {' '.join(str(err).split())}", file=sys.stderr)
        return 1
    seconds = time.perf_counter() - t0
    for line in describe(data.summary()):
        print(line)
    manifest = data.manifest
    if _cache_stamp(cache) != before:
        print(f"built in {manifest.get('build_seconds', seconds)} s -> {cache}")
    else:
        print(f"cache {cache} is up to date (built {manifest.get('built_at', '?')} in "
              f"{manifest.get('build_seconds', '?')} s); checked in {seconds:.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
