"""A run's ``log.csv``: one row per logged step (step, stage, learning rate, sampling
probability, total loss, training seconds, each loss term, and the sampler's transition
length), cut back to a checkpoint's step on resume so that no row is logged twice."""

from __future__ import annotations

import csv
import json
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


# Beside log.csv: the steps at which a run was taken up again from its checkpoint (a new
# process: a new thread count, a compiled step, another host), which a loss curve cannot show.
RESUMES = "resumes.json"


def record_resume(run_dir: Path, step: int, seconds: float, note: str = "") -> None:
    """Add a resume at ``step`` (``seconds`` of training before it) to ``run_dir``'s record."""
    path = Path(run_dir) / RESUMES
    entries = read_resumes(path)
    entries.append({"step": int(step), "seconds": round(float(seconds), 2), **({"note": note} if note else {})})
    atomic.write_text(path, json.dumps(entries, indent=1))


def read_resumes(path: Path) -> list[dict]:
    """The resumes recorded in ``path`` (``[]`` when the run never resumed, or predates the
    record); a file that is not a list of entries with a ``step`` is refused, naming it."""
    path = Path(path)
    if not path.is_file():
        return []
    entries = json.loads(path.read_text(encoding="utf-8"))
    if not isinstance(entries, list) or not all(isinstance(e, dict) and "step" in e for e in entries):
        raise ValueError(f"{path}: not a record of resumes (a list of objects with a 'step')")
    return entries
