"""The study's claims from its sweeps, judged by the effect rule (:mod:`effect_rule`): which
figures each sweep compares, every committed seed pooled into the null, each sweep's
comparisons judged and described, their forest plots, and the rule's measured false-positive
rates written beside the sweeps (``reports/<dataset>/ablations/effect_rule.json``). What
notebooks 04, 05 and 07 show of their comparisons comes from here."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from motion_transition.study.effects_files import EFFECT_SOURCES
from motion_transition.study.effect_rule import (FINDING, LEAD, MAX_PRIOR_DOF, NOTHING, NullModel, describe,
                                                 describe_agreement, domains, false_positive_rates, figures_of, fit_null, judge,
                                                 pool_sweeps, strongest)


# The figures each sweep's comparisons report (its family, corrected for together); the
# paper-size and held-out-content checks report the same ones.
COMPARED = {
    "z_target": (("benchmark", ["L2P", "foot_skate"]), ("far_targets", ["foot_skate", "last_frame_to_target_cm"]),
                 ("changed_duration", ["foot_skate", "last_frame_to_target_cm"])),
    "z_dt": (("benchmark", ["L2P", "foot_skate"]),
             ("changed_duration", ["last_frame_to_target_cm", "frames_late", "foot_skate"])),
    "lstm_size": (("benchmark", ["L2P", "foot_skate", "arrival_cm"]),),
    # The paper's Tables 1 and 7: accuracy, NPSS and foot skate on the benchmark, foot skate and
    # end-to-target when the duration changes.
    "paper_tables": (("benchmark", ["L2P", "NPSS", "foot_skate"]),
                     ("changed_duration", ["foot_skate", "last_frame_to_target_cm"])),
    # Issue 35's fixes for standing feet: accuracy, skate and arrival over all windows, and skate
    # and arrival on each content group's (a standing character's drift is 58 % of the windows
    # and a twentieth of a walker's skate: over all windows it is averaged away). Only runs
    # scored by content enter this family's comparisons and its null.
    "planted_feet": (("benchmark", ["L2P", "foot_skate", "arrival_cm"]),
                     ("by_content", ["foot_skate", "arrival_cm"])),
}
RATES_FILE = "effect_rule.json"
MAIN_DOMAIN = "standard@512"  # the sweeps' size and split


def study_table(dataset: str, reports_dir="reports", sweeps=None) -> pd.DataFrame:
    """Every committed variant of every sweep (``sweep_results.collect_sweep``), pooled
    (:func:`pool_sweeps`): the seeds the null is built from."""
    from motion_transition.study.sweep_results import collect_sweep

    sweeps = list(COMPARED) if sweeps is None else sweeps
    tables = {sweep: collect_sweep(sweep, dataset, reports_dir) for sweep in sweeps}
    return pool_sweeps({sweep: table for sweep, table in tables.items() if not table.empty})


def sweep_figures(pooled: pd.DataFrame, sweep: str) -> list[tuple]:
    """The figures of ``sweep``'s family (:data:`COMPARED`), each measurement once."""
    own = pooled[pooled["group"].str.startswith(f"{sweep}:")]
    return figures_of(own, COMPARED[sweep])


def replication_seeds_of(pooled: pd.DataFrame, group: str) -> list[str] | None:
    """The variants that replicate a lead: a group whose seed 0 carries its bare name (the run
    that suggested it, chosen among the sweep's one-seed variants) and whose other seeds were
    trained to confirm it. None for a group planned with seeds from the start."""
    variants = list(dict.fromkeys(pooled.loc[pooled["group"] == group, "variant"]))
    if group in variants and len(variants) > 1:
        return [v for v in variants if v != group]
    return None


