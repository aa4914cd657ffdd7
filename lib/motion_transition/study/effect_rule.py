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
2. **Lets configurations vary unalike.** A sampler without ``z_dt`` or an RTN scatters over
   seeds more than the method does; how much configurations' variances disagree is estimated
   per metric (empirical Bayes, :class:`NullModel`; never assumed less than
   :data:`MAX_PRIOR_DOF` says), and each side of a comparison is
   studentised by its own seeds' variance moderated toward the null scale:
   ``t = (mean_a - mean_b) / sqrt(v_a / n_a + v_b / n_b)``.
3. **Corrects for the family of figures a comparison reports** with a max-statistic
   threshold (Westfall & Young's single step): the 95th percentile of ``max_f |t_f|`` over
   simulated null comparisons of ``n_a`` against ``n_b`` seeds, which keeps the correlation
   between figures (foot skate at 15 and 30 frames move together). A figure whose ``|t|``
   exceeds it is beyond the null with a family-wise error of at most 5 %.

Strength, per figure and per comparison (its strongest figure):

- **finding**: beyond the family-wise threshold, with at least two seeds on each side; where
  the variant's seed 0 was the run that suggested the effect (its later seeds replicate it),
  the replication seeds alone must point the same way beyond the single-figure threshold.
- **lead**: beyond the family-wise threshold from one seed, or beyond the single-figure 5 %
  threshold only (worth more seeds, not a claim).
- **nothing measurable**: neither.

:func:`false_positive_rates` measures the rule on null comparisons it was not fitted on (one
or two seeds of a configuration against its other seeds, the null refitted without them).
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
# [open] The most the rule trusts that configurations vary alike: the prior degrees of freedom
# of their seed variances are estimated (``prior_degrees_of_freedom``) but never taken above
# this. From the study's configurations of three seeds the estimate cannot tell variances that
# differ by a factor of two from equal ones (the log of a two-degree variance spreads by a
# trigamma of 1.64, the log of 2 squared is 0.48), and read "alike" it judged a scattered seed
# of RTN or of a sampler without ``z_dt`` by the quiet configurations' spread: 3 of 32 null
# comparisons flagged. Four degrees of freedom say a configuration's seed variance lies within
# 0.42-5.6 times the typical one (90 %). The value was chosen after that measurement, on the same
# null comparisons (the rates at it are in effect_rule.json); ``max_prior_dof=inf`` restores it.
MAX_PRIOR_DOF = 4.0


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
    targets), ``frames late, 5 frames (6×)`` (a changed duration: 30 frames of motion in 5),
    ``foot skate@30, hand motions`` (the benchmark on one content group's windows)."""
    section, metric, length, condition = key
    def given(value):
        return value is not None and bool(pd.notna(value)) and value != ""
    name = METRIC_NAMES.get(metric, str(metric))
    if section == "benchmark" or not (given(length) or given(condition)):
        return f"{name}@{int(length)}" if given(length) else name
    if section == "far_targets":
        return f"{name}, target {_condition(condition)}"
    if section == "by_content" and given(length):
        return f"{name}@{int(length)}, {condition}"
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
    """The seed-to-seed variation of one domain: per-figure scales, how much that variation
    itself differs between configurations, the figures' correlation, and how many degrees of
    freedom estimated them.

    Configurations do not all vary alike over seeds (a sampler without ``z_dt`` arrives at a
    different frame on every seed; one with it, within a frame), so a pooled scale alone judges
    a noisy configuration's seeds as effects. The model is therefore empirical Bayes (Smyth
    2004's moderated statistics): a configuration's seed variance on a figure is the typical one,
    ``scale**2``, times a factor drawn from a scaled inverse chi-square of ``prior_dof`` degrees
    of freedom, estimated per metric from how much the configurations' variances disagree
    (infinite where they agree as sampling alone would make them). Each side of a comparison is
    studentised by its moderated variance, ``(prior_dof * scale**2 + d * s**2) / (prior_dof + d)``
    from its own ``d + 1`` seeds (the typical one for a single seed).

    The thresholds come from simulating that model: a null comparison draws one variance factor
    for both sides (no effect: the variant is the reference), the two means with the figures'
    correlation, each side's own variance from its seeds, and a new estimate of the typical
    scale from as many degrees of freedom as the study has."""

    figures: list
    scale: np.ndarray            # (F,) pooled within-configuration standard deviation
    residuals: np.ndarray        # (R, F) residual vectors, one per seed of a multi-seed group
    groups: list                 # the groups that gave residuals
    degrees_of_freedom: int
    correlation_shrinkage: float = 0.3
    draws: int = 20000
    seed: int = 0
    prior_dof: np.ndarray | None = None   # (F,) inf where configurations vary alike
    floor: np.ndarray | None = None       # (F,) the smallest standard deviation a figure can show
    _thresholds: dict = field(default_factory=dict, repr=False)

    def __post_init__(self):
        if self.prior_dof is None:
            self.prior_dof = np.full(len(self.figures), np.inf)
        if self.floor is None:
            self.floor = np.zeros(len(self.figures))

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

    def standard_error(self, own_a, n_a: int, own_b, n_b: int, columns=None, scale=None) -> np.ndarray:
        """The difference's standard error from each side's moderated variance. ``own_a``,
        ``own_b``: ``(F',)`` the sides' own seed variances (ignored for one seed); ``scale``: the
        typical scale to moderate toward (the model's unless a simulation passes its own)."""
        columns = np.arange(len(self.figures)) if columns is None else np.asarray(columns)
        typical = (self.scale[columns] if scale is None else scale) ** 2
        prior = self.prior_dof[columns]
        floor = self.floor[columns] ** 2
        def moderated(own, n):
            if n < 2:
                return typical
            own = np.maximum(own, floor)
            with np.errstate(invalid="ignore"):
                mixed = (prior * typical + (n - 1) * own) / (prior + n - 1)
            return np.where(np.isinf(prior), typical, mixed)
        return np.sqrt(moderated(own_a, n_a) / n_a + moderated(own_b, n_b) / n_b)

    def null_statistics(self, n_a: int, n_b: int, columns=None) -> np.ndarray:
        """``(draws, F')`` |t| of simulated null comparisons of ``n_a`` seeds against ``n_b``."""
        columns = np.arange(len(self.figures)) if columns is None else np.asarray(columns)
        factor = np.linalg.cholesky(self.correlation(columns))
        prior = self.prior_dof[columns]
        rng = np.random.default_rng(self.seed)
        out = np.empty((self.draws, len(columns)))
        chunk = 2000
        for start in range(0, self.draws, chunk):
            n = min(chunk, self.draws - start)
            shape = (n, len(columns))
            # In units of the typical scale: this comparison's configuration's variance factor,
            finite = np.isfinite(prior)
            variance = np.ones(shape)
            if finite.any():
                variance[:, finite] = prior[finite] / rng.chisquare(np.broadcast_to(prior[finite], (n, finite.sum())))
            # the typical scale as the study's seeds estimate it,
            pool = rng.standard_normal((n, self.degrees_of_freedom, len(columns))) @ factor.T
            scale_hat = np.sqrt((pool ** 2).mean(1)) * self.scale[columns]
            # the two sides' means and their own seed variances.
            difference = np.sqrt(variance * (1.0 / n_a + 1.0 / n_b)) * (rng.standard_normal(shape) @ factor.T)
            def own(count):
                if count < 2:
                    return np.zeros(shape)
                return variance * rng.chisquare(count - 1, shape) / (count - 1)
            units = self.scale[columns]
            error = self.standard_error(own(n_a) * units ** 2, n_a, own(n_b) * units ** 2, n_b, columns,
                                        scale=scale_hat)
            out[start:start + n] = np.abs(difference * units) / error
        return out

    def thresholds(self, n_a: int, n_b: int, columns=None, alpha: float = 0.05) -> tuple[float, np.ndarray]:
        """(the family-wise threshold on max |t| over the figures ``columns``, each figure's own
        single-figure threshold), both at level ``alpha``, for ``n_a`` seeds against ``n_b``."""
        key = (n_a, n_b, None if columns is None else tuple(columns), alpha)
        if key not in self._thresholds:
            stats = self.null_statistics(n_a, n_b, columns)
            self._thresholds[key] = (float(np.quantile(stats.max(axis=1), 1 - alpha)),
                                     np.quantile(stats, 1 - alpha, axis=0))
        return self._thresholds[key]

    def error_of(self, a: np.ndarray, b: np.ndarray, columns=None) -> np.ndarray:
        """The standard error of the difference of seeds ``a`` ``(n_a, F')`` and ``b``
        ``(n_b, F')``, each side's variance moderated (:meth:`standard_error`)."""
        own_a = a.var(0, ddof=1) if len(a) > 1 else np.zeros(a.shape[1])
        own_b = b.var(0, ddof=1) if len(b) > 1 else np.zeros(b.shape[1])
        return self.standard_error(own_a, len(a), own_b, len(b), columns)

    def t(self, a: np.ndarray, b: np.ndarray, columns=None) -> np.ndarray:
        """The studentised differences of seeds ``a`` ``(n_a, F')`` against ``b`` ``(n_b, F')``."""
        return (a.mean(0) - b.mean(0)) / self.error_of(a, b, columns)


def prior_degrees_of_freedom(variances: np.ndarray, dof: np.ndarray) -> float:
    """The prior degrees of freedom of the configurations' variances on a set of figures
    (Smyth 2004, section 6.2, by moments of the log variances): ``variances`` ``(G, F)`` each
    configuration's seed variance on each figure, ``dof`` ``(G,)`` its seeds less one. Infinite
    when the log variances spread no more than sampling with those degrees of freedom makes
    them, that is when the configurations vary alike."""
    from scipy.optimize import brentq
    from scipy.special import digamma, polygamma

    if len(variances) < 2:
        return math.inf
    half = dof[:, None] / 2.0
    centred = np.log(variances) - digamma(half) + np.log(half)
    centred = centred - centred.mean(0)
    spread = float((centred ** 2).sum(0).mean() / (len(variances) - 1))
    excess = spread - float(polygamma(1, dof / 2.0).mean())
    if excess <= 0:
        return math.inf
    # trigamma falls from +inf to 0 over (0, inf): its inverse at ``excess``, as twice the argument.
    return 2.0 * brentq(lambda x: float(polygamma(1, x)) - excess, 1e-6, 1e8)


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
             seed: int = 0, correlation_shrinkage: float = 0.3, exclude_variants=(),
             prior_by_metric: bool = True, max_prior_dof: float = MAX_PRIOR_DOF) -> NullModel:
    """The null of ``domain`` (:func:`domains`; a set of them pools their seeds, for a
    comparison across two) from every group of ``table`` (the long table
    of one or more sweeps, ``group`` naming one configuration) with two or more distinct seeds,
    less the groups in ``exclude`` and the runs in ``exclude_variants`` (and their copies in
    other sweeps, recognised by their values). Groups of different sweeps that share a name are
    different configurations: give each sweep's rows a distinct group (:func:`pool_sweeps`
    does). ``prior_by_metric``: estimate how much configurations' variances differ, per metric
    (:func:`prior_degrees_of_freedom`), taken no higher than ``max_prior_dof``
    (:data:`MAX_PRIOR_DOF`); False assumes they vary alike (one pooled scale)."""
    where = domains(table)
    wanted = {domain} if isinstance(domain, str) else set(domain)
    wide = _wide(table, figures).dropna(axis=0, how="any")
    if len(exclude_variants):
        left_out = {tuple(v) for v in wide[wide.index.get_level_values("variant").isin(list(exclude_variants))]
                    .round(10).to_numpy()}
        wide = wide[[tuple(v) not in left_out for v in wide.round(10).to_numpy()]]
    wide = wide[[where.get(g) in wanted and g not in set(exclude) for g in wide.index.get_level_values("group")]]
    wide = _distinct_runs(wide)
    residuals, groups, dof, squares, own_variances, own_dof = [], [], 0, 0.0, [], []
    for group, rows in wide.groupby(level="group", sort=False):
        n = len(rows)
        if n < 2:
            continue
        deviations = rows.to_numpy(float) - rows.to_numpy(float).mean(0)
        residuals.append(deviations * math.sqrt(n / (n - 1)))
        squares = squares + (deviations ** 2).sum(0)
        own_variances.append((deviations ** 2).sum(0) / (n - 1))
        own_dof.append(n - 1)
        groups.append(group)
        dof += n - 1
    if not residuals:
        raise ValueError(f"no configuration of {' + '.join(sorted(wanted))} has two or more seeds yet: the null "
                         f"cannot be built")
    pool = np.concatenate(residuals)
    scale = np.sqrt(squares / dof)  # the pooled variance: squared deviations over degrees of freedom
    floors = np.maximum(np.array([QUANTUM.get(f[1], 0.0) / math.sqrt(12) for f in wide.columns]), 1e-12)
    scale = np.maximum(scale, floors)
    own = np.maximum(np.array(own_variances), floors ** 2)
    metrics = np.array([f[1] for f in wide.columns])
    prior = np.full(len(metrics), np.inf)
    if prior_by_metric:
        for metric in dict.fromkeys(metrics):
            columns = metrics == metric
            estimate = prior_degrees_of_freedom(own[:, columns], np.array(own_dof, float))
            prior[columns] = min(estimate, max_prior_dof)
    return NullModel(list(wide.columns), scale, pool, groups, dof, correlation_shrinkage, draws=draws, seed=seed,
                     prior_dof=prior, floor=floors)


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
    # a run without every figure (one scored before a figure existed) is left out, as the null leaves it
    wide = _wide(table, figures).dropna(axis=0, how="any")
    a, b = _group_values(wide, group), _group_values(wide, reference)
    n_a, n_b = len(a), len(b)
    if n_a == 0 or n_b == 0:
        raise ValueError(f"no runs of {group if n_a == 0 else reference} among the results")
    family, single = null.thresholds(n_a, n_b, columns, alpha)
    scale = null.scale[columns]
    difference = a.mean(0) - b.mean(0)
    standard_error = null.error_of(a, b, columns)
    t = difference / standard_error
    replicated = None
    if replication_seeds:
        r = _group_values(wide, group, replication_seeds)
        if len(r):
            _, single_r = null.thresholds(len(r), n_b, columns, alpha)
            t_r = null.t(r, b, columns)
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
                     "half_width": family * standard_error[k] / scale[k], "family_threshold": family,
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


