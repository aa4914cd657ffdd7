# %% [markdown]
# # 03 · Evaluation against the baselines
#
# The trained sampler of notebook 02 on the test split, scored with the LaFAN1 benchmark
# protocol (spec section 5: windows of 65 frames at offset 40, 10 context frames, transitions of
# 5, 15, 30 and 45 frames; L2Q on global quaternions, L2P on global positions z-scored with the
# training statistics, NPSS on global quaternions) and the paper's foot-skate metric (Eq. 15,
# `v_f · clamp(2 − 2h/H, 0, 1)`, `H` = 2.5 cm, toe joints, in **cm/frame**, with `h` measured
# above the data set's planted toe height). No target noise at evaluation.
#
# Then the paper's other experiments: the per-content breakdown (its Table 6), changed
# durations (its Table 7), far targets (shown only in its video) and the time per frame.

# %% tags=["parameters"]
dataset = "synthetic"
data_path = "build/synthetic"
output_dir = "reports/synthetic/03_evaluation_data"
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
sampler_checkpoint = "build/runs/synthetic/sampler/inference.pt"
lengths = [5, 15, 30, 45]
slow_factor = 100
slow_windows = 8
# Calls timed for the time per generated frame; 0 while other runs train: keep the figure an
# earlier, quiet render of this report committed (its host stated), or say it was not timed.
timing_repeats = 5
# Where this report's committed figure data lie ("": reports/<data set>[-<split>]/03_evaluation_data).
committed_dir = ""
# Where the eager model is scored: "auto" is CUDA when present (the timing below is on the CPU).
device = "auto"
# Torch threads of every evaluation call: a fixed count gives the same figures whoever evaluates
# (another count may split the products differently, and a long rollout grows the difference).
evaluation_threads = 2
# JSON written by benchmarks/bench_inference.py on this data set's checkpoint ("" = none).
inference_benchmark = ""
# Faster inference paths scored like the model (fast_inference.BACKENDS), and the batch they
# run at: the int8 graphs quantize each product's input per call, over the whole batch
inference_paths = ["compact-onnx", "compact-int8", "compact-int8-all"]
inference_batch = 256
# The run-time foot-contact clean-up scored as its own row ("model + clean-up"): the blend in
# frames (inference.foot_lock; 0 = not scored). It is never the model's own figure.
foot_lock_frames = 4
# [open] The clean-up also eases the last foot_lock_frames onto the target (each frame's pace
# carried to the target, the ramp's share of the difference added); false: the feet only.
foot_lock_ease = True

# %%
from motion_transition.util.repository import enter_root

enter_root()  # paths are relative to the repository root, wherever Jupyter starts the kernel

import json
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from IPython.display import Markdown, display

from motion_transition.util import atomic
from motion_transition.evaluation import benchmark, experiments as evaluation
from motion_transition.evaluation.latency import bench_records, latency_table, read_latency
from motion_transition.models.checkpoints import read_checkpoint
from motion_transition.data.datasets import load_motion_data, select_split
from motion_transition.data.generic_bvh import options_for
from motion_transition.util.hardware import hardware_record
from motion_transition.training.config import PAPER_SAMPLER_ITERATIONS
from motion_transition.inference import foot_lock
from motion_transition.inference.transition import TransitionGenerator
from motion_transition.evaluation.benchmark import benchmark_method
from motion_transition.study.committed import committed_folder, kept_timing
from motion_transition.study.variant_pages import READABLE_NAMES, tidy

out = Path(output_dir)
out.mkdir(parents=True, exist_ok=True)
bvh_options = options_for(dataset, skeleton_map, bvh_split)  # None for the named data sets
data = select_split(load_motion_data(dataset, data_path, cache_dir=cache_dir, options=bvh_options), split)
bench = benchmark.load_benchmark(data)
ckpt = read_checkpoint(sampler_checkpoint, "sampler")
trained = {"iterations": ckpt["step"], "paper_iterations": PAPER_SAMPLER_ITERATIONS,
           "fraction_of_paper": ckpt["step"] / PAPER_SAMPLER_ITERATIONS,
           "training_hours": ckpt["elapsed_seconds"] / 3600, "dataset": ckpt["dataset"],
           "batch_size": ckpt["train_config"]["batch_size"]}
display(Markdown(
    f"Sampler `{sampler_checkpoint}`: {trained['iterations']:,} iterations "
    f"({100 * trained['fraction_of_paper']:.2f} % of the paper's 300,000), batch {trained['batch_size']}, "
    f"{trained['training_hours']:.2f} h of training on {ckpt['dataset']}. Split: {split} "
    f"(trained on {ckpt['train_config'].get('split', 'standard')}). Test windows: {bench.num_windows}."))

