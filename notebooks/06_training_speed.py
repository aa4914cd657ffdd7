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
# * to compare runs, the totals here weigh each run's raw logged terms with the *reference*
#   run's effective weights (the same for every run in SI units, the recipe's; under
#   `loss_units="untrained"` each run's own would differ a little with its batch);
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
# True: draw this report again from the runs it committed (their logs, summary, budget and host
# in its data folder), training nothing; false: train every run again. `make reports` sets it.
redraw_committed = False
# Where this report's committed figure data lie ("": reports/<data set>/06_training_speed_data).
committed_dir = ""

# %%
from motion_transition.util.repository import enter_root

enter_root()  # paths are relative to the repository root, wherever Jupyter starts the kernel

import json
from datetime import datetime, timezone
from pathlib import Path

import matplotlib.pyplot as plt
import pandas as pd
from IPython.display import Markdown, display

from motion_transition.util import hardware
from motion_transition.data.datasets import load_motion_data
from motion_transition.training import speed
from motion_transition.training.config import PAPER_SAMPLER_ITERATIONS, TrainConfig
from motion_transition.study.committed import committed_folder
from motion_transition.study.training_plots import compare_runs

out = Path(output_dir)
out.mkdir(parents=True, exist_ok=True)
committed = speed.read_runs(committed_folder(dataset, "standard", out.name, committed_dir)) if redraw_committed else None
if redraw_committed and committed is None:
    raise FileNotFoundError(f"redraw_committed: no committed runs in {committed_folder(dataset, 'standard', out.name, committed_dir)}")

# %% [markdown]
# ## Throughput (from `benchmarks/bench_train.py`)

# %%
if bench_json and Path(bench_json).exists():
    bench = json.loads(Path(bench_json).read_text())
    rows = [{"model": kind, "configuration": name, "batch": r["batch_size"], "threads": r["threads"],
             "precision": r.get("precision_used", r["precision"]),
             "sample-frames a second": round(r["sample_frames_per_second"]),
             "against the reference": f"{r['sample_frames_per_second'] / bench[kind]['reference']:.2f}×"}
            for kind in ("manifold", "sampler") if kind in bench for name, r in bench[kind]["configs"].items()]
    display(Markdown(f"Measured by the benchmark script on {bench['cpu']} ({bench['cpu_count']} cores, native bfloat16: "
                     f"{'yes' if bench['bf16_native'] else 'no'}), data set {bench['dataset']}; the reference is batch "
                     f"32, one thread, float32, the per-frame loss."))
    display(pd.DataFrame(rows).style.hide(axis="index"))
else:
    display(Markdown("No throughput benchmark given (`bench_json`): run `python benchmarks/bench_train.py --json FILE`."))

# %% [markdown]
# ## Loss per minute

# %%
if committed is None:
    # Every iteration logged: a token run (the tiny profile's 3 s) on a busy machine may do only one.
    data = load_motion_data(dataset, data_path, cache_dir=cache_dir)
    base = TrainConfig(kind="sampler", dataset=dataset, data_path=data_path, seed=seed,
                       manifold_checkpoint=manifold_checkpoint, iterations=10**7, lr=1e-3, lr_final=1e-3,
                       betas=(0.9, 0.999), log_every=1, device="cpu")
    runs = {"reference": reference}
    for batch in batch_sizes:
        for rule in learning_rate_rules:
            runs[f"batch {batch}, lr {rule}"] = {**fast, "batch_size": batch, "lr_batch_rule": rule}
    if bf16_check and hardware.cpu_bf16_native():
        for s in (seed, seed + 1):
            runs[f"float32, seed {s}"] = {**fast, "precision": "float32", "seed": s}
            runs[f"bfloat16, seed {s}"] = {**fast, "precision": "bfloat16", "seed": s}
    elif bf16_check:
        display(Markdown("This CPU has no native bfloat16: the bfloat16 check is skipped (precision `auto` is float32 here)."))
    results = {name: speed.train_for_minutes(base, settings, minutes_per_run,
                                             Path(run_root) / name.replace(" ", "_").replace(",", ""), data)
               for name, settings in runs.items()}
    summary, curves = speed.summarise(results, PAPER_SAMPLER_ITERATIONS)
    machine = hardware.hardware_record()
    speed.write_runs(out, summary, curves, minutes_per_run, machine, datetime.now(timezone.utc).isoformat(timespec="seconds"))
    display(Markdown(f"Trained here: {len(runs)} runs of {minutes_per_run:g} min each."))
else:
    summary, curves, machine = committed["summary"], committed["curves"], committed["hardware"]
    minutes_per_run = committed["minutes_per_run"]
    speed.write_runs(out, summary, curves, minutes_per_run, machine, committed["date"], committed["note"])
    display(Markdown(f"**Drawn again from the runs this report committed** ({committed['date'][:10]}): no training "
                     f"here; the figures, budget and host below are those runs'."
                     + (f" The host was {committed['note']}." if committed["note"] else "")))
display(Markdown(f"Each run trained from scratch for {minutes_per_run:g} min of wall clock on {machine['processor']} "
                 f"({machine['cpu_count']} cores, torch {machine['torch']}; native bfloat16: "
                 f"{'yes' if machine['bf16_native'] else 'no'})."))
shown = pd.DataFrame({
    "run": summary["run"], "batch": summary["batch"], "learning rate": summary["lr"].map("{:.2e}".format),
    "precision": summary["precision"], "iterations": summary["iterations"].map("{:,}".format),
    "iterations a second": summary["iterations/s"].map("{:.2f}".format),
    "share of the paper's 300,000": summary["fraction of paper"].map("{:.3%}".format),
    "loss, last quarter (± standard error)": [f"{m:.3f} ± {e:.3f}" for m, e in
                                              zip(summary[speed.LAST_QUARTER], summary[speed.LAST_QUARTER_ERROR])]})
display(shown.style.hide(axis="index"))

# %%
fig, axes = plt.subplots(1, 2, figsize=(13, 4.5), sharey=True)
compare_runs(axes, curves)
axes[0].set(ylabel="total loss (the reference run's scales)", title="loss per wall-clock minute")
axes[1].set(title="loss per iteration")
axes[1].legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0), frameon=False)
plt.tight_layout()
plt.show()

# %% [markdown]
# Faint: the loss of every batch (noisy: a batch's transition length is drawn from 5 to 30
# frames); solid: its running mean. The run lowest on the left panel is the one to train with;
# the right panel shows what each iteration buys. Runs of the same batch, learning rate and seed
# draw the same batches, so per iteration their curves lie on each other (the reference and the
# fast settings at batch 32): the fast settings only run those iterations sooner.

# %% tags=["result-card"]
from motion_transition.study.cards import show_card, speed_card

card = show_card(out, **speed_card(summary, minutes_per_run, machine))
