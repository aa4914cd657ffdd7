"""The paper's Tables 1, 2 and 7 rebuilt from the ``paper_tables`` sweep, and a verdict on each
of the paper's claims from the study's effect rule (:mod:`effect_rule`).

The rows are configurations of the one sampler (``sweep_variants.PAPER_TABLE_VARIANTS``): the
method, RTN (the sampler predicting the next frame itself, ``next_frame="direct"``), RTN with the
manifold's foot-contact loss, and the manifold variants. The data sets differ (the paper's is
LaFAN1, this study's Bandai-Namco-2), so the tables compare as ratios: L2P to Interpolation's on
the same windows, foot skate to the ground truth's.

Figures of the paper are spec section 5 ("Paper results on LaFAN1" and "Other results"); NPSS
there is the paper's own, which does not follow the benchmark's definition, so it is shown but
not divided.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from motion_transition.study.effect_rule import FINDING, LEAD

from motion_transition.study.paper_figures import PAPER_LENGTHS, PAPER_TABLE1, PAPER_TABLE7, TABLE7_LENGTHS

ROWS = {"ground_truth": "Ground truth", "interp": "Interpolation", "rtn": "RTN (retrained)",
        "rtn_skate": "RTN + skating loss", "ae": "Auto-encoder manifold", "no_hip": "VAE manifold, no hip condition",
        "full_body": "Full-body manifold", "rotation_legs": "Rotation-based lower body", "paper": "The method"}
# Rows that are baselines measured on every run's windows, not configurations of the sweep.
BASELINES = {"ground_truth": "ground_truth", "interp": "interp"}


def _benchmark(table: pd.DataFrame, metric: str, method: str = "model") -> pd.DataFrame:
    rows = table[(table["section"] == "benchmark") & (table["metric"] == metric) & (table["method"] == method)]
    return rows.assign(length=rows["length"].astype(int))


def _cell(values: pd.Series, digits: int) -> str:
    """A cell of a paper table: the mean over seeds and, for several, their range."""
    values = values.dropna()
    if values.empty:
        return "–"
    mean = f"{values.mean():.{digits}f}"
    return mean if len(values) == 1 else f"{mean} ({values.min():.{digits}f}–{values.max():.{digits}f})"


def seeds_of(table: pd.DataFrame) -> dict:
    """``{group: seeds}`` of the sweep's configurations."""
    model = table[table["method"] == "model"]
    return model.groupby("group")["variant"].nunique().to_dict()


def table1(table: pd.DataFrame, lengths=(5, 15, 30, 45), metrics=("L2P", "NPSS", "foot_skate")) -> pd.DataFrame:
    """Table 1's layout from the sweep's long table (``sweep_results.collect_sweep``): one row per
    configuration trained (and Interpolation, the ground truth), one column per metric and
    length, each cell the mean over seeds with their range; ``seeds`` the count."""
    digits = {"L2P": 3, "NPSS": 4, "foot_skate": 3}
    seeds = seeds_of(table)
    reference = next(iter(seeds), None)
    rows = {}
    for row, label in ROWS.items():
        cells = {}
        if row in BASELINES:
            # The same windows for every run: read the baseline from one configuration's runs.
            source = table[table["group"] == reference] if reference else table.iloc[:0]
            method, count = BASELINES[row], None
        elif row in seeds:
            source, method, count = table[table["group"] == row], "model", seeds[row]
        else:
            continue
        for metric in metrics:
            if row == "ground_truth" and metric != "foot_skate":
                continue
            values = _benchmark(source, metric, method)
            if row in BASELINES:
                values = values.drop_duplicates(["length"])
            for length in lengths:
                cells[(metric, length)] = _cell(values.loc[values["length"] == length, "value"], digits[metric])
        rows[label] = {**cells, ("seeds", ""): "" if count is None else str(count)}
    out = pd.DataFrame.from_dict(rows, orient="index")
    if out.empty:
        return out
    order = [(m, length) for m in metrics for length in lengths if (m, length) in out.columns] + [("seeds", "")]
    out = out[order]
    out.columns = pd.MultiIndex.from_tuples([(m.replace("_", " "), length) for m, length in order])
    return out.fillna("–")


