"""The prose-number check (study.number_check) on hand-made passages and files: what counts as a
number, the precision rule, and a stale figure caught."""

import json

import pytest

from motion_transition.study.number_check import matches, prose_numbers, unmatched


def test_the_numbers_of_prose_leave_out_code_links_dates_and_words():
    passage = ("The hip ends 3.85 / 4.69 cm farther (L2P@30 +0.071, `kl_free_bits=0.25`), on 2,000 "
               "iterations of 0.67 % of the schedule, see [04](reports/x_04.html), 2026-12-22, LSTM-512 z_dt v2.1")
    assert prose_numbers(passage) == ["3.85", "4.69", "30", "+0.071", "2,000", "0.67 %"]
    assert prose_numbers("trained 39.6 min, 3 minutes") == ["39.6 min", "3"]


@pytest.mark.parametrize("printed, values, expected", [
    ("3.85", [3.8512], True), ("3.85", [3.8449], False), ("3.85", [3.856], False),
    ("2,000", [2000.0], True), ("2,000", [2001.0], False),
    ("0.67 %", [0.006667], True), ("0.67 %", [0.67], True), ("0.67 %", [0.0068], False),
    ("0.12", [-0.1204], True),       # "skates 0.12 less": a negative difference, printed without sign
    ("+0.12", [-0.1204], False), ("-0.12", [-0.1204], True),
    ("39.6 min", [2376.4], True), ("39.6 min", [39.6], True), ("39.6", [2376.4], False),
    ("17", [16.4], False), ("17", [16.6], True), ("17", [17.4], True),
])
def test_a_value_matches_the_number_printed_at_its_precision(printed, values, expected):
    assert matches(printed, values) is expected


def test_a_stale_figure_is_caught_and_a_missing_source_named(tmp_path):
    (tmp_path / "effects.csv").write_text("figure,difference,condition\nend,3.8512,0.667x\nlate,17.93,\n")
    (tmp_path / "card.json").write_text(json.dumps({"budget": "2,000 iterations (0.67 % of 300,000)"}))
    good = ("<!-- numbers: effects.csv card.json -->\nIt ends 3.85 cm farther, 17.9 frames late at 0.667x, "
            "after 2,000 iterations.\n<!-- /numbers -->")
    assert unmatched(good, tmp_path) == []
    stale = good.replace("17.9", "15.9") + "\n<!-- numbers: gone.json -->1.5<!-- /numbers -->"
    problems = unmatched(stale, tmp_path)
    assert problems == ["15.9 (cited: effects.csv, card.json)", "gone.json: cited, but not a committed file",
                        "1.5 (cited: gone.json)"]
    assert unmatched("3.85 outside any block", tmp_path) == []


def test_a_file_of_too_many_numbers_cannot_be_cited(tmp_path):
    from motion_transition.study.number_check import MAX_DISTINCT

    (tmp_path / "losses.csv").write_text("step,loss\n" + "\n".join(f"{k},{k / 997:.4f}" for k in range(MAX_DISTINCT)))
    problems = unmatched("<!-- numbers: losses.csv -->0.5<!-- /numbers -->", tmp_path)
    assert problems[0].startswith("losses.csv: holds") and "too many" in problems[0]
