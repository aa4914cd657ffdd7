# %% [markdown]
# # 02 · The transition sampler
#
# The sampler of Tang et al. 2022 (spec section 3) learns to drive the **frozen** motion
# manifold from notebook 01 towards a target frame: at every frame it reads the current state,
# the target and their offset (three encoders with PLU, 512 → 256 units in the paper), adds the
# time-to-arrival embedding `z_dt` to each encoding and the scheduled target noise `z_target`
# to the target and offset encodings, runs an LSTM (1024 units in the paper; this run's sizes
# are among its parameters), and its parse decoder emits
# the latent `z` (tanh × 4.5), the next hip velocity and the angular velocities of the upper
# body and the hip. The manifold decoder turns `(z, v_h)` and the current frame into the next
# lower body; the assembled frame is fed back (no teacher forcing).
#
# This notebook trains (or resumes, or loads) a sampler and shows its losses, the noise
# schedule `λ(dt)`, transitions beside the ground truth and the interpolation baseline, and
# several samples of one query. It is also the unit of the ablation sweeps (notebooks 04, 05):
# every variant is one execution of this notebook with its own parameters, and its headline
# numbers land in `summary.json`.

# %% tags=["parameters"]
dataset = "synthetic"
data_path = "build/synthetic"
output_dir = "reports/synthetic/02_sampler_data"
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
manifold_checkpoint = "build/runs/synthetic/manifold/checkpoint.pt"
# Fine-tuning (TrainConfig.init_checkpoint): a sampler checkpoint to start from instead of a random
# initialisation ("" = from scratch), its statistics kept ("keep") or recomputed ("recompute").
init_checkpoint = ""
finetune_statistics = "keep"
run_dir = "build/runs/synthetic/sampler"
batch_size = 8
iterations = 30
lr = 1e-3
max_minutes = 0.0
checkpoint_every = 50
threads = 0  # torch threads for training; 0 leaves the default
# Speed (train.py): CUDA when present / bfloat16 products where native, the batch-size rule of
# the learning rate (sqrt: lr * sqrt(batch_size / lr_reference_batch)), the fused step, and
# torch.compile of the per-frame step (about 1.5 min of compilation first; the full profile's).
device = "auto"
precision = "auto"
lr_batch_rule = "none"
lr_reference_batch = 32
fused_step = True
compile_step = False
# The recipe: loss terms in SI units under the paper's weights ("cm": positions in the data's
# centimetres, so the position and foot terms weigh 100x more; "untrained": each term divided
# by its untrained value, the first recipe), and mirrored training windows.
loss_units = "si"
mirror = True
# Sampler configuration (model.SamplerConfig); the defaults are the paper's.
lstm_size = 1024
encoder_hidden = 512
encoding_size = 256
target_noise = True
target_noise_std = 0.5
t_zero = 5.0
t_period = 30.0
noise_decay = True
noise_on = ["target", "offset"]
time_embedding = True
time_embedding_size = 256
time_embedding_clamp = 30.0
context_frames = 10
# "manifold": the method; "direct": RTN (Harvey et al. 2020 as the paper retrains it, its
# adversarial terms left out): the decoder predicts the next frame itself, legs by FK.
next_frame = "manifold"
# The sampler's L_foot term (RTN: off; "RTN + skating loss": on).
sampler_foot_loss = True
# [open] What L_foot measures: "positions" (the paper's |v_L + v_h|) or "rotations" (the feet that
# forward kinematics of the predicted rotations draws; TrainConfig.sampler_foot_term).
sampler_foot_term = "positions"
# L_foot's weight: 0.5 as the paper's (issue 35's second fix raises it; TrainConfig.sampler_foot_weight).
sampler_foot_weight = 0.5
min_transition = 5
max_transition = 30
# What to do after training.
evaluate = True
robustness = True
release_checkpoint = ""
# True: draw this report again without training or a run folder: when run_dir holds no
# checkpoint, the weights are release_checkpoint's and the training log and hardware are those
# this report committed (Trainer.restore_release); nothing is exported. `make reports` sets it.
restore_release = False
# Where this report's committed figure data lie ("": reports/<data set>[-<split>]/02_sampler_data).
committed_dir = ""
n_examples = 4  # content groups drawn as filmstrips and GIFs (0: none: the sweeps' variant reports stay light)
n_samples = 4
# Torch threads of every evaluation call: a fixed count gives the same figures whoever evaluates
# (another count may split the products differently, and a long rollout grows the difference).
evaluation_threads = 2
durations = [5, 8, 15, 30, 45, 60, 90]  # changed-duration checks (training range: 5-30)
# Time the real-time path (compact int8 graph in the bound loop, batch 1, one thread) on this
# machine: the latency axis of the size sweep.
realtime_latency = True

