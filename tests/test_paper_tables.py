"""The paper's tables rebuilt from a sweep's long table, against figures computed by hand, and
the verdicts on the paper's claims from judged figures whose strength is known."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from motion_transition.study import paper_tables
from motion_transition.study.effect_rule import FINDING, LEAD, NOTHING


def _long(values: dict) -> pd.DataFrame:
    """``values``: {(group, seed): {(method, metric, length): value}} as the sweeps' long table."""
    rows = []
    for (group, seed), figures in values.items():
        for (method, metric, length), value in figures.items():
            rows.append({"variant": f"{group}-s{seed}", "group": group, "seed": seed, "section": "benchmark",
                         "method": method, "metric": metric, "length": length, "condition": "", "value": value})
    return pd.DataFrame(rows)


def _run(l2p, skate, interp=2.0, truth=0.2):
    return {("model", "L2P", 30): l2p, ("model", "foot_skate", 30): skate, ("interp", "L2P", 30): interp,
            ("interp", "foot_skate", 30): 1.0, ("ground_truth", "foot_skate", 30): truth}


def test_table_one_cells_are_the_mean_and_range_over_seeds_and_ratios_are_per_run():
    table = _long({("paper", 0): _run(1.0, 0.40), ("paper", 1): _run(1.2, 0.50), ("paper", 2): _run(1.1, 0.45),
                   ("rtn", 0): _run(0.9, 0.60, interp=1.8)})
    cells = paper_tables.table1(table, lengths=(30,), metrics=("L2P", "foot_skate"))
    assert cells.loc["The method", ("L2P", 30)] == "1.100 (1.000–1.200)"
    assert cells.loc["The method", ("seeds", "")] == "3"
    assert cells.loc["RTN (retrained)", ("foot skate", 30)] == "0.600"     # one seed: no range
    assert cells.loc["Ground truth", ("foot skate", 30)] == "0.200"
    ratios = paper_tables.ratios(table, lengths=(30,))
    # By hand: the method's L2P over Interpolation's, run by run, then the mean: 0.5, 0.6, 0.55.
    assert ratios.loc[("The method", "L2P / interpolation"), ("this study", 30)] == pytest.approx(0.55)
    assert ratios.loc[("RTN (retrained)", "L2P / interpolation"), ("this study", 30)] == pytest.approx(0.5)
    assert ratios.loc[("RTN (retrained)", "foot skate / ground truth"), ("this study", 30)] == pytest.approx(3.0)
    # The paper's LaFAN1 ratio at 30 frames: .469 / .143 for the method's foot skate.
    assert ratios.loc[("The method", "foot skate / ground truth"), ("paper (LaFAN1)", 30)] == pytest.approx(.469 / .143)


def test_table_two_sets_the_full_body_manifold_beside_the_method_once_it_has_trained():
    method = {("paper", 0): _run(1.0, 0.40), ("paper", 1): _run(1.2, 0.50)}
    assert "Full-body manifold" not in paper_tables.table2(_long(method), lengths=(30,)).index
    cells = paper_tables.table2(_long({**method, ("full_body", 0): _run(1.5, 0.45)}), lengths=(30,))
    assert list(cells.index) == ["The method", "Full-body manifold"]
    assert cells.loc["The method", "L2P 30"] == "1.100 (1.000–1.200)"
    assert cells.loc["Full-body manifold", "L2P 30"] == "1.500"
    # The paper's Table 2 on LaFAN1 at 30 frames: 1.143 against the method's 1.12.
    assert cells.loc["Full-body manifold", "paper L2P 30"] == "1.143"
    assert cells.loc["The method", "paper L2P 30"] == "1.120"


def _judged(differences, strengths, reference_mean=1.0, half_width=1.0, null_scale=0.01, seeds=(3, 3)):
    return pd.DataFrame({"figure": [f"f{k}" for k in range(len(differences))], "difference": differences,
                         "strength": strengths, "n_seeds": seeds[0], "reference_seeds": seeds[1],
                         "reference_mean": reference_mean, "half_width": half_width, "null_scale": null_scale})


def test_a_claim_holds_only_with_a_finding_its_way_and_none_against():
    lower = -1
    assert paper_tables._verdict(_judged([-0.1, -0.2], [FINDING, NOTHING]), lower)[0] == paper_tables.HOLDS
    assert paper_tables._verdict(_judged([-0.1, 0.2], [FINDING, FINDING]), lower)[0] == paper_tables.FAILS
    assert paper_tables._verdict(_judged([-0.1, 0.05], [FINDING, NOTHING]), lower)[0] == paper_tables.UNTOLD
    assert paper_tables._verdict(_judged([-0.1, -0.1], [LEAD, NOTHING]), lower)[0] == paper_tables.UNTOLD


def test_a_claim_of_no_loss_needs_a_bound_within_the_margin():
    # Loss 0.02 with a bound of 0.02 + 1.0 * 0.01 = 0.03 on a reference of 1.0: within 10 %.
    verdict, why = paper_tables._verdict(_judged([0.02, -0.01], [NOTHING, NOTHING]), 0)
    assert verdict == paper_tables.HOLDS and "3 %" in why
    # The same loss with a wide interval (bound 0.02 + 10 * 0.01 = 0.12): cannot tell.
    assert paper_tables._verdict(_judged([0.02, -0.01], [NOTHING, NOTHING], half_width=10.0), 0)[0] == \
        paper_tables.UNTOLD
    assert paper_tables._verdict(_judged([0.3, 0.0], [FINDING, NOTHING]), 0)[0] == paper_tables.FAILS
    assert paper_tables._verdict(_judged([0.0, 0.0], [NOTHING, NOTHING], seeds=(1, 3)), 0)[0] == paper_tables.UNTOLD


def test_claims_on_rows_not_trained_say_so():
    table = _long({("paper", 0): _run(1.0, 0.4)})
    verdicts = paper_tables.verdicts(table, {}, paper_tables.seeds_of(table))
    assert set(verdicts["verdict"]) == {paper_tables.UNTRAINED}
    assert np.all(verdicts["why"].str.startswith("no run of"))