# %% [markdown]
# ## The benchmark table

# %%
model = benchmark_method(sampler_checkpoint, device=device, threads=evaluation_threads)
methods = {**benchmark.BASELINES, "model": model}
results = benchmark.evaluate(bench, methods, lengths)
atomic.write_text(out / "benchmark.json", json.dumps(results, indent=1))
table = benchmark.results_table(results)
table.to_csv(out / "benchmark.csv")
tidy(table, 4)

# %% [markdown]
# ### Beside the paper's LaFAN1 numbers
#
# The paper's results are on LaFAN1; ours on the data set named above. Absolute values of
# different data sets do not compare, so the table sets the **ratios model / Interpolation**
# side by side: the paper's (L2P .20/.56/1.12 against .37/1.24/2.31; foot skate
# .244/.343/.469 against 1.708/2.081/2.144 at 5/15/30 frames) and ours. A ratio below 1 means
# the model beats interpolation.

# %%
paper = {"L2P": {"interp": [0.37, 1.24, 2.31], "model": [0.20, 0.56, 1.12]},
         "foot_skate": {"interp": [1.708, 2.081, 2.144], "model": [0.244, 0.343, 0.469], "ground_truth": [0.162, 0.141, 0.143]}}
rows = []
for metric in ("L2P", "foot_skate"):
    for k, n in enumerate((5, 15, 30)):
        if str(n) not in results["model"][metric]:
            continue
        ours_m, ours_i = results["model"][metric][str(n)], results["interp"][metric][str(n)]
        rows.append({"metric": metric, "frames": n, "paper interp": paper[metric]["interp"][k],
                     "paper model": paper[metric]["model"][k],
                     "paper ratio": paper[metric]["model"][k] / paper[metric]["interp"][k],
                     "ours interp": ours_i, "ours model": ours_m, "ours ratio": ours_m / ours_i})
comparison = pd.DataFrame(rows)
comparison.to_csv(out / "paper_comparison.csv", index=False)
tidy(comparison, 3, index=("metric", "frames"))

# %%
gt = results["ground_truth"]["foot_skate"]
fig, axes = plt.subplots(1, 2, figsize=(12, 4))
for name in ("zerovel", "interp", "model"):
    axes[0].plot(lengths, [results[name]["L2P"][str(n)] for n in lengths], "o-", label=READABLE_NAMES[name])
    axes[1].plot(lengths, [results[name]["foot_skate"][str(n)] for n in lengths], "o-", label=READABLE_NAMES[name])
axes[1].plot(lengths, [gt[str(n)] for n in lengths], "k--", label="ground truth")
axes[0].set(xlabel="transition frames", ylabel="L2P (z-scored positions)", title="L2P")
axes[1].set(xlabel="transition frames", ylabel="foot skate (cm/frame)", title="foot skate")
axes[1].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
plt.tight_layout()
plt.show()
beats = {n: results["model"]["L2P"][str(n)] < results["interp"]["L2P"][str(n)] for n in lengths}
beats_skate = {n: results["model"]["foot_skate"][str(n)] < results["interp"]["foot_skate"][str(n)] for n in lengths}
display(Markdown(f"Model below Interpolation on L2P at: {[n for n, b in beats.items() if b] or 'no length'}; "
                 f"on foot skate at: {[n for n, b in beats_skate.items() if b] or 'no length'}."))

# %% [markdown]
# ## Both splits
#
# The standard split is the headline; the held-out-content split (`datasets.HELDOUT_CONTENT`:
# classes the model never trained on) tells how it does on motion unlike its training clips.
# Each is its own study (`--profile heldout` for the second, published in
# `reports/<dataset>-heldout-content/`); this table reads the other one's committed benchmark
# when it exists. Arrival: cm between the last generated frame and the ground truth's.

# %%
other_split = "heldout-content" if split == "standard" else "standard"
other_folder = dataset if other_split == "standard" else f"{dataset}-{other_split}"
other_file = Path("reports") / other_folder / "03_evaluation_data" / "benchmark.json"  # the published one
splits = {split: results}
if other_file.is_file():
    splits[other_split] = json.loads(other_file.read_text())
rows = [{"split": name, "windows": res["n_windows"], "method": method, "metric": metric, "length": int(n), "value": v}
        for name, res in splits.items() for method in ("interp", "model")
        for metric in ("L2P", "foot_skate", "arrival_cm") for n, v in res[method].get(metric, {}).items()]
