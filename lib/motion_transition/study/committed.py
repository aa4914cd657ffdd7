"""What a report committed of a run, read back for drawing the report again when the run
folder (and the models only it held) is gone: notebook 01's stage-1 measures, whose checkpoint
lived in the run folder only. The figures come from the report's own data files, so the
re-drawn report states what the run measured, not a new measurement."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from motion_transition.training.log import RESUMES
from motion_transition.util import atomic

STAGE1 = "stage 1"


@dataclass
class CommittedEvaluation:
    """The manifold measures a report committed for one model: what notebook 01's tables read
    of an evaluation (``position_error`` per method and horizon in cm, ``bone_error`` and
    ``foot_skate`` per method), and its committed ``summary()``."""

    position_error: dict
    bone_error: dict
    foot_skate: dict
    recorded: dict = field(repr=False)

    def summary(self) -> dict:
        return self.recorded


def committed_stage1(data_dir) -> CommittedEvaluation | None:
    """The stage-1 measures notebook 01 committed in ``data_dir`` (``horizon_errors.csv``'s
    ``(stage 1)`` columns, ``bone_and_foot_skate.csv``'s stage-1 half and ``summary.json``'s
    ``stage1``), or None when the report holds none."""
    data_dir = Path(data_dir)
    paths = [data_dir / name for name in ("horizon_errors.csv", "bone_and_foot_skate.csv", "summary.json")]
    if not all(p.is_file() for p in paths):
        return None
    recorded = json.loads(paths[2].read_text(encoding="utf-8")).get("stage1")
    if not recorded:
        return None
    horizons = pd.read_csv(paths[0], index_col="horizon")
    suffix = f" ({STAGE1})"
    position_error = {c[: -len(suffix)]: horizons[c].to_numpy(dtype=np.float64) for c in horizons if c.endswith(suffix)}
    quality = pd.read_csv(paths[1], header=[0, 1], index_col=0)
    if STAGE1 not in quality.columns.get_level_values(0) or not position_error:
        raise ValueError(f"{data_dir}: summary.json records a stage 1, but its tables do not")
    stage1 = quality[STAGE1]
    return CommittedEvaluation(position_error, stage1["bone-length error (cm)"].to_dict(),
                               stage1["foot skate (cm/frame)"].to_dict(), recorded)


def committed_folder(dataset: str, split: str, data_folder: str, committed_dir: str = "") -> Path:
    """Where a report's committed figure data lie: ``committed_dir`` when given, else
    ``reports/<dataset>[-<split>]/<data_folder>`` (the folder the runner publishes it to)."""
    from motion_transition.study.runner import report_folder

    return Path(committed_dir or Path("reports") / report_folder({"dataset": dataset, "split": split}) / data_folder)


@dataclass
class RestoredRun:
    """A finished run taken back for drawing its report again: what
    :meth:`~motion_transition.training.trainer.Trainer.restore_release` returned, the hardware
    the run trained on (from its committed summary), and a sentence saying so for the report."""

    outcome: dict
    hardware: dict
    note: str


def restore_run(trainer, release_checkpoint, committed: Path, hardware_at=("hardware",)) -> RestoredRun:
    """``trainer`` takes its run back from ``release_checkpoint`` and the log committed in
    ``committed``; the hardware is read from the committed ``summary.json`` at the keys
    ``hardware_at`` (01 keeps it at the top, 02 under ``schedule``)."""
    outcome = trainer.restore_release(release_checkpoint, Path(committed) / "losses.csv")
    # The resumes the report committed go back with the log, so the figure marks them again.
    resumes = Path(committed) / RESUMES
    if resumes.is_file():
        atomic.write_text(Path(trainer.run_dir) / RESUMES, resumes.read_text(encoding="utf-8"))
    else:
        (Path(trainer.run_dir) / RESUMES).unlink(missing_ok=True)
    hardware = json.loads((Path(committed) / "summary.json").read_text(encoding="utf-8"))
    for key in hardware_at:
        hardware = hardware[key]
    note = (f"**Drawn again from the release** `{release_checkpoint}` (sha256 `{outcome['release_sha256'][:12]}…`) "
            f"and the training log this report committed: no training here; the training time and hardware "
            f"below are the run's.")
    return RestoredRun(outcome, hardware, note)


def kept_timing(committed: Path, file: str = "timing.json") -> dict | None:
    """The latency entry an earlier render of a report committed in ``committed / file``, for a
    render that does not time (other runs share the host, so a figure taken now would not be the
    machine's): None when there is none, so the report says it was not timed rather than
    inventing one. The entry is returned as committed, its host and load included."""
    path = Path(committed) / file
    if not path.is_file():
        return None
    entry = json.loads(path.read_text(encoding="utf-8"))
    if not isinstance(entry, dict):
        raise ValueError(f"{path}: a latency entry is a JSON object, not {type(entry).__name__}")
    return entry
