"""The study's effect rule: when a difference between two settings is an effect, and how strong
a claim it supports, with a false-positive rate measured on comparisons where nothing differs.

The old rule counted a difference when it exceeded the larger seed range of the two groups.
Under pure noise that fires on about a quarter of the figures for one seed against three, so a
one-seed variant compared on 25 figures showed about six "effects" from noise alone. This rule
instead:

1. **Builds the null from the study's own seeds.** Every group that ran one configuration under
   several seeds gives residual vectors (each seed's figures minus its group's mean, scaled by
   ``sqrt(n / (n - 1))`` so that they have the seed-to-seed variance). A figure's *null scale*
   is the pooled within-group standard deviation. Identical runs (a variant copied into another
   sweep) count once. The held-out-content split is its own domain: other windows, another
   variance.
2. **Studentises a difference by the seed counts:** ``t = (mean_a - mean_b) / (scale *
   sqrt(1/n_a + 1/n_b))``.
3. **Corrects for the family of figures a comparison reports** with a max-statistic
   resampling (Westfall & Young's single step): the threshold is the 95th percentile of
   ``max_f |t_f|`` over many null comparisons of ``n_a`` against ``n_b`` residual vectors drawn
   from the pool, which keeps the correlation between figures (foot skate at 15 and 30 frames
   move together). A figure whose ``|t|`` exceeds it is beyond the null with a family-wise
   error of at most 5 %.

Strength, per figure and per comparison (its strongest figure):

- **finding**: beyond the family-wise threshold, with at least two seeds on each side; where
  the variant's seed 0 was the run that suggested the effect (its later seeds replicate it),
  the replication seeds alone must point the same way beyond the single-figure threshold.
- **lead**: beyond the family-wise threshold from one seed, or beyond the single-figure 5 %
  threshold only (worth more seeds, not a claim).
- **nothing measurable**: neither.

:func:`false_positive_rates` measures the rule on null comparisons it was not fitted on (one
seed of a configuration against its other seeds, the null refitted without that group).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

FIGURE_KEYS = ["section", "metric", "length", "condition"]
FINDING, LEAD, NOTHING = "finding", "lead", "nothing measurable"
STRENGTH_ORDER = {FINDING: 2, LEAD: 1, NOTHING: 0}
# The smallest step a figure can take: an integer median (frames late) whose seeds agree has
# no spread, and a null scale of zero would make any difference infinitely significant. The
# scale is floored at the standard deviation of rounding to that step, step / sqrt(12).
QUANTUM = {"frames_late": 1.0}
HELDOUT_TAG = "@heldout"


METRIC_NAMES = {"L2P": "L2P", "NPSS": "NPSS", "foot_skate": "foot skate", "last_frame_to_target_cm": "end to target",
                "frames_late": "frames late", "arrival_cm": "arrival"}


def _condition(condition) -> str:
    """``"0.666667x"`` as ``"0.67×"``: a factor read at a glance."""
    text = str(condition)
    if text.endswith("x"):
        try:
            return f"{float(text[:-1]):.3g}×"
        except ValueError:
            pass
    return text


def figure_name(key) -> str:
    """One figure in a sentence: ``L2P@30`` (the benchmark), ``foot skate, target 2×`` (the far
    targets), ``frames late, 5 frames (6×)`` (a changed duration: 30 frames of motion in 5)."""
    section, metric, length, condition = key
    def given(value):
        return value is not None and bool(pd.notna(value)) and value != ""
    name = METRIC_NAMES.get(metric, str(metric))
    if section == "benchmark" or not (given(length) or given(condition)):
        return f"{name}@{int(length)}" if given(length) else name
    if section == "far_targets":
        return f"{name}, target {_condition(condition)}"
    if section == "changed_duration" and given(length):
        return f"{name}, {int(length)} frames" + (f" ({_condition(condition)})" if given(condition) else "")
    return f"{name}, {section} {condition or length}"


def _key(figure) -> tuple:
    """A figure's key with a missing length or condition spelled ``""``, as the tables spell it."""
    return tuple("" if (v is None or (not isinstance(v, str) and bool(pd.isna(v)))) else v for v in figure)


