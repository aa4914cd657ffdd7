# %% [markdown]
# # 08 · The paper's claims, tested: Tables 1, 2 and 7
#
# The paper's evidence is a comparison (spec section 5): its sampler on the motion manifold
# against RTN (Harvey et al. 2020, retrained), RTN with a skating loss, an auto-encoder
# manifold, a VAE manifold without the hip condition, a full-body manifold (Table 2), a
# rotation-based lower body, and the foot skate of changed durations (Table 7). Its central
# claim: on the manifold the sampler keeps RTN's accuracy with about half its foot skate,
# where a skating loss buys RTN the same foot skate only by losing accuracy.
#
# Each row is a configuration of the one model file and the one training loop, trained by the
# `paper_tables` sweep (`motion_transition.sweeps`) at the sweeps' scale and budget:
#
# | row | configuration |
# |---|---|
# | the method | the released recipe (`next_frame="manifold"`): the sampler predicts `z` and the hip, the manifold's decoder the pose; its first three seeds are the `z_target` sweep's `paper-s0..s2` |
# | RTN | `next_frame="direct"`: the same encoders, `z_dt`, `z_target` and LSTM, with a decoder that predicts the next frame itself, the legs placed by forward kinematics of its rotations; trained with the sampler's losses that apply (rotation, FK position, bone) |
# | RTN + skating loss | the same with the manifold's contact foot loss (`sampler_foot_loss`, weighted as the sampler's `L_foot`) |
# | auto-encoder, no hip condition | manifold variants (`ManifoldConfig.variational=False`: `z = μ`, no `L_kl`; `hip_condition=False`: `v_h^{i+1}` not fed to the experts), each trained once with the released manifold's recipe and budget (`study.sweep_manifolds`), three samplers on it; each finished manifold is kept in `checkpoints/training/<dataset>/manifolds/<row>/` (`sweeps --keep-manifolds`), so that its later seeds train on the same one |
# | full body, rotation-based legs | manifold variants that change what the manifold models (`body="full"`: every joint, the sampler choosing only `z` and the hip; `lower_body="rotations"`: no `p_L`, `v_L`, the legs by forward kinematics), trained and driven like the two above |
#
# **[open] choices, stated here and parameters of notebook 02.** Harvey's adversarial terms are
# left out of RTN, as the paper's retrained RTN most likely did (the paper lists RTN's losses
# only as "retrained"); the direct decoder predicts the hip's velocity and rotation and the upper
# body's rotations as the method's sampler does, and each leg joint's rotation as a change added
# to its previous 6D rotation (where the method asks the manifold for the legs); RTN skips the sampler's `z` override and compact timing, which only
# a manifold has. Everything else (data, windows, budget, evaluation) is shared.
#
# The data sets differ (the paper's is LaFAN1, this study's Bandai-Namco-2), so the tables
# compare as **ratios**: L2P over Interpolation's on the same windows, foot skate over the
# ground truth's. Each claim gets a **verdict** from the study's effect rule (notebook 04
# explains it): *holds*, *does not hold* or *cannot tell at this budget*.

# %% tags=["parameters"]
dataset = "synthetic"
data_path = "build/synthetic"
output_dir = "reports/synthetic/08_paper_tables_data"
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
from IPython.display import Markdown, display

from motion_transition.study import paper_tables, sweep_claims, sweep_results

SWEEP = "paper_tables"
setup = sweep_results.sweep_notebook(SWEEP, variants, profile_budget, dataset, data_path, output_dir, seed,
                                     iterations, batch_size, manifold_checkpoint, reports_dir)
out = setup.out
setup.variants_overview()

# %% [markdown]
# ## Running the rows
#
# Each variant trains in `build/runs/<dataset>/ablations/paper_tables/<variant>/` and publishes
# its report (the full notebook 02) in `reports/<dataset>/ablations/paper_tables/`; one whose
# exact configuration another sweep finished (the method's first seeds) is copied from it.

# %%
records, table, configs = setup.run(run_sweeps)
seeds = paper_tables.seeds_of(table)
print(setup.describe(table))
print(setup.budget_line())
records

