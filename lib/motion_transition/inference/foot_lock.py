"""Foot-contact clean-up at run time: feet held where they touched down, by two-bone leg IK.

An option of the generator and the real-time path, never a replacement for the model's own
figures (the benchmark reports it as its own row, "+ clean-up"). Pure NumPy on the clip a
transition wrote; conventions: :mod:`motion_transition.conventions` (w-first quaternions
``(..., J, 4)``, cm, Y up, frames).

1. **Contacts from the generated motion**, as the benchmark's foot-skate metric sees a planted
   foot: the toe lower than ``FOOT_SKATE_HEIGHT_CM`` above the planted toe height and slower
   than ``CONTACT_SPEED_CM_PER_FRAME`` over the ground.
2. **Anchors**: at the first frame of each contact, the ankle's position and the foot's global
   rotation; through the contact the foot is held there.
3. **Blends**: after a contact ends the hold fades over ``blend_frames`` (smoothstep). Before
   the target frame, a foot planted there too slides from where it is held onto the target's
   foot over the last ``blend_frames``; one lifted there is let go over them, so that the
   motion leads into it. No joint jumps at the target.
4. **Two-bone IK** of upper leg and knee (lengths kept, the knee turned in the plane it bends
   in) puts the ankle on the held position; the foot's local rotation is then set so that its
   global rotation is the held one, and the toe follows.
5. **The last frames eased onto the target** (before the feet are held): at each of the last
   ``blend_frames`` generated frames the pose the motion would reach at the target frame if it
   kept its current velocity (the root's, and each joint's local rotation's, from the frame
   before) is compared with the target's, and :func:`arrival_ramp` of the difference is added.
   A transition that would land on the target is left as it is, and one that keeps moving is
   not stopped early; each frame looks back one frame and at the target only, so a real-time
   loop does the same (:class:`FootLockStream`; :func:`motion_transition.inference.arrival.eased_frame`).
"""

from __future__ import annotations

import math

import numpy as np

from motion_transition import conventions
from motion_transition.data import rotations as rot
from motion_transition.data.skeleton import Skeleton, forward_kinematics_quat
from motion_transition.inference.arrival import arrival_ramp, ease_frame_by_frame, smoothstep

UP = conventions.UP_AXIS
# [open] Hold feet only while the hip moves slower than this over the ground (cm/frame, 30 cm/s):
# measured by benchmarks/bench_foot_lock.py on the released pair, holding every contact also in
# locomotion (where a planted toe rolls and slides a little in the ground truth too) cost up to
# 8 % of L2P on walks, while under this limit the walks, turns and runs are left as generated and
# the standing windows' feet still stop.
STANDING_HIP_SPEED_CM_PER_FRAME = 1.0
_GROUND_AXES = tuple(axis for axis in range(3) if axis != UP)


def _normalise(v, eps=1e-9):
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), eps)


def _axis_angle(axis, angle):
    """Quaternions ``(..., 4)`` of ``angle`` radians about unit ``axis`` ``(..., 3)``."""
    half = 0.5 * np.asarray(angle)[..., None]
    return np.concatenate((np.cos(half), np.sin(half) * axis), axis=-1)


def _angle_between(u, v):
    return np.arccos(np.clip((_normalise(u) * _normalise(v)).sum(-1), -1.0, 1.0))


