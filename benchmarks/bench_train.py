"""Training throughput of the manifold and the sampler, in sample-frames per second.

Usage: python benchmarks/bench_train.py [--quick] [--json OUT] [--dataset NAME --data PATH]
                                        [--kinds manifold,sampler] [--iterations N] [--sweep NAME]

A batch of B windows of T frames is B*T sample-frames: the manifold's windows are its 25-frame
rollouts; the sampler's are its 10 context frames, a transition of ``--transition`` frames
(17, the middle of the paper's 5-30, fixed so that every configuration does the same work)
and the target. Every configuration trains the paper's model (float32 weights) with the same
seed on the same data, one after the other in this process, so their ratios are honest on a
shared machine; ``two runs side by side`` starts two one-thread processes of the ``fast``
configuration at once and adds their throughputs.

``reference`` is the loop as the study first ran it: float32, one thread, batch 32, the
per-frame sampler loss. ``fast`` is what the ``full`` profile uses now (read from
:mod:`motion_transition.study.profiles`, so the two cannot drift apart). ``--quick`` divides every
batch by 8, times one iteration and does not compile (``compile_step``): it checks that the
script runs, its figures mean little. A compiled configuration pays its compilation in the
warm-up iterations (``warmup_seconds``), outside the timed ones.

``--sweep z_target`` answers the sweeps' question instead: at the sampler size and training
settings of that sweep's ``full`` profile (read from
:mod:`motion_transition.study.sweep_variants`), is one run on two threads or two one-thread runs
side by side the faster way through a sweep? (``sweep_side_by_side_gain``: the pair's summed
throughput over the one run's.)

The JSON: ``{"manifold"|"sampler": {"reference": sps, "fast": sps, "speedup": x,
"configs": {name: {... "sample_frames_per_second": sps}}}, "cpu": ..., "bf16_native": bool}``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

from motion_transition.util import atomic, hardware
from motion_transition.data.datasets import load_motion_data
from motion_transition.study.profiles import PROFILES, default_data_path
from motion_transition.training.config import TrainConfig
from motion_transition.training.trainer import Trainer

REPO_ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK = {"manifold": "01_manifold", "sampler": "02_sampler"}
SPEED_FIELDS = ("batch_size", "threads", "precision", "fused_step", "compile_step")


def fast_settings(kind: str) -> dict:
    """The speed settings of the ``full`` profile's training notebook for ``kind``."""
    notebook = PROFILES["full"]["notebooks"][NOTEBOOK[kind]]
    return {k: notebook[k] for k in SPEED_FIELDS if k in notebook}


def configurations(kind: str) -> dict[str, dict]:
    """Named speed settings, each one change away from the reference, then the fast one."""
    reference = {"batch_size": 32, "threads": 1, "precision": "float32", "fused_step": False}
    fast = {**reference, **fast_settings(kind)}
    configs = {
        "reference": reference,
        "two threads": {**reference, "threads": 2},
        "batch 256": {**reference, "batch_size": 256},
    }
    if fast["batch_size"] not in (32, 256):  # the fast configuration's own batch, one change away
        configs[f"batch {fast['batch_size']}"] = {**reference, "batch_size": fast["batch_size"]}
    if kind == "sampler":
        configs["fused step"] = {**reference, "fused_step": True}
        configs["fused, compiled step"] = {**reference, "fused_step": True, "compile_step": True}
    configs["fast"] = fast
    if fast.get("compile_step"):  # what compilation buys at the fast configuration's batch
        configs["fast, eager"] = {**fast, "compile_step": False}
    if hardware.cpu_bf16_native():  # what bfloat16 buys, where "auto" chooses it
        configs["fast, float32"] = {**fast, "precision": "float32"}
    return configs


def sweep_settings(sweep: str) -> dict:
    """The training settings of ``sweep``'s ``full`` profile, with its sampler size."""
    from motion_transition.study.sweep_variants import SWEEP_PROFILES, scaled_sizes

    profile = SWEEP_PROFILES["full"]
    settings = {k: profile["parameters"][k] for k in SPEED_FIELDS if k in profile["parameters"]}
    scale = profile.get("scale", {}).get(sweep)
    if scale:
        settings["model"] = scaled_sizes(scale)
    return settings


