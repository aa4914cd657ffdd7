"""How much of your own motion a fine-tune needs, measured (issue 38) the way a user would do it:
a folder of BVH files, the ``finetune-heldout`` profile, the same notebooks.

The pair fine-tuned is the held-out-content one (trained without run, walk-turn-left and
wave-both-hands, :data:`~motion_transition.data.datasets.HELDOUT_CONTENT`): motion it never saw
stands for a user's own. **[open]**: the issue names the standard-split pair, but that pair
trained on every training clip of those classes, so fine-tuning it on them would measure
nothing about new motion; the standard pair is kept as the reference instead, what training on
all of them from the start gives.

Each point is ``clips=K-sS``: ``K`` of the standard training clips of the three classes (``all``:
every one), chosen by seed ``S`` round-robin over the classes so that each class is given clips,
written as BVH files into ``build/finetune-data/<point>/motion/train/`` with the classes' standard
test clips in ``test/`` (the split rule ``regex:^test/``); the manifold and then the sampler are
fine-tuned on that folder by notebooks 01 and 02 for a fixed number of iterations (the profile's:
900 and 400, about 15 min each on 2 cores; not a wall-clock budget, so a busy host does not
change what is trained). Every point, and the two released pairs, are then scored by notebook 03
on one scoring folder (every training clip of the classes and their test clips), so that L2P is
z-scored with the same statistics throughout. The clips are read from the Bandai-Namco-2 zip and
never leave ``build/``.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from motion_transition.util import atomic

POINT = re.compile(r"^clips=(?P<clips>\d+|all)-s(?P<seed>\d+)$")
DEFAULT_POINTS = ("clips=5-s0", "clips=5-s1", "clips=5-s2", "clips=20-s0", "clips=20-s1", "clips=20-s2",
                  "clips=all-s0")
# The released pairs scored on the same windows: nothing fine-tuned (0 clips), and the pair that
# trained on all of these classes' training clips from the start.
REFERENCES = {"released held-out pair (0 clips)": "checkpoints/bandai-namco-2/heldout-content/sampler.pt",
              "released standard pair (trained on all of them)": "checkpoints/bandai-namco-2/sampler.pt"}
TEST_RULE = "regex:^test/"
# Notebook 03 scores the benchmark only: no inference paths, clean-up, slow-down or timing.
SCORING = ("inference_paths=[]", "foot_lock_frames=0", "slow_factor=0", "timing_repeats=0")
# Notebook 02 trains only: 03 scores every point on the same windows, so 02's own evaluation
# (on the point's few clips) and its filmstrips would cost time and say nothing new.
TRAINING_ONLY = ("evaluate=false", "n_examples=0", "realtime_latency=false")
ROOT = Path("build/finetune-data")
REPORT = Path("reports/bandai-namco-2/finetune-data")


@dataclass(frozen=True)
class Point:
    """One measured point: ``clips`` training clips (None: all of them), seed ``seed``."""

    clips: int | None
    seed: int

    @property
    def name(self) -> str:
        return f"clips={'all' if self.clips is None else self.clips}-s{self.seed}"

    @classmethod
    def parse(cls, text: str) -> "Point":
        match = POINT.match(text.strip())
        if not match:
            raise ValueError(f"{text!r}: a point is clips=K-sS (K a number or 'all', S a seed), e.g. clips=5-s0")
        clips = None if match["clips"] == "all" else int(match["clips"])
        if clips == 0:
            raise ValueError(f"{text!r}: 0 clips is the released held-out pair, scored as a reference")
        return cls(clips, int(match["seed"]))


def choose_clips(clips: list[dict], classes, count: int | None, seed: int) -> list[str]:
    """The names of ``count`` standard training clips of ``classes`` (None: all), taken in turn
    from each class in a seeded order, so that 5 clips of 3 classes are 2 + 2 + 1. ``clips``:
    the data set's clip records (``name``, ``content``, ``split``)."""
    rng = np.random.default_rng(seed)
    per_class = []
    for content in classes:
        names = sorted(c["name"] for c in clips if c["content"] == content and c["split"] == "train")
        if not names:
            raise ValueError(f"no training clip of content {content!r}")
        per_class.append([names[i] for i in rng.permutation(len(names))])
    total = sum(len(names) for names in per_class)
    if count is not None and count > total:
        raise ValueError(f"{count} clips asked for, but the classes have {total} training clips")
    chosen, turn = [], 0
    while len(chosen) < (total if count is None else count):
        names = per_class[turn % len(per_class)]
        taken = turn // len(per_class)
        if taken < len(names):
            chosen.append(names[taken])
        turn += 1
    return sorted(chosen)