def two_bone_ik(root_global, knee_global, root_local, knee_local, root_pos, knee_pos, ankle_pos, target):
    """Local rotations of a two-bone chain (root joint ``a``, knee ``b``, ankle ``c``) that put
    the ankle on ``target``, bone lengths kept.

    ``*_global``: the global rotations of ``a`` and ``b`` ``(..., 4)``; ``*_local``: their local
    rotations; positions ``(..., 3)``. Returns ``(root_local, knee_local)``. The chain first
    bends in the plane it already bends in (root and knee about that plane's normal, which keeps
    the direction from root to ankle and changes only its length to the target's distance), then
    swings about the root onto the target. A target beyond reach straightens the leg toward it."""
    ab, bc, ac = knee_pos - root_pos, ankle_pos - knee_pos, ankle_pos - root_pos
    upper, lower = np.linalg.norm(ab, axis=-1), np.linalg.norm(bc, axis=-1)
    at = target - root_pos
    reach = np.clip(np.linalg.norm(at, axis=-1), np.abs(upper - lower) + 1e-4, upper + lower - 1e-4)
    # Interior angles now (at the root between the chain's line and the upper bone; at the knee
    # between its bones) and, by the law of cosines, those of the triangle the target asks for.
    root_now, knee_now = _angle_between(ac, ab), _angle_between(-ab, bc)
    root_wanted = np.arccos(np.clip((upper ** 2 + reach ** 2 - lower ** 2) / (2 * upper * reach), -1, 1))
    knee_wanted = np.arccos(np.clip((upper ** 2 + lower ** 2 - reach ** 2) / (2 * upper * lower), -1, 1))
    normal = np.cross(ac, ab)
    # A straight leg has no plane of its own: the one that holds the knee's forward axis.
    forward = rot.quat_rotate(knee_global, np.broadcast_to(np.array([0.0, 0.0, 1.0]), ac.shape).copy())
    straight = np.linalg.norm(normal, axis=-1, keepdims=True) < 1e-6
    normal = _normalise(np.where(straight, np.cross(ac, forward), normal))
    swing_axis = np.cross(ac, at)
    aligned = np.linalg.norm(swing_axis, axis=-1, keepdims=True) < 1e-9
    swing_axis = _normalise(np.where(aligned, normal, swing_axis))

    def about(global_rotation, axis, angle):
        """A local rotation about the global ``axis``, in the joint's own frame."""
        return _axis_angle(rot.quat_rotate(rot.quat_conjugate(global_rotation), axis), angle)

    # Turning about the normal (ac x ab) by a positive angle carries the upper bone away from the
    # line root -> ankle, and at the knee opens the angle between the bones: each joint turns by
    # what its interior angle must grow.
    bend_root = about(root_global, normal, root_wanted - root_now)
    bend_knee = about(knee_global, normal, knee_wanted - knee_now)
    swing = about(root_global, swing_axis, _angle_between(ac, at))
    # Globally: the swing after the bend, R_swing R_bend G_a, which in the root's frame is the
    # swing's local rotation before the bend's.
    root_local = rot.quat_mul(root_local, rot.quat_mul(swing, bend_root))
    knee_local = rot.quat_mul(knee_local, bend_knee)
    return rot.quat_normalize(root_local), rot.quat_normalize(knee_local)


def foot_contacts(toe_positions, toe_height: float, height=conventions.FOOT_SKATE_HEIGHT_CM,
                  speed=conventions.CONTACT_SPEED_CM_PER_FRAME):
    """``(..., T)`` booleans: the toe planted at each frame (its height above ``toe_height``
    under ``height`` cm, its horizontal speed from the previous frame under ``speed`` cm/frame;
    frame 0 by its speed to frame 1). ``toe_positions`` ``(..., T, 3)``."""
    ground = np.delete(toe_positions, UP, axis=-1)
    step = np.linalg.norm(np.diff(ground, axis=-2), axis=-1)
    step = np.concatenate((step[..., :1], step), axis=-1)
    low = toe_positions[..., UP] - toe_height < height
    return low & (step < speed)


