"""The two released pairs side by side, as notebook 03 scored each (the real-time default,
``reports/<dataset>-realtime/``, and the paper-size reproduction, ``reports/<dataset>/``): the
benchmark, foot skate by content over each group's own ground truth (with and without the
run-time clean-up), the changed durations and the far targets. Written into the results
document's ``<!-- pairs -->`` block by ``python -m motion_transition.study.front_door``.
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from motion_transition.study.cards import slash_join

LENGTHS = ("5", "15", "30", "45")
# 03's content groups: the standing hand motions, where planted feet should not move, and locomotion.
STANDING = "hand motions"
LOCOMOTION = ("walk", "turns", "run")
PAIRS = (("realtime", "real-time default (LSTM 512)"), ("paper", "paper-size (LSTM 1024)"))


def content_ratios(table: pd.DataFrame, groups, method: str) -> tuple[list[float], int]:
    """Foot skate of ``method`` over each content group's own ground truth at each length, the
    groups weighted by their windows (``table``: 03's ``per_content.csv``, foot skate rows); and
    the windows counted."""
    rows = table[table["group"].isin(groups)]
    windows = rows.drop_duplicates("group").set_index("group")["n_windows"]
    out = []
    for length in sorted(rows["length"].unique()):
        at = rows[rows["length"] == length].set_index(["group", "method"])["value"]
        out.append(sum(at[(g, method)] / at[(g, "ground_truth")] * windows[g] for g in groups) / windows[groups].sum())
    return out, int(windows[groups].sum())


def _folder(dataset: str, reports_dir, key: str) -> Path:
    return Path(reports_dir) / (f"{dataset}-realtime" if key == "realtime" else dataset)


def _read(path: Path) -> dict:
    return json.loads(path.read_text(encoding="utf-8"))


def scored_pairs(dataset: str = "bandai-namco-2", reports_dir="reports") -> dict[str, Path]:
    """The pairs whose notebook 03 is rendered: ``{label: report folder}``."""
    found = {}
    for key, label in PAIRS:
        folder = _folder(dataset, reports_dir, key)
        if (folder / "03_evaluation_data" / "benchmark.json").is_file():
            found[label] = folder
    return found


def _budget(folder: Path) -> str:
    schedule = _read(folder / "02_sampler_data" / "summary.json")["schedule"]
    return (f"{schedule['iterations_done']:,} iterations of batch {schedule['batch_size']}, "
            f"{schedule['training_seconds'] / 60:.0f} min ({100 * schedule['fraction_of_paper']:.2f} % of the paper's)")


def _rows(folder: Path) -> dict[str, str]:
    """One pair's cells, by row name."""
    data = folder / "03_evaluation_data"
    bench = _read(data / "benchmark.json")
    model = bench["model"]
    cells = {"trained": _budget(folder)}
    for metric, name, spec in (("L2P", "L2P", ".3f"), ("foot_skate", "foot skate (cm/frame)", ".3f"),
                               ("arrival_cm", "last frame to target (cm)", ".2f")):
        cells[name] = slash_join([model[metric][n] for n in LENGTHS], spec)
    content = pd.read_csv(data / "per_content.csv")
    content = content[content["metric"] == "foot_skate"]
    moving = [g for g in LOCOMOTION if g in set(content["group"])]
    for method, suffix in (("model", ""), ("model + clean-up", " + clean-up")):
        if method not in set(content["method"]):
            continue
        standing, n_standing = content_ratios(content, [STANDING], method)
        walking, n_walking = content_ratios(content, moving, method)
        cells[f"foot skate ÷ ground truth's, standing ({n_standing} windows){suffix}"] = slash_join(standing, ".1f")
        cells[f"foot skate ÷ ground truth's, locomotion ({n_walking} windows){suffix}"] = slash_join(walking, ".2f")
    changed = pd.read_csv(data / "changed_duration.csv")
    changed = changed[changed["method"] == "model"]
    speeds = " / ".join(f"{frames}" for frames in changed["frames"])
    cells[f"changed duration, {speeds} frames: foot skate"] = slash_join(list(changed["foot_skate"]), ".2f")
    late = [None if pd.isna(value) else value for value in changed["frames_late"]]  # none where it never arrives
    cells[f"changed duration, {speeds} frames: frames late"] = slash_join(late, ".1f")
    far = pd.read_csv(data / "far_targets.csv")
    far = far[far["method"] == "model"]
    cells[f"target moved {' / '.join(far['target'])}: last frame to target (cm)"] = slash_join(
        list(far["last_frame_to_target_cm"]), ".1f")
    return cells


def pairs_table(dataset: str = "bandai-namco-2", reports_dir="reports") -> str:
    """Markdown: one row per figure, one column per scored pair (lengths 5 / 15 / 30 / 45)."""
    found = scored_pairs(dataset, reports_dir)
    columns = {label: _rows(folder) for label, folder in found.items()}
    names = list(dict.fromkeys(name for cells in columns.values() for name in cells))
    content_lengths = sorted(pd.read_csv(next(iter(found.values())) / "03_evaluation_data" / "per_content.csv")["length"]
                             .unique())
    header = (f"figure (at {' / '.join(LENGTHS)} frames; by content at "
              f"{' / '.join(str(int(n)) for n in content_lengths)})")
    lines = [f"| {header} | " + " | ".join(columns) + " |", "|---|" + "---|" * len(columns)]
    for name in names:
        lines.append(f"| {name} | " + " | ".join(cells.get(name, "–") for cells in columns.values()) + " |")
    return "\n".join(lines)


def pairs_block(dataset: str = "bandai-namco-2", reports_dir="reports") -> str:
    """The ``<!-- pairs -->`` block: the table and where its figures come from."""
    found = scored_pairs(dataset, reports_dir)
    sources = ", ".join(f"`{Path(reports_dir).name}/{folder.name}/03_evaluation_data/`" for folder in found.values())
    n_windows = {_read(folder / "03_evaluation_data" / "benchmark.json")["n_windows"] for folder in found.values()}
    windows = f"the {n_windows.pop():,} test windows" if len(n_windows) == 1 else "the test windows"
    return (f"Scored by notebook 03 on {windows} ({sources}; the changed durations stretch or squeeze the "
            f"30-frame windows, the far targets move the target by the offset's multiple):\n\n"
            + pairs_table(dataset, reports_dir) + "\n")
