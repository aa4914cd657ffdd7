# %% [markdown]
# # 01 — The motion manifold
#
# Trains (or resumes, or just loads) the conditional VAE of Tang et al. 2022, section 4
# (spec section 2): an encoder `q(z | c^i, c^{i+1})` and a decoder, a conditional mixture of
# experts, that predicts the next lower body `(v_L^{i+1}, ṙ_L^{i+1})` from the current frame
# `c^i`, the next hip velocity `v_h^{i+1}` and a latent `z`. Then it measures how well the
# trained decoder reconstructs held-out motion, how it uses its experts and its latent space.
#
# The same notebook trains, resumes or loads: `Trainer.run()` resumes from
# `run_dir/checkpoint.pt` and returns at once when that run is already finished.

# %% tags=["parameters"]
dataset = "synthetic"
data_path = "build/synthetic"
output_dir = "reports/synthetic/01_manifold_data"
profile = "tiny"
seed = 0
cache_dir = "build/cache"
# For dataset "bvh" (any folder or zip of BVH files, data/generic_bvh.py): which files are test
# ("every:10": every tenth by name; "regex:PATTERN"; "none") and a skeleton map JSON ("": by names).
bvh_split = "every:10"
skeleton_map = ""
# The split (datasets.SPLITS): "standard", or "heldout-content": without three whole content
# classes (datasets.HELDOUT_CONTENT) in training, tested on them; the runner then publishes in
# reports/<dataset>-heldout-content/.
split = "standard"
# Empty: build/runs/<dataset>/manifold.
run_dir = ""
batch_size = 32
stage1_iterations = 60
stage2_iterations = 40
ss_epochs = 2.0
warmup_epochs = 2.0
lr = 1e-3
lr_final = 1e-4
# Stage 2 warms up to this rate; 0: back to lr (the paper's schedule).
stage2_lr = 0.0
# Fine-tuning (TrainConfig.init_checkpoint): a manifold checkpoint to start from instead of a random
# initialisation ("" = from scratch), its statistics kept ("keep") or recomputed ("recompute").
init_checkpoint = ""
finetune_statistics = "keep"
# Wall-clock budget of this call in minutes; 0 or None: no budget.
max_minutes = 2.0
# Torch threads; 0: leave torch's default.
threads = 0
# Speed (train.py): "auto" is CUDA when present / bfloat16 products where the hardware has them.
device = "auto"
precision = "auto"
# The KL term (train.TrainConfig): nats per latent dimension with free bits, or the paper's
# division by its untrained value ("untrained"), which collapsed the first committed posterior.
kl_weight = 1.0
kl_normalisation = "per_dimension"
kl_free_bits = 0.25
# > 0: the KL weight rises from 0 over this many epochs (a KL warm-up) instead of, or with, free bits.
kl_warmup_epochs = 0.0
# Left-right mirror images of the training windows (mirror.py).
mirror = True
latent_size = 32
experts = 6
# The paper's Table 1 variants of the manifold: False trains the auto-encoder row (z = mu, no
# L_kl), or the VAE whose experts are not fed the next hip velocity (notebook 08 compares them).
variational = True
hip_condition = True
# The paper's other manifolds: "full" models every joint (Table 2: c^i adds r_U, the decoder
# predicts ṙ_U, the sampler then chooses only z and the hip); lower_body "rotations" is Table 1's
# rotation-based lower body (no p_L, v_L: the legs follow by forward kinematics; [open] its L_rec
# is the rotation term alone and L_bone is dropped, being zero under forward kinematics).
body = "lower"
lower_body = "positions"
# Empty: do not export; else a path such as checkpoints/bandai-namco-2/manifold.pt.
release_checkpoint = ""
# True: draw this report again without training or a run folder: when run_dir holds no
# checkpoint, the weights are release_checkpoint's and the training log and hardware are those
# this report committed (Trainer.restore_release); nothing is exported. `make reports` sets it.
restore_release = False
# Where this report's committed figure data lie ("": reports/<data set>[-<split>]/01_manifold_data).
committed_dir = ""
# Frames per test sequence for the reconstruction checks: 27 gives horizons 1..25 (frame 0
# gives the first velocity, frame 1 is the ground-truth start).
eval_sequence_length = 27

# %%
from motion_transition.util.repository import enter_root

enter_root()  # paths are relative to the repository root, wherever Jupyter starts the kernel