def judge_sweep(pooled: pd.DataFrame, sweep: str, groups, reference: str = "paper", null: NullModel | None = None,
                draws: int = 20000, alpha: float = 0.05) -> pd.DataFrame:
    """Each of ``groups`` (names within ``sweep``) against ``reference``, judged by the rule on
    the sweep's family of figures with the null of the reference's domain; one long table with
    ``group`` and ``reference`` columns (bare names) and ``domain``."""
    figures = sweep_figures(pooled, sweep)
    reference_id = f"{sweep}:{reference}"
    where = domains(pooled)
    if reference_id not in where:
        raise ValueError(f"no run of `{reference}` among the results")
    parts, nulls = [], {}
    for group in groups:
        group_id = f"{sweep}:{group}"
        if group_id not in set(pooled["group"]):
            continue
        # A comparison within one domain uses its null; one across two (LSTM 256 against the
        # paper's size) the seeds of both.
        domain = " + ".join(sorted({where[reference_id], where[group_id]}))
        if null is None and domain not in nulls:
            nulls[domain] = fit_null(pooled, figures, domain=set(domain.split(" + ")), draws=draws)
        group_null = null or nulls[domain]
        judged = judge(pooled, group_id, reference_id, group_null, figures,
                       replication_seeds=replication_seeds_of(pooled, group_id), alpha=alpha)
        parts.append(judged.assign(group=group, reference=reference, domain=domain,
                                   null_degrees_of_freedom=group_null.degrees_of_freedom))
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()


def describe_sweep(judged: pd.DataFrame) -> str:
    """Markdown: one sentence per comparison (:func:`describe`), and a line on the null."""
    if judged.empty:
        return "No comparison among the results yet."
    lines = [describe(rows, group, rows["reference"].iloc[0]) for group, rows in judged.groupby("group", sort=False)]
    nulls = judged.drop_duplicates("domain")
    made_of = "; ".join(f"`{r['domain']}`, {int(r['null_degrees_of_freedom'])} degrees of freedom"
                        for _, r in nulls.iterrows())
    lines.append(f"\n*The rule*: a figure is beyond the null when its |t| exceeds the family-wise threshold over "
                 f"the {judged.groupby('group').size().iloc[0]} figures (5 % per comparison); the null ({made_of}) "
                 f"is the seed-to-seed variation of the study's configurations trained with several seeds, and each "
                 f"side's own seeds moderate it (configurations do not all vary alike). A finding needs two "
                 f"seeds or more on each side; one seed gives a lead.")
    return "\n".join(lines)


def plot_forest(judged: pd.DataFrame, groups=None, ncols: int = 3, title: str = ""):
    """A forest plot per comparison (a group and its reference): each figure's difference in null
    standard deviations, with its family-wise 95 % interval and, shaded behind it, the band its
    difference must leave to be beyond the null (an interval clear of zero is); findings filled,
    leads hollow, the rest grey. Returns the figure."""
    import matplotlib.pyplot as plt

    pairs = list(dict.fromkeys(zip(judged["group"], judged["reference"])))
    if groups is not None:
        pairs = [p for p in pairs if p[0] in set(groups)]
    if not pairs:
        fig, ax = plt.subplots(figsize=(6, 1.5))
        ax.text(0.5, 0.5, "no comparison yet", ha="center", va="center")
        ax.axis("off")
        return fig
    ncols = min(ncols, len(pairs))
    nrows = math.ceil(len(pairs) / ncols)
    first = judged[judged["group"] == pairs[0][0]]
    height = 0.24 * len(first) + 1.2
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.6 * ncols, height * nrows), sharey=True, squeeze=False)
    colours = {FINDING: "#c0392b", LEAD: "#e67e22", NOTHING: "#7f8c8d"}
    for ax, (group, reference) in zip(axes.flat, pairs):
        rows = judged[(judged["group"] == group) & (judged["reference"] == reference)].reset_index(drop=True)
        y = np.arange(len(rows))[::-1]
        # Each figure's own band: its standard error differs with its sides' moderated variances.
        ax.barh(y, 2 * rows["half_width"], left=-rows["half_width"], height=0.7, color="#ecf0f1", zorder=0)
        ax.axvline(0, color="#2c3e50", lw=0.8)
        for k, r in rows.iterrows():
            colour = colours[r["strength"]]
            ax.errorbar(r["effect"], y[k], xerr=r["half_width"], fmt="o", color=colour, ecolor=colour, elinewidth=1.2,
                        capsize=2, markersize=5, markerfacecolor=colour if r["strength"] == FINDING else "white")
        ax.set_yticks(y)
        ax.set_yticklabels(rows["figure"], fontsize=8)
        n_a, n_b = int(rows["n_seeds"].iloc[0]), int(rows["reference_seeds"].iloc[0])
        ax.set_title(f"{group} ({n_a}) vs {reference} ({n_b}): {strongest(rows)}", fontsize=9)
        ax.set_xlabel("difference / null SD (shaded: within the threshold)", fontsize=8)
        ax.grid(axis="x", alpha=0.3)
    for ax in list(axes.flat)[len(pairs):]:
        ax.axis("off")
    from matplotlib.lines import Line2D

    keys = [Line2D([], [], marker="o", linestyle="", color=colours[s], markerfacecolor=colours[s] if s == FINDING else "white",
                   label=s) for s in (FINDING, LEAD, NOTHING)]
    fig.legend(handles=keys, loc="lower center", ncol=3, fontsize=8, frameon=False)
    top = 1 - (0.35 / fig.get_figheight() if title else 0)  # the title above the panels' own
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0.3 / fig.get_figheight(), 1, top))
    return fig


