"""The LaFAN1 transition benchmark (Harvey et al. 2020), as the spec's section 5 states it.

Windows of 65 frames at offset 40 from the test split; each is centred in XZ on its mean root
position and turned about Y so that the hip faces +X at frame 9, the last of the 10 context
frames (the reference code's choice of direction); local quaternion signs are made continuous.
For a transition length ``n``, frames ``[10, 10 + n)`` are generated and scored and frame
``10 + n`` is the target. Positions are z-scored with statistics of the training split's
50-frame windows at offset 20, prepared the same way.

Facing at frame 9: on LaFAN1 the reference code projects the hip's local +Y axis on the
ground; other skeletons use the hip-line rule of :mod:`motion_transition.conventions`.

Command line::

    python -m motion_transition.benchmark --dataset bandai-namco-2 --data PATH \
        --methods zerovel,interp --lengths 5,15,30,45 --json OUT.json

``--dataset bvh --data FOLDER_OR_ZIP [--skeleton-map MAP.json] [--split RULE]`` scores any BVH
files of one skeleton (:mod:`motion_transition.data.generic_bvh`); give the map and the rule the
model was trained with.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from motion_transition import conventions
from motion_transition.data import rotations as rot
from motion_transition.data.datasets import DATASETS, DataError, MotionData, load_motion_data
from motion_transition.data.generic_bvh import options_for
from motion_transition.data.skeleton import Skeleton, facing_direction, forward_kinematics_quat
from motion_transition.evaluation import metrics
from motion_transition.inference.fast import BACKENDS, FastGenerator
from motion_transition.inference.transition import TransitionGenerator
from motion_transition.util import atomic, hardware, paths

# fn(local_quats (B, T, J, 4), root_positions (B, T, 3), n_context, n_transition)
#   -> (local_quats (B, n, J, 4), root_positions (B, n, 3)) for frames [n_context, n_context + n)
TransitionMethod = Callable[[np.ndarray, np.ndarray, int, int], tuple[np.ndarray, np.ndarray]]

BASELINES: dict[str, TransitionMethod] = {"zerovel": metrics.zero_velocity, "interp": metrics.interpolation}


@dataclass
class BenchmarkSet:
    """Prepared windows of one split and the statistics that score them (float64 NumPy)."""

    skeleton: Skeleton
    local_quats: np.ndarray        # (B, T, J, 4)
    root_positions: np.ndarray     # (B, T, 3)
    global_quats: np.ndarray       # (B, T, J, 4)
    global_positions: np.ndarray   # (B, T, J, 3)
    position_mean: np.ndarray      # (J * 3,)
    position_std: np.ndarray       # (J * 3,)
    clip_of: np.ndarray            # (B,) clip index of each window
    contents: list[str]            # (B,) content label of each window
    context: int = conventions.BENCHMARK_CONTEXT_FRAMES
    # Height of a planted toe joint in this data set (cm): foot skate measures h above it.
    toe_ground_height: float = 0.0

    @property
    def num_windows(self) -> int:
        return len(self.local_quats)

    def subset(self, mask) -> "BenchmarkSet":
        mask = np.asarray(mask)
        return replace(self, local_quats=self.local_quats[mask], root_positions=self.root_positions[mask],
                       global_quats=self.global_quats[mask], global_positions=self.global_positions[mask],
                       clip_of=self.clip_of[mask], contents=[c for c, m in zip(self.contents, mask) if m])


def _facing_at(hip_quats: torch.Tensor, skeleton: Skeleton, lafan1_rule: bool) -> torch.Tensor:
    hip_matrix = rot.quat_to_matrix(hip_quats)
    if lafan1_rule:
        forward = hip_matrix[..., :, 1] * hip_matrix.new_tensor([1.0, 0.0, 1.0])
        return forward / torch.linalg.norm(forward, dim=-1, keepdim=True).clamp_min(1e-8)
    left, right = skeleton.upper_legs
    return facing_direction(hip_matrix, skeleton.offsets[left] - skeleton.offsets[right])


def prepare_windows(local_quats, root_positions, skeleton: Skeleton, context: int = 10, lafan1_rule: bool = False):
    """Centre and turn windows as the benchmark does.

    local_quats (B, T, J, 4), root_positions (B, T, 3) -> the same, in float64 torch tensors,
    XZ-centred on each window's mean root position, with the hip facing +X at frame
    ``context - 1`` and sign-continuous local quaternions.
    """
    q = torch.as_tensor(local_quats, dtype=torch.float64).clone()
    p = torch.as_tensor(root_positions, dtype=torch.float64).clone()
    p[..., [0, 2]] -= p[..., [0, 2]].mean(dim=-2, keepdim=True)
    heading = rot.yaw_of_direction(_facing_at(q[:, context - 1, 0], skeleton, lafan1_rule))
    turn = math.pi / 2 - heading                          # heading of +X is pi/2
    turn_q = torch.stack((torch.cos(turn / 2), torch.zeros_like(turn), torch.sin(turn / 2), torch.zeros_like(turn)), -1)
    q[:, :, 0] = rot.quat_mul(turn_q[:, None], q[:, :, 0])
    p = rot.quat_rotate(turn_q[:, None].expand(p.shape[:-1] + (4,)), p)
    q = rot.quat_fix_sign(q, 1)
    return q, p


def planted_toe_height(global_positions, skeleton: Skeleton,
                       contact_speed: float = conventions.CONTACT_SPEED_CM_PER_FRAME) -> float:
    """Median height (cm) of the toe joints over the frames where they are in contact.

    global_positions: (B, T, J, 3) windows of global joint positions.

    Eq. 15 weighs skating by the toe's height ``h`` with ``H = 2.5`` cm, which presumes a
    planted toe joint at ``h = 0``. A skeleton's toe joint sits above its sole (4.25 cm on
    Bandai-Namco-2), so ``h`` is measured from this height instead of from ``y = 0``.
    """
    if np.ndim(global_positions) != 4:
        raise ValueError(f"planted_toe_height needs (B, T, J, 3) positions, got shape {np.shape(global_positions)}")
    toes = np.asarray(global_positions)[..., skeleton.toes, :]
    speed = np.linalg.norm(toes[:, 1:] - toes[:, :-1], axis=-1)
    planted = toes[:, 1:, :, conventions.UP_AXIS][speed < contact_speed]
    return float(np.median(planted)) if planted.size else 0.0


def lift_above_ground(positions, height: float):
    """``positions`` (..., 3) in cm, float64 copy, with ``height`` taken off the up axis: foot
    heights measured above the data set's planted toe height instead of the floor."""
    out = np.array(positions, dtype=np.float64, copy=True)
    out[..., conventions.UP_AXIS] -= height
    return out