# %%
from motion_transition.util.repository import enter_root

enter_root()  # paths are relative to the repository root, wherever Jupyter starts the kernel

import dataclasses
import json
import time
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import torch
from IPython.display import Markdown, display

from motion_transition.util import atomic
from motion_transition.evaluation import benchmark, experiments as evaluation
from motion_transition.study import filmstrip, training_plots
from motion_transition.study.committed import committed_folder, restore_run
from motion_transition.study.cards import budget_sentence
from motion_transition.study.variant_pages import readable
from motion_transition.data.skeleton import forward_kinematics_quat
from motion_transition.data.generic_bvh import options_for
from motion_transition.util.hardware import hardware_record
from motion_transition.data.datasets import load_motion_data, select_split
from motion_transition.models.model import StepperRefusal, target_noise_scale
from motion_transition.training.config import PAPER_SAMPLER_ITERATIONS, TrainConfig
from motion_transition.training.trainer import Trainer
from motion_transition.training.log import RESUMES, read_resumes
from motion_transition.inference.transition import TransitionGenerator
from motion_transition.evaluation.benchmark import benchmark_method

out = Path(output_dir)
out.mkdir(parents=True, exist_ok=True)
bvh_options = options_for(dataset, skeleton_map, bvh_split)  # None for the named data sets
data = select_split(load_motion_data(dataset, data_path, cache_dir=cache_dir, options=bvh_options), split)
display(Markdown(", ".join(f"{k.replace('_', ' ')} {v:,}" if isinstance(v, int) else f"{k} `{v}`"
                           for k, v in data.summary().items()) + "."))

# %% [markdown]
# ## Training
#
# Losses `L_rot + L_leg + 0.5 L_pos,rot + 0.5 L_bone + 0.5 L_foot` (spec section 3), AMSGrad
# at a constant learning rate of 1e-3, a transition length drawn from 5 to 30 frames every
# step inside the 50-frame training windows (random crop), 10 context frames on which the LSTM is
# warmed. Choices the paper leaves **[open]**, made here and exposed as parameters above:
#
# * the loss terms are in SI units — positions in metres, 6-D rotation differences as they
#   are — under the paper's weights, so `0.5 L_pos,rot` weighs half of `L_rot` as the paper
#   writes (`loss_units="si"`). The first recipe divided each term by its untrained value,
#   which made the rotation term weigh ~190× the FK position term (`loss_units="untrained"`);
#   `loss_units="cm"` keeps positions in the data's centimetres (the paper does not say which
#   unit its weights assume), where the position and foot terms outweigh the rotation term.
#   SI by measurement: 1,000 iterations of each on one manifold, SI scored best of the three
#   on L2P, foot skate and arrival at 5, 15, 30 and 45 frames, and `cm` did not lower the foot
#   skate (README, "loss units"). The effective weight of each raw term is printed below;
# * the training windows are joined by their left-right mirror images (`mirror=True`);
# * a batch larger than the paper's 32 scales the learning rate by `lr_batch_rule`
#   (`sqrt`: × √(batch / 32), the square-root rule for Adam; notebook 06 measures it);
# * the generated frames include the target frame itself (its error is in the loss), so the
#   sampler is taught to arrive; the benchmark scores only the frames before it;
# * `z_target` has standard deviation `target_noise_std` (the paper says "variance 0.5"),
#   one draw per transition scaled by `λ(dt)`;
# * `dt` is clamped to `time_embedding_clamp` frames before the sinusoid, so durations longer
#   than the training range reuse the embedding of the longest trained one;
# * Adam's β for the sampler are not stated; PyTorch's defaults (0.9, 0.999) are used.