def make_trainer(kind: str, settings: dict, data, manifold_path: str, transition: int, run_dir: str, quick: bool):
    batch = max(2, settings["batch_size"] // 8) if quick else settings["batch_size"]
    base = dict(kind=kind, dataset=data.name, run_dir=run_dir, seed=0, batch_size=batch, threads=settings["threads"],
                model=settings.get("model", {}),
                precision=settings["precision"], fused_step=settings.get("fused_step", True),
                # --quick (CI) skips the minute of compilation; tests/test_recipe.py checks the compiled step
                compile_step=settings.get("compile_step", False) and not quick, progress=False,
                device="cpu")
    if kind == "manifold":
        base.update(stage1_iterations=10**6, stage2_iterations=0, ss_epochs=0.0)
    else:
        base.update(iterations=10**6, manifold_checkpoint=manifold_path, min_transition=transition,
                    max_transition=transition, lr=1e-3, lr_final=1e-3, betas=(0.9, 0.999))
    trainer = Trainer(TrainConfig(**base), data)
    trainer.measure_loss_scales()
    trainer.model.train()
    return trainer


def frames_per_iteration(trainer: Trainer, transition: int) -> int:
    cfg = trainer.config
    if cfg.kind == "manifold":
        return cfg.batch_size * cfg.sequence_length
    return cfg.batch_size * (trainer.model.cfg.context_frames + transition + 1)


def measure(kind, settings, data, manifold_path, transition, iterations, warmup, quick) -> dict:
    threads_before = torch.get_num_threads()
    with tempfile.TemporaryDirectory() as run_dir:
        trainer = make_trainer(kind, settings, data, manifold_path, transition, run_dir, quick)
        start = time.perf_counter()
        for _ in range(warmup):
            trainer.train_step()
        warmup_seconds = time.perf_counter() - start
        start = time.perf_counter()
        for _ in range(iterations):
            trainer.train_step()
        seconds = time.perf_counter() - start
    torch.set_num_threads(threads_before)
    frames = frames_per_iteration(trainer, transition) * iterations
    result = {**settings, "batch_size": trainer.config.batch_size, "precision_used": trainer.precision,
              "iterations": iterations, "seconds": round(seconds, 3),
              "warmup_iterations": warmup, "warmup_seconds": round(warmup_seconds, 3),
              "iterations_per_second": round(iterations / seconds, 4),
              "sample_frames_per_second": round(frames / seconds, 1)}
    del trainer
    release_memory()
    return result


def release_memory() -> None:
    """Free the last configuration's model, optimiser and autograd buffers before the next is
    built: a sampler at batch 256 holds gigabytes, and one process measures them all (with the
    two side-by-side workers beside it)."""
    import ctypes
    import gc

    gc.collect()
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)  # glibc keeps freed arenas otherwise
    except (OSError, AttributeError):
        pass


PROFILE_SCOPES = ("train.data", "train.forward", "sampler.encoders", "sampler.lstm", "sampler.parse_decoder",
                  "sampler.frozen_decoder", "train.losses", "train.fk", "train.backward", "train.optimizer")


def profile_iteration(kind, settings, data, manifold_path, transition, iterations, quick) -> dict:
    """Where the time of an iteration goes, by the scopes the training code labels (ms per
    iteration; the ``sampler.*`` and ``train.losses`` scopes lie inside ``train.forward``)."""
    from torch.profiler import ProfilerActivity, profile

    with tempfile.TemporaryDirectory() as run_dir:
        trainer = make_trainer(kind, settings, data, manifold_path, transition, run_dir, quick)
        trainer.train_step()
        start = time.perf_counter()
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            for _ in range(iterations):
                trainer.train_step()
        wall = (time.perf_counter() - start) / iterations
    totals = {e.key: e.cpu_time_total / 1000.0 / iterations for e in prof.key_averages() if e.key in PROFILE_SCOPES}
    return {"iteration_ms": round(1000 * wall, 1),
            "scopes_ms": {k: round(totals[k], 1) for k in PROFILE_SCOPES if k in totals}}


