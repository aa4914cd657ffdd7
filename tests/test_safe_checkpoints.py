"""Loading a checkpoint or a cache runs no code in it, a damaged checkpoint is refused in one line,
and a writer never replaces what is not a regular file (issue 31, items 1, 2, 4 and 5)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from motion_transition.models import convert as checkpoint_convert
from motion_transition.data import datasets
from motion_transition.inference.cli import main as transition_main
from motion_transition.inference.transition import TransitionGenerator
from motion_transition.models import checkpoints
from motion_transition.training.config import TrainConfig, TrainingError
from motion_transition.training.trainer import Trainer
from motion_transition.util import atomic

TOY_MANIFOLD = dict(latent_size=4, hidden_size=16, experts=2, gate_hidden=8)
TOY_SAMPLER = dict(encoder_hidden=16, encoding_size=8, lstm_size=16, decoder_hidden=(16, 8), time_embedding_size=8)
RELEASED = Path(__file__).resolve().parents[1] / "checkpoints"


class Payload:
    """What a hostile checkpoint carries: unpickling it runs ``touch MARKER``."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


@pytest.fixture(scope="module")
def toy(data, tmp_path_factory):
    base = tmp_path_factory.mktemp("runs")
    manifold = Trainer(TrainConfig(kind="manifold", run_dir=str(base / "m"), stage1_iterations=2, stage2_iterations=1,
                                   batch_size=4, progress=False, model=TOY_MANIFOLD), data)
    manifold.run()
    sampler = Trainer(TrainConfig(kind="sampler", run_dir=str(base / "s"), iterations=2, batch_size=2, progress=False,
                                  manifold_checkpoint=str(base / "m" / "checkpoint.pt"), model=TOY_SAMPLER), data)
    sampler.run()
    release = base / "release" / "sampler.pt"
    sampler.export(release)
    return {"sampler": release, "training": base / "s" / "checkpoint.pt", "base": base}


def _clip(data, path, frames):
    from motion_transition.inference.cli import write_clip_bvh

    quats, roots = data.clip_frames(0)
    write_clip_bvh(path, data.skeleton, quats.numpy()[:frames], roots.numpy()[:frames])


def _transition(checkpoint, data, tmp_path, out_name="out.bvh"):
    _clip(data, tmp_path / "a.bvh", 40)
    _clip(data, tmp_path / "b.bvh", 5)
    return transition_main(["--checkpoint", str(checkpoint), "--context", str(tmp_path / "a.bvh"), "--target",
                            str(tmp_path / "b.bvh"), "--frames", "8", "--out", str(tmp_path / out_name)])


# --------------------------------------------------------------------------- item 1: no code runs


def test_a_checkpoint_that_would_run_code_is_refused_and_runs_nothing(data, tmp_path, capsys):
    marker = tmp_path / "PWNED"
    evil = tmp_path / "evil.pt"
    torch.save({"kind": Payload(marker)}, evil)
    rc = _transition(evil, data, tmp_path)
    assert rc != 0 and not marker.exists()
    err = capsys.readouterr().err
    assert "posix.system" in err or "os.system" in err
    assert "refused" in err and len(err.strip().splitlines()) == 1


def test_the_payload_inside_a_real_checkpoint_is_refused_too(toy, data, tmp_path, capsys):
    marker = tmp_path / "PWNED"
    ckpt = torch.load(toy["sampler"], weights_only=True)
    ckpt["note"] = Payload(marker)
    planted = tmp_path / "sampler.pt"
    torch.save(ckpt, planted)
    assert _transition(planted, data, tmp_path) != 0
    assert not marker.exists()
    with pytest.raises(checkpoints.CheckpointError, match="refused"):
        TransitionGenerator.from_checkpoint(planted)
    assert not marker.exists()


def test_resuming_a_planted_training_checkpoint_runs_nothing(toy, data, tmp_path):
    marker = tmp_path / "PWNED"
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    ckpt = torch.load(toy["training"], weights_only=True)
    ckpt["rng"]["python"] = Payload(marker)
    torch.save(ckpt, run_dir / "checkpoint.pt")
    trainer = Trainer(TrainConfig(kind="sampler", run_dir=str(run_dir), iterations=3, batch_size=2, progress=False,
                                  manifold_checkpoint=str(toy["base"] / "m" / "checkpoint.pt"), model=TOY_SAMPLER), data)
    with pytest.raises(TrainingError, match="refused"):
        trainer.run()
    assert not marker.exists()


