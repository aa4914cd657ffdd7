"""Tests of :mod:`motion_transition.train` on a tiny synthetic data set: an interrupted and
resumed run is bit-for-bit the uninterrupted one, a non-finite loss stops training without
harming the last checkpoint, checkpoints carry what a resume needs, and a release export
carries no optimiser state.

The data set (5 clips of 200 frames) and the toy network widths keep every run to a second or
two on a CPU.
"""

import csv
import dataclasses
import hashlib

import pytest
import torch

from motion_transition.models.model import ManifoldConfig
from motion_transition.util.atomic import file_sha256
from motion_transition.models.checkpoints import load_manifold
from motion_transition.training.config import TrainConfig, TrainingError
from motion_transition.training.trainer import Trainer
from motion_transition.training.log import RESUMES, read_resumes, record_resume

TINY_MANIFOLD = dict(latent_size=4, hidden_size=16, experts=2, gate_hidden=8)
STEPS = 8   # N: stage 1 is 3 steps, so both halves of an interrupted run span a stage boundary or stage 2


def manifold_config(run_dir, **overrides):
    """A toy manifold run whose scheduled sampling and stage-2 warm-up both happen within STEPS."""
    base = dict(kind="manifold", run_dir=str(run_dir), seed=3, batch_size=4, stage1_iterations=3,
                stage2_iterations=STEPS - 3, ss_epochs=0.1, warmup_epochs=0.2, lr=1e-3, lr_final=1e-4,
                checkpoint_every=STEPS // 2, log_every=1, progress=False, model=TINY_MANIFOLD)
    return TrainConfig(**{**base, **overrides})


def log_rows(run_dir):
    """The log without its wall-clock column, the one thing two identical runs do not share."""
    with open(run_dir / "log.csv", newline="") as fh:
        return [{k: v for k, v in row.items() if k != "seconds"} for row in csv.DictReader(fh)]


def assert_same_parameters(a: Trainer, b: Trainer):
    sa, sb = a.model.state_dict(), b.model.state_dict()
    assert sa.keys() == sb.keys()
    for k in sa:
        assert torch.equal(sa[k], sb[k]), f"{k} differs"


def uninterrupted(data, tmp_path):
    trainer = Trainer(manifold_config(tmp_path / "straight"), data)
    trainer.run()
    assert trainer.step == STEPS
    return trainer


# --- resuming --------------------------------------------------------------------------------


class Crash(Exception):
    """Stands for the process dying (power cut, kill) in the middle of a run."""


def test_run_resumed_after_a_crash_is_bit_identical(data, tmp_path, monkeypatch):
    straight = uninterrupted(data, tmp_path)
    run_dir = tmp_path / "crashed"
    original = Trainer.sample_batch

    def dies_at_step_6(self, generator):
        # After the checkpoint at N/2 = 4 and two more logged steps, which the resume must drop.
        if self.step == 6:
            raise Crash()
        return original(self, generator)

    monkeypatch.setattr(Trainer, "sample_batch", dies_at_step_6)
    with pytest.raises(Crash):
        Trainer(manifold_config(run_dir), data).run()
    assert torch.load(run_dir / "checkpoint.pt", weights_only=True)["step"] == STEPS // 2
    monkeypatch.setattr(Trainer, "sample_batch", original)

    resumed = Trainer(manifold_config(run_dir), data)
    resumed.run()
    assert resumed.step == STEPS
    assert_same_parameters(straight, resumed)
    assert log_rows(run_dir) == log_rows(tmp_path / "straight")
    assert [int(r["step"]) for r in log_rows(run_dir)] == list(range(1, STEPS + 1))


def test_run_paused_with_stop_at_step_and_resumed_is_bit_identical(data, tmp_path):
    straight = uninterrupted(data, tmp_path)
    run_dir = tmp_path / "paused"
    first = Trainer(manifold_config(run_dir, stop_at_step=STEPS // 2), data)
    outcome = first.run()
    assert first.step == STEPS // 2 and not outcome["finished"]
    resumed = Trainer(manifold_config(run_dir), data)
    resumed.run()
    assert resumed.step == STEPS
    assert_same_parameters(straight, resumed)
    straight_opt, resumed_opt = straight.optimizer.state_dict()["state"], resumed.optimizer.state_dict()["state"]
    for k in straight_opt:
        for name, value in straight_opt[k].items():
            assert torch.equal(value, resumed_opt[k][name]), f"optimiser {k}.{name} differs"
    assert log_rows(run_dir) == log_rows(tmp_path / "straight")
    # The resume is recorded beside the log (a loss curve cannot show it), with the training
    # time the checkpoint carried; the run that went straight through records none.
    resumes = read_resumes(run_dir / RESUMES)
    assert [r["step"] for r in resumes] == [STEPS // 2]
    assert resumes[0]["seconds"] == round(first.elapsed, 2)
    assert read_resumes(tmp_path / "straight" / RESUMES) == []


def test_finished_run_returns_at_once(data, tmp_path):
    trainer = uninterrupted(data, tmp_path)
    again = Trainer(manifold_config(tmp_path / "straight"), data)
    outcome = again.run()
    assert outcome["finished"] and again.step == STEPS
    assert_same_parameters(trainer, again)
    assert read_resumes(tmp_path / "straight" / RESUMES) == []  # taking up a finished run is no resume


def test_a_record_of_resumes_that_is_not_one_is_refused_naming_it(tmp_path):
    record_resume(tmp_path, 40, 12.345, note="another host")
    record_resume(tmp_path, 80, 30.0)
    assert read_resumes(tmp_path / RESUMES) == [{"step": 40, "seconds": 12.35, "note": "another host"},
                                                 {"step": 80, "seconds": 30.0}]
    (tmp_path / RESUMES).write_text('{"step": 3}')
    with pytest.raises(ValueError, match="resumes.json: not a record of resumes"):
        read_resumes(tmp_path / RESUMES)


def test_a_run_folder_another_process_trains_is_refused_and_left_alone(data, tmp_path, hold_lock):
    # Two trainers on one folder would interleave their checkpoints and logs (a sweep stopped
    # by killing its parent leaves its spawned variant processes training on).
    run_dir = tmp_path / "busy"
    run_dir.mkdir()
    holder = hold_lock(run_dir / ".lock")
    with pytest.raises(TrainingError, match="being trained by another process"):
        Trainer(manifold_config(run_dir), data).run()
    assert sorted(path.name for path in run_dir.iterdir()) == [".lock"]
    holder.kill()
    holder.wait()
    assert Trainer(manifold_config(run_dir), data).run()["finished"]  # the holder is gone: it trains


# --- a non-finite loss -----------------------------------------------------------------------


def test_nan_in_a_batch_stops_training_and_keeps_the_checkpoint(data, tmp_path, monkeypatch):
    run_dir = tmp_path / "nan"
    config = manifold_config(run_dir, checkpoint_every=2)
    original = Trainer.sample_batch
    on_disk = {}

    def poisoned(self, generator):
        batch, n = original(self, generator)
        if self.step == 3:
            on_disk["sha256"] = file_sha256(self.checkpoint_path)  # the step-2 checkpoint, before the failure
            batch.lower_positions[0, 5, 1] = float("nan")
        return batch, n

    monkeypatch.setattr(Trainer, "sample_batch", poisoned)
    trainer = Trainer(config, data)
    with pytest.raises(TrainingError) as caught:
        trainer.run()
    message = str(caught.value)
    assert "non-finite" in message
    assert str(trainer.checkpoint_path) in message
    assert file_sha256(trainer.checkpoint_path) == on_disk["sha256"]
    checkpoint = torch.load(trainer.checkpoint_path, weights_only=True)
    assert checkpoint["step"] == 2
    model = load_manifold(trainer.checkpoint_path)
    assert all(torch.isfinite(p).all() for p in model.parameters())


# --- what a checkpoint carries ---------------------------------------------------------------


def test_checkpoint_carries_config_step_stage_optimiser_rng_and_loss_scales(data, tmp_path):
    config = manifold_config(tmp_path / "ckpt", stage1_iterations=2, stage2_iterations=2)
    trainer = Trainer(config, data)
    trainer.run()
    ckpt = torch.load(trainer.checkpoint_path, weights_only=True)
    assert ckpt["kind"] == "manifold"
    assert ckpt["train_config"] == dataclasses.asdict(config)
    assert ckpt["model_config"] == dataclasses.asdict(ManifoldConfig(**TINY_MANIFOLD))
    assert ckpt["step"] == 4 and ckpt["stage"] == 2
    assert len(ckpt["optimizer"]["state"]) == len(list(trainer.model.parameters()))
    assert ckpt["optimizer"]["param_groups"][0]["amsgrad"] is True
    assert set(ckpt["rng"]) == {"torch", "generator", "numpy", "python"}
    assert torch.equal(ckpt["rng"]["generator"], trainer.generator.get_state())
    assert set(ckpt["loss_scales"]) == {"rec", "kl", "foot", "bone"}
    assert all(v > 0 and v == v for v in ckpt["loss_scales"].values())
    # The normalisation statistics live in the model's buffers, hence in the checkpoint.
    assert torch.equal(ckpt["model"]["cond_norm.std"], trainer.model.cond_norm.std)
    # Resuming restores what was stored.
    fresh = Trainer(config, data)
    fresh.load_checkpoint()
    assert fresh.step == 4 and fresh.stage == 2 and fresh.loss_scales == trainer.loss_scales
    assert torch.equal(fresh.generator.get_state(), trainer.generator.get_state())


def test_stage1_file_loads_as_the_manifold_at_the_stage_boundary(data, tmp_path):
    paused = Trainer(manifold_config(tmp_path / "boundary", stop_at_step=3), data)
    paused.run()
    stage1 = load_manifold(tmp_path / "boundary" / "stage1.pt")
    for k, v in stage1.state_dict().items():
        assert torch.equal(v, paused.model.state_dict()[k]), k


def test_export_writes_no_optimiser_state(data, tmp_path):
    trainer = Trainer(manifold_config(tmp_path / "export", stage1_iterations=1, stage2_iterations=1), data)
    trainer.run()
    path = tmp_path / "release" / "manifold.pt"
    sha256 = trainer.export(path)
    assert sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    (path.parent / "other.pt").write_bytes(b"x")
    trainer.export(path.parent / "other.pt")  # a second release: one line each, sorted, `sha256sum -c` form
    assert (path.parent / "SHA256SUMS").read_text() == (
        f"{sha256}  manifold.pt\n{hashlib.sha256((path.parent / 'other.pt').read_bytes()).hexdigest()}  other.pt\n")
    released = torch.load(path, weights_only=True)
    assert "optimizer" not in released and "rng" not in released
    assert released["train_config"] == dataclasses.asdict(trainer.config) and released["step"] == 2
    model = load_manifold(path)
    for k, v in trainer.model.state_dict().items():
        assert torch.equal(model.state_dict()[k], v), k


def test_a_non_finite_gradient_stops_training_before_it_reaches_weights_or_a_checkpoint(data, tmp_path, monkeypatch):
    # The loss stays finite; one gradient does not (as an overflow in backward would give).
    run_dir = tmp_path / "nan-grad"
    trainer = Trainer(manifold_config(run_dir, checkpoint_every=2), data)
    first = next(p for p in trainer.model.parameters() if p.requires_grad)
    first.register_hook(lambda g: g * float("nan") if trainer.step == 3 else g)
    with pytest.raises(TrainingError, match="non-finite gradient at step 3"):
        trainer.run()
    assert torch.load(run_dir / "checkpoint.pt", weights_only=True)["step"] == 2
    assert all(torch.isfinite(p).all() for p in trainer.model.parameters())


def test_stage1_checkpoint_is_the_model_at_the_stage_boundary(data, tmp_path):
    run_dir = tmp_path / "stages"
    trainer = Trainer(manifold_config(run_dir, stop_at_step=3), data)   # stage 1 is 3 steps
    trainer.run()
    stage1 = torch.load(run_dir / "stage1.pt", weights_only=True)
    assert stage1["step"] == 3 and "optimizer" not in stage1
    for k, v in trainer.model.state_dict().items():
        assert torch.equal(stage1["model"][k], v), k


def test_a_stage1_checkpoint_resumes_under_another_stage2_recipe_and_a_stage2_one_does_not(data, tmp_path):
    run_dir = tmp_path / "shared-stage1"
    Trainer(manifold_config(run_dir, stop_at_step=3), data).run()   # the end of stage 1
    other = Trainer(manifold_config(run_dir, stage2_lr=2e-4, warmup_epochs=0.4), data)
    other.load_checkpoint()
    assert other.step == 3
    with pytest.raises(TrainingError, match="ss_epochs"):   # a stage-1 setting still may not change
        Trainer(manifold_config(run_dir, ss_epochs=0.2), data).load_checkpoint()
    Trainer(manifold_config(run_dir, stop_at_step=4), data).run()   # now in stage 2
    with pytest.raises(TrainingError, match="stage2_lr"):
        Trainer(manifold_config(run_dir, stage2_lr=2e-4), data).load_checkpoint()


def test_atomic_writes_respect_the_umask(tmp_path):
    import os

    from motion_transition.util import atomic

    before = os.umask(0o022)
    try:
        atomic.write_text(tmp_path / "a.json", "{}")
        atomic.torch_save({"x": 1}, tmp_path / "b.pt")
    finally:
        os.umask(before)
    assert (tmp_path / "a.json").stat().st_mode & 0o777 == 0o644
    assert (tmp_path / "b.pt").stat().st_mode & 0o777 == 0o644


def test_two_sampler_runs_of_one_configuration_are_bit_equal(data, tmp_path):
    # The ablation sweeps compare variants by effects of a few per cent: two runs of the same
    # settings must not differ at all, whatever folder they run in.
    Trainer(manifold_config(tmp_path / "manifold"), data).run()
    toy_sampler = dict(encoder_hidden=16, encoding_size=8, lstm_size=16, decoder_hidden=(16, 8), time_embedding_size=8)
    runs = []
    for name in ("first", "second"):
        config = TrainConfig(kind="sampler", run_dir=str(tmp_path / name), seed=1, batch_size=4, iterations=6,
                             log_every=1, checkpoint_every=3, progress=False, model=toy_sampler,
                             manifold_checkpoint=str(tmp_path / "manifold" / "checkpoint.pt"))
        trainer = Trainer(config, data)
        trainer.run()
        runs.append(trainer)
    assert log_rows(tmp_path / "first") == log_rows(tmp_path / "second")
    assert_same_parameters(*runs)


# --- the command line checks its fields first (issue 31, item 10) ------------------------------


def _train_cli(argv, capsys):
    """``python -m motion_transition.train`` in this process: ``(status, stderr lines)``."""
    from motion_transition.training import cli

    status = cli.main(argv)
    return status, capsys.readouterr().err.splitlines()


@pytest.mark.parametrize("setting, line", [
    ("batch_size=0", "train: --set: batch_size = 0: expected a positive integer"),
    ("batch_size=abc", 'train: --set: batch_size = "abc": expected an integer'),
    ("batch_size=4.5", "train: --set: batch_size = 4.5: expected an integer"),
    ("lr=true", "train: --set: lr = true: expected a finite number"),
    ("iterations=-3", "train: --set: iterations = -3: expected a positive integer"),
    ("seed=-1", "train: --set: seed = -1: expected an integer >= 0"),
    ("precision=half", "train: --set: precision = \"half\": expected one of auto, float32, bfloat16"),
    ("betas=[0.9]", "train: --set: betas = [0.9]: expected two numbers in [0, 1), as [0.5, 0.9]"),
    ('model={"latent_size": 0}', "train: --set: model.latent_size = 0: expected a positive integer"),
    ("min_transition=40", "train: --set: min_transition = 40: expected at most max_transition (30)"),
    ("bogus=1", "train: --set: unknown TrainConfig fields: bogus"),
])
def test_the_training_command_refuses_a_bad_field_in_one_line_before_any_work(setting, line, capsys, monkeypatch):
    from motion_transition.training import cli

    monkeypatch.setattr(cli, "train", lambda config: pytest.fail("trained despite a bad field"))
    assert _train_cli(["--set", setting], capsys) == (2, [line])


def test_the_training_command_names_every_bad_field_and_where_it_was_given(tmp_path, capsys):
    import json

    config = tmp_path / "run.json"
    config.write_text(json.dumps({"batch_size": 0, "log_every": "often", "kind": "manifold"}))
    status, lines = _train_cli(["--config", str(config), "--set", "window=0"], capsys)
    assert status == 2
    assert lines == [f"train: {config}: batch_size = 0: expected a positive integer",
                     f'train: {config}: log_every = "often": expected an integer',
                     "train: --set: window = 0: expected a positive integer"]


@pytest.mark.parametrize("content, problem", [
    (None, "no such file"),
    ('{"batch_size": 4,', "not valid JSON (Expecting property name enclosed in double quotes at line 1, column 18)"),
    ("[4]", "expected a JSON object of TrainConfig fields, found a list"),
])
def test_a_missing_or_malformed_config_file_is_one_line(tmp_path, capsys, content, problem):
    config = tmp_path / "run.json"
    if content is not None:
        config.write_text(content)
    assert _train_cli(["--config", str(config)], capsys) == (2, [f"train: --config {config}: {problem}"])


def test_a_bad_set_is_one_line(capsys):
    assert _train_cli(["--set", "batch_size"], capsys) == (2, ["train: --set 'batch_size': expected KEY=VALUE"])


def test_good_fields_reach_the_trainer_as_a_train_config(tmp_path, capsys, monkeypatch):
    import json

    from motion_transition.training import cli

    reached = []
    monkeypatch.setattr(cli, "train", lambda config: reached.append(config) or {"step": 0})
    config = tmp_path / "run.json"
    config.write_text(json.dumps(dataclasses.asdict(manifold_config(tmp_path / "run"))))   # a run's config.json
    assert cli.main(["--config", str(config), "--set", "betas=[0.9, 0.999]", "--set", "lr=1"]) == 0
    (trained,) = reached
    assert trained == manifold_config(tmp_path / "run", betas=(0.9, 0.999), lr=1)


def test_the_command_line_runs_as_a_module_without_a_traceback(tmp_path):
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-m", "motion_transition.train", "--set", "batch_size=0"],
                          capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr.splitlines() == ["train: --set: batch_size = 0: expected a positive integer"]


def test_the_split_choices_are_the_data_sets_splits():
    from motion_transition.data.datasets import SPLITS
    from motion_transition.training.config import CHOICES

    assert CHOICES["split"] == SPLITS


def test_a_default_that_the_given_fields_contradict_is_named_without_an_origin(capsys):
    status, lines = _train_cli(["--set", "kind=sampler", "--set", "max_transition=45"], capsys)
    assert (status, lines) == (2, ["train: window = 50: expected at least context_frames + max_transition + 1 "
                                   "= 56 frames"])
