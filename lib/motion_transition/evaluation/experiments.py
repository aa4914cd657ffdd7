"""Evaluations of transition methods beyond the benchmark table (spec section 5, Tables 6-7).

Every function takes methods with the benchmark's signature
(:data:`motion_transition.evaluation.benchmark.TransitionMethod`) and a prepared
:class:`~motion_transition.evaluation.benchmark.BenchmarkSet`, so the baselines and the model are scored
by the same code.

* :func:`per_content` — the benchmark per content group (the paper's Table 6).
* :func:`changed_duration` — the same target reached in another number of frames than the
  data took (Table 7: the 30-frame transition done in 8, 15, 60 frames, and 100 times slower).
* :func:`far_targets` — the target moved further forward or behind the character; foot skate
  and how far from the target the last generated frame lands.
* :func:`realtime_latency` / :func:`realtime_frame_latency` — the latency of each frame of the
  real-time loop, and :func:`transition_call_latency` that of whole eager calls, as
  :class:`~motion_transition.evaluation.latency.LatencyRecord` (one benchmark for every latency).
* :func:`compare_paths` — the benchmark for other implementations of one model (the fast or
  int8 inference paths), with how far each one's transitions are from the reference's.
"""

from __future__ import annotations

import time

import numpy as np
import pandas as pd
import torch

from motion_transition.data.features import motion_frames
from motion_transition.data.skeleton import forward_kinematics_quat
from motion_transition.evaluation import metrics
from motion_transition.evaluation.benchmark import (CONTENT_GROUPS, BenchmarkSet, content_group,  # noqa: F401
                                                    evaluate, ground_truth_foot_skate, lift_above_ground, score)
from motion_transition.evaluation.latency import LatencyRecord, time_frames
from motion_transition.inference.cost import graph_weight_bytes, weight_bytes
from motion_transition.inference.fast import FastGenerator
from motion_transition.models.model import CharacterState

def per_content(bench: BenchmarkSet, methods: dict, lengths=(5, 15, 30)) -> pd.DataFrame:
    """Long table: group, method, metric, length, value, n_windows."""
    groups = np.asarray([content_group(c) for c in bench.contents])
    rows = []
    for group in sorted(set(groups)):
        sub = bench.subset(groups == group)
        res = evaluate(sub, methods, lengths)
        for method, per_metric in res.items():
            if not isinstance(per_metric, dict):
                continue
            for metric, values in per_metric.items():
                for n, v in values.items():
                    rows.append({"group": group, "method": method, "metric": metric, "length": int(n), "value": v,
                                 "n_windows": sub.num_windows})
    return pd.DataFrame(rows)


def changed_query(bench: BenchmarkSet, n_frames: int, source_target: int, root_shift=None, index=None):
    """A query the benchmark does not ask: the windows (or those of ``index``) reduced to their
    context, ``n_frames`` fillers and the target taken from frame ``context + source_target``
    (so the transition is asked in ``n_frames`` frames), optionally the target's root moved by
    ``root_shift`` (B, 3) cm. Returns (local quaternions, root positions) of C + n + 1 frames;
    the fillers are the target repeated (a method reads only the context and the target)."""
    c = bench.context
    q = bench.local_quats if index is None else bench.local_quats[index]
    p = bench.root_positions if index is None else bench.root_positions[index]
    target_q = q[:, c + source_target]
    target_p = p[:, c + source_target].copy()
    if root_shift is not None:
        target_p = target_p + root_shift
    filler_q = np.repeat(target_q[:, None], n_frames + 1, axis=1)
    filler_p = np.repeat(target_p[:, None], n_frames + 1, axis=1)
    return np.concatenate((q[:, :c], filler_q), 1), np.concatenate((p[:, :c], filler_p), 1)


def _generated_globals(bench, pq, pp):
    return forward_kinematics_quat(np.asarray(pq, np.float64), np.asarray(pp, np.float64), bench.skeleton.offsets,
                                   bench.skeleton.parents)


def _skate(bench: BenchmarkSet, previous_positions, generated_positions):
    both = np.concatenate((previous_positions[:, None], generated_positions), axis=1)
    return float(metrics.foot_skate(lift_above_ground(both, bench.toe_ground_height), bench.skeleton.toes))