def manifold_checkpoint(data, path: Path):
    """An untrained paper-size manifold with the data's statistics: as costly as a trained one."""
    with tempfile.TemporaryDirectory() as run_dir:
        trainer = Trainer(TrainConfig(kind="manifold", dataset=data.name, run_dir=run_dir, progress=False,
                                      device="cpu"), data)
        trainer.export(path)


def side_by_side(args, kind: str, settings: dict, manifold_path: str) -> dict:
    """Two one-thread processes of ``settings`` started together; their throughputs added."""
    one_thread = {**settings, "threads": 1}
    command = [sys.executable, __file__, "--worker", kind, "--worker-settings", json.dumps(one_thread),
               "--manifold", manifold_path, "--dataset", args.dataset, "--data", args.data,
               "--iterations", str(args.iterations), "--transition", str(args.transition)]
    if args.quick:
        command.append("--quick")
    workers = [subprocess.Popen(command, stdout=subprocess.PIPE, text=True) for _ in range(2)]
    results = []
    for worker in workers:
        out, _ = worker.communicate()
        if worker.returncode:
            raise SystemExit(f"bench_train: a side-by-side worker failed (exit {worker.returncode})")
        results.append(json.loads(out.strip().splitlines()[-1]))
    total = sum(r["sample_frames_per_second"] for r in results)
    return {**results[0], "processes": 2, "per_process": [r["sample_frames_per_second"] for r in results],
            "sample_frames_per_second": round(total, 1)}


