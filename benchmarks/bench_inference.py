"""Per-frame inference speed of the transition sampler on this CPU, and what bounds it.

Usage: python benchmarks/bench_inference.py [--checkpoint CKPT] [--frames N] [--batches 1,16,256,1024]
                                            [--threads 1,ALL] [--json PATH] [--quick] [--no-compile]

Prints a table and writes a JSON (default build/bench_inference.json):

(a) latency of one character (batch 1) on one thread: median, 90th and 99th percentile over
    ``--frames`` generated frames after warm-up, for the eager model (the
    TransitionGenerator path: ``sampler.step`` + ``state_positions``), the fast path
    (motion_transition.inference.fast.FastStepper), TorchScript (script and trace),
    torch.compile (unless --no-compile; its compile time is reported), the compact graph of
    motion_transition.inference.realtime in PyTorch, and onnxruntime (one intra-op thread, buffers
    bound once: realtime.BoundLoop) on four graphs: ``onnx`` (the exact mirror of the eager
    model), ``compact-onnx`` (the compact graph, float32), ``compact-int8`` (int8 weights, the
    products reading input features float32: the default) and ``compact-int8-all``. Each frame
    is timed alone, wall clock and thread CPU time, by the library's benchmark
    (motion_transition.evaluation.latency.time_frames); the JSON's ``latency_batch1_1thread``
    holds one LatencyRecord per path (its ``as_dict()``: the figures, the CPU, the load average
    before and after, this thread's memory read rate, measured once, and the bytes of weights
    a frame of that path reads, whose quotient is the path's floor), and
    ``amortised_generate`` two more for whole ``generate`` calls spread over their frames;
(b) throughput in character-frames per second at each batch size, on one thread and on all
    cores;
(c) FLOPs per frame from the layer shapes (per component), the matrix-multiply rate of this
    CPU at the model's largest shapes for each batch size (F.linear, i.e. addmm, hot in cache)
    and for the whole sequence of the model's products with its own weights (what one frame's
    GEMMs cost, caches as they are), and efficiency = achieved FLOP/s / attainable;
(d) what bounds batch 1: bytes of weights per frame against the measured memory read and copy
    rates, the number of operator calls per frame (torch.profiler) against the cost of one
    tiny operator call, and for each ONNX graph the bytes of its initializers and the time of
    the same compact graph with 16-wide layers (its operator calls without the weights).

``--checkpoint random`` benchmarks an untrained network of the paper's sizes on the synthetic
22-joint skeleton (latency does not depend on training). The context is a rest pose walking
forward, the target 90 cm ahead; transitions of 60 frames are generated back to back.

Before timing, each path generates a 100-frame transition and its largest difference in
global joint positions from the eager model is printed (PyTorch paths: 0, bit-equal; the
compact graph and ONNX: rounding grown over the transition; int8: the quantization), beside
the eager model's own difference between batch 4 and batch 1 of the same request (its float32
reproducibility).

The machine should be quiet: the load average is recorded at the start and the end, and the
script warns when it is high. A full run takes about five minutes on a quiet machine (about
one of them compiling with torch.compile; --no-compile skips it); the exported ONNX step is
left next to the JSON (bench_inference_*.onnx).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from motion_transition.data import rotations as rot
from motion_transition.data.features import motion_frames
from motion_transition.evaluation.latency import LatencyRecord, measure_read_rate, time_frames
from motion_transition.inference.cost import count_flops, gemm_shapes, graph_weight_bytes, weight_bytes
from motion_transition.inference.export import compile_stepper, export_onnx, script_stepper, trace_stepper
from motion_transition.inference.fast import FastGenerator
from motion_transition.inference.released import REPRODUCTION, default_sampler
from motion_transition.inference.stepper import FastStepper
from motion_transition.models.model import CharacterState, ManifoldConfig, MotionManifold, SamplerConfig, TransitionSampler, state_positions
from motion_transition.inference.realtime import MIN_QUANTIZED_WEIGHTS, BoundLoop, CompactStepper, export_compact_onnx
from motion_transition.data.skeleton import Skeleton, forward_kinematics
from motion_transition.util.hardware import cpu_name, last_level_cache

REPO_ROOT = Path(__file__).resolve().parents[1]
def _default_checkpoint() -> str:
    """The released real-time sampler, else the paper-size one (``inference.released``)."""
    try:
        return str(default_sampler(root=REPO_ROOT))
    except FileNotFoundError:
        return str(REPO_ROOT / REPRODUCTION.format(dataset="bandai-namco-2"))  # load_model says it is missing


DEFAULT_CHECKPOINT = _default_checkpoint()
TRANSITION = 60   # frames per generated transition in the timing loops


# --- setup -------------------------------------------------------------------------------------


def load_model(checkpoint: str) -> TransitionSampler:
    if checkpoint == "random":
        from motion_transition.data.synthetic_body import synthetic_skeleton

        names, parents, offsets = synthetic_skeleton()
        sk = Skeleton(names=list(names), parents=parents, offsets=offsets)
        torch.manual_seed(0)
        return TransitionSampler(sk, MotionManifold(sk, ManifoldConfig()), SamplerConfig()).eval()
    from motion_transition.models.checkpoints import load_sampler

    if not Path(checkpoint).exists():
        sys.exit(f"error: no checkpoint at {checkpoint} (pass --checkpoint PATH, or --checkpoint random for an "
                 f"untrained network of the paper's sizes)")
    return load_sampler(checkpoint)


def walking_context(skeleton: Skeleton, context: int, n_frames: int, speed: float = 1.5):
    """A rest pose sliding forward (+Z) at ``speed`` cm/frame, and the rest pose as target."""
    J = skeleton.num_joints
    quats = torch.zeros(context, J, 4)
    quats[..., 0] = 1.0
    _, pos = forward_kinematics(rot.quat_to_matrix(quats[:1]), torch.zeros(1, 3), skeleton.offsets, skeleton.parents)
    height = float(-pos[..., 1].min())
    roots = torch.zeros(context, 3)
    roots[:, 1] = height
    roots[:, 2] = torch.arange(context, dtype=torch.float32) * speed
    target_root = torch.tensor([0.0, height, float(roots[-1, 2]) + speed * (n_frames + 1)])
    return (quats, roots), (quats[0], target_root)


class Scenario:
    """Start state, warm LSTM state and target of one transition, as tensors of batch ``B``."""

    def __init__(self, sampler: TransitionSampler, batch: int):
        gen = FastGenerator(sampler, backend="eager")
        C = sampler.cfg.context_frames
        ctx, tgt = walking_context(sampler.skeleton, C, TRANSITION)
        ctx = (ctx[0][None].expand(batch, -1, -1, -1), ctx[1][None].expand(batch, -1, -1))
        tgt = (tgt[0][None].expand(batch, -1, -1), tgt[1][None].expand(batch, -1))
        states, target, B, _ = gen.prepare(ctx, tgt, TRANSITION)
        frames = motion_frames(torch.cat((ctx[0], tgt[0][:, None]), 1), torch.cat((ctx[1], tgt[1][:, None]), 1),
                               sampler.skeleton)
        self.target_state = CharacterState.from_frames(frames, C)      # for the eager model
        h, c = sampler.initial_hidden(B)
        with torch.inference_mode():
            for i in range(1, C - 1):
                dt = torch.full((B,), float(C + TRANSITION - i))
                h, c = gen.stepper.observe(*states[i - 1], *target, dt, h, c)
        self.state = tuple(t.contiguous() for t in states[C - 2])
        self.h, self.c = h.contiguous(), c.contiguous()
        self.target = tuple(t.contiguous() for t in target)
        self.dts = [torch.full((B,), float(TRANSITION + 1 - k)) for k in range(TRANSITION)]
        self.batch = B


# --- per-backend frame loops ----------------------------------------------------------------------
# Each is a frame loop for motion_transition.evaluation.latency.time_frames: frame(i) makes frame
# i alone (the part that is timed), before_frame(i) does the untimed bookkeeping between frames
# (a new transition of TRANSITION frames every TRANSITION frames, the last frame's outputs
# carried into the next one's inputs); run(n) makes n frames untimed in between, for the throughput.


class FrameLoop:
    batch = 1

    def mode(self):
        """The autograd mode the frames run in (entered once around a timing, not per frame)."""
        return torch.inference_mode()

    def before_frame(self, i):
        raise NotImplementedError

    def frame(self, i):
        raise NotImplementedError

    def run(self, n):
        with self.mode():
            for i in range(n):
                self.before_frame(i)
                self.frame(i)


class EagerLoop(FrameLoop):
    """The TransitionGenerator path: ``sampler.step`` + ``state_positions``."""

    def __init__(self, sampler: TransitionSampler, sc: "Scenario"):
        self.sampler, self.sc, self.batch = sampler, sc, sc.batch
        self.start = CharacterState(*sc.state)

    def mode(self):
        return torch.no_grad()

    def before_frame(self, i):
        if i % TRANSITION == 0:
            self.state, self.hidden = self.start, (self.sc.h, self.sc.c)

    def frame(self, i):
        self.state, self.hidden, _ = self.sampler.step(self.state, self.sc.target_state, self.sc.dts[i % TRANSITION],
                                                       self.hidden)
        state_positions(self.state, self.sampler.skeleton)


class TorchLoop(FrameLoop):
    """A step module of the FastStepper's signature (the stepper, scripted, traced, compiled, compact)."""

    def __init__(self, step, sc: "Scenario"):
        self.step, self.sc, self.batch = step, sc, sc.batch
        self.out = None

    def before_frame(self, i):
        if i % TRANSITION == 0:
            self.state, self.h, self.c = self.sc.state, self.sc.h, self.sc.c
        else:
            self.state, self.h, self.c = self.out[:6], self.out[6], self.out[7]

    def frame(self, i):
        self.out = self.step(*self.state, *self.sc.target, self.sc.dts[i % TRANSITION], self.h, self.c)


