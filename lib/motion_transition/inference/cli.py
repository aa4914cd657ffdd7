"""The transition command line: read two BVH clips, generate the frames between them, write
a BVH (context = the last 10 frames of A, target = the first frame of B)::

    python -m motion_transition.transition --checkpoint CKPT --context A.bvh --target B.bvh \
        --frames 30 --out OUT.bvh

The written BVH holds the context frames, the generated transition and the target frame, in
the context file's own hierarchy (``--skeleton input``, the default: its joints, a folded
``joint_Root`` restored, its joint names, channel lists, Euler orders and OFFSETs; see
:mod:`motion_transition.inference.retarget`) or in the model's compact one (``--skeleton model``:
the checkpoint's joints and OFFSETs, a 6-channel root and 3 rotation channels per joint, ZYX).
Its frame time is the model's rate exactly (1/30 s written to 10 digits), not a rounded copy.

The step onto the target (last generated frame -> target frame) is measured for the hip and
every joint against the largest step inside the transition, printed, and written with
``--json PATH``; a step that pops (:mod:`motion_transition.inference.arrival`) is warned about
in one stderr line. ``--ease-frames N`` blends the last N generated frames onto the target
(default 0: the sampler's frames as generated).

Before any work the paths are checked (an ``--out`` that is a folder, a symbolic link loop, a
special file, or in a folder that is missing, a file or not writable is refused, as is an
input that is a link loop); a clip whose bones differ from the model's (another unit: metres,
inches) is refused; a transition length outside the trained ones is warned about on stderr,
and a generation longer than a few seconds shows its progress there. Every refusal is one
``error: ...`` line and exit status 1.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np
import torch

from motion_transition import conventions
from motion_transition.data import bvh as bvh_io
from motion_transition.data import rotations as rot
from motion_transition.data.datasets import DataError, clip_from_bvh
from motion_transition.data.skeleton import Skeleton, hierarchy_difference
from motion_transition.inference.released import default_sampler
from motion_transition.inference.transition import TransitionError, TransitionGenerator
from motion_transition.models.checkpoints import CheckpointError
from motion_transition.util import atomic, paths


# The root joint that the data sets fold into the hip (Bandai-Namco-2's), restored on writing.
FOLDED_ROOT = "joint_Root"

# The frame time written: the model's rate exactly (a source's rounded "0.0333333" reads back as
# 30.00003 fps in Blender); the writer gives it 10 significant digits.
FRAME_TIME = 1.0 / conventions.FPS


def _read_clip(path: str, model: Skeleton | None = None):
    """skeleton, local quats, root positions, frame time and the parsed file of one clip. With
    the ``model``'s skeleton, its leg joints are taken by name where the file has them all, so
    that a skeleton of a generic ``bvh`` set (names no fixed scheme knows) reads as well."""
    parsed = bvh_io.read_bvh(path)
    fold = FOLDED_ROOT if parsed.names and parsed.names[0] == FOLDED_ROOT else None
    lower = None if model is None else [model.names[j] for j in model.lower]
    if lower is not None and not set(lower) <= set(parsed.names):
        lower = None  # not the model's joints: the hierarchy check below says how they differ
    try:
        return clip_from_bvh(parsed, fold, lower_names=lower) + (parsed.frame_time, parsed)
    except DataError as err:
        raise TransitionError(str(err)) from None


def clip_bvh(skeleton: Skeleton, local_quats, root_positions, frame_time: float = FRAME_TIME, source="<memory>"):
    """The BVH record of local quats (F, J, 4) and root positions (F, 3) in the model's compact
    form (``skeleton``'s joints and OFFSETs; root: 6 channels, others ZYX)."""
    J = skeleton.num_joints
    channels = [("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation")] + \
               [("Zrotation", "Yrotation", "Xrotation")] * (J - 1)
    translations = np.broadcast_to(skeleton.offsets, (len(local_quats), J, 3)).copy()
    translations[:, 0] = root_positions
    return bvh_io.from_local_transforms(list(skeleton.names), skeleton.parents, skeleton.offsets, channels,
                                        np.asarray(local_quats, dtype=np.float64), translations, frame_time,
                                        end_sites=skeleton.end_sites, source=str(source))


def write_clip_bvh(path, skeleton: Skeleton, local_quats, root_positions, frame_time: float = FRAME_TIME):
    """Write local quats (F, J, 4) and root positions (F, 3) as a BVH (root: 6 channels, others ZYX)."""
    bvh_io.write_bvh(clip_bvh(skeleton, local_quats, root_positions, frame_time, source=path), path)


MAX_FRAMES = 60 * conventions.FPS  # one minute: far beyond any trained duration, and bounded in time and memory


def _check_paths(args):
    """Refuse, before any work, an input that is a symbolic link loop, and an output that would
    overwrite an input or cannot be written (a folder, a link loop, a special file, a folder
    that is missing, a file or not writable)."""
    inputs = (("--context", args.context), ("--target", args.target), ("--checkpoint", args.checkpoint))
    for role, path in inputs:
        paths.check_input(path, role)
    paths.check_output_file(args.out, "--out", example_name="transition.bvh")
    for role, path in inputs:
        if paths.same_file(args.out, path):
            raise TransitionError(f"--out {args.out} is the {role} file: refusing to overwrite an input")
    if args.json is not None:
        paths.check_output_file(args.json, "--json", example_name="transition.json")
        for role, path in inputs + (("--out", args.out),):
            if paths.same_file(args.json, path):
                raise TransitionError(f"--json {args.json} is the {role} file: refusing to overwrite it")


def _load_generator(path) -> "TransitionGenerator":
    """The generator of a sampler checkpoint, or one line saying what is wrong with the file."""
    try:
        return TransitionGenerator.from_checkpoint(path)
    except CheckpointError as err:
        raise TransitionError(f"--checkpoint {err}") from None


PLACEMENTS = ("ahead", "context", "world")


def place_target(target_quat, target_root, context_quats, context_roots, skeleton: Skeleton, n_frames: int,
                 placement: str = "ahead"):
    """Clip B's frame as the target of a transition from a context (NumPy, one character).

    ``"world"`` keeps it where its file has it. ``"context"`` turns it about Y to the facing of
    the context's last frame and moves it, on the ground, to that frame's root. ``"ahead"`` does
    the same, then moves it on by the context's ground velocity over the ``n_frames + 1``
    frames to the target: where a character keeping its pace would be, the common case in a
    game. The height of B's root is kept in every case.
    target_quat (J, 4), target_root (3,), context_quats (C, J, 4), context_roots (C, 3).
    """
    if placement not in PLACEMENTS:
        raise TransitionError(f"target placement must be one of {', '.join(PLACEMENTS)}, not {placement!r}")
    if placement == "world":
        return target_quat, target_root
    from motion_transition.data.features import heading

    hips = rot.quat_to_matrix(torch.as_tensor(np.stack((context_quats[-1, 0], target_quat[0])), dtype=torch.float64))
    psi_context, psi_target = heading(hips, skeleton).numpy()
    turn = psi_context - psi_target
    yaw = np.array([np.cos(turn / 2), 0.0, np.sin(turn / 2), 0.0])
    quat = np.array(target_quat, dtype=np.float64, copy=True)
    quat[0] = rot.quat_mul(yaw, quat[0])
    destination = np.array(context_roots[-1], dtype=np.float64)
    if placement == "ahead" and len(context_roots) > 1:
        destination += (context_roots[-1] - context_roots[-2]) * (n_frames + 1)
    root = np.array([destination[0], target_root[1], destination[2]])
    return quat.astype(np.float32), root.astype(np.float32)


def _skeleton_difference(skeleton: Skeleton, expected: Skeleton) -> str | None:
    """What keeps a clip's skeleton from standing for the model's (names, parents, bone lengths
    to 10 % or 2 cm, a file in another unit), in one line; ``None`` when it can."""
    return hierarchy_difference(skeleton, expected)


# A generation that runs longer than this shows its progress on stderr.
PROGRESS_AFTER_S = 3.0


def progress_after(label: str, seconds: float = PROGRESS_AFTER_S, stream=None):
    """A ``progress(done, total)`` callback that stays silent for a task done within ``seconds``,
    then prints a :class:`~motion_transition.util.progress.Progress` line every ``seconds`` and
    one at the end."""
    from motion_transition.util.progress import Progress

    lines = Progress(label, 1, every_s=seconds, stream=stream)
    printed = False

    def report(done: int, total: int) -> None:
        nonlocal printed
        lines.total = max(int(total), 1)
        if done < total or printed:  # the end line only ends what was shown
            printed = lines.update(done) or printed

    return report


def _write_output(path, write, option: str = "--out") -> None:
    """``write(path)``, with a failure to write (a full disk, a destination changed since the
    checks) said in one line naming ``option``."""
    try:
        write(path)
    except bvh_io.BVHError:
        raise
    except OSError as err:
        raise TransitionError(f"{option} {path}: cannot write: {err.strerror or err}") from None
    except ValueError as err:  # the atomic writer's own refusal (util.atomic), already naming the path
        raise TransitionError(f"{option}: {err}") from None


SKELETONS = ("input", "model")

# Forward kinematics of the written record must give the frames' world positions to this (cm).
FK_TOLERANCE_CM = 1e-3


def output_rig(choice: str, gen_skeleton: Skeleton, context_bvh):
    """The :class:`~motion_transition.inference.retarget.Rig` to write on: the context file's
    for ``choice`` ``"input"``, ``None`` for ``"model"`` (the model's compact form); a file
    whose hierarchy cannot hold the frames is refused in one line."""
    from motion_transition.inference import retarget

    if choice == "model":
        return None
    try:
        rig = retarget.rig_from_bvh(context_bvh, FOLDED_ROOT)
    except retarget.RigError as err:
        raise TransitionError(str(err)) from None
    problem = retarget.rig_problem(rig, gen_skeleton)
    if problem:
        raise TransitionError(f"--skeleton input: {problem}; --skeleton model writes the model's own")
    return rig


def output_bvh(rig, gen_skeleton: Skeleton, quats, roots, context_rows, source):
    """The record to write: the frames (local quats (F, J, 4), hip positions (F, 3)) on ``rig``
    (its folded root's transform per ``context_rows``: each frame's row in the file, ``-1`` for
    its last), or in the model's compact form when ``rig`` is ``None``. A record whose forward
    kinematics misses the frames' world positions on the rig's bones by more than
    :data:`FK_TOLERANCE_CM` is refused."""
    from motion_transition.inference import retarget

    if rig is None:
        return clip_bvh(gen_skeleton, quats, roots, FRAME_TIME, source=source)
    record = retarget.rig_bvh(rig, quats, roots, FRAME_TIME, root_frames=context_rows, source=source)
    expected = retarget.model_world_positions(quats, roots, rig.model_offsets(), gen_skeleton.parents)
    written = retarget.world_positions(record)[:, rig.first_model_joint:]
    if not (np.isfinite(expected).all() and np.isfinite(written).all()):
        return record  # the writer refuses it, naming the value (bvh.write)
    miss = float(np.abs(written - expected).max()) if len(expected) else 0.0
    if not miss <= FK_TOLERANCE_CM:
        raise TransitionError(f"--skeleton input: the file's joints would put the motion {miss:.3g} cm off "
                              f"(more than {FK_TOLERANCE_CM:g} cm); --skeleton model writes the model's own")
    return record


def arrival_warning(steps, eased=None, ease_frames: int = 0) -> str | None:
    """The one stderr line for a transition whose generated motion pops onto its target
    (:meth:`~motion_transition.inference.arrival.ArrivalSteps.pops` of ``steps``), or ``None``;
    with ``eased`` (the steps after ``--ease-frames``) it says how fast the eased frames move."""
    from motion_transition.inference import arrival

    pops = steps.pops()
    if not pops:
        return None
    j = pops[0]
    rule = (f"a pop: a last step over {arrival.POP_RATIO:g}x the joint's largest in-transition step and "
            f"{arrival.POP_MIN_CM:g} cm, or the hip's over its largest by {arrival.HIP_EXCESS_CM:g} cm")
    if eased is None:
        remedy = "--ease-frames N blends it in"
    else:
        remedy = (f"--ease-frames {ease_frames} blends it in, its frames moving up to "
                  f"{float(eased.largest.max()):.1f} cm a frame")
    return (f"the generated motion ends {steps.last[0]:.1f} cm from the target at the hip and {steps.last[j]:.1f} cm "
            f"at {steps.names[j]} (largest in-transition step {steps.largest[j]:.1f} cm), so the target frame jumps "
            f"({rule}); {remedy}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m motion_transition.transition", description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", default=None,
                        help="sampler checkpoint (default: the released real-time sampler, "
                             "checkpoints/bandai-namco-2/realtime/sampler.pt, or where it is not released the "
                             "paper-size checkpoints/bandai-namco-2/sampler.pt)")
    parser.add_argument("--context", required=True, help="BVH whose last frames are the context")
    parser.add_argument("--target", required=True, help="BVH whose first frame is the target")
    parser.add_argument("--frames", type=int, required=True,
                        help=f"transition length in frames, 1 to {MAX_FRAMES} (60 s at {conventions.FPS} fps)")
    parser.add_argument("--out", required=True)
    parser.add_argument("--seed", type=int, default=None, help="draw target noise from this seed (default: none)")
    parser.add_argument("--target-placement", choices=PLACEMENTS, default="ahead",
                        help="where clip B's first frame is put: 'ahead' (default) turns it to the context's "
                             "facing and puts it where the context's ground velocity carries the character by "
                             "the target frame; 'context' at the context's last root; 'world' where B's file has it")
    parser.add_argument("--skeleton", choices=SKELETONS, default="input",
                        help="'input' (default) writes the context file's own hierarchy (joint_Root restored, its "
                             "channels, Euler orders and OFFSETs); 'model' the model's compact form (joint_Root "
                             "folded into the hip, a 6-channel root, 3 ZYX rotation channels per joint)")
    parser.add_argument("--ease-frames", type=int, default=0, metavar="N",
                        help="blend the last N generated frames onto the target so that no joint pops on the "
                             "last step (default 0: the frames as generated)")
    parser.add_argument("--foot-lock", type=int, default=0, metavar="N",
                        help="the run-time clean-up: ease the last N frames onto the target frame by frame (as "
                             "the real-time path can; with --ease-frames, that whole-clip ease instead) and hold "
                             "each planted foot of a standing character where it touched down (two-bone leg IK), "
                             "blending over N frames after a contact and into the target (default 0: off; 4 is "
                             "what benchmarks/bench_foot_lock.py measures)")
    parser.add_argument("--json", default=None, metavar="PATH",
                        help="write a JSON summary here (the step onto the target, per joint)")
    args = parser.parse_args(argv)
    try:
        if args.checkpoint is None:
            try:
                args.checkpoint = str(default_sampler())
            except FileNotFoundError as err:
                raise TransitionError(f"--checkpoint not given and {err}") from None
        if not 1 <= args.frames <= MAX_FRAMES:
            raise TransitionError(f"--frames must be from 1 to {MAX_FRAMES} ({MAX_FRAMES // conventions.FPS} s), "
                                  f"got {args.frames}")
        if not 0 <= args.ease_frames <= args.frames:
            raise TransitionError(f"--ease-frames must be from 0 to --frames ({args.frames}), got {args.ease_frames}")
        if not 0 <= args.foot_lock <= args.frames:
            raise TransitionError(f"--foot-lock must be from 0 to --frames ({args.frames}), got {args.foot_lock}")
        _check_paths(args)
        gen = _load_generator(args.checkpoint)
        skel_a, qa, pa, frame_time, parsed_a = _read_clip(args.context, gen.skeleton)
        skel_b, qb, pb, frame_time_b, _ = _read_clip(args.target, gen.skeleton)
        for name, skel, seconds in ((args.context, skel_a, frame_time), (args.target, skel_b, frame_time_b)):
            difference = _skeleton_difference(skel, gen.skeleton)
            if difference:
                raise TransitionError(f"{name}: its skeleton differs from the one the checkpoint was trained on: "
                                      f"{difference}")
            if abs(seconds * conventions.FPS - 1.0) > 0.01:
                raise TransitionError(f"{name}: {1.0 / seconds:.4g} fps; the sampler was trained at {conventions.FPS} fps "
                                      f"and clips are not resampled: convert it to {conventions.FPS} fps first")
        rig = output_rig(args.skeleton, gen.skeleton, parsed_a)
        bones = rig.model_offsets() if rig is not None else gen.skeleton.offsets
        C = gen.context_frames
        if len(qa) < C:
            raise TransitionError(f"{args.context}: has {len(qa)} frames; the sampler needs {C} context frames")
        target_quat, target_root = place_target(qb[0], pb[0], qa[-C:], pa[-C:], gen.skeleton, args.frames,
                                                args.target_placement)
        warning = gen.range_warning(args.frames)
        if warning:
            print(f"warning: --frames {warning}", file=sys.stderr)
        out = gen.generate_transition((qa[-C:], pa[-C:]), (target_quat, target_root), args.frames, seed=args.seed,
                                      progress=progress_after(f"generating {args.frames} frames", PROGRESS_AFTER_S))
        quats = np.concatenate((qa[-C:], out["local_quats"], target_quat[None])).astype(np.float64)
        quats = rot.quat_fix_sign(quats, 0)
        roots = np.concatenate((pa[-C:], out["root_positions"], target_root[None])).astype(np.float64)
        context_rows = np.concatenate((np.arange(len(qa) - C, len(qa)), np.full(args.frames + 1, -1)))
        if args.foot_lock:
            from motion_transition.inference.foot_lock import STANDING_HIP_SPEED_CM_PER_FRAME, lock_feet

            # One ease, not two: --ease-frames eases the whole clip below, so the clean-up holds the feet only.
            quats, roots, _ = lock_feet(quats, roots, gen.skeleton, C, C + args.frames, blend_frames=args.foot_lock,
                                        hip_speed_limit=STANDING_HIP_SPEED_CM_PER_FRAME, ease=not args.ease_frames)
            quats = rot.quat_fix_sign(quats, 0)
        steps = _arrival(quats, roots, bones, gen.skeleton, args.frames)
        eased = None
        if args.ease_frames:
            quats, roots = _eased(quats, roots, args.ease_frames)
            eased = _arrival(quats, roots, bones, gen.skeleton, args.frames)
        record = output_bvh(rig, gen.skeleton, quats, roots, context_rows, args.out)
        _write_output(args.out, lambda path: bvh_io.write_bvh(record, path))
        pop = arrival_warning(steps, eased, args.ease_frames)
        if pop:
            print(f"warning: {pop}", file=sys.stderr)
        if args.json is not None:
            summary = _summary(args, C, record, steps, eased, pop)
            _write_output(args.json, lambda path: atomic.write_text(path, json.dumps(summary, indent=2) + "\n"),
                          "--json")
    except (TransitionError, paths.PathProblem, bvh_io.BVHError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    print(f"wrote {args.out}: {C} context frames, {args.frames} generated, 1 target frame "
          f"(placed: {args.target_placement}; skeleton: {args.skeleton}, {len(record.names)} joints)")
    print(f"last step onto the target: {steps.line()}")
    if eased is not None:
        print(f"after --ease-frames {args.ease_frames}: {eased.line()}")
    if args.json is not None:
        print(f"wrote {args.json}")
    return 0


def _arrival(quats, roots, bones, skeleton: Skeleton, n_frames: int):
    """The :class:`~motion_transition.inference.arrival.ArrivalSteps` of the frames on ``bones``."""
    from motion_transition.inference import arrival, retarget

    world = retarget.model_world_positions(quats, roots, bones, skeleton.parents)
    with np.errstate(invalid="ignore"):  # frames that are not finite are refused by the writer
        return arrival.arrival_steps(world, n_frames, skeleton.names)


def _eased(quats, roots, n: int):
    """The frames (context, generated, target) with the last ``n`` generated ones eased onto the target."""
    from motion_transition.inference import arrival

    q, p = arrival.ease_onto_target(quats[:-1], roots[:-1], quats[-1], roots[-1], n)
    return rot.quat_fix_sign(np.concatenate((q, quats[-1:])), 0), np.concatenate((p, roots[-1:]))


def _summary(args, context_frames: int, record, steps, eased, warning) -> dict:
    """The ``--json`` summary: the request, what was written, the step onto the target (as
    generated, and after ``--ease-frames``), the warning line (or ``None``) and its rule."""
    from motion_transition.inference import arrival

    return {"out": str(args.out), "checkpoint": str(args.checkpoint), "context": str(args.context),
            "target": str(args.target), "frames": args.frames, "context_frames": context_frames,
            "target_placement": args.target_placement, "seed": args.seed, "skeleton": args.skeleton,
            "joints_written": list(record.names), "frame_time": record.frame_time, "ease_frames": args.ease_frames,
            "last_step": steps.summary(), "last_step_eased": eased.summary() if eased is not None else None,
            "warning": warning,
            "pop_rule": {"ratio": arrival.POP_RATIO, "min_cm": arrival.POP_MIN_CM,
                         "hip_excess_cm": arrival.HIP_EXCESS_CM}}


if __name__ == "__main__":
    sys.exit(main())
