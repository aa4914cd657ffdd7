"""The run-time foot-contact clean-up on the benchmark, by content: foot skate, L2P and arrival of
the sampler with and without ``inference.foot_lock``, beside Interpolation and the ground
truth's foot skate, per content group (standing hand motions, walk, turns, run).

Usage: python benchmarks/bench_foot_lock.py [--checkpoint PATH] [--blend-frames N] [--hip-speed-limit V]
       [--feet-only] [--json PATH]

Defaults: the released Bandai-Namco-2 sampler, a 4-frame blend, feet held while the hip moves
slower than 1 cm/frame (the generator's ``--foot-lock``). Quality only: the clean-up's
cost per frame is a timing, which this script does not take (run benchmarks/bench_inference.py on
a quiet machine for that).
"""

from __future__ import annotations

import os

for _variable in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_variable] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "lib"))

from motion_transition.data.datasets import load_motion_data  # noqa: E402
from motion_transition.evaluation import metrics  # noqa: E402
from motion_transition.evaluation.benchmark import (benchmark_method, ground_truth_foot_skate, load_benchmark,  # noqa: E402
                                                    with_foot_lock)
from motion_transition.evaluation.experiments import (content_group, drift_sources,  # noqa: E402
                                                      legs_by_position_and_rotation, per_content)
from motion_transition.inference.foot_lock import STANDING_HIP_SPEED_CM_PER_FRAME  # noqa: E402
from motion_transition.util import atomic  # noqa: E402

LENGTHS = (5, 15, 30)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", default=str(ROOT / "checkpoints/bandai-namco-2/sampler.pt"))
    parser.add_argument("--data", default=str(ROOT.parent / "shared/data/bandai-namco-2/data.zip"))
    parser.add_argument("--blend-frames", type=int, default=4)
    parser.add_argument("--hip-speed-limit", type=float, default=STANDING_HIP_SPEED_CM_PER_FRAME,
                        help="hold feet only while the hip moves slower than this (cm/frame; default the "
                             "generator's, %(default)s); 0: hold every contact")
    parser.add_argument("--feet-only", action="store_true",
                        help="hold the feet but do not ease the last frames onto the target (inference.foot_lock)")
    parser.add_argument("--json", default=None, help="also write the figures here")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    bench = load_benchmark(load_motion_data("bandai-namco-2", args.data, cache_dir=str(ROOT / "build/cache")))
    model = benchmark_method(args.checkpoint, threads=1)
    methods = {"interp": metrics.interpolation, "model": model,
               "model + clean-up": with_foot_lock(model, bench, args.blend_frames, args.hip_speed_limit or None,
                                                  ease=not args.feet_only)}
    table = per_content(bench, methods, LENGTHS)
    groups = np.asarray([content_group(c) for c in bench.contents])
    truth = {g: {n: ground_truth_foot_skate(bench.subset(groups == g), n) for n in LENGTHS} for g in sorted(set(groups))}
    wanted = table[table["metric"].isin(["foot_skate", "L2P", "arrival_cm"]) & (table["method"] != "ground_truth")]
    wide = wanted.pivot_table(index=["group", "method"], columns=["metric", "length"], values="value")
    print(f"{args.checkpoint}, blend {args.blend_frames} frames, hip speed limit {args.hip_speed_limit}, "
          f"{bench.num_windows} test windows")
    print(wide.round(3).to_string())
    print("\nfoot skate over the ground truth's (cm/frame each):")
    for group, per_length in truth.items():
        skate = wanted[(wanted["group"] == group) & (wanted["metric"] == "foot_skate")]
        cells = []
        for method in methods:
            values = skate[skate["method"] == method].set_index("length")["value"]
            cells.append(f"{method} " + " / ".join(f"{values[n] / per_length[n]:.1f}x" for n in LENGTHS))
        print(f"  {group} (ground truth " + " / ".join(f"{per_length[n]:.3f}" for n in LENGTHS) + "): " + "; ".join(cells))
    standing = bench.subset(groups == "hand motions")
    drift = drift_sources(standing, {"interp": metrics.interpolation, "model": model}, (15, 30))
    print(f"\nwhere the drift comes from, standing hand motions ({standing.num_windows} windows): mean ground path "
          f"over the transition, cm")
    print(drift.round(2).to_string(index=False))
    from motion_transition.inference.transition import TransitionGenerator

    legs = legs_by_position_and_rotation(TransitionGenerator.from_checkpoint(args.checkpoint), standing, 30)
    print(f"the two legs of a manifold step, standing windows, 30 frames: toe ground path by the predicted positions "
          f"p_L {legs['toe_path_by_position_cm']:.2f} cm, by forward kinematics of the predicted rotations "
          f"{legs['toe_path_by_rotation_cm']:.2f} cm, ground truth {legs['toe_path_ground_truth_cm']:.2f} cm; "
          f"the two {legs['position_rotation_gap_cm']:.2f} cm apart on average")
    if args.json:
        atomic.write_text(args.json, json.dumps({"checkpoint": args.checkpoint, "blend_frames": args.blend_frames,
                                                 "hip_speed_limit": args.hip_speed_limit,
                                                 "drift_sources_standing": drift.to_dict("records"),
                                                 "legs_by_position_and_rotation_standing": legs,
                                               "rows": wanted.to_dict("records"), "ground_truth_foot_skate": truth},
                                              indent=1, default=float) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
