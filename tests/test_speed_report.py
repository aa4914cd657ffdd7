"""Notebook 06's tables: the last quarter's mean and its error, the committed runs read back,
and the card's verdict against the noise of a batch's loss."""

import json

import numpy as np
import pandas as pd
import pytest

from motion_transition.study.cards import speed_card
from motion_transition.training import speed


def _result(losses, minutes, batch=32, lr=1e-3):
    log = pd.DataFrame({"step": np.arange(1, len(losses) + 1), "minutes": minutes, "rot": losses, "leg": 0.0})
    return {"log": log, "effective_weights": {"rot": 1.0, "leg": 1.0}, "lr": lr, "iterations": len(losses),
            "precision": "float32", "batch_size": batch, "iterations_per_second": len(losses) / (60 * minutes[-1])}


def test_the_last_quarter_is_the_mean_and_standard_error_of_the_batches_in_it():
    minutes = np.linspace(0.1, 8.0, 80)
    losses = np.arange(80, dtype=float)
    mean, error = speed.last_quarter(pd.DataFrame({"minutes": minutes, "total": losses}))
    tail = losses[minutes >= 6.0]  # the last quarter of 8 minutes
    assert mean == pytest.approx(tail.mean())
    assert error == pytest.approx(np.std(tail, ddof=1) / np.sqrt(len(tail)))


def test_runs_round_trip_through_the_committed_files(tmp_path):
    rng = np.random.default_rng(0)
    minutes = np.linspace(0.05, 2.0, 40)
    results = {"reference": _result(1.0 + 0.01 * rng.standard_normal(40), minutes),
               "batch 128, lr sqrt": _result(0.5 + 0.01 * rng.standard_normal(40), minutes, batch=128, lr=2e-3)}
    summary, curves = speed.summarise(results, paper_iterations=300_000)
    assert summary["fraction of paper"].tolist() == [40 / 300_000] * 2
    assert set(curves["run"]) == set(results)
    speed.write_runs(tmp_path, summary, curves, 2.0, {"processor": "CPU X", "cpu_count": 2}, "2026-12-24T00:00:00+00:00")
    back = speed.read_runs(tmp_path)
    pd.testing.assert_frame_equal(back["summary"], summary)
    assert back["minutes_per_run"] == 2.0 and back["hardware"]["processor"] == "CPU X" and back["note"] == ""
    schedule = json.loads((tmp_path / "summary.json").read_text())["schedule"]   # what the index reads
    assert schedule["training_seconds"] == 2 * 2.0 * 60 and schedule["iterations_done"] == 80


def test_a_folder_without_runs_is_none_and_a_damaged_record_names_its_file(tmp_path):
    assert speed.read_runs(tmp_path) is None
    minutes = np.linspace(0.05, 1.0, 10)
    summary, curves = speed.summarise({"reference": _result(np.ones(10), minutes)}, 300_000)
    speed.write_runs(tmp_path, summary, curves, 1.0, {}, "2026-12-24")
    (tmp_path / speed.RECORD_FILE).write_text("{not json")
    with pytest.raises(ValueError, match="speed.json"):
        speed.read_runs(tmp_path)
    (tmp_path / speed.RECORD_FILE).write_text(json.dumps({"hardware": {}}))
    with pytest.raises(ValueError, match="minutes_per_run"):
        speed.read_runs(tmp_path)


def test_an_older_summary_gets_its_standard_error_from_the_curves(tmp_path):
    minutes = np.linspace(0.05, 4.0, 40)
    summary, curves = speed.summarise({"reference": _result(np.linspace(2.0, 1.0, 40), minutes)}, 300_000)
    speed.write_runs(tmp_path, summary.drop(columns=[speed.LAST_QUARTER_ERROR]), curves, 4.0, {}, "2026-12-17")
    back = speed.read_runs(tmp_path)
    assert back["summary"][speed.LAST_QUARTER_ERROR].iloc[0] == pytest.approx(summary[speed.LAST_QUARTER_ERROR].iloc[0])


def _summary(reference_loss, other_loss, error):
    return pd.DataFrame({"run": ["reference", "fast"], "batch": [32, 128], "lr": [1e-3, 2e-3],
                         "precision": ["float32"] * 2, "iterations": [300, 200], "iterations/s": [0.5, 0.35],
                         "fraction of paper": [0.001, 0.00067], speed.LAST_QUARTER: [reference_loss, other_loss],
                         speed.LAST_QUARTER_ERROR: [error, error]})


def test_the_card_calls_a_gain_only_beyond_two_standard_errors():
    hardware = {"processor": "CPU X", "cpu_count": 2}
    # Difference 0.1 against 2 * hypot(0.01, 0.01) = 0.028: a gain.
    clear = speed_card(_summary(1.0, 0.9, 0.01), 9.0, hardware)["answer"]
    assert clear.startswith("fast reaches the lowest loss") and "no clear gain" not in clear
    # Difference 0.02 against 2 * hypot(0.05, 0.05) = 0.141: noise.
    assert "no clear gain" in speed_card(_summary(1.0, 0.98, 0.05), 9.0, hardware)["answer"]
    assert speed_card(_summary(0.9, 1.0, 0.01), 9.0, hardware)["answer"].startswith("None beats the reference")
