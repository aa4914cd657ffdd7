"""The transition API and its command line, on a toy sampler trained for two steps."""

from pathlib import Path

import numpy as np
import pytest

from motion_transition.data import bvh as bvh_io
from motion_transition.training.config import TrainConfig
from motion_transition.training.trainer import Trainer
from motion_transition.inference.transition import TransitionGenerator
from motion_transition.inference.cli import main, write_clip_bvh

TOY_MANIFOLD = dict(latent_size=4, hidden_size=16, experts=2, gate_hidden=8)
TOY_SAMPLER = dict(encoder_hidden=16, encoding_size=8, lstm_size=16, decoder_hidden=(16, 8), time_embedding_size=8)


@pytest.fixture(scope="module")
def checkpoint(data, tmp_path_factory):
    base = tmp_path_factory.mktemp("runs")
    Trainer(TrainConfig(kind="manifold", run_dir=str(base / "m"), stage1_iterations=2, stage2_iterations=1, batch_size=4,
                        progress=False, model=TOY_MANIFOLD), data).run()
    sampler = Trainer(TrainConfig(kind="sampler", run_dir=str(base / "s"), iterations=2, batch_size=2, progress=False,
                                  manifold_checkpoint=str(base / "m" / "checkpoint.pt"), model=TOY_SAMPLER), data)
    sampler.run()
    path = base / "sampler.pt"
    sampler.export(path)
    return path


def test_generated_transition_has_the_requested_length_and_starts_from_the_context(data, checkpoint):
    gen = TransitionGenerator.from_checkpoint(checkpoint)
    quats, roots = data.clip_frames(0)
    quats, roots = quats.numpy()[None], roots.numpy()[None]
    out = gen.generate_transition((quats[:, :10], roots[:, :10]), (quats[:, 30], roots[:, 30]), 17)
    J = data.skeleton.num_joints
    assert out["local_quats"].shape == (1, 17, J, 4)
    assert out["root_positions"].shape == (1, 17, 3)
    assert out["global_positions"].shape == (1, 17, J, 3)
    # One frame after the context: the hip has moved by one step, not jumped.
    assert np.linalg.norm(out["root_positions"][0, 0] - roots[0, 9]) < 30.0
    # Quaternion signs continue the context's (the benchmark compares components).
    assert (np.sum(out["local_quats"][0, 0] * quats[0, 9], axis=-1) > 0).all()
    # Unbatched input gives unbatched output.
    single = gen.generate_transition((quats[0, :10], roots[0, :10]), (quats[0, 30], roots[0, 30]), 5)
    assert single["local_quats"].shape == (5, J, 4)


def _write_clip(data, path, frames):
    quats, roots = data.clip_frames(0)
    write_clip_bvh(path, data.skeleton, quats.numpy()[:frames], roots.numpy()[:frames])


def test_command_line_writes_a_bvh_that_reads_back_with_the_input_skeleton(data, checkpoint, tmp_path):
    _write_clip(data, tmp_path / "a.bvh", 40)
    _write_clip(data, tmp_path / "b.bvh", 5)
    out = tmp_path / "out.bvh"
    rc = main(["--checkpoint", str(checkpoint), "--context", str(tmp_path / "a.bvh"), "--target",
               str(tmp_path / "b.bvh"), "--frames", "12", "--out", str(out)])
    assert rc == 0
    back = bvh_io.read_bvh(out)
    assert back.names == data.skeleton.names
    assert np.array_equal(back.parents, data.skeleton.parents)
    np.testing.assert_allclose(back.offsets[1:], data.skeleton.offsets[1:], atol=1e-4)
    assert back.motion.shape[0] == 10 + 12 + 1