def arrival(roots, target_root, radius_cm: float = 10.0):
    """How a generated hip trajectory (B, n, 3) arrives at the target hip (B, 3).

    Returns (distance of the last frame to the target, cm (B,), frames early (< 0) or late
    (> 0) (B,)). The hip has arrived at the first frame from which it stays within
    ``radius_cm`` of the target (horizontally) to the end; that frame is compared with the
    last generated frame ``n - 1``. A trajectory whose last frame is still outside counts as
    late by the remaining distance at its last speed (at least one frame). Only meaningful for
    a hip that starts outside the radius: see :func:`travelling`.
    """
    roots = np.asarray(roots)
    gap = np.linalg.norm((roots - target_root[:, None])[..., [0, 2]], axis=-1)      # (B, n)
    n = roots.shape[1]
    outside = gap > radius_cm
    # one past the last frame outside the radius (0 when the hip never left it)
    settled = np.where(outside.any(1), n - outside[:, ::-1].argmax(1), 0)
    late = (settled - (n - 1)).astype(float)
    speed = np.linalg.norm((roots[:, -1] - roots[:, -2])[:, [0, 2]], axis=-1) if n > 1 else np.ones(len(roots))
    never = outside[:, -1]
    late = np.where(never, 1 + (gap[:, -1] - radius_cm) / np.maximum(speed, 1e-3), late)
    return gap[:, -1], late


def travelling(start_root, target_root, radius_cm: float = 10.0, factor: float = 3.0):
    """(B,) the windows whose hip has to travel: the target hip lies more than ``factor``
    arrival radii from the hip of the last context frame (horizontally), so that the frame of
    arrival says something (a standing gesture is "there" from its first frame)."""
    travel = np.linalg.norm((np.asarray(target_root) - np.asarray(start_root))[..., [0, 2]], axis=-1)
    return travel > factor * radius_cm


def changed_duration(bench: BenchmarkSet, methods: dict, durations=(8, 15, 60), source_length: int = 30,
                     slow_factor: int = 100, slow_windows: int = 16, arrive_radius_cm: float = 10.0) -> pd.DataFrame:
    """Foot skate when the ``source_length``-frame transition of each window is generated in
    other durations; ``slow_factor`` x slower on the first ``slow_windows`` windows (it is long).
    Also how the hip arrives: the mean distance of the last generated frame to the target,
    and the median frames early or late (:func:`arrival`) over the ``travel_windows`` windows
    whose hip has to travel (:func:`travelling`; NaN when there are none)."""
    c = bench.context
    rows = []
    plans = [(d, None) for d in durations]
    if slow_factor:
        plans.append((source_length * slow_factor, np.arange(min(slow_windows, bench.num_windows))))
    for n, index in plans:
        q, p = changed_query(bench, n, source_length, index=index)
        prev = (bench.global_positions if index is None else bench.global_positions[index])[:, c - 1]
        for name, method in methods.items():
            t0 = time.perf_counter()
            pq, pp = method(q, p, c, n)
            seconds = time.perf_counter() - t0
            _, gp = _generated_globals(bench, pq, pp)
            miss, late = arrival(pp, p[:, c + n], arrive_radius_cm)
            moving = travelling(p[:, c - 1], p[:, c + n], arrive_radius_cm)
            rows.append({"method": name, "frames": n, "speed": f"{source_length / n:g}x", "foot_skate": _skate(bench, prev, gp),
                         "last_frame_to_target_cm": float(miss.mean()),
                         "frames_late": float(np.median(late[moving])) if moving.any() else float("nan"),
                         "travel_windows": int(moving.sum()), "n_windows": len(q), "seconds": seconds})
    return pd.DataFrame(rows)


