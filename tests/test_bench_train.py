"""The training benchmark runs end to end on the synthetic set (--quick: its figures mean
little) and writes the JSON the README and notebook 06 read."""

import json
import subprocess
import sys
from pathlib import Path

from motion_transition.study.profiles import PROFILES

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_train.py"


def test_quick_benchmark_writes_every_configuration_and_the_profile(tmp_path):
    out = tmp_path / "bench.json"
    done = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--profile", "--json", str(out),
                           "--data", str(tmp_path / "synthetic"), "--cache-dir", str(tmp_path / "cache")],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    report = json.loads(out.read_text())
    assert set(report) >= {"manifold", "sampler", "cpu", "bf16_native", "sampler_profile"}
    for kind in ("manifold", "sampler"):
        entry = report[kind]
        assert {"reference", "fast", "two runs side by side"} <= set(entry["configs"])
        assert entry["reference"] == entry["configs"]["reference"]["sample_frames_per_second"] > 0
        assert entry["speedup"] == round(entry["fast"] / entry["reference"], 2)
        fast = entry["configs"]["fast"]
        notebook = PROFILES["full"]["notebooks"]["01_manifold" if kind == "manifold" else "02_sampler"]
        assert fast["threads"] == notebook["threads"] and fast["precision"] == notebook["precision"]
    assert "sampler.lstm" in report["sampler_profile"]["scopes_ms"]
    assert "sample-frames/s" in done.stdout


def test_sweep_benchmark_times_the_sweeps_settings_both_ways(tmp_path):
    from motion_transition.study.sweep_variants import SWEEP_PROFILES

    out = tmp_path / "sweep.json"
    done = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--sweep", "z_target", "--json", str(out),
                           "--data", str(tmp_path / "synthetic"), "--cache-dir", str(tmp_path / "cache")],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    sweep = json.loads(out.read_text())["sweep"]
    profile = SWEEP_PROFILES["full"]
    assert sweep["settings"]["model"]["lstm_size"] == profile["scale"]["z_target"]
    one_run, pair = sweep["one run, two threads"], sweep["two runs side by side"]
    assert one_run["threads"] == 2 and pair["threads"] == 1 and pair["processes"] == 2
    assert one_run["fused_step"] == pair["fused_step"] == profile["parameters"]["fused_step"]
    assert pair["sample_frames_per_second"] == round(sum(pair["per_process"]), 1)
    assert sweep["sweep_side_by_side_gain"] == round(pair["sample_frames_per_second"]
                                                     / one_run["sample_frames_per_second"], 3)
    assert "side by side / one run" in done.stdout