both = pd.DataFrame(rows).pivot_table(index=["split", "windows", "metric"], columns=["method", "length"], values="value")
if other_split not in splits:
    display(Markdown(f"No `{other_split}` results at `{other_file}` yet: run the study with "
                     f"`--profile {'heldout' if other_split != 'standard' else 'full'}` to add them."))
tidy(both, 3)

# %% [markdown]
# ## Per content (the paper's Table 6)
#
# Windows grouped by the content of their clip (Bandai-Namco-2: walk, turns, run, hand
# motions; other data sets: their own labels).

#
# Beside the model, the same model with the run-time foot-contact clean-up
# (`inference.foot_lock`: the last frames eased onto the target where `foot_lock_ease`, then
# planted feet held by two-bone leg IK while the hip moves under 1 cm/frame, blended in and out)
# as its own row, and each group's ground-truth foot skate: the standing windows are where the
# feet drift.

# %%
content_methods = {"interp": methods["interp"], "model": methods["model"]}
if foot_lock_frames:
    content_methods["model + clean-up"] = benchmark.with_foot_lock(methods["model"], bench, foot_lock_frames,
                                                                   foot_lock.STANDING_HIP_SPEED_CM_PER_FRAME,
                                                                   ease=foot_lock_ease)
by_content = evaluation.per_content(bench, content_methods, (5, 15, 30))
by_content.to_csv(out / "per_content.csv", index=False)
pivot = by_content[by_content.metric.isin(["L2P", "foot_skate", "arrival_cm"])].pivot_table(
    index=["group", "n_windows"], columns=["metric", "method", "length"], values="value")
for metric in ("L2P", "foot_skate", "arrival_cm"):  # one table a measure: 30 columns do not fit a page
    if metric in pivot.columns.get_level_values(0):
        display(Markdown(f"**{READABLE_NAMES.get(metric, metric)}**, by content group and frames:"))
        display(tidy(pivot[metric], 3))

# %% [markdown]
# Where a standing character's foot drift comes from: the ground path over the transition of the
# hip, of the toes in the world and of the toes relative to the hip (a planted foot under a
# swaying hip keeps a world path near 0), and the toes a manifold step predicts as positions
# (`p_L`, what the sampler's foot loss holds still) against those that forward kinematics of its
# predicted rotations draws.

# %%
standing_groups = np.asarray([benchmark.content_group(c) for c in bench.contents]) == "hand motions"
if standing_groups.any():
    standing = bench.subset(standing_groups)
    drift = evaluation.drift_sources(standing, {"interp": methods["interp"], "model": methods["model"]}, (15, 30))
    drift.to_csv(out / "drift_sources.csv", index=False)
    legs = evaluation.legs_by_position_and_rotation(TransitionGenerator.from_checkpoint(sampler_checkpoint), standing, 30)
    display(tidy(drift, 2, index=("method", "length")))
    display(Markdown(f"Standing windows ({standing.num_windows}), 30 frames: the toes travel "
                     f"{legs['toe_path_by_position_cm']:.2f} cm by the predicted positions and "
                     f"{legs['toe_path_by_rotation_cm']:.2f} cm by forward kinematics of the predicted rotations "
                     f"(ground truth {legs['toe_path_ground_truth_cm']:.2f} cm); the two lie "
                     f"{legs['position_rotation_gap_cm']:.2f} cm apart on average."))
else:
    display(Markdown("No standing windows (hand motions) in this data set's test split."))

# %% [markdown]
# ## Changed duration (the paper's Table 7)
#
# Each window's 30-frame transition is asked for in 8 frames (3.75× faster), 15 (2×), 60 (0.5×)
# and 3,000 frames (100× slower, on the first `slow_windows` windows only, it is long): foot
# skate of the generated frames. The paper's values on LaFAN1 (4×, 2×, 0.5×, 0.01×):
# Interpolation 7.302 / 3.917 / 1.075 / .004, ours 3.363 / 1.350 / .438 / .110.

# %%
durations = evaluation.changed_duration(bench, {"interp": methods["interp"], "model": methods["model"]},
                                        durations=(8, 15, 60), slow_factor=slow_factor, slow_windows=slow_windows)
durations.to_csv(out / "changed_duration.csv", index=False)
# The seconds each row took to generate stay in the CSV: on a shared host they time nothing.
tidy(durations.drop(columns=["seconds"], errors="ignore"), 3, index=("frames", "speed", "method"))

# %% [markdown]
# ## Far targets
#
# The target frame moved along the ground so that its horizontal offset from the last context
# frame is doubled ("forward 2×") or reversed ("behind", −1×), with the same 30 frames.
# Reported: foot skate and how far (cm) the last generated hip lands from the target's hip.