import dataclasses
import json
import shutil
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import torch
from IPython.display import Markdown, display

from motion_transition import conventions
from motion_transition.util import atomic
from motion_transition.evaluation import manifold as manifold_eval
from motion_transition.study import plots, training_plots
from motion_transition.data.datasets import load_motion_data, select_split
from motion_transition.data.generic_bvh import options_for
from motion_transition.util.hardware import hardware_record
from motion_transition.study.committed import committed_folder, committed_stage1, restore_run
from motion_transition.util.atomic import file_sha256
from motion_transition.models.checkpoints import load_manifold, read_checkpoint
from motion_transition.training.config import PAPER_MANIFOLD_ITERATIONS, TrainConfig
from motion_transition.training.trainer import Trainer
from motion_transition.training.log import RESUMES, read_resumes

run_dir = Path(run_dir or f"build/runs/{dataset}/manifold")
output_dir = Path(output_dir)
output_dir.mkdir(parents=True, exist_ok=True)
torch.manual_seed(seed)
pd.set_option("display.precision", 3)
display(Markdown(f"Data set `{dataset}` from `{data_path}`; run folder `{run_dir}`."))

# %% [markdown]
# ## Choices the paper leaves open
#
# The paper fixes the architecture's shape (encoder 2 × 256 ELU; 6 experts of 3 layers ×
# 256 ELU; a softmax gate with two hidden ELU layers; `z` and `v_h^{i+1}` fed to every expert
# layer) and the losses. What it does not state, and what this study chose
# (`ManifoldConfig` in `model.py`, each one a parameter):
#
# * **Latent size** — 32, the size Ling et al. 2020 use for the same kind of decoder; the KL
#   per dimension below shows how many of them the trained manifold actually uses.
# * **Gate width** — 256 units per hidden layer, the experts' own width.
# * **Gate input** — the full decoder input (`c^i`, `z`, `v_h^{i+1}`), the most literal
#   reading of "conditional"; the alternative, `c^i` alone, is `gate_input="condition"`.
# * **Blend by outputs** — each expert is evaluated and the outputs are weighted, as the
#   paper words it. Blending the experts' *weights* first (MANN-style, `blend="weights"`) is
#   faster at inference; the two coincide only for one expert (a test checks that).
# * **Contact threshold** — a foot joint is in contact when its speed is below
#   1 cm/frame (30 cm/s). The paper prints 0.2 cm/s, which no motion-capture foot reaches
#   (sensor noise alone exceeds it); the contact rates of this data are printed below.
# * **Character frame** — inputs are expressed in the frame of the hip projected on the
#   ground, turned by the facing angle from the line between the upper legs (so it depends on
#   the hip rotation only); `p_L` is hip-relative, so a foot's ground speed is `v_L + v_h`.
#
# * **The KL term** — the paper divides every term by its untrained value. For `L_kl` that
#   value is near zero (an untrained encoder outputs `μ ≈ 0`, `log σ² ≈ 0`), so the rule makes
#   every nat of information in `z` expensive, and the first committed run's posterior
#   collapsed (all 32 dimensions under 0.01 nats). Here `L_kl` is the KL in **nats per latent
#   dimension** (`kl_normalisation="per_dimension"`), times `kl_weight`, and each dimension's
#   batch-mean KL below `kl_free_bits` nats costs nothing (free bits, Kingma et al. 2016), so no
#   dimension is pushed to zero. `kl_normalisation="untrained"` is the paper's rule. Free bits
#   rather than a KL warm-up, by measurement on Bandai-Namco-2 (README, "KL: free bits against
#   a warm-up"): with no free bits and the KL weight ramped from 0 to 1 over the 5
#   teacher-forcing epochs (`kl_free_bits=0`, `kl_warmup_epochs=5`) the full-profile manifold
#   kept 0 of 32 dimensions active after stage 1 and 14 after stage 2 (KL 3.0 nats against 9.8),
#   and its prior decoded almost as well as its posterior (2.27 against 2.04 cm): a latent the
#   sampler could barely steer. A warm-up delays the pressure that collapsed the first run;
#   free bits remove it below a floor.
# * **The encoder's `c^i`** — under scheduled sampling the decoder is given the fed-back frame;
#   the encoder `q(z | c^i, c^{i+1})` is given the same one, so `z` encodes the step from the
#   frame the decoder actually starts from.
# * **Mirroring** — the training windows and their left-right mirror images (`mirror=True`;
#   partners from the joint names, `mirror.py`): twice the data for the same clips.
#
# The other loss terms are divided by their values for the untrained network on a fixed batch
# — the paper's normalisation instead of weights.

