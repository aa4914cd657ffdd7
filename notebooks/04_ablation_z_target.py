# %% [markdown]
# # 04 · Ablation of the scheduled target noise `z_target`
#
# **The paper has no such ablation**: it states the schedule (spec section 3: a zero-mean
# Gaussian, "variance 0.5", added to the target and offset encodings and scaled by
# `λ(dt) = clamp((dt − t_zero) / (t_period − t_zero), 0, 1)` with `t_zero = 5`,
# `t_period = 30`) but never measures what it buys. This notebook is this study's own
# experiment: every variant below is one full training of the sampler (one execution of
# notebook 02 with other parameters, run by `motion_transition.sweeps`), scored with the same
# benchmark and robustness checks. Each variant tests one question:
#
# | variant | what it tests |
# |---|---|
# | `paper-s0`, `paper-s1`, `paper-s2` | the paper's schedule, three seeds: their range is the **seed spread**, the yardstick of every other difference |
# | `none-s0`, `none-s1`, `none-s2` | no target noise: does the noise matter at all? (three seeds, so that this headline difference has a spread of its own) |
# | `constant` | noise at every dt (`λ = 1`): is the *decay* what matters, i.e. a clean target near arrival? |
# | `t_zero=0`, `t_zero=10` | how many noise-free frames before the target the sampler needs to land precisely |
# | `t_period=15`, `t_period=60` | a shorter or longer ramp: how far away the target may be ignored |
# | `std=0.25`, `std=1.0` | the noise level (the paper's "variance 0.5" is ambiguous; 0.5 is used as a std) |
# | `paper@1024-s0`, `none@1024-s0` | the paper's size (`full` budget only): the check of a sweep run smaller |
# | `paper@heldout-s0..s2`, `none@heldout-s0..s2` | trained without three content classes and scored on them, three seeds each (`full` budget only): does the noise help on motion unlike the training clips? |
#
# **Scale.** The `full` budget runs this sweep at LSTM 512 (encoders 256 → 128); the table
# below gives the sizes that run. Why, and the check at the paper's size: the last section.
#
# The paper's claim for `z_target` is robustness: transitions that stay natural when the
# target is far or odd, and variety between samples. Hence the robustness checks (far targets,
# changed durations) beside the benchmark. No noise is used at evaluation.

# %% tags=["parameters"]
dataset = "synthetic"
data_path = "build/synthetic"
output_dir = "reports/synthetic/04_ablation_z_target_data"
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
from motion_transition.study.sweep_variants import HELDOUT_TAG

SWEEP = "z_target"
setup = sweep_results.sweep_notebook(SWEEP, variants, profile_budget, dataset, data_path, output_dir, seed,
                                     iterations, batch_size, manifold_checkpoint, reports_dir)
out = setup.out
setup.variants_overview()

# %% [markdown]
# ## Running the sweep
#
# Each variant trains in `build/runs/<dataset>/ablations/z_target/<variant>/` and publishes its
# own report (the full notebook 02) in `reports/<dataset>/ablations/z_target/`. A variant
# already run with the same parameters is reused; an interrupted one resumes its checkpoint; one
# whose exact configuration the other sweep (notebook 05) has finished is copied from it.

# %%
records, everything, configs = setup.run(run_sweeps)
# The held-out-content checks are scored on other test windows: only their own section (the
# last) compares them, with the paper's setting under the same split.
table = everything[~everything["group"].str.endswith(f"@{HELDOUT_TAG}")]
groups = list(dict.fromkeys(table["group"]))
print(setup.describe(table))
records

# %% [markdown]
# ## The noise decay `λ(dt)` of every configuration
#
# Computed from the configuration each run recorded, with `model.target_noise_scale`
# (constant noise: 1 everywhere; no noise: 0), one curve per group: its seeds and its checks
# share the schedule. The right panel multiplies by the standard deviation: the actual size of
# the noise added to the encodings. The grey band is the training range of transition lengths
# (5-30 frames).

# %%
dts = np.arange(0, 91)
fig, axes = plt.subplots(1, 2, figsize=(14, 4))
curves = {}
per_group = sweep_results.config_per_group(configs)
colours = sweep_plots.group_colours(per_group)
for group, config in per_group.items():
    lam = sweep_results.noise_decay_curve(config, dts)
    curves[group] = lam
    std = sweep_results.variant_noise_std(config)
    style = "--" if group.endswith("@heldout") else "-"
    axes[0].plot(dts, lam, style, color=colours[group], label=group)
    axes[1].plot(dts, lam * std, style, color=colours[group], label=group)
for ax, label in zip(axes, ("λ(dt)", "λ(dt) · std")):
    ax.axvspan(5, 30, color="0.92", zorder=0)
    ax.set(xlabel="dt (frames to the target)", ylabel=label)
