# %% [markdown]
# # 07 · How small can the sampler be? The quality–latency frontier
#
# **The paper has no such sweep**: it trains one sampler (LSTM 1024, encoders 512 → 256) and
# reports its speed on a GPU. A game team needs the other axis: what a smaller sampler costs in
# quality, and what it saves per character and frame on a CPU. Each variant is one full
# training of the sampler (notebook 02 with other parameters, run by `motion_transition.sweeps`)
# with the same recipe, data, frozen manifold and budget; its report times the real-time path
# (the compact graph with int8 weights in onnxruntime's bound-buffer loop, batch 1, one
# thread) on the machine it ran on.
#
# | variant | what it tests |
# |---|---|
# | `paper-s0`, `paper-s1` | the paper's sampler, two seeds: the **seed spread** (`paper-s0` is the paper-size check of notebooks 04 and 05, `paper@1024-s0`, copied, not retrained) |
# | `lstm=512` | LSTM 512 with the encoders and the encoding (and so `z_dt`) halved: the scale the `full` budget runs notebooks 04 and 05 at, so their `paper-s0` is copied here |
# | `lstm=256` | LSTM 256, encoders and encoding a quarter of the paper's |
# | `lstm=512-s1..s2`, `lstm=256-s1..s2` | seeds 1 and 2 of the smaller sizes, the seed spread at each size (LSTM 512's are the scaled sweeps' `paper-s1`, `paper-s2`, copied) |
#
# The decoder keeps the paper's widths (512, 256) in every variant, so the sweep isolates the
# recurrent core and its inputs.

# %% tags=["parameters"]
dataset = "synthetic"
data_path = "build/synthetic"
output_dir = "reports/synthetic/07_size_sweep_data"
# Set by the runner: the reports folder of this run, where the variants publish.
reports_dir = "reports"
profile = "tiny"
seed = 0
# The sweep's budget ("tiny" or "full"), variant names ([] = the budget's list), overrides
# (None = the budget's value) and whether to run first: as in notebooks 04 and 05.
profile_budget = "tiny"
variants = []
iterations = None
batch_size = None
manifold_checkpoint = None
run_sweeps = True
# Simulated null comparisons behind each threshold of the effect rule.
rule_draws = 20000
# The per-frame budget a game team would hold the sampler to (ms, one character, one thread).
budget_ms = 1.0
# The latencies timed here: rounds over the variants in turn, each turn 20 transitions of 30 frames.
# 0 while other runs train: keep the latencies an earlier, quiet run of this notebook timed.
latency_rounds = 10

# %%
from motion_transition.util.repository import enter_root

enter_root()  # paths are relative to the repository root, wherever Jupyter starts the kernel

import matplotlib.pyplot as plt
import pandas as pd
from IPython.display import Markdown, display

from motion_transition.study import sweep_plots, sweep_claims, sweep_results

# Each variant trains in build/runs/<dataset>/ablations/lstm_size/<variant>/ and publishes its
# own report (the full notebook 02) in reports/<dataset>/ablations/lstm_size/; a finished one is
# reused, and the paper's setting is copied from the other sweeps when they ran it alike.
sweep = sweep_results.sweep_notebook("lstm_size", variants, profile_budget, dataset, data_path, output_dir, seed,
                                     iterations, batch_size, manifold_checkpoint, reports_dir)
display(sweep.variants_overview())
records, table, configs = sweep.run(run_sweeps)
display(Markdown(sweep.describe(table)))
out = sweep.out

# %% [markdown]
# ## Latency, timed here
#
# The variants train two at a time, so the latency each report measured may have shared the
# cores with another run. Each variant's real-time path is timed again here, with its own
# trained weights from its run folder, the variants in turn for `latency_rounds` rounds (the
# order rotated each round), so that a slow spell of a shared host falls on all of them alike;
# run this notebook while nothing else trains. A variant whose run folder is gone is timed on
# the weights of another finished variant with the same sampler sizes (the step's cost depends on
# its shapes, not on its weights), and keeps its report's figure only when there is none; column
# `timed` says which, and `condition` the CPU that timed it.