def far_targets(bench: BenchmarkSet, methods: dict, n_frames: int = 30, factors=(2.0, -1.0)) -> pd.DataFrame:
    """Targets moved along the ground: the target's horizontal offset from the last context
    frame scaled by each factor (2 = twice as far forward, -1 = as far behind). Reports foot
    skate and the distance (cm, horizontal) from the last generated hip to the target's hip."""
    c = bench.context
    start = bench.root_positions[:, c - 1]
    offset = bench.root_positions[:, c + n_frames] - start
    offset[:, 1] = 0.0
    rows = []
    for factor in (1.0, *factors):
        shift = offset * (factor - 1.0)
        q, p = changed_query(bench, n_frames, n_frames, root_shift=shift)
        target_root = p[:, c + n_frames]
        prev = bench.global_positions[:, c - 1]
        for name, method in methods.items():
            pq, pp = method(q, p, c, n_frames)
            _, gp = _generated_globals(bench, pq, pp)
            # One more step at the generated velocity is where the next (target) frame would be.
            last = np.asarray(pp)[:, -1]
            miss = np.linalg.norm((target_root - last)[:, [0, 2]], axis=-1)
            step = np.linalg.norm((np.asarray(pp)[:, -1] - np.asarray(pp)[:, -2])[:, [0, 2]], axis=-1) if n_frames > 1 else 0
            rows.append({"method": name, "target": f"{factor:g}x", "target_distance_cm": float(np.linalg.norm(offset[:, [0, 2]] * factor, axis=-1).mean()),
                         "foot_skate": _skate(bench, prev, gp), "last_frame_to_target_cm": float(miss.mean()),
                         "last_step_cm": float(np.mean(step))})
    return pd.DataFrame(rows)


def noise_loudness(sampler, bench: BenchmarkSet, dts=range(0, 61, 2), n_frames: int = 30, draws: int = 8,
                   seed: int = 0) -> pd.DataFrame:
    """How loud ``z_target`` is as the sampler receives it: per ``dt``, the mean norm of the
    noise it adds (``λ(dt)`` times a draw of its ``target_noise_std``, over ``draws`` draws per
    window) against the mean norms of the target and offset encodings it is added to (encoder
    outputs plus ``z_dt``), on the benchmark windows: the state at the last context frame, the
    target ``n_frames`` later. Columns: dt, noise_norm, target_norm, offset_norm,
    noise_to_target, noise_to_offset. Noise off: noise norms 0."""
    sampler = sampler.eval()
    c = bench.context
    q = torch.as_tensor(bench.local_quats[:, [c - 2, c - 1, c + n_frames - 1, c + n_frames]], dtype=torch.float32)
    p = torch.as_tensor(bench.root_positions[:, [c - 2, c - 1, c + n_frames - 1, c + n_frames]], dtype=torch.float32)
    frames = motion_frames(q, p, sampler.skeleton)
    state, target = CharacterState.from_frames(frames, 1), CharacterState.from_frames(frames, 3)
    generator = torch.Generator().manual_seed(seed)
    B = state.hip_position.shape[0]
    noise = torch.stack([sampler.draw_noise(B, generator) for _ in range(draws)])        # (draws, B, 2, e)
    rows = []
    with torch.no_grad():
        for dt in dts:
            _, h_target, h_offset, _, _ = sampler.encodings(state, target, float(dt), None)
            on = sampler.cfg.target_noise
            scale = float(sampler.noise_scale(torch.tensor([float(dt)]))[0]) if on else 0.0
            masks = [float("target" in sampler.cfg.noise_on), float("offset" in sampler.cfg.noise_on)]
            norms = scale * torch.linalg.norm(noise, dim=-1).mean(dim=(0, 1))             # (2,)
            target_norm = float(torch.linalg.norm(h_target, dim=-1).mean())
            offset_norm = float(torch.linalg.norm(h_offset, dim=-1).mean())
            noise_target, noise_offset = float(norms[0]) * masks[0], float(norms[1]) * masks[1]
            rows.append({"dt": int(dt), "noise_norm_target": noise_target, "noise_norm_offset": noise_offset,
                         "target_norm": target_norm, "offset_norm": offset_norm,
                         "noise_to_target": noise_target / target_norm, "noise_to_offset": noise_offset / offset_norm})
    return pd.DataFrame(rows)


def realtime_frame_latency(gen: FastGenerator, bench: BenchmarkSet, n_frames: int = 30, repeats: int = 20,
                           window: int = 0, read_rate_gbs: float | None = None) -> LatencyRecord:
    """The latency of each frame of ``gen``'s real-time loop
    (:class:`~motion_transition.inference.realtime.BoundLoop`, batch 1, ``gen``'s threads) on the
    benchmark window ``window``, by :func:`~motion_transition.evaluation.latency.time_frames`:
    ``repeats`` transitions of ``n_frames`` after one untimed one, each transition's start (the
    context read, as a game reads it when the request arrives) untimed; the weights a frame
    reads are the graph's initializers. ``read_rate_gbs``: measured when None."""
    c = bench.context
    q, p = bench.local_quats[window:window + 1], bench.root_positions[window:window + 1]
    context, target = (q[:, :c], p[:, :c]), (q[:, c + n_frames], p[:, c + n_frames])
    running = []

    def start_transition(i):
        if i % n_frames == 0:
            running[:] = [gen.start_loop(context, target, n_frames)]

    def step(i):
        running[0].step(n_frames + 1 - i % n_frames)   # frames from this one to the target

    return time_frames(step, repeats * n_frames, n_frames, backend=gen.backend, batch=1, threads=gen.threads,
                       before_frame=start_transition, weight_bytes=graph_weight_bytes(gen.onnx_path)["total"],
                       read_rate_gbs=read_rate_gbs)


