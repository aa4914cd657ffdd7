"""A run's ``log.csv``: one row per logged step (step, stage, learning rate, sampling
probability, total loss, training seconds, each loss term, and the sampler's transition
length), cut back to a checkpoint's step on resume so that no row is logged twice."""

from __future__ import annotations

import csv
from pathlib import Path

from motion_transition.util import atomic

BASE_FIELDS = ["step", "stage", "lr", "sampling_probability", "loss", "seconds"]


def log_fields(terms, with_transition: bool = False) -> list[str]:
    return BASE_FIELDS + list(terms) + (["transition"] if with_transition else [])


def write_log(path: Path, rows, fields) -> None:
    def write(tmp):
        with open(tmp, "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=fields)
            writer.writeheader()
            writer.writerows(rows)

    atomic.write_with(path, write)


def truncate_log(path: Path, step: int, fields) -> None:
    """Keep the rows up to ``step`` (rewritten with ``fields``: a column added since is empty)."""
    if not Path(path).exists():
        return
    with open(path, newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if int(r["step"]) <= step]
    write_log(path, rows, fields)


def append_log(path: Path, row: dict, fields) -> None:
    new = not Path(path).exists()
    with open(path, "a", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=fields)
        if new:
            writer.writeheader()
        writer.writerow(row)
