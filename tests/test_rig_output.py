"""A transition that drops onto the user's rig (issue 37): the written BVH keeps the context
file's own hierarchy (a folded ``joint_Root`` restored, its channel lists, Euler orders and
OFFSETs), forward kinematics of it gives the generated world positions, the step onto the
target is measured, printed and written, a far target is warned about, ``--ease-frames``
removes the pop, and the frame time is the model's rate. Synthetic clips and the toy sampler of
``test_transition`` only."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from motion_transition.data import bvh as bvh_io
from motion_transition.data import rotations as rot
from motion_transition.data.datasets import clip_from_bvh
from motion_transition.inference import arrival, cli, retarget
from motion_transition.inference.cli import main, place_target
from motion_transition.inference.transition import TransitionGenerator
from test_transition import checkpoint  # noqa: F401  (the toy sampler fixture)

# Bandai-Namco-2's layout: six channels in this order on every joint, joint_Root above Hips.
BANDAI_CHANNELS = ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")
BANDAI_HIPS_OFFSET = np.array([-0.726466, 93.3139, -2.00062])
BANDAI_FRAME_TIME = 0.0333333  # as the released files have it (30.00003 fps)
# LaFAN1's layout: a 6-channel root and 3 rotation channels elsewhere, all ZYX.
LAFAN1_ROOT = ("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation")
LAFAN1_JOINT = ("Zrotation", "Yrotation", "Xrotation")
LAFAN1_ROOT_OFFSET = np.array([1.5, 90.0, -3.0])  # not the model's: the file's own must be written
LAYOUTS = ("bandai-namco-2", "lafan1")
CONTEXT = 10  # the toy sampler's context frames


def synthetic_frames(data, start: int, frames: int, shift=(0.0, 0.0, 0.0)):
    quats, roots = (x.numpy().astype(np.float64) for x in data.clip_frames(0))
    return quats[start:start + frames], roots[start:start + frames] + np.asarray(shift)


def write_layout(data, path, layout: str, start: int = 0, frames: int = 40, shift=(0.0, 0.0, 0.0),
                 bone_scale: float = 1.0, hip_channels=BANDAI_CHANNELS) -> Path:
    """A clip of the synthetic data set written in ``layout``: Bandai-Namco-2's (a ``joint_Root``
    above ``Hips`` whose transform drifts from frame to frame, six ZXY channels on every joint,
    position channels holding the OFFSET, the released files' frame time) or LaFAN1's."""
    sk = data.skeleton
    quats, roots = synthetic_frames(data, start, frames, shift)
    offsets = sk.offsets.copy()
    offsets[1:] *= bone_scale
    end_sites = {j: v * bone_scale for j, v in sk.end_sites.items()}
    if layout == "lafan1":
        offsets[0] = LAFAN1_ROOT_OFFSET
        translations = np.broadcast_to(offsets, quats.shape[:2] + (3,)).copy()
        translations[:, 0] = roots
        channels = [LAFAN1_ROOT] + [LAFAN1_JOINT] * (sk.num_joints - 1)
        record = bvh_io.from_local_transforms(sk.names, sk.parents, offsets, channels, quats, translations,
                                              1.0 / 30, end_sites=end_sites, source=str(path))
    else:
        k = np.arange(frames)
        turn = 0.4 + 0.01 * k  # joint_Root: a yaw and a ground translation, both drifting
        root_q = np.stack((np.cos(turn / 2), 0 * k, np.sin(turn / 2), 0 * k), axis=-1)
        root_p = np.stack((30.0 + 0.5 * k, 0 * k, -20.0 + 0.25 * k), axis=-1)
        inverse = rot.quat_conjugate(root_q)
        names = ["joint_Root"] + list(sk.names)
        parents = np.concatenate(([-1], sk.parents + 1))
        rig_offsets = np.concatenate((np.zeros((1, 3)), BANDAI_HIPS_OFFSET[None], offsets[1:]))
        local = np.concatenate((root_q[:, None], rot.quat_mul(inverse, quats[:, 0])[:, None], quats[:, 1:]), axis=1)
        translations = np.broadcast_to(rig_offsets, local.shape[:2] + (3,)).copy()
        translations[:, 0] = root_p
        translations[:, 1] = rot.quat_rotate(inverse, roots - root_p)
        channels = [BANDAI_CHANNELS, hip_channels] + [BANDAI_CHANNELS] * (sk.num_joints - 1)
        record = bvh_io.from_local_transforms(names, parents, rig_offsets, channels, local, translations,
                                              BANDAI_FRAME_TIME, end_sites={j + 1: v for j, v in end_sites.items()},
                                              source=str(path))
    bvh_io.write_bvh(record, path)
    return Path(path)


def run(checkpoint, context, target, out, *extra, frames: int = 12):
    return main(["--checkpoint", str(checkpoint), "--context", str(context), "--target", str(target),
                 "--frames", str(frames), "--out", str(out), *map(str, extra)])


def generated(checkpoint, context, target, frames: int, placement: str = "ahead"):
    """What the command line generates, computed here: (placed target quats, root, generator output)."""
    gen = TransitionGenerator.from_checkpoint(checkpoint)
    _, qa, pa, _, _ = cli._read_clip(str(context))
    _, qb, pb, _, _ = cli._read_clip(str(target))
    C = gen.context_frames
    tq, tp = place_target(qb[0], pb[0], qa[-C:], pa[-C:], gen.skeleton, frames, placement)
    return tq, tp, gen.generate_transition((qa[-C:], pa[-C:]), (tq, tp), frames)


# --- the writer, without a model ---------------------------------------------------------------


@pytest.mark.parametrize("layout", LAYOUTS)
def test_the_writer_round_trips_the_file_it_was_read_from(data, tmp_path, layout):
    source = bvh_io.read_bvh(write_layout(data, tmp_path / "a.bvh", layout))
    fold = "joint_Root" if layout == "bandai-namco-2" else None
    skeleton, quats, roots = clip_from_bvh(source, fold)
    rig = retarget.rig_from_bvh(source, "joint_Root")
    assert retarget.rig_problem(rig, data.skeleton) is None
    assert rig.folded == fold and rig.first_model_joint == (1 if fold else 0)
    frames = np.arange(len(quats))
    text = bvh_io.format_bvh(retarget.rig_bvh(rig, quats, roots, 1.0 / 30, frames))
    back = bvh_io.read_bvh_bytes(text.encode(), "back.bvh")  # through the text: six decimals
    assert back.names == source.names and np.array_equal(back.parents, source.parents)
    assert back.channels == source.channels
    np.testing.assert_allclose(back.offsets, source.offsets, atol=1e-6)
    assert back.end_sites.keys() == source.end_sites.keys()
    # Each frame's own joint_Root, the hip under it by the inverse of the fold: the very channels.
    np.testing.assert_allclose(back.motion, source.motion, atol=2e-4)
    np.testing.assert_allclose(retarget.world_positions(back), retarget.world_positions(source), atol=1e-3)
    # joint_Root held at the last frame's transform: other channels, the same world positions.
    held = retarget.rig_bvh(rig, quats, roots, 1.0 / 30)
    first = rig.first_model_joint  # joint_Root itself stands still; every joint from the hip down is where it was
    np.testing.assert_allclose(retarget.world_positions(held)[:, first:], retarget.world_positions(source)[:, first:],
                               atol=1e-3)
    if fold:
        assert np.abs(held.motion[0, :6] - source.motion[0, :6]).max() > 1.0
    # and both are the model's frames on the model's bones
    world = retarget.model_world_positions(quats, roots, skeleton.offsets, skeleton.parents)
    np.testing.assert_allclose(retarget.world_positions(back)[:, first:], world, atol=1e-3)


# --- the command line ------------------------------------------------------------------------


@pytest.mark.parametrize("layout", LAYOUTS)
def test_the_output_is_in_the_context_files_hierarchy_and_its_fk_is_the_generated_motion(data, checkpoint, tmp_path,
                                                                                        layout, capsys):
    context = write_layout(data, tmp_path / "a.bvh", layout)
    target = write_layout(data, tmp_path / "b.bvh", layout, start=100, frames=5)
    out = tmp_path / "out.bvh"
    assert run(checkpoint, context, target, out, frames=12) == 0
    source, back = bvh_io.read_bvh(context), bvh_io.read_bvh(out)
    assert back.names == source.names and np.array_equal(back.parents, source.parents)
    assert back.channels == source.channels
    np.testing.assert_allclose(back.offsets, source.offsets, atol=1e-6)  # the root's too: not the model's
    assert not np.allclose(back.offsets[0 if layout == "lafan1" else 1], data.skeleton.offsets[0])
    assert back.end_sites.keys() == source.end_sites.keys()
    first = 1 if layout == "bandai-namco-2" else 0
    if first:  # position channels of the joints below the hip hold their OFFSET
        quats, translations = bvh_io.local_transforms(back)
        np.testing.assert_allclose(translations[:, 2:], np.broadcast_to(back.offsets[2:], translations[:, 2:].shape),
                                   atol=1e-6)
    world = retarget.world_positions(back)
    assert world.shape[0] == CONTEXT + 12 + 1
    # context frames: where the context file has them (joint_Root included)
    np.testing.assert_allclose(world[:CONTEXT], retarget.world_positions(source)[-CONTEXT:], atol=1e-3)
    # generated frames: the generator's world positions; the target frame: the placed target
    tq, tp, gen_out = generated(checkpoint, context, target, 12)
    np.testing.assert_allclose(world[CONTEXT:-1, first:], gen_out["global_positions"], atol=1e-3)
    placed = retarget.model_world_positions(tq[None], tp[None], data.skeleton.offsets, data.skeleton.parents)
    np.testing.assert_allclose(world[-1:, first:], placed, atol=1e-3)
    assert f"skeleton: input, {len(source.names)} joints" in capsys.readouterr().out


def test_skeleton_model_writes_the_compact_form_and_the_same_motion(data, checkpoint, tmp_path):
    context = write_layout(data, tmp_path / "a.bvh", "bandai-namco-2")
    assert run(checkpoint, context, context, tmp_path / "rig.bvh") == 0
    assert run(checkpoint, context, context, tmp_path / "model.bvh", "--skeleton", "model") == 0
    model, rig = bvh_io.read_bvh(tmp_path / "model.bvh"), bvh_io.read_bvh(tmp_path / "rig.bvh")
    assert model.names == data.skeleton.names and len(rig.names) == data.skeleton.num_joints + 1
    assert model.channels == [LAFAN1_ROOT] + [LAFAN1_JOINT] * (data.skeleton.num_joints - 1)
    np.testing.assert_allclose(model.offsets, data.skeleton.offsets, atol=1e-6)  # the checkpoint's
    np.testing.assert_allclose(retarget.world_positions(model), retarget.world_positions(rig)[:, 1:], atol=1e-3)


def test_the_context_files_bones_are_written(data, checkpoint, tmp_path):
    # 4 % longer bones: inside the tolerance, so the model runs, and the file's bones are kept.
    context = write_layout(data, tmp_path / "a.bvh", "bandai-namco-2", bone_scale=1.04)
    assert run(checkpoint, context, context, tmp_path / "out.bvh") == 0
    source, back = bvh_io.read_bvh(context), bvh_io.read_bvh(tmp_path / "out.bvh")
    np.testing.assert_allclose(back.offsets, source.offsets, atol=1e-6)
    np.testing.assert_allclose(back.offsets[2:], 1.04 * data.skeleton.offsets[1:], atol=1e-5)
    np.testing.assert_allclose(retarget.world_positions(back)[:CONTEXT], retarget.world_positions(source)[-CONTEXT:],
                               atol=1e-3)


def test_a_rig_that_cannot_hold_the_motion_is_refused_in_one_line(data, checkpoint, tmp_path, capsys):
    # A hip without position channels under joint_Root: readable (the hip rides on joint_Root), not writable.
    context = write_layout(data, tmp_path / "a.bvh", "bandai-namco-2",
                           hip_channels=("Zrotation", "Xrotation", "Yrotation"))
    assert run(checkpoint, context, context, tmp_path / "out.bvh") == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--skeleton input" in err[0] and "Hips" in err[0] and "--skeleton model" in err[0], err
    assert not (tmp_path / "out.bvh").exists()
    assert run(checkpoint, context, context, tmp_path / "out.bvh", "--skeleton", "model") == 0


def _steps_of(path, n_generated: int, first: int):
    world = retarget.world_positions(bvh_io.read_bvh(path))[:, first:]
    steps = np.linalg.norm(np.diff(world[-(n_generated + 2):], axis=0), axis=-1)
    return steps[-1], steps[:-1].max(axis=0)


def test_the_last_step_is_printed_and_written_in_the_json_summary(data, checkpoint, tmp_path, capsys):
    context = write_layout(data, tmp_path / "a.bvh", "bandai-namco-2")
    target = write_layout(data, tmp_path / "b.bvh", "bandai-namco-2", start=60, frames=3)
    out, summary = tmp_path / "out.bvh", tmp_path / "out.json"
    assert run(checkpoint, context, target, out, "--json", summary, frames=12) == 0
    printed = capsys.readouterr().out
    d = json.loads(summary.read_text())
    last, largest = _steps_of(out, 12, first=1)
    names = data.skeleton.names
    step = d["last_step"]
    assert step["hip_cm"] == pytest.approx(last[0], abs=1e-3)
    assert step["hip_largest_in_transition_cm"] == pytest.approx(largest[0], abs=1e-3)
    worst = int(np.argmax(last))
    assert step["worst_joint"] == names[worst] and step["worst_joint_cm"] == pytest.approx(last[worst], abs=1e-3)
    assert step["per_joint_cm"].keys() == set(names)
    assert f"last step onto the target: hip {last[0]:.1f} cm (largest in-transition step {largest[0]:.1f} cm), " \
           f"worst joint {names[worst]} {last[worst]:.1f} cm" in printed
    assert d["frames"] == 12 and d["ease_frames"] == 0 and d["last_step_eased"] is None
    assert d["skeleton"] == "input" and d["joints_written"][0] == "joint_Root"
    assert d["pop_rule"] == {"ratio": arrival.POP_RATIO, "min_cm": arrival.POP_MIN_CM,
                             "hip_excess_cm": arrival.HIP_EXCESS_CM}


def test_a_far_target_warns_in_one_line_and_the_ease_removes_the_pop(data, checkpoint, tmp_path, capsys):
    context = write_layout(data, tmp_path / "a.bvh", "bandai-namco-2")
    # The 'world' case of the real clips: the target about 9 m behind the context.
    target = write_layout(data, tmp_path / "far.bvh", "bandai-namco-2", start=60, frames=3, shift=(0.0, 0.0, -900.0))
    faithful, eased = tmp_path / "faithful.bvh", tmp_path / "eased.bvh"
    assert run(checkpoint, context, target, faithful, "--target-placement", "world", "--json", tmp_path / "f.json") == 0
    captured = capsys.readouterr()
    lines = [line for line in captured.err.splitlines() if line.startswith("warning: the generated motion ends")]
    assert len(lines) == 1 and len(captured.err.strip().splitlines()) == 1, captured.err
    last, largest = _steps_of(faithful, 12, first=1)
    assert last[0] > 800 and f"ends {last[0]:.1f} cm from the target at the hip" in lines[0]
    assert "--ease-frames N" in lines[0]
    summary = json.loads((tmp_path / "f.json").read_text())
    assert summary["warning"] == lines[0][len("warning: "):] and "Hips" in summary["last_step"]["pops"]

    assert run(checkpoint, context, target, eased, "--target-placement", "world", "--ease-frames", 5,
               "--json", tmp_path / "e.json") == 0
    captured = capsys.readouterr()
    assert "after --ease-frames 5: hip" in captured.out and "--ease-frames 5 blends it in" in captured.err
    eased_last, eased_largest = _steps_of(eased, 12, first=1)
    # No joint pops: every last step is at most the largest step inside the (eased) transition,
    # and the hip's is the generated motion's own last step.
    assert (eased_last <= eased_largest + 1e-6).all()
    assert eased_last[0] <= largest[0] + 1e-3
    summary = json.loads((tmp_path / "e.json").read_text())
    assert summary["last_step_eased"]["pops"] == []
    assert summary["last_step"]["hip_cm"] == pytest.approx(last[0], abs=1e-3)
    # Frames before the ease window are written unchanged; those inside differ.
    rows = [Path(p).read_text().split("Frame Time:")[1].splitlines()[1:] for p in (faithful, eased)]
    window = CONTEXT + 12 - 5
    assert rows[0][:window] == rows[1][:window]
    assert all(a != b for a, b in zip(rows[0][window:CONTEXT + 12], rows[1][window:CONTEXT + 12]))
    assert rows[0][-1] == rows[1][-1]  # the target frame


def test_the_frame_time_is_the_models_rate_to_enough_digits(data, checkpoint, tmp_path):
    context = write_layout(data, tmp_path / "a.bvh", "bandai-namco-2")  # Frame Time: 0.0333333
    assert "Frame Time: 0.0333333\n" in context.read_text()
    for extra in ((), ("--skeleton", "model")):
        assert run(checkpoint, context, context, tmp_path / "out.bvh", *extra) == 0
        written = re.search(r"^Frame Time: (\S+)$", (tmp_path / "out.bvh").read_text(), re.MULTILINE).group(1)
        assert len(written.replace("0.", "", 1)) >= 9 and written.startswith("0.033333333"), written
        assert abs(float(written) * 30 - 1) < 1e-9


def test_bad_ease_and_json_requests_are_refused_before_any_work(data, checkpoint, tmp_path, capsys):
    context = write_layout(data, tmp_path / "a.bvh", "lafan1")
    out = tmp_path / "out.bvh"
    assert run(checkpoint, context, context, out, "--ease-frames", 13, frames=12) == 1
    assert "--ease-frames must be from 0 to --frames (12)" in capsys.readouterr().err
    assert run(checkpoint, context, context, out, "--json", out) == 1
    assert "refusing to overwrite" in capsys.readouterr().err
    assert run(checkpoint, context, context, out, "--json", tmp_path) == 1
    assert "is a folder" in capsys.readouterr().err
    assert not out.exists()


# --- the ease and the step measure, pure ---------------------------------------------------------


def test_the_ease_is_a_pure_blend_of_the_last_frames_onto_the_target(data):
    quats, roots = synthetic_frames(data, 0, 30)
    batch_q, batch_p = np.stack((quats, quats[::-1].copy())), np.stack((roots, roots[::-1].copy()))
    target_q, target_p = np.stack((quats[-1], quats[0])), np.stack((roots[-1] + 80.0, roots[0]))
    before = batch_q.copy(), batch_p.copy()
    eq, ep = arrival.ease_onto_target(batch_q, batch_p, target_q, target_p, 5)
    assert eq.shape == batch_q.shape and ep.shape == batch_p.shape
    assert np.array_equal(batch_q, before[0]) and np.array_equal(batch_p, before[1])  # inputs untouched
    assert np.array_equal(eq[:, :25], batch_q[:, :25]) and np.array_equal(ep[:, :25], batch_p[:, :25])
    np.testing.assert_allclose(np.linalg.norm(eq, axis=-1), 1.0, atol=1e-9)
    # The root keeps its pace: the last frame is one of its own steps short of the target.
    np.testing.assert_allclose(ep[:, -1], target_p - (batch_p[:, -1] - batch_p[:, -2]), atol=1e-9)
    q0, p0 = arrival.ease_onto_target(quats, roots, quats[-1], roots[-1], 0)
    assert np.array_equal(q0, quats) and np.array_equal(p0, roots)
    # A target exactly one step on (constant velocity and pose) needs no correction.
    still = np.broadcast_to(quats[10], quats.shape).copy()
    line = roots[0] + np.arange(30)[:, None] * np.array([2.0, 0.0, 1.0])
    q1, p1 = arrival.ease_onto_target(still, line, quats[10], line[-1] + np.array([2.0, 0.0, 1.0]), 7)
    np.testing.assert_allclose(q1, still, atol=1e-9)
    np.testing.assert_allclose(p1, line, atol=1e-9)
    with pytest.raises(ValueError):
        arrival.ease_onto_target(quats[:3], roots[:3], quats[0], roots[0], 4)
    w = arrival.ease_weights(5)
    assert w[-1] == 1.0 and (np.diff(w) > 0).all() and w[0] > 0
    assert arrival.ease_weights(5, carry_velocity=False)[-1] < 1.0


@pytest.mark.parametrize("skip", (5, 40))
def test_the_ease_leaves_no_joint_popping_on_synthetic_motion(data, skip):
    sk = data.skeleton
    quats, roots = synthetic_frames(data, 0, 30 + skip + 1)
    frames_q, frames_p, target_q, target_p = quats[:30], roots[:30], quats[30 + skip], roots[30 + skip]

    def steps(q, p):
        world = retarget.model_world_positions(np.concatenate((q, target_q[None])), np.concatenate((p, target_p[None])),
                                               sk.offsets, sk.parents)
        return arrival.arrival_steps(world, 20, sk.names)

    faithful = steps(frames_q, frames_p)
    assert faithful.pops() and faithful.names[faithful.worst] == sk.names[faithful.pops()[0]]
    eased = steps(*arrival.ease_onto_target(frames_q, frames_p, target_q, target_p, 5))
    assert eased.pops() == [] and (eased.last <= eased.largest).all()
    assert eased.last[0] == pytest.approx(np.linalg.norm(frames_p[-1] - frames_p[-2]), abs=1e-6)


def test_a_smooth_arrival_is_no_pop(data):
    sk = data.skeleton
    quats, roots = synthetic_frames(data, 0, 31)
    world = retarget.model_world_positions(quats, roots, sk.offsets, sk.parents)
    steps = arrival.arrival_steps(world, 20, sk.names)  # the target is the clip's own next frame
    assert steps.pops() == []
    assert steps.summary()["hip_cm"] == pytest.approx(float(np.linalg.norm(roots[-1] - roots[-2])), abs=1e-3)
    with pytest.raises(ValueError):
        arrival.arrival_steps(world[:5], 20, sk.names)


def test_foot_lock_writes_the_context_and_target_unchanged_and_refuses_a_bad_length(data, checkpoint, tmp_path,
                                                                                   capsys):
    context = write_layout(data, tmp_path / "a.bvh", "bandai-namco-2")
    target = write_layout(data, tmp_path / "b.bvh", "bandai-namco-2", start=60, frames=3)
    plain, locked = tmp_path / "plain.bvh", tmp_path / "locked.bvh"
    assert run(checkpoint, context, target, plain, frames=12) == 0
    assert run(checkpoint, context, target, locked, "--foot-lock", 3, frames=12) == 0
    rows = [Path(p).read_text().split("Frame Time:")[1].splitlines()[1:] for p in (plain, locked)]
    assert rows[0][:CONTEXT] == rows[1][:CONTEXT] and rows[0][-1] == rows[1][-1]
    assert len(rows[0]) == len(rows[1]) == CONTEXT + 12 + 1
    assert run(checkpoint, context, target, tmp_path / "x.bvh", "--foot-lock", 13, frames=12) == 1
    assert "--foot-lock must be from 0 to --frames (12)" in capsys.readouterr().err