def hold_weights(contacts, start: int, end: int, blend_frames: int, fade_at_end=True) -> tuple[np.ndarray, np.ndarray]:
    """Per frame of a clip ``(..., T)``: how much the foot is held ``(..., T)`` in [0, 1] and the
    frame whose pose it is held at ``(..., T)`` (ints; -1 where not held). Only the generated
    frames ``start .. end - 1`` are changed; a contact begun in the context holds the pose of
    the last context frame. The hold fades over ``blend_frames`` after a contact, and before
    ``end`` where ``fade_at_end`` (a bool, or one per clip ``(...)``) is true: where it is false
    (the target's own foot is planted) the hold lasts to the end and the caller moves the held
    pose onto the target's (:func:`arrival_ramp`)."""
    contacts = np.asarray(contacts, bool)
    shape, T = contacts.shape[:-1], contacts.shape[-1]
    weight = np.zeros(contacts.shape)
    anchor = np.full(contacts.shape, -1, dtype=np.int64)
    flat_c, flat_w, flat_a = contacts.reshape(-1, T), weight.reshape(-1, T), anchor.reshape(-1, T)
    fade = max(int(blend_frames), 1)
    fades = np.broadcast_to(np.asarray(fade_at_end, bool), shape).reshape(-1)
    for c, w, a, fade_end in zip(flat_c, flat_w, flat_a, fades):
        held_at, since_release = -1, None
        for i in range(T):
            if c[i]:
                held_at = i if held_at < 0 or since_release is not None else held_at
                since_release = None
                w[i], a[i] = 1.0, held_at
            elif held_at >= 0:
                since_release = 1 if since_release is None else since_release + 1
                if since_release < fade:
                    w[i], a[i] = 1.0 - smoothstep(since_release / fade), held_at
                else:
                    held_at, since_release = -1, None
        if fade_end:  # the target's foot is in the air: let the motion lead into it
            w *= 1.0 - arrival_ramp(T, end, fade)
        w[:start] = 0.0
        w[end:] = 0.0
        # A contact begun in the context is held where the last unchanged frame put the foot,
        # so the first generated frame does not jump back to where it touched down.
        np.maximum(a, start - 1, out=a, where=a >= 0)
        a[w == 0.0] = -1
    return weight.reshape(shape + (T,)), anchor.reshape(shape + (T,))


def _check_leg_chains(skeleton: Skeleton, legs) -> None:
    """Raise ValueError unless each leg ``(upper, knee, foot, toe)`` (joint indices) is a chain,
    each joint the parent of the next: the IK turns the upper leg and knee, and the foot's local
    rotation is set under the knee."""
    for upper, knee, foot, toe in legs:
        if not (skeleton.parents[knee] == upper and skeleton.parents[foot] == knee and skeleton.parents[toe] == foot):
            raise ValueError(f"lock_feet needs legs as chains upper leg -> knee -> foot -> toe; "
                             f"{[skeleton.names[j] for j in (upper, knee, foot, toe)]} is not one")