class OnnxLoop(FrameLoop):
    """The deployment loop of onnxruntime (:class:`~motion_transition.inference.realtime.BoundLoop`):
    buffers bound once, each frame's recurrent outputs written into the next frame's inputs."""

    def __init__(self, path, sc: "Scenario", n_threads: int = 1):
        self.loop, self.batch = BoundLoop(path, sc.batch, threads=n_threads), sc.batch
        self.start = ([t.numpy() for t in sc.state], [t.numpy() for t in sc.target], sc.h.numpy(), sc.c.numpy())
        self.dts = [float(d[0]) for d in sc.dts]

    def mode(self):
        return contextlib.nullcontext()

    def before_frame(self, i):
        if i % TRANSITION == 0:
            self.loop.start(*self.start)

    def frame(self, i):
        self.loop.step(self.dts[i % TRANSITION])


def cleanup_latency(generator: FastGenerator, skeleton: Skeleton, context: int, frames: int, warmup: int,
                    read_rate_gbs: float) -> LatencyRecord:
    """The run-time clean-up's own time a frame (:class:`~motion_transition.inference.foot_lock.FootLockStream`:
    the frame-by-frame ease onto the target, the planted feet held by two-bone IK), batch 1, one
    thread, where it has the most to do: a character standing in its rest pose, both feet planted
    in the context and at the target (held wherever the generated frames keep them down), every
    frame eased over the last four. The model's frames are made once, untimed; each transition's stream is
    set up untimed at its start (a game does that once a transition), and each step is timed."""
    from motion_transition.inference.foot_lock import FootLockStream

    (context_q, context_p), (target_q, target_p) = walking_context(skeleton, context, TRANSITION, speed=0.0)
    made = generator.generate((context_q, context_p), (target_q, target_p), TRANSITION)
    made_q = np.asarray(made["local_quats"], np.float64).reshape(TRANSITION, skeleton.num_joints, 4)
    made_p = np.asarray(made["root_positions"], np.float64).reshape(TRANSITION, 3)
    args = (skeleton, context_q.numpy(), context_p.numpy(), target_q.numpy(), target_p.numpy(), TRANSITION)
    streams = {}

    def start(i):
        if i % TRANSITION == 0:
            streams["now"] = FootLockStream(*args, blend_frames=4)

    def step(i):
        streams["now"].step(made_q[i % TRANSITION], made_p[i % TRANSITION])

    return time_frames(step, frames, warmup, backend="clean-up", before_frame=start, read_rate_gbs=read_rate_gbs)


