# %% [markdown]
# # 06 · Training speed: loss reached per wall-clock minute
#
# The paper trains its sampler for 300,000 iterations at batch 32 on a GPU (about a day); this
# study mostly has two CPU cores. `benchmarks/bench_train.py` measures the throughput of each
# speed setting in sample-frames per second; this notebook checks that the fast configuration
# of the `full` profile also *learns* faster: each configuration below trains the sampler from
# scratch on the same frozen manifold for the same wall-clock budget, and the loss is plotted
# against minutes, not iterations.
#
# Choices made here (parameters below):
#
# * the reference is the loop as the study first ran it: batch 32, one thread, float32, the
#   per-frame loss (`fused_step=False`);
# * the learning rate of a larger batch follows `lr_batch_rule`: `sqrt` multiplies the paper's
#   1e-3 by `sqrt(batch / 32)` (the square-root rule for Adam, Malladi et al. 2022), `linear`
#   by `batch / 32`, `none` keeps it; the runs compare the rules in `learning_rate_rules` at
#   each batch size in `batch_sizes`, all with the fast settings (threads, fused step);
# * each run divides its loss terms by their untrained values on its own batch; to compare runs,
#   the totals here re-weight the raw logged terms with the *reference* run's scales;
# * bfloat16 is compared with float32 over two seeds where the CPU has it natively (AMX or
#   AVX512-BF16); elsewhere it is emulated, hundreds of times slower, and skipped.

# %% tags=["parameters"]
dataset = "synthetic"
data_path = "build/synthetic"
output_dir = "reports/synthetic/06_training_speed_data"
profile = "tiny"
seed = 0
cache_dir = "build/cache"
manifold_checkpoint = "build/runs/synthetic/manifold/checkpoint.pt"
run_root = "build/runs/synthetic/speed"
minutes_per_run = 0.05
reference = {"batch_size": 32, "threads": 1, "precision": "float32", "fused_step": False, "lr_batch_rule": "none"}
fast = {"batch_size": 256, "threads": 2, "precision": "auto", "fused_step": True, "lr_batch_rule": "sqrt"}
learning_rate_rules = ["none", "sqrt", "linear"]
# The fast settings are also run at these batch sizes (each with every rule above).
batch_sizes = [256]
bf16_check = True
# JSON written by benchmarks/bench_train.py ("" = none).
bench_json = ""

# %%
from motion_transition.util.repository import enter_root

enter_root()  # paths are relative to the repository root, wherever Jupyter starts the kernel

import json
from pathlib import Path

import matplotlib.pyplot as plt
import pandas as pd
from IPython.display import Markdown, display

from motion_transition.util import hardware
from motion_transition.training import speed
from motion_transition.data.datasets import load_motion_data
from motion_transition.training.config import PAPER_SAMPLER_ITERATIONS, TrainConfig

out = Path(output_dir)
out.mkdir(parents=True, exist_ok=True)
data = load_motion_data(dataset, data_path, cache_dir=cache_dir)
machine = hardware.hardware_record()
pd.Series(machine)

# %% [markdown]
# ## Throughput (from `benchmarks/bench_train.py`)

# %%
if bench_json and Path(bench_json).exists():
    bench = json.loads(Path(bench_json).read_text())
    rows = [{"model": kind, "configuration": name, "batch": r["batch_size"], "threads": r["threads"],
             "precision": r.get("precision_used", r["precision"]), "sample-frames/s": r["sample_frames_per_second"],
             "× reference": r["sample_frames_per_second"] / bench[kind]["reference"]}
            for kind in ("manifold", "sampler") if kind in bench for name, r in bench[kind]["configs"].items()]
    display(Markdown(f"Measured on {bench['cpu']} ({bench['cpu_count']} cores, bf16 native: {bench['bf16_native']}), "
                     f"data set {bench['dataset']}."))
    display(pd.DataFrame(rows).round(2))
else:
    print("no benchmark JSON given: run python benchmarks/bench_train.py --json FILE")

# %% [markdown]
# ## Loss per minute