def _prepared_globals(q, p, skeleton):
    gq, gp = forward_kinematics_quat(q, p, skeleton.offsets, skeleton.parents)
    return gq.numpy(), gp.numpy()


def load_benchmark(data: MotionData, split: str = "test", window: int = 65, offset: int = 40,
                   stats_window: int = 50, stats_offset: int = 20, context: int = 10) -> BenchmarkSet:
    """The benchmark's test windows of ``data`` with the training split's position statistics."""
    lafan1_rule = data.name == "lafan1"
    skel = data.skeleton
    train_q, train_p, _ = data.windows("train", stats_window, stats_offset)
    if len(train_q) == 0:
        raise DataError(f"{data.name}: no training windows of {stats_window} frames to compute statistics from")
    tq, tp = prepare_windows(train_q, train_p, skel, context, lafan1_rule)
    _, train_global_p = _prepared_globals(tq, tp, skel)
    mean, std = metrics.position_stats(train_global_p)
    toe_height = planted_toe_height(train_global_p, skel)
    q, p, clip_of = data.windows(split, window, offset)
    if len(q) == 0:
        raise DataError(f"{data.name}: no {split} windows of {window} frames")
    q, p = prepare_windows(q, p, skel, context, lafan1_rule)
    gq, gp = _prepared_globals(q, p, skel)
    return BenchmarkSet(skeleton=skel, local_quats=q.numpy(), root_positions=p.numpy(), global_quats=gq,
                        global_positions=gp, position_mean=mean, position_std=std, clip_of=clip_of,
                        contents=[data.clips[c]["content"] for c in clip_of], context=context,
                        toe_ground_height=toe_height)


