"""The results document's account of inference speed, written from the committed benchmark files
(``benchmarks/bench_inference.py``: ``reports/<dataset>/bench_inference.json`` for the
paper-size pair, ``reports/<dataset>-realtime/bench_inference.json`` for the real-time default)
and from notebook 03's quality of the fast paths (``03_evaluation_data/inference_paths.json``):
one source, so that a latency never appears in two versions. Every figure keeps its host and
the load it was taken at; figures of different hosts are not merged.

``python -m motion_transition.study.front_door`` rewrites the ``<!-- inference -->`` block of
``docs/results.md`` with :func:`inference_block`.
"""

from __future__ import annotations

import json
from pathlib import Path

from motion_transition.evaluation.latency import bench_records

# The rows of the table: the benchmark's backend name, and how the document names the path.
PATHS = (
    ("eager", "eager PyTorch (`TransitionGenerator`)"),
    ("fast", "`eager` (`FastStepper`: no autograd, no dataclasses, FK by tree level)"),
    ("trace", "`trace` (TorchScript)"),
    ("onnx", "`onnx` (the same graph in onnxruntime)"),
    ("compact-onnx", "`compact-onnx` (`realtime.CompactStepper`: z-scorings folded, no batch-size arithmetic)"),
    ("compact-int8", "**`compact-int8`** (int8 weights, the four products that read input features float32)"),
    ("compact-int8-all", "`compact-int8-all` (every large product int8)"),
)
REAL_TIME_PATH = "compact-int8"
# Issue 36's goals for the real-time default, batch 1 and one thread: median and p99 ms a frame;
# character-frames a second at batch 256.
GOAL_MEDIAN_MS, GOAL_P99_MS, GOAL_BATCH, GOAL_CHARACTER_FRAMES = 1.0, 2.0, 256, 3000
# The run-time clean-up's goal (issue 35): ms a frame on top of the step.
GOAL_CLEANUP_MS = 0.1


def _read(path: Path) -> dict:
    return json.loads(path.read_text(encoding="utf-8"))


def pairs(dataset: str = "bandai-namco-2", reports_dir="reports") -> dict[str, tuple[str, dict]]:
    """The benchmarked pairs, default first: ``{key: (label, benchmark JSON)}``; the real-time
    default only where its file is committed."""
    root = Path(reports_dir)
    found = {}
    default = root / f"{dataset}-realtime" / "bench_inference.json"
    if default.is_file():
        found["realtime"] = ("real-time default, LSTM 512", _read(default))
    found["paper"] = ("paper-size, LSTM 1024", _read(root / dataset / "bench_inference.json"))
    return found


def _cell(record) -> str:
    return f"{record.ms_per_frame_median:.2f} ({record.ms_per_frame_p99:.2f})"


def _equivalence(bench: dict, backend: str) -> str:
    if backend == "eager":
        return "—"
    difference = bench.get("equivalence_max_abs_position_difference_cm", {}).get(backend)
    if difference is None:
        return "not measured"
    return "bit for bit" if difference == 0 else f"{difference:.2g} cm"


def _batch_rate(bench: dict, backend: str = REAL_TIME_PATH, batch: int = GOAL_BATCH) -> float | None:
    entry = bench.get("throughput", {}).get("1", {}).get(backend, {}).get(str(batch))
    return entry["char_frames_per_s"] if entry else None


def _host(bench: dict, record) -> str:
    machine = bench["machine"]
    loads = machine.get("loadavg_start"), machine.get("loadavg_end")
    load = (f"load average {loads[0][0]:.2f} at the start, {loads[1][0]:.2f} at the end" if all(loads)
            else "load not recorded")
    cache = f" ({machine['cache']})" if machine.get("cache") else ""
    return f"a {machine['cpu_count']}-core {record.cpu_model}{cache}, torch {machine.get('torch')}, {load}"


def _goals(label: str, bench: dict) -> str:
    step = bench_records(bench)[REAL_TIME_PATH]
    rate = _batch_rate(bench)

    def verdict(value, goal, better_low=True, unit="ms"):
        met = value <= goal if better_low else value >= goal
        if met:
            return "met"
        gap = value - goal if better_low else goal - value
        return f"missed by {gap:.2f} {unit}" if unit == "ms" else f"missed by {gap:,.0f} {unit}"

    parts = [f"median {step.ms_per_frame_median:.2f} ms ({verdict(step.ms_per_frame_median, GOAL_MEDIAN_MS)})",
             f"p99 {step.ms_per_frame_p99:.2f} ms ({verdict(step.ms_per_frame_p99, GOAL_P99_MS)})"]
    if rate is not None:
        parts.append(f"{rate:,.0f} character-frames a second at batch {GOAL_BATCH} "
                     f"({verdict(rate, GOAL_CHARACTER_FRAMES, better_low=False, unit='character-frames a second')})")
    return f"{label}: " + ", ".join(parts)


def _bound(bench: dict) -> str:
    """What bounds the real-time path's frame: the weights it reads against the measured read
    rate, and the operator calls of the same graph shrunk to 16-wide layers."""
    step = bench_records(bench)[REAL_TIME_PATH]
    bound = bench.get("batch1_bound", {})
    calls = bound.get("compact_graph_16_wide_ms")
    text = (f"{step.weight_bytes / 1e6:.1f} MB of weights a frame, {step.read_floor_ms:.2f} ms at the "
            f"{step.read_rate_gbs:.1f} GB/s one thread read from memory")
    if step.ms_per_frame_median < step.read_floor_ms:
        cache = bench["machine"].get("cache")
        text += (f" (the step beats that: its weights stay in the {cache} between frames)" if cache else
                 " (the step beats that: its weights stay in a cache between frames)")
    if calls is not None:
        text += f"; its operator calls (the graph with 16-wide layers) {calls:.2f} ms"
    return text