# %% [markdown]
# ## Table 1: accuracy and foot skate on the benchmark
#
# Each cell: the mean over seeds and, for several, their range; L2P on global positions
# z-scored with the training statistics, NPSS by the benchmark's definition (the paper's NPSS
# follows another one, so its column is not compared), foot skate in cm per frame
# (notebook 03 gives the definition). Interpolation and the ground truth are measured on the same
# windows as the rows.

# %%
table_one = paper_tables.table1(table)
table_one.to_csv(out / "table1.csv")
table_one

# %% [markdown]
# The same rows as ratios, beside the paper's on LaFAN1 (where the paper's method skates 1.5 /
# 2.4 / 3.3× its ground truth and RTN 3.0 / 5.0 / 6.5×):

# %%
ratio_table = paper_tables.ratios(table)
ratio_table.to_csv(out / "ratios.csv")
ratio_table.round(2).astype(object).where(ratio_table.notna(), "–")  # a row not trained yet: its paper figures only

# %% [markdown]
# ## Table 2: a manifold of the whole body
#
# The full-body manifold models every joint (its condition adds the upper body's rotations, its
# decoder predicts their change), so the sampler chooses only `z` and the hip; the paper finds it
# less accurate than the lower-body manifold. Shown once its row has trained.

# %%
table_two = paper_tables.table2(table)
table_two.to_csv(out / "table2.csv")
table_two if "Full-body manifold" in table_two.index else Markdown("_The full-body row has not trained yet._")

# %% [markdown]
# ## Table 7: foot skate when the duration changes
#
# The 30-frame transition of each test window asked for in 8 frames (the paper's 4×), 15 (2×)
# and 60 (0.5×); the paper's 100× slow-down is measured for the released model in notebook 03,
# not for every row.

# %%
table_seven = paper_tables.table7(table)
table_seven.to_csv(out / "table7.csv")
table_seven

# %% [markdown]
# ## Each row against the method, judged by the rule
#
# Every figure of the family (L2P, NPSS and foot skate on the benchmark; foot skate and the
# distance from the target when the duration changes) corrected for together: a figure beyond
# the family-wise threshold with two seeds or more on each side is a **finding**, from one seed
# a **lead**.

# %%
pooled = sweep_claims.study_table(dataset, reports_dir)
groups = [g for g in seeds if g != "paper"]
judged = sweep_claims.effects_section(pooled, SWEEP, groups, out, setup.budget_line(), draws=rule_draws,
                                     title="Each row against the method (LSTM 512)")

# %% [markdown]
# ## The verdicts
#
# A claim that a figure is lower (or higher) **holds** where every figure it names moves that
# way and one at least is a finding, none a finding the other way; it **does not hold** where a
# figure is a finding the other way. "The method keeps RTN's accuracy" is a claim of no loss,
# which seeds can only bound: it holds where no L2P figure is a finding of a loss, two seeds or
# more stand on each side, and the family-wise 95 % bound on every loss is within 10 % of RTN's
# figure (**[open]**: `paper_tables.NO_LOSS_MARGIN`). Anything else, leads included, **cannot
# tell at this budget**.

# %%
claims_judged, no_null = paper_tables.judge_claims(pooled, seeds, draws=rule_draws)
if no_null:
    display(Markdown(f"The rule cannot judge yet: {no_null}."))
verdicts = paper_tables.verdicts(pooled, claims_judged, seeds)
verdicts.to_csv(out / "verdicts.csv", index=False)
display(Markdown(setup.budget_line() + "\n\n" + paper_tables.describe_verdicts(verdicts)))

# %% [markdown]
# How often the rule calls an effect where there is none, on this family of figures (a seed of a
# configuration against its other seeds):

# %%
rates = sweep_claims.rates_section(dataset, reports_dir, SWEEP, draws=rule_draws)
display(Markdown(rates) if isinstance(rates, str) else rates)

# %% [markdown]
# ## Foot skate against accuracy
#
# Each run a point (L2P at 30 frames against foot skate at 30 frames); the paper's claim is that
# the method sits below RTN (less skate) at its accuracy, and RTN with a skating loss to the
# right (less accurate).

# %%
fig, ax = plt.subplots(figsize=(5.5, 4))
paper_tables.plot_tradeoff(ax, table, length=30)
plt.tight_layout()
plt.show()

# %% tags=["result-card"]
from motion_transition.study.cards import show_card

card = show_card(out, **paper_tables.verdicts_card(verdicts, setup.budget_line()))