def ratios(table: pd.DataFrame, lengths=PAPER_LENGTHS) -> pd.DataFrame:
    """Each configuration's L2P over Interpolation's and foot skate over the ground truth's on the
    same windows (mean over seeds of the per-run ratio), beside the paper's LaFAN1 ratios."""
    seeds = seeds_of(table)
    out = []
    for row, label in ROWS.items():
        if row in BASELINES:
            continue
        paper = PAPER_TABLE1.get(row, {})
        for metric, baseline in (("L2P", "interp"), ("foot_skate", "ground_truth")):
            for length in lengths:
                entry = {"configuration": label, "ratio": f"{metric.replace('_', ' ')} / {ROWS[baseline].lower()}",
                         "length": length}
                if row in seeds:
                    runs = table[table["group"] == row]
                    def at_length(method):
                        rows = _benchmark(runs, metric, method)
                        return rows[rows["length"] == length].set_index("variant")["value"]
                    ours = at_length("model")
                    per_run = (ours / at_length(BASELINES[baseline]).reindex(ours.index)).dropna()
                    entry["this study"] = float(per_run.mean()) if len(per_run) else np.nan
                    entry["seeds"] = len(per_run)
                else:
                    entry["this study"], entry["seeds"] = np.nan, 0
                theirs = paper.get(metric)
                base_paper = PAPER_TABLE1[baseline].get(metric)
                at = PAPER_LENGTHS.index(length) if length in PAPER_LENGTHS else None
                entry["paper (LaFAN1)"] = (theirs[at] / base_paper[at]) if theirs and base_paper and at is not None \
                    else np.nan
                out.append(entry)
    long = pd.DataFrame(out)
    wide = long.pivot_table(index=["configuration", "ratio"], columns="length",
                            values=["this study", "paper (LaFAN1)"], aggfunc="first", sort=False)
    seeds = long.groupby(["configuration", "ratio"], sort=False)["seeds"].max()
    wide = wide.reindex(columns=["this study", "paper (LaFAN1)"], level=0)
    wide[("seeds", "")] = seeds
    return wide.dropna(how="all", subset=[c for c in wide.columns if c[0] != "seeds"])


def table2(table: pd.DataFrame, lengths=PAPER_LENGTHS) -> pd.DataFrame:
    """Table 2's layout: L2P of the method and of the full-body manifold (the manifold models every
    joint, the sampler only ``z`` and the hip), each cell the mean over seeds with their range,
    beside the paper's LaFAN1 figures; a row not trained yet is left out."""
    seeds = seeds_of(table)
    rows = {}
    for row in ("paper", "full_body"):
        if row not in seeds:
            continue
        values = _benchmark(table[table["group"] == row], "L2P")
        cells = {f"L2P {length}": _cell(values.loc[values["length"] == length, "value"], 3) for length in lengths}
        paper = dict(zip(PAPER_LENGTHS, PAPER_TABLE1[row]["L2P"]))
        cells.update({f"paper L2P {length}": (f"{paper[length]:.3f}" if length in paper else "–") for length in lengths})
        rows[ROWS[row]] = {**cells, "seeds": str(seeds[row])}
    return pd.DataFrame.from_dict(rows, orient="index")


