"""Drawing a report again with no run folder: a trainer takes a finished run back from its
release and the training log its report committed, with the same checks as a resume, and the
stage-1 measures notebook 01 committed are read back as they were written."""

from __future__ import annotations

import shutil
from pathlib import Path

import pandas as pd
import pytest
import torch

from motion_transition.study.committed import committed_stage1, kept_timing
from motion_transition.training.config import TrainingError
from motion_transition.training.trainer import Trainer
from test_train import manifold_config


@pytest.fixture
def released(data, tmp_path):
    trainer = Trainer(manifold_config(tmp_path / "run"), data)
    trainer.run()
    release = tmp_path / "release" / "manifold.pt"
    release.parent.mkdir()
    trainer.export(release)
    log = tmp_path / "report" / "losses.csv"
    log.parent.mkdir()
    shutil.copy(trainer.log_path, log)
    return trainer, release, log


def test_a_release_and_its_log_give_the_finished_run_back_without_training(data, tmp_path, released):
    trained, release, log = released
    again = Trainer(manifold_config(tmp_path / "fresh"), data)
    outcome = again.restore_release(release, log)
    assert outcome["step"] == trained.step and outcome["finished"]
    assert again.step == trained.step and again.elapsed == trained.elapsed and again.loss_scales == trained.loss_scales
    for (name, mine), (_, theirs) in zip(again.model.state_dict().items(), trained.model.state_dict().items()):
        assert torch.equal(mine, theirs), name
    assert again.log_path.read_bytes() == log.read_bytes()
    assert not again.checkpoint_path.exists()   # a later run() trains from scratch, never from a release


def test_a_release_of_other_settings_or_a_foreign_log_is_refused(data, tmp_path, released):
    _, release, log = released
    other = Trainer(manifold_config(tmp_path / "other", lr=5e-4), data)
    with pytest.raises(TrainingError, match="other settings.*lr"):
        other.restore_release(release, log)
    fresh = Trainer(manifold_config(tmp_path / "fresh"), data)
    with pytest.raises(TrainingError, match="losses-missing.csv.*missing"):
        fresh.restore_release(release, tmp_path / "losses-missing.csv")
    longer = tmp_path / "longer.csv"
    frame = pd.read_csv(log)
    frame.loc[len(frame)] = {**frame.iloc[-1].to_dict(), "step": frame["step"].max() + 10}
    frame.to_csv(longer, index=False)
    with pytest.raises(TrainingError, match="past its release's step"):
        fresh.restore_release(release, longer)


def test_committed_stage1_measures_read_back_as_notebook_01_wrote_them(tmp_path):
    import json

    horizons = pd.DataFrame({"horizon": [1, 2], "posterior": [0.1, 0.2], "prior": [0.3, 0.4],
                             "posterior (stage 1)": [0.15, 0.25], "prior (stage 1)": [0.35, 0.45]})
    horizons.to_csv(tmp_path / "horizon_errors.csv", index=False)
    quality = pd.DataFrame({"bone-length error (cm)": {"ground_truth": 0.0, "posterior": 0.5},
                            "foot skate (cm/frame)": {"ground_truth": 0.2, "posterior": 0.3}})
    pd.concat({"stage 2 (final)": quality, "stage 1": quality * 2}, axis=1).to_csv(tmp_path / "bone_and_foot_skate.csv")
    (tmp_path / "summary.json").write_text(json.dumps({"stage1": {"kl_total": 3.0}}))
    stage1 = committed_stage1(tmp_path)
    assert list(stage1.position_error) == ["posterior", "prior"]
    assert stage1.position_error["prior"].tolist() == [0.35, 0.45]
    assert stage1.foot_skate == {"ground_truth": 0.4, "posterior": 0.6} and stage1.bone_error["posterior"] == 1.0
    assert stage1.summary() == {"kl_total": 3.0}
    (tmp_path / "summary.json").write_text(json.dumps({"stage1": None}))
    assert committed_stage1(tmp_path) is None


def test_a_checkpoint_from_before_a_model_setting_existed_is_the_same_run_at_its_default(data, tmp_path, released):
    from motion_transition.models.checkpoints import safe_load
    from motion_transition.util import atomic

    _, release, log = released
    old = safe_load(release)
    old["model_config"] = {k: v for k, v in old["model_config"].items() if k not in ("body", "lower_body")}
    before = tmp_path / "before-the-setting.pt"
    atomic.torch_save(old, before)
    assert Trainer(manifold_config(tmp_path / "a"), data).restore_release(before, log)["finished"]
    changed = Trainer(manifold_config(tmp_path / "b", model={**old["train_config"]["model"], "body": "full"}), data)
    with pytest.raises(TrainingError, match="other settings.*model"):
        changed.restore_release(before, log)


def test_restore_run_reads_the_hardware_where_each_notebook_keeps_it(data, tmp_path, released):
    import json

    from motion_transition.study.committed import committed_folder, restore_run

    _, release, log = released
    (log.parent / "summary.json").write_text(json.dumps({"schedule": {"hardware": {"processor": "Test CPU"}}}))
    taken = restore_run(Trainer(manifold_config(tmp_path / "fresh"), data), release, log.parent,
                        hardware_at=("schedule", "hardware"))
    assert taken.hardware == {"processor": "Test CPU"} and taken.outcome["finished"]
    assert "Drawn again from the release" in taken.note
    assert committed_folder("d", "standard", "01_manifold_data") == Path("reports/d/01_manifold_data")
    assert committed_folder("d", "heldout-content", "x_data") == Path("reports/d-heldout-content/x_data")
    assert committed_folder("d", "standard", "x_data", "elsewhere") == Path("elsewhere")

    # The resumes a report committed go back into the run folder with its log; none, none.
    from motion_transition.training.log import RESUMES, read_resumes

    (log.parent / RESUMES).write_text(json.dumps([{"step": 2, "seconds": 1.5, "note": "compiled step"}]))
    again = Trainer(manifold_config(tmp_path / "again"), data)
    restore_run(again, release, log.parent, hardware_at=("schedule", "hardware"))
    assert read_resumes(again.run_dir / RESUMES) == [{"step": 2, "seconds": 1.5, "note": "compiled step"}]
    (log.parent / RESUMES).unlink()
    restore_run(again, release, log.parent, hardware_at=("schedule", "hardware"))
    assert read_resumes(again.run_dir / RESUMES) == []


def test_a_render_that_does_not_time_keeps_the_committed_entry_or_none(tmp_path):
    import json

    from motion_transition.evaluation.latency import read_latency

    assert kept_timing(tmp_path) is None  # nothing committed: the report says it was not timed
    committed = REPORTS_03 / "timing.json"
    kept = kept_timing(REPORTS_03)
    assert kept == json.loads(committed.read_text())
    assert read_latency(kept).cpu_model == kept["processor"]  # its host travels with it
    (tmp_path / "timing.json").write_text("[1, 2]")
    with pytest.raises(ValueError, match="timing.json: a latency entry is a JSON object"):
        kept_timing(tmp_path)


REPORTS_03 = Path(__file__).resolve().parents[1] / "reports" / "bandai-namco-2" / "03_evaluation_data"