# %%
sampler_fields = dict(lstm_size=lstm_size, encoder_hidden=encoder_hidden, encoding_size=encoding_size,
                      target_noise=target_noise, target_noise_std=target_noise_std,
                      t_zero=t_zero, t_period=t_period, noise_decay=noise_decay, noise_on=list(noise_on),
                      time_embedding=time_embedding, time_embedding_size=time_embedding_size,
                      time_embedding_clamp=time_embedding_clamp, context_frames=context_frames,
                      next_frame=next_frame)
config = TrainConfig(kind="sampler", dataset=dataset, data_path=data_path, run_dir=run_dir, seed=seed, split=split,
                     **({"skeleton_map": skeleton_map, "bvh_split": bvh_options.split} if bvh_options else {}),
                     batch_size=batch_size, iterations=iterations, lr=lr, lr_final=lr, betas=(0.9, 0.999),
                     manifold_checkpoint=manifold_checkpoint, min_transition=min_transition,
                     init_checkpoint=init_checkpoint, finetune_statistics=finetune_statistics,
                     max_transition=max_transition, max_minutes=max_minutes, checkpoint_every=checkpoint_every,
                     threads=threads, progress=False, device=device, precision=precision, lr_batch_rule=lr_batch_rule,
                     lr_reference_batch=lr_reference_batch, fused_step=fused_step, compile_step=compile_step,
                     loss_units=loss_units, sampler_foot_loss=sampler_foot_loss, sampler_foot_term=sampler_foot_term,
                     sampler_foot_weight=sampler_foot_weight,
                     mirror=mirror, model=sampler_fields)
trainer = Trainer(config, data)
print(f"learning rate {trainer.learning_rate(0):.2e} ({lr:g} x {trainer.lr_factor:.3f}, rule {lr_batch_rule!r}); "
      f"precision {trainer.precision} on {trainer.device}")
committed = committed_folder(dataset, split, out.name, committed_dir)
restored = bool(restore_release) and not (Path(run_dir) / "checkpoint.pt").exists()
t0 = time.perf_counter()
if restored:
    taken_back = restore_run(trainer, release_checkpoint, committed, hardware_at=("schedule", "hardware"))
    run, hardware = taken_back.outcome, taken_back.hardware
    display(Markdown(taken_back.note))
else:
    run = trainer.run()
    hardware = hardware_record(trainer.device)
display(Markdown(f"Step {run['step']:,} of {iterations:,}"
                 + (" (finished)" if run.get("finished") else " (stopped by its wall-clock budget)" if
                    run.get("stopped_by_budget") else "") + f"; this call took {time.perf_counter() - t0:.0f} s."))
display(pd.Series(trainer.effective_weights(), name="effective weight of each raw term").to_frame())
schedule = {"iterations_done": trainer.step, "iterations_planned": iterations,
            "paper_iterations": PAPER_SAMPLER_ITERATIONS,
            "fraction_of_paper": trainer.step / PAPER_SAMPLER_ITERATIONS,
            "epochs": trainer.step / trainer.iterations_per_epoch, "batch_size": batch_size,
            "training_seconds": trainer.elapsed, "hardware": hardware}
Markdown(budget_sentence({"schedule": schedule}))

# %% [markdown]
# The paper trains for 300,000 iterations (about a day on an RTX 2080). The line above says how
# far this run got: `fraction_of_paper` is the share of that schedule it ran.

# %%
log = pd.read_csv(Path(run_dir) / "log.csv")
log.to_csv(out / "losses.csv", index=False)
resumes = read_resumes(trainer.run_dir / RESUMES)
if resumes:
    atomic.write_text(out / RESUMES, json.dumps(resumes, indent=1))
terms = [c for c in ("rot", "leg", "pos", "bone", "foot") if c in log]
fig, axes = plt.subplots(1, 2, figsize=(13, 4), gridspec_kw={"width_ratios": [1.25, 1]})
window = training_plots.training_curves(axes[0], log, terms, scale=trainer.effective_weights(), ylabel="weighted term")
axes[0].set_title("loss terms as weighted in the total", fontsize=10)
axes[0].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False, fontsize=8)
training_plots.training_curves(axes[1], log, ["loss"], ylabel="weighted total")
axes[1].set_title("total loss", fontsize=10)
for ax in axes:
    training_plots.wall_clock_axis(ax, log)
    training_plots.mark_resumes(ax, resumes)