def resized(sampler: TransitionSampler, lstm: bool = False, rest: bool = False) -> TransitionSampler:
    """An untrained sampler of the same skeleton and graph whose LSTM (``lstm``) and/or all
    other layers (``rest``) have the trained model's sizes and the others are 16 wide: with
    neither, the compact graph's cost apart from its weights (operator calls, small kernels,
    the run call); with one, what that part adds."""
    torch.manual_seed(0)
    cfg, mcfg = sampler.cfg, sampler.manifold.cfg
    small = 16
    manifold = MotionManifold(sampler.skeleton, ManifoldConfig(
        latent_size=mcfg.latent_size, experts=mcfg.experts,
        hidden_size=mcfg.hidden_size if rest else small, gate_hidden=mcfg.gate_hidden if rest else small))
    encoding = cfg.encoding_size if (rest or lstm) else small     # the LSTM's input is 3 encodings
    sampler_cfg = SamplerConfig(encoder_hidden=cfg.encoder_hidden if rest else small, encoding_size=encoding,
                                lstm_size=cfg.lstm_size if lstm else small,
                                decoder_hidden=tuple(cfg.decoder_hidden) if rest else (small, small),
                                time_embedding_size=encoding)
    return TransitionSampler(sampler.skeleton, manifold, sampler_cfg).eval()


def latency(loop: FrameLoop, name: str, frames: int, warmup: int, read_rate_gbs: float,
            weights: int | None) -> LatencyRecord:
    """Batch-1 latency of one loop: the library's benchmark (one thread, as main sets it)."""
    with loop.mode():
        return time_frames(loop.frame, frames, warmup, backend=name, batch=loop.batch, threads=1,
                           before_frame=loop.before_frame, weight_bytes=weights, read_rate_gbs=read_rate_gbs)


def throughput(run, batch: int, min_seconds: float, min_frames: int = 3):
    run(2)
    n, elapsed = 0, 0.0
    chunk = 1
    while elapsed < min_seconds or n < min_frames:
        t0 = time.perf_counter()
        run(chunk)
        elapsed += time.perf_counter() - t0
        n += chunk
        chunk = min(chunk * 2, 64)
    return {"frames": n, "seconds": elapsed, "char_frames_per_s": batch * n / elapsed, "ms_per_frame": 1e3 * elapsed / n}


# --- machine measurements ----------------------------------------------------------------------


def time_call(fn, min_seconds: float, min_reps: int = 3) -> float:
    """Median seconds per call over batches of calls lasting at least min_seconds in all."""
    fn()
    times, total = [], 0.0
    reps = 1
    while total < min_seconds or len(times) < min_reps:
        t0 = time.perf_counter()
        for _ in range(reps):
            fn()
        dt = time.perf_counter() - t0
        times.append(dt / reps)
        total += dt
        if dt < 0.01:
            reps *= 2
    return float(np.median(times))


