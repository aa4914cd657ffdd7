# %% [markdown]
# # 00 · The data
#
# This first report of the study describes the motion data every later notebook trains and
# evaluates on: where it comes from, how it is split into training and test clips, how clips
# are cut into windows, what the skeleton looks like, how foot contacts are labelled, and how
# the two naive baselines of the LaFAN1 transition benchmark score on it. Those baseline
# numbers are the floor any learned transition model has to beat.
#
# The notebook only calls into the `motion_transition` library; the definitions it relies on
# (units, axes, joint groups, contact threshold) are those of `motion_transition.conventions`.

# %% tags=["parameters"]
dataset = "synthetic"
data_path = "build/synthetic"
output_dir = "reports/synthetic/00_data_data"
profile = "tiny"
seed = 0
cache_dir = "build/cache"
# For dataset "bvh" (any folder or zip of BVH files, data/generic_bvh.py): which files are test
# ("every:10": every tenth by name; "regex:PATTERN"; "none") and a skeleton map JSON ("": by names).
bvh_split = "every:10"
skeleton_map = ""
animate_clip = ""

# %% [markdown]
# **Parameters.** `dataset` is one of `synthetic`, `lafan1`, `bandai-namco-2`; `data_path`
# is its folder or zip of BVH files; `cache_dir` holds the tensor cache built from them.
# `animate_clip` names the clip to animate (a file name such as `walk1_subject5.bvh`); left
# empty, a walking clip of the test split is chosen. `seed` is declared for uniformity with
# the other notebooks: nothing here is random.

# %%
from motion_transition.util.repository import enter_root

enter_root()  # paths are relative to the repository root, wherever Jupyter starts the kernel

import json
import os
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from IPython.display import Markdown, display
from matplotlib.patches import Patch

from motion_transition.evaluation import benchmark, metrics
from motion_transition import conventions
from motion_transition.util import atomic
from motion_transition.data import datasets, features, overview
from motion_transition.data.generic_bvh import options_for
from motion_transition.study import plots

np.random.seed(seed)
pd.set_option("display.max_rows", 60)
out = Path(output_dir)
out.mkdir(parents=True, exist_ok=True)

# %% [markdown]
# ## The data sets
#
# The study can run on three data sets; the one used for this report is named below.
#
# * **Bandai-Namco-Research-Motiondataset-2** (Kobayashi et al. 2023, *Motion Capture
#   Dataset for Practical Use of AI-based Motion Editing and Stylization*,
#   [arXiv:2306.08861](https://arxiv.org/abs/2306.08861)): 2,902 motion-capture clips at
#   30 fps, 10 contents (walk, walk-turn-left/right, run, waving and raising hands) each
#   performed in 7 styles (active, elderly, exhausted, feminine, masculine, normal,
#   youthful). © 2022 Bandai Namco Research Inc., licensed under
#   [CC BY-NC 4.0](https://creativecommons.org/licenses/by-nc/4.0/): any figure or number
#   derived from it must carry this attribution and may not be used commercially. Its
#   files put a `joint_Root` above `Hips`; the reader folds the two into one hip joint
#   (21 joints).
# * **LaFAN1** (Harvey et al. 2020, *Robust Motion In-betweening*, ACM TOG 39(4)), the
#   Ubisoft La Forge animation data set of the transition benchmark: 77 clips of 5 subjects
#   at 30 fps, 22 joints (CC BY-NC-ND 4.0; download it from
#   [its repository](https://github.com/ubisoft/ubisoft-laforge-animation-dataset)).
# * **synthetic**: the project's own procedural generator (`motion_transition.data.synthetic`),
#   a LaFAN1-shaped character (same 22 joint names, same file layout) walking, running and
#   turning. It needs no download and lets the whole study run in minutes; its motion is
#   far more regular than captured motion, so no number computed on it says anything about
#   the paper's results.

# %%
ATTRIBUTION = {
    "bandai-namco-2": (
        "Motion data: Bandai-Namco-Research-Motiondataset-2, © 2022 Bandai Namco Research Inc. "
        "(Kobayashi et al. 2023, arXiv:2306.08861), licensed under CC BY-NC 4.0."
    ),
    "lafan1": "Motion data: Ubisoft La Forge Animation Dataset (LaFAN1; Harvey et al. 2020), CC BY-NC-ND 4.0.",
    "synthetic": "Motion data: the project's synthetic generator (motion_transition.data.synthetic).",
}
attribution = ATTRIBUTION.get(dataset, f"Motion data: {dataset}.")
display(Markdown(f"**This report uses `{dataset}`** from `{data_path}`.\n\n*{attribution}*"))