def test_a_planted_data_set_cache_is_rebuilt_not_unpickled(tmp_path, capsys):
    from motion_transition.data.synthetic import generate_synthetic

    source = tmp_path / "set"
    generate_synthetic(source, clips_per_subject=1, frames_per_clip=40)
    cache_dir = tmp_path / "cache"
    first = datasets.load_motion_data("synthetic", source, cache_dir=cache_dir)
    marker = tmp_path / "PWNED"
    cache = datasets.cache_path("synthetic", source, cache_dir)
    torch.save({"manifest": Payload(marker)}, cache)
    again = datasets.load_motion_data("synthetic", source, cache_dir=cache_dir)
    assert not marker.exists()
    assert "rebuilding" in capsys.readouterr().out
    assert torch.equal(first.local_quats, again.local_quats)
    torch.load(cache, weights_only=True)  # what it wrote back is plain


def test_training_and_released_checkpoints_hold_only_tensors_and_plain_values(toy):
    for path in (toy["sampler"], toy["training"]):
        ckpt = torch.load(path, weights_only=True)  # no allow-list: nothing but tensors and plain values
        assert type(ckpt["torch_version"]) is str
    assert isinstance(torch.load(toy["training"], weights_only=True)["rng"]["numpy"]["keys"], torch.Tensor)
    for path in sorted(RELEASED.rglob("*.pt")):
        torch.load(path, weights_only=True)


def test_a_resumed_run_continues_numpy_s_random_stream(toy, data):
    """The RNG state is stored as a tensor now; resuming must still restore it exactly."""
    from motion_transition.training.checkpointing import numpy_rng_state, set_numpy_rng_state

    np.random.seed(7)
    np.random.standard_normal()  # a cached Gaussian, so has_gauss is exercised too
    state = numpy_rng_state()
    expected = np.random.random(5)
    set_numpy_rng_state(state)
    assert np.array_equal(np.random.random(5), expected)


def _older_format(path, source):
    """``source`` saved as this project's older versions saved it: the torch version as a
    TorchVersion, NumPy's RNG state as a tuple with an ndarray."""
    from torch.torch_version import TorchVersion

    ckpt = torch.load(source, weights_only=True)
    ckpt["torch_version"] = TorchVersion(ckpt["torch_version"])
    if "rng" in ckpt:
        ckpt["rng"]["numpy"] = np.random.get_state()
    torch.save(ckpt, path)


def test_an_older_format_checkpoint_is_refused_with_the_command_that_converts_it(toy, tmp_path, capsys):
    old = tmp_path / "old.pt"
    _older_format(old, toy["training"])
    with pytest.raises(checkpoints.CheckpointError) as refused:
        checkpoints.load_sampler(old)
    assert "TorchVersion" in str(refused.value) and f"{checkpoints.CONVERT_COMMAND} {old}" in str(refused.value)
    assert checkpoint_convert.main([str(old), "--out", str(tmp_path / "new.pt")]) == 0
    new = torch.load(tmp_path / "new.pt", weights_only=True)
    assert new["converted_from_sha256"] == atomic.file_sha256(old)
    assert checkpoints.origin_sha256(tmp_path / "new.pt") == atomic.file_sha256(old)
    reference = torch.load(toy["training"], weights_only=True)
    for key, tensor in reference["model"].items():
        assert torch.equal(new["model"][key], tensor)
    checkpoints.load_sampler(tmp_path / "new.pt")


def test_the_converter_refuses_a_file_that_would_run_code(tmp_path, capsys):
    marker = tmp_path / "PWNED"
    evil = tmp_path / "evil.pt"
    torch.save({"kind": "sampler", "x": Payload(marker)}, evil)
    assert checkpoint_convert.main([str(evil)]) == 2
    assert not marker.exists()
    assert "not converted" in capsys.readouterr().err


def test_a_released_checkpoint_that_does_not_match_its_sha256_is_refused(toy, tmp_path):
    folder = tmp_path / "release"
    folder.mkdir()
    copy = folder / "sampler.pt"
    copy.write_bytes(toy["sampler"].read_bytes())
    checkpoints.record_release(copy)
    checkpoints.load_sampler(copy)
    ckpt = torch.load(copy, weights_only=True)
    ckpt["model"] = {k: v + 0.01 if v.is_floating_point() else v for k, v in ckpt["model"].items()}
    torch.save(ckpt, copy)  # same name, other weights, SHA256SUMS left as released
    with pytest.raises(checkpoints.CheckpointError, match="SHA-256"):
        checkpoints.load_sampler(copy)


# --------------------------------------------------------------------------- items 4 and 5: damaged weights