def test_command_line_rejects_bad_requests(data, checkpoint, tmp_path, capsys):
    _write_clip(data, tmp_path / "a.bvh", 40)
    _write_clip(data, tmp_path / "short.bvh", 5)
    base = ["--checkpoint", str(checkpoint), "--target", str(tmp_path / "a.bvh"), "--out", str(tmp_path / "o.bvh")]
    assert main(base + ["--context", str(tmp_path / "a.bvh"), "--frames", "0"]) == 1
    assert "from 1 to 1800" in capsys.readouterr().err
    assert main(base + ["--context", str(tmp_path / "a.bvh"), "--frames", "100000"]) == 1
    assert "from 1 to 1800" in capsys.readouterr().err
    assert main(base + ["--context", str(tmp_path / "short.bvh"), "--frames", "10"]) == 1
    assert "context frames" in capsys.readouterr().err
    # A skeleton with one joint fewer (the right hand dropped).
    clip = bvh_io.read_bvh(tmp_path / "a.bvh")
    keep = [j for j, n in enumerate(clip.names) if n != "RightHand"]
    columns = np.concatenate([np.arange(sum(len(c) for c in clip.channels[:j]),
                                        sum(len(c) for c in clip.channels[:j + 1])) for j in keep])
    parents = [keep.index(p) if p >= 0 else -1 for p in clip.parents[keep]]
    other = bvh_io.BVH(names=[clip.names[j] for j in keep], parents=np.asarray(parents), offsets=clip.offsets[keep],
                       channels=[clip.channels[j] for j in keep], end_sites={}, frame_time=clip.frame_time,
                       motion=clip.motion[:, columns])
    bvh_io.write_bvh(other, tmp_path / "other.bvh")
    assert main(base + ["--context", str(tmp_path / "other.bvh"), "--frames", "10"]) == 1
    assert "skeleton differs" in capsys.readouterr().err
    assert not (tmp_path / "o.bvh").exists()


def test_command_line_refuses_to_overwrite_an_input_and_checks_the_output_path(data, checkpoint, tmp_path, capsys):
    _write_clip(data, tmp_path / "a.bvh", 40)
    before = (tmp_path / "a.bvh").read_bytes()
    args = ["--checkpoint", str(checkpoint), "--context", str(tmp_path / "a.bvh"), "--target", str(tmp_path / "a.bvh"),
            "--frames", "10"]
    assert main(args + ["--out", str(tmp_path / "a.bvh")]) == 1
    assert "refusing to overwrite an input" in capsys.readouterr().err
    assert (tmp_path / "a.bvh").read_bytes() == before
    assert main(args + ["--out", str(tmp_path / "missing" / "o.bvh")]) == 1
    assert f"the folder {tmp_path / 'missing'} does not exist" in capsys.readouterr().err
    assert main(args + ["--out", str(tmp_path)]) == 1
    assert "is a folder" in capsys.readouterr().err


def _broken_checkpoints(checkpoint, folder: Path) -> dict[Path, str]:
    """Each way a --checkpoint can be wrong, with what its one-line error must say."""
    (folder / "empty.pt").write_bytes(b"")
    (folder / "garbage.pt").write_bytes(b"\x80\x02 not a checkpoint at all")
    (folder / "truncated.pt").write_bytes(Path(checkpoint).read_bytes()[:1000])
    manifold = Path(checkpoint).parent / "m" / "checkpoint.pt"
    return {folder / "empty.pt": "is empty", folder / "garbage.pt": "cannot be read",
            folder / "truncated.pt": "cannot be read", folder: "is a folder", folder / "nothing.pt": "does not exist",
            manifold: "not a sampler checkpoint"}


def test_command_line_names_every_checkpoint_problem_in_one_line(data, checkpoint, tmp_path, capsys):
    _write_clip(data, tmp_path / "a.bvh", 40)
    for path, message in _broken_checkpoints(checkpoint, tmp_path).items():
        code = main(["--checkpoint", str(path), "--context", str(tmp_path / "a.bvh"), "--target", str(tmp_path / "a.bvh"),
                     "--frames", "10", "--out", str(tmp_path / "o.bvh")])
        err = capsys.readouterr().err
        assert code == 1 and message in err and len(err.strip().splitlines()) == 1, (path, err)


def test_benchmark_command_line_names_every_checkpoint_problem_in_one_line(data, checkpoint, tmp_path, capsys):
    from motion_transition.evaluation.benchmark import main as benchmark_main

    for path, message in _broken_checkpoints(checkpoint, tmp_path).items():
        code = benchmark_main(["--dataset", "synthetic", "--data", str(tmp_path / "unused"), "--methods", "interp,model",
                               "--checkpoint", str(path)])
        err = capsys.readouterr().err
        assert code == 1 and message in err and str(path) in err and len(err.strip().splitlines()) == 1, (path, err)