def _wide(table: pd.DataFrame, figures=None, method: str = "model") -> pd.DataFrame:
    """One row per run (variant), one column per figure, from the sweeps' long table."""
    sub = table[table["method"] == method].copy()
    for key in ("length", "condition"):
        sub[key] = sub[key].astype(object).where(sub[key].notna(), "")
    wide = sub.pivot_table(index=["group", "variant"], columns=FIGURE_KEYS, values="value", aggfunc="first")
    if figures is not None:
        wanted = [_key(f) for f in figures if _key(f) in wide.columns]
        wide = wide[wanted]
    return wide


def figures_of(table: pd.DataFrame, compared, method: str = "model") -> list[tuple]:
    """The figures ``(section, metric, length, condition)`` that ``compared`` (pairs of a section
    and its metrics, as notebooks 04, 05 and 07 list them) names, each measurement once (the
    robustness sections' unchanged case repeats the benchmark's 30 frames and is dropped)."""
    from motion_transition.study.sweep_effects import drop_repeated_measurements

    kept = drop_repeated_measurements(table[table["method"] == method], compared)
    kept = kept.copy()
    for key in ("length", "condition"):
        kept[key] = kept[key].astype(object).where(kept[key].notna(), "")
    return list(dict.fromkeys(tuple(r) for r in kept[FIGURE_KEYS].itertuples(index=False)))


def domains(table: pd.DataFrame) -> dict:
    """``{group: domain}``: a group's split and sampler size, ``"standard@512"``,
    ``"heldout@512"``, ``"standard@1024"``. Seeds vary differently on other windows and at
    another size, so each domain has its own null."""
    sizes = table[(table["section"] == "size") & (table["metric"] == "lstm_size")].groupby("group")["value"].first()
    out = {}
    for group in table["group"].unique():
        split = "heldout" if str(group).endswith(HELDOUT_TAG) else "standard"
        size = sizes.get(group)
        out[group] = f"{split}@{int(size)}" if size == size and size is not None else split
    return out


@dataclass
class NullModel:
    """The seed-to-seed variation of one domain: per-figure scales, their correlation, and how
    many degrees of freedom estimated them.

    The thresholds come from a parametric max-statistic simulation: a null comparison draws
    the two sides' means from a normal with the figures' correlation *and* a new estimate of
    the scales from as many degrees of freedom as the study has, so that a threshold allows for
    the scales being estimated from few seeds (an empirical resampling of so few residuals
    underestimates the tails: one seed outside the pool is more extreme than the pool)."""

    figures: list
    scale: np.ndarray            # (F,) pooled within-configuration standard deviation
    residuals: np.ndarray        # (R, F) residual vectors, one per seed of a multi-seed group
    groups: list                 # the groups that gave residuals
    degrees_of_freedom: int
    correlation_shrinkage: float = 0.3
    draws: int = 20000
    seed: int = 0
    _thresholds: dict = field(default_factory=dict, repr=False)

    def correlation(self, columns=None) -> np.ndarray:
        """The figures' correlation over the residuals, shrunk toward the identity by
        ``correlation_shrinkage`` ([open]: fewer residuals than figures make the raw estimate
        singular)."""
        columns = np.arange(len(self.figures)) if columns is None else np.asarray(columns)
        standardised = self.residuals[:, columns] / self.scale[columns]
        raw = standardised.T @ standardised / len(standardised)
        d = np.sqrt(np.clip(np.diag(raw), 1e-12, None))
        raw = raw / d[:, None] / d[None, :]
        shrink = self.correlation_shrinkage
        return (1 - shrink) * raw + shrink * np.eye(len(columns))

    def null_statistics(self, n_a: int, n_b: int, columns=None) -> np.ndarray:
        """``(draws, F')`` |t| of simulated null comparisons of ``n_a`` seeds against ``n_b``, the
        scales re-estimated in each draw from :attr:`degrees_of_freedom` residuals."""
        columns = np.arange(len(self.figures)) if columns is None else np.asarray(columns)
        factor = np.linalg.cholesky(self.correlation(columns))
        rng = np.random.default_rng(self.seed)
        out = np.empty((self.draws, len(columns)))
        chunk = 2000
        for start in range(0, self.draws, chunk):
            n = min(chunk, self.draws - start)
            pool = rng.standard_normal((n, self.degrees_of_freedom, len(columns))) @ factor.T
            scale_hat = np.sqrt((pool ** 2).mean(1))
            difference = rng.standard_normal((n, len(columns))) @ factor.T   # (mean_a - mean_b) / (σ √(1/n_a + 1/n_b))
            out[start:start + n] = np.abs(difference) / scale_hat
        return out

    def thresholds(self, n_a: int, n_b: int, columns=None, alpha: float = 0.05) -> tuple[float, np.ndarray]:
        """(the family-wise threshold on max |t| over the figures ``columns``, each figure's own
        single-figure threshold), both at level ``alpha``. The statistic is studentised, so
        the thresholds depend on the seed counts only through the degrees of freedom."""
        key = (None if columns is None else tuple(columns), alpha)
        if key not in self._thresholds:
            stats = self.null_statistics(n_a, n_b, columns)
            self._thresholds[key] = (float(np.quantile(stats.max(axis=1), 1 - alpha)),
                                     np.quantile(stats, 1 - alpha, axis=0))
        return self._thresholds[key]