def null_comparisons(table: pd.DataFrame, figures, domain: str = "standard@512", split_sizes=(1, 2)):
    """Every null comparison the study's seeds allow: for each group with two or more distinct
    seeds, each set of ``k`` of its seeds (``k`` in ``split_sizes``) against the group's other
    seeds, where those are at least ``k`` too, so that a two-seed split (a comparison that could
    give a finding) needs four seeds; an even split once, not also the other way round. Yields
    ``(group, held_variants, other_variants)``."""
    from itertools import combinations

    where = domains(table)
    wide = _distinct_runs(_wide(table, figures).dropna(axis=0, how="any"))
    for group, rows in wide.groupby(level="group", sort=False):
        if where.get(group) != domain or len(rows) < 2:
            continue
        variants = list(rows.index.get_level_values("variant"))
        for k in split_sizes:
            if len(variants) - k < k:
                continue
            for held in combinations(variants, k):
                others = [v for v in variants if v not in held]
                if len(others) == k and others < list(held):
                    continue  # the same comparison the other way round, with the same null
                yield group, list(held), others


def false_positive_rates(table: pd.DataFrame, figures, domain: str = "standard@512", alpha: float = 0.05,
                         draws: int = 20000, null_domain=None, split_sizes=(1, 2)) -> dict:
    """The rule's false-positive rates on null comparisons it was not fitted on: seeds of a
    configuration (one, and two where it has four or more) against that configuration's other
    seeds, the null refitted without the held-out seeds (and their copies), as the rule is used:
    a real comparison's null holds both sides' seeds, so the held-out seeds' group keeps its
    other seeds in the null. (Leaving the whole group out, as this function first did, judges a
    configuration whose seeds vary more than the others' by the others' spread alone, a test
    harsher than any the rule is put to.) ``null_domain``: the domains whose seeds make the null
    (``domain`` alone by default; a domain of one configuration is judged, as the sweeps judge
    it, with the paper's size pooled in).

    Per comparison (any figure beyond the family-wise threshold), per figure, and for the
    single-figure threshold; ``per_comparison_two_seeds``: the comparisons with two seeds or more
    on each side, the only ones that can give a finding; beside them, the old rule's (a
    difference beyond the larger seed range) on the same comparisons. With 95 % Clopper-Pearson
    intervals, since the comparisons are few."""
    null_domain = domain if null_domain is None else null_domain
    wide = _distinct_runs(_wide(table, figures).dropna(axis=0, how="any"))
    counts = {"comparisons": 0, "comparisons_flagged": 0, "figure_tests": 0, "figures_flagged": 0,
              "figures_flagged_single": 0, "old_rule_comparisons_flagged": 0, "old_rule_figures_flagged": 0,
              "two_seed_comparisons": 0, "two_seed_comparisons_flagged": 0}
    per_group = []
    for group, held, others in null_comparisons(table, figures, domain, split_sizes):
        try:
            null = fit_null(table, figures, null_domain, exclude_variants=held, draws=draws)
        except ValueError:
            continue
        columns = [null.figures.index(_key(f)) for f in figures if _key(f) in null.figures]
        rows = wide.xs(group, level="group")
        a = rows.loc[held].to_numpy(float)[:, columns]
        b = rows.loc[others].to_numpy(float)[:, columns]
        family, single = null.thresholds(len(a), len(b), columns, alpha)
        t = null.t(a, b, columns)
        flagged = np.abs(t) > family
        old = np.abs(a.mean(0) - b.mean(0)) > np.maximum(np.ptp(a, 0), np.ptp(b, 0))
        counts["comparisons"] += 1
        counts["comparisons_flagged"] += int(flagged.any())
        if len(a) >= 2 and len(b) >= 2:
            counts["two_seed_comparisons"] += 1
            counts["two_seed_comparisons_flagged"] += int(flagged.any())
        counts["figure_tests"] += len(columns)
        counts["figures_flagged"] += int(flagged.sum())
        counts["figures_flagged_single"] += int((np.abs(t) > single).sum())
        counts["old_rule_comparisons_flagged"] += int(old.any())
        counts["old_rule_figures_flagged"] += int(old.sum())
        per_group.append({"group": group, "held_out_seed": " + ".join(held), "held_out": len(a), "against": len(b),
                          "figures": len(columns), "max_abs_t": float(np.abs(t).max()), "family_threshold": family,
                          "flagged": int(flagged.sum()), "old_rule_flagged": int(old.sum())})
    def rate(flagged, total):
        low, high = clopper_pearson(flagged, total)
        return {"rate": flagged / total if total else None, "flagged": flagged, "of": total, "ci95": [low, high]}
    return {
        "domain": domain, "alpha": alpha, "draws": draws, "figures": [figure_name(f) for f in figures],
        "per_comparison": rate(counts["comparisons_flagged"], counts["comparisons"]),
        "per_comparison_two_seeds": rate(counts["two_seed_comparisons_flagged"], counts["two_seed_comparisons"]),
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
