"""Loss reached per wall-clock minute: short training runs of several speed configurations.

A faster configuration is only better if the loss it reaches in a minute is lower: a larger
batch costs more per iteration and may need another learning rate. :func:`train_for_minutes`
trains one configuration for a wall-clock budget; :func:`comparable_total` puts the logs of
runs with different batches on one scale: the raw terms weighted with one run's effective
weights (in SI units, the default, every run has the same ones; under
``loss_units="untrained"`` each run divides its terms by its own untrained values, which
differ slightly between batches, and one run's weights put them on a common scale).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import pandas as pd

from motion_transition.data.datasets import MotionData
from motion_transition.training.config import TrainConfig, TrainingError
from motion_transition.training.trainer import Trainer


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


def binned(x: pd.Series, y: pd.Series, bins: int = 12) -> pd.DataFrame:
    """Mean of ``y`` in equal-width bins of ``x`` (a per-batch loss is noisy; its trend is not)."""
    frame = pd.DataFrame({"x": x, "y": y})
    frame["bin"] = pd.cut(frame["x"], bins=bins, labels=False)
    return frame.groupby("bin").agg(x=("x", "mean"), y=("y", "mean")).reset_index(drop=True)