def matmul_rates(sampler, batches, min_seconds: float) -> dict:
    """GFLOP/s of F.linear at the model's largest shapes (hot, same weights each call) and of
    the sequence of all the model's products with distinct weights (one frame's GEMMs)."""
    shapes = gemm_shapes(sampler)
    largest = shapes[:2]
    weights = [[torch.randn(o, i) * 0.01 for _ in range(n)] for i, o, n in shapes]
    out = {}
    for b in batches:
        row = {}
        for i, o, _ in largest:
            x, w, bias = torch.randn(b, i), torch.randn(o, i) * 0.01, torch.zeros(o)
            s = time_call(lambda: F.linear(x, w, bias), min_seconds)
            row[f"linear_{b}x{i}x{o}_gflops"] = 2 * b * i * o / s / 1e9
        xs = [torch.randn(b, i) for i, _, _ in shapes]
        flops = sum(2 * b * i * o * n for i, o, n in shapes)

        def sequence():
            for x, ws in zip(xs, weights):
                for w in ws:
                    F.linear(x, w)

        s = time_call(sequence, min_seconds)
        row["largest_gflops"] = max(v for k, v in row.items() if k.startswith("linear_"))
        row["model_sequence_gflops"] = flops / s / 1e9
        row["model_sequence_ms"] = s * 1e3
        out[b] = row
    return out


