"""Loss reached per wall-clock minute: short training runs of several speed configurations.

A faster configuration is only better if the loss it reaches in a minute is lower: a larger
batch costs more per iteration and may need another learning rate. :func:`train_for_minutes`
trains one configuration for a wall-clock budget; :func:`comparable_total` puts the logs of
runs with different batches on one scale: the raw terms weighted with one run's effective
weights (in SI units, the default, every run has the same ones; under
``loss_units="untrained"`` each run divides its terms by its own untrained values, which
differ slightly between batches, and one run's weights put them on a common scale).

:func:`summarise` turns the runs into the report's two tables; :func:`write_runs` commits them
with the budget and the host they were measured on, and :func:`read_runs` takes them back, so
that a report can be drawn again from what it committed without training anything.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import pandas as pd

from motion_transition.data.datasets import MotionData
from motion_transition.training.config import TrainConfig, TrainingError
from motion_transition.training.trainer import Trainer
from motion_transition.util import atomic

SUMMARY_FILE = "summary.csv"
CURVES_FILE = "loss_per_minute.csv"
RECORD_FILE = "speed.json"
LAST_QUARTER = "loss, last quarter of the budget"
LAST_QUARTER_ERROR = "standard error of that mean"


def train_for_minutes(base: TrainConfig, settings: dict, minutes: float, run_dir, data: MotionData) -> dict:
    """Train ``base`` with ``settings`` applied for ``minutes`` of wall clock, from scratch.

    Returns the run's log (DataFrame, with ``minutes``), its effective loss weights, its
    learning rate and throughput. An earlier run in ``run_dir`` is removed first.
    """
    run_dir = Path(run_dir)
    for name in ("checkpoint.pt", "log.csv", "config.json"):
        (run_dir / name).unlink(missing_ok=True)
    config = dataclasses.replace(base, **settings, run_dir=str(run_dir), max_minutes=minutes,
                                 checkpoint_every=10**9, progress=False)
    trainer = Trainer(config, data)
    start = time.perf_counter()
    trainer.run()
    wall = time.perf_counter() - start
    if not (run_dir / "log.csv").exists():
        raise TrainingError(f"{run_dir}: no iteration was logged within {minutes:g} min "
                            f"({trainer.step} done, one logged every {config.log_every}); give the run more minutes")
    log = pd.read_csv(run_dir / "log.csv")
    log["minutes"] = log["seconds"] / 60.0
    return {"log": log, "effective_weights": trainer.effective_weights(),
            "lr": trainer.learning_rate(0),
            "iterations": trainer.step, "training_seconds": trainer.elapsed, "wall_seconds": wall,
            "precision": trainer.precision, "batch_size": config.batch_size,
            "iterations_per_second": trainer.step / max(trainer.elapsed, 1e-9)}


def comparable_total(log: pd.DataFrame, effective_weights: dict) -> pd.Series:
    """The total loss of a log's raw terms under the given (common) effective weights, each
    term's weight over its scale (:meth:`motion_transition.training.trainer.Trainer.effective_weights`)."""
    return sum(weight * log[k] for k, weight in effective_weights.items() if k in log)


def summarise(results: dict, paper_iterations: int, reference: str = "reference") -> tuple[pd.DataFrame, pd.DataFrame]:
    """``(summary, curves)`` of :func:`train_for_minutes` results ``{run name: result}``: one row
    per run (batch, learning rate, precision, iterations, iterations a second, the share of the
    paper's ``paper_iterations``, the mean total loss over the last quarter of the run's minutes)
    and every logged iteration of every run with its ``total`` on the ``reference`` run's scale."""
    weights = results[reference]["effective_weights"]
    summary, curves = [], []
    for name, result in results.items():
        log = result["log"].copy()
        log["total"] = comparable_total(log, weights)
        curves.append(log.assign(run=name))
        mean, error = last_quarter(log)
        summary.append({"run": name, "batch": result["batch_size"], "lr": result["lr"],
                        "precision": result["precision"], "iterations": result["iterations"],
                        "iterations/s": result["iterations_per_second"],
                        "fraction of paper": result["iterations"] / paper_iterations, LAST_QUARTER: mean,
                        LAST_QUARTER_ERROR: error})
    return pd.DataFrame(summary), pd.concat(curves, ignore_index=True)


def last_quarter(log: pd.DataFrame, value: str = "total") -> tuple[float, float]:
    """The mean of ``value`` over the iterations in the last quarter of a run's minutes, and the
    standard error of that mean (each batch an independent draw; NaN with one iteration)."""
    tail = log.loc[log["minutes"] >= 0.75 * log["minutes"].max(), value].astype(float)
    return float(tail.mean()), float(tail.std(ddof=1) / np.sqrt(len(tail))) if len(tail) > 1 else float("nan")


def write_runs(out, summary: pd.DataFrame, curves: pd.DataFrame, minutes_per_run: float, hardware: dict,
               date: str, note: str = "") -> None:
    """Commit the runs' tables and their record (the budget per run, the host, the date, and a
    ``note`` on how the record was made, where it needs one) to ``out``, with the
    ``summary.json`` of their training that the index reads."""
    out = Path(out)
    atomic.write_text(out / CURVES_FILE, curves.to_csv(index=False))
    atomic.write_text(out / SUMMARY_FILE, summary.to_csv(index=False))
    record = {"minutes_per_run": float(minutes_per_run), "hardware": hardware, "date": date}
    if note:
        record["note"] = note
    atomic.write_text(out / RECORD_FILE, json.dumps(record, indent=1) + "\n")
    # What the index and the provenance document read of a report's training: every run's budget.
    atomic.write_text(out / "summary.json", json.dumps({"schedule": {
        "training_seconds": 60.0 * float(minutes_per_run) * len(summary),
        "iterations_done": int(summary["iterations"].sum()), "hardware": hardware, "runs": len(summary)}},
        indent=1) + "\n")


def read_runs(folder) -> dict | None:
    """What :func:`write_runs` committed in ``folder``: ``summary``, ``curves`` (DataFrames),
    ``minutes_per_run``, ``hardware``, ``date`` and ``note`` ("" when none); None when the folder holds no such runs.
    A folder with the tables but a damaged or partial record raises ``ValueError`` naming it."""
    folder = Path(folder)
    paths = [folder / name for name in (SUMMARY_FILE, CURVES_FILE, RECORD_FILE)]
    if not all(p.is_file() for p in paths):
        return None
    try:
        record = json.loads(paths[2].read_text(encoding="utf-8"))
    except json.JSONDecodeError as error:
        raise ValueError(f"{paths[2]}: not JSON ({error})") from None
    missing = [key for key in ("minutes_per_run", "hardware", "date") if key not in record]
    if missing:
        raise ValueError(f"{paths[2]}: lacks {', '.join(missing)}")
    summary, curves = pd.read_csv(paths[0]), pd.read_csv(paths[1])
    if LAST_QUARTER not in summary or not {"run", "minutes", "step", "total"} <= set(curves):
        raise ValueError(f"{folder}: {SUMMARY_FILE} or {CURVES_FILE} lacks the columns a report draws")
    if LAST_QUARTER_ERROR not in summary:  # committed before the error was: the same from the curves
        summary[LAST_QUARTER_ERROR] = [last_quarter(curves[curves["run"] == run])[1] for run in summary["run"]]
    return {"summary": summary, "curves": curves, "note": "", **record}