def test_clips(clips: list[dict], classes) -> list[str]:
    """The names of the standard test clips of ``classes``: the windows every point is scored on."""
    return sorted(c["name"] for c in clips if c["content"] in classes and c["split"] == "test")


def write_folder(zip_path, folder, train: list[str], test: list[str]) -> Path:
    """The BVH files ``train`` and ``test`` (names inside ``zip_path``'s ``data/``) copied into
    ``folder/train/`` and ``folder/test/``, with ``clips.json`` listing them; built beside it and
    swapped in whole, so a folder is never half-written. An existing one with the same list is
    kept."""
    folder = Path(folder)
    listing = {"train": sorted(train), "test": sorted(test)}
    if (folder / "clips.json").is_file() and json.loads((folder / "clips.json").read_text()) == listing:
        return folder
    staging = folder.with_name(folder.name + ".partial")
    shutil.rmtree(staging, ignore_errors=True)
    with zipfile.ZipFile(zip_path) as archive:
        members = {Path(m).name: m for m in archive.namelist() if m.lower().endswith(".bvh")}
        for part, names in listing.items():
            (staging / part).mkdir(parents=True)
            for name in names:
                if name not in members:
                    raise ValueError(f"{zip_path}: no BVH file {name!r}")
                (staging / part / name).write_bytes(archive.read(members[name]))
    (staging / "clips.json").write_text(json.dumps(listing, indent=1))
    if folder.exists():
        atomic.swap_in_folder(staging, folder)
    else:
        folder.parent.mkdir(parents=True, exist_ok=True)
        os.replace(staging, folder)
    return folder


def _parameters(pairs) -> list[str]:
    """``KEY=VALUE`` pairs as the study command's ``-p`` arguments."""
    return [argument for pair in pairs for argument in ("-p", pair)]


def reference_folder(root: Path, label: str) -> Path:
    """Where a released pair's scoring lives under ``root``: its label as a folder name."""
    return root / re.sub(r"[^a-z0-9]+", "-", label.lower()).strip("-")


def _study(args: list[str]) -> None:
    command = [sys.executable, "-m", "motion_transition.study", "--profile", "finetune-heldout", *args]
    done = subprocess.run(command)
    if done.returncode != 0:
        raise RuntimeError(f"the study failed ({done.returncode}): {' '.join(command)}")


def scored(reports: Path) -> Path:
    """Notebook 03's data folder in a point's reports folder (its ``summary.json``: done)."""
    return reports / "bvh" / "03_evaluation_data"


def run_point(point: Point, scoring: Path, root: Path = ROOT, threads: int = 1, training=()) -> Path:
    """Fine-tune and score ``point`` (resuming what an earlier call left); returns its folder.
    ``training``: further ``KEY=VALUE`` parameters of the fine-tune (a smoke test's budgets)."""
    here = root / point.name
    common = ["-p", f"bvh_split={TEST_RULE}", "-p", f"seed={point.seed}", "-p", f"threads={threads}",
              "-p", "max_minutes=0", "--build-dir", str(here / "build")]
    if not (scored(here / "reports") / "summary.json").is_file():
        _study(["--data", str(here / "motion"), "--notebooks", "01_manifold,02_sampler",
                "--reports-dir", str(here / "trained"), *common,
                *_parameters((*TRAINING_ONLY, *training))])
        sampler = here / "build" / "runs" / "bvh" / "finetune" / "sampler" / "inference.pt"
        _study(["--data", str(scoring), "--notebooks", "03_evaluation", "--reports-dir", str(here / "reports"),
                "-p", f"sampler_checkpoint={sampler}", *common, *_parameters(SCORING)])
    return here