# %% [markdown]
# ## Loading and the cache
#
# The BVH files are parsed once into a tensor cache; its manifest records the source files
# with their sizes and a hash of the code that reads them, so the cache is rebuilt whenever
# either changes. (The synthetic data set is first generated into `data_path` when that
# folder does not exist.)

# %%
bvh_options = options_for(dataset, skeleton_map, bvh_split)  # None for the named data sets
data = datasets.load_motion_data(dataset, data_path, cache_dir=cache_dir, verbose=True, options=bvh_options)
skeleton = data.skeleton
manifest = data.manifest


def shown_path(path):
    """A path relative to the repository root (the cwd), so the report has no machine prefix."""
    return os.path.relpath(path) if path else ""


manifest_rows = {
    "data set": manifest.get("dataset", dataset),
    "source": shown_path(manifest.get("source", "")),
    "cache": shown_path(datasets.cache_path(dataset, data_path, cache_dir)),
    "built at": manifest.get("built_at", "?"),
    "build time (s)": manifest.get("build_seconds", "?"),
    "BVH files": len(manifest.get("files", [])),
    "source size (MB)": round(sum(f["size"] for f in manifest.get("files", [])) / 1e6, 1),
    "code version": manifest.get("code_version", "?"),
}
display(pd.Series(manifest_rows, name="value").to_frame())
display(pd.DataFrame([{"first files": f["member"], "bytes": f["size"]} for f in manifest.get("files", [])[:5]]))

# %% [markdown]
# ## Units, splits and windows
#
# **Units.** Lengths are centimetres, the world is right-handed with **Y up** and the ground
# at `y = 0`, time is counted in frames at 30 fps, and a velocity is a displacement per frame
# (cm/frame). Rotations are unit quaternions, w first.
#
# **Split rule.** LaFAN1 and synthetic: subjects 1–4 are the training split, subject 5 the
# test split (the benchmark's rule). Bandai-Namco-2: the clips whose three-digit take number
# is divisible by 10 (`…_010.bvh`, `…_020.bvh`, …) are the test split, all others train.
#
# **Window rule.** Clips are cut into fixed-length windows that start at every multiple of an
# offset, while `start + window < clip length` (strictly less, the LaFAN1 reference code's
# rule: a clip of exactly 65 frames gives no 65-frame window). The benchmark scores test
# windows of **65 frames at offset 40**; positions are normalised with statistics of the
# training split's **50-frame windows at offset 20**.

# %%
clips = overview.clip_table(data)
splits = overview.split_table(data, clips)
display(splits)

# %% [markdown]
# ### Clips and frames per content and per style
#
# LaFAN1 and synthetic clips have a content (the action in the file name) but no style.

# %%
per_content = overview.per_label(clips, "content")
per_style = overview.per_label(clips, "style")
display(per_content)
if set(clips["style"]) != {"(none)"}:
    display(per_style)
else:
    print("no style labels in this data set")
per_content.to_csv(out / "clips_per_content.csv")
per_style.to_csv(out / "clips_per_style.csv")
clips.to_csv(out / "clip_lengths.csv", index=False)

# %%
fig, ax = plt.subplots(figsize=(7, 3.2))
# From 0, so that a data set whose clips all have one length still shows a visible bar.
bins = np.linspace(0, clips["frames"].max() * 1.02 + 1, 41)
ax.hist([clips.loc[clips["split"] == split, "frames"] for split in ("train", "test")], bins=bins, stacked=True,
        color=["#1f77b4", "#ff7f0e"], label=["train", "test"])
ax.axvline(65, color="k", linestyle="--", linewidth=1, label="65 frames (benchmark window)")
ax.set_xlabel("clip length (frames at 30 fps)")
ax.set_ylabel("clips")
ax.secondary_xaxis("top", functions=(lambda f: f / conventions.FPS, lambda s: s * conventions.FPS)).set_xlabel("s")
ax.set_title("Clip lengths")
ax.legend(fontsize=8)
plt.show()