def realtime_generator(checkpoint, backend: str = "compact-int8") -> FastGenerator:
    """The real-time path a game would run: ``backend``'s step graph on one thread."""
    return FastGenerator.from_checkpoint(checkpoint, backend=backend, threads=1)


def realtime_latency(checkpoint, bench: BenchmarkSet, backend: str = "compact-int8", n_frames: int = 30,
                     repeats: int = 20, window: int = 0) -> LatencyRecord:
    """Per-frame latency of the real-time path (:func:`realtime_generator`, batch 1, one thread)
    over the frames of :func:`realtime_frame_latency`."""
    return realtime_frame_latency(realtime_generator(checkpoint, backend), bench, n_frames, repeats, window)


def transition_call_latency(generator, bench: BenchmarkSet, n_frames: int = 30, repeats: int = 5,
                            window: int = 0, read_rate_gbs: float | None = None) -> LatencyRecord:
    """Wall time of whole ``generator.generate_transition`` calls (a
    :class:`~motion_transition.inference.transition.TransitionGenerator`: the eager model,
    batch 1, torch's threads as they are) on the benchmark window ``window``, each call's time
    spread over the ``n_frames`` it makes (its reading of the context included), after one
    untimed call: what an application calling it once per transition pays a frame. A generator
    on a GPU says so in the backend's name (the record's CPU is then only the host's)."""
    device = getattr(generator, "device", None)
    backend = "eager-generate_transition" + ("" if device is None or device.type == "cpu" else f" ({device})")
    c = bench.context
    q, p = bench.local_quats[window:window + 1], bench.root_positions[window:window + 1]
    context, target = (q[:, :c], p[:, :c]), (q[:, c + n_frames], p[:, c + n_frames])
    return time_frames(lambda i: generator.generate_transition(context, target, n_frames), repeats * n_frames,
                       n_frames, backend=backend, batch=1, threads=torch.get_num_threads(),
                       frames_per_call=n_frames, weight_bytes=weight_bytes(generator.sampler)["total"],
                       read_rate_gbs=read_rate_gbs)


def compare_paths(bench: BenchmarkSet, methods: dict, reference: str = "model", lengths=(5, 15, 30, 45)):
    """Score implementations of one model and measure how far they drift from the reference.

    ``methods`` includes ``reference``. Returns ``(results, divergence)``: ``results`` as
    :func:`~motion_transition.evaluation.benchmark.evaluate` gives them; ``divergence`` a table (method x
    length) of the largest joint-position distance (cm, over the frames and joints of a
    window) from the reference's transition of the same window: its mean and its maximum over
    the windows. Each method runs once per length."""
    results, outputs = {}, {}
    for n in lengths:
        for name, method in methods.items():
            pq, pp = method(bench.local_quats, bench.root_positions, bench.context, n)
            for metric, value in score(bench, pq, pp, n).items():
                results.setdefault(name, {}).setdefault(metric, {})[str(n)] = value
            outputs[name] = _generated_globals(bench, pq, pp)[1]
        for name, positions in outputs.items():
            if name == reference:
                continue
            largest = np.linalg.norm(positions - outputs[reference], axis=-1).max(axis=(1, 2))
            results.setdefault(name, {}).setdefault("_divergence", {})[str(n)] = (float(largest.mean()),
                                                                                   float(largest.max()))
    results["ground_truth"] = {"foot_skate": {str(n): ground_truth_foot_skate(bench, n) for n in lengths}}
    results["n_windows"] = bench.num_windows
    rows = {}
    for name, per in results.items():
        if isinstance(per, dict) and "_divergence" in per:
            d = per.pop("_divergence")
            rows[name] = {**{("mean cm", int(n)): v[0] for n, v in d.items()},
                          **{("max cm", int(n)): v[1] for n, v in d.items()}}
    return results, pd.DataFrame.from_dict(rows, orient="index").sort_index(axis=1)