def latency_table(dataset: str = "bandai-namco-2", reports_dir="reports") -> str:
    """The markdown table of every path's median (p99) ms a frame, one column per pair."""
    found = pairs(dataset, reports_dir)
    records = {key: bench_records(bench) for key, (_, bench) in found.items()}
    header = ("| path (`FastGenerator(backend=...)`) | "
              + " | ".join(f"{label}: ms a frame" for label, _ in found.values())
              + " | equals the eager model (largest position difference after 100 frames"
              + (", " + " / ".join(key.replace("realtime", "default").replace("paper", "paper-size")
                                   for key in found) if len(found) > 1 else "") + ") |")
    lines = [header, "|" + "---|" * (len(found) + 2)]
    for backend, name in PATHS:
        if not all(backend in recs for recs in records.values()):
            continue
        bold = backend == REAL_TIME_PATH
        cells = [(f"**{_cell(recs[backend])}**" if bold else _cell(recs[backend])) for recs in records.values()]
        same = " / ".join(_equivalence(bench, backend) for _, bench in found.values())
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {same} |")
    return "\n".join(lines)


def _quality(dataset: str, reports_dir, key: str) -> str | None:
    """Notebook 03's scoring of the real-time path against the model (None where not rendered)."""
    suffix = "-realtime" if key == "realtime" else ""
    path = Path(reports_dir) / f"{dataset}{suffix}" / "03_evaluation_data" / "inference_paths.json"
    if not path.is_file():
        return None
    scores = _read(path)
    model, fast = scores.get("model"), scores.get(f"model:{REAL_TIME_PATH}")
    if not model or not fast:
        return None
    lengths = [length for length in model["L2P"] if length in fast["L2P"]]

    def change(metric):
        values = [100 * (fast[metric][n] / model[metric][n] - 1) for n in lengths]
        return f"{min(values):+.1f} to {max(values):+.1f} %"

    return (f"L2P {change('L2P')}, foot skate {change('foot_skate')}, arrival {change('arrival_cm')} against the "
            f"model's at {' / '.join(lengths)} frames")


def inference_block(dataset: str = "bandai-namco-2", reports_dir="reports") -> str:
    """The ``<!-- inference -->`` block of ``docs/results.md``: the table, each pair's host,
    what bounds its frame, the goals met or missed, the clean-up's cost and the real-time path's
    cost in quality."""
    found = pairs(dataset, reports_dir)
    first = next(iter(found.values()))[1]
    frames = bench_records(first)[REAL_TIME_PATH].frames
    text = [f"Batch 1, one thread, median (p99) over {frames:,} frames; one frame = sampler + frozen decoder + "
            f"pose assembly + FK of all {first['joints']} joints. The onnxruntime paths run in "
            f"`realtime.BoundLoop` (buffers bound once, each frame's outputs written into the next frame's inputs), "
            f"the loop a game would run.", "", latency_table(dataset, reports_dir), ""]
    for key, (label, bench) in found.items():
        step = bench_records(bench)[REAL_TIME_PATH]
        line = [f"- **{label}** (`{bench['checkpoint']}`), measured on {_host(bench, step)}. "
                f"`{REAL_TIME_PATH}` reads {_bound(bench)}."]
        cleanup = bench.get("cleanup_latency")
        if cleanup:
            line.append(f" The run-time clean-up (`inference.foot_lock.FootLockStream`) adds "
                        f"{cleanup['ms_per_frame_median']:.2f} ms a frame (median; its goal: "
                        f"≤ {GOAL_CLEANUP_MS} ms).")
        quality = _quality(dataset, reports_dir, key)
        if quality:
            line.append(f" Its `{REAL_TIME_PATH}` path scores {quality} on the test windows (03, "
                        f"\"What the faster paths cost in quality\").")
        text.append("".join(line))
    same = [(label, bench["equivalence_max_abs_position_difference_cm"]) for label, bench in found.values()
            if "eager_batch4_vs_batch1" in bench.get("equivalence_max_abs_position_difference_cm", {})]
    if same:
        text += ["", "The last column is the benchmark's own request, far off the data (a T-pose sliding forward, "
                 "100 frames free-running): there the int8 paths are nearby models that score the same, not the "
                 "same frames. For scale, the eager model itself moves when the same request runs at batch 4 "
                 "instead of 1 (its products round differently): " +
                 "; ".join(f"{label}: {d['eager_batch4_vs_batch1']:.2g} cm" for label, d in same) + "."]
    text += ["", "Goals of the real-time default (batch 1, one thread: ≤ "
             f"{GOAL_MEDIAN_MS:g} ms median and ≤ {GOAL_P99_MS:g} ms p99 a frame; ≥ {GOAL_CHARACTER_FRAMES:,} "
             f"character-frames a second at batch {GOAL_BATCH}), `{REAL_TIME_PATH}` on this host: "
             + "; ".join(_goals(label, bench) for label, bench in found.values()) + "."]
    return "\n".join(text).strip() + "\n"