# %% [markdown]
# ## The skeleton and its joint groups
#
# Every clip of a data set shares one hierarchy. The model of Tang et al. treats three joint
# groups differently: the **hip** (joint 0, the root, whose trajectory is the character's),
# the **lower body L** (the 8 leg joints: upper leg, lower leg, foot and toe of each side,
# whose positions are predicted so that feet can be planted) and the **upper body U** (every
# other joint). The pose drawn is the frame of the data set closest to the skeleton's rest
# pose (the smallest total rotation of the non-root joints), turned to face the viewer in the
# front view.

# %%
clip = overview.pick_clip(data, animate_clip)
clip_info = data.clips[clip]
clip_quats, clip_roots = data.clip_frames(clip)
clip_frames = features.motion_frames(clip_quats, clip_roots, skeleton)
clip_positions = clip_frames.positions.numpy()  # (T, J, 3) cm
print(f"clip {clip_info['name']}: split {clip_info['split']}, content {clip_info['content']}, "
      f"style {clip_info['style'] or '(none)'}, {len(clip_positions)} frames")

# %%
GROUP_NAMES = {"hip": "hip", "lower": "lower body L", "upper": "upper body U"}
colors = plots.joint_group_colors(skeleton)

rest_index, rest_clip, rest_frame = overview.rest_pose_frame(data)
rest = features.motion_frames(data.local_quats[rest_index:rest_index + 1], data.root_positions[rest_index:rest_index + 1],
                              skeleton)
pose = rest.positions[0].clone()
pose[:, [0, 2]] -= pose[0, [0, 2]].clone()
pose = features.to_character(pose, features.heading(rest.hip_rotation[0], skeleton)).numpy()  # faces +Z

fig = plt.figure(figsize=(11, 4.6))
height = pose[:, 1].max() * 1.05
radius = max(np.abs(pose[:, [0, 2]]).max() * 1.1, 30.0)
views = (("front", plots.AZIM_FRONT), ("left side", plots.AZIM_LEFT), ("three-quarter", plots.AZIM_FRONT_LEFT))
for k, (view, azim) in enumerate(views):
    ax = fig.add_subplot(1, 3, k + 1, projection="3d")
    plots.draw_skeleton(ax, pose, skeleton.parents, colors)
    plots.set_view(ax, (0.0, 0.0), radius, height, elev=8, azim=azim)
    ax.set_title(view, fontsize=10)
    ax.tick_params(labelsize=6)
    ax.set_zlabel("Y (cm)", fontsize=7)
fig.legend(handles=[Patch(color=plots.GROUP_COLORS[g], label=GROUP_NAMES[g]) for g in GROUP_NAMES],
           loc="lower center", ncol=3, fontsize=9)
fig.suptitle(f"{dataset} skeleton, {skeleton.num_joints} joints "
             f"({data.clips[rest_clip]['name']}, frame {rest_frame})")
fig.subplots_adjust(left=0.0, right=1.0, wspace=0.0, bottom=0.1, top=0.9)
plt.show()

# %%
joints = pd.DataFrame(
    {
        "name": skeleton.names,
        "parent": ["—" if p < 0 else skeleton.names[p] for p in skeleton.parents],
        "group": [GROUP_NAMES[overview.joint_group(skeleton, j)] for j in range(skeleton.num_joints)],
        # The root's offset is where the hip sits, not a bone.
        "bone length (cm)": np.concatenate(([np.nan], skeleton.bone_lengths()[1:])).round(2),
        "in p_L (positional)": [j in skeleton.lower_positional for j in range(skeleton.num_joints)],
        "contact label": [j in skeleton.feet for j in range(skeleton.num_joints)],
    }
)
joints.index.name = "joint"
display(pd.DataFrame({GROUP_NAMES[g]: [", ".join(joints.loc[joints["group"] == GROUP_NAMES[g], "name"])]
                      for g in GROUP_NAMES}, index=["joints"]).T)
display(joints)

# %% [markdown]
# ## One clip, animated
#
# Global joint positions from forward kinematics; the view follows the hip over the ground
# (grey: the hip's path). Long clips are shown at a reduced frame rate of at most 120 frames
# (the playback still runs in real time).

