"""Write the embedded synthetic data set (LaFAN1 layout) to a folder.

    python data_prep/make_synthetic.py OUT_DIR [--clips-per-subject N] [--frames N] [--seed S]

Five subjects x N clips of procedural walking, running and standing, as BVH files named like
``walk1_subject1.bvh`` (subjects 1-4 train, 5 test). The same arguments give byte-identical
files. See :mod:`motion_transition.data.synthetic`.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from motion_transition.data.synthetic import generate_synthetic


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out_dir", type=Path, help="folder to write the BVH files into (created if missing)")
    parser.add_argument("--clips-per-subject", type=int, default=2, help="clips per subject (default 2)")
    parser.add_argument("--frames", type=int, default=400, help="frames per clip at 30 fps (default 400)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    return parser.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    t0 = time.perf_counter()
    try:
        paths = generate_synthetic(args.out_dir, args.clips_per_subject, args.frames, args.seed)
    except ValueError as e:
        print(f"make_synthetic: {e}", file=sys.stderr)
        return 2
    seconds = time.perf_counter() - t0
    for path in paths:
        print(f"wrote {path} ({path.stat().st_size / 1024:.0f} KiB)")
    print(
        f"{len(paths)} clips x {args.frames} frames (seed {args.seed}) in {seconds:.2f} s -> {args.out_dir}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