def test_a_single_pose_target_and_another_frame_rate(data, checkpoint, tmp_path, capsys):
    _write_clip(data, tmp_path / "a.bvh", 40)
    _write_clip(data, tmp_path / "pose.bvh", 1)
    args = ["--checkpoint", str(checkpoint), "--context", str(tmp_path / "a.bvh"), "--frames", "8"]
    assert main(args + ["--target", str(tmp_path / "pose.bvh"), "--out", str(tmp_path / "o.bvh")]) == 0
    assert bvh_io.read_bvh(tmp_path / "o.bvh").motion.shape[0] == 10 + 8 + 1
    clip = bvh_io.read_bvh(tmp_path / "a.bvh")
    clip.frame_time = 1.0 / 120
    bvh_io.write_bvh(clip, tmp_path / "fast.bvh")
    assert main(args + ["--target", str(tmp_path / "fast.bvh"), "--out", str(tmp_path / "p.bvh")]) == 1
    assert "120 fps" in capsys.readouterr().err and not (tmp_path / "p.bvh").exists()


def test_target_placement_ahead_of_the_context_or_where_the_file_has_it(data):
    import torch

    from motion_transition.data import rotations as rot
    from motion_transition.data.features import heading
    from motion_transition.inference.cli import place_target

    quats, roots = (x.numpy() for x in data.clip_frames(0))
    context_q, context_p = quats[:10], roots[:10]
    target_q, target_p = quats[60], roots[60] + np.array([250.0, 0.0, -80.0], dtype=np.float32)
    sk = data.skeleton

    def facing(q):
        return float(heading(rot.quat_to_matrix(torch.as_tensor(q[0], dtype=torch.float64))[None], sk)[0])

    q, p = place_target(target_q, target_p, context_q, context_p, sk, 20, "world")
    assert np.array_equal(q, target_q) and np.array_equal(p, target_p)
    q, p = place_target(target_q, target_p, context_q, context_p, sk, 20, "context")
    assert np.angle(np.exp(1j * (facing(q) - facing(context_q[-1])))) == pytest.approx(0.0, abs=1e-5)
    np.testing.assert_allclose(p[[0, 2]], context_p[-1, [0, 2]], atol=1e-4)
    assert p[1] == pytest.approx(target_p[1])
    np.testing.assert_allclose(q[1:], target_q[1:])   # only the hip turns
    _, ahead = place_target(target_q, target_p, context_q, context_p, sk, 20, "ahead")
    velocity = context_p[-1] - context_p[-2]
    np.testing.assert_allclose(ahead[[0, 2]], (context_p[-1] + 21 * velocity)[[0, 2]], atol=1e-3)


def test_benchmark_command_adds_the_clean_up_row_and_a_table_per_content(data, checkpoint, tmp_path, capsys):
    import json

    from motion_transition.data.synthetic import generate_synthetic
    from motion_transition.evaluation.benchmark import main as benchmark_main

    generate_synthetic(tmp_path / "set", clips_per_subject=1, frames_per_clip=200)
    out = tmp_path / "results.json"
    code = benchmark_main(["--dataset", "synthetic", "--data", str(tmp_path / "set"), "--methods", "interp,model",
                           "--checkpoint", str(checkpoint), "--lengths", "5,15", "--foot-lock", "3", "--by-content",
                           "--json", str(out), "--cache-dir", str(tmp_path / "cache")])
    printed = capsys.readouterr().out
    assert code == 0, printed
    results = json.loads(out.read_text())
    assert {"interp", "model", "model + clean-up"} <= set(results)
    groups = results["by_content"]
    assert groups and sum(part["n_windows"] for part in groups.values()) == results["n_windows"]
    for group, part in groups.items():
        assert "model + clean-up" in part and "foot_skate" in part["ground_truth"]
        assert f"{group}: {part['n_windows']} windows" in printed
    assert all(np.isfinite(v) for per_length in results["model + clean-up"].values() for v in per_length.values())
    assert benchmark_main(["--dataset", "synthetic", "--data", str(tmp_path / "set"), "--foot-lock", "-1"]) == 1


def test_the_two_legs_of_a_step_are_measured_on_the_benchmark_windows(data, checkpoint):
    from motion_transition.evaluation.benchmark import load_benchmark
    from motion_transition.evaluation.experiments import legs_by_position_and_rotation

    bench = load_benchmark(data)
    legs = legs_by_position_and_rotation(TransitionGenerator.from_checkpoint(checkpoint), bench, n=8)
    c, toes = bench.context, data.skeleton.toes
    truth = bench.global_positions[:, c:c + 8][:, :, toes][..., [0, 2]]
    by_hand = np.linalg.norm(np.diff(truth, axis=1), axis=-1).sum(1).mean()
    assert legs["toe_path_ground_truth_cm"] == pytest.approx(by_hand)
    assert legs["windows"] == bench.num_windows and legs["frames"] == 8
    assert all(np.isfinite(v) and v >= 0 for v in legs.values())