def study_rates(pooled: pd.DataFrame, draws: int = 20000) -> dict:
    """The rule's measured false-positive rates for each sweep's family of figures, in each
    domain that has null comparisons to measure them on, with the null's make-up and the
    thresholds at the seed counts the study uses."""
    out = {"rule": "max-statistic over a comparison's figures; each side studentised by its seed variance "
                   "moderated toward the pooled within-configuration one (empirical Bayes, prior degrees of "
                   "freedom per metric, at most max_prior_dof); thresholds by simulating that model",
           "max_prior_dof": MAX_PRIOR_DOF,
           "alpha": 0.05, "families": {}}
    where = domains(pooled)
    for sweep in COMPARED:
        if not pooled["group"].str.startswith(f"{sweep}:").any():
            continue
        figures = sweep_figures(pooled, sweep)
        family = {}
        for domain in sorted(set(where.values())):
            null_domain = {domain}
            try:
                null = fit_null(pooled, figures, domain=null_domain, draws=draws)
                if len(null.groups) < 2 and domain != MAIN_DOMAIN:
                    # One configuration at this size: its comparisons are across sizes, judged
                    # with the paper's size pooled in (as judge_sweep does).
                    null_domain = {domain, MAIN_DOMAIN}
                    null = fit_null(pooled, figures, domain=null_domain, draws=draws)
            except ValueError:
                continue
            rates = false_positive_rates(pooled, figures, domain=domain, draws=draws, null_domain=null_domain)
            family_threshold, _ = null.thresholds(1, 3)
            family[domain] = {"null_domains": sorted(null_domain), "null_groups": null.groups,
                              "degrees_of_freedom": null.degrees_of_freedom,
                              # null: the configurations vary alike on that metric (an infinite prior)
                              "prior_dof": {f[1]: (round(float(d), 2) if np.isfinite(d) else None)
                                            for f, d in zip(null.figures, null.prior_dof)},
                              "figures": len(null.figures), "family_threshold_abs_t": round(family_threshold, 3),
                              **{k: v for k, v in rates.items() if k not in ("figures", "domain", "alpha", "draws")}}
        out["families"][sweep] = family
        out.setdefault("overall", {})[sweep] = _overall(family)
    return out


def _overall(family: dict) -> dict:
    """A family's rates over all its domains together: every null comparison the study has for
    those figures, whatever split or size it ran at."""
    from motion_transition.study.effect_rule import clopper_pearson

    out = {}
    for key in ("per_comparison", "per_comparison_two_seeds", "per_figure"):
        flagged = sum(d[key]["flagged"] for d in family.values())
        total = sum(d[key]["of"] for d in family.values())
        low, high = clopper_pearson(flagged, total)
        out[key] = {"rate": flagged / total if total else None, "flagged": flagged, "of": total, "ci95": [low, high]}
    return out


def write_study_rates(dataset: str, reports_dir="reports", draws: int = 20000) -> Path:
    """Measure :func:`study_rates` on the committed sweeps and write them as JSON beside them
    (``reports/<dataset>/ablations/effect_rule.json``); returns the path."""
    import json

    from motion_transition.util import atomic

    path = Path(reports_dir) / dataset / "ablations" / RATES_FILE
    rates = _no_nan(study_rates(study_table(dataset, reports_dir), draws=draws))
    atomic.write_text(path, json.dumps(rates, indent=1, default=_plain, allow_nan=False) + "\n")
    return path


def _no_nan(value):
    """``value`` with every NaN (a rate of no comparisons, its interval) as None: JSON has no NaN."""
    if isinstance(value, dict):
        return {k: _no_nan(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_no_nan(v) for v in value]
    if isinstance(value, (float, np.floating)) and not math.isfinite(float(value)):
        return None
    return value


def _plain(value):
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating,)):
        return float(value)
    return str(value)


