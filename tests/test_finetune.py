"""Fine-tuning from released or trained weights (``TrainConfig.init_checkpoint``,
:mod:`motion_transition.training.finetune`) on the tiny synthetic data set of conftest: a
fine-tune starts at its init checkpoint's weights, statistics and loss scales with its step
counter at 0, refuses another skeleton (naming the joints) and a checkpoint of the other kind
in one line before any training, and resumes from its own run."""

from __future__ import annotations

import dataclasses
import json
import shutil

import numpy as np
import pytest
import torch

from motion_transition.data.skeleton import Skeleton
from motion_transition.models.checkpoints import load_manifold, safe_load
from motion_transition.training import finetune, trainer as trainer_module
from motion_transition.training.config import TrainConfig, TrainingError, config_problems
from motion_transition.training.trainer import Trainer
from motion_transition.util import atomic

TINY_MANIFOLD = dict(latent_size=4, hidden_size=16, experts=2, gate_hidden=8)
TINY_SAMPLER = dict(encoder_hidden=16, encoding_size=8, lstm_size=16, decoder_hidden=(16, 8), time_embedding_size=8)


def manifold_config(run_dir, **overrides) -> TrainConfig:
    base = dict(kind="manifold", run_dir=str(run_dir), seed=3, batch_size=4, stage1_iterations=2, stage2_iterations=2,
                ss_epochs=0.1, warmup_epochs=0.2, lr=1e-3, lr_final=1e-4, checkpoint_every=2, log_every=1,
                progress=False, model=TINY_MANIFOLD)
    return TrainConfig(**{**base, **overrides})


def sampler_config(run_dir, **overrides) -> TrainConfig:
    base = dict(kind="sampler", run_dir=str(run_dir), seed=1, batch_size=4, iterations=3, log_every=1,
                checkpoint_every=2, progress=False, model=TINY_SAMPLER)
    return TrainConfig(**{**base, **overrides})


def finetuned(config: TrainConfig, init, **overrides) -> TrainConfig:
    """``config`` as a fine-tune of ``init``: no model fields of its own (they are the init's)."""
    return dataclasses.replace(config, init_checkpoint=str(init), model={}, **overrides)


@pytest.fixture(scope="module")
def inits(data, tmp_path_factory):
    """A tiny trained manifold and a tiny sampler trained on it (their runs' checkpoint.pt)."""
    base = tmp_path_factory.mktemp("inits")
    Trainer(manifold_config(base / "manifold"), data).run()
    manifold = base / "manifold" / "checkpoint.pt"
    Trainer(sampler_config(base / "sampler", manifold_checkpoint=str(manifold)), data).run()
    return {"manifold": manifold, "sampler": base / "sampler" / "checkpoint.pt"}


def same_state(a: dict, b: dict, keys=None):
    keys = sorted(a) if keys is None else keys
    return all(torch.equal(a[k].cpu(), b[k].cpu()) for k in keys)


def first_loss_with_weights_of(config: TrainConfig, data, model_state: dict, loss_scales: dict, manifold_state=None):
    """The loss of the first step of a run from scratch of ``config`` whose weights are replaced
    by ``model_state`` (and the sampler's manifold by ``manifold_state``) before that step."""
    reference = Trainer(config, data)
    if manifold_state is not None:
        reference.model.manifold.load_state_dict(manifold_state)
    reference.model.load_state_dict(model_state, strict=manifold_state is None)
    reference.loss_scales = dict(loss_scales)
    return reference.train_step()[0]


# --- it starts where its init checkpoint ended -------------------------------------------------


def test_a_manifold_fine_tune_starts_at_the_init_weights_statistics_and_loss_scales(data, inits, tmp_path):
    init = safe_load(inits["manifold"])
    fine = Trainer(finetuned(manifold_config(tmp_path / "ft"), inits["manifold"]), data)
    state = fine.model.state_dict()
    assert same_state(state, init["model"]) and state.keys() == init["model"].keys()
    assert fine.step == 0 and fine.loss_scales == init["loss_scales"]
    # The statistics are the init checkpoint's (test_recompute_... tells keeping from recomputing).
    assert same_state(finetune.normalisation(state, fine.model), init["model"],
                      ["cond_norm.mean", "cond_norm.std", "hip_velocity_norm.std", "out_norm.mean", "out_norm.std"])
    # The loss at step 0 is the init model's on the same batch, and not a fresh network's.
    scratch_config = manifold_config(tmp_path / "scratch")
    loss = fine.train_step()[0]
    assert loss == first_loss_with_weights_of(scratch_config, data, init["model"], init["loss_scales"])
    scratch = Trainer(scratch_config, data)
    scratch.loss_scales = dict(init["loss_scales"])
    assert scratch.train_step()[0] != loss