# %%
bvh_options = options_for(dataset, skeleton_map, bvh_split)  # None for the named data sets
data = select_split(load_motion_data(dataset, data_path, cache_dir=cache_dir, options=bvh_options), split)
config = TrainConfig(
    kind="manifold", dataset=dataset, data_path=data_path, run_dir=str(run_dir), seed=seed, split=split,
    **({"skeleton_map": skeleton_map, "bvh_split": bvh_options.split} if bvh_options else {}),
    batch_size=batch_size, stage1_iterations=stage1_iterations, stage2_iterations=stage2_iterations,
    ss_epochs=ss_epochs, warmup_epochs=warmup_epochs, lr=lr, lr_final=lr_final, stage2_lr=stage2_lr,
    init_checkpoint=init_checkpoint, finetune_statistics=finetune_statistics,
    max_minutes=max_minutes or 0.0, threads=threads, progress=False, device=device, precision=precision,
    kl_weight=kl_weight, kl_normalisation=kl_normalisation, kl_free_bits=kl_free_bits,
    kl_warmup_epochs=kl_warmup_epochs, mirror=mirror,
    model={"latent_size": latent_size, "experts": experts,
           # only where changed, so that the released run's recorded fields stay as they were
           **({} if variational else {"variational": False}), **({} if hip_condition else {"hip_condition": False}),
           **({} if body == "lower" else {"body": body}),
           **({} if lower_body == "positions" else {"lower_body": lower_body})},
)

# Trainer resumes from run_dir/checkpoint.pt (or returns at once when that run is finished);
# it refuses a checkpoint trained with other settings rather than mix two runs in one folder.
checkpoint_path = run_dir / "checkpoint.pt"
if checkpoint_path.exists():
    print(f"found {checkpoint_path}: resuming (or loading, if finished)")

trainer = Trainer(config, data)
committed = committed_folder(dataset, split, output_dir.name, committed_dir)
restored = bool(restore_release) and not checkpoint_path.exists()
if restored:
    taken_back = restore_run(trainer, release_checkpoint, committed)
    outcome, trained_on, checkpoint_path = taken_back.outcome, taken_back.hardware, Path(release_checkpoint)
    display(Markdown(taken_back.note))
else:
    outcome = trainer.run()
    trained_on = None
    print(outcome)

# %%
train_contacts = trainer.frames.contacts.mean(dim=(0, 1)).numpy()
display(pd.DataFrame({"foot joint": [data.skeleton.names[j] for j in data.skeleton.feet],
                      "frames in contact": train_contacts}).set_index("foot joint"))
print(f"contact: speed below {conventions.CONTACT_SPEED_CM_PER_FRAME} cm/frame "
      f"({conventions.CONTACT_SPEED_CM_PER_FRAME * conventions.FPS:.0f} cm/s) on the training windows")

# %% [markdown]
# ## The budget against the paper's schedule
#
# The paper trains stage 1 with a learning rate falling linearly from 1e-4 to 1e-5 over
# 50,000 iterations, with `k = 5` epochs of teacher forcing followed by 5 epochs of scheduled
# sampling rising to 1, and stage 2 with a 10-epoch warm-up. Here an epoch is
# `Trainer.iterations_per_epoch` = (training windows × 2 sequences) / batch size, so the
# scheduled-sampling and warm-up lengths, given in epochs, map to iterations as below; the
# learning rate falls over *this* run's stage 1, whatever its length.

