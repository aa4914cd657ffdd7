# %% [markdown]
# # 05 · Ablation of the time-to-arrival embedding `z_dt`
#
# **The paper has no such ablation**: it adds a sinusoidal embedding of the frames left,
# `z_dt[2k] = sin(dt / 10000^{2k/d})`, `z_dt[2k+1] = cos(dt / 10000^{2k/d})`, to the output
# of every encoder (spec section 3), without measuring its effect or saying how long
# transitions are embedded. This notebook is this study's own experiment: each variant is one
# full training of the sampler (notebook 02 with other parameters, run by
# `motion_transition.sweeps`), scored with the same benchmark and robustness checks.
#
# | variant | what it tests |
# |---|---|
# | `paper-s0`, `paper-s1`, `paper-s2` | the paper's sinusoid (`d = 256`) with `dt` clamped at 30 frames (our **[open]** choice), three seeds: the **seed spread** |
# | `none-s0`, `none-s1`, `none-s2` | no embedding: can the LSTM count the frames left on its own, and does it then arrive on time? (three seeds) |
# | `d=64`, `d=128` | a smaller sinusoid (only the first quarter or half of the encoding dims receive it): does the size matter? |
# | `clamp=0` | no clamp: durations beyond the training range (45, 60, 90 frames) get embeddings never seen in training |
# | `clamp=15` | a clamp inside the trained range: the embedding stops counting 15 frames out, so the offset alone must tell 20 from 30 |
# | `clamp=45` | a clamp beyond the trained 30 frames |
# | `paper@1024-s0`, `none@1024-s0` | the paper's size (`full` budget only): the check of a sweep run smaller |
#
# **Scale.** The `full` budget runs this sweep at LSTM 512 (encoders 256 → 128, so the
# paper's `d = 256` of 256 dims becomes 128 of 128, and the variants keep their fraction:
# `d=64` and `d=128` run as `d=32` and `d=64`, and are named so); the table below gives the
# sizes that run. Why, and the check at the paper's size: the last section.
#
# The embedding is what lets the user ask for a duration; so the key check is the **arrival
# error against the requested duration**, inside the training range (5-30 frames) and
# outside it (45, 60, 90), from the changed-duration evaluation of each run.

# %% tags=["parameters"]
dataset = "synthetic"
data_path = "build/synthetic"
output_dir = "reports/synthetic/05_ablation_z_dt_data"
# Set by the runner: the reports folder of this run, where the variants publish.
reports_dir = "reports"
profile = "tiny"
seed = 0
# The sweep budget (motion_transition.study.sweeps.SWEEP_PROFILES): "tiny" or "full".
profile_budget = "tiny"
# Variant names; [] = the sweep's default list for the budget (tiny: two of them; full: all).
variants = []
# None: the budget's value.
iterations = None
batch_size = None
manifold_checkpoint = None
# True: run (or resume) the sweep first; False: only gather what earlier runs left.
run_sweeps = True
# Simulated null comparisons behind each threshold of the effect rule.
rule_draws = 20000

# %%
from motion_transition.util.repository import enter_root

enter_root()  # paths are relative to the repository root, wherever Jupyter starts the kernel

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from IPython.display import Markdown, display

from motion_transition.study import sweep_plots, sweep_claims, sweep_effects, sweep_results
from motion_transition.models.model import SamplerConfig

SWEEP = "z_dt"
setup = sweep_results.sweep_notebook(SWEEP, variants, profile_budget, dataset, data_path, output_dir, seed,
                                     iterations, batch_size, manifold_checkpoint, reports_dir)
out = setup.out
setup.variants_overview()

# %% [markdown]
# ## Running the sweep
#
# Each variant trains in `build/runs/<dataset>/ablations/z_dt/<variant>/` and publishes its
# own report (the full notebook 02) in `reports/<dataset>/ablations/z_dt/`. A variant already
# run with the same parameters is reused; an interrupted one resumes its checkpoint; one whose
# exact configuration the other sweep (notebook 04) has finished, `paper-s0` for one, is copied
# from it.

# %%
records, table, configs = setup.run(run_sweeps)
groups = list(dict.fromkeys(table["group"]))
print(setup.describe(table))
records

