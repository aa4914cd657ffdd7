"""Per-frame latency, measured one way for every figure the study reports: :func:`time_frames`
times a per-frame callable and returns a :class:`LatencyRecord`, the one schema that
``benchmarks/bench_inference.py``, the real-time timing of notebook 02 and the size sweep's
retiming (:mod:`motion_transition.evaluation.experiments`,
:mod:`motion_transition.study.sweep_results`) write, and that :func:`read_latency` reads back,
committed reports of the older forms included.

Units and conventions

* Durations are wall-clock **milliseconds per frame** (``time.perf_counter_ns``); the
  ``cpu_ms_per_frame_*`` figures are the same frames in the calling thread's CPU time
  (``time.thread_time_ns``): wall time well above CPU time is time the thread waited for the core.
* A frame is one call of the callable for ``batch`` characters at once: the figures are per
  call, not per character. A callable that makes a whole transition per call
  (``frames_per_call`` > 1) has each call's time spread evenly over its frames.
* ``warmup`` frames run first and are not timed. Work a game does between frames and not in one
  (starting a transition: reading its context, binding buffers) goes in ``before_frame``,
  called untimed before every frame. Each frame is timed alone.
* Percentiles are numpy's default (linear interpolation between the timed frames).
* The host: ``cpu_model`` (``/proc/cpuinfo``'s model name, else what ``platform`` says:
  :func:`motion_transition.util.hardware.cpu_name`); ``load_average_before`` / ``_after``, the
  1-minute load average just before the first warm-up frame and just after the last timed
  one. A timing is :attr:`LatencyRecord.quiet` when both stay under its threads plus
  :data:`QUIET_LOAD_MARGIN`.
* ``read_rate_gbs``: GB/s (1e9 bytes a second) that one thread reads from an array far larger
  than any cache (:func:`measure_read_rate`), measured once per :func:`time_frames` call unless
  the caller passes one in (a caller timing many things measures it once). ``weight_bytes``:
  the bytes of weights one frame reads, when the caller gives them;
  :attr:`LatencyRecord.read_floor_ms` = weight bytes / read rate, the time a frame cannot beat
  while its weights stream from memory.
* Figures of different processors are never merged into one: :func:`pool_records` refuses to,
  and :func:`by_cpu` and :func:`latency_table`, which summarise several records, group them
  by ``cpu_model``.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field, fields

import numpy as np
import pandas as pd

from motion_transition.util.hardware import cpu_name, torch_threads

# The "schema" key of a record's JSON form: what :meth:`LatencyRecord.from_dict` reads.
LATENCY_SCHEMA = "latency/1"
# A timing is taken on a quiet host when the 1-minute load average stays under the threads it
# uses plus this margin, before and after (the run's own threads count towards the average).
QUIET_LOAD_MARGIN = 0.5
# 256 MiB: many times the last-level cache of the CPUs the study ran on (8 to 48 MB).
READ_RATE_BYTES = 256 * 2 ** 20

# Keys of the records committed before this schema, and the field each one is: those of
# benchmarks/bench_inference.py (median_ms, ...) and of notebook 02's real-time figures
# (ms_per_frame_* with the host as processor or host_processor).
LEGACY_KEYS = {"median_ms": "ms_per_frame_median", "p90_ms": "ms_per_frame_p90", "p99_ms": "ms_per_frame_p99",
               "mean_ms": "ms_per_frame_mean", "min_ms": "ms_per_frame_min", "max_ms": "ms_per_frame_max",
               "cpu_median_ms": "cpu_ms_per_frame_median", "cpu_p99_ms": "cpu_ms_per_frame_p99",
               "processor": "cpu_model", "host_processor": "cpu_model"}


@dataclass(frozen=True)
class LatencyRecord:
    """One timing of a per-frame step (module docstring: units and conventions). ``frames`` is
    the number of frames timed (None only in a committed record that did not say). Fields
    None were not measured. ``frame_ms`` keeps the timed frames' milliseconds in memory, for
    :func:`pool_records`; it is not part of the JSON form nor of equality."""

    backend: str
    cpu_model: str
    frames: int | None
    batch: int
    threads: int
    ms_per_frame_median: float
    ms_per_frame_p90: float | None = None
    ms_per_frame_p99: float | None = None
    ms_per_frame_mean: float | None = None
    ms_per_frame_min: float | None = None
    ms_per_frame_max: float | None = None
    cpu_ms_per_frame_median: float | None = None
    cpu_ms_per_frame_p99: float | None = None
    warmup_frames: int | None = None
    frames_per_call: int = 1
    load_average_before: float | None = None
    load_average_after: float | None = None
    read_rate_gbs: float | None = None
    weight_bytes: int | None = None
    frame_ms: np.ndarray | None = field(default=None, repr=False, compare=False)

    @property
    def quiet(self) -> bool | None:
        """Whether the host was quiet before and after (None where the loads are unknown)."""
        if self.load_average_before is None or self.load_average_after is None:
            return None
        return max(self.load_average_before, self.load_average_after) < self.threads + QUIET_LOAD_MARGIN

    @property
    def read_floor_ms(self) -> float | None:
        """Milliseconds a frame spends reading its weights at the measured read rate (None
        where either is unknown)."""
        if self.weight_bytes is None or not self.read_rate_gbs:
            return None
        return self.weight_bytes / (self.read_rate_gbs * 1e9) * 1e3

    def as_dict(self) -> dict:
        """The JSON form: ``schema`` and every field but ``frame_ms``."""
        out = {"schema": LATENCY_SCHEMA}
        out.update((f.name, getattr(self, f.name)) for f in fields(self) if f.name != "frame_ms")
        return out

    @classmethod
    def from_dict(cls, data: Mapping) -> "LatencyRecord":
        """The record of :meth:`as_dict`'s form. Keys beyond the schema (what a report adds
        beside it) are ignored; a dict of another form is refused (:func:`read_latency` reads
        the committed older forms)."""
        if data.get("schema") != LATENCY_SCHEMA:
            raise ValueError(f"not a {LATENCY_SCHEMA} latency record (schema {data.get('schema')!r}); "
                             f"read_latency reads the older forms")
        return cls(**{f.name: data[f.name] for f in fields(cls) if f.name in data and f.name != "frame_ms"})

    def describe(self) -> str:
        """One line: the figures, the host and, where known, the weights' read floor (a figure an
        older record lacks is left out, not shown as unknown)."""
        figures = ", ".join(f"{name} {value:.3f}" + (" ms/frame" if name == "median" else "")
                            for name, value in (("median", self.ms_per_frame_median), ("p90", self.ms_per_frame_p90),
                                                ("p99", self.ms_per_frame_p99)) if value is not None)
        run = [f"batch {self.batch}", f"{self.threads} thread(s)"]
        if self.frames is not None:
            run.append(f"{self.frames} frames")
        line = f"{self.backend}: {figures or 'no figure recorded'} ({', '.join(run)}) on {self.cpu_model}"
        if self.read_floor_ms is not None:
            line += (f"; weights {self.weight_bytes / 1e6:.1f} MB a frame at {self.read_rate_gbs:.1f} GB/s: "
                     f"{self.read_floor_ms:.3f} ms floor")
        if self.quiet is False:
            line += f" (load average {max(self.load_average_before, self.load_average_after):.1f}: not a quiet host)"
        return line


def _record_of(wall_ms, cpu_ms, **host) -> LatencyRecord:
    wall_ms = np.asarray(wall_ms, dtype=float)
    cpu = None if cpu_ms is None else np.asarray(cpu_ms, dtype=float)
    return LatencyRecord(
        frames=int(wall_ms.size) * host.get("frames_per_call", 1),
        ms_per_frame_median=float(np.median(wall_ms)), ms_per_frame_p90=float(np.percentile(wall_ms, 90)),
        ms_per_frame_p99=float(np.percentile(wall_ms, 99)), ms_per_frame_mean=float(wall_ms.mean()),
        ms_per_frame_min=float(wall_ms.min()), ms_per_frame_max=float(wall_ms.max()),
        cpu_ms_per_frame_median=None if cpu is None else float(np.median(cpu)),
        cpu_ms_per_frame_p99=None if cpu is None else float(np.percentile(cpu, 99)),
        frame_ms=wall_ms, **host)


def measure_read_rate(nbytes: int = READ_RATE_BYTES, min_seconds: float = 0.05, threads: int = 1,
                      clock: Callable[[], int] = time.perf_counter_ns) -> float:
    """GB/s at which ``threads`` torch threads read ``nbytes`` of float32 (``torch.dot`` of a
    tensor with itself: one multiply-add per element read, so memory-bound), the best of
    repeated reads over at least ``min_seconds`` and three reads: the rate is a ceiling, and
    the fastest read is the one least disturbed. Far above the cache's size it is the rate of
    DRAM; at a weights' size it is what a frame reading them hot from cache can reach."""
    import torch

    with torch_threads(threads):
        a = torch.ones(max(1, nbytes // 4))
        torch.dot(a, a)
        best, spent, reads = math.inf, 0, 0
        while spent < min_seconds * 1e9 or reads < 3:
            start = clock()
            torch.dot(a, a)
            took = clock() - start
            best, spent, reads = min(best, took), spent + took, reads + 1
    return a.numel() * 4 / max(best, 1)          # bytes per nanosecond = GB/s


def time_frames(frame: Callable[[int], object], frames: int, warmup: int, *, backend: str, batch: int = 1,
                threads: int = 1, before_frame: Callable[[int], object] | None = None, frames_per_call: int = 1,
                weight_bytes: int | None = None, read_rate_gbs: float | None = None,
                clock: Callable[[], int] = time.perf_counter_ns,
                cpu_clock: Callable[[], int] | None = time.thread_time_ns,
                load_average: Callable[[], tuple] = os.getloadavg, cpu_model: str | None = None) -> LatencyRecord:
    """Time ``frame(i)`` alone for ``frames`` frames after ``warmup`` untimed ones
    (``i`` = 0, 1, ... counts the calls, warm-up first), ``before_frame(i)`` run untimed before
    each; the figures in milliseconds per frame, with the host (module docstring).

    ``backend``, ``batch`` and ``threads`` describe what ``frame`` runs, as the caller set it up
    (this function sets no threads). ``frames_per_call``: frames one call makes; ``frames`` and
    ``warmup`` are rounded up to whole calls. ``weight_bytes``: the bytes of weights a frame
    reads, if known; ``read_rate_gbs``: the memory read rate, measured here
    (:func:`measure_read_rate`) when None. ``clock`` and ``cpu_clock`` return nanoseconds
    (``cpu_clock`` None: no CPU time); ``load_average`` returns the load averages, the 1-minute
    one first; ``cpu_model`` None is this machine's."""
    if frames < 1 or warmup < 0 or frames_per_call < 1:
        raise ValueError(f"time_frames needs frames >= 1, warmup >= 0 and frames_per_call >= 1, "
                         f"not {frames}, {warmup}, {frames_per_call}")
    calls, warm_calls = -(-frames // frames_per_call), -(-warmup // frames_per_call)
    if read_rate_gbs is None:
        read_rate_gbs = measure_read_rate(threads=threads)
    wall = np.empty(calls, dtype=np.int64)
    cpu = np.empty(calls, dtype=np.int64) if cpu_clock is not None else None
    load_before = float(load_average()[0])
    for i in range(warm_calls + calls):
        if before_frame is not None:
            before_frame(i)
        if cpu_clock is None:
            start = clock()
            frame(i)
            wall_ns, cpu_ns = clock() - start, 0
        else:
            start = clock()
            cpu_start = cpu_clock()
            frame(i)
            cpu_ns = cpu_clock() - cpu_start
            wall_ns = clock() - start
        if i >= warm_calls:
            wall[i - warm_calls] = wall_ns
            if cpu is not None:
                cpu[i - warm_calls] = cpu_ns
    load_after = float(load_average()[0])
    per_frame = 1e6 * frames_per_call                      # nanoseconds of a call -> ms per frame
    return _record_of(wall / per_frame, None if cpu is None else cpu / per_frame,
                      backend=backend, cpu_model=cpu_model or cpu_name(), batch=int(batch), threads=int(threads),
                      warmup_frames=warm_calls * frames_per_call, frames_per_call=int(frames_per_call),
                      load_average_before=load_before, load_average_after=load_after,
                      read_rate_gbs=float(read_rate_gbs), weight_bytes=None if weight_bytes is None else int(weight_bytes))


def pool_records(records: Iterable[LatencyRecord]) -> LatencyRecord:
    """One record over all the timed frames of several timings of the same thing on the same
    host (rounds of one variant): the percentiles of all their frames together, not an average
    of theirs. Loads: the first record's before, the last one's after; the read rate: the best
    one. Raises ValueError for records of different CPUs, or of different backends, batches,
    threads or weights, and for one without its frames (read back from JSON)."""
    records = list(records)
    if not records:
        raise ValueError("pool_records needs at least one record")
    first = records[0]
    for key in ("cpu_model", "backend", "batch", "threads", "frames_per_call", "weight_bytes"):
        values = {getattr(r, key) for r in records}
        if len(values) > 1:
            raise ValueError(f"records of different {key} are not one timing: {sorted(map(str, values))}")
    if any(r.frame_ms is None for r in records):
        raise ValueError("a record read back from JSON has no frames to pool")
    rates = [r.read_rate_gbs for r in records if r.read_rate_gbs is not None]
    warmups = [r.warmup_frames for r in records if r.warmup_frames is not None]
    # the CPU times are not kept frame by frame: a pooled record has wall-clock figures only
    return _record_of(np.concatenate([r.frame_ms for r in records]), None,
                      backend=first.backend, cpu_model=first.cpu_model, batch=first.batch, threads=first.threads,
                      warmup_frames=sum(warmups) if warmups else None, frames_per_call=first.frames_per_call,
                      load_average_before=first.load_average_before, load_average_after=records[-1].load_average_after,
                      read_rate_gbs=max(rates) if rates else None, weight_bytes=first.weight_bytes)


def by_cpu(records: Iterable[LatencyRecord]) -> dict[str, list[LatencyRecord]]:
    """The records grouped by the CPU that took them, CPUs in the order they first appear."""
    groups: dict[str, list[LatencyRecord]] = {}
    for record in records:
        groups.setdefault(record.cpu_model, []).append(record)
    return groups


TABLE_FIELDS = ("ms_per_frame_median", "ms_per_frame_p90", "ms_per_frame_p99", "ms_per_frame_mean",
                "cpu_ms_per_frame_median", "frames", "batch", "threads", "load_average_before", "load_average_after",
                "read_rate_gbs")


def latency_table(records) -> pd.DataFrame:
    """One row per record (a mapping's values, or any iterable of records), indexed by
    ``(cpu_model, backend)`` and grouped by CPU: the figures of different processors side by
    side, never averaged. Columns: :data:`TABLE_FIELDS`, the weights' MB a frame and the read
    floor (ms)."""
    records = list(records.values()) if isinstance(records, Mapping) else list(records)
    rows, index = [], []
    for cpu, group in by_cpu(records).items():
        for r in group:
            index.append((cpu, r.backend))
            row = {**{name: getattr(r, name) for name in TABLE_FIELDS},
                   "weight_mb": None if r.weight_bytes is None else r.weight_bytes / 1e6, "read_floor_ms": r.read_floor_ms}
            rows.append({name: np.nan if value is None else value for name, value in row.items()})
    columns = [*TABLE_FIELDS, "weight_mb", "read_floor_ms"]
    if not rows:
        return pd.DataFrame(columns=columns)
    return pd.DataFrame(rows, index=pd.MultiIndex.from_tuples(index, names=["cpu_model", "backend"]), columns=columns)


def read_latency(entry: Mapping, **context) -> LatencyRecord:
    """The record of a latency entry of any form the reports hold: this schema's
    (:meth:`LatencyRecord.from_dict`), ``benchmarks/bench_inference.py``'s older ``median_ms``,
    ``p99_ms``, ... (the host is in the file's ``machine``), the real-time figures'
    ``ms_per_frame_*`` with ``processor``, and notebook 03's amortised ``ms_per_frame`` of a
    call making ``frames`` frames. ``context``: fields the entry does not hold (its backend,
    CPU, batch, threads), as field names; the entry's own values win. Raises ValueError when
    the backend, CPU, batch, threads or median stays unknown."""
    names = {f.name for f in fields(LatencyRecord)} - {"frame_ms"}
    unknown = set(context) - names
    if unknown:
        raise ValueError(f"not fields of a latency record: {sorted(unknown)}")
    if "schema" in entry:
        return LatencyRecord.from_dict(entry)
    values = {name: entry[name] for name in names if name in entry}
    values.update((new, entry[old]) for old, new in LEGACY_KEYS.items() if old in entry)
    if "seconds_per_call" in entry:
        # notebook 03's timing of whole calls on one window: "frames" were the frames of one
        # call, not the frames timed, and its threads were torch's
        values.update(ms_per_frame_median=entry["ms_per_frame"], frames_per_call=entry["frames"], frames=None,
                      batch=1)
        values.setdefault("backend", "eager-generate_transition")
        if "torch_threads" in entry:
            values["threads"] = entry["torch_threads"]
    for name, value in context.items():
        values.setdefault(name, value)
    values.setdefault("frames", None)
    missing = [name for name in ("backend", "cpu_model", "batch", "threads", "ms_per_frame_median")
               if values.get(name) is None]
    if missing:
        raise ValueError(f"a latency entry without {', '.join(missing)} (pass them as context): {dict(entry)}")
    return LatencyRecord(**values)


def bench_records(bench_json: Mapping) -> dict[str, LatencyRecord]:
    """The batch-1, one-thread latencies of a ``benchmarks/bench_inference.py`` JSON, by
    backend, as records whatever the file's age. An older file's entries take their host from
    its ``machine`` (the CPU, and the load average at the run's start as the one before; the one
    at its end came after its multi-threaded phases, so the load after stays unknown), and
    from its ``batch1_bound`` the read rate of one thread from DRAM that the same run measured
    and the bytes of weights of each path (an ONNX graph's initializers, else the model's)."""
    machine = bench_json.get("machine", {})
    bound = bench_json.get("batch1_bound", {})

    def first(loads):
        return float(loads[0]) if loads else None

    one_thread = bound.get("memory_gbs", {}).get("1", {})
    graphs = {name: sizes["total"] for name, sizes in bound.get("graph_initializer_bytes", {}).items()}
    model_bytes = bound.get("weight_bytes", {}).get("total")
    context = {"cpu_model": machine.get("cpu"), "batch": 1, "threads": 1,
               "load_average_before": first(machine.get("loadavg_start")),
               "read_rate_gbs": one_thread.get("read_dram_gbs")}
    return {name: read_latency(entry, backend=name, weight_bytes=graphs.get(name, model_bytes), **context)
            for name, entry in bench_json["latency_batch1_1thread"].items()}