def table7(table: pd.DataFrame, lengths=TABLE7_LENGTHS) -> pd.DataFrame:
    """Table 7's layout: foot skate when the 30-frame transition is asked for in other numbers of
    frames (the sweep's changed-duration figures), per configuration, Interpolation and the
    ground truth, with the paper's LaFAN1 figures beside."""
    seeds = seeds_of(table)
    reference = next(iter(seeds), None)
    changed = table[(table["section"] == "changed_duration") & (table["metric"] == "foot_skate")]
    changed = changed.assign(length=changed["length"].astype(int))
    rows = {}
    for row, label in ROWS.items():
        if row in BASELINES:
            source = changed[(changed["group"] == reference) & (changed["method"] == BASELINES[row])]
            source = source.drop_duplicates(["length"])
        elif row in seeds:
            source = changed[(changed["group"] == row) & (changed["method"] == "model")]
        else:
            continue
        if source.empty:
            continue
        cells = {f"{length} frames": _cell(source.loc[source["length"] == length, "value"], 3) for length in lengths}
        paper = dict(zip(TABLE7_LENGTHS, PAPER_TABLE7.get(row, ())))
        cells.update({f"paper {length} frames": (f"{paper[length]:.3f}" if length in paper else "–")
                      for length in lengths})
        rows[label] = cells
    return pd.DataFrame.from_dict(rows, orient="index")


@dataclass(frozen=True)
class Claim:
    """One claim of the paper, as a comparison the rule can judge: ``group`` against
    ``reference`` on the figures ``metric`` at ``lengths`` of ``section``, ``direction`` -1 where
    the paper says the group's figure is lower (better), +1 higher; ``what`` in words."""

    what: str
    group: str
    reference: str
    section: str
    metric: str
    lengths: tuple
    direction: int
    paper: str


CLAIMS = (
    Claim("The method keeps RTN's accuracy (L2P no worse)", "paper", "rtn", "benchmark", "L2P", (5, 15, 30), 0,
          "L2P .20 / .56 / 1.12 against RTN's .22 / .59 / 1.16"),
    Claim("The method has about half RTN's foot skate", "paper", "rtn", "benchmark", "foot_skate", (5, 15, 30), -1,
          "foot skate .244 / .343 / .469 against .483 / .698 / .930"),
    Claim("A skating loss lowers RTN's foot skate", "rtn_skate", "rtn", "benchmark", "foot_skate", (5, 15, 30), -1,
          "foot skate .249 / .349 / .455 against .483 / .698 / .930"),
    Claim("... but costs RTN accuracy", "rtn_skate", "rtn", "benchmark", "L2P", (5, 15, 30), +1,
          "L2P .28 / .68 / 1.27 against .22 / .59 / 1.16"),
    Claim("The method skates less than RTN when the duration changes", "paper", "rtn", "changed_duration",
          "foot_skate", (8, 15, 60), -1, "Table 7: 3.363 / 1.350 / .438 against 4.050 / 2.087 / .814"),
    Claim("An auto-encoder manifold skates more than the VAE", "ae", "paper", "benchmark", "foot_skate", (5, 15, 30), +1,
          "foot skate .294 / .485 / .649 against .244 / .343 / .469"),
    Claim("Without the hip condition the manifold skates a little more", "no_hip", "paper", "benchmark", "foot_skate",
          (5, 15, 30), +1, "foot skate .255 / .353 / .502 against .244 / .343 / .469"),
    Claim("A full-body manifold is less accurate", "full_body", "paper", "benchmark", "L2P", (5, 15, 30), +1,
          "Table 2: L2P .259 / .612 / 1.143 against .20 / .56 / 1.12"),
    Claim("A rotation-based lower body skates far more", "rotation_legs", "paper", "benchmark", "foot_skate",
          (5, 15, 30), +1, "foot skate .934 / 1.035 / 1.161 against .356 / .373 / .401"),
)

HOLDS, FAILS, UNTOLD, UNTRAINED = "holds", "does not hold", "cannot tell at this budget", "not trained yet"


# [open] "Keeps RTN's accuracy" is a claim of no loss, which seeds can only bound: it holds where
# the family-wise 95 % bound on the method's L2P loss is within this fraction of RTN's figure.
NO_LOSS_MARGIN = 0.10