def score(bench: BenchmarkSet, pred_quats: np.ndarray, pred_roots: np.ndarray, n: int) -> dict:
    """L2Q, L2P, NPSS, foot skate and arrival (cm) of predicted frames ``[context, context + n)``."""
    c = bench.context
    gq, gp = forward_kinematics_quat(np.asarray(pred_quats, dtype=np.float64), np.asarray(pred_roots, dtype=np.float64),
                                     bench.skeleton.offsets, bench.skeleton.parents)
    true_q = bench.global_quats[:, c:c + n]
    true_p = bench.global_positions[:, c:c + n]
    with_previous = np.concatenate((bench.global_positions[:, c - 1:c], gp), axis=1)
    return {
        "L2Q": float(metrics.l2q(gq, true_q)),
        "L2P": float(metrics.l2p(gp, true_p, bench.position_mean, bench.position_std)),
        "NPSS": float(metrics.npss(true_q, gq)),
        "foot_skate": float(metrics.foot_skate(lift_above_ground(with_previous, bench.toe_ground_height), bench.skeleton.toes)),
        "arrival_cm": metrics.arrival_error(gp, true_p),
    }


# Bandai-Namco-2 contents grouped as the paper's Table 6 groups LaFAN1's.
CONTENT_GROUPS = {
    "walk": "walk", "walk-turn-left": "turns", "walk-turn-right": "turns", "run": "run",
    "wave-both-hands": "hand motions", "wave-left-hand": "hand motions", "wave-right-hand": "hand motions",
    "raise-up-both-hands": "hand motions", "raise-up-left-hand": "hand motions", "raise-up-right-hand": "hand motions",
}


def content_group(content: str) -> str:
    return CONTENT_GROUPS.get(content, content)


def with_foot_lock(method: TransitionMethod, bench: BenchmarkSet, blend_frames: int = 4,
                   hip_speed_limit=None, ease: bool = True) -> TransitionMethod:
    """``method`` followed by the run-time foot-contact clean-up (``inference.foot_lock``: the
    last frames eased onto the target where ``ease``, then the feet held), its contacts found on
    the generated frames with the benchmark's planted toe height: the benchmark's "+ clean-up"
    row, never the model's own."""
    from motion_transition.inference.foot_lock import lock_feet

    def cleaned(local_quats, root_positions, context: int, n: int):
        pq, pp = method(local_quats, root_positions, context, n)
        # The clip the clean-up sees: the last context frame, the transition, the target frame.
        q = np.concatenate((local_quats[:, context - 1:context], pq, local_quats[:, context + n:context + n + 1]), 1)
        p = np.concatenate((root_positions[:, context - 1:context], pp, root_positions[:, context + n:context + n + 1]), 1)
        q, p, _ = lock_feet(np.asarray(q, np.float64), np.asarray(p, np.float64), bench.skeleton, 1, 1 + n,
                            toe_height=bench.toe_ground_height, blend_frames=blend_frames,
                            hip_speed_limit=hip_speed_limit, ease=ease)
        return q[:, 1:1 + n].astype(np.asarray(pq).dtype), p[:, 1:1 + n].astype(np.asarray(pp).dtype)

    return cleaned


def ground_truth_foot_skate(bench: BenchmarkSet, n: int) -> float:
    c = bench.context
    return float(metrics.foot_skate(lift_above_ground(bench.global_positions[:, c - 1:c + n], bench.toe_ground_height),
                                    bench.skeleton.toes))