# %%
far = evaluation.far_targets(bench, {"interp": methods["interp"], "model": methods["model"]})
far.to_csv(out / "far_targets.csv", index=False)
tidy(far, 3, index=("target", "method"))

# %% [markdown]
# ## Time per generated frame
#
# Wall time of whole `generate_transition` calls (sampler + frozen decoder + pose assembly + FK),
# batch 1, 30 frames each, on this machine's CPU, with PyTorch's eager execution, spread over
# the frames a call makes: `timing_repeats` calls after an untimed one, on the first test window,
# by the library's one latency benchmark (`evaluation.latency`). The paper reports 2.1 ms per
# frame on an RTX 2080 with an AMD 3950X.

# %%
if timing_repeats > 0:
    gen = TransitionGenerator.from_checkpoint(sampler_checkpoint)
    call_latency = evaluation.transition_call_latency(gen, bench, n_frames=30, repeats=timing_repeats)
    timing = {**call_latency.as_dict(), "hardware": hardware_record(),
              "note": "includes the 9 warm-up frames of context per call"}
    timing_said = call_latency.describe()
else:
    timing = kept_timing(committed_folder(dataset, split, out.name, committed_dir))
    timing_said = ("Not timed in this render, and no earlier timing was committed." if timing is None else
                   "Not timed in this render (other runs shared the host); kept from the report's earlier "
                   f"timing: {read_latency(timing).describe()}.")
if timing is not None:
    atomic.write_text(out / "timing.json", json.dumps(timing, indent=1))
summary = {"trained": trained, "n_windows": bench.num_windows, "benchmark": results,
           "model_beats_interp_L2P": {str(k): bool(v) for k, v in beats.items()},
           "model_beats_interp_foot_skate": {str(k): bool(v) for k, v in beats_skate.items()}, "timing": timing}
atomic.write_text(out / "summary.json", json.dumps(summary, indent=1))  # a sweep reads it as "done"
Markdown(timing_said)

# %% [markdown]
# ## Inference benchmark
#
# The figures of `benchmarks/bench_inference.py` (run separately on a quiet machine, since it
# times to the microsecond): batch-1 latency on one thread for each inference path, and
# throughput against the matrix-multiply rate this CPU reaches at the model's shapes.

# %% [markdown]
# ### What the faster paths cost in quality
#
# The compact graph (`motion_transition.inference.realtime`) computes the same function as the model
# in fewer operations, so in float32 it differs only by rounding. Its int8 forms do not: every
# large weight product runs with int8 weights and per-call int8 activations. By default the
# products that read the input features stay float32 (`compact-int8`); `compact-int8-all`
# quantizes those too. Both are scored on the test windows exactly like the model.

# %%
path_methods = {"model": methods["model"],
                **{f"model:{b}": benchmark_method(sampler_checkpoint, backend=b, batch_size=inference_batch)
                   for b in inference_paths}}
path_results, divergence = evaluation.compare_paths(bench, path_methods, "model", lengths)
atomic.write_text(out / "inference_paths.json", json.dumps(path_results, indent=1))
path_table = benchmark.results_table(path_results).drop(index="ground_truth", errors="ignore")
path_table.to_csv(out / "inference_paths.csv")
divergence.to_csv(out / "inference_paths_divergence.csv")
display(tidy(path_table, 4))
display(Markdown(f"Change against the model (eager float32), in percent, at batch {inference_batch}:"))
display(tidy((100 * (path_table / path_table.loc["model"] - 1)).drop(index="model"), 2))
display(Markdown("How far each path's transitions are from the model's, window by window: the largest "
                 "joint-position distance in a window (cm), its mean and maximum over the windows:"))
tidy(divergence, 3)

# %%
if inference_benchmark and Path(inference_benchmark).exists():
    bench_json = json.loads(Path(inference_benchmark).read_text())
    display(tidy(latency_table(bench_records(bench_json)), 3))  # a file of any age, by CPU and path
    throughput = pd.DataFrame({(f"{threads} thread(s)", f"batch {batch}"): {name: r[batch]["char_frames_per_s"]
                                                                           for name, r in per.items() if batch in r}
                               for threads, per in bench_json["throughput"].items() for batch in next(iter(per.values()))})
    display(Markdown("Character-frames per second:"))
    display(throughput.round(0))
    display(Markdown(bench_json["note"]))
else:
    print("no inference benchmark given: run benchmarks/bench_inference.py and pass its JSON as inference_benchmark")

# %% tags=["result-card"]
from motion_transition.study.cards import evaluation_card, show_card

card = show_card(out, **evaluation_card(results, trained))