plt.tight_layout()
plt.show()
display(Markdown(f"Faint: each logged point (a random transition length each step, so the loss jumps); line: "
                 f"the running mean of {window} points. Top axis: minutes of training on {hardware['processor']}. "
                 + training_plots.resumes_sentence(resumes)))

# %% [markdown]
# ## The noise decay `λ(dt)`
#
# `λ = clamp((dt − t_zero) / (t_period − t_zero), 0, 1)`: no noise in the last `t_zero`
# frames, full noise from `t_period` frames away; the sampler attends to the target only as it
# nears it, and learns to tolerate targets it cannot yet reach.

# %%
dts = np.arange(0, 61)
lam = target_noise_scale(torch.as_tensor(dts), t_zero, t_period).numpy() if noise_decay else np.ones(len(dts))
if not target_noise:
    lam = np.zeros(len(dts))
pd.DataFrame({"dt": dts, "lambda": lam}).to_csv(out / "noise_decay.csv", index=False)
plt.figure(figsize=(6, 3))
plt.plot(dts, lam)
plt.xlabel("dt (frames to the target)")
plt.ylabel("λ(dt)")
plt.title(f"noise scale, t_zero={t_zero:g}, t_period={t_period:g}, std={target_noise_std:g}")
plt.show()

# %% [markdown]
# ## Transitions beside the ground truth and the interpolation
#
# One test-split benchmark window per content group, picked by rule: the window whose hip
# travels over the 30-frame transition nearest its group's median (not at random, not by eye).
# Each strip: the last context frames (grey, given), the transition (blue, darker as time goes
# on), the target frame (red) and the ground truth's target pose (dashed red, so that a miss
# shows), the hip's trail and the floor; seen from 40° off the side. Beside the report, a GIF of
# each (`02_sampler_data/motion/`), a file to keep.

# %%
ckpt_for_eval = Path(run_dir) / "inference.pt"
trainer.export(ckpt_for_eval)
generator = TransitionGenerator.from_checkpoint(ckpt_for_eval, device)
bench = benchmark.load_benchmark(data)
C = bench.context
n_show = 30
shown = dict(list(filmstrip.content_examples(generator, bench, n_show).items())[:n_examples])
for group, example in shown.items():
    fig = filmstrip.filmstrip_figure(example, bench.skeleton.parents)
    display(fig)
    gif = filmstrip.write_gif(out / "motion" / f"{filmstrip.file_stem(group)}.gif", example, bench.skeleton.parents)
    display(Markdown(f"[{gif.name}]({out.name}/motion/{gif.name}) ({gif.stat().st_size / 1e3:.0f} kB): "
                     f"the same transition, played."))
# The samples below use one window: the first group's, else the first window.
drawn = [example.window for example in shown.values()] or [0]

# %% [markdown]
# ## Several samples of one query
#
# At evaluation the paper uses no target noise, so a query has one answer. Drawing `z_target`
# from different seeds (the training-time noise, scaled by `λ(dt)`) gives different
# transitions to the same target: the spread shows what the noise lets vary.

# %%
w = int(drawn[0])
q, p = bench.local_quats[w:w + 1], bench.root_positions[w:w + 1]
samples = {}
for s in range(n_samples):
    g = generator.generate_transition((q[:, :C], p[:, :C]), (q[:, C + n_show], p[:, C + n_show]), n_show, seed=s)
    samples[f"seed {s}"] = g["root_positions"][0]
fig, ax = plt.subplots(figsize=(6, 5))
ax.plot(bench.root_positions[w, :C, 0], bench.root_positions[w, :C, 2], "k-", lw=3, label="context")
ax.plot(bench.root_positions[w, C:C + n_show + 1, 0], bench.root_positions[w, C:C + n_show + 1, 2], "k--", label="ground truth")
for name, roots in samples.items():
    ax.plot(roots[:, 0], roots[:, 2], label=name)