sweep_plots.legend_beside(axes[1], "group (dashed: held-out split)")
axes[0].set_title("noise scale")
axes[1].set_title("noise standard deviation")
plt.tight_layout()
plt.show()
pd.DataFrame({"dt": dts, **curves}).to_csv(out / "noise_decay.csv", index=False)

# %% [markdown]
# ## The noise as the model receives it
#
# `λ(dt) · std` is a size on its own; next to the encodings it is added to it can be loud or
# faint. Each variant's report measured, on the test windows, the norm of the scaled noise over
# the norm of the target encoding (left) and of the offset encoding (right), per `dt` (notebook
# 02, "How loud the noise is"). Variants without noise lie at 0.

# %%
loud = table[(table["section"] == "noise") & (table["method"] == "model")]
fig, axes = plt.subplots(1, 2, figsize=(14, 4), sharey=True)
colours = sweep_plots.group_colours(loud["group"])
for ax, metric in zip(axes, ("noise_to_target", "noise_to_offset")):
    # One line per group, its seeds' mean (they share the schedule; the loudness differs little).
    for group, part in loud[loud["metric"] == metric].groupby("group", sort=False):
        mean = part.groupby("length")["value"].mean()
        ax.plot(mean.index, mean.to_numpy(), "--" if group.endswith("@heldout") else "-", color=colours[group],
                label=f"{group} ({part['variant'].nunique()})", marker="o" if len(mean) < 8 else None, markersize=3)
    ax.axvspan(5, 30, color="0.92", zorder=0)
    ax.set(xlabel="dt (frames to the target)", ylabel="noise norm / encoding norm", title=metric.replace("_", " "))
sweep_plots.legend_beside(axes[1], "group (seeds); dashed: held-out split")
plt.tight_layout()
plt.show()
loud.to_csv(out / "noise_loudness_all.csv", index=False)

# %% [markdown]
# ## Benchmark: L2P and foot skate against the variant
#
# Bars: the mean over seeds; error bars: the range (min to max) over seeds, for the groups run
# with several seeds. `interp` is the interpolation baseline, the same for every variant.

# %%
fig, axes = plt.subplots(1, 2, figsize=(16, 4.5))
for ax, metric in zip(axes, ("L2P", "foot_skate")):
    sweep_plots.spread_bars(ax, table, metric, "benchmark", "model", hue="length", reference="interp",
                            legend=ax is axes[-1])
plt.tight_layout()
plt.show()
bench = table[(table["section"] == "benchmark") & (table["method"] == "model")]
wide = bench.pivot_table(index="group", columns=["metric", "length"], values="value", aggfunc="mean").reindex(groups)
wide.to_csv(out / "benchmark_by_group.csv")
wide.round(4)

# %% [markdown]
# ## Robustness
#
# Far targets (the target's offset from the last context frame scaled 2x forward, or the
# same distance behind, `-1x`; `1x` is the data's own target), 30-frame transitions: foot
# skate and the horizontal distance of the last generated hip to the target hip. Changed
# durations: the 30-frame transition of each window generated in other numbers of frames.

# %%
fig, axes = plt.subplots(2, 2, figsize=(16, 8.5))
for ax, metric in zip(axes[0], ("foot_skate", "last_frame_to_target_cm")):
    sweep_plots.spread_bars(ax, table, metric, "far_targets", "model", hue="condition", reference="interp",
                            legend=ax is axes[0][-1])
for ax, metric in zip(axes[1], ("foot_skate", "last_frame_to_target_cm")):
    # Lines, not bars: seven durations times a dozen groups would be 84 bars.
    sweep_plots.spread_lines(ax, table, metric, "changed_duration", "model", [g for g in groups if "@" not in g],
                             legend=ax is axes[1][-1])
plt.tight_layout()
plt.show()
robust_wide = sweep_results.robustness_wide(table, groups)
robust_wide.to_csv(out / "robustness_by_group.csv")
robust_wide.round(3)

# %% [markdown]
# ## Training losses of all variants
#
# Colour: the group; line style: the seed. Each step trains on one random transition length
# (5-30 frames), which moves the loss more than hundreds of steps of training do, so the
# curves are rolling medians within three length bins (runs logged before the length was
# recorded show one panel, "all"); first against iterations, then against wall-clock time. The noise makes the task harder during training,
# so a higher training loss with noise is expected and is not by itself a worse model.

# %%
losses = setup.losses()
losses.to_csv(out / "losses_all.csv", index=False)
for x in ("step", "seconds"):   # against iterations, then against wall-clock time
    fig, axes = plt.subplots(1, len(sweep_results.LENGTH_BINS), figsize=(15, 3.6), squeeze=False)
    sweep_plots.plot_loss_curves(axes[0], losses, x=x)
    plt.tight_layout()
    plt.show()

# %% [markdown]
# ## Is the budget enough?
#
# Every variant trains to one budget, meant to be where the paper's setting has stopped
# improving and beats Interpolation at every length. Per transition-length bin, how much the
# smoothed training loss of each `paper` run still fell in the last quarter of its wall clock
# (a plateau: near 0 per 10 minutes), and the L2P of `paper` (seed mean) over Interpolation's
# at each benchmark length (< 1: better).