def _distinct_runs(wide: pd.DataFrame) -> pd.DataFrame:
    """Drop runs whose every figure equals another run's: a variant copied into another sweep is
    one training, one draw of the noise."""
    rounded = wide.round(10)
    groups = wide.index.get_level_values("group")
    first_group = {}
    keep = []
    for group, values in zip(groups, map(tuple, rounded.to_numpy())):
        owner = first_group.setdefault(values, group)
        keep.append(owner == group)  # equal values within one group are two seeds that agree
    return wide[np.asarray(keep, bool)]


def fit_null(table: pd.DataFrame, figures, domain: str = "standard@512", exclude=(), draws: int = 20000,
             seed: int = 0, correlation_shrinkage: float = 0.3) -> NullModel:
    """The null of ``domain`` (:func:`domains`; a set of them pools their seeds, for a
    comparison across two) from every group of ``table`` (the long table
    of one or more sweeps, ``group`` naming one configuration) with two or more distinct seeds,
    less the groups in ``exclude``. Groups of different sweeps that share a name are different
    configurations: give each sweep's rows a distinct group (:func:`pool_sweeps` does)."""
    where = domains(table)
    wanted = {domain} if isinstance(domain, str) else set(domain)
    wide = _wide(table, figures)
    wide = wide[[where.get(g) in wanted and g not in set(exclude) for g in wide.index.get_level_values("group")]]
    wide = _distinct_runs(wide.dropna(axis=0, how="any"))
    residuals, groups, dof, squares = [], [], 0, 0.0
    for group, rows in wide.groupby(level="group", sort=False):
        n = len(rows)
        if n < 2:
            continue
        deviations = rows.to_numpy(float) - rows.to_numpy(float).mean(0)
        residuals.append(deviations * math.sqrt(n / (n - 1)))
        squares = squares + (deviations ** 2).sum(0)
        groups.append(group)
        dof += n - 1
    if not residuals:
        raise ValueError(f"no configuration of {' + '.join(sorted(wanted))} has two or more seeds yet: the null "
                         f"cannot be built")
    pool = np.concatenate(residuals)
    scale = np.sqrt(squares / dof)  # the pooled variance: squared deviations over degrees of freedom
    floors = np.array([QUANTUM.get(f[1], 0.0) / math.sqrt(12) for f in wide.columns])
    scale = np.maximum(scale, np.maximum(floors, 1e-12))
    return NullModel(list(wide.columns), scale, pool, groups, dof, correlation_shrinkage, draws=draws, seed=seed)