def _edited(toy, tmp_path, edit):
    ckpt = torch.load(toy["sampler"], weights_only=True)
    edit(ckpt)
    path = tmp_path / "edited.pt"
    torch.save(ckpt, path)
    return path


def test_missing_weights_are_named_not_filled_with_random_ones(toy, tmp_path, data, capsys):
    path = _edited(toy, tmp_path, lambda c: c.update(model={k: v for k, v in c["model"].items()
                                                            if not k.startswith("lstm.")}))
    with pytest.raises(checkpoints.CheckpointError, match=r"missing lstm\.\* \(\d+ tensors\)"):
        checkpoints.load_sampler(path)
    assert _transition(path, data, tmp_path) != 0
    assert "missing lstm.*" in capsys.readouterr().err


def test_non_finite_weights_are_refused(toy, tmp_path):
    def poison(ckpt):
        key = next(k for k, v in ckpt["model"].items() if v.is_floating_point() and v.numel() > 1)
        ckpt["model"][key] = ckpt["model"][key].clone()
        ckpt["model"][key].view(-1)[0] = float("nan")

    with pytest.raises(checkpoints.CheckpointError, match="non-finite"):
        checkpoints.load_sampler(_edited(toy, tmp_path, poison))


def test_an_edited_config_is_named_in_one_line(toy, tmp_path):
    wider = _edited(toy, tmp_path, lambda c: c["model_config"].update(lstm_size=512))
    with pytest.raises(checkpoints.CheckpointError, match=r"lstm\..*shape.*config"):
        checkpoints.load_sampler(wider)
    text = _edited(toy, tmp_path, lambda c: c["model_config"].update(lstm_size="512"))
    with pytest.raises(checkpoints.CheckpointError, match=r"model_config\.lstm_size is '512' \(str\), not a int"):
        checkpoints.load_sampler(text)
    flag = _edited(toy, tmp_path, lambda c: c["manifold_config"].update(experts=True))
    with pytest.raises(checkpoints.CheckpointError, match=r"manifold_config\.experts"):
        checkpoints.load_sampler(flag)


# --------------------------------------------------------------------------- item 2: what a writer replaces


def test_a_fifo_is_refused_and_stays_a_fifo(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    with pytest.raises(atomic.DestinationError, match="special file"):
        atomic.write_text(fifo, "x")
    assert fifo.is_fifo()
    assert not list(tmp_path.glob("*.tmp"))


def test_the_transition_command_refuses_a_fifo_before_computing(toy, data, tmp_path, capsys):
    os.mkfifo(tmp_path / "out.bvh")
    assert _transition(toy["sampler"], data, tmp_path) != 0
    assert (tmp_path / "out.bvh").is_fifo()
    assert "FIFO" in capsys.readouterr().err


def test_a_symlink_is_followed_and_stays_a_link(tmp_path):
    real = tmp_path / "real.txt"
    real.write_text("old")
    link = tmp_path / "link.txt"
    link.symlink_to(real)
    atomic.write_text(link, "new")
    assert link.is_symlink() and real.read_text() == "new"
    dangling = tmp_path / "dangling.txt"
    dangling.symlink_to(tmp_path / "made.txt")
    atomic.write_text(dangling, "made")
    assert dangling.is_symlink() and (tmp_path / "made.txt").read_text() == "made"


def test_a_symlink_to_a_fifo_a_loop_a_folder_or_a_file_as_parent_is_refused(tmp_path):
    os.mkfifo(tmp_path / "pipe")
    (tmp_path / "to_pipe").symlink_to(tmp_path / "pipe")
    (tmp_path / "loop_a").symlink_to(tmp_path / "loop_b")
    (tmp_path / "loop_b").symlink_to(tmp_path / "loop_a")
    (tmp_path / "folder").mkdir()
    (tmp_path / "file").write_text("x")
    for name, reason in (("to_pipe", "special file"), ("loop_a", "symlink loop"), ("folder", "is a folder"),
                         ("file/out.txt", "is not a folder")):
        with pytest.raises(atomic.DestinationError, match=reason):
            atomic.write_bytes(tmp_path / name, b"data")
    assert (tmp_path / "pipe").is_fifo() and (tmp_path / "folder").is_dir() and (tmp_path / "file").read_text() == "x"


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX special files")
def test_a_character_device_is_never_replaced():
    """/dev/null is only inspected (``writable_destination`` never writes): the check that the
    writer would refuse it, without a rename being tried."""
    with pytest.raises(atomic.DestinationError, match="special file"):
        atomic.writable_destination("/dev/null")