def _verdict(rows: pd.DataFrame, direction: int, margin: float = NO_LOSS_MARGIN) -> tuple[str, str]:
    """The verdict of one claim from its judged figures (rows of ``effect_rule.judge``), and why.

    A claim that a figure is lower (``direction`` -1) or higher (+1) holds where every figure it
    names moves that way and at least one is a finding, none a finding the other way; it does not
    hold where any figure is a finding the other way. A claim of no loss (``direction`` 0: the
    method keeps RTN's accuracy) does not hold where a figure is a finding of a loss, and holds
    where none is, at least two seeds stand on each side, and every figure's family-wise 95 %
    bound on the loss is within ``margin`` of the reference's figure. Everything else, leads
    included, cannot be told at this budget."""
    against = rows[(rows["strength"] == FINDING) & (np.sign(rows["difference"]) == (direction or 1) * -1)] \
        if direction else rows[(rows["strength"] == FINDING) & (rows["difference"] > 0)]
    towards = rows[(rows["strength"] == FINDING) & (np.sign(rows["difference"]) == direction)] if direction else None
    leads = rows[rows["strength"] == LEAD]
    def names(part):
        return ", ".join(f"{r['figure']} {r['difference']:+.3g}" for _, r in part.iterrows())
    if len(against):
        why = "finding the other way: " + names(against)
        if towards is not None and len(towards):
            why += "; the claimed way: " + names(towards)
        return FAILS, why
    seeds = int(rows["n_seeds"].iloc[0]), int(rows["reference_seeds"].iloc[0])
    if direction == 0:
        if min(seeds) < 2:
            return UNTOLD, "fewer than two seeds on a side"
        bound = rows["difference"] + rows["half_width"] * rows["null_scale"]
        relative = bound / rows["reference_mean"]
        worst = rows.loc[relative.idxmax()]
        what = (f"no figure worse beyond the null; the loss on {worst['figure']} {worst['difference']:+.3g} is at most "
                f"{bound[worst.name]:+.3g} (family-wise 95 %), {100 * relative[worst.name]:.0f} % of the reference's")
        if relative.max() <= margin:
            return HOLDS, what
        return UNTOLD, what + f", more than the {100 * margin:.0f} % a claim of no loss allows"
    same_way = bool((np.sign(rows["difference"]) == direction).all())
    if len(towards) and same_way:
        return HOLDS, "finding: " + names(towards)
    if len(towards):
        return UNTOLD, "finding on " + names(towards) + ", but not every figure moves the claimed way"
    if len(leads):
        return UNTOLD, "leads only: " + names(leads)
    return UNTOLD, "within the null on every figure"


def verdicts(pooled: pd.DataFrame, judged: dict, seeds: dict) -> pd.DataFrame:
    """One row per claim (:data:`CLAIMS`): its verdict, the seeds behind it, the paper's figures
    and the study's. ``judged``: ``{(group, reference): judged table}`` from
    ``sweep_claims.judge_sweep`` (the paper_tables family, every figure of it corrected for
    together); ``seeds``: :func:`seeds_of`."""
    out = []
    for claim in CLAIMS:
        entry = {"claim": claim.what, "paper (LaFAN1)": claim.paper,
                 "seeds": f"{seeds.get(claim.group, 0)} vs {seeds.get(claim.reference, 0)}"}
        rows = judged.get((claim.group, claim.reference))
        if claim.group not in seeds or claim.reference not in seeds:
            entry.update(verdict=UNTRAINED, why=f"no run of `{claim.group if claim.group not in seeds else claim.reference}`")
        elif rows is None or rows.empty:
            entry.update(verdict=UNTOLD, why="not judged: the rule has no null yet")
        else:
            lengths = {str(length) for length in claim.lengths}
            picked = rows[(rows["section"] == claim.section) & (rows["metric"] == claim.metric)
                          & rows["length"].astype(str).str.replace(".0", "", regex=False).isin(lengths)]
            if picked.empty:
                entry.update(verdict=UNTOLD, why="its figures are not among the results")
            else:
                verdict, why = _verdict(picked, claim.direction)
                ours = " / ".join(f"{v:.3g}" for v in picked["mean"]) + " against " + \
                       " / ".join(f"{v:.3g}" for v in picked["reference_mean"])
                entry.update(verdict=verdict, why=why, **{"this study": ours})
        out.append(entry)
    columns = ["claim", "verdict", "seeds", "paper (LaFAN1)", "this study", "why"]
    return pd.DataFrame(out).reindex(columns=columns).astype(object).fillna("")