def pool_sweeps(tables: dict) -> pd.DataFrame:
    """The long tables of several sweeps (``{sweep: table}``) in one, each group renamed
    ``<sweep>:<group>`` so that like-named groups of two sweeps (each has a ``none``) stay
    apart; runs copied between sweeps are recognised by their values (:func:`fit_null`)."""
    parts = []
    for sweep, table in tables.items():
        part = table.copy()
        part["group"] = sweep + ":" + part["group"].astype(str)
        part["variant"] = sweep + ":" + part["variant"].astype(str)
        parts.append(part)
    return pd.concat(parts, ignore_index=True)


def _group_values(wide: pd.DataFrame, group: str, variants=None) -> np.ndarray:
    rows = wide.xs(group, level="group") if group in wide.index.get_level_values("group") else wide.iloc[:0]
    if variants is not None:
        rows = rows[rows.index.isin(list(variants))]
    return rows.to_numpy(float)


def judge(table: pd.DataFrame, group: str, reference: str, null: NullModel, figures=None,
          replication_seeds=None, alpha: float = 0.05) -> pd.DataFrame:
    """Each figure of ``group`` against ``reference``, judged by the rule.

    Columns: ``figure`` (its name), the figure's keys, ``mean``, ``reference_mean``,
    ``difference``, ``null_scale``, ``effect`` (the difference in null scales), ``t``,
    ``half_width`` (the family-wise interval's half-width on ``effect``),
    ``family_threshold`` and ``single_threshold`` (on |t|), ``n_seeds``, ``reference_seeds``,
    ``beyond_family``, ``beyond_single``, ``replicated`` (None when not asked), ``strength``.
    ``replication_seeds``: the variants of ``group`` that replicate the one that suggested the
    effect (its seeds 1, 2, ...); a finding then needs them to agree.
    """
    figures = list(null.figures if figures is None else [_key(f) for f in figures if _key(f) in null.figures])
    columns = [null.figures.index(f) for f in figures]
    wide = _wide(table, figures)
    a, b = _group_values(wide, group), _group_values(wide, reference)
    n_a, n_b = len(a), len(b)
    if n_a == 0 or n_b == 0:
        raise ValueError(f"no runs of {group if n_a == 0 else reference} among the results")
    family, single = null.thresholds(n_a, n_b, columns, alpha)
    scale = null.scale[columns]
    difference = a.mean(0) - b.mean(0)
    standard_error = scale * math.sqrt(1.0 / n_a + 1.0 / n_b)
    t = difference / standard_error
    replicated = None
    if replication_seeds:
        r = _group_values(wide, group, replication_seeds)
        if len(r):
            _, single_r = null.thresholds(len(r), n_b, columns, alpha)
            t_r = (r.mean(0) - b.mean(0)) / (scale * math.sqrt(1.0 / len(r) + 1.0 / n_b))
            replicated = (np.sign(t_r) == np.sign(t)) & (np.abs(t_r) > single_r)
    rows = []
    for k, figure in enumerate(figures):
        beyond_family = bool(abs(t[k]) > family)
        beyond_single = bool(abs(t[k]) > single[k])
        confirmed = None if replicated is None else bool(replicated[k])
        if beyond_family and n_a >= 2 and n_b >= 2 and confirmed is not False:
            strength = FINDING
        elif beyond_family or beyond_single:
            strength = LEAD
        else:
            strength = NOTHING
        rows.append({"figure": figure_name(figure), **dict(zip(FIGURE_KEYS, figure)), "mean": a[:, k].mean(),
                     "reference_mean": b[:, k].mean(), "difference": difference[k], "null_scale": scale[k],
                     "effect": difference[k] / scale[k], "t": t[k],
                     "half_width": family * math.sqrt(1.0 / n_a + 1.0 / n_b), "family_threshold": family,
                     "single_threshold": single[k], "n_seeds": n_a, "reference_seeds": n_b,
                     "beyond_family": beyond_family, "beyond_single": beyond_single, "replicated": confirmed,
                     "strength": strength})
    return pd.DataFrame(rows)


