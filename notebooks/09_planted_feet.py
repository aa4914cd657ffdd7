# %% [markdown]
# # 09 · Feet that stay planted: fixes in the model, judged by content
#
# While the character stands and waves (58 % of the Bandai-Namco-2 test windows), the released
# sampler's feet slide at 16-25× the ground truth's, where in locomotion it skates 1.6-1.9× the
# ground truth (notebook 03, "By content"). Over all windows the two are averaged into one
# figure, which hides the first. Notebook 03 traced the drift to the legs, not the root: the toes
# that forward kinematics of the predicted rotations draws travel 2.6× as far as the toe
# positions the manifold predicts, and the paper's foot loss `L_foot` holds only the latter
# still.
#
# This notebook gathers the `planted_feet` sweep (`motion_transition.sweeps`): each fix in the
# model is one configuration of notebook 02, trained at the sweeps' scale and budget, against
# the paper's method:
#
# | configuration | what it changes |
# |---|---|
# | `paper` | the method (`L_foot` on the predicted positions, the paper's norm of `v_L + v_h`): five seeds, copied from the `z_target` sweep (seeds 0-2) and the `paper_tables` sweep (3, 4) |
# | `foot=rotations` | **[open]** `sampler_foot_term="rotations"`: `L_foot` on the feet that forward kinematics of the predicted rotations draws, the feet a renderer shows |
# | `foot=rotations_x10` | **[open]** the same term at ten times the paper's weight (`sampler_foot_weight=5.0` for 0.5): in SI units `L_foot` is about 1.5 % of the sampler's loss, and raising every position term at once (`loss_units="cm"`) raised the skate, so only `L_foot` is raised |
#
# **Targets** (issue 35, for the fix in the model alone): foot skate at most 3× the ground
# truth's on the standing windows and 1.5× on locomotion, at every length; L2P within 2 % of the
# method's; arrival no worse. The run-time clean-up (notebook 03's "+ clean-up" row) is not a fix
# in the model and is not judged here.
#
# **Scored by content.** Notebook 02 splits its benchmark by content group; runs that trained
# before it did were scored again from their kept weights (`--score-by-content`, checked to give
# their committed figures over all windows). The method's seeds 0-2 have no kept weights, so the
# comparisons by content stand on seeds 3 and 4; each run the tables use is counted.

# %% tags=["parameters"]
dataset = "synthetic"
data_path = "build/synthetic"
output_dir = "reports/synthetic/09_planted_feet_data"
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
from IPython.display import Markdown, display

from motion_transition.study import planted_feet, sweep_claims, sweep_results

SWEEP = "planted_feet"
setup = sweep_results.sweep_notebook(SWEEP, variants, profile_budget, dataset, data_path, output_dir, seed,
                                     iterations, batch_size, manifold_checkpoint, reports_dir)
out = setup.out
setup.variants_overview()

# %% [markdown]
# ## Running the configurations
#
# Each variant trains in `build/runs/<dataset>/ablations/planted_feet/<variant>/` and publishes
# its report (the full notebook 02) in `reports/<dataset>/ablations/planted_feet/`; one whose
# exact configuration another sweep finished (the method's seeds) is copied from it.

# %%
records, table, configs = setup.run(run_sweeps)
print(setup.describe(table))
print(setup.budget_line())
records

# %% [markdown]
# ## Foot skate on each content group, against the ground truth
#
# Each configuration's foot skate (cm per frame, the benchmark's definition: notebook 03) over
# its content group's ground truth, the mean of its runs scored by content, with the issue's
# target for the group. A ratio of 1 is the captured motion's own skate.

# %%
ratios = planted_feet.skate_against_targets(table)
ratios.to_csv(out / "skate_against_targets.csv")
if ratios.empty:
    display(Markdown("_No run has been scored by content yet._"))
else:
    columns = [c for c in ratios.columns if c.startswith("×")]
    contents = list(dict.fromkeys(ratios.index.get_level_values("content")))
    configurations = list(dict.fromkeys(ratios.index.get_level_values("configuration")))
    fig, axes = plt.subplots(1, len(contents), figsize=(3.6 * len(contents), 3.4), squeeze=False)
    for ax, content in zip(axes[0], contents):
        width = 0.8 / len(configurations)
        for k, configuration in enumerate(configurations):
            if (configuration, content) in ratios.index:
                row = ratios.loc[(configuration, content)]
                ax.bar(np.arange(len(columns)) + k * width, row[columns].to_numpy(float), width,
                       label=f"{configuration} ({int(row['runs'])})")
        target = planted_feet.TARGET_RATIO[planted_feet.kind_of(content)]
        ax.axhline(target, color="k", linestyle="--", linewidth=1)
        ax.axhline(1.0, color="0.6", linewidth=0.8)
        ax.set_xticks(np.arange(len(columns)) + 0.4 - width / 2, [c.split()[-1] for c in columns])
        ax.set(title=content, xlabel="transition frames", ylabel="foot skate / ground truth's")
    axes[0][-1].legend(title="configuration (runs)", fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1))
    fig.suptitle("dashed: the issue's target for the fix in the model", fontsize=9)
    plt.tight_layout()
    plt.show()
ratios.round(2)

# %% [markdown]
# The figures behind the ratios, and the distance of the last frame from the target (arrival,
# cm) on each content group:

# %%
skate, arrival = planted_feet.by_content(table, "foot_skate"), planted_feet.by_content(table, "arrival_cm")
skate.to_csv(out / "foot_skate_by_content.csv")
arrival.to_csv(out / "arrival_by_content.csv")
display(Markdown("**Foot skate**, cm per frame"), skate.round(3))
display(Markdown("**Arrival**: the last frame's distance from the target, cm"), arrival.round(2))

# %% [markdown]
# ## Each fix against the method, judged by the rule
#
# The family of figures (L2P, foot skate and arrival over all windows; foot skate and arrival on
# each content group), corrected for together: a figure beyond the family-wise threshold with two
# seeds or more on each side is a **finding**, from one seed a **lead** (notebook 04 explains the
# rule). Only runs with every figure of the family enter, here and in the null.

# %%
pooled = sweep_claims.study_table(dataset, reports_dir)
groups = [g for g in dict.fromkeys(table["group"]) if g != "paper"]
judged = sweep_claims.effects_section(pooled, SWEEP, groups, out, setup.budget_line(), draws=rule_draws,
                                     title="Each fix against the method (LSTM 512)")

# %% [markdown]
# How often the rule calls an effect where there is none, on this family of figures (a seed of a
# configuration against its other seeds):

# %%
rates = sweep_claims.rates_section(dataset, reports_dir, SWEEP, draws=rule_draws)
display(Markdown(rates) if isinstance(rates, str) else rates)

# %% tags=["result-card"]
from motion_transition.study.cards import show_card

QUESTION = "Does a fix in the model keep a standing character's feet planted?"
card = show_card(out, **sweep_claims.sweep_card(judged, QUESTION, setup.budget_line(),
                                                f"{reports_dir}/{dataset}/ablations/{sweep_claims.RATES_FILE}", SWEEP))