def test_a_fine_tune_is_a_run_of_its_own_with_its_step_counter_at_zero_and_a_record(data, inits, tmp_path):
    run_dir = tmp_path / "ft"
    config = finetuned(manifold_config(run_dir), inits["manifold"])
    outcome = Trainer(config, data).run()
    assert outcome["step"] == 4 and outcome["finished"]   # its own stage1 + stage2 iterations, from 0
    rows = (run_dir / "log.csv").read_text().splitlines()
    assert rows[1].split(",")[0] == "1" and len(rows) == 5
    ckpt = safe_load(run_dir / "checkpoint.pt")
    record = ckpt["init"]
    assert record["path"] == str(inits["manifold"]) and record["sha256"] == atomic.file_sha256(inits["manifold"])
    assert record["kind"] == "manifold" and record["step"] == safe_load(inits["manifold"])["step"]
    assert record["statistics"] == "keep" and "starts at 0" in record["step_counter"]
    assert json.loads((run_dir / finetune.RECORD_FILE).read_text()) == record == outcome["init"]
    assert ckpt["step"] == 4 and ckpt["train_config"]["init_checkpoint"] == str(inits["manifold"])
    # The model fields are the init's, written out in the run's config.
    assert ckpt["train_config"]["model"] == {**safe_load(inits["manifold"])["model_config"]}
    assert json.loads((run_dir / "config.json").read_text())["init_checkpoint"] == str(inits["manifold"])
    # A release of it says what it started from, and loads as any manifold.
    released = tmp_path / "release" / "manifold.pt"
    Trainer(config, data).export(released)
    assert safe_load(released)["init"] == record
    load_manifold(released)


def test_a_sampler_fine_tune_starts_at_the_init_sampler_on_its_manifold(data, inits, tmp_path):
    init = safe_load(inits["sampler"])
    fine = Trainer(finetuned(sampler_config(tmp_path / "ft"), inits["sampler"]), data)
    own = {k: v for k, v in fine.model.state_dict().items() if not k.startswith("manifold.")}
    assert own.keys() == init["model"].keys() and same_state(own, init["model"])
    assert same_state(fine.model.manifold.state_dict(), init["manifold"])   # no manifold_checkpoint: the init's
    assert same_state(finetune.normalisation(own, fine.model), init["model"],
                      ["state_norm.mean", "target_norm.std", "offset_norm.mean", "out_norm.std"])
    assert fine.finetune.record["manifold"]["sha256"] == atomic.file_sha256(inits["sampler"])
    loss = fine.train_step()[0]
    reference = sampler_config(tmp_path / "ref", manifold_checkpoint=str(inits["manifold"]))
    assert loss == first_loss_with_weights_of(reference, data, init["model"], init["loss_scales"], init["manifold"])


def test_a_sampler_fine_tune_runs_on_a_manifold_fine_tuned_with_the_kept_statistics(data, inits, tmp_path):
    Trainer(finetuned(manifold_config(tmp_path / "m"), inits["manifold"]), data).run()
    manifold = tmp_path / "m" / "checkpoint.pt"
    config = finetuned(sampler_config(tmp_path / "s"), inits["sampler"], manifold_checkpoint=str(manifold))
    trainer = Trainer(config, data)
    assert same_state(trainer.model.manifold.state_dict(), safe_load(manifold)["model"])
    assert trainer.finetune.record["manifold"] == {"path": str(manifold), "sha256": atomic.file_sha256(manifold)}
    assert trainer.run()["step"] == 3


def test_a_manifold_of_another_normalisation_is_refused_unless_the_sampler_recomputes(data, inits, tmp_path):
    other = safe_load(inits["manifold"])
    other["model"]["cond_norm.mean"] = other["model"]["cond_norm.mean"] + 1.0
    path = tmp_path / "other-manifold.pt"
    atomic.torch_save(other, path)
    config = finetuned(sampler_config(tmp_path / "s"), inits["sampler"], manifold_checkpoint=str(path))
    with pytest.raises(TrainingError, match=r"another normalisation \(cond_norm\) than the manifold") as refused:
        Trainer(config, data)
    assert "\n" not in str(refused.value)
    recomputed = Trainer(dataclasses.replace(config, finetune_statistics="recompute"), data)
    assert recomputed.finetune.record["statistics"] == "recompute"
    assert same_state(recomputed.model.manifold.state_dict(), other["model"])