ax.scatter([bench.root_positions[w, C + n_show, 0]], [bench.root_positions[w, C + n_show, 2]], c="r", marker="*", s=150, label="target")
ax.set(xlabel="x (cm)", ylabel="z (cm)", title="hip trajectories of several samples")
ax.set_aspect("equal", adjustable="datalim")
ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
plt.show()
pd.DataFrame({name: np.linalg.norm(r[:, [0, 2]] - samples["seed 0"][:, [0, 2]], axis=-1) for name, r in samples.items()}).to_csv(
    out / "sample_spread.csv", index_label="frame")

# %% [markdown]
# ## How loud the noise is, as the sampler receives it
#
# `λ(dt)` above is a factor; what matters is the size of the noise next to the encodings it is
# added to. On the test windows (the state at the last context frame, the target 30 frames
# later), per `dt`: the mean norm of the scaled noise (8 draws per window) over the mean norm
# of the target and offset encodings (encoder outputs plus `z_dt`). A ratio near 1 drowns the
# target's information; near 0 the noise barely moves the encoding.

# %%
loudness = evaluation.noise_loudness(generator.sampler, bench, seed=seed)
loudness.to_csv(out / "noise_loudness.csv", index=False)
fig, ax = plt.subplots(figsize=(6, 3))
ax.plot(loudness["dt"], loudness["noise_to_target"], label="noise / target encoding")
ax.plot(loudness["dt"], loudness["noise_to_offset"], label="noise / offset encoding")
ax.axvspan(min_transition, max_transition, color="0.9", zorder=0)
ax.set(xlabel="dt (frames to the target)", ylabel="norm ratio", title="z_target against the encodings it is added to")
ax.legend(fontsize=8)
plt.show()

# %% [markdown]
# ## Scores of this run
#
# The benchmark (spec section 5) on the test split, and — for the ablations — the robustness
# checks of notebook 03: far targets and changed durations (no target noise at evaluation).

# %%
summary = {"dataset": dataset, "profile": profile, "seed": seed, "config": dataclasses.asdict(trainer.model.cfg),
           "schedule": schedule, "run": run, "noise_loudness": loudness.to_dict(orient="records")}
if evaluate:
    model = benchmark_method(ckpt_for_eval, device=str(trainer.device), threads=evaluation_threads)
    methods = {"interp": benchmark.BASELINES["interp"], "model": model}
    results = benchmark.evaluate(bench, methods, (5, 15, 30, 45), by_content=True)
    # Kept apart from the benchmark over all windows, which every reader of a summary reads as
    # {method: {metric: ...}}: the sweeps judge a fix for standing feet on the standing windows.
    summary["benchmark_by_content"] = results.pop("by_content")
    summary["benchmark"] = results
    display(readable(benchmark.results_table(results)).round(4).fillna("–"))
    if robustness:
        far = evaluation.far_targets(bench, methods)
        dur = evaluation.changed_duration(bench, methods, durations=tuple(durations), slow_factor=0)
        summary["far_targets"] = far.to_dict(orient="records")
        summary["changed_duration"] = dur.to_dict(orient="records")
        display(readable(far.set_index(["target", "method"])).round(3))
        display(readable(dur.set_index(["frames", "speed", "method"]).drop(columns=["n_windows", "seconds"],
                                                                           errors="ignore")).round(3))

# %% [markdown]
# ### Where it fails, drawn
#
# The queries above, on one window (the walk group's typical one): the target twice as far and
# behind the character, the 30-frame transition squeezed into 5 frames and slowed down 10×. No
# ground truth exists for them: the dashed red pose is the target asked for, and a blue last
# pose far from it is a miss. These strips keep every pose where it stands (no spreading).

# %%
if robustness and n_examples:
    failing = filmstrip.failure_examples(generator, bench, drawn[list(shown).index("walk")] if "walk" in shown
                                         else drawn[0])
    for name, example in failing.items():
        display(filmstrip.filmstrip_figure(example, bench.skeleton.parents))
        gif = filmstrip.write_gif(out / "motion" / f"fails-{filmstrip.file_stem(name)}.gif", example,
                                  bench.skeleton.parents)
        display(Markdown(f"[{gif.name}]({out.name}/motion/{gif.name}) ({gif.stat().st_size / 1e3:.0f} kB)"))