def evaluate(bench: BenchmarkSet, methods: dict[str, TransitionMethod], lengths=conventions.BENCHMARK_LENGTHS,
             progress=None, by_content: bool = False) -> dict:
    """``{method: {metric: {str(n): value}}, "ground_truth": {"foot_skate": ...}, "n_windows": B}``.

    ``by_content``: also ``"by_content": {group: the same dict on that group's windows}``, the
    groups of :func:`content_group` (the paper's Table 6 split), scored on the frames generated
    for all windows at once: a standing character's feet and a runner's are not averaged away.
    ``progress(done, total, note)``, when given, is called before each (method, length) run."""
    groups = np.asarray([content_group(c) for c in bench.contents]) if by_content else np.asarray([])
    parts = {str(g): bench.subset(groups == g) for g in sorted(set(groups))}
    results: dict = {}
    split: dict = {g: {} for g in parts}
    total, done = len(methods) * len(lengths), 0
    for name, method in methods.items():
        per_metric: dict[str, dict[str, float]] = {}
        for n in lengths:
            if bench.context + n >= bench.local_quats.shape[1]:
                raise ValueError(f"transition length {n} needs windows longer than {bench.local_quats.shape[1]} frames")
            if progress:
                progress(done, total, f"{name} at {n} frames")
            done += 1
            pq, pp = method(bench.local_quats, bench.root_positions, bench.context, n)
            for metric, value in score(bench, pq, pp, n).items():
                per_metric.setdefault(metric, {})[str(n)] = value
            for group, part in parts.items():
                mask = groups == group
                for metric, value in score(part, np.asarray(pq)[mask], np.asarray(pp)[mask], n).items():
                    split[group].setdefault(name, {}).setdefault(metric, {})[str(n)] = value
        results[name] = per_metric
    if progress:
        progress(total, total, "scored")
    results["ground_truth"] = {"foot_skate": {str(n): ground_truth_foot_skate(bench, n) for n in lengths}}
    results["n_windows"] = bench.num_windows
    for group, part in parts.items():
        split[group]["ground_truth"] = {"foot_skate": {str(n): ground_truth_foot_skate(part, n) for n in lengths}}
        split[group]["n_windows"] = part.num_windows
    if by_content:
        results["by_content"] = split
    return results


def results_table(results: dict):
    """A pandas table (method x metric/length) of :func:`evaluate`'s output."""
    import pandas as pd

    rows = {}
    for method, per_metric in results.items():
        if not isinstance(per_metric, dict) or method == "by_content":
            continue
        rows[method] = {(m, int(n)): v for m, d in per_metric.items() for n, v in d.items()}
    return pd.DataFrame.from_dict(rows, orient="index").sort_index(axis=1)


def benchmark_method(checkpoint, device: str = "cpu", batch_size: int = 256, backend: str = "eager",
                     latent_override: str | None = None, threads: int | None = None):
    """The sampler as a benchmark method (see :data:`motion_transition.evaluation.benchmark.TransitionMethod`).
    ``backend``: ``"eager"`` (:class:`TransitionGenerator`; FastGenerator's own ``"eager"``
    gives the same frames bit for bit; ``latent_override`` "zeros" or "prior" replaces the
    sampler's z, to measure what it does) or another of
    :data:`motion_transition.inference.fast.BACKENDS` (CPU only). ``threads``: the torch
    threads every call runs with (:func:`~motion_transition.util.hardware.torch_threads`), so
    that the figures do not depend on the thread count of whoever evaluates."""
    if backend == "eager":
        gen = TransitionGenerator.from_checkpoint(checkpoint, device)
        gen.sampler.latent_override = latent_override
        generate = gen.generate_transition
    else:
        if device != "cpu":
            raise ValueError(f"backend {backend!r} runs on the CPU only")
        generate = FastGenerator.from_checkpoint(checkpoint, backend=backend).generate

    def method(local_quats, root_positions, n_context, n_transition):
        with hardware.torch_threads(threads):
            return chunks(local_quats, root_positions, n_context, n_transition)

    def chunks(local_quats, root_positions, n_context, n_transition):
        qs, ps = [], []
        for s in range(0, len(local_quats), batch_size):
            q = local_quats[s:s + batch_size]
            p = root_positions[s:s + batch_size]
            out = generate((q[:, :n_context], p[:, :n_context]),
                           (q[:, n_context + n_transition], p[:, n_context + n_transition]), n_transition)
            qs.append(out["local_quats"].astype(np.float64))
            ps.append(out["root_positions"].astype(np.float64))
        return np.concatenate(qs), np.concatenate(ps)

    return method