def test_recompute_takes_the_statistics_from_this_runs_windows(data, inits, tmp_path):
    # The init's statistics altered, so that keeping and recomputing them differ.
    altered = safe_load(inits["manifold"])
    altered["model"]["out_norm.std"] = altered["model"]["out_norm.std"] * 2
    path = tmp_path / "altered.pt"
    atomic.torch_save(altered, path)
    kept = Trainer(finetuned(manifold_config(tmp_path / "keep"), path), data)
    recomputed = Trainer(finetuned(manifold_config(tmp_path / "re"), path, finetune_statistics="recompute"), data)
    scratch = Trainer(manifold_config(tmp_path / "scratch"), data)
    assert torch.equal(kept.model.out_norm.std, altered["model"]["out_norm.std"])
    assert torch.equal(recomputed.model.out_norm.std, scratch.model.out_norm.std)
    # Only the statistics are recomputed: the weights are the init's.
    statistics = finetune.normalisation(altered["model"], recomputed.model)
    weights = [k for k in altered["model"] if k not in statistics]
    assert weights and same_state(recomputed.model.state_dict(), altered["model"], weights)


# --- same skeleton or refuse ---------------------------------------------------------------------


def _with_skeleton(data, names=None, drop=None, scale_bone=None):
    """``data`` with a joint renamed (``names``), a leaf joint dropped or one bone lengthened."""
    sk = data.skeleton
    names, parents, offsets, quats = list(names or sk.names), sk.parents.copy(), sk.offsets.copy(), data.local_quats
    if scale_bone:
        offsets[sk.names.index(scale_bone)] *= 1.5
    if drop:
        j = sk.names.index(drop)
        assert j not in parents, "only a leaf"
        keep = [i for i in range(sk.num_joints) if i != j]
        names, offsets, quats = [names[i] for i in keep], offsets[keep], quats[:, keep]
        parents = np.asarray([p - (p > j) for p in parents[keep]])
    skeleton = Skeleton(names, parents, offsets, end_sites={})
    return dataclasses.replace(data, skeleton=skeleton, local_quats=quats)


@pytest.mark.parametrize("change, named", [
    (dict(names="rename"), ["'Head'", "'Head2'"]),
    (dict(drop="RightHand"), ["'RightHand'", "missing from the data"]),
    (dict(scale_bone="LeftForeArm"), ["LeftForeArm"]),
])
def test_another_skeleton_is_refused_in_one_line_naming_the_joints_before_any_training(data, inits, tmp_path,
                                                                                    monkeypatch, change, named):
    if change.get("names") == "rename":
        change = dict(names=[("Head2" if n == "Head" else n) for n in data.skeleton.names])
    other = _with_skeleton(data, **change)
    monkeypatch.setattr(trainer_module, "training_frames", lambda *a, **k: pytest.fail("windows cut before the check"))
    run_dir = tmp_path / "refused"
    with pytest.raises(TrainingError, match="was trained on another skeleton") as refused:
        Trainer(finetuned(manifold_config(run_dir), inits["manifold"]), other)
    message = str(refused.value)
    assert "\n" not in message and all(part in message for part in named), message
    assert "init_checkpoint empty" in message
    assert not run_dir.exists()


def test_data_of_another_skeleton_trains_from_scratch_with_the_same_command(data, tmp_path):
    other = _with_skeleton(data, names=[("Head2" if n == "Head" else n) for n in data.skeleton.names])
    outcome = Trainer(manifold_config(tmp_path / "scratch", stage1_iterations=1, stage2_iterations=1), other).run()
    assert outcome["finished"] and "init" not in outcome


def test_the_same_skeleton_passes_the_check():
    from motion_transition.data.synthetic import synthetic_skeleton

    skeleton = Skeleton(*synthetic_skeleton())
    assert finetune.skeleton_difference(skeleton, Skeleton.from_dict(skeleton.to_dict())) is None
    slightly = Skeleton(skeleton.names, skeleton.parents, skeleton.offsets * 1.02)   # within the tolerance
    assert finetune.skeleton_difference(slightly, skeleton) is None