def lock_feet(local_quats, root_positions, skeleton: Skeleton, start: int, end: int, toe_height=None,
              blend_frames: int = 4, hip_speed_limit=None, ease: bool = True):
    """The clip with its last frames eased onto the target (``ease``: :func:`~motion_transition.inference.arrival.ease_frame_by_frame`)
    and its feet held through their contacts: ``(local_quats (..., T, J, 4), root_positions
    (..., T, 3))`` in, the same out (new arrays; only frames ``start .. end - 1`` change: without
    ``ease``, only the legs' local rotations). ``end``: the target frame (not changed). ``toe_height``:
    the planted toe height (the benchmark's ``toe_ground_height``); None takes the lowest toe
    height over the frames outside the transition. ``hip_speed_limit`` (cm/frame): only while the
    hip moves slower over the ground than this is a planted foot held (None: always); in
    locomotion a toe rolls and slides a little even in the ground truth, and holding it there
    costs accuracy. Also returns the contacts found, ``(..., T, 2)`` (left, right)."""
    q = np.array(local_quats, dtype=np.float64, copy=True)
    p = np.array(root_positions, dtype=np.float64, copy=True)
    if ease:
        q, p = ease_frame_by_frame(q, p, start, end, blend_frames)
    gq, gp = (np.asarray(x) for x in forward_kinematics_quat(q, p, skeleton.offsets, skeleton.parents))
    legs = (skeleton.lower[:4], skeleton.lower[4:])
    _check_leg_chains(skeleton, legs)
    if toe_height is None:
        outside = np.r_[0:start, end:q.shape[-3]]
        toes = gp[..., outside, :, :][..., [leg[3] for leg in legs], UP]
        toe_height = float(toes.min())
    contacts = np.stack([foot_contacts(gp[..., leg[3], :], toe_height) for leg in legs], axis=-1)
    if hip_speed_limit is not None:
        hip = np.delete(p, UP, axis=-1)
        hip_step = np.linalg.norm(np.diff(hip, axis=-2), axis=-1)
        hip_step = np.concatenate((hip_step[..., :1], hip_step), axis=-1)
        contacts &= (hip_step < hip_speed_limit)[..., None]
    ramp = arrival_ramp(q.shape[-3], end, blend_frames)
    for side, (upper, knee, foot, _toe) in enumerate(legs):
        # The target frame's speed would be measured from the generated frame before it, drift
        # and all: a target toe on the ground counts as planted by its height alone.
        planted_at_target = gp[..., end, legs[side][3], UP] - toe_height < conventions.FOOT_SKATE_HEIGHT_CM
        weight, anchor = hold_weights(contacts[..., side], start, end, blend_frames, fade_at_end=~planted_at_target)
        held = anchor >= 0
        if not held.any():
            continue
        index = np.where(held, anchor, 0)
        ankle_anchor = np.take_along_axis(gp[..., foot, :], index[..., None], axis=-2)
        foot_anchor = np.take_along_axis(gq[..., foot, :], index[..., None], axis=-2)
        # Where the target's foot is planted too, the held pose slides onto it over the last
        # frames (by however little the two differ) instead of jumping at the target frame.
        onto = np.where(planted_at_target[..., None], ramp, 0.0)
        ankle_anchor = ankle_anchor + onto[..., None] * (gp[..., end:end + 1, foot, :] - ankle_anchor)
        foot_anchor = rot.quat_slerp(foot_anchor, np.broadcast_to(gq[..., end:end + 1, foot, :], foot_anchor.shape).copy(),
                                     onto)
        w = weight[..., None]
        target = (1 - w) * gp[..., foot, :] + w * ankle_anchor
        foot_global = rot.quat_slerp(gq[..., foot, :], foot_anchor, weight)
        root_local, knee_local = two_bone_ik(gq[..., upper, :], gq[..., knee, :], q[..., upper, :], q[..., knee, :],
                                             gp[..., upper, :], gp[..., knee, :], gp[..., foot, :], target)
        q[..., upper, :] = np.where(held[..., None], root_local, q[..., upper, :])
        q[..., knee, :] = np.where(held[..., None], knee_local, q[..., knee, :])
        # The foot's local rotation under the knee's new global one keeps it held (the upper
        # leg's parent, above the legs, is unchanged).
        above = gq[..., skeleton.parents[upper], :]
        knee_global = rot.quat_mul(rot.quat_mul(above, q[..., upper, :]), q[..., knee, :])
        foot_local = rot.quat_normalize(rot.quat_mul(rot.quat_conjugate(knee_global), foot_global))
        q[..., foot, :] = np.where(held[..., None], foot_local, q[..., foot, :])
    return q, p, contacts


# --- one frame in plain floats ------------------------------------------------------------------
# FootLockStream works on one character a frame, where a NumPy or torch call on a 3- or 4-vector
# costs far more in overhead than its arithmetic. These helpers do the same sums on tuples of
# Python floats (vectors (x, y, z), quaternions (w, x, y, z), as in :mod:`motion_transition.conventions`),
# in the order the broadcasting functions above and in ``data.rotations`` do them, so that both
# agree to round-off. (Where a leg is nearly straight, the IK's arccos of a dot product near 1
# magnifies a last-bit difference in the joint positions about 1/angle times, in both alike.)