def rates_table(path, sweep: str) -> pd.DataFrame:
    """The measured false-positive rates of ``sweep``'s family (the JSON of
    :func:`write_study_rates`) as a readable table, one row per domain."""
    import json

    rates = json.loads(Path(path).read_text())
    family = rates.get("families", {}).get(sweep, {})
    def rate(entry):
        low, high = entry["ci95"]
        return f"{entry['flagged']} of {entry['of']} ({100 * entry['rate']:.1f} %; 95 % CI {100 * low:.0f}-{100 * high:.0f} %)" \
            if entry["of"] else "none to measure"
    rows = [{"domain": domain, "null configurations": len(d["null_groups"]), "degrees of freedom": d["degrees_of_freedom"],
             "threshold |t| (1 vs 3 seeds)": d["family_threshold_abs_t"],
             "comparisons flagged": rate(d["per_comparison"]),
             "two seeds or more a side": rate(d["per_comparison_two_seeds"]), "figures flagged": rate(d["per_figure"]),
             "figures flagged, single-figure threshold": rate(d["per_figure_single_threshold"]),
             "old rule: comparisons flagged": rate(d["old_rule_per_comparison"]),
             "old rule: figures flagged": rate(d["old_rule_per_figure"])} for domain, d in family.items()]
    overall = rates.get("overall", {}).get(sweep)
    if rows and overall:
        rows.append({"domain": "all domains", "comparisons flagged": rate(overall["per_comparison"]),
                     "two seeds or more a side": rate(overall["per_comparison_two_seeds"]),
                     "figures flagged": rate(overall["per_figure"])})
    # the summary row over all domains holds only what sums over them: no empty cells
    return pd.DataFrame(rows).set_index("domain").astype(object).fillna("–") if rows else pd.DataFrame()


def describe_checks(pooled: pd.DataFrame, sweep: str, check: pd.DataFrame, tag: str, under: str,
                    draws: int = 20000) -> str:
    """Markdown, per group a check ran (``<group>@<tag>``, from ``sweep_effects.scale_check``'s
    table ``check``): how many of its effects point the same way in the sweep and under the
    check, against what a fair coin gives, and the check's own comparison with ``paper@<tag>``
    judged by the rule with the null of the check's domain."""
    if check.empty:
        return f"No check {under} among the results yet."
    lines = []
    for group, rows in check.groupby("group", sort=False):
        same = int(rows["same_direction"].sum())
        line = f"- **{group}**: " + describe_agreement(same, len(rows), under)
        try:
            judged = judge_sweep(pooled, sweep, [f"{group}@{tag}"], reference=f"paper@{tag}", draws=draws)
        except ValueError as no_null:
            line += f". Not judged {under}: {no_null}"
        else:
            if not judged.empty:
                line += ". Judged by the rule " + describe(judged, f"{group}@{tag}", f"paper@{tag}")[2:]
        lines.append(line)
    return "\n".join(lines)


def sweep_section(pooled: pd.DataFrame, sweep: str, groups, reference: str = "paper",
                  draws: int = 20000) -> tuple[pd.DataFrame, str]:
    """What a sweep notebook shows of its comparisons: (the judged table, its Markdown). A
    study that has no configuration with two seeds yet (the tiny budget) is not judged, and the
    text says why."""
    try:
        # Checks (``none@1024``) are compared with the reference at their own size, by describe_checks.
        judged = judge_sweep(pooled, sweep, [g for g in groups if g != reference and "@" not in g],
                             reference=reference, draws=draws)
    except ValueError as no_null:
        return pd.DataFrame(), f"Not judged: {no_null}."
    return judged, describe_sweep(judged)


def rates_section(dataset: str, reports_dir, sweep: str, draws: int = 20000):
    """Measure and write the rule's false-positive rates (:func:`write_study_rates`) and return
    ``sweep``'s as a table, or a sentence saying why there are none yet."""
    try:
        return rates_table(write_study_rates(dataset, reports_dir, draws=draws), sweep)
    except ValueError as no_null:
        return f"Not measured: {no_null}."