# %%
anim = plots.animate_motions({clip_info["name"]: clip_positions}, skeleton.parents, fps=conventions.FPS,
                             title=f"{dataset}: {clip_info['content']} ({clip_info['split']} split)", colors=colors)
display(plots.animation_html(anim))

# %% [markdown]
# ## Foot contacts
#
# A foot or toe joint is labelled **in contact** at a frame when its speed (3-D, frame to
# frame) is below `CONTACT_SPEED_CM_PER_FRAME` cm/frame (30 cm/s; see the glossary for why not
# the paper's 0.2 cm/s). The lowest panel shows the toe heights beside the **planted toe
# height** (`benchmark.planted_toe_height`: the median height of toe joints while in
# contact). A toe joint sits above the sole, so the foot-skate metric measures a toe's height
# `h` from this planted height: skating counts in full below `H / 2 = 1.25` cm above it and
# not at all above `H = 2.5` cm.

# %%
feet_names = [skeleton.names[j] for j in skeleton.feet]
toe_names = [skeleton.names[j] for j in skeleton.toes]
contacts = clip_frames.contacts.numpy()  # (T, 4): left foot, left toe, right foot, right toe
feet_positions = clip_positions[:, skeleton.feet]
feet_speed = np.linalg.norm(np.diff(feet_positions, axis=0), axis=-1)
feet_speed = np.concatenate((feet_speed[:1], feet_speed))  # frame 0 copies frame 1, as the labels do
toe_heights = clip_positions[:, skeleton.toes, conventions.UP_AXIS]
planted_clip = benchmark.planted_toe_height(clip_positions[None], skeleton)
threshold = conventions.CONTACT_SPEED_CM_PER_FRAME
H = conventions.FOOT_SKATE_HEIGHT_CM

fig, axes = plt.subplots(3, 1, figsize=(9, 6.5), sharex=True, gridspec_kw={"height_ratios": [1.1, 1, 1]})
plots.plot_contacts(axes[0], contacts, feet_names, fps=conventions.FPS)
axes[0].set_xlabel("")
fig.suptitle(f"{clip_info['name']}: contact labels (speed < {threshold} cm/frame)")
for k, name in enumerate(feet_names):
    axes[1].plot(feet_speed[:, k], linewidth=1, label=name)
axes[1].axhline(threshold, color="k", linestyle="--", linewidth=1, label="contact threshold")
axes[1].set_ylim(0, min(float(feet_speed.max()) * 1.05, 6 * threshold))  # the swing peaks would hide the threshold
axes[1].set_ylabel("speed (cm/frame)")
axes[1].legend(fontsize=7, ncol=5, loc="upper right")
for k, name in enumerate(toe_names):
    axes[2].plot(toe_heights[:, k], linewidth=1, label=name)
axes[2].axhline(planted_clip, color="k", linestyle="--", linewidth=1, label=f"planted toe height {planted_clip:.2f} cm")
axes[2].axhspan(planted_clip, planted_clip + H, color="#ff7f0e", alpha=0.12, label=f"skate weight > 0 (h < H = {H} cm)")
axes[2].set_ylabel("toe height (cm)")
axes[2].set_ylim(bottom=min(0.0, float(toe_heights.min())))
axes[2].set_xlabel("frame")
axes[2].legend(fontsize=7, loc="upper right")
plt.tight_layout()
plt.show()

contact_table = pd.DataFrame({"frame": np.arange(len(contacts)), "time_s": np.arange(len(contacts)) / conventions.FPS})
for k, name in enumerate(feet_names):
    contact_table[f"contact_{name}"] = contacts[:, k].astype(int)
    contact_table[f"speed_cm_per_frame_{name}"] = feet_speed[:, k].round(4)
for k, name in enumerate(toe_names):
    contact_table[f"height_cm_{name}"] = toe_heights[:, k].round(4)
contact_table.to_csv(out / "contacts.csv", index=False)
print("fraction of frames in contact: "
      + ", ".join(f"{name} {contacts[:, k].mean():.2f}" for k, name in enumerate(feet_names)))