def memory_rates(working_set_bytes: int, min_seconds: float) -> dict:
    """GB/s of reading (the library's :func:`~motion_transition.evaluation.latency.measure_read_rate`,
    on torch's threads as they are set) a tensor of the model's weight size — as the weights are
    read at batch 1, from cache where they fit — and one of 512 MiB (DRAM); and of copying
    (read + write) at both sizes."""
    out = {}
    for label, n in (("weights_size", max(1024, working_set_bytes // 4)), ("dram", 128 * 2 ** 20)):
        out[f"read_{label}_gbs"] = measure_read_rate(n * 4, min_seconds, threads=torch.get_num_threads())
        n_copy = n if label == "weights_size" else n // 2      # 2 x 256 MiB for DRAM
        src, dst = torch.ones(n_copy), torch.empty(n_copy)
        s = time_call(lambda: dst.copy_(src), min_seconds)
        out[f"copy_{label}_gbs"] = 2 * n_copy * 4 / s / 1e9
    return out


def op_counts(fns: dict) -> dict:
    """Top-level operator calls of one frame of each function (torch.profiler)."""
    from torch.profiler import ProfilerActivity, profile

    out = {}
    for name, fn in fns.items():
        try:
            fn()
            with profile(activities=[ProfilerActivity.CPU]) as prof:
                fn()
            events = [e for e in prof.events() if e.cpu_parent is None]
            out[name] = {"top_level_ops": len(events), "all_ops": len(prof.events())}
        except Exception as err:  # noqa: BLE001 - the profiler is optional
            out[name] = {"error": f"{type(err).__name__}: {err}"}
    return out


def tiny_op_us(min_seconds: float) -> float:
    """Microseconds of one tiny operator called from Python (dispatch + interpreter)."""
    a = torch.ones(1)
    n = 1000

    def loop():
        for _ in range(n):
            torch.add(a, a)

    return time_call(loop, min_seconds) / n * 1e6


# --- main ----------------------------------------------------------------------------------------


def parse_ints(text: str, all_cores: int) -> list:
    return [all_cores if t.strip().upper() == "ALL" else int(t) for t in text.split(",") if t.strip()]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default=DEFAULT_CHECKPOINT,
                        help="sampler checkpoint, or 'random' (default: the released real-time sampler where "
                             "released, else the paper-size one: %(default)s)")
    parser.add_argument("--frames", type=int, default=2000, help="timed frames for the latency (>= 1000 for the report)")
    parser.add_argument("--batches", default="1,16,256,1024")
    parser.add_argument("--threads", default="1,ALL", help="thread counts for the throughput; ALL = os.cpu_count()")
    parser.add_argument("--json", default=str(REPO_ROOT / "build" / "bench_inference.json"))
    parser.add_argument("--seconds", type=float, default=2.0, help="least seconds per throughput point")
    parser.add_argument("--quick", action="store_true", help="a short run for testing (few frames, batches 1,16)")
    parser.add_argument("--no-compile", action="store_true", help="skip torch.compile (minutes of compilation)")
    parser.add_argument("--compile", action="store_true", help="try torch.compile even with --quick")
    args = parser.parse_args(argv)

    all_cores = os.cpu_count() or 1
    if args.quick:
        args.frames = min(args.frames, 200)
        args.seconds = min(args.seconds, 0.2)
        if args.batches == parser.get_default("batches"):
            args.batches = "1,16"
    batches = parse_ints(args.batches, all_cores)
    threads = sorted(set(parse_ints(args.threads, all_cores)))
    warmup = 20 if args.quick else 100
    try_compile = (args.compile or not args.quick) and not args.no_compile
    measure_s = 0.05 if args.quick else 0.5
    load_start = os.getloadavg()
    if load_start[0] > 0.5:
        print(f"warning: load average {load_start[0]:.2f} at the start: other work shares this CPU, the "
              f"timings are contaminated", file=sys.stderr)

    torch.set_num_threads(1)
    sampler = load_model(args.checkpoint)
    sk = sampler.skeleton
    result = {
        "machine": {"cpu": cpu_name(), "cpu_count": all_cores, "cache": last_level_cache(),
                    "platform": platform.platform(),
                    "python": platform.python_version(), "torch": torch.__version__,
                    "loadavg_start": load_start},
        "checkpoint": args.checkpoint, "joints": sk.num_joints, "blend": sampler.manifold.cfg.blend,
        "transition_frames": TRANSITION, "quick": args.quick,
    }
    try:
        import onnxruntime as ort

        result["machine"]["onnxruntime"] = ort.__version__
    except ImportError:
        ort = None

    stepper = FastStepper(sampler).eval()
    sc1 = Scenario(sampler, 1)

    # --- backends ---
    backends, notes = {}, {}
    backends["eager"] = lambda sc: EagerLoop(sampler, sc)
    backends["fast"] = lambda sc: TorchLoop(stepper, sc)
    t0 = time.perf_counter()
    try:
        scripted = script_stepper(stepper)
        notes["script_build_s"] = time.perf_counter() - t0
        backends["script"] = lambda sc: TorchLoop(scripted, sc)
    except Exception as err:  # noqa: BLE001
        notes["script_error"] = f"{type(err).__name__}: {err}"
    traced = {}

    def trace_backend(sc):
        if sc.batch not in traced:
            traced[sc.batch] = trace_stepper(stepper, sc.batch)
        return TorchLoop(traced[sc.batch], sc)

    try:
        trace_backend(sc1)
        backends["trace"] = trace_backend
    except Exception as err:  # noqa: BLE001
        notes["trace_error"] = f"{type(err).__name__}: {err}"
    compact = CompactStepper(sampler).eval()
    backends["compact"] = lambda sc: TorchLoop(compact, sc)
    # ONNX graphs, run by onnxruntime in the bound loop: the exact mirror of the eager model,
    # the compact graph in float32, in int8 with the feature products float32 (the default)
    # and all in int8
    folder = Path(args.json).parent
    onnx_path = folder / "bench_inference_stepper.onnx"
    onnx_graphs = {"onnx": onnx_path, "compact-onnx": folder / "bench_inference_compact.onnx",
                   "compact-int8": folder / "bench_inference_compact_int8.onnx",
                   "compact-int8-all": folder / "bench_inference_compact_int8_all.onnx"}
    exporters = {"onnx": lambda p: export_onnx(stepper, p),
                 "compact-onnx": lambda p: export_compact_onnx(compact, p),
                 "compact-int8": lambda p: export_compact_onnx(compact, p, weights="int8"),
                 "compact-int8-all": lambda p: export_compact_onnx(compact, p, weights="int8", keep_float=())}
    if ort is not None:
        for name, path in list(onnx_graphs.items()):
            try:
                t0 = time.perf_counter()
                exporters[name](path)
                notes[f"{name}_export_s"] = time.perf_counter() - t0
                backends[name] = lambda sc, n_threads=1, path=path: OnnxLoop(path, sc, n_threads)
            except Exception as err:  # noqa: BLE001
                notes[f"{name}_error"] = f"{type(err).__name__}: {err}"
                del onnx_graphs[name]
    else:
        notes["onnx_error"] = "onnxruntime is not installed"
        onnx_graphs = {}

    # --- equivalence on this checkpoint: a 100-frame transition of each path against the eager one ---
    from motion_transition.inference.transition import TransitionGenerator

    ctx100, tgt100 = walking_context(sk, sampler.cfg.context_frames, 100)
    eager100 = TransitionGenerator(sampler).generate_transition(ctx100, tgt100, 100)["global_positions"]
    equivalence = {}
    for name in ("eager", "trace", "script", "compact") + tuple(onnx_graphs):
        try:
            backend = {"eager": "eager", "compact-int8-all": "compact-int8"}.get(name, name)
            kw = {"onnx_path": onnx_graphs[name]} if name in onnx_graphs else {}
            out = FastGenerator(sampler, backend=backend, **kw).generate(ctx100, tgt100, 100)["global_positions"]
            equivalence["fast" if name == "eager" else name] = float(np.abs(out - eager100).max())
        except Exception as err:  # noqa: BLE001
            equivalence[name] = f"{type(err).__name__}: {err}"
    # the eager model's own float32 reproducibility: the same request at batch 4 (its GEMMs
    # round differently at another batch size) against batch 1, over the same 100 frames
    ctx4 = tuple(np.repeat(np.asarray(a)[None], 4, 0) for a in ctx100)
    tgt4 = tuple(np.repeat(np.asarray(a)[None], 4, 0) for a in tgt100)
    batch4 = TransitionGenerator(sampler).generate_transition(ctx4, tgt4, 100)["global_positions"]
    equivalence["eager_batch4_vs_batch1"] = float(np.abs(batch4 - eager100[None]).max())
    result["equivalence_max_abs_position_difference_cm"] = equivalence
    result["equivalence_max_abs_position_cm"] = float(np.abs(eager100).max())

    # --- (a) latency at batch 1, one thread ---
    print(f"checkpoint {args.checkpoint}: {sk.num_joints} joints, blend by {sampler.manifold.cfg.blend}; "
          f"{all_cores} CPU(s): {cpu_name()}")
    # one thread's read rate from memory, measured once for every record: with the bytes of
    # weights a frame reads (the model's float32 ones; an ONNX graph's initializers) it gives
    # each path's floor
    read_rate = measure_read_rate()
    wbytes = weight_bytes(sampler)
    graph_bytes = {name: graph_weight_bytes(path) for name, path in onnx_graphs.items()}
    frame_weights = {name: graph_bytes[name]["total"] if name in graph_bytes else wbytes["total"] for name in backends}
    lat = {}
    for name, make in backends.items():
        lat[name] = latency(make(sc1), name, args.frames, warmup, read_rate, frame_weights[name])
    if try_compile:
        try:
            compiled = compile_stepper(stepper)
            t0 = time.perf_counter()
            with torch.inference_mode():
                compiled(*sc1.state, *sc1.target, sc1.dts[0], sc1.h, sc1.c)
            notes["compile_s"] = time.perf_counter() - t0
            lat["compile"] = latency(TorchLoop(compiled, sc1), "compile", args.frames, warmup, read_rate,
                                     wbytes["total"])
        except Exception as err:  # noqa: BLE001
            notes["compile_error"] = f"{type(err).__name__}: {err}"[:500]
    else:
        notes["compile_skipped"] = True
    # the whole TransitionGenerator call, amortised per frame (input conversion, warm-up, FK, quats)
    gen_e, gen_f = TransitionGenerator(sampler), FastGenerator(sampler, backend="eager")
    ctx, tgt = walking_context(sk, sampler.cfg.context_frames, TRANSITION)
    calls = 3 if args.quick else 10
    amort = {name: time_frames(lambda i, call=call: call(ctx, tgt, TRANSITION), calls * TRANSITION, TRANSITION,
                               backend=name, frames_per_call=TRANSITION, weight_bytes=wbytes["total"],
                               read_rate_gbs=read_rate)
             for name, call in (("eager-generate_transition", gen_e.generate_transition),
                                ("fast-generate", gen_f.generate))}
    result["latency_batch1_1thread"] = {name: record.as_dict() for name, record in lat.items()}
    result["amortised_generate"] = {name: record.as_dict() for name, record in amort.items()}
    cleanup = cleanup_latency(gen_f, sk, sampler.cfg.context_frames, args.frames, warmup, read_rate)
    result["cleanup_latency"] = cleanup.as_dict()
    print("  largest |global position| difference from the eager model over a 100-frame transition (cm): "
          + ", ".join(f"{k} {v:.2e}" if isinstance(v, float) else f"{k} {v}" for k, v in equivalence.items())
          + f"  (positions up to {result['equivalence_max_abs_position_cm']:.0f} cm)")
    print(f"\n(a) latency per frame, batch 1, 1 thread ({args.frames} frames after {warmup} warm-up; wall clock, "
          f"thread CPU time in brackets; floor: the weights a frame reads at {read_rate:.1f} GB/s, this thread's "
          f"read rate from memory)")
    print(f"  {'backend':16s} {'median ms':>10s} {'p90 ms':>8s} {'p99 ms':>8s}   {'(cpu median':>12s} {'cpu p99)':>9s}"
          f" {'weights MB':>11s} {'floor ms':>9s}")
    for name, r in lat.items():
        print(f"  {name:16s} {r.ms_per_frame_median:10.3f} {r.ms_per_frame_p90:8.3f} {r.ms_per_frame_p99:8.3f}   "
              f"({r.cpu_ms_per_frame_median:11.3f} {r.cpu_ms_per_frame_p99:8.3f}) {r.weight_bytes / 1e6:11.1f} "
              f"{r.read_floor_ms:9.3f}" + ("" if r.quiet else "  (not a quiet host)"))
    print(f"  the run-time clean-up (inference.foot_lock.FootLockStream: the ease onto the target, both feet held), "
          f"on top of a path: {cleanup.ms_per_frame_median:.3f} ms median, p99 {cleanup.ms_per_frame_p99:.3f} ms a frame")
    print(f"  whole generate_transition, per frame: eager {amort['eager-generate_transition'].ms_per_frame_median:.3f} ms, "
          f"fast {amort['fast-generate'].ms_per_frame_median:.3f} ms ({TRANSITION}-frame transitions)")
    torch_variants = {k: v.ms_per_frame_median for k, v in lat.items() if k in ("fast", "script", "trace", "compile")}
    kept = min(torch_variants, key=torch_variants.get)
    result["kept_torch_variant"] = kept
    print(f"  fastest PyTorch variant: {kept}" + (f"; torch.compile took {notes['compile_s']:.0f} s to compile"
                                                 if "compile_s" in notes else ""))

    # --- (b) throughput ---
    thr = {}
    tp_backends = [b for b in ("eager", "fast", "script", "trace", "compact") + tuple(onnx_graphs) if b in backends]
    scenarios = {b: (sc1 if b == 1 else Scenario(sampler, b)) for b in batches}
    for n_threads in threads:
        torch.set_num_threads(n_threads)
        for name in tp_backends:
            for b, sc in scenarios.items():
                make = backends[name]
                loop = make(sc, n_threads) if name in onnx_graphs else make(sc)
                thr.setdefault(str(n_threads), {}).setdefault(name, {})[b] = throughput(loop.run, b, args.seconds)
    torch.set_num_threads(1)
    result["throughput"] = thr
    print("\n(b) throughput, character-frames per second")
    header = "".join(f"{'B=' + str(b):>12s}" for b in batches)
    print(f"  {'threads':>7s} {'backend':16s}{header}")
    for n_threads, per in thr.items():
        for name, row in per.items():
            print(f"  {n_threads:>7s} {name:16s}" + "".join(f"{row[b]['char_frames_per_s']:12.0f}" for b in batches))

    # --- (c) FLOPs, matmul rate, efficiency ---
    flops = count_flops(sampler)
    result["flops_per_frame"] = flops
    print("\n(c) floating-point operations per character-frame (matrix products; element-wise work not counted)")
    for k, v in flops.items():
        print(f"  {k:18s} {v:12,d} FLOP  {v / 1e6:9.3f} M" + (f"   {100 * v / flops['total']:5.1f} %" if k != "total" else ""))
    rates = {}
    for n_threads in threads:
        torch.set_num_threads(n_threads)
        rates[str(n_threads)] = matmul_rates(sampler, batches, measure_s)
    torch.set_num_threads(1)
    result["matmul_gflops"] = rates
    eff = {}
    print("\n  matrix-multiply rate (GFLOP/s): F.linear at the largest shapes (hot) | the model's product sequence;"
          " achieved by the fastest float32 path")
    print(f"  {'threads':>7s} {'B':>6s} {'largest':>9s} {'sequence':>9s} {'seq ms':>8s}   best achieved (backend)   "
          f"eff. vs largest  vs sequence")
    for n_threads in map(str, threads):
        for b in batches:
            r = rates[n_threads][b]
            # float32 paths only: the int8 graphs do other arithmetic (their rates are in (b))
            best_name, best = max(((name, row[b]["char_frames_per_s"]) for name, row in thr[n_threads].items()
                                   if "int8" not in name), key=lambda t: t[1])
            achieved = best * flops["total"] / 1e9
            e = {"best_backend": best_name, "achieved_gflops": achieved,
                 "efficiency_vs_largest": achieved / r["largest_gflops"],
                 "efficiency_vs_sequence": achieved / r["model_sequence_gflops"]}
            eff.setdefault(n_threads, {})[b] = e
            print(f"  {n_threads:>7s} {b:6d} {r['largest_gflops']:9.1f} {r['model_sequence_gflops']:9.1f} "
                  f"{r['model_sequence_ms']:8.3f}   {achieved:8.2f} GFLOP/s ({best_name:16s})   "
                  f"{100 * e['efficiency_vs_largest']:6.1f} %      {100 * e['efficiency_vs_sequence']:6.1f} %")
    result["efficiency"] = eff

    # --- (d) what bounds batch 1 ---
    mem = {}
    for n_threads in threads:
        torch.set_num_threads(n_threads)
        mem[str(n_threads)] = memory_rates(wbytes["total"], measure_s)
    torch.set_num_threads(1)
    overhead = tiny_op_us(measure_s)
    with torch.inference_mode():
        ops = op_counts({
            "eager": lambda: state_positions(sampler.step(CharacterState(*sc1.state), sc1.target_state, sc1.dts[0],
                                                          (sc1.h, sc1.c))[0], sk),
            "fast": lambda: stepper(*sc1.state, *sc1.target, sc1.dts[0], sc1.h, sc1.c),
        })
    graph_nodes = {}
    if 1 in traced:
        graph_nodes["trace"] = sum(1 for _ in traced[1].graph.nodes())
    toy_ms, parts_ms = None, {}
    if onnx_graphs:
        import onnx

        for name, path in onnx_graphs.items():
            graph_nodes[name] = len(onnx.load(str(path)).graph.node)
        for part, sizes in (("16_wide", {}), ("lstm_only", {"lstm": True}), ("all_but_lstm", {"rest": True})):
            model = resized(sampler, **sizes)
            part_path = folder / f"bench_inference_{part}_int8.onnx"
            export_compact_onnx(CompactStepper(model).eval(), part_path, weights="int8",
                                min_quantized_weights=0 if part == "16_wide" else MIN_QUANTIZED_WEIGHTS)
            parts_ms[part] = latency(OnnxLoop(part_path, Scenario(model, 1)), f"compact-int8 {part}", args.frames, warmup,
                                     read_rate, graph_weight_bytes(part_path)["total"]).ms_per_frame_median
            part_path.unlink()
        toy_ms = parts_ms["16_wide"]
    one = mem[str(min(threads))]
    fast_ms = lat["fast"].ms_per_frame_median
    seq_ms = rates[str(min(threads))][1]["model_sequence_ms"]
    floor_cache = wbytes["total"] / (one["read_weights_size_gbs"] * 1e9) * 1e3
    floor_dram = wbytes["total"] / (one["read_dram_gbs"] * 1e9) * 1e3
    dispatch = {k: v.get("top_level_ops", 0) * overhead / 1e3 for k, v in ops.items()}
    best_b1 = min(lat, key=lambda k: lat[k].ms_per_frame_median)
    bound = {
        "weight_bytes": wbytes, "memory_gbs": mem, "tiny_op_us": overhead, "ops_per_frame": ops,
        "weights_read_ms_at_weight_size_rate": floor_cache, "weights_read_ms_at_dram_rate": floor_dram,
        "gemm_sequence_ms_batch1": seq_ms, "dispatch_ms_estimate": dispatch, "graph_nodes": graph_nodes,
        "graph_initializer_bytes": graph_bytes, "compact_graph_16_wide_ms": toy_ms,
        "compact_int8_by_part_ms": parts_ms,
    }
    result["batch1_bound"] = bound
    print("\n(d) what bounds batch 1 (one thread)")
    print(f"  weights read per frame: {wbytes['total'] / 1e6:.1f} MB (LSTM {wbytes['lstm'] / 1e6:.1f} MB = "
          f"4·H·(in+H)·4 B + biases)")
    for n_threads, m in mem.items():
        print(f"  memory, {n_threads} thread(s): read {m['read_weights_size_gbs']:.1f} GB/s at the weights' size, "
              f"{m['read_dram_gbs']:.1f} GB/s at 512 MiB; copy (read + write) {m['copy_weights_size_gbs']:.1f} and "
              f"{m['copy_dram_gbs']:.1f} GB/s")
    print(f"  -> reading the weights once takes {floor_cache:.3f} ms at the weight-size rate, {floor_dram:.3f} ms from DRAM")
    print(f"  the model's GEMMs alone (batch 1, its own shapes and weights): {seq_ms:.3f} ms")
    for k, v in ops.items():
        if "top_level_ops" in v:
            print(f"  {k}: {v['top_level_ops']} top-level operator calls per frame x {overhead:.2f} us (one tiny op) "
                  f"~ {dispatch[k]:.3f} ms of dispatch")
    if graph_nodes:
        print("  graph nodes per frame: " + ", ".join(f"{k} {v}" for k, v in graph_nodes.items()))
    for name, b in graph_bytes.items():
        print(f"  {name}: {b['total'] / 1e6:.1f} MB of initializers per frame ("
              + ", ".join(f"{k} {v / 1e6:.1f} MB" for k, v in b.items() if k != "total")
              + f") = {b['total'] / (one['read_dram_gbs'] * 1e9) * 1e3:.3f} ms at the DRAM read rate")
    if toy_ms is not None:
        print(f"  the compact int8 graph with 16-wide layers (its operator calls, no weights to speak of): {toy_ms:.3f} ms;"
              f" with only the LSTM at the model's size {parts_ms['lstm_only']:.3f} ms, with all but the LSTM "
              f"{parts_ms['all_but_lstm']:.3f} ms")
    rest = fast_ms - seq_ms
    verdict = ("memory: the frame is dominated by streaming the weights (the LSTM's above all) through the GEMVs"
               if seq_ms >= 0.5 * fast_ms else
               "overhead: operator dispatch and small element-wise kernels cost more than the weights' GEMVs")
    note = (f"batch 1, fast path: {fast_ms:.3f} ms/frame (best backend {best_b1}: {lat[best_b1].ms_per_frame_median:.3f} ms); "
            f"its GEMVs take {seq_ms:.3f} ms (weights {wbytes['total'] / 1e6:.1f} MB: {floor_cache:.3f} ms at the measured "
            f"read rate), the remaining {rest:.3f} ms is the ~{ops.get('fast', {}).get('top_level_ops', '?')} other "
            f"operator calls (dispatch ~{dispatch.get('fast', 0):.3f} ms). Bound by {verdict}.")
    if best_b1 in graph_bytes and toy_ms is not None:
        b = graph_bytes[best_b1]["total"]
        stream = b / (one["read_dram_gbs"] * 1e9) * 1e3
        note += (f" Fastest: {best_b1}, {lat[best_b1].ms_per_frame_median:.3f} ms, {'within' if lat[best_b1].ms_per_frame_median <= 1.0 else 'above'}"
                 f" the 1 ms goal: its graph reads {b / 1e6:.1f} MB of weights a frame ({stream:.3f} ms at the "
                 f"{one['read_dram_gbs']:.1f} GB/s this core reads from memory) and the same graph with 16-wide layers "
                 f"takes {toy_ms:.3f} ms (operator calls); {stream + toy_ms:.3f} ms together, the remaining "
                 f"{lat[best_b1].ms_per_frame_median - stream - toy_ms:.3f} ms is the int8 kernels' own work beyond streaming "
                 f"their weights (quantizing each activation, the integer products, rescaling).")
    note += (f" The paper reports 2.1 ms per frame on an RTX 2080 GPU + AMD 3950X; this CPU at batch 1: "
             f"{lat[best_b1].ms_per_frame_median:.3f} ms ({best_b1}), and it amortises a frame over a batch: "
             f"{max(r[max(batches)]['char_frames_per_s'] for per in thr.values() for r in per.values()):.0f} "
             f"character-frames/s at batch {max(batches)}.")
    result["note"] = note
    print("  " + note)
    result["notes"] = notes
    result["machine"]["loadavg_end"] = os.getloadavg()
    # the run's own multi-threaded phases raise the 1-minute load to about their thread count
    if result["machine"]["loadavg_end"][0] > max(threads) + 0.5:
        print(f"warning: load average {result['machine']['loadavg_end'][0]:.2f} at the end: timings contaminated",
              file=sys.stderr)
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1, default=str))
    print(f"\nwrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