# --- kinds, architecture, safety -------------------------------------------------------------------


@pytest.mark.parametrize("kind, given", [("manifold", "sampler"), ("sampler", "manifold")])
def test_an_init_checkpoint_of_the_wrong_kind_is_refused_in_one_line(data, inits, tmp_path, kind, given):
    config = manifold_config(tmp_path / "r") if kind == "manifold" else sampler_config(tmp_path / "r")
    with pytest.raises(TrainingError) as refused:
        Trainer(finetuned(config, inits[given]), data)
    assert str(refused.value) == (f"init_checkpoint: {inits[given]} is a {given} checkpoint, not a {kind} checkpoint; "
                                  f"a {kind} run starts from a {kind} checkpoint of the same skeleton")


def test_a_model_field_other_than_the_init_checkpoints_is_refused(data, inits, tmp_path):
    config = dataclasses.replace(manifold_config(tmp_path / "r"), init_checkpoint=str(inits["manifold"]),
                                 model={**TINY_MANIFOLD, "latent_size": 8})
    with pytest.raises(TrainingError, match=r"model.latent_size = 8 \(the checkpoint's: 4\)"):
        Trainer(config, data)
    # The same fields as the checkpoint's are no difference.
    Trainer(dataclasses.replace(config, model=TINY_MANIFOLD), data)


def test_an_init_checkpoint_changed_since_its_release_is_refused(data, inits, tmp_path):
    release = tmp_path / "release" / "manifold.pt"
    release.parent.mkdir()
    shutil.copy(inits["manifold"], release)
    from motion_transition.models.checkpoints import record_release

    record_release(release)
    altered = safe_load(release)
    altered["model"]["cond_norm.mean"] += 1.0
    atomic.torch_save(altered, release)
    with pytest.raises(TrainingError, match="does not match its SHA-256"):
        Trainer(finetuned(manifold_config(tmp_path / "r"), release), data)


def test_an_init_checkpoint_naming_code_is_refused_without_running_it(data, tmp_path):
    import os

    marker = tmp_path / "PWNED"

    class Payload:
        def __reduce__(self):
            return os.system, (f"touch {marker}",)

    path = tmp_path / "evil.pt"
    torch.save({"kind": "manifold", "model": Payload()}, path)
    with pytest.raises(TrainingError, match="names posix.system, which no checkpoint of this project holds; refused"):
        Trainer(finetuned(manifold_config(tmp_path / "r"), path), data)
    assert not marker.exists()


# --- resuming and budgets ------------------------------------------------------------------------


def test_a_resumed_fine_tune_resumes_from_its_own_run_not_the_init(data, inits, tmp_path):
    init = tmp_path / "init.pt"
    shutil.copy(inits["manifold"], init)
    straight = Trainer(finetuned(manifold_config(tmp_path / "straight"), init), data)
    straight.run()
    paused = finetuned(manifold_config(tmp_path / "paused"), init)
    Trainer(dataclasses.replace(paused, stop_at_step=2), data).run()
    record = json.loads((tmp_path / "paused" / finetune.RECORD_FILE).read_text())
    init.unlink()   # the init file is not read again
    resumed = Trainer(paused, data)
    assert resumed.finetune.resuming
    outcome = resumed.run()
    assert outcome["step"] == 4 and outcome["init"] == record
    assert same_state(resumed.model.state_dict(), straight.model.state_dict())
    # Another init file for the same run folder is another run.
    with pytest.raises(TrainingError, match="is a fine-tune of .*init.pt, not of"):
        Trainer(finetuned(manifold_config(tmp_path / "paused"), inits["manifold"]), data)
    with pytest.raises(TrainingError, match=r"trained with other settings \(init_checkpoint\)"):
        Trainer(manifold_config(tmp_path / "paused"), data).run()   # the same folder as a run from scratch


def test_the_folder_of_a_run_from_scratch_does_not_turn_into_a_fine_tune(data, inits, tmp_path):
    Trainer(manifold_config(tmp_path / "scratch", stage1_iterations=1, stage2_iterations=1), data).run()
    with pytest.raises(TrainingError, match="is a run from scratch, not of"):
        Trainer(finetuned(manifold_config(tmp_path / "scratch"), inits["manifold"]), data)


