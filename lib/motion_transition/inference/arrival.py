"""The step onto the target: how far each joint moves from the last generated frame to the
target frame, against the largest step inside the transition, and an ease that removes the pop.

Pure NumPy, no model: the planted-feet work and the command line share it. Shapes follow
:mod:`motion_transition.conventions` (w-first quaternions ``(..., J, 4)``, cm, frames).

The sampler is trained to arrive at the target one frame after its last frame, but nothing
forces it to: a target it was not trained to reach (far away, behind the character, another
facing) leaves the last generated frame short of it, and the written clip jumps on its last
step. :func:`arrival_steps` measures that step; :func:`ease_onto_target` hides it over the last
``n`` generated frames of a finished clip, from where its last frame's step leads (the command
line's ``--ease-frames``). :func:`ease_frame_by_frame` does the same one frame at a time, each
frame judged by its own step (:func:`eased_frame`), so that a real-time loop, which cannot see
the last frame before it has played the others, gives the same frames: the run-time clean-up's
ease (:mod:`motion_transition.inference.foot_lock`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# A transition "pops" onto its target when a joint's last step (last generated frame -> target)
# is longer than POP_RATIO times that joint's largest step inside the transition AND longer than
# POP_MIN_CM (below it no pop is visible, whatever the ratio of two tiny steps), or when the
# hip's last step alone exceeds its largest in-transition step by more than HIP_EXCESS_CM.
POP_RATIO = 3.0
POP_MIN_CM = 10.0
HIP_EXCESS_CM = 10.0


def _qmul(a, b):
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack((aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw), axis=-1)


def _qconj(q):
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def _qpow(q, t):
    """``q`` (..., 4) unit, raised to ``t`` (broadcastable to (...,)): the slerp from identity to
    ``q`` (its shorter arc) at ``t``."""
    q = np.where(q[..., :1] < 0, -q, q)
    half = np.arccos(np.clip(q[..., 0], -1.0, 1.0))
    s = np.sin(half)
    safe = np.where(s > 1e-9, s, 1.0)
    scale = np.where(s > 1e-9, np.sin(t * half) / safe, t)  # sin(t h) / sin(h) -> t as h -> 0
    out = np.concatenate((np.cos(t * half)[..., None], q[..., 1:] * scale[..., None]), axis=-1)
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def smoothstep(x):
    """``3x² - 2x³`` on ``x`` clipped to [0, 1]: 0 -> 0, 1 -> 1, flat at both ends."""
    x = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def ease_weights(n: int, carry_velocity: bool = True) -> np.ndarray:
    """(n,) blend weights of the last ``n`` frames, rising to the target: ``smoothstep(k / n)``
    for ``k = 1..n`` (the last frame takes the whole correction), or ``smoothstep(k / (n + 1))``
    without ``carry_velocity`` (the target itself is the weight-1 frame)."""
    k = np.arange(1, n + 1, dtype=np.float64)
    return smoothstep(k / (n if carry_velocity else n + 1))


def ease_onto_target(local_quats, root_positions, target_quats, target_root, n: int, carry_velocity: bool = True):
    """Blend the last ``n`` of ``F`` frames onto the target frame so that no joint pops on the
    last step. Frames before the window are returned unchanged (copies).

    local_quats (..., F, J, 4) w-first, root_positions (..., F, 3): the frames leading to the
    target (e.g. context + generated; ``F >= 2``, ``0 <= n <= F``); target_quats (..., J, 4)
    and target_root (..., 3): the frame that follows them.

    With ``carry_velocity`` (the default) the motion keeps its pace: the mismatch is measured
    between the target and where the last frame's own step would lead (``p_F + (p_F - p_{F-1})``
    for the root, ``d · q_F`` with ``d = q_F · q_{F-1}⁻¹`` for each local rotation), and the
    frames of the window take the weighted share ``w_k`` (:func:`ease_weights`) of it: the root
    by ``p_k + w_k e``, each joint by ``e^{w_k} · q_k`` (a slerp of the correction from identity,
    the same weights). The last frame then lies one ordinary step before the target. Without it
    the mismatch is to the last frame itself: a plain blend of the window onto the target pose.
    Returns ``(local_quats, root_positions)`` of the same shapes, float64.
    """
    quats = np.array(local_quats, dtype=np.float64, copy=True)
    roots = np.array(root_positions, dtype=np.float64, copy=True)
    if n == 0:
        return quats, roots
    frames = quats.shape[-3]
    if not 0 < n <= frames or frames < 2:
        raise ValueError(f"an ease of {n} frames needs at least as many frames, and 2; got {frames}")
    target_q = np.asarray(target_quats, dtype=np.float64)
    target_p = np.asarray(target_root, dtype=np.float64)
    last_q, last_p = quats[..., -1, :, :], roots[..., -1, :]
    if carry_velocity:
        step = _qmul(last_q, _qconj(quats[..., -2, :, :]))
        predicted_q = _qmul(step, last_q)
        predicted_p = 2.0 * last_p - roots[..., -2, :]
    else:
        predicted_q, predicted_p = last_q, last_p
    error_q = _qmul(target_q, _qconj(predicted_q))  # (..., J, 4): what turns the prediction onto the target
    error_p = target_p - predicted_p                 # (..., 3)
    weights = ease_weights(n, carry_velocity)        # (n,)
    window = slice(frames - n, frames)
    correction = _qpow(error_q[..., None, :, :], weights[:, None])  # (..., n, J, 4)
    quats[..., window, :, :] = _qmul(correction, quats[..., window, :, :])
    roots[..., window, :] = roots[..., window, :] + weights[:, None] * error_p[..., None, :]
    return quats, roots


def eased_frame(quats, previous_quats, root, previous_root, target_quats, target_root, frames_left, weight):
    """One generated frame eased onto the target, from what a real-time loop has when it plays
    it: ``quats (..., J, 4)`` and ``root (..., 3)``, the frame before them (``previous_*``), the
    target frame's, the frames from this one to the target ``frames_left (...)`` and the share
    ``weight (...)`` of the mismatch to add. The mismatch is between the target and where this
    frame's own step, kept up for ``frames_left`` frames, would put the motion (the root by
    ``p + k (p - p_prev)``, each local rotation by ``d^k · q`` with ``d = q · q_prev⁻¹``); a
    frame on course is left as it is. Returns ``(quats, root)``, new float64 arrays."""
    quats, previous_quats = np.asarray(quats, np.float64), np.asarray(previous_quats, np.float64)
    root, previous_root = np.asarray(root, np.float64), np.asarray(previous_root, np.float64)
    frames_left = np.asarray(frames_left, np.float64)
    weight = np.asarray(weight, np.float64)
    step = _qmul(quats, _qconj(previous_quats))
    reached = _qmul(_qpow(step, frames_left[..., None]), quats)
    reached_root = root + frames_left[..., None] * (root - previous_root)
    mismatch = _qmul(np.asarray(target_quats, np.float64), _qconj(reached))
    eased = _qmul(_qpow(mismatch, weight[..., None]), quats)
    return eased, root + weight[..., None] * (np.asarray(target_root, np.float64) - reached_root)


def arrival_ramp(T: int, end: int, blend_frames: int) -> np.ndarray:
    """``(T,)``: 0 until ``blend_frames`` before ``end``, rising (smoothstep) to 1 at ``end``."""
    return 1.0 - smoothstep((end - np.arange(T)) / max(int(blend_frames), 1))


def ease_frame_by_frame(local_quats, root_positions, start: int, end: int, frames: int):
    """The clip ``(local_quats (..., T, J, 4), root_positions (..., T, 3))`` with its generated
    frames ``start .. end - 1`` eased onto the target frame ``end``, each by :func:`eased_frame`
    from its own step, at :func:`arrival_ramp`'s weight (0 until ``frames`` before the target,
    1 at it). Returns new float64 arrays; frames outside are unchanged."""
    q, p = np.array(local_quats, np.float64, copy=True), np.array(root_positions, np.float64, copy=True)
    times = np.arange(max(start, 1), end)
    weights = arrival_ramp(end, end, frames)[times]
    times, weights = times[weights > 0.0], weights[weights > 0.0]
    if not len(times):
        return q, p
    raw_q, raw_p = np.asarray(local_quats, np.float64), np.asarray(root_positions, np.float64)
    shape = raw_p[..., times, 0].shape
    q[..., times, :, :], p[..., times, :] = eased_frame(
        raw_q[..., times, :, :], raw_q[..., times - 1, :, :], raw_p[..., times, :], raw_p[..., times - 1, :],
        raw_q[..., end:end + 1, :, :], raw_p[..., end:end + 1, :], np.broadcast_to(end - times, shape),
        np.broadcast_to(weights, shape))
    return q, p


@dataclass
class ArrivalSteps:
    """The step onto the target, per joint (cm): ``last`` (J,) from the last generated frame to
    the target, ``largest`` (J,) the largest step arriving at a generated frame (the first from
    the last context frame). ``names`` (J,); joint 0 is the hip."""

    names: list[str]
    last: np.ndarray
    largest: np.ndarray

    @property
    def worst(self) -> int:
        """The joint that moves farthest on the last step."""
        return int(np.argmax(self.last))

    def pops(self) -> list[int]:
        """The joints whose last step is a pop (the rule of :data:`POP_RATIO`, :data:`POP_MIN_CM`
        and :data:`HIP_EXCESS_CM`), worst first."""
        ratio = (self.last > POP_RATIO * self.largest) & (self.last > POP_MIN_CM)
        ratio[0] |= self.last[0] > self.largest[0] + HIP_EXCESS_CM
        return [int(j) for j in np.argsort(-self.last) if ratio[j]]

    def summary(self) -> dict:
        w = self.worst
        return {"hip_cm": round(float(self.last[0]), 4),
                "hip_largest_in_transition_cm": round(float(self.largest[0]), 4),
                "worst_joint": self.names[w], "worst_joint_cm": round(float(self.last[w]), 4),
                "worst_joint_largest_in_transition_cm": round(float(self.largest[w]), 4),
                "pops": [self.names[j] for j in self.pops()],
                "per_joint_cm": {n: round(float(v), 4) for n, v in zip(self.names, self.last)},
                "per_joint_largest_in_transition_cm": {n: round(float(v), 4) for n, v in zip(self.names, self.largest)}}

    def line(self) -> str:
        """One line: ``hip 3.2 cm (largest in-transition step 4.1 cm), worst joint Toes_L ...``."""
        w = self.worst
        return (f"hip {self.last[0]:.1f} cm (largest in-transition step {self.largest[0]:.1f} cm), "
                f"worst joint {self.names[w]} {self.last[w]:.1f} cm (largest {self.largest[w]:.1f} cm)")


def arrival_steps(world_positions, n_generated: int, names) -> ArrivalSteps:
    """The :class:`ArrivalSteps` of a written clip: ``world_positions (F, J, 3)`` of its frames
    (context, then ``n_generated`` generated frames, then the target; at least the last context
    frame must be there: ``F >= n_generated + 2``), ``names (J,)``."""
    world = np.asarray(world_positions, dtype=np.float64)
    if n_generated < 1 or world.shape[0] < n_generated + 2:
        raise ValueError(f"need the last context frame, {n_generated} generated frames and the target; "
                         f"got {world.shape[0]} frames")
    steps = np.linalg.norm(np.diff(world[-(n_generated + 2):], axis=0), axis=-1)  # (n + 1, J)
    return ArrivalSteps(names=list(names), last=steps[-1], largest=steps[:-1].max(axis=0))