def strongest(judged: pd.DataFrame) -> str:
    """The comparison's strength: that of its strongest figure."""
    if judged.empty:
        return NOTHING
    return max(judged["strength"], key=STRENGTH_ORDER.get)


def _seeds(n: int) -> str:
    return f"{n} seed" + ("" if n == 1 else "s")


def describe(judged: pd.DataFrame, group: str, reference: str) -> str:
    """One Markdown sentence: the comparison's strength, its seed counts, and each figure that
    is a finding or a lead with its difference and its size in null scales."""
    n_a, n_b = int(judged["n_seeds"].iloc[0]), int(judged["reference_seeds"].iloc[0])
    verdict = strongest(judged)
    head = f"- **{group}** ({_seeds(n_a)}) vs `{reference}` ({_seeds(n_b)}): **{verdict}**"
    def label(r):
        return f"{r['figure']} {r['difference']:+.3g} ({r['effect']:+.1f} null SD)"
    parts = []
    for strength in (FINDING, LEAD):
        rows = judged[judged["strength"] == strength]
        if len(rows):
            parts.append(f"{strength}{'s' if len(rows) > 1 else ''}: " + "; ".join(label(r) for _, r in rows.iterrows()))
    rest = int((judged["strength"] == NOTHING).sum())
    tail = f"; {rest} of {len(judged)} figures within the null" if rest else ""
    note = ""
    if verdict == LEAD and n_a == 1 and judged["beyond_family"].any():
        note = " (beyond the family-wise threshold, but from one seed: a lead until replicated)"
    failed = judged[judged["replicated"] == False]  # noqa: E712 (None: not asked)
    if len(failed) and judged["beyond_family"].any():
        note += (" (not confirmed on the replication seeds: "
                 + ", ".join(failed[failed["beyond_family"]]["figure"]) + ")") if failed["beyond_family"].any() else ""
    body = (" — " + ". ".join(parts)) if parts else ""
    return head + body + tail + note + "."


def agreement_with_chance(same: int, total: int) -> dict:
    """How ``same`` of ``total`` effects pointing the same way under two conditions (two sizes)
    compares with chance (each way equally likely when the two are unrelated): the expected
    count, the central 95 % range of a Binomial(total, 1/2), and the one-sided p-value of at
    least ``same``."""
    from math import comb

    probabilities = np.array([comb(total, k) for k in range(total + 1)], float) / 2.0 ** total
    cumulative = np.cumsum(probabilities)
    low = int(np.searchsorted(cumulative, 0.025))
    high = int(np.searchsorted(cumulative, 0.975))
    return {"same": same, "total": total, "expected": total / 2, "chance_range": (low, high),
            "p_value": float(probabilities[same:].sum())}


def describe_agreement(same: int, total: int, what: str = "at both sizes") -> str:
    chance = agreement_with_chance(same, total)
    low, high = chance["chance_range"]
    verdict = "more than chance gives" if chance["p_value"] < 0.05 else "what chance gives"
    return (f"{same} of {total} effects point the same way {what}: {verdict} (chance: {chance['expected']:g}, "
            f"95 % of chance draws between {low} and {high}; one-sided p = {chance['p_value']:.2g})")


# --------------------------------------------------------------------------- measuring the rule


def null_comparisons(table: pd.DataFrame, figures, domain: str = "standard@512"):
    """Every null comparison the study's seeds allow: for each group with two or more distinct
    seeds, each seed against the group's other seeds. Yields ``(group, seed_variant,
    other_variants)``."""
    where = domains(table)
    wide = _distinct_runs(_wide(table, figures).dropna(axis=0, how="any"))
    for group, rows in wide.groupby(level="group", sort=False):
        if where.get(group) != domain or len(rows) < 2:
            continue
        variants = list(rows.index.get_level_values("variant"))
        for held in variants:
            yield group, held, [v for v in variants if v != held]