# %% [markdown]
# ## Baselines of the transition benchmark
#
# The LaFAN1 benchmark (Harvey et al. 2020) takes the test windows (65 frames at offset 40),
# centres each on its mean root position and turns it so that the hip faces +X at frame 9,
# the last of the 10 context frames. For a transition length `n ∈ {5, 15, 30, 45}` the
# frames `10 … 9 + n` are generated and frame `10 + n` is the target. Two naive baselines:
# **zerovel** holds the last context frame; **interp** interpolates from it to the target
# (LERP of the root position, SLERP of each local quaternion).
#
# Metrics (lower is better): **L2Q**, the mean L2 norm of the global-quaternion error per
# frame; **L2P**, the same for global positions after z-scoring every coordinate with the
# training-window statistics; **NPSS**, the power-spectrum distance of global quaternions;
# **foot skate** (Tang et al. Eq. 15), the toe joints' horizontal speed in **cm/frame**
# weighted by `clamp(2 − 2h/H, 0, 1)` with `H = 2.5` cm and `h` the toe's height above the
# planted toe height of the training windows. The `ground_truth` row is the foot skate of
# the captured motion itself, which is not zero.

# %%
bench = benchmark.load_benchmark(data)
results = benchmark.evaluate(bench, benchmark.BASELINES, conventions.BENCHMARK_LENGTHS)
table = benchmark.results_table(results)
reference = pd.DataFrame.from_dict(
    {method: {(metric, n): v for metric, values in per_metric.items() for n, v in values.items()}
     for method, per_metric in metrics.LAFAN1_REFERENCE.items()},
    orient="index",
).reindex(columns=table.columns)
display(Markdown(
    f"**{results['n_windows']} test windows** of 65 frames from {len(set(bench.clip_of.tolist()))} test clips; "
    f"planted toe height of the training windows: {bench.toe_ground_height:.2f} cm "
    f"(of the animated clip: {planted_clip:.2f} cm)."
))
comparison = pd.concat({f"{dataset} (this data set)": table, "LaFAN1 reference (Harvey et al. 2020, Table 1)": reference})
comparison.columns.names = ["metric", "n"]
display(comparison.style.format(precision=4, na_rep="—"))

# %% [markdown]
# The reference rows are the published numbers **of LaFAN1**, not of this data set: they are
# shown for scale and to check that a reproduction of the benchmark on LaFAN1 itself would
# land on them. On another data set the baselines score differently (different motions,
# skeleton and bone lengths change L2P's normalisation, for instance); what carries over is
# the ordering (interp well below zerovel) and the growth with the transition length. The
# published table has no foot-skate column.

# %%
atomic.write_text(out / "baselines.json", json.dumps(results, indent=2))
table.to_csv(out / "baselines.csv")

summary = {
    "dataset": dataset,
    "data_path": data_path,
    "profile": profile,
    "attribution": attribution,
    **data.summary(),
    "duration_min": {split: float(splits.loc[split, "duration (min)"]) for split in ("train", "test", "total")},
    "windows_65_at_40": {split: int(splits.loc[split, "windows 65 @ 40"]) for split in ("train", "test")},
    "windows_50_at_20": {split: int(splits.loc[split, "windows 50 @ 20"]) for split in ("train", "test")},
    "contents": sorted(set(clips["content"])),
    "styles": sorted(set(clips["style"]) - {"(none)"}),
    "skeleton": {
        "names": list(skeleton.names),
        "parents": skeleton.parents.tolist(),
        "hip": [0],
        "lower": list(skeleton.lower),
        "upper": list(skeleton.upper),
    },
    "manifest": {key: manifest.get(key) for key in ("built_at", "build_seconds", "code_version")}
    | {"files": len(manifest.get("files", []))},
    "animated_clip": {**clip_info, "frames": len(clip_positions)},
    "rest_pose": {"clip": data.clips[rest_clip]["name"], "frame": rest_frame},
    "contact_speed_cm_per_frame": threshold,
    "foot_skate_height_cm": H,
    "planted_toe_height_cm": {"animated_clip": planted_clip, "benchmark_training_windows": bench.toe_ground_height},
    "benchmark_test_windows": results["n_windows"],
}
atomic.write_text(out / "summary.json", json.dumps(summary, indent=2, default=float))
print("wrote", ", ".join(sorted(p.name for p in out.iterdir())), "to", output_dir)

# %% tags=["result-card"]
from motion_transition.study.cards import data_card, show_card

card = show_card(out, **data_card(summary, results))

# %% [markdown]
# ---
# **Data credits.**

# %%
display(Markdown(f"*{attribution}*"))