# %% [markdown]
# ## Does the sampler's `z` matter?
#
# The sampler steers the frozen manifold decoder through `z`. If the manifold's latent is live,
# replacing the chosen `z` by zeros (the prior's mean) or by draws from the prior `N(0, I)`
# must change the legs, and with them the scores. Below: the benchmark with the sampler's own
# `z`, with `z = 0` and with prior draws (seeded), and the mean distance of the leg joints from
# the sampler's own transitions.

# %%
if evaluate and next_frame != "manifold":
    display(Markdown("RTN drives no manifold and chooses no `z`: nothing to override."))
elif evaluate:
    torch.manual_seed(seed)
    overrides = {"sampler z": None, "z = 0": "zeros", "z ~ N(0, I)": "prior"}
    latent_methods = {name: benchmark_method(ckpt_for_eval, device=str(trainer.device), latent_override=o,
                                                threads=evaluation_threads)
                      for name, o in overrides.items()}
    latent_results = benchmark.evaluate(bench, latent_methods, (15, 30))
    display(benchmark.results_table(latent_results).round(4))
    C = bench.context
    legs = data.skeleton.lower
    own = latent_methods["sampler z"](bench.local_quats, bench.root_positions, C, 30)
    _, own_positions = forward_kinematics_quat(own[0], own[1], data.skeleton.offsets, data.skeleton.parents)
    leg_shift = {}
    for name in ("z = 0", "z ~ N(0, I)"):
        q_other, p_other = latent_methods[name](bench.local_quats, bench.root_positions, C, 30)
        _, positions = forward_kinematics_quat(q_other, p_other, data.skeleton.offsets, data.skeleton.parents)
        relative = (positions - positions[..., :1, :])[..., legs, :] - (own_positions - own_positions[..., :1, :])[..., legs, :]
        leg_shift[name] = float(np.linalg.norm(relative, axis=-1).mean())
    summary["latent_matters"] = {"benchmark": latent_results, "leg_shift_cm": leg_shift}
    display(Markdown(", ".join(f"{k}: the legs (hip-relative) move {v:.2f} cm on average from the sampler's own"
                               for k, v in leg_shift.items()) + " (30-frame transitions, test windows)."))

# %% [markdown]
# ## Latency of the real-time path
#
# What a game would run per character and frame: the compact graph with int8 weights (the
# products that read input features stay float32) in onnxruntime's bound-buffer loop, batch 1,
# one thread, on one benchmark window; median, 90th and 99th percentile over 20 transitions of
# 30 frames (the study's one latency benchmark, `evaluation.latency`), on the machine named
# below, with the floor its weights set at the memory read rate measured here. This is the
# latency axis of the size sweep; the full comparison of inference paths is
# `benchmarks/bench_inference.py`.

# %%
if realtime_latency:
    try:
        latency = evaluation.realtime_latency(ckpt_for_eval, bench)  # a LatencyRecord: its CPU, loads, read rate
        summary["realtime"] = latency.as_dict()
        display(Markdown(latency.describe()))
    except StepperRefusal as refused:  # RTN, or a manifold row the compact path does not implement
        display(Markdown(f"Not timed: {refused}."))
else:
    display(Markdown("Not timed in this render (`realtime_latency` off: other runs shared the host, so a "
                     "figure taken now would not be the machine's). The released pair's latency is the "
                     "inference benchmark's (`benchmarks/bench_inference.py`), shown with its host in 03."))

# %%
if restored:
    summary["release"] = {"path": release_checkpoint, "sha256": run["release_sha256"], "drawn_again": True}
elif release_checkpoint:
    sha = trainer.export(release_checkpoint)
    summary["release"] = {"path": release_checkpoint, "sha256": sha}
atomic.write_text(out / "summary.json", json.dumps(summary, indent=1, default=str))  # a sweep reads it as "done"
if summary.get("release"):
    display(Markdown(f"Release: `{summary['release']['path']}`, sha256 `{summary['release']['sha256']}`."))


# %% tags=["result-card"]
from motion_transition.study.cards import show_card, variant_card

if "benchmark" in summary:  # a run that was evaluated
    card = show_card(out, **variant_card(summary, "How well does the sampler trained here make transitions, "
                                                  "against Interpolation and the paper?", note="",
                                          against_paper=True))