# %%
# Every iteration logged: a token run (the tiny profile's 3 s) on a busy machine may do only one.
base = TrainConfig(kind="sampler", dataset=dataset, data_path=data_path, seed=seed, manifold_checkpoint=manifold_checkpoint,
                   iterations=10**7, lr=1e-3, lr_final=1e-3, betas=(0.9, 0.999), log_every=1, device="cpu")
runs = {"reference": reference}
for batch in batch_sizes:
    for rule in learning_rate_rules:
        runs[f"batch {batch}, lr {rule}"] = {**fast, "batch_size": batch, "lr_batch_rule": rule}
if bf16_check and hardware.cpu_bf16_native():
    for s in (seed, seed + 1):
        runs[f"float32, seed {s}"] = {**fast, "precision": "float32", "seed": s}
        runs[f"bfloat16, seed {s}"] = {**fast, "precision": "bfloat16", "seed": s}
elif bf16_check:
    print("this CPU has no native bfloat16: the bfloat16 check is skipped (precision 'auto' is float32 here)")

results = {}
for name, settings in runs.items():
    run_dir = Path(run_root) / name.replace(" ", "_").replace(",", "")
    results[name] = speed.train_for_minutes(base, settings, minutes_per_run, run_dir, data)
    r = results[name]
    print(f"{name}: {r['iterations']} iterations in {r['training_seconds']:.0f} s, lr {r['lr']:.2e}, {r['precision']}")

# %%
# One scale for every run: the reference run's effective weights (the same for all in SI units).
weights = results["reference"]["effective_weights"]
summary, curves = [], []
for name, r in results.items():
    log = r["log"]
    log["total"] = speed.comparable_total(log, weights)
    curves.append(log.assign(run=name))
    tail = log[log["minutes"] >= 0.75 * log["minutes"].max()]
    summary.append({"run": name, "batch": r["batch_size"], "lr": r["lr"], "precision": r["precision"],
                    "iterations": r["iterations"], "iterations/s": r["iterations_per_second"],
                    "fraction of paper": r["iterations"] / PAPER_SAMPLER_ITERATIONS,
                    "loss, last quarter of the budget": tail["total"].mean()})
summary = pd.DataFrame(summary)
pd.concat(curves).to_csv(out / "loss_per_minute.csv", index=False)
summary.to_csv(out / "summary.csv", index=False)
summary

# %%
fig, axes = plt.subplots(1, 2, figsize=(13, 4.5))
for name, r in results.items():
    log = r["log"]
    by_minute = speed.binned(log["minutes"], log["total"])
    by_step = speed.binned(log["step"], log["total"])
    axes[0].plot(by_minute["x"], by_minute["y"], marker="o", ms=3, label=name)
    axes[1].plot(by_step["x"], by_step["y"], marker="o", ms=3, label=name)
axes[0].set(xlabel="wall-clock minutes of training", ylabel="total loss (reference scales)", yscale="log",
            title="loss per minute")
axes[1].set(xlabel="iteration", yscale="log", title="loss per iteration")
axes[0].legend(fontsize=8)
plt.tight_layout()
plt.show()

# %% [markdown]
# Each curve is the per-batch loss averaged in 12 equal bins (a batch's loss is noisy: its
# transition length is drawn from 5 to 30 frames). The run that is lowest on the left panel is
# the one to train with; the right panel shows what each iteration buys. The verdict:

# %%
best = summary.loc[summary["loss, last quarter of the budget"].idxmin()]
reference_loss = summary.set_index("run").loc["reference", "loss, last quarter of the budget"]
display(Markdown(
    f"After {minutes_per_run:g} min per run on {machine['processor']}, the lowest loss is **{best['run']}** "
    f"({best['loss, last quarter of the budget']:.3f} against the reference's {reference_loss:.3f}). "
    f"Each run is {100 * summary['fraction of paper'].max():.3f} % or less of the paper's "
    f"{PAPER_SAMPLER_ITERATIONS:,} iterations: this compares how fast training starts, not where it ends."))