def make_methods(names: list[str], checkpoint: str | None = None, device: str = "cpu") -> dict[str, TransitionMethod]:
    methods = {}
    for name in names:
        if name in BASELINES:
            methods[name] = BASELINES[name]
        elif name == "model" or name.startswith("model:"):
            # "model" is the eager sampler; "model:BACKEND" the same checkpoint on a fast_inference backend
            if not checkpoint:
                raise SystemExit(f"--methods {name} needs --checkpoint CKPT (a sampler checkpoint)")
            backend = name.partition(":")[2] or "eager"
            if backend not in ("eager",) + BACKENDS:
                raise SystemExit(f"unknown backend in {name!r}; choose from {', '.join(('eager',) + BACKENDS)}")
            methods[name] = benchmark_method(checkpoint, device=device, backend=backend)
        else:
            raise SystemExit(f"unknown method {name!r}; choose from {', '.join([*BASELINES, 'model', 'model:BACKEND'])}")
    return methods


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m motion_transition.benchmark", description=__doc__.split("\n\n")[0])
    parser.add_argument("--dataset", required=True, choices=DATASETS)
    parser.add_argument("--data", required=True, help="folder or zip of the data set's BVH files")
    parser.add_argument("--methods", default="zerovel,interp")
    parser.add_argument("--lengths", default="5,15,30,45")
    parser.add_argument("--checkpoint", default=None, help="sampler checkpoint, for --methods model")
    parser.add_argument("--json", default=None, help="write the results here")
    parser.add_argument("--skeleton-map", default=None, metavar="MAP.json",
                        help="--dataset bvh only: the JSON file naming the hip and leg joints (default: by name)")
    parser.add_argument("--split", default=None, metavar="RULE",
                        help="--dataset bvh only: which files are test: every:N (default every:10), regex:PATTERN, none")
    parser.add_argument("--cache-dir", default="build/cache")
    parser.add_argument("--foot-lock", type=int, default=0, metavar="N",
                        help="also score each model method with the run-time foot-contact clean-up, blending over "
                             "N frames (the row '<method> + clean-up'; default 0: not)")
    parser.add_argument("--by-content", action="store_true",
                        help="also score each content group apart (standing hand motions, walk, turns, run on "
                             "Bandai-Namco-2), each with its own ground-truth foot skate")
    args = parser.parse_args(argv)
    try:
        if args.json:  # refused now, not once the benchmark has run
            paths.check_output_file(args.json, "--json", example_name="results.json", create_folders=True)
        if args.foot_lock < 0:
            raise ValueError(f"--foot-lock must be 0 (off) or a number of frames, got {args.foot_lock}")
        lengths = [int(x) for x in args.lengths.split(",") if x]
        methods = make_methods([m for m in args.methods.split(",") if m], args.checkpoint)  # CheckpointError: a ValueError
        t0 = time.perf_counter()
        data = load_motion_data(args.dataset, args.data, cache_dir=args.cache_dir, verbose=True,
                                options=options_for(args.dataset, args.skeleton_map, args.split))
        bench = load_benchmark(data)
        if args.foot_lock:
            from motion_transition.inference.foot_lock import STANDING_HIP_SPEED_CM_PER_FRAME

            for name in [n for n in methods if n.startswith("model")]:
                methods[f"{name} + clean-up"] = with_foot_lock(methods[name], bench, args.foot_lock,
                                                               STANDING_HIP_SPEED_CM_PER_FRAME)
        from motion_transition.util.progress import Progress

        results = evaluate(bench, methods, lengths, progress=Progress(f"benchmark of {bench.num_windows} windows", 1),
                           by_content=args.by_content)
    except (DataError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    table = results_table(results)
    with np.printoptions(precision=4):
        print(f"{args.dataset}: {results['n_windows']} test windows, {time.perf_counter() - t0:.1f} s")
        print(table.to_string(float_format=lambda v: f"{v:.4f}"))
        for group, part in results.get("by_content", {}).items():
            print(f"\n{group}: {part['n_windows']} windows")
            print(results_table(part).to_string(float_format=lambda v: f"{v:.4f}"))
    if args.json:
        atomic.write_text(Path(args.json), json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
