"""Which half of a fine-tune moved its figures: the fine-tuned pair scored with its weights
swapped back, half by half, for the released ones it started from.

Usage: python benchmarks/finetune_attribution.py --init CHECKPOINT --finetuned CHECKPOINT --data FOLDER_OR_ZIP
       [--split-rule RULE] [--every K] [--frames N]

Five pairs are scored on the data's test windows (every ``K``-th of them) at ``N`` frames with
the benchmark's own metrics: the init, the fine-tune, the fine-tune's file with both of the
init's weights (which must score as the init does: nothing but the weights differs, not the
statistics, the configuration or the noise), and each half of the fine-tune on the init's other
half (the sampler on the init's manifold, the init's sampler on the fine-tuned manifold).
Quality only; nothing is timed.
"""

from __future__ import annotations

import os

for _variable in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_variable] = "1"

import argparse  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "lib"))

from motion_transition.data.datasets import load_motion_data, select_split  # noqa: E402
from motion_transition.data.generic_bvh import options_for  # noqa: E402
from motion_transition.evaluation import benchmark  # noqa: E402
from motion_transition.models.checkpoints import read_checkpoint  # noqa: E402


def with_weights(carrier: dict, sampler_from: dict, manifold_from: dict) -> dict:
    """``carrier``'s checkpoint with its sampler's weights from ``sampler_from`` and its
    manifold's from ``manifold_from``."""
    return {**carrier, "model": sampler_from["model"], "manifold": manifold_from["manifold"]}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--init", required=True, help="the sampler checkpoint the fine-tune started from")
    parser.add_argument("--finetuned", required=True, help="the fine-tuned sampler (its inference.pt)")
    parser.add_argument("--data", required=True, help="the BVH folder or zip the windows come from")
    parser.add_argument("--split-rule", default="regex:^test/", help="which files are the test split (bvh_split)")
    parser.add_argument("--cache-dir", default=str(ROOT / "build/cache"))
    parser.add_argument("--every", type=int, default=1, help="score every K-th test window")
    parser.add_argument("--frames", type=int, default=30)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    init, tuned = read_checkpoint(args.init, "sampler"), read_checkpoint(args.finetuned, "sampler")
    data = select_split(load_motion_data("bvh", args.data, cache_dir=args.cache_dir,
                                         options=options_for("bvh", "", args.split_rule)), "standard")
    bench = benchmark.load_benchmark(data)
    bench = bench.subset(np.arange(bench.num_windows) % max(args.every, 1) == 0)
    cases = {"init": init, "fine-tuned": tuned,
             "fine-tuned file, init's weights": with_weights(tuned, init, init),
             "fine-tuned sampler, init's manifold": with_weights(tuned, tuned, init),
             "init's sampler, fine-tuned manifold": with_weights(tuned, init, tuned)}
    n = str(args.frames)
    print(f"{bench.num_windows} windows, {args.frames} frames")
    with tempfile.TemporaryDirectory() as scratch:
        for name, checkpoint in cases.items():
            path = Path(scratch) / "case.pt"
            torch.save(checkpoint, path)
            scores = benchmark.evaluate(bench, {"case": benchmark.benchmark_method(path, threads=1)}, (args.frames,))
            case = scores["case"]
            print(f"{name:38s} L2P {case['L2P'][n]:.3f}  last frame to target {case['arrival_cm'][n]:.2f} cm  "
                  f"foot skate {case['foot_skate'][n]:.3f} cm/frame", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