# %%
final = read_checkpoint(checkpoint_path, "manifold")
per_epoch = trainer.iterations_per_epoch
hardware = trained_on or hardware_record(trainer.device)
budget = pd.DataFrame({
    "iterations": [stage1_iterations, stage2_iterations, stage1_iterations + stage2_iterations],
    "epochs": [stage1_iterations / per_epoch, stage2_iterations / per_epoch, (stage1_iterations + stage2_iterations) / per_epoch],
    "% of the paper's 50,000": [100 * stage1_iterations / PAPER_MANIFOLD_ITERATIONS, 100 * stage2_iterations / PAPER_MANIFOLD_ITERATIONS,
                                 100 * (stage1_iterations + stage2_iterations) / PAPER_MANIFOLD_ITERATIONS],
}, index=["stage 1", "stage 2", "total"])
display(budget)
schedule = pd.DataFrame({
    "paper": ["1e-4 → 1e-5 over 50,000 it.", "5 epochs (k = 5)", "5 epochs", "10 epochs", "back to 1e-4"],
    "this run": [f"{lr:g} → {lr_final:g} over {stage1_iterations} it.",
                 f"{ss_epochs:g} epochs = {ss_epochs * per_epoch:.0f} it.",
                 f"{ss_epochs:g} epochs = {ss_epochs * per_epoch:.0f} it.",
                 f"{warmup_epochs:g} epochs = {warmup_epochs * per_epoch:.0f} it.",
                 f"to {stage2_lr or lr:g}" + (" (back to lr)" if not stage2_lr else " (stage2_lr)")],
}, index=["learning rate (stage 1)", "teacher forcing", "sampling probability 0 → 1", "stage 2 warm-up",
          "stage 2 peak rate"])
display(schedule)
training = {"steps_done": final["step"], "finished": final["step"] >= stage1_iterations + stage2_iterations,
            "elapsed_seconds": final["elapsed_seconds"], "iterations_per_epoch": per_epoch,
            "training_windows": int(trainer.frames.hip_position.shape[0]), "batch_size": batch_size}
display(Markdown(
    f"{training['steps_done']} of {stage1_iterations + stage2_iterations} iterations done "
    f"({'finished' if training['finished'] else 'NOT finished: the budget ran out'}) in "
    f"{final['elapsed_seconds']:.1f} s of training on {hardware['processor']} "
    f"({hardware['cpu_count']} CPUs, {hardware['torch_threads']} torch threads, CUDA {hardware['cuda']}); "
    f"{per_epoch:.1f} iterations per epoch ({training['training_windows']} training windows, batch {batch_size})."))
display(pd.Series(final["loss_scales"], name="loss scale (untrained value of each term)").to_frame())

# %% [markdown]
# ## Training curves
#
# Every logged term of both stages, raw (before division by its loss scale), on a log
# scale; `loss` is the total that was minimised (the sum of scaled terms). The foot and bone
# terms exist only in stage 2. The dashed line is the stage boundary.

# %%
log = pd.read_csv(trainer.log_path)
shutil.copy(trainer.log_path, output_dir / "losses.csv")
resumes = read_resumes(trainer.run_dir / RESUMES)
if resumes:
    atomic.write_text(output_dir / RESUMES, json.dumps(resumes, indent=1))
terms = ["loss", "rec", "kl", "foot", "bone"]
fig, axes = plt.subplots(1, len(terms), figsize=(3.3 * len(terms), 3.0), sharex=True)
ramp = (ss_epochs * per_epoch, 2 * ss_epochs * per_epoch)  # scheduled sampling rises from 0 to 1 here
for ax, term in zip(axes, terms):
    values = pd.to_numeric(log[term], errors="coerce")
    logged = log.assign(**{term: values.where(values > 0)}).dropna(subset=[term])
    if logged.empty:  # a budget that ended in stage 1 leaves the stage-2 terms unlogged
        ax.text(0.5, 0.5, "not logged", transform=ax.transAxes, ha="center", color="grey")
    else:
        training_plots.training_curves(ax, logged, [term], ylabel=f"{term} (raw, before its scale)")
    ax.axvspan(*ramp, color="#f2cc60", alpha=0.25, linewidth=0)
    training_plots.mark_stages(ax, log, {2: "stage 2"})
    training_plots.mark_resumes(ax, resumes)
    ax.set_title(term, fontsize=10)
training_plots.wall_clock_axis(axes[0], log)
fig.tight_layout()
plt.show()
display(Markdown(
    f"Faint: each logged point; line: a running mean. Shaded: the scheduled-sampling ramp "
    f"({ramp[0]:.0f}–{ramp[1]:.0f} it.), where the decoder is fed its own predictions more and more often, "
    f"so the reconstruction error *rises* there by design (it is measured on harder inputs), not a divergence. "
    f"Dashed: stage 2 begins, adding the foot and bone terms (their scales enter the total, so `loss` jumps). "
    + training_plots.resumes_sentence(resumes)))

# %%
steps = np.arange(stage1_iterations + stage2_iterations)
schedules = pd.DataFrame({"step": steps, "lr": [trainer.learning_rate(int(s)) for s in steps],
                          "sampling_probability": [trainer.sampling_probability(int(s)) for s in steps]})
