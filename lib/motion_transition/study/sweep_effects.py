"""Effects of a sweep's variants against its reference setting, with their spread over seeds,
and the sentences that say which exceed it: the comparisons of notebooks 04, 05 and 07 and
their paper-size and held-out-content checks. An effect counts only beyond the seed spread.
The tables are :func:`motion_transition.study.sweep_results.collect_sweep`'s long format."""

from __future__ import annotations

import numpy as np
import pandas as pd


def seed_spread(table, by=("section", "method", "metric", "length", "condition")):
    """Per group and measurement: mean, min, max, range (max − min) and number of seeds."""
    keys = ["group", *by]
    table = table.copy()
    for key in by:  # groupby drops rows whose key is missing
        table[key] = table[key].astype(object).where(table[key].notna(), "")
    grouped = table.groupby(keys, sort=False)["value"]
    out = grouped.agg(mean="mean", min="min", max="max", n_seeds="count").reset_index()
    out["range"] = out["max"] - out["min"]
    return out


def drop_repeated_measurements(table, compared):
    """``table`` restricted to the ``compared`` ``(section, metrics)`` pairs, less every
    measurement that repeats one an earlier pair already holds, so that no effect is counted
    twice: the robustness experiments' unchanged case (the target where the data puts it, the
    duration as recorded) is the benchmark's 30-frame transition again, and the far-target and
    changed-duration sections both hold it. A measurement (section, method, metric, length,
    condition) repeats another of the same method and metric when every variant has the same
    value in both (exactly: they are one computation on the same windows). The first in
    ``compared`` order is kept."""
    keys = ["section", "method", "metric", "length", "condition"]
    wanted = pd.concat([table[(table["section"] == section) & table["metric"].isin(metrics)]
                        for section, metrics in compared], ignore_index=True)
    seen, dropped = set(), []
    for key, rows in wanted.groupby(keys, sort=False, dropna=False):
        values = tuple(sorted(zip(rows["variant"], rows["value"])))
        signature = (key[1], key[2], values)  # method, metric and every variant's value
        if signature in seen:
            dropped.append(rows.index)
        seen.add(signature)
    return wanted.drop(index=np.concatenate(dropped)) if dropped else wanted


def compare_to_reference(table, reference="paper", section="benchmark", method="model", metrics=None):
    """Each group's mean against the ``reference`` group's, with the seed spread.

    ``exceeds`` is True when |difference| is larger than the seed spread: the largest range over
    seeds of the reference group and of the group itself (groups run with one seed have range
    0). It is None (not judged) when the reference has fewer than two seeds.
    """
    sub = table[(table["section"] == section) & (table["method"] == method)]
    if metrics is not None:
        sub = sub[sub["metric"].isin(metrics)]
    spread = seed_spread(sub)
    keys = ["section", "method", "metric", "length", "condition"]
    ref = spread[spread["group"] == reference].set_index(keys)
    rows = []
    # The paper-size checks ("none@1024") are compared with the paper's setting at their own
    # size, by scale_check, not with a reference of another size.
    others = spread[(spread["group"] != reference) & ~spread["group"].str.contains("@", regex=False)]
    for _, row in others.iterrows():
        key = tuple(row[k] for k in keys)
        if key not in ref.index:
            continue
        r = ref.loc[key]
        difference = row["mean"] - r["mean"]
        noise = max(float(r["range"]), float(row["range"]))
        judged = int(r["n_seeds"]) >= 2
        rows.append({"group": row["group"], "metric": row["metric"], "length": row["length"],
                     "condition": row["condition"], "mean": row["mean"], "reference_mean": r["mean"],
                     "difference": difference, "relative": difference / r["mean"] if r["mean"] else np.nan,
                     "seed_spread": noise, "reference_seeds": int(r["n_seeds"]), "n_seeds": int(row["n_seeds"]),
                     "exceeds": (abs(difference) > noise) if judged else None})
    return pd.DataFrame(rows)


def compare_sections(table, compared, reference="paper", method="model"):
    """:func:`compare_to_reference` for each ``(section, metrics)`` of ``compared``, as one table
    with a leading ``section`` column, each measurement counted once
    (:func:`drop_repeated_measurements`)."""
    table = drop_repeated_measurements(table, compared)
    parts = []
    for section, metrics in compared:
        part = compare_to_reference(table, reference, section, method, metrics)
        part.insert(0, "section", section)
        parts.append(part)
    return pd.concat(parts, ignore_index=True)


def scale_check_sections(table, compared, reference="paper", method="model", tag=None):
    """:func:`scale_check` for each ``(section, metrics)`` of ``compared``, as one table with a
    ``section`` column, each measurement counted once (:func:`drop_repeated_measurements`)."""
    table = drop_repeated_measurements(table, compared)
    return pd.concat([scale_check(table, reference, section, method, metrics, tag=tag).assign(section=section)
                      for section, metrics in compared], ignore_index=True)


