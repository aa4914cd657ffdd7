"""The embedded default data set: a procedural LaFAN1-shaped character walking and running.

The study must run end to end without the (licence-restricted) LaFAN1 download, so this module
synthesises a small stand-in with the same file layout: 22 joints named as in LaFAN1, one BVH
per clip, file names ``{kind}{n}_subject{s}.bvh`` with subjects 1-4 for training and 5 for
testing. Everything is deterministic: the same arguments give byte-identical files.

How a clip is made (all in the units of :mod:`motion_transition.conventions`: cm, Y up,
ground ``y = 0``, 30 fps, radians inside, degrees in the file):

1. A *plan* of segments (walk 80-160 cm/s, run 250-400 cm/s, idle 0 cm/s), each with a turn
   rate of either sign, is smoothed into a per-frame speed ``v`` and heading ``psi``;
   integrating gives the ground trajectory ``g``.
2. A gait phase ``phi`` advances at the stride frequency of the current speed. Each foot (the
   right half a cycle after the left) touches down when its phase wraps and lifts off at the
   duty factor ``beta`` of the current speed (0.64 slow walk .. 0.36 run). At (near) zero
   speed the phase stops in double support, so the character stands on both feet.
3. Each stance gets one footstep, where the pelvis will be a little before mid-stance; the toe
   joint sits exactly on it for the whole stance (planted, height 2 cm) while the foot rolls
   onto the toe (heel-off). Swing feet travel between footsteps along a lifted arc.
4. The pelvis follows ``g`` with bob, sway, list, rotation, lean and banking into turns; it is
   lowered wherever a stance leg could not otherwise reach its ankle, and a swing ankle that
   trails out of reach is raised instead (the heel kick), so the rigid legs never overstretch.
5. Analytic two-bone IK gives thigh and shin rotations; spine, head and arms follow the phase
   (chest counter-rotation, level gaze, arms swinging opposite the legs).

A clip is simulated with two seconds of margin on both sides that are then cut off, so it
starts and ends mid-motion rather than from rest.
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from motion_transition.conventions import FPS
from motion_transition.data import bvh as _bvh
from motion_transition.data import rotations
from motion_transition.data.bvh.format import BVH
from motion_transition.data.synthetic_body import (CLIP_KINDS, FOOT_PHASE_OFFSETS, HEAD, HIPS, JOINT_CHANNELS,
                                                   JOINT_NAMES, L_ARM, L_FOOT, L_FOREARM, L_HAND, L_LEG, L_TOE, L_UPLEG,
                                                   NECK, PARENTS, R_ARM, R_FOOT, R_FOREARM, R_HAND, R_LEG, R_TOE,
                                                   R_UPLEG, ROOT_CHANNELS, SHIN, SPINE, SPINE1, SPINE2, SUBJECT_STYLES,
                                                   THIGH, TOE_OFFSET, GaitStyle, foot_track, gait_parameters,
                                                   hip_joints, integrate_path, integrate_phase, lift_swing_ankle,
                                                   normalize, pelvis, plan_targets, reach_drop, rot_x, rot_y, rot_z,
                                                   synthetic_end_sites, synthetic_skeleton, two_bone_ik)
from motion_transition.util import atomic

__all__ = [
    "JOINT_NAMES",
    "PARENTS",
    "ROOT_CHANNELS",
    "JOINT_CHANNELS",
    "CLIP_KINDS",
    "GaitStyle",
    "SUBJECT_STYLES",
    "synthetic_skeleton",
    "synthetic_end_sites",
    "plan_targets",
    "synthesize_clip",
    "clip_names",
    "generate_synthetic",
]


# --- 5. assembly -----------------------------------------------------------------------------


def synthesize_clip(
    kind: str, n_frames: int, rng: np.random.Generator, style: GaitStyle = GaitStyle(), name: str = "synthetic"
) -> BVH:
    """One procedural clip as a :class:`~motion_transition.data.bvh.BVH` of the synthetic skeleton.

    ``kind``: ``"walk"``, ``"run"`` or ``"mixed"`` (see :func:`~motion_transition.data.synthetic_body.plan_targets`); ``n_frames`` at
    30 fps; ``rng`` supplies every random choice, so the clip is a function of its state.
    """
    pad = 60  # simulated before and after the clip so that its edges are mid-gait, not a cold start
    n = n_frames + 2 * pad
    speed, turn = plan_targets(kind, n, rng, style, lead_in=pad)
    psi0 = rng.uniform(-math.pi, math.pi)
    start = rng.uniform(-300.0, 300.0, size=2)
    phi0 = rng.uniform(0.0, 1.0)

    v, psi, omega, g = integrate_path(speed, turn, psi0, start)
    gp = gait_parameters(v, style)
    phi, stance, end = integrate_phase(gp["freq"], gp["beta"], v, phi0)
    idle_t = np.arange(n) / FPS

    feet = [
        foot_track(np.mod(phi + offset, 1.0), stance[f], end[f], gp, g, psi, side, style)
        for f, (side, offset) in enumerate(zip((1.0, -1.0), FOOT_PHASE_OFFSETS))
    ]
    foot_rot = [rot_y(f["yaw"]) @ rot_x(f["pitch"]) for f in feet]
    ankles = [f["toe"] - R @ TOE_OFFSET for f, R in zip(feet, foot_rot)]

    root, root_rot = pelvis(g, psi, omega, v, phi, gp, idle_t)
    root[:, 1] -= reach_drop(hip_joints(root, root_rot), ankles, [f["stance"] for f in feet])
    hips = hip_joints(root, root_rot)
    ankles = [lift_swing_ankle(h, a, f["swing"], f["stance"]) for h, a, f in zip(hips, ankles, feet)]

    local = np.tile(np.eye(3), (n, len(JOINT_NAMES), 1, 1))
    local[:, HIPS] = root_rot
    pelvis_fwd = root_rot[:, :, 2] * [1.0, 0.0, 1.0]
    for (upleg, leg, foot, toe), f, R_foot, hip, ankle in zip(
        ((L_UPLEG, L_LEG, L_FOOT, L_TOE), (R_UPLEG, R_LEG, R_FOOT, R_TOE)),
        feet,
        foot_rot,
        hips,
        ankles,
    ):
        foot_fwd = np.stack([np.sin(f["yaw"]), 0.0 * f["yaw"], np.cos(f["yaw"])], -1)
        pole = normalize(normalize(pelvis_fwd) + foot_fwd)
        R_thigh, R_shin, _ = two_bone_ik(hip, ankle, pole, THIGH, SHIN)
        local[:, upleg] = np.swapaxes(root_rot, -1, -2) @ R_thigh
        local[:, leg] = np.swapaxes(R_thigh, -1, -2) @ R_shin
        local[:, foot] = np.swapaxes(R_shin, -1, -2) @ R_foot
        local[:, toe] = rot_x(f["toe_bend"])

    _upper_body(local, phi, gp, idle_t)

    keep = slice(pad, pad + n_frames)
    euler = np.degrees(rotations.matrix_to_euler(local[keep], "ZYX"))  # (F, J, 3): Z, Y, X
    motion = np.concatenate([root[keep], euler.reshape(n_frames, -1)], axis=1)
    names, parents, offsets = synthetic_skeleton()
    return BVH(
        names=names,
        parents=parents,
        offsets=offsets,
        channels=[ROOT_CHANNELS] + [JOINT_CHANNELS] * (len(names) - 1),
        end_sites=synthetic_end_sites(),
        frame_time=1.0 / FPS,
        motion=motion,
        source=f"synthetic:{name}",
    )


def _upper_body(local, phi, gp, idle_t):
    """Fill spine, head and arm local rotations of ``local (N, 22, 3, 3)`` in place.

    The chest counter-rotates against the pelvis, the neck undoes the trunk lean so the head
    looks ahead, and each arm swings opposite its leg (left arm forward at right touchdown).
    """
    n = len(phi)
    beta = gp["beta"]
    cyc = np.cos(2.0 * math.pi * phi)  # +1 at left touchdown
    c1 = np.cos(2.0 * math.pi * (phi - beta / 2.0))
    still = 1.0 - gp["moving"]
    breath = math.radians(0.8) * np.sin(2.0 * math.pi * 0.25 * idle_t)
    # 1.6x the pelvis rotation spread over three joints leaves the chest turned the other way.
    spine_yaw = 1.6 * gp["pelvis_yaw"] * cyc / 3.0
    spine_roll = -gp["pelvis_roll"] * c1 / 3.0
    spine_pitch = gp["spine_lean"] / 3.0 + breath
    for j in (SPINE, SPINE1, SPINE2):
        local[:, j] = rot_y(spine_yaw) @ rot_x(spine_pitch) @ rot_z(spine_roll)
    chest_yaw = 0.6 * gp["pelvis_yaw"] * cyc
    look = still * math.radians(6.0) * np.sin(2.0 * math.pi * 0.07 * idle_t + 0.5)
    level = -(gp["lean"] + gp["spine_lean"]) / 2.0
    local[:, NECK] = rot_x(level - breath)
    local[:, HEAD] = rot_y(-chest_yaw + look) @ rot_x(level)

    hang = still * math.radians(2.0) * np.sin(2.0 * math.pi * 0.23 * idle_t)
    abduct = math.radians(8.0) * np.ones(n)
    for side, arm, forearm, hand, swing in (
        (1.0, L_ARM, L_FOREARM, L_HAND, gp["arm_swing"] * cyc + hang),
        (-1.0, R_ARM, R_FOREARM, R_HAND, -gp["arm_swing"] * cyc - hang),
    ):
        # Positive X rotation carries the hanging arm backwards; the elbow bends more in front.
        forward = np.clip(-swing / np.maximum(gp["arm_swing"], 1e-6), -1.0, 1.0) * (gp["arm_swing"] > 1e-6)
        elbow = gp["elbow"] + math.radians(10.0) * (1.0 + forward) / 2.0
        local[:, arm] = rot_z(side * abduct) @ rot_x(swing)
        local[:, forearm] = rot_x(-elbow)
        local[:, hand] = rot_x(np.full(n, -math.radians(5.0)))


# --- 6. the data set -------------------------------------------------------------------------


def clip_names(subject: int, clips_per_subject: int) -> list[tuple[str, str]]:
    """``[(kind, stem), ...]`` for one subject, e.g. ``("walk", "walk1_subject1")``.

    Kinds rotate with the subject so that, at two clips per subject, every kind appears in
    training and the test subject 5 gets a run and a mixed clip.
    """
    counts: dict[str, int] = {}
    out = []
    for c in range(clips_per_subject):
        kind = CLIP_KINDS[(c + subject - 1) % len(CLIP_KINDS)]
        counts[kind] = counts.get(kind, 0) + 1
        out.append((kind, f"{kind}{counts[kind]}_subject{subject}"))
    return out


def generate_synthetic(out_dir, clips_per_subject: int = 2, frames_per_clip: int = 400, seed: int = 0) -> list[Path]:
    """Write the synthetic data set (5 subjects x ``clips_per_subject`` BVH files) to ``out_dir``.

    Subjects 1-4 are the training split and 5 the test split, as in LaFAN1. Each clip has
    ``frames_per_clip`` frames at 30 fps and its own random stream derived from
    ``(seed, subject, clip)``, so files are byte-identical for the same arguments and a clip
    does not change when ``clips_per_subject`` grows. Returns the written paths in order.

    When ``out_dir`` does not exist yet the set is built in a temporary sibling folder that is
    renamed into place at the end, so an interrupted run never leaves a folder that looks
    complete (the data loader generates the set only when the folder is missing).
    """
    if clips_per_subject < 1 or frames_per_clip < 2:
        raise ValueError("need at least one clip per subject and two frames per clip")
    out = Path(out_dir)
    fresh = not out.exists()
    if fresh:
        out.parent.mkdir(parents=True, exist_ok=True)
        target = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    else:
        target = out
    try:
        names = []
        for subject, style in SUBJECT_STYLES.items():
            for c, (kind, stem) in enumerate(clip_names(subject, clips_per_subject)):
                rng = np.random.default_rng([seed, subject, c])
                bvh = synthesize_clip(kind, frames_per_clip, rng, style, name=stem)
                _bvh.write_bvh(bvh, target / f"{stem}.bvh")
                names.append(f"{stem}.bvh")
        if fresh:
            os.chmod(target, 0o777 & ~atomic.current_umask())  # mkdtemp makes it private; match a plain mkdir
            try:
                os.replace(target, out)
            except OSError:
                if not out.is_dir():
                    raise
                # Another process generated the set meanwhile; the files are byte-identical for
                # the same arguments, so its folder stands and ours goes.
                shutil.rmtree(target, ignore_errors=True)
    except BaseException:
        if fresh:
            shutil.rmtree(target, ignore_errors=True)
        raise
    return [out / name for name in names]