schedules.to_csv(output_dir / "schedules.csv", index=False)
fig, (ax_lr, ax_ss) = plt.subplots(1, 2, figsize=(10, 2.8), sharex=True)
ax_lr.plot(schedules["step"], schedules["lr"], label="schedule")
ax_lr.plot(log["step"], log["lr"], ".", markersize=3, label="logged")
ax_lr.set_title("learning rate")
ax_ss.plot(schedules["step"], schedules["sampling_probability"], label="schedule")
ax_ss.plot(log["step"], log["sampling_probability"], ".", markersize=3, label="logged")
ax_ss.set_title("scheduled sampling: P(feed back the prediction)")
for ax in (ax_lr, ax_ss):
    ax.axvline(stage1_iterations, color="k", linestyle="--", linewidth=0.8)
    ax.set_xlabel("iteration")
    ax.legend(fontsize=8)
fig.tight_layout()
plt.show()

# %% [markdown]
# ## Reconstruction of the test split
#
# The test split is cut into sequences of `eval_sequence_length` frames (windows of twice
# that length, cut in two, as in training). From the ground-truth frame 1 (frame 0 gives the
# first velocity) the decoder is rolled out over the following frames, feeding back its own
# predictions, with the hip taken from the ground truth. So horizon `k` is `k` frames ahead and
# the last horizon is `eval_sequence_length − 2` (25 by default, the paper's rollout length). The latent is
# either the encoder's mean on the ground truth (**posterior**: can the decoder reproduce a
# motion it is told about?) or drawn from the prior `N(0, I)` (**prior**: a plausible motion
# of its own, not the recorded one). The baseline keeps each leg joint's last ground-truth
# velocity relative to the hip (**constant velocity**). The error is the mean Euclidean
# distance of the 6 hip-relative leg positions `p_L` to the ground truth, in cm.
#
# `checkpoint.pt` is the final model; `stage1.pt`, when the trainer left one, is the model at
# the end of stage 1 (before the foot and bone losses).

# %%
final_model = load_manifold(checkpoint_path)
stage1_path = run_dir / "stage1.pt"
stage1_model = load_manifold(stage1_path) if stage1_path.exists() else None
toe_height = manifold_eval.toe_ground_height(data)
sequence_cut = dict(window=2 * eval_sequence_length, offset=eval_sequence_length, length=eval_sequence_length)
evaluation = manifold_eval.evaluate_manifold(final_model, data, toe_height=toe_height, seed=seed, **sequence_cut)
stage1_eval = (manifold_eval.evaluate_manifold(stage1_model, data, toe_height=toe_height, seed=seed, **sequence_cut)
               if stage1_model is not None else None)
print(f"{evaluation.num_sequences} test sequences of {eval_sequence_length} frames; "
      f"planted toe height {toe_height:.2f} cm")
if stage1_model is None and restored:  # its checkpoint lived in the run folder: the figures it committed
    stage1_eval = committed_stage1(committed)
    print(f"stage 1: the measures this report committed in {committed} (its checkpoint is not kept)"
          if stage1_eval is not None else "stage 1: none committed; the comparison is skipped")
elif stage1_model is None:
    print(f"no {stage1_path}: the stage 1 vs stage 2 comparison is skipped")

# %%
horizons = evaluation.horizon_table()
if stage1_eval is not None:
    for method in manifold_eval.METHODS[:2]:
        horizons[f"{method} (stage 1)"] = stage1_eval.position_error[method]
horizons.to_csv(output_dir / "horizon_errors.csv")
fig, ax = plt.subplots(figsize=(6.5, 3.5))
labels = {"posterior": "posterior z", "prior": "prior z ~ N(0, I)", "constant_velocity": "constant velocity"}
for method, label in labels.items():
    ax.plot(evaluation.horizons, evaluation.position_error[method], marker="o", markersize=3, label=label)
ax.set_xlabel("frames ahead")
ax.set_ylabel("lower-body position error (cm)")
ax.set_title("autoregressive reconstruction, test split")
ax.legend()
fig.tight_layout()
plt.show()
display(horizons.loc[[h for h in horizons.index if h == 1 or h % 5 == 0]])  # every horizon in horizon_errors.csv