def sweep_benchmark(args, report, data, manifold_path) -> int:
    """One two-thread run of the sweep's settings, then two one-thread runs side by side."""
    settings = sweep_settings(args.sweep)
    one_run = measure("sampler", {**settings, "threads": 2}, data, manifold_path, args.transition,
                      args.iterations, args.warmup, args.quick)
    pair = side_by_side(args, "sampler", settings, manifold_path)
    gain = pair["sample_frames_per_second"] / one_run["sample_frames_per_second"]
    report["sweep"] = {"name": args.sweep, "settings": settings, "one run, two threads": one_run,
                       "two runs side by side": pair, "sweep_side_by_side_gain": round(gain, 3)}
    size = settings.get("model", {}).get("lstm_size", "the paper's")
    print(f"sweep {args.sweep} (LSTM {size}, batch {one_run['batch_size']}, {args.iterations} timed iterations):")
    print(f"  one run, two threads        {one_run['sample_frames_per_second']:10.0f} sample-frames/s "
          f"({one_run['seconds'] / args.iterations:.2f} s an iteration)")
    print(f"  two runs side by side       {pair['sample_frames_per_second']:10.0f} sample-frames/s "
          f"({', '.join(f'{x:.0f}' for x in pair['per_process'])} each)")
    print(f"  side by side / one run      {gain:10.2f}x")
    print(f"cpu: {report['cpu']} ({report['cpu_count']} cores), bf16 native: {report['bf16_native']}")
    if args.json:
        atomic.write_text(args.json, json.dumps(report, indent=1) + "\n")
        print(f"wrote {args.json}")
    return 0


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="batches / 8, one timed iteration (CI)")
    parser.add_argument("--json", type=Path, help="write the figures to this JSON file (atomically)")
    parser.add_argument("--dataset", default="synthetic", help="data set (default: synthetic)")
    parser.add_argument("--data", default=None, help="its path (default: the profile's default path)")
    parser.add_argument("--cache-dir", default="build/cache")
    parser.add_argument("--kinds", default="manifold,sampler")
    parser.add_argument("--iterations", type=int, default=None, help="timed iterations per configuration")
    parser.add_argument("--warmup", type=int, default=None, help="untimed iterations first")
    parser.add_argument("--transition", type=int, default=17, help="sampler transition length (frames)")
    parser.add_argument("--no-side-by-side", action="store_true")
    parser.add_argument("--sweep", help="only time a sweep's settings: one two-thread run against two one-thread runs")
    parser.add_argument("--profile", action="store_true",
                        help="also profile the fast sampler configuration by labelled scope (under the profiler)")
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    parser.add_argument("--worker-settings", help=argparse.SUPPRESS)
    parser.add_argument("--manifold", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    args.data = args.data or default_data_path(args.dataset)
    args.iterations = args.iterations or (1 if args.quick else 5)
    args.warmup = args.warmup if args.warmup is not None else (1 if args.quick else 2)
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    os.chdir(REPO_ROOT)
    try:
        data = load_motion_data(args.dataset, args.data, cache_dir=args.cache_dir)
    except (FileNotFoundError, ValueError) as error:
        print(f"bench_train: cannot load {args.dataset} from {args.data}: {error}", file=sys.stderr)
        return 2
    if args.worker:
        result = measure(args.worker, json.loads(args.worker_settings), data, args.manifold, args.transition,
                         args.iterations, args.warmup, args.quick)
        print(json.dumps(result))
        return 0
    report = {"cpu": hardware.cpu_name(), "bf16_native": hardware.cpu_bf16_native(),
              "cpu_count": os.cpu_count(), "torch": torch.__version__, "dataset": data.name,
              "quick": args.quick, "transition_frames": args.transition}
    with tempfile.TemporaryDirectory() as scratch:
        manifold_path = str(Path(scratch) / "manifold.pt")
        manifold_checkpoint(data, Path(manifold_path))
        if args.sweep:
            return sweep_benchmark(args, report, data, manifold_path)
        for kind in args.kinds.split(","):
            results = {}
            for name, settings in configurations(kind).items():
                results[name] = measure(kind, settings, data, manifold_path, args.transition, args.iterations,
                                        args.warmup, args.quick)
                print(f"{kind:9s} {name:22s} {results[name]['sample_frames_per_second']:10.0f} sample-frames/s",
                      flush=True)
            if not args.no_side_by_side:
                results["two runs side by side"] = side_by_side(args, kind, configurations(kind)["fast"], manifold_path)
                print(f"{kind:9s} {'two runs side by side':22s} "
                      f"{results['two runs side by side']['sample_frames_per_second']:10.0f} sample-frames/s", flush=True)
            if args.profile and kind == "sampler":
                # eager: the profiler does not see the labelled scopes inside a compiled graph
                eager_fast = {**configurations(kind)["fast"], "compile_step": False}
                report["sampler_profile"] = profile_iteration(kind, eager_fast, data, manifold_path,
                                                              args.transition, max(1, args.iterations // 2), args.quick)
            reference = results["reference"]["sample_frames_per_second"]
            fast = results["fast"]["sample_frames_per_second"]
            report[kind] = {"reference": reference, "fast": fast, "speedup": round(fast / reference, 2),
                            "configs": results}
    print()
    print(f"{'kind':9s} {'configuration':22s} {'batch':>5s} {'thr':>3s} {'precision':>9s} {'sample-frames/s':>15s} "
          f"{'x reference':>11s}")
    for kind in args.kinds.split(","):
        for name, r in report[kind]["configs"].items():
            print(f"{kind:9s} {name:22s} {r['batch_size']:5d} {r['threads']:3d} {r.get('precision_used', r['precision']):>9s} "
                  f"{r['sample_frames_per_second']:15.0f} {r['sample_frames_per_second'] / report[kind]['reference']:11.2f}")
    print(f"cpu: {report['cpu']} ({report['cpu_count']} cores), bf16 native: {report['bf16_native']}")
    if "sampler_profile" in report:
        prof = report["sampler_profile"]
        print(f"\nwhere a fast sampler iteration goes ({prof['iteration_ms']:.0f} ms under the profiler):")
        for scope, ms in prof["scopes_ms"].items():
            print(f"  {scope:24s} {ms:9.1f} ms  {100 * ms / prof['iteration_ms']:5.1f} %")
    if args.json:
        atomic.write_text(args.json, json.dumps(report, indent=1) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
