"""What notebook 09 shows of the ``planted_feet`` sweep (issue 35): foot skate and arrival on
each content group's windows, as ratios to that group's ground truth, against the issue's
targets for a fix in the model. The tables are
:func:`motion_transition.study.sweep_results.collect_sweep`'s long format; only runs scored by
content (section ``by_content``, the content group in ``condition``) enter them."""

from __future__ import annotations

import pandas as pd

# Content groups in which the character stands (benchmark.CONTENT_GROUPS): every other group moves.
STANDING_GROUPS = frozenset({"hand motions"})
# Issue 35's targets for the model fix alone: foot skate at most this many times the ground
# truth's, at every length, on the standing and on the moving windows.
TARGET_RATIO = {"standing": 3.0, "locomotion": 1.5}


def kind_of(content: str) -> str:
    """``"standing"`` or ``"locomotion"``: which of the issue's targets a content group has."""
    return "standing" if content in STANDING_GROUPS else "locomotion"


def by_content(table: pd.DataFrame, metric: str) -> pd.DataFrame:
    """``metric`` on each content group, one row per (configuration, content) and a column per
    length: the mean over the configuration's runs scored by content, with their count
    (``runs``); the ground truth's foot skate as configuration ``ground truth`` (the same
    windows for every run, so one value)."""
    part = table[(table["section"] == "by_content") & (table["metric"] == metric)]
    model = part[part["method"] == "model"]
    rows = model.pivot_table(index=["group", "condition"], columns="length", values="value", aggfunc="mean")
    runs = model.groupby(["group", "condition"])["variant"].nunique()
    rows.insert(0, "runs", runs.reindex(rows.index).astype(int))
    truth = part[part["method"] == "ground_truth"]
    if len(truth):
        gt = truth.pivot_table(index="condition", columns="length", values="value", aggfunc="mean")
        gt.index = pd.MultiIndex.from_product([["ground truth"], gt.index])
        gt.insert(0, "runs", 0)
        rows = pd.concat([rows, gt])
    rows.index.names = ["configuration", "content"]
    rows.columns.name = "frames"
    # the sweep's order (the method first), the ground truth last
    order = {g: k for k, g in enumerate([*dict.fromkeys(table["group"]), "ground truth"])}
    return rows.sort_index(key=lambda level: level.map(order) if level.name == "configuration" else level)


def skate_against_targets(table: pd.DataFrame) -> pd.DataFrame:
    """Each configuration's foot skate over its content group's ground truth, per length, with
    the issue's target for that group (:data:`TARGET_RATIO`) and whether every length meets it.
    Empty when no run has been scored by content."""
    skate = by_content(table, "foot_skate")
    if skate.empty or "ground truth" not in skate.index.get_level_values("configuration"):
        return pd.DataFrame()
    truth = skate.xs("ground truth", level="configuration").drop(columns="runs")
    model = skate.drop(index="ground truth", level="configuration")
    lengths = list(truth.columns)
    rows = []
    for (configuration, content), row in model.iterrows():
        ratios = row[lengths] / truth.loc[content, lengths]
        target = TARGET_RATIO[kind_of(content)]
        rows.append({"configuration": configuration, "content": content, "runs": int(row["runs"]),
                     **{f"× ground truth at {n}": float(r) for n, r in ratios.items()},
                     "target (×)": target, "meets it": "yes" if (ratios <= target).all() else "no",
                     "worst over target": float(ratios.max() / target)})
    return pd.DataFrame(rows).set_index(["configuration", "content"])