def drift_sources(bench: BenchmarkSet, methods: dict, lengths=(15, 30)) -> pd.DataFrame:
    """Where a transition's foot drift comes from: per method and length, the mean over windows
    of the ground path (cm, summed frame-to-frame horizontal steps over the transition, from the
    last context frame) of the hip, of the toes in the world, and of the toes relative to the
    hip, beside the ground truth's. A planted foot under a swaying hip keeps a world path near 0
    while its path relative to the hip follows the hip's; a root that creeps shows as the hip's
    path beyond the truth's; legs that do not hold the ground, as a world toe path near the
    relative one."""
    sk, c = bench.skeleton, bench.context
    ground = [0, 2]

    def paths(q, p):
        _, gp = forward_kinematics_quat(np.asarray(q, np.float64), np.asarray(p, np.float64), sk.offsets, sk.parents)
        gp = np.asarray(gp)
        hip, toes = gp[..., 0, ground], gp[..., sk.toes, :][..., ground]
        def length(x):
            return np.linalg.norm(np.diff(x, axis=1), axis=-1).sum(1)
        return {"hip": float(length(hip).mean()), "toes (world)": float(length(toes).mean()),
                "toes (relative to the hip)": float(length(toes - hip[..., None, :]).mean())}

    rows = []
    for n in lengths:
        rows.append({"method": "ground_truth", "length": n,
                     **paths(bench.local_quats[:, c - 1:c + n], bench.root_positions[:, c - 1:c + n])})
        for name, method in methods.items():
            pq, pp = method(bench.local_quats, bench.root_positions, c, n)
            rows.append({"method": name, "length": n,
                         **paths(np.concatenate((bench.local_quats[:, c - 1:c], pq), 1),
                                 np.concatenate((bench.root_positions[:, c - 1:c], pp), 1))})
    return pd.DataFrame(rows)


def legs_by_position_and_rotation(generator, bench: BenchmarkSet, n: int = 30) -> dict:
    """The two legs a manifold step makes, compared on ``bench``'s windows (a transition of
    ``n`` frames each, no target noise): the hip-relative toe positions it predicts (``p_L``, the
    position-based lower body the sampler's foot loss sees) placed at the hip, and the toes that
    forward kinematics of its predicted rotations gives (the pose the character is drawn in).
    Returns the mean ground path of the toes over the transition by each (cm), the ground
    truth's, and the mean distance between the two (cm): a gap means the rotations do not follow
    the positions the losses hold still. ``generator``: a
    :class:`~motion_transition.inference.transition.TransitionGenerator`."""
    import torch

    from motion_transition.models.model import state_positions

    sk, C, c = generator.skeleton, generator.context_frames, bench.context
    q = torch.as_tensor(bench.local_quats[:, c - C:c + n + 1], dtype=torch.float32)
    p = torch.as_tensor(bench.root_positions[:, c - C:c + n + 1], dtype=torch.float32)
    quats = torch.cat((q[:, :C], q[:, C + n][:, None].expand(-1, n + 1, -1, -1)), 1)
    roots = torch.cat((p[:, :C], p[:, C + n][:, None].expand(-1, n + 1, -1)), 1)
    with torch.no_grad():
        states = generator.sampler.rollout(motion_frames(quats, roots, sk), n, C + n, noise=None, include_target=False)
    rows = [list(sk.lower_positional).index(t) for t in sk.toes]
    by_position = torch.stack([s.hip_position[:, None] + s.lower_positions[:, rows] for s in states], 1).numpy()
    by_rotation = torch.stack([state_positions(s, sk)[:, sk.toes] for s in states], 1).numpy()

    def ground_path(x):
        ground = np.delete(x, 1, axis=-1)
        return float(np.linalg.norm(np.diff(ground, axis=1), axis=-1).sum(1).mean())

    truth = bench.global_positions[:, c:c + n][:, :, sk.toes]
    return {"windows": bench.num_windows, "frames": n, "toe_path_by_position_cm": ground_path(by_position),
            "toe_path_by_rotation_cm": ground_path(by_rotation), "toe_path_ground_truth_cm": ground_path(truth),
            "position_rotation_gap_cm": float(np.linalg.norm(by_position - by_rotation, axis=-1).mean())}