def _q_mul(a, b):
    """Hamilton product ``a * b`` of two quaternions (``b`` applied first)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def _q_conj(q):
    """The inverse of a unit quaternion."""
    return (q[0], -q[1], -q[2], -q[3])


def _q_rotate(q, v):
    """The vector ``v`` rotated by the unit quaternion ``q = (w, u)``: ``v + w t + u x t`` with
    ``t = 2 u x v`` (``data.rotations.quat_rotate``)."""
    w, ux, uy, uz = q
    vx, vy, vz = v
    tx, ty, tz = 2.0 * (uy * vz - uz * vy), 2.0 * (uz * vx - ux * vz), 2.0 * (ux * vy - uy * vx)
    return (vx + w * tx + (uy * tz - uz * ty), vy + w * ty + (uz * tx - ux * tz), vz + w * tz + (ux * ty - uy * tx))


def _q_normalise(q, eps=1e-12):
    """``q`` scaled to unit length (``data.rotations.quat_normalize``)."""
    w, x, y, z = q
    n = max(math.sqrt(w * w + x * x + y * y + z * z), eps)
    return (w / n, x / n, y / n, z / n)


def _q_slerp(q0, q1, t):
    """``data.rotations.quat_slerp`` of two quaternions at the float ``t``: the shorter arc, ``t = 0`` gives ``q0``."""
    dot = q0[0] * q1[0] + q0[1] * q1[1] + q0[2] * q1[2] + q0[3] * q1[3]
    if dot < 0:
        q1 = (-q1[0], -q1[1], -q1[2], -q1[3])
    theta = math.acos(min(abs(dot), 1.0))
    sin_theta = math.sin(theta)
    if sin_theta < 1e-6:
        w0, w1 = 1.0 - t, t
    else:
        w0, w1 = math.sin((1.0 - t) * theta) / sin_theta, math.sin(t * theta) / sin_theta
    return _q_normalise((w0 * q0[0] + w1 * q1[0], w0 * q0[1] + w1 * q1[1], w0 * q0[2] + w1 * q1[2],
                         w0 * q0[3] + w1 * q1[3]))


def _ground_distance(a, b) -> float:
    """The distance over the ground (the plane normal to ``UP``) between the points ``a`` and
    ``b`` (3 floats each, cm)."""
    g, h = _GROUND_AXES
    dg, dh = a[g] - b[g], a[h] - b[h]
    return math.sqrt(dg * dg + dh * dh)


def _v_sub(a, b):
    """``a - b`` of two 3-vectors."""
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _v_cross(a, b):
    """``a x b`` of two 3-vectors."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _v_norm(v):
    """The length of a 3-vector."""
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


def _v_normalise(v, eps=1e-9):
    """``v`` over its length, the length floored at ``eps`` (:func:`_normalise`)."""
    n = max(_v_norm(v), eps)
    return (v[0] / n, v[1] / n, v[2] / n)


def _v_angle(u, v):
    """The angle (radians) between the vectors ``u`` and ``v`` (:func:`_angle_between`)."""
    u, v = _v_normalise(u), _v_normalise(v)
    return math.acos(min(max(u[0] * v[0] + u[1] * v[1] + u[2] * v[2], -1.0), 1.0))


def _two_bone_ik_frame(root_global, knee_global, root_local, knee_local, root_pos, knee_pos, ankle_pos, target):
    """:func:`two_bone_ik` of one chain in plain floats: quaternions and positions as tuples,
    ``(root_local, knee_local)`` back as tuples; the same steps, in the same order."""
    ab, bc, ac = _v_sub(knee_pos, root_pos), _v_sub(ankle_pos, knee_pos), _v_sub(ankle_pos, root_pos)
    upper, lower = _v_norm(ab), _v_norm(bc)
    at = _v_sub(target, root_pos)
    reach = min(max(_v_norm(at), abs(upper - lower) + 1e-4), upper + lower - 1e-4)
    root_now, knee_now = _v_angle(ac, ab), _v_angle((-ab[0], -ab[1], -ab[2]), bc)
    root_wanted = math.acos(min(max((upper * upper + reach * reach - lower * lower) / (2 * upper * reach), -1.0), 1.0))
    knee_wanted = math.acos(min(max((upper * upper + lower * lower - reach * reach) / (2 * upper * lower), -1.0), 1.0))
    normal = _v_cross(ac, ab)
    if _v_norm(normal) < 1e-6:  # a straight leg: the plane that holds the knee's forward axis
        normal = _v_cross(ac, _q_rotate(knee_global, (0.0, 0.0, 1.0)))
    normal = _v_normalise(normal)
    swing_axis = _v_cross(ac, at)
    if _v_norm(swing_axis) < 1e-9:
        swing_axis = normal
    swing_axis = _v_normalise(swing_axis)

    def about(global_rotation, axis, angle):
        """A local rotation about the global ``axis``, in the joint's own frame."""
        x, y, z = _q_rotate(_q_conj(global_rotation), axis)
        half = 0.5 * angle
        s = math.sin(half)
        return (math.cos(half), s * x, s * y, s * z)

    bend_root = about(root_global, normal, root_wanted - root_now)
    bend_knee = about(knee_global, normal, knee_wanted - knee_now)
    swing = about(root_global, swing_axis, _v_angle(ac, at))
    return (_q_normalise(_q_mul(root_local, _q_mul(swing, bend_root))),
            _q_normalise(_q_mul(knee_local, bend_knee)))