def run_reference(label: str, checkpoint: str, scoring: Path, root: Path = ROOT) -> Path:
    """Score a released sampler on the scoring folder (no training)."""
    here = reference_folder(root, label)
    if not (scored(here / "reports") / "summary.json").is_file():
        _study(["--data", str(scoring), "--notebooks", "03_evaluation", "--reports-dir", str(here / "reports"),
                "--build-dir", str(here / "build"), "-p", f"bvh_split={TEST_RULE}",
                "-p", f"sampler_checkpoint={checkpoint}", *_parameters(SCORING)])
    return here


def point_row(folder: Path, label: str, clips, seed) -> dict:
    """What a finished point measured: L2P, foot skate and the last frame's distance to the target
    at 5 / 15 / 30 frames, the windows, and the minutes and iterations each model trained."""
    summary = json.loads((scored(folder / "reports") / "summary.json").read_text())
    bench = json.loads((scored(folder / "reports") / "benchmark.json").read_text())
    row = {"point": label, "clips": clips, "seed": seed, "windows": bench["n_windows"]}
    for method, prefix in (("model", ""), ("interp", "Interpolation ")):
        for metric in ("L2P", "foot_skate", "arrival_cm"):
            for n in ("5", "15", "30"):
                value = bench[method].get(metric, {}).get(n)
                if value is not None:
                    row[f"{prefix}{metric}@{n}"] = value
    row["ground truth foot_skate@15"] = bench["ground_truth"]["foot_skate"]["15"]
    for stage, notebook in (("manifold", "01_manifold"), ("sampler", "02_sampler")):
        path = folder / "trained" / "bvh" / f"{notebook}_data" / "summary.json"
        if path.is_file():
            trained = json.loads(path.read_text())
            record = trained["iterations"] if stage == "manifold" else trained["schedule"]
            row[f"{stage} minutes"] = record.get("elapsed_seconds", record.get("training_seconds", 0.0)) / 60.0
            row[f"{stage} iterations"] = record.get("steps_done", record.get("iterations_done"))
    row["scored sampler step"] = summary["trained"]["iterations"]
    return row


def gather(root: Path = ROOT, points=DEFAULT_POINTS, committed: Path | None = None) -> pd.DataFrame:
    """The rows of every finished point and reference under ``root`` (unfinished ones left out),
    and, from ``committed`` (an earlier report's ``points.csv``), those of the wanted points whose
    folders are gone: the campaign spans machines whose ``build/`` does not survive, and each
    point's row is committed as it finishes."""
    rows = _finished_rows(root, points)
    if committed is not None and Path(committed).is_file():
        have = {row["point"] for row in rows}
        wanted = [*REFERENCES, *points]
        earlier = [row for row in pd.read_csv(committed).to_dict("records")
                   if row["point"] in wanted and row["point"] not in have]
        rows = sorted(rows + earlier, key=lambda row: wanted.index(row["point"]))
    return pd.DataFrame(rows)


def _finished_rows(root: Path, points) -> list[dict]:
    rows = []
    for label in REFERENCES:
        folder = reference_folder(root, label)
        if (scored(folder / "reports") / "summary.json").is_file():
            rows.append(point_row(folder, label, 0 if "held-out" in label else None, None))
    for text in points:
        point = Point.parse(text)
        folder = root / point.name
        if (scored(folder / "reports") / "summary.json").is_file():
            clips = point.clips  # "all": as many as the folder was given
            if clips is None:
                clips = len(json.loads((folder / "motion" / "clips.json").read_text())["train"])
            rows.append(point_row(folder, point.name, clips, point.seed))
    return rows