def false_positive_rates(table: pd.DataFrame, figures, domain: str = "standard@512", alpha: float = 0.05,
                         draws: int = 20000) -> dict:
    """The rule's false-positive rates on null comparisons it was not fitted on: each seed of a
    configuration against that configuration's other seeds, the null refitted without the
    configuration. Per comparison (any figure beyond the family-wise threshold), per figure,
    and for the single-figure threshold; beside them, the old rule's (a difference beyond the
    larger seed range) on the same comparisons. With 95 % Clopper-Pearson intervals, since the
    comparisons are few."""
    wide = _distinct_runs(_wide(table, figures).dropna(axis=0, how="any"))
    counts = {"comparisons": 0, "comparisons_flagged": 0, "figure_tests": 0, "figures_flagged": 0,
              "figures_flagged_single": 0, "old_rule_comparisons_flagged": 0, "old_rule_figures_flagged": 0}
    per_group = []
    for group, held, others in null_comparisons(table, figures, domain):
        try:
            null = fit_null(table, figures, domain, exclude=[group], draws=draws)
        except ValueError:
            continue
        columns = [null.figures.index(_key(f)) for f in figures if _key(f) in null.figures]
        rows = wide.xs(group, level="group")
        a = rows.loc[[held]].to_numpy(float)[:, columns]
        b = rows.loc[others].to_numpy(float)[:, columns]
        family, single = null.thresholds(len(a), len(b), columns, alpha)
        t = (a.mean(0) - b.mean(0)) / (null.scale[columns] * math.sqrt(1 / len(a) + 1 / len(b)))
        flagged = np.abs(t) > family
        old = np.abs(a.mean(0) - b.mean(0)) > np.maximum(np.ptp(a, 0), np.ptp(b, 0))
        counts["comparisons"] += 1
        counts["comparisons_flagged"] += int(flagged.any())
        counts["figure_tests"] += len(columns)
        counts["figures_flagged"] += int(flagged.sum())
        counts["figures_flagged_single"] += int((np.abs(t) > single).sum())
        counts["old_rule_comparisons_flagged"] += int(old.any())
        counts["old_rule_figures_flagged"] += int(old.sum())
        per_group.append({"group": group, "held_out_seed": held, "against": len(b), "figures": len(columns),
                          "max_abs_t": float(np.abs(t).max()), "family_threshold": family,
                          "flagged": int(flagged.sum()), "old_rule_flagged": int(old.sum())})
    def rate(flagged, total):
        low, high = clopper_pearson(flagged, total)
        return {"rate": flagged / total if total else None, "flagged": flagged, "of": total, "ci95": [low, high]}
    return {
        "domain": domain, "alpha": alpha, "draws": draws, "figures": [figure_name(f) for f in figures],
        "per_comparison": rate(counts["comparisons_flagged"], counts["comparisons"]),
        "per_figure": rate(counts["figures_flagged"], counts["figure_tests"]),
        "per_figure_single_threshold": rate(counts["figures_flagged_single"], counts["figure_tests"]),
        "old_rule_per_comparison": rate(counts["old_rule_comparisons_flagged"], counts["comparisons"]),
        "old_rule_per_figure": rate(counts["old_rule_figures_flagged"], counts["figure_tests"]),
        "comparisons": per_group,
    }


def clopper_pearson(flagged: int, total: int, level: float = 0.95) -> tuple[float, float]:
    """The exact binomial interval of a rate ``flagged / total``."""
    if total == 0:
        return (float("nan"), float("nan"))
    from scipy.stats import beta

    tail = (1 - level) / 2
    low = 0.0 if flagged == 0 else float(beta.ppf(tail, flagged, total - flagged + 1))
    high = 1.0 if flagged == total else float(beta.ppf(1 - tail, flagged + 1, total - flagged))
    return (low, high)