first_compared = 5
verdict = evaluation.beats_baseline("posterior", "constant_velocity", first=first_compared)
display(Markdown(
    f"**Posterior z {'beats' if verdict['all'] else 'does NOT beat'} constant velocity at every horizon "
    f"{verdict['from']}–{verdict['to']}**"
    + ("." if verdict["all"] else f": it is no better at horizons {verdict['horizons_not']}.")
    + f" (Sequences of {eval_sequence_length} frames have horizons up to {verdict['to']}.)"))

# %% [markdown]
# ## Bone lengths and foot skate
#
# Bone-length error: `| |p_j − p_parent| − length |` of the six leg bones below the hip
# joints (the upper-leg joints sit where the given hip rotation puts them), over the
# predicted frames, in cm — the ground truth's is the numerical floor. Foot skate: paper
# Eq. 15, `v_f · clamp(2 − 2h/H, 0, 1)` with `H = 2.5` cm, `v_f` the toe's horizontal speed
# in cm/frame, for toes placed at hip position + `p_L`, `h` measured above the planted toe
# height of the data set (as the benchmark does).

# %%
def measures_table(ev):
    return pd.DataFrame({"bone-length error (cm)": pd.Series(ev.bone_error),
                         "foot skate (cm/frame)": pd.Series(ev.foot_skate)})


quality = measures_table(evaluation)
if stage1_eval is not None:
    quality = pd.concat({"stage 2 (final)": quality, "stage 1": measures_table(stage1_eval)}, axis=1)
quality.to_csv(output_dir / "bone_and_foot_skate.csv")
display(quality.style.format("{:.3f}"))
if stage1_eval is not None:
    display(Markdown(
        f"Foot skate of the posterior rollout: stage 1 {stage1_eval.foot_skate['posterior']:.3f} → "
        f"stage 2 {evaluation.foot_skate['posterior']:.3f} cm/frame (ground truth {evaluation.foot_skate['ground_truth']:.3f})."))

# %% [markdown]
# ## The gate
#
# Expert weights along the posterior rollouts of a few test sequences (stacked: they sum to
# 1 at every frame), and over all test steps the share of steps each expert leads (has the
# largest weight) and its mean weight. A gate that always picks one expert wastes the others.

# %%
n_seq = evaluation.num_sequences
shown = np.unique(np.linspace(0, n_seq - 1, min(3, n_seq)).astype(int))
gates = manifold_eval.gate_weights(final_model, evaluation.sequences, shown)
rows = []
fig, axes = plt.subplots(1, len(shown), figsize=(4 * len(shown), 2.8), sharey=True, squeeze=False)
for ax, seq, gate in zip(axes[0], shown, gates):
    frames_ahead = np.arange(1, gate.shape[0] + 1)
    ax.stackplot(frames_ahead, gate.T, labels=[f"expert {e}" for e in range(gate.shape[1])])
    clip = data.clips[evaluation.clip_of[seq]]["name"]
    ax.set_title(f"sequence {seq}\n{Path(clip).stem}", fontsize=8)  # two lines: the clip names are long
    ax.set_xlabel("frames ahead")
    rows += [{"sequence": int(seq), "clip": clip, "frame_ahead": int(t), **{f"expert_{e}": float(w) for e, w in enumerate(g)}}
             for t, g in zip(frames_ahead, gate)]
axes[0][0].set_ylabel("gate weight")
axes[0][-1].legend(fontsize=7, loc="center left", bbox_to_anchor=(1, 0.5))
fig.tight_layout()
plt.show()
pd.DataFrame(rows).to_csv(output_dir / "gate_over_time.csv", index=False)

usage = pd.DataFrame(manifold_eval.gate_usage(evaluation.gate))
usage.index.name = "expert"
usage.to_csv(output_dir / "gate_usage.csv")
fig, ax = plt.subplots(figsize=(5, 2.8))
ax.bar(usage.index, usage["lead_fraction"], color=[f"C{e}" for e in usage.index])
ax.set_xlabel("expert")
ax.set_ylabel("share of test steps it leads")
ax.set_xticks(usage.index)
fig.tight_layout()
plt.show()
display(usage)

# %% [markdown]
# ## The latent space
#
# The KL divergence of each latent dimension from the prior, `−0.5 (1 + σ − μ² − e^σ)`,
# averaged over every ground-truth step of the test sequences. A dimension below 0.01 nats
# is *collapsed*: its posterior is the prior, so it tells the decoder nothing.