def _leg_chain(skeleton: Skeleton, legs):
    """The joints a step's forward kinematics visits, parents first: every leg joint and all
    the joints above them, as ``(joint, parent, offset)`` with ``parent`` -1 at the root and
    ``offset`` a tuple of 3 floats (cm)."""
    parents = [int(j) for j in skeleton.parents]
    needed = set()
    for joint in (j for leg in legs for j in leg):
        while joint >= 0 and joint not in needed:
            needed.add(joint)
            joint = parents[joint]
    return [(j, parents[j], tuple(float(x) for x in skeleton.offsets[j])) for j in sorted(needed)]


def _chain_kinematics(chain, local_quats, root_position):
    """Forward kinematics of the joints in ``chain`` (:func:`_leg_chain`) alone: the global
    rotations and positions, dicts of joint -> tuple, from ``local_quats`` (a (J, 4) nested
    list or array rows) and the root's position (3 floats), as
    :func:`~motion_transition.data.skeleton.forward_kinematics_quat` computes them."""
    gq, gp = {}, {}
    for joint, parent, offset in chain:
        if parent < 0:
            gq[joint], gp[joint] = tuple(local_quats[joint]), tuple(root_position)
            continue
        rotation, position = gq[parent], gp[parent]
        gq[joint] = _q_mul(rotation, local_quats[joint])
        x, y, z = _q_rotate(rotation, offset)
        gp[joint] = (x + position[0], y + position[1], z + position[2])
    return gq, gp


# --- one frame of every joint, in arrays (the ease) ---------------------------------------------
# The ease turns all J joints, so it stays vectorised, but each quaternion product is one matrix
# product of an outer product instead of arrival._qmul's unstack, sixteen products and restack.


def _hamilton_matrix(conjugate_right: bool) -> np.ndarray:
    """``(16, 4)``: the quaternion product as a linear map of the outer product, ``a * b`` (or
    ``a * conj(b)``) ``= (a[:, :, None] * b[:, None, :]).reshape(-1, 16) @ M``."""
    m = np.zeros((4, 4, 4))
    for k, terms in enumerate((((0, 0, 1), (1, 1, -1), (2, 2, -1), (3, 3, -1)),
                               ((0, 1, 1), (1, 0, 1), (2, 3, 1), (3, 2, -1)),
                               ((0, 2, 1), (1, 3, -1), (2, 0, 1), (3, 1, 1)),
                               ((0, 3, 1), (1, 2, 1), (2, 1, -1), (3, 0, 1)))):
        for i, j, sign in terms:
            m[i, j, k] = sign * (-1 if conjugate_right and j > 0 else 1)
    return m.reshape(16, 4)


_HAMILTON = _hamilton_matrix(False)
_HAMILTON_CONJ = _hamilton_matrix(True)


def _joints_mul(a, b, conjugate_right=False):
    """``a * b`` (or ``a * conj(b)``) joint by joint, ``(J, 4)`` each: one matrix product, not a
    dozen small array operations."""
    return (a[:, :, None] * b[:, None, :]).reshape(-1, 16) @ (_HAMILTON_CONJ if conjugate_right else _HAMILTON)


def _joints_pow(q, t: float):
    """``(J, 4)`` unit quaternions raised to the float ``t`` (``arrival._qpow``: the shorter arc)."""
    q = np.where(q[:, :1] < 0, -q, q)
    half = np.arccos(np.minimum(q[:, 0], 1.0))  # w >= 0 now: only the clip at 1 can bite
    s = np.sin(half)
    turned = t * half
    # sin(t h) / sin(h), which tends to t as h -> 0
    scale = np.divide(np.sin(turned), s, out=np.full_like(s, t), where=s > 1e-9)
    out = np.empty_like(q)
    out[:, 0] = np.cos(turned)
    np.multiply(q[:, 1:], scale[:, None], out=out[:, 1:])
    return out / np.sqrt((out * out).sum(-1))[:, None]


