"""The one latency benchmark (``evaluation.latency``): its figures against numpy's percentiles
of per-frame durations the test sets itself (a fake clock, so that nothing depends on the
speed of the machine running the tests), its schema's round trip, the reader of the records
committed before it, and that figures of different CPUs are never merged."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from motion_transition.evaluation.latency import (LATENCY_SCHEMA, QUIET_LOAD_MARGIN, LatencyRecord, bench_records,
                                                  by_cpu, latency_table, measure_read_rate, pool_records, read_latency,
                                                  time_frames)

ROOT = Path(__file__).resolve().parents[1]
REPORTS = ROOT / "reports" / "bandai-namco-2"


class FakeClock:
    """Nanoseconds that move only when a frame (or the set-up between frames) says so."""

    def __init__(self):
        self.now = 0

    def __call__(self):
        return self.now

    def spend_ms(self, ms):
        self.now += int(round(ms * 1e6))


def timed(durations_ms, warmup, **kwargs):
    """``time_frames`` of a frame whose i-th call takes ``durations_ms[i]`` on a fake clock, and
    whose CPU time is a third of it."""
    wall, cpu = FakeClock(), FakeClock()

    def frame(i):
        wall.spend_ms(durations_ms[i])
        cpu.spend_ms(durations_ms[i] / 3)

    kwargs.setdefault("load_average", lambda: (0.25, 0.0, 0.0))
    kwargs.setdefault("read_rate_gbs", 10.0)
    kwargs.setdefault("cpu_model", "Test CPU")
    record = time_frames(frame, len(durations_ms) - warmup, warmup, backend="fake", clock=wall, cpu_clock=cpu,
                         **kwargs)
    return record, wall


def test_the_figures_are_numpys_percentiles_of_the_timed_frames_and_the_warm_up_is_not_among_them():
    rng = np.random.default_rng(0)
    durations = np.concatenate((np.full(7, 500.0), rng.gamma(2.0, 0.4, size=300)))  # 7 slow warm-up frames
    record, _ = timed(durations, warmup=7)
    timed_ms = np.round(durations[7:] * 1e6) / 1e6          # the fake clock counts whole nanoseconds
    assert record.frames == 300 and record.warmup_frames == 7
    assert record.ms_per_frame_median == pytest.approx(np.percentile(timed_ms, 50))
    assert record.ms_per_frame_p90 == pytest.approx(np.percentile(timed_ms, 90))
    assert record.ms_per_frame_p99 == pytest.approx(np.percentile(timed_ms, 99))
    assert record.ms_per_frame_mean == pytest.approx(timed_ms.mean())
    assert (record.ms_per_frame_min, record.ms_per_frame_max) == pytest.approx((timed_ms.min(), timed_ms.max()))
    assert record.ms_per_frame_max < 500                     # no warm-up frame counted
    # the CPU clock rounds its thirds to whole nanoseconds too
    assert record.cpu_ms_per_frame_median == pytest.approx(np.median(timed_ms) / 3, abs=1e-6)
    assert record.cpu_ms_per_frame_p99 == pytest.approx(np.percentile(timed_ms, 99) / 3, abs=1e-6)
    np.testing.assert_allclose(record.frame_ms, timed_ms)
    assert (record.backend, record.cpu_model, record.batch, record.threads) == ("fake", "Test CPU", 1, 1)


def test_the_set_up_between_frames_runs_before_each_frame_and_is_not_timed():
    calls = []
    wall = FakeClock()

    def before(i):
        calls.append(("before", i))
        wall.spend_ms(1000.0)                                # starting a transition: slow, untimed

    def frame(i):
        calls.append(("frame", i))
        wall.spend_ms(1.0 + i)

    record = time_frames(frame, 4, 2, backend="fake", before_frame=before, clock=wall, cpu_clock=None,
                         read_rate_gbs=1.0, cpu_model="Test CPU", load_average=lambda: (0.0,))
    assert calls == [(kind, i) for i in range(6) for kind in ("before", "frame")]
    assert record.ms_per_frame_median == pytest.approx(np.median([3.0, 4.0, 5.0, 6.0]))
    assert record.ms_per_frame_max == pytest.approx(6.0)
    assert record.cpu_ms_per_frame_median is None


def test_a_call_that_makes_a_whole_transition_spreads_its_time_over_its_frames():
    # 3 calls of 30 frames after one untimed call: 60, 90 and 120 ms a call
    call_ms, wall = [999.0, 60.0, 90.0, 120.0], FakeClock()
    record = time_frames(lambda i: wall.spend_ms(call_ms[i]), 90, 30, backend="fake", frames_per_call=30, clock=wall,
                         cpu_clock=None, read_rate_gbs=1.0, cpu_model="Test CPU", load_average=lambda: (0.0,))
    assert record.frames == 90 and record.warmup_frames == 30 and record.frames_per_call == 30
    assert record.ms_per_frame_median == pytest.approx(3.0)
    assert record.ms_per_frame_p99 == pytest.approx(np.percentile([2.0, 3.0, 4.0], 99))


def test_a_host_is_quiet_when_its_load_stays_under_the_threads_plus_the_margin():
    loads = iter([(0.2, 0, 0), (1.1, 0, 0)])
    quiet, _ = timed([1.0] * 5, warmup=0, load_average=lambda: next(loads))
    assert (quiet.load_average_before, quiet.load_average_after) == (0.2, 1.1) and quiet.quiet
    loads = iter([(0.2, 0, 0), (1 + QUIET_LOAD_MARGIN + 0.1, 0, 0)])
    busy, _ = timed([1.0] * 5, warmup=0, load_average=lambda: next(loads))
    assert busy.quiet is False and "not a quiet host" in busy.describe()
    two_threads = LatencyRecord("x", "Test CPU", 10, 1, 2, 1.0, load_average_before=2.2, load_average_after=2.3)
    assert two_threads.quiet                                 # its own two threads count towards the load
    assert LatencyRecord("x", "Test CPU", 10, 1, 1, 1.0).quiet is None


def test_the_read_floor_is_the_weights_over_the_read_rate():
    record, _ = timed([1.0] * 5, warmup=0, weight_bytes=12_000_000, read_rate_gbs=15.0)
    assert record.read_floor_ms == pytest.approx(12e6 / 15e9 * 1e3)
    assert "0.800 ms floor" in record.describe()
    assert LatencyRecord("x", "Test CPU", 10, 1, 1, 1.0, read_rate_gbs=15.0).read_floor_ms is None


def test_the_read_rate_is_the_bytes_of_the_fastest_read():
    ticks = iter(range(0, 10 ** 9, 2_000_000))              # every read "takes" 2 ms on this clock
    rate = measure_read_rate(4 * 2 ** 20, min_seconds=0.0, clock=lambda: next(ticks))
    assert rate == pytest.approx(4 * 2 ** 20 / 2e6)          # bytes per nanosecond = GB/s
    assert measure_read_rate(2 ** 20, min_seconds=0.0) > 0   # a real read, whatever its speed


def test_the_record_goes_through_json_and_back_and_keeps_one_schema():
    record, _ = timed([2.0, 1.0, 3.0, 2.5], warmup=1, weight_bytes=1234)
    data = json.loads(json.dumps(record.as_dict()))
    assert data["schema"] == LATENCY_SCHEMA and "frame_ms" not in data
    back = LatencyRecord.from_dict(data)
    assert back == record and back.frame_ms is None
    assert LatencyRecord.from_dict({**data, "host_note": "added by a report"}) == record
    assert read_latency(data) == record
    with pytest.raises(ValueError, match="read_latency"):
        LatencyRecord.from_dict({"median_ms": 1.0})
    with pytest.raises(ValueError):
        read_latency({"schema": "latency/0", "backend": "x"})


def test_rounds_on_one_host_pool_their_frames_and_two_hosts_never_do():
    first, _ = timed([5.0, 1.0, 2.0, 3.0], warmup=1)
    second, _ = timed([5.0, 10.0, 20.0, 30.0, 40.0], warmup=1)
    pooled = pool_records([first, second])
    frames = [1.0, 2.0, 3.0, 10.0, 20.0, 30.0, 40.0]
    assert pooled.frames == 7 and pooled.ms_per_frame_median == pytest.approx(np.median(frames))
    assert pooled.ms_per_frame_p90 == pytest.approx(np.percentile(frames, 90))
    other_host, _ = timed([5.0, 1.0, 2.0], warmup=1, cpu_model="Other CPU")
    with pytest.raises(ValueError, match="cpu_model"):
        pool_records([first, other_host])
    with pytest.raises(ValueError, match="frames"):
        pool_records([LatencyRecord.from_dict(first.as_dict())])


def test_summaries_of_several_records_group_them_by_cpu():
    a1, _ = timed([0.0, 1.0, 1.0], warmup=1, cpu_model="CPU A")
    b1, _ = timed([0.0, 9.0, 9.0], warmup=1, cpu_model="CPU B")
    a2, _ = timed([0.0, 2.0, 2.0], warmup=1, cpu_model="CPU A")
    groups = by_cpu([a1, b1, a2])
    assert list(groups) == ["CPU A", "CPU B"] and groups["CPU A"] == [a1, a2] and groups["CPU B"] == [b1]
    table = latency_table([a1, b1, a2])
    assert list(table.index) == [("CPU A", "fake"), ("CPU A", "fake"), ("CPU B", "fake")]
    assert table["ms_per_frame_median"].tolist() == [1.0, 2.0, 9.0]   # side by side, not averaged
    assert latency_table({}).empty


def test_the_committed_inference_benchmark_reads_as_records():
    raw = json.loads((REPORTS / "bench_inference.json").read_text())
    records = bench_records(raw)
    assert set(records) == set(raw["latency_batch1_1thread"])
    for name, record in records.items():
        entry = raw["latency_batch1_1thread"][name]
        if "schema" in entry:
            assert record == LatencyRecord.from_dict(entry)
            continue
        assert record.backend == name and record.cpu_model == raw["machine"]["cpu"]
        assert (record.ms_per_frame_median, record.ms_per_frame_p99) == (entry["median_ms"], entry["p99_ms"])
        assert record.frames == entry["frames"] and (record.batch, record.threads) == (1, 1)
        assert record.load_average_before == raw["machine"]["loadavg_start"][0]
        graphs = raw["batch1_bound"]["graph_initializer_bytes"]
        expected = graphs[name]["total"] if name in graphs else raw["batch1_bound"]["weight_bytes"]["total"]
        assert record.weight_bytes == expected
        assert record.read_rate_gbs == raw["batch1_bound"]["memory_gbs"]["1"]["read_dram_gbs"]


def test_every_committed_real_time_figure_reads_as_a_record_with_its_host():
    entries = [json.loads(path.read_text())["realtime"] for path in sorted(ROOT.glob("reports/**/summary.json"))
               if "realtime" in json.loads(path.read_text())]
    assert entries, "the committed reports hold real-time figures"
    for entry in entries:
        record = read_latency(entry)
        # a record of this schema names its CPU as cpu_model; older entries as processor
        assert record.cpu_model == entry.get("cpu_model", entry.get("processor", entry.get("host_processor")))
        assert record.cpu_model
        assert record.ms_per_frame_median == entry.get("ms_per_frame_median", entry.get("median_ms"))
        assert record.ms_per_frame_p90 == entry.get("ms_per_frame_p90")
    timing = json.loads((REPORTS / "03_evaluation_data" / "timing.json").read_text())
    call = read_latency(timing)
    assert call.ms_per_frame_median == timing["ms_per_frame"] and call.frames_per_call == timing["frames"]
    with pytest.raises(ValueError, match="backend"):
        read_latency({"median_ms": 1.0, "frames": 3})


def test_the_inference_benchmark_writes_records(tmp_path):
    out = tmp_path / "bench_inference.json"
    done = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_inference.py"), "--checkpoint", "random",
                           "--quick", "--frames", "20", "--no-compile", "--threads", "1", "--batches", "1",
                           "--seconds", "0.02", "--json", str(out)], capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    from motion_transition.inference.cost import graph_weight_bytes
    from motion_transition.util.hardware import cpu_name

    report = json.loads(out.read_text())
    records = bench_records(report)
    assert {"eager", "fast", "compact", "compact-int8"} <= set(records)
    for name, entry in report["latency_batch1_1thread"].items():
        assert entry["schema"] == LATENCY_SCHEMA and records[name] == LatencyRecord.from_dict(entry)
        record = records[name]
        assert (record.backend, record.frames, record.warmup_frames, record.batch, record.threads) == (name, 20, 20, 1, 1)
        assert record.cpu_model == cpu_name() and record.read_rate_gbs > 0
        assert record.ms_per_frame_min <= record.ms_per_frame_median <= record.ms_per_frame_p90 \
            <= record.ms_per_frame_p99 <= record.ms_per_frame_max
    int8 = records["compact-int8"]
    assert int8.weight_bytes == graph_weight_bytes(tmp_path / "bench_inference_compact_int8.onnx")["total"]
    assert f"{int8.read_floor_ms:9.3f}" in done.stdout and "floor ms" in done.stdout
    for name, entry in report["amortised_generate"].items():
        assert LatencyRecord.from_dict(entry).frames_per_call == report["transition_frames"]
    cleanup = LatencyRecord.from_dict(report["cleanup_latency"])
    assert (cleanup.backend, cleanup.frames, cleanup.batch) == ("clean-up", 20, 1) and cleanup.ms_per_frame_median > 0
    assert "the run-time clean-up" in done.stdout


def test_the_real_time_loop_and_whole_calls_are_timed_by_the_one_benchmark(data):
    """The library's two timings of a model (notebook 02's real-time loop, notebook 03's whole
    calls) give records of the frames they were asked for, with the weights each path reads."""
    from test_fast_inference import TINY_MANIFOLD, TINY_SAMPLER

    from motion_transition.evaluation.benchmark import load_benchmark
    from motion_transition.evaluation.experiments import realtime_frame_latency, transition_call_latency
    from motion_transition.inference.cost import graph_weight_bytes, weight_bytes
    from motion_transition.inference.fast import FastGenerator
    from motion_transition.inference.transition import TransitionGenerator
    from motion_transition.models.model import ManifoldConfig, MotionManifold, SamplerConfig, TransitionSampler

    sk = data.skeleton
    sampler = TransitionSampler(sk, MotionManifold(sk, ManifoldConfig(**TINY_MANIFOLD)),
                                SamplerConfig(**TINY_SAMPLER)).eval()
    bench = load_benchmark(data)
    gen = FastGenerator(sampler, backend="compact-onnx")   # int8 refuses a toy model's tiny weights
    loop = realtime_frame_latency(gen, bench, n_frames=5, repeats=3, read_rate_gbs=2.0)
    assert (loop.backend, loop.frames, loop.warmup_frames, loop.batch, loop.threads) == ("compact-onnx", 15, 5, 1, 1)
    assert loop.weight_bytes == graph_weight_bytes(gen.onnx_path)["total"] and loop.read_rate_gbs == 2.0
    assert loop.frame_ms.shape == (15,) and (loop.frame_ms > 0).all()
    calls = transition_call_latency(TransitionGenerator(sampler), bench, n_frames=5, repeats=2, read_rate_gbs=2.0)
    assert (calls.frames, calls.warmup_frames, calls.frames_per_call) == (10, 5, 5)
    assert calls.backend == "eager-generate_transition" and calls.weight_bytes == weight_bytes(sampler)["total"]


def test_an_older_record_is_described_by_what_it_has_with_no_unknowns_shown():
    older = LatencyRecord("eager-generate_transition", "AMD EPYC", None, 1, 2, 8.517)
    assert older.describe() == "eager-generate_transition: median 8.517 ms/frame (batch 1, 2 thread(s)) on AMD EPYC"
    full = LatencyRecord("x", "Test CPU", 100, 1, 1, 1.0, ms_per_frame_p90=1.5, ms_per_frame_p99=2.0)
    assert full.describe().startswith("x: median 1.000 ms/frame, p90 1.500, p99 2.000 (batch 1, 1 thread(s), 100 frames)")