def judge_claims(pooled: pd.DataFrame, seeds: dict, draws: int = 20000) -> tuple[dict, str]:
    """Every comparison :data:`CLAIMS` needs, judged by the rule on the paper_tables family
    (``sweep_claims.judge_sweep``): ``({(group, reference): judged table}, why none)``, the
    second empty unless the rule has no null yet."""
    from motion_transition.study.sweep_claims import judge_sweep

    pairs = {(c.group, c.reference) for c in CLAIMS if c.group in seeds and c.reference in seeds}
    out = {}
    for reference in sorted({r for _, r in pairs}):
        groups = sorted(g for g, r in pairs if r == reference)
        try:
            judged = judge_sweep(pooled, "paper_tables", groups, reference=reference, draws=draws)
        except ValueError as no_null:
            return {}, str(no_null)
        for group, rows in (judged.groupby("group", sort=False) if not judged.empty else ()):
            out[(group, reference)] = rows
    return out, ""


def plot_tradeoff(ax, table: pd.DataFrame, length: int = 30):
    """Each run of each configuration as a point, L2P against foot skate at ``length`` frames,
    with Interpolation and the ground truth's foot skate for scale."""
    seeds = seeds_of(table)
    markers = dict(zip(ROWS, "o^vsDPX*h"))
    for row in seeds:
        runs = table[table["group"] == row]
        l2p = _benchmark(runs, "L2P").query("length == @length").set_index("variant")["value"]
        skate = _benchmark(runs, "foot_skate").query("length == @length").set_index("variant")["value"]
        both = pd.concat([l2p, skate], axis=1, keys=["l2p", "skate"]).dropna()
        ax.scatter(both["l2p"], both["skate"], marker=markers.get(row, "o"), s=40,
                   label=f"{ROWS.get(row, row)} ({len(both)})")
    if seeds:
        first = table[table["group"] == next(iter(seeds))]
        truth = _benchmark(first, "foot_skate", "ground_truth").query("length == @length")["value"]
        if len(truth):
            ax.axhline(float(truth.iloc[0]), color="#7f8c8d", ls=":", lw=1, label="ground truth's foot skate")
    ax.set(xlabel=f"L2P@{length} (lower is more accurate)", ylabel=f"foot skate@{length} (cm / frame)",
           title="accuracy against foot skate, each run")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return ax


def describe_verdicts(verdicts: pd.DataFrame) -> str:
    """Markdown, one line per claim: its verdict, the seeds behind it, why, and the figures."""
    lines = []
    for _, row in verdicts.iterrows():
        line = f"- **{row['claim']}**: **{row['verdict']}** ({row['seeds']} seeds). {row['why']}."
        if row["this study"]:
            line += f" This study: {row['this study']}; the paper (LaFAN1): {row['paper (LaFAN1)']}."
        lines.append(line)
    return "\n".join(lines)


def verdicts_card(verdicts: pd.DataFrame, budget: str) -> dict:
    """The result card of notebook 08: how many of the paper's claims hold, do not, or cannot be
    told, and each claim's verdict with its seeds."""
    from motion_transition.study.cards import card

    counts = verdicts["verdict"].value_counts()
    answer = "; ".join(f"{int(counts[v])} {v}" for v in ("holds", "does not hold", "cannot tell at this budget",
                                                        "not trained yet") if v in counts) + \
        f" (of the paper's {len(verdicts)} claims)."
    figures = [(row["claim"], f"{row['verdict']} ({row['seeds']} seeds)"
                + (f": {row['this study']}" if row["this study"] else "")) for _, row in verdicts.iterrows()]
    return card("Do the paper's claims (its Tables 1, 2 and 7) hold on this data at this budget?", answer, figures,
                budget=budget)