def test_a_fine_tune_keeps_to_its_iterations_and_minutes(data, inits, tmp_path):
    outcome = Trainer(finetuned(sampler_config(tmp_path / "it", iterations=2), inits["sampler"]), data).run()
    assert outcome["step"] == 2 and outcome["finished"]
    budget = finetuned(sampler_config(tmp_path / "min", iterations=100), inits["sampler"], max_minutes=1e-9)
    outcome = Trainer(budget, data).run()
    assert outcome["stopped_by_budget"] and outcome["step"] == 0 and not outcome["finished"]


# --- the command line ---------------------------------------------------------------------------


def test_the_statistics_policy_is_checked_before_any_work():
    assert [p.text for p in config_problems({"finetune_statistics": "recompute"})] == [
        'finetune_statistics = "recompute": only a fine-tune (init_checkpoint) reads it']
    assert [p.text for p in config_problems({"init_checkpoint": "x.pt", "finetune_statistics": "mean"})] == [
        'finetune_statistics = "mean": expected one of keep, recompute']
    assert config_problems({"init_checkpoint": "x.pt", "finetune_statistics": "recompute"}) == []


def test_the_training_command_fine_tunes_and_refuses_the_wrong_kind_in_one_line(data, inits, tmp_path, capsys,
                                                                                 monkeypatch):
    from motion_transition.training import cli

    monkeypatch.setattr(trainer_module, "load_motion_data", lambda *a, **k: data)
    argv = ["--set", "kind=manifold", "--set", f"run_dir={tmp_path / 'cli'}", "--set", "batch_size=4",
            "--set", "stage1_iterations=1", "--set", "stage2_iterations=1", "--set", "progress=false",
            "--set", f"init_checkpoint={inits['sampler']}"]
    assert cli.main(argv) == 1
    assert capsys.readouterr().err.splitlines() == [
        f"train: init_checkpoint: {inits['sampler']} is a sampler checkpoint, not a manifold checkpoint; "
        f"a manifold run starts from a manifold checkpoint of the same skeleton"]
    assert cli.main(argv[:-1] + [f"init_checkpoint={inits['manifold']}"]) == 0
    assert json.loads(capsys.readouterr().out)["init"]["sha256"] == atomic.file_sha256(inits["manifold"])


# --- the finetune profile ---------------------------------------------------------------------------


def test_the_finetune_profile_is_offered_exactly_when_the_training_notebooks_can_receive_it():
    from motion_transition.study import profiles
    from motion_transition.study.notebooks import parameter_defaults
    from motion_transition.study.runner import REPO_ROOT

    needed = profiles.FINETUNE_NOTEBOOK_PARAMETERS
    declared = all(set(names) <= set(parameter_defaults(REPO_ROOT / "notebooks" / f"{name}.py"))
                   for name, names in needed.items())
    assert ("finetune" in profiles.PROFILES) == declared


def test_the_finetune_profile_starts_from_the_released_weights_on_a_short_budget():
    from motion_transition.models.checkpoints import read_checkpoint
    from motion_transition.study import profiles

    spec = profiles.FINETUNE_PROFILE
    full = profiles.PROFILES["full"]
    for name, kind in (("01_manifold", "manifold"), ("02_sampler", "sampler")):
        params = profiles.expand_paths({**spec["common"], **spec["notebooks"][name]}, spec["common"]["dataset"])
        assert params["init_checkpoint"] == f"checkpoints/bandai-namco-2/{kind}.pt"
        assert read_checkpoint(params["init_checkpoint"], kind)["dataset"] == "bandai-namco-2"
        assert params["finetune_statistics"] == "keep"
        assert 0 < params["max_minutes"] <= 15
        assert params["release_checkpoint"] == ""   # never over the released weights
        assert params["run_dir"] != profiles.expand_paths(full["notebooks"][name], "bandai-namco-2")["run_dir"]
        fields = {k: v for k, v in params.items() if k in {f.name for f in dataclasses.fields(TrainConfig)}}
        assert config_problems({**fields, "kind": kind}) == []
    manifold = spec["notebooks"]["01_manifold"]
    assert manifold["stage1_iterations"] + manifold["stage2_iterations"] <= 1000
    assert spec["notebooks"]["02_sampler"]["iterations"] <= 500
    sampler = profiles.expand_paths(spec["notebooks"]["02_sampler"], "bandai-namco-2")
    assert sampler["manifold_checkpoint"] == profiles.expand_paths(manifold, "bandai-namco-2")["run_dir"] + \
        "/checkpoint.pt"