def scale_check(table, reference="paper", section="benchmark", method="model", metrics=None, tag=None):
    """Whether a sweep's checks agree with it: for each group ``g`` also run as ``g@<tag>`` (the
    paper's size, ``@1024``; the held-out-content split, ``@heldout``), its effect against
    ``reference`` in the sweep (mean over seeds, with the seed spread) beside the same effect
    under the check (``g@<tag>`` against ``reference@<tag>``), and whether the two point the
    same way; with two or more seeds of the check, its own seed spread and whether its effect
    exceeds it (``exceeds_at_<tag>``; None with one seed). ``tag``: only the checks of that tag
    (None: all). Empty when there are none."""
    comparison = compare_to_reference(table, reference, section, method, metrics)
    checks = sorted({g for g in table["group"].unique() if "@" in g and not g.startswith(f"{reference}@")
                     and (tag is None or g.endswith(f"@{tag}"))})
    rows = []
    for check in checks:
        group, check_tag = check.split("@", 1)
        under_check = compare_to_reference(table[table["group"].isin([check, f"{reference}@{check_tag}"])]
                                           .replace({"group": {check: group, f"{reference}@{check_tag}": reference}}),
                                           reference, section, method, metrics)
        scaled = comparison[comparison["group"] == group]
        for _, big in under_check.iterrows():
            match = scaled[(scaled["metric"] == big["metric"]) & (scaled["length"] == big["length"])
                           & (scaled["condition"] == big["condition"])]
            if match.empty:
                continue
            small = match.iloc[0]
            rows.append({"group": group, "metric": big["metric"], "length": big["length"], "condition": big["condition"],
                         "effect_scaled": small["difference"], "seed_spread_scaled": small["seed_spread"],
                         "exceeds_scaled": small["exceeds"], f"effect_at_{check_tag}": big["difference"],
                         f"seed_spread_at_{check_tag}": big["seed_spread"], f"exceeds_at_{check_tag}": big["exceeds"],
                         "same_direction": bool(np.sign(small["difference"]) == np.sign(big["difference"]))})
    return pd.DataFrame(rows)


def _where(row) -> str:
    """A figure's name in a sentence: ``L2P@30``, ``foot_skate (2x)``; a length says enough
    without its condition (a changed duration's ``8`` is its ``3.75x``)."""
    def given(value):
        return value is not None and value == value and value != ""   # neither blank nor NaN
    if given(row["length"]):
        return f"{row['metric']}@{row['length']}"
    return f"{row['metric']} ({row['condition']})" if given(row["condition"]) else str(row["metric"])


def describe_scale_check(check, under="at the paper's size", checks="paper-size checks") -> str:
    """Markdown: per checked group, how many of its effects point the same way in the sweep and
    ``under`` the check; each effect beyond the seed spread in the sweep, with its value under the
    check; and the effects that are beyond the sweep's spread only under the check (one seed
    there, so a lead for more seeds, not a finding)."""
    if check.empty:
        return f"No {checks} among the results yet (only the `full` budget runs them): nothing to compare."
    tag = next(c for c in check.columns if c.startswith("effect_at_"))[len("effect_at_"):]
    effect_at, spread_at, exceeds_at = f"effect_at_{tag}", f"seed_spread_at_{tag}", f"exceeds_at_{tag}"
    label = lambda r: (f"{_where(r)} {r['effect_scaled']:+.3g} (spread {r['seed_spread_scaled']:.3g}), "  # noqa: E731
                       f"{r[effect_at]:+.3g} {under}")
    lines = []
    for group, rows in check.groupby("group", sort=False):
        clear = rows[rows["exceeds_scaled"] == True]  # noqa: E712 (None means not judged)
        same = clear["same_direction"].astype(bool)
        agree, differ = clear[same], clear[~same]
        line = (f"- **{group}**: {int(rows['same_direction'].sum())} of {len(rows)} effects point the same way "
                f"{under}; of the {len(clear)} beyond the seed spread in the sweep, {len(agree)} agree")
        line += (": " + "; ".join(label(r) for _, r in agree.iterrows()) if len(agree) else "")
        # The ones that turn round are the check's news: named on their own, not left to the signs.
        line += (f". {len(differ)} do not: " + "; ".join(label(r) for _, r in differ.iterrows()) + "."
                 if len(differ) else ".")
        if rows[exceeds_at].notna().any():  # the check has seeds of its own: judged against its own spread
            there = rows[rows[exceeds_at] == True]  # noqa: E712
            line += (f" Beyond the seed spread {under} ({len(there)}): "
                     + ("; ".join(f"{label(r)} (spread {r[spread_at]:.3g})" for _, r in there.iterrows()) or "none") + ".")
        else:
            judged = rows[rows["exceeds_scaled"].notna()]
            only_there = judged[(judged[effect_at].abs() > judged["seed_spread_scaled"]) & (judged["exceeds_scaled"] == False)]  # noqa: E712
            if len(only_there):
                line += (f" Beyond the sweep's seed spread only {under}, from one seed: "
                         + "; ".join(label(r) for _, r in only_there.iterrows()) + ".")
        lines.append(line)
    return "\n".join(lines)


def describe_comparison(comparison, reference="paper"):
    """Markdown sentences, one per group, saying which differences exceed the seed spread."""
    if comparison.empty:
        return f"No variant shares a measurement with the reference `{reference}`: nothing to compare."
    lines = []
    for group, rows in comparison.groupby("group", sort=False):
        def label(r):
            return f"{_where(r)} {r['difference']:+.3g}"
        judged = rows[rows["exceeds"].notna()]
        if judged.empty:
            lines.append(f"- **{group}** vs `{reference}`: not judged, the reference was run with "
                         f"{int(rows['reference_seeds'].max())} seed(s), so there is no seed spread to compare with "
                         f"(differences: {', '.join(label(r) for _, r in rows.iterrows())}).")
            continue
        above = judged[judged["exceeds"].astype(bool)]
        below = judged[~judged["exceeds"].astype(bool)]
        text = f"- **{group}** vs `{reference}`: "
        if len(above):
            text += (f"{len(above)} of {len(judged)} differences exceed the seed spread "
                     f"({', '.join(label(r) for _, r in above.iterrows())})")
        else:
            text += f"none of the {len(judged)} differences exceeds the seed spread"
        if len(below) and len(above):
            text += f"; within it: {', '.join(label(r) for _, r in below.iterrows())}"
        lines.append(text + ".")
    return "\n".join(lines)