# %% [markdown]
# ## `z_dt` over `dt` = 0..90 for each configuration
#
# Rows: the encoding dimensions (256 at the paper's size, 128 at the sweep's LSTM 512);
# columns: `dt`. Computed with `model.time_to_arrival_embedding` from each run's recorded
# configuration, one panel per group (its seeds share it; the paper-size checks are the same
# curves at twice the dimensions). Beyond the clamp
# (dashed line) every column repeats the clamped one: the sampler cannot tell 45 frames from
# 90. Without a clamp the low dimensions keep turning; the high ones barely move at any `dt`
# (rows alternate sine and cosine, so there the sine rows sit near 0 and the cosine rows near 1:
# the stripes).
# The right-most panel shows how distinguishable neighbouring durations are:
# `‖z_dt(dt) − z_dt(dt − 1)‖`.

# %%
dts = np.arange(0, 91)
group_configs = sweep_results.config_per_group(configs)
maps = {group: sweep_results.time_embedding_map(config, dts) for group, config in group_configs.items()}
# Small multiples, four to a row, large enough to read; then the distances on a panel of their own.
columns = 4
rows = -(-len(maps) // columns)
fig, axes = plt.subplots(rows, columns, figsize=(15, 3.4 * rows), squeeze=False)
for ax, (name, z) in zip(axes.flat, maps.items()):
    image = ax.imshow(z.T, aspect="auto", origin="lower", cmap="RdBu_r", vmin=-1, vmax=1,
                      extent=(0, 90, 0, z.shape[1]))
    clamp = group_configs[name].get("time_embedding_clamp", SamplerConfig.time_embedding_clamp)
    if group_configs[name].get("time_embedding", SamplerConfig.time_embedding) and clamp:
        ax.axvline(clamp, color="k", ls="--")
    ax.set_title(name, fontsize=11)
    ax.set(xlabel="dt (frames to the target)", ylabel="embedding dimension")
for ax in list(axes.flat)[len(maps):]:
    ax.set_visible(False)
fig.colorbar(image, ax=axes, shrink=0.8, label="z_dt value")
plt.show()
fig, ax = plt.subplots(figsize=(9, 3.6))
colours = sweep_plots.group_colours(maps)
for name, z in maps.items():
    ax.plot(dts[1:], np.linalg.norm(np.diff(z, axis=0), axis=1), color=colours[name], label=name)
ax.set(title="how far apart neighbouring durations are: ‖z(dt) − z(dt−1)‖", xlabel="dt (frames to the target)",
       ylabel="distance")
sweep_plots.legend_beside(ax, "group")
plt.tight_layout()
plt.show()

# %% [markdown]
# ## Arrival against the requested duration
#
# The 30-frame transition of each test window asked for in other numbers of frames (notebook
# 02's changed-duration check: 8, 15 inside the training range, 45, 60, 90 outside it). Left:
# the horizontal distance of the last generated hip to the target hip; right: how many frames
# early (< 0) or late (> 0) the hip first comes within 10 cm of the target, the median over
# the windows whose hip has to travel: its target lies more than 30 cm (three times that
# radius) away horizontally at the start, so that arriving early or late can be seen
# (`evaluation.experiments.travelling`; how many windows qualify is each report's
# `travel_windows`). The grey band is the training range 5-30. Error bars: the range over seeds.

# %%
fig, axes = plt.subplots(1, 2, figsize=(16, 4.2))
for ax, metric in zip(axes, ("last_frame_to_target_cm", "frames_late")):
    if (table["metric"] == metric).any():
        sweep_plots.spread_lines(ax, table, metric, "changed_duration", "model", groups, legend=ax is axes[-1])
plt.tight_layout()
plt.show()
arrival = table[(table["section"] == "changed_duration") & (table["method"] == "model")
                & table["metric"].isin(["last_frame_to_target_cm", "frames_late", "foot_skate"])]
arrival_wide = arrival.pivot_table(index="group", columns=["metric", "length"], values="value",
                                   aggfunc="mean").reindex(groups)
arrival_wide.to_csv(out / "arrival_by_group.csv")
arrival_wide.round(3)

# %% [markdown]
# ## L2P and foot skate per duration
#
# Left and middle: the benchmark at its transition lengths 5, 15, 30 (trained) and 45 (beyond
# training). Right: foot skate of the changed durations (8 to 90 frames).

# %%
fig, axes = plt.subplots(1, 3, figsize=(19, 4.2))
sweep_plots.spread_lines(axes[0], table, "L2P", "benchmark", "model", groups, legend=False)
sweep_plots.spread_lines(axes[1], table, "foot_skate", "benchmark", "model", groups, legend=False)
sweep_plots.spread_lines(axes[2], table, "foot_skate", "changed_duration", "model", groups)
plt.tight_layout()
plt.show()
bench = table[(table["section"] == "benchmark") & (table["method"] == "model")]
wide = bench.pivot_table(index="group", columns=["metric", "length"], values="value", aggfunc="mean").reindex(groups)
wide.to_csv(out / "benchmark_by_group.csv")
wide.round(4)

# %% [markdown]
# ## Training losses of all variants
#
# Colour: the group; line style: the seed. Each step trains on one random transition length
# (5-30 frames), which moves the loss more than hundreds of steps of training do, so the
# curves are rolling medians within three length bins (runs logged before the length was
# recorded show one panel, "all"); first against iterations, then against wall-clock time.

# %%
losses = setup.losses()
losses.to_csv(out / "losses_all.csv", index=False)
for x in ("step", "seconds"):   # against iterations, then against wall-clock time
    fig, axes = plt.subplots(1, len(sweep_results.LENGTH_BINS), figsize=(15, 3.6), squeeze=False)
    sweep_plots.plot_loss_curves(axes[0], losses, x=x)
    plt.tight_layout()
    plt.show()

# %% [markdown]
# ## Which differences are effects
#
# Each group against the paper's embedding (`paper`) on the benchmark (L2P, foot skate) and the
# changed durations (arrival error, frames late, foot skate), judged by the study's effect rule
# (`study.effect_rule`): a difference is
# divided by the seed-to-seed standard deviation of that figure (pooled over every
# configuration of the study trained with several seeds at this size: the *null*), scaled by
# the seed counts of both sides, and compared with a threshold that holds the chance of any
# false effect among the comparison's figures to 5 %. A **finding** needs that and two seeds
# or more on each side (and, for a variant whose seed 0 suggested it, agreement of the seeds
# trained to replicate it); one seed gives a **lead**, as does a figure beyond the
# single-figure 5 % threshold only. The rule's false-positive rates, measured on comparisons
# of a seed against the other seeds of its own configuration, are in
# `reports/<dataset>/ablations/effect_rule.json` and below.

# %%
# The figures every comparison below judges; the paper-size check tests the same ones.
COMPARED = sweep_claims.COMPARED[SWEEP]
pooled = sweep_claims.study_table(dataset, reports_dir)
judged = sweep_claims.effects_section(pooled, SWEEP, table["group"], out, setup.budget_line(), draws=rule_draws,
                                     title="z_dt variants against the paper's embedding (LSTM 512)")

# %% [markdown]
# How often the rule calls an effect where there is none, measured on the study's own seeds (each
# seed of a configuration against its other seeds, the null refitted without that
# seed but with the others, as a real comparison holds both sides), beside the old rule (a difference beyond the larger seed range):

# %%
rates = sweep_claims.rates_section(dataset, reports_dir, SWEEP, draws=rule_draws)
display(Markdown(rates) if isinstance(rates, str) else rates)

# %% [markdown]
# ## Does the paper-size sampler agree?
#
# The `full` budget runs this sweep at LSTM 512 (encoders 256 → 128, `z_dt` of 128 dims): the
# paper-size sampler was still improving after 2,659 iterations (112 min on 2 cores), which the 26
# trainings of the three sweeps cannot afford. It also runs the paper's setting and `none` at the paper's size
# (`paper@1024-s0`, `none@1024-s0`). Below, each effect against `paper` at the sweep's scale
# (with its seed spread) beside the same effect at the paper's size, from one seed there: its
# direction, not its size, is the check.

# %%
check = sweep_effects.scale_check_sections(table, COMPARED)
check.to_csv(out / "scale_check.csv", index=False)
display(Markdown(sweep_claims.describe_checks(pooled, SWEEP, check, "1024", "at the paper's size", draws=rule_draws)))
check.round(4)

# %% tags=["result-card"]
from motion_transition.study.cards import show_card

QUESTION = "Does the time-to-arrival embedding z_dt, its size and its clamp, change the transitions?"
card = show_card(out, **sweep_claims.sweep_card(judged, QUESTION, setup.budget_line(),
                                                f"{reports_dir}/{dataset}/ablations/{sweep_claims.RATES_FILE}", SWEEP))
