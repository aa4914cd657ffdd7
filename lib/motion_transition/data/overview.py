"""A data set described for a reader (notebook 00): its clips as a table, the split and window
statistics, clips and frames per content or style label, the clip to animate, the most
rest-like frame and the joint-group of each joint. Counts and lengths only; no model."""

from __future__ import annotations

import numpy as np
import pandas as pd

from motion_transition import conventions
from motion_transition.data.datasets import MotionData
from motion_transition.data.skeleton import Skeleton

# The benchmark's test windows and the statistics windows of the training split (spec §5).
WINDOW_RULES = ((65, 40), (50, 20))


def clip_table(data: MotionData) -> pd.DataFrame:
    """One row per clip: name, split, content, style ("(none)" where the set has none),
    subject, take, frames and seconds."""
    lengths = np.diff(data.clip_starts)
    clips = pd.DataFrame([
        {"name": info["name"], "split": info["split"], "content": info["content"],
         "style": info["style"] or "(none)", "subject": info["subject"], "take": info["take"], "frames": int(n)}
        for info, n in zip(data.clips, lengths)])
    clips["seconds"] = clips["frames"] / conventions.FPS
    return clips


def split_statistics(data: MotionData, part: pd.DataFrame, window_splits) -> dict:
    """One row of the split table: clip counts and lengths of the clips ``part`` (rows of
    :func:`clip_table`), and how many windows each rule cuts from the splits ``window_splits``."""
    row = {
        "clips": len(part),
        "frames": int(part["frames"].sum()),
        "duration (min)": round(part["seconds"].sum() / 60, 1),
        "shortest clip (frames)": int(part["frames"].min()) if len(part) else 0,
        "median clip (frames)": float(part["frames"].median()) if len(part) else 0.0,
        "longest clip (frames)": int(part["frames"].max()) if len(part) else 0,
    }
    for window, offset in WINDOW_RULES:
        row[f"windows {window} @ {offset}"] = sum(len(data.window_starts(s, window, offset)) for s in window_splits)
    return row


def split_table(data: MotionData, clips: pd.DataFrame) -> pd.DataFrame:
    """:func:`split_statistics` of the train split, the test split and both."""
    return pd.DataFrame.from_dict({
        "train": split_statistics(data, clips[clips["split"] == "train"], ["train"]),
        "test": split_statistics(data, clips[clips["split"] == "test"], ["test"]),
        "total": split_statistics(data, clips, ["train", "test"]),
    }, orient="index")


def per_label(clips: pd.DataFrame, label: str) -> pd.DataFrame:
    """Clips and frames of each value of ``label`` ("content" or "style"), per split and in all."""
    table = clips.pivot_table(index=label, columns="split", values="frames", aggfunc=["count", "sum"], fill_value=0)
    table.columns = [f"{'clips' if agg == 'count' else 'frames'} {split}" for agg, split in table.columns]
    for kind in ("clips", "frames"):
        for split in ("train", "test"):
            table[f"{kind} {split}"] = table.get(f"{kind} {split}", 0)
        table[f"{kind} total"] = table[f"{kind} train"] + table[f"{kind} test"]
    ordered = [f"{kind} {split}" for kind in ("clips", "frames") for split in ("train", "test", "total")]
    return table[ordered].astype(int).sort_index()


def pick_clip(data: MotionData, requested: str = "") -> int:
    """The index of the clip to show: ``requested`` by file name (".bvh" optional), else a
    walking clip of the test split (plain walk before walk-turns before runs; the "normal"
    style first; then by name)."""
    if requested:
        wanted = requested if requested.lower().endswith(".bvh") else requested + ".bvh"
        for c, info in enumerate(data.clips):
            if info["name"] == wanted:
                return c
        raise ValueError(f"no clip {requested!r} in {data.name}; e.g. {data.clips[0]['name']}")

    def preference(c):
        info = data.clips[c]
        content = info["content"]
        kind = 0 if content == "walk" else 1 if "walk" in content else 2 if ("run" in content or "loco" in content) else 3
        return (kind, info["style"] not in ("normal", ""), info["name"])

    return min(data.clip_indices("test") or data.clip_indices(), key=preference)


def rest_pose_frame(data: MotionData) -> tuple[int, int, int]:
    """The frame closest to the skeleton's rest pose — the smallest total rotation angle of the
    non-root joints — as (global frame index, clip index, frame within the clip)."""
    w = np.abs(np.asarray(data.local_quats[:, 1:, 0]))
    angles = 2 * np.arccos(np.clip(w, 0, 1)).sum(axis=1)
    index = int(angles.argmin())
    clip = int(np.searchsorted(data.clip_starts, index, side="right") - 1)
    return index, clip, index - int(data.clip_starts[clip])


def joint_group(skeleton: Skeleton, joint: int) -> str:
    """"hip" (the root), "lower" (the leg joints L) or "upper" (every other joint, U)."""
    return "hip" if joint == 0 else "lower" if joint in skeleton.lower else "upper"