def effects_section(pooled: pd.DataFrame, sweep: str, groups, out, heading: str = "", reference: str = "paper",
                    draws: int = 20000, csv_name: str = "effects.csv", title: str = "") -> pd.DataFrame:
    """What a sweep notebook shows of its comparisons, in one call: judged (:func:`sweep_section`)
    and written to ``out/csv_name``; ``heading`` and the sentences shown, then the forest plot
    (when there is anything to draw). Returns the judged table."""
    import matplotlib.pyplot as plt
    from IPython.display import Markdown, display

    judged, text = sweep_section(pooled, sweep, dict.fromkeys(groups), reference=reference, draws=draws)
    judged.to_csv(Path(out) / csv_name, index=False)
    display(Markdown(f"{heading}\n\n{text}" if heading else text))
    if not judged.empty:
        plot_forest(judged, title=title)
        plt.show()
    return judged


def readme_claims(dataset: str, reports_dir="reports") -> str:
    """The README's list of what the sweeps claim, from the committed artifacts alone (the
    ``effects*.csv`` notebooks 04, 05, 07 and 08 wrote, and ``effect_rule.json``): per comparison its
    strength, seed counts and the figures behind it; a test keeps the README equal to it."""
    import json

    root = Path(reports_dir) / dataset
    lines = []
    rates = json.loads((root / "ablations" / RATES_FILE).read_text())
    for sweep, folder, files in EFFECT_SOURCES:
        for name in files:
            path = root / folder / name
            if not path.is_file():
                continue
            judged = pd.read_csv(path, keep_default_na=False, na_values=[""])
            if judged.empty:
                continue
            lines.append(f"`{sweep}` (`{folder[:-5]}`):")
            for (group, reference), rows in judged.groupby(["group", "reference"], sort=False):
                lines.append(describe(rows, group, reference))
            lines.append("")
    overall = rates.get("overall", {})
    if overall:
        parts = []
        for sweep, entry in overall.items():
            c = entry["per_comparison"]
            if c["of"]:
                parts.append(f"{sweep} {c['flagged']} of {c['of']} ({100 * c['rate']:.0f} %, 95 % CI up to "
                             f"{100 * c['ci95'][1]:.0f} %)")
        two = [f"{sweep} {e['per_comparison_two_seeds']['flagged']} of {e['per_comparison_two_seeds']['of']}"
               for sweep, e in overall.items() if e.get("per_comparison_two_seeds", {}).get("of")]
        lines.append("Measured on null comparisons (seeds of a configuration against its other seeds, the null "
                     "refitted without them), the rule flagged, per family of figures: " + "; ".join(parts) + "."
                     + (" Of those with two seeds or more on each side, the only ones that can give a finding: "
                        + "; ".join(two) + "." if two else ""))
    return "\n".join(lines).strip() + "\n"


def sweep_card(judged: pd.DataFrame, question: str, budget: str, rates_path=None, family: str = "") -> dict:
    """The result card of a sweep notebook: each comparison's strength with its seeds, the
    findings first, and the rule's measured false-positive rate for the sweep's family."""
    from motion_transition.study.cards import card

    if judged.empty:
        return card(question, "Not judged yet: no configuration has two or more seeds.", budget=budget)
    by_strength = {FINDING: [], LEAD: [], NOTHING: []}
    for group, rows in judged.groupby("group", sort=False):
        n_a, n_b = int(rows["n_seeds"].iloc[0]), int(rows["reference_seeds"].iloc[0])
        by_strength[strongest(rows)].append(f"{group} ({n_a} vs {n_b} seeds)")
    reference = judged["reference"].iloc[0]
    answer = (f"Against {reference}: " + (f"{len(by_strength[FINDING])} finding(s) — "
              + ", ".join(by_strength[FINDING]) if by_strength[FINDING] else "no finding")
              + f"; {len(by_strength[LEAD])} lead(s); {len(by_strength[NOTHING])} with nothing measurable.")
    figures = [(strength, ", ".join(groups)) for strength, groups in by_strength.items() if groups]
    if rates_path is not None and Path(rates_path).is_file():
        import json

        overall = json.loads(Path(rates_path).read_text()).get("overall", {}).get(family)
        if overall and overall["per_comparison"]["of"]:
            c = overall["per_comparison"]
            figures.append(("the rule's false-positive rate (measured)",
                            f"{c['flagged']} of {c['of']} null comparisons ({100 * c['rate']:.0f} %, 95 % CI up to "
                            f"{100 * c['ci95'][1]:.0f} %)"))
    return card(question, answer, figures, budget=budget)
