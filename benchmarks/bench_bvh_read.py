"""Read speed of motion_transition.data.bvh on one core.

Usage: python benchmarks/bench_bvh_read.py [PATH]

PATH is a folder of .bvh files or a .zip (default: the Bandai-Namco-2 zip,
../shared/data/bandai-namco-2/data.zip relative to the repository root). Every BVH file is
read and parsed; the script prints the number of files, frames and MB of BVH text, and the
seconds and MB/s both in total (reading, zip decompression included, plus parsing) and for the
parse alone. MB = 10**6 bytes of (uncompressed) BVH text.

Both wall-clock and CPU time (of this process) are reported: on a shared machine the wall
clock also counts time spent waiting for the core, the CPU time does not.
"""

from __future__ import annotations

import os

# Thread pools size themselves when NumPy/torch load, so this must come before the imports.
for _variable in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_variable] = "1"

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402, F401  (loaded under the one-thread setting)
import torch  # noqa: E402

from motion_transition.data.bvh import list_bvh_sources, read_bvh_bytes  # noqa: E402

REPO_ROOT = Path(__file__).resolve().parents[1]
DEFAULT_PATH = REPO_ROOT.parent / "shared" / "data" / "bandai-namco-2" / "data.zip"


def pin_to_one_core() -> None:
    """Run on a single CPU so the numbers are per-core numbers."""
    torch.set_num_threads(1)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("path", nargs="?", default=str(DEFAULT_PATH), help="folder or .zip of BVH files")
    args = parser.parse_args(argv)
    pin_to_one_core()

    sources = list_bvh_sources(args.path)
    clocks = {"wall": time.perf_counter, "cpu": time.process_time}
    read_seconds = dict.fromkeys(clocks, 0.0)
    parse_seconds = dict.fromkeys(clocks, 0.0)
    total_bytes = total_frames = 0
    for src in sources:
        start = {name: clock() for name, clock in clocks.items()}
        data = src.read_bytes()
        loaded = {name: clock() for name, clock in clocks.items()}
        bvh = read_bvh_bytes(data, src.source)
        for name, clock in clocks.items():
            parse_seconds[name] += clock() - loaded[name]
            read_seconds[name] += loaded[name] - start[name]
        total_bytes += len(data)
        total_frames += bvh.motion.shape[0]

    megabytes = total_bytes / 1e6
    print(f"path        : {args.path}")
    print(f"files       : {len(sources)}")
    print(f"frames      : {total_frames}")
    print(f"BVH text    : {megabytes:.1f} MB")
    for name in clocks:
        total = read_seconds[name] + parse_seconds[name]
        parse = parse_seconds[name]
        print(f"total  ({name:4s}): {total:6.2f} s  {megabytes / total:6.1f} MB/s  (read + decompress + parse)")
        print(f"parse  ({name:4s}): {parse:6.2f} s  {megabytes / parse:6.1f} MB/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
