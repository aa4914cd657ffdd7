"""The effect rule on synthetic draws with a known effect and with none, and its arithmetic
against independent truth (scipy's binomial and beta distributions)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from motion_transition.study import effect_rule as rule

FIGURES = [("benchmark", "L2P", length, "") for length in (5, 15, 30, 45)] + \
          [("changed_duration", "frames_late", length, f"{30 / length:g}x") for length in (5, 15)] + \
          [("far_targets", "foot_skate", pd.NA, condition) for condition in ("2x", "4x")]


def _rows(group, seed, values, lstm_size=512):
    rows = [{"variant": f"{group}-s{seed}", "group": group, "seed": seed, "section": s, "method": "model", "metric": m,
             "length": length, "condition": c, "value": float(v)} for (s, m, length, c), v in zip(FIGURES, values)]
    rows.append({"variant": f"{group}-s{seed}", "group": group, "seed": seed, "section": "size", "method": "model",
                 "metric": "lstm_size", "length": pd.NA, "condition": "", "value": float(lstm_size)})
    return rows


def _table(groups: dict, rng, scale=1.0, correlated=0.5):
    """``groups``: {name: (seeds, shift vector or 0)}; every figure has noise of sd ``scale``,
    correlated between figures (a shared component), frames_late rounded as the real one is."""
    rows = []
    for name, (seeds, shift) in groups.items():
        for seed in range(seeds):
            common = rng.standard_normal()
            noise = np.sqrt(correlated) * common + np.sqrt(1 - correlated) * rng.standard_normal(len(FIGURES))
            values = 10.0 + scale * noise + np.broadcast_to(np.asarray(shift if not callable(shift) else shift(seed), float),
                                                            (len(FIGURES),))
            values[4:6] = np.round(values[4:6] * 3) / 3  # a coarse, rounded figure
            rows += _rows(name, seed, values)
    table = pd.DataFrame(rows)
    table["length"] = table["length"].astype("Int64")
    return table


def test_under_no_effect_a_comparison_is_flagged_at_most_at_its_stated_rate():
    """Each trial is a new study: a new pool of seeds to build the null from, and a new null
    comparison judged by it (the rate is over studies, as the rule's simulation states it)."""
    rng = np.random.default_rng(1)
    flagged_comparisons = flagged_figures = 0
    trials = 150
    for trial in range(trials):
        pool = _table({f"config{k}": (3, 0.0) for k in range(8)}, rng)
        null = rule.fit_null(pool, FIGURES, draws=1000, seed=trial)
        assert null.degrees_of_freedom == 16
        fresh = _table({"paper": (3, 0.0), "variant": (1 if trial % 2 else 3, 0.0)}, rng)
        judged = rule.judge(pd.concat([pool, fresh]), "variant", "paper", null, FIGURES)
        flagged_comparisons += bool(judged["beyond_family"].any())
        flagged_figures += int(judged["beyond_family"].sum())
    # 5 % per comparison; 150 trials give a binomial 97.5th percentile of 13.
    assert flagged_comparisons <= stats.binom.ppf(0.975, trials, 0.05)
    assert flagged_figures / (trials * len(FIGURES)) <= 0.05


def test_a_known_effect_is_a_finding_with_seeds_and_a_lead_from_one():
    rng = np.random.default_rng(2)
    shift = np.zeros(len(FIGURES))
    shift[1] = 8.0  # L2P@15, eight noise SDs
    table = _table({**{f"config{k}": (3, 0.0) for k in range(6)}, "paper": (3, 0.0), "strong": (3, shift),
                    "single": (1, shift)}, rng)
    null = rule.fit_null(table, FIGURES, exclude=["strong", "single"], draws=4000)
    strong = rule.judge(table, "strong", "paper", null, FIGURES)
    by = strong.set_index("figure")
    assert by.loc["L2P@15", "strength"] == rule.FINDING
    assert (strong.drop(index=1)["strength"] != rule.FINDING).all()
    assert rule.strongest(strong) == rule.FINDING
    assert by.loc["L2P@15", "difference"] == pytest.approx(8.0, abs=2.5)
    single = rule.judge(table, "single", "paper", null, FIGURES)
    assert single.set_index("figure").loc["L2P@15", "strength"] == rule.LEAD  # beyond, but one seed
    text = rule.describe(single, "single", "paper")
    assert "(1 seed)" in text and "(3 seeds)" in text and "**lead**" in text and "L2P@15" in text


def test_an_effect_of_seed_zero_alone_is_not_confirmed_by_its_replication_seeds():
    rng = np.random.default_rng(3)
    shift = np.zeros(len(FIGURES))
    shift[0] = 30.0
    only_first = lambda seed: shift if seed == 0 else 0.0  # noqa: E731
    table = _table({**{f"config{k}": (3, 0.0) for k in range(6)}, "paper": (3, 0.0), "picked": (3, only_first)}, rng)
    # Judged with one pooled scale, so that the three seeds' mean is beyond the null and only the
    # replication check can stop it (with a finite prior, seed 0's distance from its seeds 1 and
    # 2 inflates its own variance and the mean is not beyond the null in the first place).
    null = rule.fit_null(table, FIGURES, exclude=["picked"], draws=4000, max_prior_dof=np.inf)
    judged = rule.judge(table, "picked", "paper", null, FIGURES, replication_seeds=["picked-s1", "picked-s2"])
    row = judged.set_index("figure").loc["L2P@5"]
    assert bool(row["beyond_family"]) and row["replicated"] is False or row["replicated"] == False  # noqa: E712
    assert row["strength"] == rule.LEAD


def test_the_null_scale_is_the_pooled_standard_deviation_and_copies_count_once():
    values = {"a": [[1.0], [3.0]], "b": [[10.0], [14.0], [12.0]]}
    rows = []
    for group, runs in values.items():
        for seed, (v,) in enumerate(runs):
            rows.append({"variant": f"{group}-s{seed}", "group": group, "seed": seed, "section": "benchmark",
                         "method": "model", "metric": "L2P", "length": 30, "condition": "", "value": v})
    # A copy of b-s0 under another sweep's name: the same training, not another seed.
    rows.append({**rows[2], "variant": "copy-s0", "group": "copy"})
    rows.append({**rows[3], "variant": "copy-s1", "group": "copy"})
    table = pd.DataFrame(rows)
    table["length"] = table["length"].astype("Int64")
    null = rule.fit_null(table, [("benchmark", "L2P", 30, "")], domain="standard", draws=100)
    # By hand: squared deviations 1 + 1 (a) and 4 + 4 + 0 (b) over 1 + 2 degrees of freedom.
    assert null.degrees_of_freedom == 3
    assert null.scale[0] == pytest.approx(np.sqrt(10 / 3))
    # Leaving out b-s0 leaves out its copy too: b keeps 14 and 12 (deviations 1 and 1), and the
    # copy group is left with one run, no degree of freedom.
    held = rule.fit_null(table, [("benchmark", "L2P", 30, "")], domain="standard", draws=100,
                         exclude_variants=["b-s0"])
    assert held.degrees_of_freedom == 2
    assert held.scale[0] == pytest.approx(np.sqrt(4 / 2))


def test_an_integer_figure_whose_seeds_agree_has_a_floor_not_a_zero_scale():
    rows = [{"variant": f"{g}-s{s}", "group": g, "seed": s, "section": "changed_duration", "method": "model",
             "metric": "frames_late", "length": 5, "condition": "6x", "value": 2.0} for g in ("a", "b") for s in range(3)]
    table = pd.DataFrame(rows)
    table["length"] = table["length"].astype("Int64")
    null = rule.fit_null(table, [("changed_duration", "frames_late", 5, "6x")], domain="standard", draws=100)
    assert null.scale[0] == pytest.approx(1 / np.sqrt(12))


def test_agreement_at_two_sizes_is_compared_with_a_fair_coin():
    chance = rule.agreement_with_chance(16, 25)
    assert chance["expected"] == 12.5
    assert chance["p_value"] == pytest.approx(stats.binom.sf(15, 25, 0.5))
    low, high = chance["chance_range"]
    assert (low, high) == (int(stats.binom.ppf(0.025, 25, 0.5)), int(stats.binom.ppf(0.975, 25, 0.5)))
    assert "what chance gives" in rule.describe_agreement(16, 25)
    assert "more than chance" in rule.describe_agreement(22, 25)


def test_clopper_pearson_matches_the_beta_quantiles():
    low, high = rule.clopper_pearson(0, 9)
    assert low == 0.0 and high == pytest.approx(1 - 0.025 ** (1 / 9))
    low, high = rule.clopper_pearson(3, 20)
    assert low == pytest.approx(stats.beta.ppf(0.025, 3, 18)) and high == pytest.approx(stats.beta.ppf(0.975, 4, 17))


def test_false_positive_rates_are_measured_on_seeds_left_out_of_the_null():
    rng = np.random.default_rng(4)
    table = _table({f"config{k}": (3, 0.0) for k in range(5)}, rng)
    rates = rule.false_positive_rates(table, FIGURES, draws=2000)
    assert rates["per_comparison"]["of"] == 15  # each of 3 seeds of 5 groups against its other two
    assert rates["per_figure"]["of"] == 15 * len(FIGURES)
    assert rates["per_comparison"]["rate"] <= 0.2
    # The old rule (beyond the larger seed range), one seed against two, fires far more often.
    assert rates["old_rule_per_figure"]["rate"] > rates["per_figure"]["rate"]


def test_a_sweep_without_its_reference_or_without_seeds_is_not_judged_and_says_why():
    from motion_transition.study import sweep_claims

    rng = np.random.default_rng(5)
    table = sweep_claims.pool_sweeps({"lstm_size": _table({"paper": (1, 0.0), "lstm=256": (1, 0.0)}, rng)})
    judged, text = sweep_claims.sweep_section(table, "lstm_size", ["paper", "lstm=256"], reference="lstm=512")
    assert judged.empty and text == "Not judged: no run of `lstm=512` among the results."
    judged, text = sweep_claims.sweep_section(table, "lstm_size", ["paper", "lstm=256"])
    assert judged.empty and "has two or more seeds yet" in text


def test_the_prior_degrees_of_freedom_recover_a_known_spread_of_variances():
    rng = np.random.default_rng(7)
    groups, figures, dof, prior = 1000, 6, 4, 8.0
    # Each configuration's true variance: a scaled inverse chi-square of 8 degrees of freedom;
    # its estimate from five seeds: that variance times chi-square(4) / 4. (From the study's
    # three seeds the log variances are so noisy that a few configurations say little: the
    # estimate is consistent, not precise.)
    true = prior / rng.chisquare(prior, (groups, figures))
    estimated = true * rng.chisquare(dof, (groups, figures)) / dof
    assert rule.prior_degrees_of_freedom(estimated, np.full(groups, dof)) == pytest.approx(prior, rel=0.25)
    # Configurations that vary alike: the log variances spread as sampling alone makes them.
    alike = rng.chisquare(dof, (groups, figures)) / dof
    assert rule.prior_degrees_of_freedom(alike, np.full(groups, dof)) > 50


def test_configurations_are_never_assumed_to_vary_more_alike_than_the_stated_prior():
    rng = np.random.default_rng(9)
    # Six configurations drawn alike: the moment estimate reads them as alike (infinite) or
    # nearly, and the rule takes it no higher than MAX_PRIOR_DOF.
    table = _table({f"alike{k}": (3, 0.0) for k in range(6)}, rng)
    uncapped = rule.fit_null(table, FIGURES, draws=2000, max_prior_dof=np.inf)
    capped = rule.fit_null(table, FIGURES, draws=2000)
    assert (uncapped.prior_dof > rule.MAX_PRIOR_DOF).all()
    assert np.all(capped.prior_dof == rule.MAX_PRIOR_DOF)
    # A finite prior is a heavier-tailed null: one seed against three needs a larger |t|.
    assert capped.thresholds(1, 3)[0] > uncapped.thresholds(1, 3)[0]


def test_a_configuration_whose_seeds_vary_more_is_not_judged_by_the_others_spread():
    rng = np.random.default_rng(8)
    # Four quiet configurations and one whose seeds vary five times as much on every figure.
    groups = {f"quiet{k}": (3, 0.0) for k in range(4)}
    table = _table(groups, rng, scale=1.0)
    noisy = _table({"noisy": (4, 0.0)}, rng, scale=5.0)
    table = pd.concat([table, noisy], ignore_index=True)
    null = rule.fit_null(table, FIGURES, draws=2000)
    assert np.isfinite(null.prior_dof).any()  # the variances disagree more than sampling explains
    # Two seeds of the noisy configuration against its other two: with the moderated variances
    # the statistic is about a t, not five times one.
    wide = rule._wide(table, FIGURES)
    values = wide.xs("noisy", level="group").to_numpy(float)
    moderated = np.abs(null.t(values[:2], values[2:]))
    pooled = rule.fit_null(table, FIGURES, draws=2000, prior_by_metric=False)
    assert moderated.max() < np.abs(pooled.t(values[:2], values[2:])).max()
    family, _ = null.thresholds(2, 2)
    assert family > pooled.thresholds(2, 2)[0]  # heavier tails, a higher bar


def test_each_figure_is_named_as_a_sentence_reads_it():
    from motion_transition.study.effect_rule import figure_name

    assert figure_name(("benchmark", "L2P", 30, "")) == "L2P@30"
    assert figure_name(("far_targets", "foot_skate", "", "2x")) == "foot skate, target 2×"
    assert figure_name(("changed_duration", "frames_late", 5, "6x")) == "frames late, 5 frames (6×)"
    assert figure_name(("by_content", "foot_skate", 45, "hand motions")) == "foot skate@45, hand motions"