# %%
from motion_transition.data.datasets import load_motion_data
from motion_transition.evaluation.benchmark import load_benchmark

bench = load_benchmark(load_motion_data(dataset, data_path, cache_dir=sweep.base.get("cache_dir") or "build/cache"))
table = sweep.retime(table, bench, rounds=latency_rounds, previous=out / f"{sweep.sweep}_table.csv")
table.to_csv(out / f"{sweep.sweep}_table.csv", index=False)
timed = table[table["section"] == "realtime"]
timed[timed["metric"].isin(["ms_per_frame_median", "ms_per_frame_p90", *sweep_results.ROUND_LATENCIES])][
    ["variant", "metric", "value", "condition", "timed"]].round(4)

# %% [markdown]
# ## The frontier
#
# Means over each size's seeds. Latency: the median (and 90th percentile) milliseconds per
# frame of the real-time path, as timed above (the bar: its fastest to its slowest round), over
# the seeds timed on one CPU (`latency_cpu`, the one that timed most of them; `latency_seeds`
# counts them): a seed timed on another processor is left out, never averaged in.
# Quality: the benchmark's L2P at 30 frames (left) and foot skate (right), with Interpolation's
# L2P for scale. The dashed line is the per-frame budget.

# %%
frontier = sweep_results.size_frontier(table)
frontier.to_csv(out / "frontier.csv")
interp = table[(table["section"] == "benchmark") & (table["method"] == "interp") & (table["metric"] == "L2P")
               & (table["length"] == 30)]["value"].mean()
fig, axes = plt.subplots(1, 2, figsize=(14, 4.2))
seeds = sweep_results.frontier_seeds(table)
sweep_plots.plot_frontier(axes[0], frontier, "L2P@30", budget_ms=budget_ms, reference=interp, seeds=seeds)
sweep_plots.plot_frontier(axes[1], frontier, "foot_skate@30", budget_ms=budget_ms, seeds=seeds)
plt.tight_layout()
plt.show()
frontier.round(4)

# %% [markdown]
# ## What the smaller samplers cost
#
# Each size against the paper's (`paper`), and against LSTM 512 (`lstm=512`, the scale notebooks
# 04 and 05 run their sweeps at), on the benchmark's L2P, foot skate and arrival, judged by the
# study's effect rule (`study.effect_rule`, explained in notebook 04): each difference in
# seed-to-seed standard deviations of the two sizes' seeds, against a threshold that holds a
# false effect among a comparison's figures to 5 %; a finding needs two seeds or more a side.

# %%
SWEEP = "lstm_size"
pooled = sweep_claims.study_table(dataset, reports_dir)
display(Markdown(sweep.budget_line() + "\n\n" + sweep_results.budget_text(frontier, budget_ms)))
judged_against = {}
for reference, name in (("paper", "effects_against_paper.csv"), ("lstm=512", "effects_against_lstm512.csv")):
    judged_against[reference] = sweep_claims.effects_section(pooled, SWEEP, table["group"], out, reference=reference, draws=rule_draws,
                                                             csv_name=name,
                                                             title=f"Sampler sizes against {reference} (benchmark figures)")

# %%
rates = sweep_claims.rates_section(dataset, reports_dir, SWEEP, draws=rule_draws)
display(Markdown(rates) if isinstance(rates, str) else rates)

# %%
losses = sweep.losses()
losses.to_csv(out / "losses_all.csv", index=False)
fig, axes = plt.subplots(1, len(sweep_results.LENGTH_BINS), figsize=(15, 3.6), squeeze=False)
sweep_plots.plot_loss_curves(axes[0], losses, x="seconds")
plt.tight_layout()
plt.show()

# %% tags=["result-card"]
from motion_transition.study.cards import show_card

QUESTION = "Which sampler size is worth its cost per frame?"
card = show_card(out, **sweep_claims.sweep_card(judged_against["lstm=512"], QUESTION, sweep.budget_line(),
                                                f"{reports_dir}/{dataset}/ablations/{sweep_claims.RATES_FILE}", SWEEP))
