"""Safe to load, safe to write (issue 31): values float32 cannot hold, clips in another unit,
transitions beyond the trained lengths, destinations that cannot be written and symbolic link
loops are each refused or flagged in one line, before any compute, on synthetic clips and a toy
sampler."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest

from motion_transition.data import bvh as bvh_io
from motion_transition.data.datasets import load_motion_data
from motion_transition.inference import cli
from motion_transition.inference.cli import main, write_clip_bvh
from motion_transition.inference.transition import TransitionGenerator
from test_transition import checkpoint  # noqa: F401  (the toy sampler fixture)


def write_clip(data, path, frames=40):
    quats, roots = data.clip_frames(0)
    write_clip_bvh(path, data.skeleton, quats.numpy()[:frames], roots.numpy()[:frames])
    return path


def with_motion_value(path, frame: int, column: int, token: str, out) -> int:
    """Copy the BVH ``path`` to ``out`` with motion value (frame, column) written as ``token``;
    returns the 1-based line of that frame."""
    lines = Path(path).read_text().split("\n")
    first = next(i for i, line in enumerate(lines) if line.startswith("Frame Time:")) + 1
    values = lines[first + frame].split()
    values[column] = token
    lines[first + frame] = " ".join(values)
    Path(out).write_text("\n".join(lines))
    return first + frame + 1


def scaled_clip(path, out, bone_scale: float, joint: int | None = None):
    """Copy the BVH ``path`` to ``out`` with its OFFSETs (every joint's, or only ``joint``'s)
    and, when all are scaled, its position channels multiplied by ``bone_scale``."""
    clip = bvh_io.read_bvh(path)
    joints = range(len(clip.names)) if joint is None else [joint]
    for j in joints:
        clip.offsets[j] *= bone_scale
        if j in clip.end_sites:
            clip.end_sites[j] = clip.end_sites[j] * bone_scale
    if joint is None:
        positions = [name.endswith("position") for channels in clip.channels for name in channels]
        clip.motion[:, positions] *= bone_scale
    bvh_io.write_bvh(clip, out)
    return out


def run(checkpoint, context, target, out, frames=10):
    return main(["--checkpoint", str(checkpoint), "--context", str(context), "--target", str(target),
                 "--frames", str(frames), "--out", str(out)])


def without_arrival_warning(err: str) -> list[str]:
    """The lines of ``err`` but the warning that the transition pops onto its target (issue 37),
    which the toy sampler (two training steps, short of every target) always earns."""
    return [line for line in err.strip().splitlines() if not line.startswith("warning: the generated motion ends")]


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    return lines[0]


# --- item 3: values beyond float32, absurd magnitudes ------------------------------------------


def test_a_root_position_beyond_float32_is_refused_naming_file_line_and_channel(data, checkpoint, tmp_path, capsys):
    clip = write_clip(data, tmp_path / "a.bvh")
    bad = tmp_path / "huge.bvh"
    line = with_motion_value(clip, 3, 0, "1e39", bad)
    assert run(checkpoint, bad, clip, tmp_path / "out.bvh") == 1
    error = one_error_line(capsys)
    root = data.skeleton.names[0]
    assert f"{bad}, line {line}: value '1e39' in frame 3, channel {root} Xposition overflows float32" in error
    assert not (tmp_path / "out.bvh").exists()


def test_an_absurd_root_position_is_refused_with_the_bound(data, checkpoint, tmp_path, capsys):
    clip = write_clip(data, tmp_path / "a.bvh")
    bad = tmp_path / "far.bvh"
    line = with_motion_value(clip, 0, 1, "1e30", bad)
    assert run(checkpoint, clip, bad, tmp_path / "out.bvh") == 1
    error = one_error_line(capsys)
    assert f"{bad}, line {line}: value '1e30'" in error and "beyond ±1,000,000 cm (10 km)" in error


def test_the_data_set_builder_refuses_a_value_beyond_float32_and_caches_nothing(data, tmp_path):
    folder = tmp_path / "set"
    folder.mkdir()
    clip = write_clip(data, tmp_path / "a.bvh", frames=60)
    with_motion_value(clip, 5, 2, "-1e39", folder / "walk1_subject1.bvh")
    with pytest.raises(ValueError, match="walk1_subject1.bvh, line \\d+: value '-1e39' .*overflows float32"):
        load_motion_data("lafan1", folder, cache_dir=tmp_path / "cache")
    assert not list((tmp_path / "cache").glob("*.pt"))


def test_the_writer_refuses_values_the_reader_would_refuse(data, checkpoint, tmp_path, capsys, monkeypatch):
    clip = write_clip(data, tmp_path / "a.bvh")
    parsed = bvh_io.read_bvh(clip)
    parsed.motion[2, 1] = np.nan
    with pytest.raises(bvh_io.BVHError, match="refusing to write .* frame 2"):
        bvh_io.write_bvh(parsed, tmp_path / "nan.bvh")
    assert not (tmp_path / "nan.bvh").exists()

    # A sampler that diverges leaves no file of nan behind, and says so in one line.
    generate = TransitionGenerator.generate_transition

    def diverging(self, *args, **kwargs):
        out = generate(self, *args, **kwargs)
        out["root_positions"][:] = np.inf
        return out

    monkeypatch.setattr(TransitionGenerator, "generate_transition", diverging)
    assert run(checkpoint, clip, clip, tmp_path / "out.bvh") == 1
    assert "refusing to write" in one_error_line(capsys)
    assert not (tmp_path / "out.bvh").exists()


# --- item 6: bone lengths and units ------------------------------------------------------------


@pytest.mark.parametrize("scale, message", [
    (0.01, "looks like metres (bones 100× shorter than the model's, measured ratio 0.01)"),
    (1 / 2.54, "looks like inches (bones 2.54× shorter than the model's"),
    (10.0, "looks like millimetres (bones 10× longer than the model's"),
    (1.5, "bones 1.5× longer than the model's, measured ratio 1.5, every bone alike"),
], ids=["metres", "inches", "millimetres", "other-size"])
def test_a_clip_of_another_scale_is_refused_naming_the_ratio(data, checkpoint, tmp_path, capsys, scale, message):
    clip = write_clip(data, tmp_path / "a.bvh")
    scaled = scaled_clip(clip, tmp_path / "scaled.bvh", scale)
    assert run(checkpoint, scaled, clip, tmp_path / "out.bvh") == 1
    error = one_error_line(capsys)
    assert f"{scaled}: its skeleton differs" in error and message in error, error
    assert not (tmp_path / "out.bvh").exists()


def test_one_bone_out_of_tolerance_is_named_and_a_small_difference_accepted(data, checkpoint, tmp_path, capsys):
    clip = write_clip(data, tmp_path / "a.bvh")
    joint = data.skeleton.lower[1]  # the left lower leg: a long bone
    long_leg = scaled_clip(clip, tmp_path / "long_leg.bvh", 1.3, joint=joint)
    assert run(checkpoint, long_leg, clip, tmp_path / "out.bvh") == 1
    error = one_error_line(capsys)
    assert "1 of" in error and "by more than 10% or 2 cm" in error and data.skeleton.names[joint] in error
    # 3 % longer everywhere: another capture of the same body, inside the tolerance.
    close = scaled_clip(clip, tmp_path / "close.bvh", 1.03)
    assert run(checkpoint, close, clip, tmp_path / "out.bvh") == 0


# --- item 7: lengths beyond training, progress ------------------------------------------------


def test_a_transition_beyond_the_trained_lengths_warns_in_one_line(data, checkpoint, tmp_path, capsys):
    clip = write_clip(data, tmp_path / "a.bvh")
    gen = TransitionGenerator.from_checkpoint(checkpoint)
    assert gen.trained_lengths == (5, 30) and gen.sampler.cfg.time_embedding_clamp == 30
    assert run(checkpoint, clip, clip, tmp_path / "out.bvh", frames=45) == 0
    err = without_arrival_warning(capsys.readouterr().err)
    assert len(err) == 1 and err[0].startswith("warning: --frames 45 is outside"), err
    assert "transitions of 5-30 frames" in err[0] and "clamped at 30 frames" in err[0]
    for inside in (5, 30):
        assert run(checkpoint, clip, clip, tmp_path / "out.bvh", frames=inside) == 0
        assert without_arrival_warning(capsys.readouterr().err) == []
    assert "trained on transitions of 5-30" in gen.range_warning(4)


def test_a_long_generation_shows_its_progress_on_stderr(data, checkpoint, tmp_path, capsys, monkeypatch):
    clip = write_clip(data, tmp_path / "a.bvh")
    monkeypatch.setattr(cli, "PROGRESS_AFTER_S", 0.0)  # every generation counts as long
    assert run(checkpoint, clip, clip, tmp_path / "out.bvh", frames=12) == 0
    lines = without_arrival_warning(capsys.readouterr().err)
    assert lines[0].startswith("generating 12 frames: 1/12")
    assert lines[-1].startswith("generating 12 frames: 12/12 (100 %)")
    gen = TransitionGenerator.from_checkpoint(checkpoint)
    assert not gen.sampler.lstm._forward_hooks  # the step counter is gone once the generation ends


def test_progress_stays_silent_for_a_quick_task():
    import io

    stream = io.StringIO()
    report = cli.progress_after("quick", seconds=60.0, stream=stream)
    for done in range(1, 11):
        report(done, 10)
    assert stream.getvalue() == ""


# --- items 8 and 9: destinations and symbolic link loops ---------------------------------------


def symlink_loop(folder: Path) -> Path:
    (folder / "loop_a").symlink_to(folder / "loop_b")
    (folder / "loop_b").symlink_to(folder / "loop_a")
    return folder / "loop_a"


@pytest.fixture
def no_compute(monkeypatch):
    """The checkpoint must not even be loaded: each destination is checked before any work."""
    def refuse(path):
        raise AssertionError(f"loaded {path} although the destination is unusable")

    monkeypatch.setattr(cli, "_load_generator", refuse)


def test_unwritable_outputs_are_refused_before_any_work_naming_the_destination(data, checkpoint, tmp_path, capsys,
                                                                               no_compute):
    clip = write_clip(data, tmp_path / "a.bvh")
    a_file = tmp_path / "notes.txt"
    a_file.write_text("a regular file")
    loop = symlink_loop(tmp_path)
    cases = {
        a_file / "out.bvh": f"--out {a_file / 'out.bvh'}: {a_file} is a file, not a folder",  # works as root too
        tmp_path: f"--out {tmp_path} is a folder; give a file name such as {tmp_path / 'transition.bvh'}",
        loop: f"--out {loop} is a symbolic link loop",
        loop / "out.bvh": f"--out {loop / 'out.bvh'} is a symbolic link loop",
        tmp_path / "missing" / "out.bvh": f"the folder {tmp_path / 'missing'} does not exist",
    }
    if os.path.exists("/dev/null"):
        cases[Path("/dev/null")] = "--out /dev/null is not a regular file"
    if sys.platform.startswith("linux") and os.path.isdir("/proc/self"):
        # Not writable even by root, whatever its permission bits say.
        cases[Path("/proc/out.bvh")] = "--out /proc/out.bvh: cannot write in the folder /proc"
    for out, message in cases.items():
        assert run(checkpoint, clip, clip, out) == 1, out
        error = one_error_line(capsys)
        assert message in error, (out, error)
    assert a_file.read_text() == "a regular file" and Path("/dev/null").exists()


def test_symlink_loops_as_inputs_give_one_line(data, checkpoint, tmp_path, capsys, no_compute):
    clip = write_clip(data, tmp_path / "a.bvh")
    loop = symlink_loop(tmp_path)
    for option, args in (("--context", (checkpoint, loop, clip)), ("--target", (checkpoint, clip, loop)),
                         ("--checkpoint", (loop, clip, clip))):
        assert run(*args, tmp_path / "out.bvh") == 1
        assert f"error: {option} {loop} is a symbolic link loop" in one_error_line(capsys)
    for read in (bvh_io.read_bvh, bvh_io.list_bvh_sources):
        with pytest.raises(bvh_io.BVHError, match=f"^{loop}: is a symbolic link loop"):
            read(loop)


def test_the_benchmark_checks_its_json_and_cache_folder_before_any_work(tmp_path, capsys):
    from motion_transition.evaluation.benchmark import main as benchmark_main

    a_file = tmp_path / "notes.txt"
    a_file.write_text("a regular file")
    data_path = tmp_path / "synthetic"  # generated by the benchmark if it ever got that far
    base = ["--dataset", "synthetic", "--data", str(data_path), "--methods", "interp", "--lengths", "5"]
    cases = {
        ("--json", str(tmp_path)): f"--json {tmp_path} is a folder",
        ("--json", str(a_file / "r.json")): f"--json {a_file / 'r.json'}: {a_file} is a file, not a folder",
        ("--json", str(symlink_loop(tmp_path))): "is a symbolic link loop",
        ("--cache-dir", str(a_file)): f"the cache folder {a_file} cannot be used: {a_file} is not a folder",
    }
    for option, message in cases.items():
        assert benchmark_main(base + list(option)) == 1, option
        assert message in one_error_line(capsys), option
    assert not data_path.exists()


def test_a_build_or_reports_folder_that_is_a_link_loop_is_one_line(tmp_path, capsys):
    from motion_transition.study import runner, sweep_cli

    (tmp_path / "a").symlink_to(tmp_path / "b")
    (tmp_path / "b").symlink_to(tmp_path / "a")
    (tmp_path / "file").write_text("x")
    assert runner.main(["--build-dir", str(tmp_path / "a"), "--notebooks", "00"]) == 2
    assert capsys.readouterr().err.strip() == f"study: --build-dir {tmp_path / 'a'} is a symbolic link loop " \
                                              f"(following it leads back to itself)"
    assert runner.main(["--reports-dir", str(tmp_path / "file"), "--notebooks", "00"]) == 2
    assert "is not a folder" in capsys.readouterr().err
    assert sweep_cli.main(["--sweep", "z_target", "--build-dir", str(tmp_path / "a"), "--list"]) == 2
    assert "symbolic link loop" in capsys.readouterr().err