def _eased_pose(quats, previous_quats, root, previous_root, target_quats, target_root, frames_left: int, weight: float):
    """:func:`~motion_transition.inference.arrival.eased_frame` of one frame, ``(J, 4)`` and
    ``(3,)`` arrays, ``frames_left`` and ``weight`` plain numbers: the same figures, to round-off."""
    k = float(frames_left)
    reached = _joints_mul(_joints_pow(_joints_mul(quats, previous_quats, True), k), quats)
    mismatch = _joints_mul(target_quats, reached, True)
    eased = _joints_mul(_joints_pow(mismatch, weight), quats)
    reached_root = root + k * (root - previous_root)
    return eased, root + weight * (target_root - reached_root)


class FootLockStream:
    """:func:`lock_feet` frame by frame, for a real-time loop: give it the context and the
    target when a transition starts, then each generated frame as it is made; it returns the
    frame with the feet held, the same frames :func:`lock_feet` gives for the whole clip (every
    decision it takes looks back only, or at the target, which a transition knows from its
    start).

    A step costs tens of microseconds, not milliseconds: what does not change from frame to frame
    (the ramp, the release weights, the legs' chains and bone offsets, the target's feet) is
    worked out here once, a step runs forward kinematics only down the joints the legs hang from
    (hip -> upper legs -> knees -> feet -> toes) and the IK in plain floats, and only the ease,
    which touches every joint, uses arrays."""

    def __init__(self, skeleton: Skeleton, context_quats, context_roots, target_quat, target_root, n_frames: int,
                 toe_height=None, blend_frames: int = 4, hip_speed_limit=STANDING_HIP_SPEED_CM_PER_FRAME,
                 ease: bool = True):
        self.skeleton = skeleton
        self.ease = ease
        self.legs = (skeleton.lower[:4], skeleton.lower[4:])
        _check_leg_chains(skeleton, self.legs)
        self.fade = max(int(blend_frames), 1)
        self.hip_speed_limit = hip_speed_limit
        context_quats, context_roots = np.asarray(context_quats, np.float64), np.asarray(context_roots, np.float64)
        self.start = len(context_quats)
        self.end = self.start + int(n_frames)
        # Per frame index, the arrival ramp; per frame since a release, the hold left.
        self._ramp = [float(r) for r in arrival_ramp(self.end + 1, self.end, self.fade)]
        self._release = [1.0] + [1.0 - float(smoothstep(k / self.fade)) for k in range(1, self.fade)]
        self._chain = _leg_chain(skeleton, self.legs)
        self._above_legs = [int(skeleton.parents[leg[0]]) for leg in self.legs]
        q = np.concatenate((context_quats, np.asarray(target_quat, np.float64)[None]))
        p = np.concatenate((context_roots, np.asarray(target_root, np.float64)[None]))
        gq, gp = (np.asarray(x) for x in forward_kinematics_quat(q, p, skeleton.offsets, skeleton.parents))
        toes = [leg[3] for leg in self.legs]
        self.toe_height = float(gp[:, toes, UP].min()) if toe_height is None else float(toe_height)
        C = self.start
        self.legs_state = []
        for upper, knee, foot, toe in self.legs:
            contacts = foot_contacts(gp[:C, toe], self.toe_height)
            if hip_speed_limit is not None:
                contacts &= self._hip_steps(p[:C]) < hip_speed_limit
            held_at, since_release = -1, None
            for i in range(C):
                held_at, since_release, _ = self._advance(bool(contacts[i]), i, held_at, since_release)
            self.legs_state.append({
                "held_at": held_at, "since_release": since_release,
                "anchor_at": {C - 1: (tuple(gp[C - 1, foot].tolist()), tuple(gq[C - 1, foot].tolist()))},
                "planted_at_target": bool(gp[-1, toe, UP] - self.toe_height < conventions.FOOT_SKATE_HEIGHT_CM),
                "target": (tuple(gp[-1, foot].tolist()), tuple(gq[-1, foot].tolist()))})
        self.previous_toes = [tuple(t) for t in gp[C - 1, toes].tolist()]
        self.previous_root = tuple(p[C - 1].tolist())
        # The last frame as generated (not eased) and the target: what easing compares.
        self.previous_raw = (q[C - 1].copy(), p[C - 1].copy())
        self.target_frame = (q[-1].copy(), p[-1].copy())
        self.index = C

    @staticmethod
    def _hip_steps(roots):
        ground = np.delete(roots, UP, axis=-1)
        steps = np.linalg.norm(np.diff(ground, axis=0), axis=-1)
        return np.concatenate((steps[:1], steps))

    def _advance(self, contact: bool, i: int, held_at: int, since_release):
        """One frame of :func:`hold_weights`' state: (held_at, since_release, weight)."""
        if contact:
            held_at = i if held_at < 0 or since_release is not None else held_at
            return held_at, None, 1.0
        if held_at >= 0:
            since_release = 1 if since_release is None else since_release + 1
            if since_release < self.fade:
                return held_at, since_release, self._release[since_release]
        return -1, None, 0.0

    def step(self, local_quats, root_position):
        """The next generated frame ``(J, 4)``, ``(3,)`` -> the same eased and with its legs held,
        ``(local_quats, root_position)``."""
        i = self.index
        if i >= self.end:
            raise ValueError(f"the transition has {self.end - self.start} frames; frame {i - self.start + 1} is one too many")
        q = np.array(local_quats, dtype=np.float64, copy=True)
        p = np.array(root_position, dtype=np.float64, copy=True)
        ramp = self._ramp[i]
        if self.ease and ramp > 0.0:
            raw = (q, p)
            q, p = _eased_pose(q, self.previous_raw[0], p, self.previous_raw[1], *self.target_frame, self.end - i, ramp)
            self.previous_raw = raw
        elif self.ease:
            self.previous_raw = (q.copy(), p.copy())
        local = q.tolist()
        root = tuple(p.tolist())
        gq, gp = _chain_kinematics(self._chain, local, root)
        hip_step = _ground_distance(root, self.previous_root)
        toes_now = [gp[leg[3]] for leg in self.legs]
        for side, (upper, knee, foot, toe) in enumerate(self.legs):
            state = self.legs_state[side]
            toe_now = toes_now[side]
            contact = (toe_now[UP] - self.toe_height < conventions.FOOT_SKATE_HEIGHT_CM
                       and _ground_distance(toe_now, self.previous_toes[side]) < conventions.CONTACT_SPEED_CM_PER_FRAME)
            if self.hip_speed_limit is not None:
                contact = contact and hip_step < self.hip_speed_limit
            held_at, since_release, weight = self._advance(contact, i, state["held_at"], state["since_release"])
            if held_at == i and held_at not in state["anchor_at"]:
                state["anchor_at"][i] = (gp[foot], gq[foot])
            state["held_at"], state["since_release"] = held_at, since_release
            if not state["planted_at_target"]:
                weight *= 1.0 - ramp
            if weight == 0.0:
                continue
            ankle_anchor, foot_anchor = state["anchor_at"][max(held_at, self.start - 1)]
            if state["planted_at_target"]:
                target_ankle, target_foot = state["target"]
                ankle_anchor = tuple(a + ramp * (t - a) for a, t in zip(ankle_anchor, target_ankle))
                foot_anchor = _q_slerp(foot_anchor, target_foot, ramp)
            target = tuple((1 - weight) * now + weight * held for now, held in zip(gp[foot], ankle_anchor))
            foot_global = _q_slerp(gq[foot], foot_anchor, weight)
            upper_local, knee_local = _two_bone_ik_frame(gq[upper], gq[knee], tuple(local[upper]), tuple(local[knee]),
                                                         gp[upper], gp[knee], gp[foot], target)
            knee_global = _q_mul(_q_mul(gq[self._above_legs[side]], upper_local), knee_local)
            q[upper], q[knee] = upper_local, knee_local
            q[foot] = _q_normalise(_q_mul(_q_conj(knee_global), foot_global))
        self.previous_toes, self.previous_root = toes_now, root
        self.index += 1
        return q, p
