"""The transition command line: read two BVH clips, generate the frames between them, write
a BVH (context = the last 10 frames of A, target = the first frame of B)::

    python -m motion_transition.transition --checkpoint CKPT --context A.bvh --target B.bvh \
        --frames 30 --out OUT.bvh

The written BVH holds the context frames, the generated transition and the target frame.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from motion_transition import conventions
from motion_transition.data import bvh as bvh_io
from motion_transition.data import rotations as rot
from motion_transition.data.datasets import DataError, clip_from_bvh
from motion_transition.data.skeleton import Skeleton
from motion_transition.inference.transition import TransitionError, TransitionGenerator
from motion_transition.models.checkpoints import CheckpointError


def _read_clip(path: str):
    parsed = bvh_io.read_bvh(path)
    fold = "joint_Root" if parsed.names and parsed.names[0] == "joint_Root" else None
    try:
        return clip_from_bvh(parsed, fold) + (parsed.frame_time,)
    except DataError as err:
        raise TransitionError(str(err)) from None


def write_clip_bvh(path, skeleton: Skeleton, local_quats, root_positions, frame_time: float = 1.0 / conventions.FPS):
    """Write local quats (F, J, 4) and root positions (F, 3) as a BVH (root: 6 channels, others ZYX)."""
    J = skeleton.num_joints
    channels = [("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation")] + \
               [("Zrotation", "Yrotation", "Xrotation")] * (J - 1)
    translations = np.broadcast_to(skeleton.offsets, (len(local_quats), J, 3)).copy()
    translations[:, 0] = root_positions
    out = bvh_io.from_local_transforms(list(skeleton.names), skeleton.parents, skeleton.offsets, channels,
                                       np.asarray(local_quats, dtype=np.float64), translations, frame_time,
                                       end_sites=skeleton.end_sites, source=str(path))
    bvh_io.write_bvh(out, path)


MAX_FRAMES = 60 * conventions.FPS  # one minute: far beyond any trained duration, and bounded in time and memory


def _check_paths(args):
    """Refuse, before any work, an output that would overwrite an input or cannot be written."""
    out = Path(args.out)
    for role, path in (("--context", args.context), ("--target", args.target), ("--checkpoint", args.checkpoint)):
        if out.resolve() == Path(path).resolve():
            raise TransitionError(f"--out {args.out} is the {role} file: refusing to overwrite an input")
    if out.is_dir():
        raise TransitionError(f"--out {args.out} is a folder; give a file name such as {out / 'transition.bvh'}")
    if not out.parent.is_dir():
        raise TransitionError(f"--out {args.out}: the folder {out.parent} does not exist")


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


def _skeleton_difference(skeleton: Skeleton, expected: Skeleton) -> str:
    if skeleton.names != expected.names:
        differ = [f"{a!r} (expected {b!r})" for a, b in zip(skeleton.names, expected.names) if a != b]
        extra = abs(skeleton.num_joints - expected.num_joints)
        return (f"joint names differ: {', '.join(differ[:5])}" + (" ..." if len(differ) > 5 else "")
                + (f"; {extra} joints more or fewer" if extra else ""))
    return "the parents or offsets of its joints differ"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m motion_transition.transition", description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", required=True)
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
    args = parser.parse_args(argv)
    try:
        if not 1 <= args.frames <= MAX_FRAMES:
            raise TransitionError(f"--frames must be from 1 to {MAX_FRAMES} ({MAX_FRAMES // conventions.FPS} s), "
                                  f"got {args.frames}")
        _check_paths(args)
        gen = _load_generator(args.checkpoint)
        skel_a, qa, pa, frame_time = _read_clip(args.context)
        skel_b, qb, pb, frame_time_b = _read_clip(args.target)
        for name, skel, seconds in ((args.context, skel_a, frame_time), (args.target, skel_b, frame_time_b)):
            if not skel.same_hierarchy(gen.skeleton):
                raise TransitionError(f"{name}: its skeleton differs from the one the checkpoint was trained on: "
                                      f"{_skeleton_difference(skel, gen.skeleton)}")
            if abs(seconds * conventions.FPS - 1.0) > 0.01:
                raise TransitionError(f"{name}: {1.0 / seconds:.4g} fps; the sampler was trained at {conventions.FPS} fps "
                                      f"and clips are not resampled: convert it to {conventions.FPS} fps first")
        C = gen.context_frames
        if len(qa) < C:
            raise TransitionError(f"{args.context}: has {len(qa)} frames; the sampler needs {C} context frames")
        target_quat, target_root = place_target(qb[0], pb[0], qa[-C:], pa[-C:], gen.skeleton, args.frames,
                                                args.target_placement)
        out = gen.generate_transition((qa[-C:], pa[-C:]), (target_quat, target_root), args.frames, seed=args.seed)
        quats = np.concatenate((qa[-C:], out["local_quats"], target_quat[None]))
        roots = np.concatenate((pa[-C:], out["root_positions"], target_root[None]))
        write_clip_bvh(args.out, gen.skeleton, rot.quat_fix_sign(quats, 0), roots, frame_time)
    except (TransitionError, bvh_io.BVHError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    print(f"wrote {args.out}: {C} context frames, {args.frames} generated, 1 target frame "
          f"(placed: {args.target_placement})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