FIGURES = (("L2P@30", "L2P at 30 frames"), ("foot_skate@15", "foot skate at 15 frames (cm/frame)"),
           ("arrival_cm@30", "last frame to target at 30 frames (cm)"))


def figure(table: pd.DataFrame, path: Path) -> None:
    """Each measure against the clips fine-tuned on (log axis): each seed a dot, the mean a line;
    the released pairs and Interpolation as horizontal lines, labelled beside the panel."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tuned = table[table["seed"].notna()].astype({"clips": int})
    fig, axes = plt.subplots(1, len(FIGURES), figsize=(4.3 * len(FIGURES), 3.4))
    lines = (("released held-out pair (0 clips)", "#cf222e", "--"),
             ("released standard pair (trained on all of them)", "#1a7f37", "--"))
    for ax, (column, title) in zip(axes, FIGURES):
        if column not in table:
            ax.set_visible(False)
            continue
        x = tuned["clips"].astype(float)
        ax.scatter(x, tuned[column], color="#0969da", s=18, zorder=3, label="fine-tuned, each seed")
        means = tuned.groupby("clips")[column].mean()
        ax.plot(means.index.astype(float), means.to_numpy(), color="#0969da", linewidth=1.4, label="mean over seeds")
        for label, colour, style in lines:
            row = table[table["point"] == label]
            if not row.empty:
                ax.axhline(float(row[column].iloc[0]), color=colour, linestyle=style, linewidth=1.0, label=label)
        interp = f"Interpolation {column}"
        if interp in table and table[interp].notna().any():
            ax.axhline(float(table[interp].dropna().iloc[0]), color="#57606a", linestyle=":", linewidth=1.0,
                       label="Interpolation")
        ax.set_xscale("log")
        ax.set_xlabel("training clips of the unseen classes")
        ax.set_title(title, fontsize=9)
        ax.spines[["top", "right"]].set_visible(False)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=3, frameon=False, fontsize=8)
    fig.tight_layout(rect=(0, 0.14, 1, 1))
    fig.savefig(path, dpi=96)
    plt.close(fig)


def write_report(table: pd.DataFrame, out: Path = REPORT) -> Path:
    """``points.csv``, the figure and a page (``index.html``: a card, the figure, the table) in
    ``out``; the page embeds its figure and loads nothing from outside."""
    import base64
    import html

    from motion_transition.study.cards import card, card_html
    from motion_transition.study.reports import compress_images

    out.mkdir(parents=True, exist_ok=True)
    table.to_csv(out / "points.csv", index=False)
    figure(table, out / "finetune_data.png")
    encoded = base64.b64encode((out / "finetune_data.png").read_bytes()).decode("ascii")
    (out / "finetune_data.png").unlink()
    entry = card(**finetune_card(table))
    atomic.write_text(out / "card.json", json.dumps(entry, indent=1) + "\n")
    # The page shows what the figure draws; points.csv keeps every column (Interpolation's too).
    columns = [c for c in ("point", "clips", "seed", "windows", "L2P@5", "L2P@15", "L2P@30", "foot_skate@15",
                           "arrival_cm@30", "manifold minutes", "sampler minutes") if c in table]
    shown = table[columns].round(3).to_html(index=False, border=0, classes="figures", na_rep="–")
    page = ("<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>How much of your own motion"
            "</title></head><body style=\"font-family:sans-serif;max-width:70em;margin:2em auto\">"
            '<p><a href="../index.html">the study</a></p><h1>How much of your own motion a fine-tune needs</h1>'
            f"{card_html(entry)}<p>{html.escape(METHOD_NOTE)}</p>"
            f'<img alt="measures against the clips fine-tuned on" style="max-width:100%" '
            f'src="data:image/png;base64,{encoded}">{shown}</body></html>\n')
    atomic.write_text(out / "index.html", compress_images(page))
    return out / "index.html"


METHOD_NOTE = ("The held-out-content pair (trained without run, walk-turn-left and wave-both-hands) fine-tuned on K "
               "standard training clips of those classes, read as a plain folder of BVH files (900 manifold and 400 "
               "sampler iterations, the finetune profile's budget, at one thread beside another run); each point and "
               "both released pairs scored by notebook 03 on the classes' standard test clips, with one set of "
               "statistics for L2P. Seeds choose the clips and the training's randomness.")


def finetune_card(table: pd.DataFrame) -> dict:
    """The page's card: what the fewest and the most clips reach against the two released pairs."""
    tuned = table[table["seed"].notna()].astype({"clips": int})
    base = table[table["point"] == "released held-out pair (0 clips)"]
    full = table[table["point"] == "released standard pair (trained on all of them)"]
    figures = []
    for clips, part in tuned.groupby("clips"):
        figures.append((f"{clips} clips ({len(part)} seed{'s' if len(part) > 1 else ''}): L2P@30, "
                        "foot skate@15, minutes (manifold + sampler)",
                        f"{part['L2P@30'].mean():.2f}, {part['foot_skate@15'].mean():.3f}, "
                        f"{(part.get('manifold minutes', 0) + part.get('sampler minutes', 0)).mean():.0f}"))
    if base.empty or full.empty or tuned.empty:
        answer = "Not measured yet: " + f"{len(tuned)} fine-tuned point(s) and {len(base) + len(full)} reference(s) finished."
    else:
        answer = (f"L2P at 30 frames: {base['L2P@30'].iloc[0]:.2f} with no clip of the unseen classes, "
                  + ", ".join(f"{part['L2P@30'].mean():.2f} after {clips} clips" for clips, part in tuned.groupby("clips"))
                  + f"; the pair trained on all of them from the start: {full['L2P@30'].iloc[0]:.2f}.")
    return {"question": "How much of their own motion does a user need to fine-tune the released pair on it?",
            "answer": answer, "figures": figures,
            "budget": "900 manifold and 400 sampler iterations a point (about 15 min each on 2 cores)."}