# %%
flattening = sweep_results.loss_flattening(losses[losses["group"].str.startswith("paper")])
flattening.to_csv(out / "paper_loss_flattening.csv", index=False)
display(flattening.round(4))
l2p = table[(table["section"] == "benchmark") & (table["metric"] == "L2P") & table["group"].str.startswith("paper")]
ratio = (l2p[l2p["method"] == "model"].groupby(["group", "length"])["value"].mean()
         / l2p[l2p["method"] == "interp"].groupby(["group", "length"])["value"].mean()).unstack("length")
ratio.to_csv(out / "paper_l2p_over_interpolation.csv")
display(Markdown(setup.budget_line() + " L2P / Interpolation of the paper's setting: "
                 + "; ".join(f"`{group}` " + ", ".join(f"{r:.2f} at {n}" for n, r in row.items())
                             for group, row in ratio.iterrows()) + "."))

# %% [markdown]
# ## Which differences are effects
#
# Each group against the paper's schedule (`paper`) on the benchmark (L2P, foot skate) and the
# robustness checks, judged by the study's effect rule (`study.effect_rule`): a difference is
# divided by the seed-to-seed standard deviation of that figure (pooled over every
# configuration of the study trained with several seeds at this size: the *null*), each side's
# variance moderated by its own seeds (configurations do not all scatter alike: RTN or a sampler
# without `z_dt` scatter more), scaled by the seed counts of both sides, and compared with a
# threshold that holds the chance of any false effect among the comparison's figures to 5 %.
# **[open]**: how alike configurations vary is estimated per metric but never assumed closer
# than a scaled inverse chi-square of `effect_rule.MAX_PRIOR_DOF` = 4 degrees of freedom (a
# configuration's seed variance within 0.42-5.6 times the typical one, 90 %); three seeds per
# configuration cannot tell more, and read as "alike" the rule flagged 3 of 32 null comparisons.
# A **finding** needs that and two seeds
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
                                     title="z_target variants against the paper's schedule (LSTM 512)")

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
# (`paper@1024-s0`, `none@1024-s0`, and a second seed of each, `-s1`). Below,
# each effect against `paper` at the sweep's scale (with its seed spread) beside the same effect
# at the paper's size: from one seed there its direction, not its size, is the check; with two,
# it is also judged against its own spread.

# %%
check = sweep_effects.scale_check_sections(table, COMPARED)
check.to_csv(out / "scale_check.csv", index=False)
display(Markdown(sweep_claims.describe_checks(pooled, SWEEP, check, "1024", "at the paper's size", draws=rule_draws)))
check.round(4)

# %% [markdown]
# ## Does it hold on content it never saw?
#
# The paper's case for `z_target` is robustness, and the hardest test of it is motion unlike
# the training clips. `paper@heldout-s<k>` and `none@heldout-s<k>` train (on the manifold
# released for that split) without three whole content classes (`datasets.HELDOUT_CONTENT`:
# run, walk-turn-left, wave-both-hands on Bandai-Namco-2) and are scored on windows of those
# classes alone, three seeds each. Below, the effect of no noise against the paper's schedule
# in the sweep (standard split, with its seed spread) beside the same effect on the held-out
# content. While one seed has run there, its direction is the check, and an effect beyond the
# sweep's spread there only is a lead; with more seeds, the held-out effect is judged against
# its own seed spread. Last, the held-out runs' own figures.

# %%
heldout_check = sweep_effects.scale_check_sections(everything, COMPARED, tag=HELDOUT_TAG)
heldout_check.to_csv(out / "heldout_check.csv", index=False)
display(Markdown(sweep_claims.describe_checks(pooled, SWEEP, heldout_check, HELDOUT_TAG, "on the held-out content",
                                             draws=rule_draws)))
heldout = everything[everything["group"].str.endswith(f"@{HELDOUT_TAG}") & (everything["section"] == "benchmark")
                     & everything["metric"].isin(["L2P", "foot_skate"])]
(heldout.pivot_table(index=["group", "method"], columns=["metric", "length"], values="value", aggfunc="mean").round(4)
 if len(heldout) else heldout_check.round(4))

# %% [markdown]
# The held-out runs' robustness figures (means over their seeds), beside the sweep's `paper` and `none`.

# %%
sweep_results.robustness_wide(everything, ["paper", "none", f"paper@{HELDOUT_TAG}", f"none@{HELDOUT_TAG}"]).round(3)

# %% tags=["result-card"]
from motion_transition.study.cards import show_card

QUESTION = "Does the scheduled target noise z_target, and its schedule, change the transitions?"
card = show_card(out, **sweep_claims.sweep_card(judged, QUESTION, setup.budget_line(),
                                                f"{reports_dir}/{dataset}/ablations/{sweep_claims.RATES_FILE}", SWEEP))