# %%
kl = pd.DataFrame({"kl": evaluation.kl_per_dim, "collapsed": evaluation.kl_per_dim < manifold_eval.COLLAPSED_KL})
kl.index.name = "dimension"
kl.to_csv(output_dir / "kl_per_dim.csv")
fig, ax = plt.subplots(figsize=(8, 2.8))
ax.bar(kl.index, kl["kl"], color=np.where(kl["collapsed"], "#bbbbbb", "C0"))
ax.axhline(manifold_eval.COLLAPSED_KL, color="k", linestyle="--", linewidth=0.8, label="collapse threshold 0.01")
if (kl["kl"] > 0).any():
    ax.set_yscale("log")
ax.set_xlabel("latent dimension")
ax.set_ylabel("KL (nats)")
ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
fig.tight_layout()
plt.show()
collapsed = evaluation.collapsed_dimensions()
active = evaluation.active_dimensions()
display(Markdown(f"{len(active)} of {len(kl)} latent dimensions are active (KL > {manifold_eval.ACTIVE_KL} nats); "
                 f"{len(collapsed)} are collapsed (KL < {manifold_eval.COLLAPSED_KL})"
                 + (f": {collapsed}." if collapsed else ".")))

# %% [markdown]
# ## Rollouts next to the ground truth
#
# Global positions: the recorded hip, upper legs and upper body, with the six positional leg
# joints placed at the ground-truth hip + the rollout's `p_L`. Hip in red, legs in blue.

# %%
colors = plots.joint_group_colors(data.skeleton)
for seq in shown[:2]:
    motions = {"ground truth": evaluation.sequences.positions[seq, 1:].numpy()}
    for method in manifold_eval.LATENTS:
        motions[f"{method} z"] = manifold_eval.global_positions(evaluation.sequences, evaluation.rollouts[method], int(seq),
                                                                data.skeleton)
    anim = plots.animate_motions(motions, data.skeleton.parents, colors=colors,
                                 title=f"test sequence {seq}: {data.clips[evaluation.clip_of[seq]]['name']}")
    display(plots.animation_html(anim))

# %% [markdown]
# ## Release and summary

# %%
if restored:  # the release record the run wrote stays as it was
    if (committed / "release.json").is_file():
        shutil.copy(committed / "release.json", output_dir / "release.json")
    print(f"drawn again from {release_checkpoint}: nothing exported")
elif release_checkpoint:
    sha256 = trainer.export(release_checkpoint)
    release = {"path": str(release_checkpoint), "sha256": sha256, "step": final["step"],
               "dataset": dataset, "train_config": json.loads(json.dumps(dataclasses.asdict(config))),
               "model_config": dataclasses.asdict(final_model.cfg)}
    atomic.write_text(output_dir / "release.json", json.dumps(release, indent=1))
    assert file_sha256(release_checkpoint) == sha256
    print(f"exported {release_checkpoint} (sha256 {sha256})")
else:
    print("release_checkpoint is empty: nothing exported")

summary = {
    "dataset": dataset, "profile": profile, "seed": seed, "run_dir": str(run_dir),
    "iterations": {"stage1": stage1_iterations, "stage2": stage2_iterations, **training,
                   "epochs": (stage1_iterations + stage2_iterations) / per_epoch,
                   "percent_of_paper_50000": 100 * (stage1_iterations + stage2_iterations) / PAPER_MANIFOLD_ITERATIONS},
    "schedule": {"lr": lr, "lr_final": lr_final, "stage2_lr": stage2_lr, "ss_epochs": ss_epochs,
                 "warmup_epochs": warmup_epochs},
    "model": dataclasses.asdict(final_model.cfg),
    "hardware": hardware,
    "loss_scales": final["loss_scales"],
    "evaluation": evaluation.summary(),
    "posterior_beats_constant_velocity": verdict,
    "stage1": stage1_eval.summary() if stage1_eval is not None else None,
}
atomic.write_text(output_dir / "summary.json", json.dumps(summary, indent=1))
display(pd.DataFrame({m: {"mean error (cm)": v["mean"], f"error at {evaluation.horizons[-1]} frames (cm)": v["last"]}
                      for m, v in summary["evaluation"]["position_error_cm"].items()}).T)


# %% tags=["result-card"]
from motion_transition.study.cards import manifold_card, show_card

card = show_card(output_dir, **manifold_card(summary))