def main(argv=None) -> int:
    import argparse

    parser = argparse.ArgumentParser(prog="python -m motion_transition.study.finetune_data", description=__doc__.split("\n")[0])
    parser.add_argument("--data", default="../shared/data/bandai-namco-2/data.zip", help="the Bandai-Namco-2 zip")
    parser.add_argument("--points", default=",".join(DEFAULT_POINTS), help="clips=K-sS,... (default: %(default)s)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--gather-only", action="store_true", help="write the report from the finished points only")
    parser.add_argument("--root", type=Path, default=ROOT, help="the points' folders (default: %(default)s)")
    parser.add_argument("--report", type=Path, default=REPORT, help="the page's folder (default: %(default)s)")
    parser.add_argument("-p", dest="training", action="append", default=[], metavar="KEY=VALUE",
                        help="a fine-tune parameter for every point (a smoke test's budgets)")
    args = parser.parse_args(argv)
    points = [Point.parse(text) for text in args.points.split(",") if text.strip()]
    if not args.gather_only:
        from motion_transition.data.datasets import HELDOUT_CONTENT, load_motion_data

        clips = load_motion_data("bandai-namco-2", args.data).clips
        classes = HELDOUT_CONTENT["bandai-namco-2"]
        test = test_clips(clips, classes)
        scoring = write_folder(args.data, args.root / "scoring" / "motion", choose_clips(clips, classes, None, 0), test)
        for label, checkpoint in REFERENCES.items():
            run_reference(label, checkpoint, scoring, args.root)
        for point in points:
            write_folder(args.data, args.root / point.name / "motion",
                         choose_clips(clips, classes, point.clips, point.seed), test)
            run_point(point, scoring, args.root, threads=args.threads, training=args.training)
            # The page follows each finished point, so that its row can be committed at once.
            write_report(gather(args.root, [p.name for p in points], args.report / "points.csv"), args.report)
            print(f"{point.name}: done")
    table = gather(args.root, [p.name for p in points], args.report / "points.csv")
    print(write_report(table, args.report))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
