"""The synthetic character and how it moves (steps 1-4 of :mod:`motion_transition.data.synthetic`):
its LaFAN1-shaped skeleton, the gait styles of its subjects, the plan of its speed and heading,
the gait phase, its feet, pelvis and legs. Units of :mod:`motion_transition.conventions`."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from motion_transition.conventions import FPS
from motion_transition.data import rotations

# --- skeleton --------------------------------------------------------------------------------

JOINT_NAMES = (
    "Hips",
    "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToe",
    "RightUpLeg", "RightLeg", "RightFoot", "RightToe",
    "Spine", "Spine1", "Spine2", "Neck", "Head",
    "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand",
    "RightShoulder", "RightArm", "RightForeArm", "RightHand",
)
PARENTS = np.array(
    [-1, 0, 1, 2, 3, 0, 5, 6, 7, 0, 9, 10, 11, 12, 11, 14, 15, 16, 11, 18, 19, 20], dtype=np.int64
)
ROOT_CHANNELS = ("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation")
JOINT_CHANNELS = ("Zrotation", "Yrotation", "Xrotation")

# Joint indices used by the controller.
HIPS, L_UPLEG, L_LEG, L_FOOT, L_TOE = 0, 1, 2, 3, 4
R_UPLEG, R_LEG, R_FOOT, R_TOE = 5, 6, 7, 8
SPINE, SPINE1, SPINE2, NECK, HEAD = 9, 10, 11, 12, 13
_L_SHOULDER, L_ARM, L_FOREARM, L_HAND = 14, 15, 16, 17
_R_SHOULDER, R_ARM, R_FOREARM, R_HAND = 18, 19, 20, 21

# Rest-pose geometry (cm). Hip height 95 = 3 (pelvis to hip joint) + 42 + 42 + 8 (ankle
# height), and the toe joint 6 cm below and 14 cm ahead of the ankle so it rests at y = 2,
# under the 2.5 cm foot-skate threshold.
_HIP_HEIGHT = 95.0
_HIP_JOINT = np.array([9.0, -3.0, 0.0])  # left; the right one mirrors X
THIGH = 42.0
SHIN = 42.0
TOE_OFFSET = np.array([0.0, -6.0, 14.0])
_TOE_HEIGHT = _HIP_HEIGHT + _HIP_JOINT[1] - THIGH - SHIN + TOE_OFFSET[1]  # 2 cm

_OFFSETS = np.array(
    [
        [0.0, 0.0, 0.0],  # Hips: its position comes from the channels
        _HIP_JOINT, [0.0, -THIGH, 0.0], [0.0, -SHIN, 0.0], TOE_OFFSET,
        _HIP_JOINT * [-1.0, 1.0, 1.0], [0.0, -THIGH, 0.0], [0.0, -SHIN, 0.0], TOE_OFFSET,
        [0.0, 7.0, -1.0], [0.0, 11.0, 0.0], [0.0, 11.0, 0.0], [0.0, 17.0, 0.0], [0.0, 9.0, 2.0],
        [3.0, 14.0, 0.0], [14.0, 0.0, 0.0], [0.0, -29.0, 0.0], [0.0, -25.0, 0.0],
        [-3.0, 14.0, 0.0], [-14.0, 0.0, 0.0], [0.0, -29.0, 0.0], [0.0, -25.0, 0.0],
    ]
)
_END_SITES = {
    HEAD: (0.0, 16.0, 0.0),
    L_TOE: (0.0, 0.0, 7.0),
    R_TOE: (0.0, 0.0, 7.0),
    L_HAND: (0.0, -9.0, 0.0),
    R_HAND: (0.0, -9.0, 0.0),
}

# A leg is never asked to extend past this fraction of its length: a fully straight knee makes
# the IK bend direction ill-conditioned, and real legs stay slightly flexed.
_REACH_FRACTION = 0.995
# Fraction of a stance at which the ankle is under the pelvis (see foot_track).
_FOOTSTEP_AT = 0.4
# Most path length (cm) from the touchdown to that point.
_MAX_STEP_AHEAD = 34.0
# Most a duty factor may grow during one stance (see integrate_phase).
_MAX_DUTY_GROWTH = 0.06


def synthetic_skeleton() -> tuple[list[str], np.ndarray, np.ndarray]:
    """The one skeleton of the synthetic set.

    Returns ``(names, parents, offsets)``: 22 LaFAN1 joint names, ``(22,)`` int64 parent
    indices (-1 for Hips), ``(22, 3)`` float64 rest offsets in cm. The rest pose (all
    rotations zero) stands upright facing +Z with the left leg at +X and the arms hanging.
    """
    return list(JOINT_NAMES), PARENTS.copy(), _OFFSETS.copy()


def synthetic_end_sites() -> dict[int, np.ndarray]:
    """Joint index -> ``(3,)`` End Site offset (cm) below Head, both toes and both hands."""
    return {j: np.array(o, dtype=np.float64) for j, o in _END_SITES.items()}


# --- gait style ------------------------------------------------------------------------------


@dataclass(frozen=True)
class GaitStyle:
    """Per-subject gait personality (the skeleton is shared; only the way of moving differs).

    cadence    : multiplies the stride frequency (higher = shorter, quicker strides).
    speed      : multiplies the planned walk and run speeds.
    arm_swing  : multiplies the arm-swing amplitude.
    elbow_deg  : extra constant elbow flexion, degrees.
    step_width : lateral distance of a footstep from the path centre line, cm.
    toe_out_deg: outward yaw of the feet, degrees.
    lean_deg   : extra forward trunk lean, degrees.
    bob        : multiplies the vertical bob and the lateral sway of the pelvis.
    """

    cadence: float = 1.0
    speed: float = 1.0
    arm_swing: float = 1.0
    elbow_deg: float = 0.0
    step_width: float = 10.0
    toe_out_deg: float = 7.0
    lean_deg: float = 0.0
    bob: float = 1.0


# Subjects 1-4 train, 5 tests; a fixed table so that a subject's style does not depend on the seed.
SUBJECT_STYLES = {
    1: GaitStyle(),
    2: GaitStyle(cadence=1.06, speed=1.05, arm_swing=1.25, step_width=9.0, lean_deg=2.0),
    3: GaitStyle(cadence=0.95, speed=0.95, arm_swing=0.8, toe_out_deg=12.0, bob=1.3, elbow_deg=-5.0),
    4: GaitStyle(cadence=1.02, arm_swing=0.6, elbow_deg=12.0, step_width=7.0, toe_out_deg=4.0, bob=0.8),
    5: GaitStyle(cadence=1.03, speed=1.02, arm_swing=1.1, step_width=8.5, toe_out_deg=5.0, lean_deg=1.0),
}

CLIP_KINDS = ("walk", "run", "mixed")


# --- small helpers ---------------------------------------------------------------------------


def _smoothstep(x):
    """Cubic ease ``3x^2 - 2x^3`` of ``x`` clipped to ``[0, 1]`` (zero slope at both ends)."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _quintic(x):
    """Quintic ease of ``x`` clipped to ``[0, 1]``: zero velocity and acceleration at the ends."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


def _lerp(a, b, t):
    return a + (b - a) * t


def rot_x(a):
    """``(N,) radians -> (N, 3, 3)`` rotation about +X."""
    return rotations.euler_to_matrix(np.stack([0 * a, 0 * a, a], -1), "ZYX")


def rot_y(a):
    """``(N,) radians -> (N, 3, 3)`` rotation about +Y (maps +Z towards +X)."""
    return rotations.euler_to_matrix(np.stack([0 * a, a, 0 * a], -1), "ZYX")


def rot_z(a):
    """``(N,) radians -> (N, 3, 3)`` rotation about +Z."""
    return rotations.euler_to_matrix(np.stack([a, 0 * a, 0 * a], -1), "ZYX")


def _yaw_apply(psi, x, z):
    """Rotate horizontal vectors ``(x, z)`` by headings ``psi`` (arrays broadcast): ``(x', z')``."""
    c, s = np.cos(psi), np.sin(psi)
    return c * x + s * z, -s * x + c * z


def normalize(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _lag(x, tau_frames: float):
    """Two cascaded first-order lags (a critically damped follower) of ``x (N,)``.

    Causal and started at ``x[0]``, so a clip begins already in its first segment's state;
    ``tau_frames`` is each stage's time constant.
    """
    alpha = 1.0 / (1.0 + tau_frames)
    out = np.asarray(x, dtype=np.float64)
    for _ in range(2):
        y = np.empty_like(out)
        acc = out[0]
        for i, xi in enumerate(out):
            acc += alpha * (xi - acc)
            y[i] = acc
        out = y
    return out


def _cover(need, radius: int, sigma: float):
    """A smooth curve ``>= need (N,)``: running max over ``±radius`` frames, Gaussian blur,
    then a final max so the bound holds exactly."""
    padded = np.pad(need, radius, mode="edge")
    windows = np.lib.stride_tricks.sliding_window_view(padded, 2 * radius + 1)
    peak = windows.max(-1)
    half = int(math.ceil(3 * sigma))
    kernel = np.exp(-0.5 * (np.arange(-half, half + 1) / sigma) ** 2)
    kernel /= kernel.sum()
    blurred = np.convolve(np.pad(peak, half, mode="edge"), kernel, mode="valid")
    return np.maximum(blurred, need)


def _runs(mask):
    """Contiguous ``True`` runs of ``mask (N,)``: ``(starts, ends)``, ends exclusive."""
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1)


# --- 1. plan ---------------------------------------------------------------------------------


def plan_targets(
    kind: str, n_frames: int, rng: np.random.Generator, style: GaitStyle = GaitStyle(), lead_in: int = 0
):
    """Piecewise-constant targets for one clip.

    ``kind`` is ``"walk"`` (walking with pauses), ``"run"`` (running, with walking spells) or
    ``"mixed"`` (all three). Returns ``(speed, turn)``: ``(n_frames,)`` target speed in cm/s
    and target turn rate in rad/s (positive turns from +Z towards +X, i.e. to the left).
    The first segment always moves and turns, so every clip travels and changes heading; the
    third is a stop in walk and mixed clips. The first segment is ``lead_in`` frames longer,
    so that these hold after that many frames are cut off the start.
    """
    if kind not in CLIP_KINDS:
        raise ValueError(f"unknown clip kind {kind!r}; expected one of {CLIP_KINDS}")
    choices = {
        "walk": (("walk", "idle"), (0.75, 0.25)),
        "run": (("run", "walk"), (0.8, 0.2)),
        "mixed": (("walk", "run", "idle"), (0.4, 0.4, 0.2)),
    }[kind]
    speed = np.empty(n_frames)
    turn = np.empty(n_frames)
    t, previous, index = 0, None, 0
    while t < n_frames:
        options, probs = choices
        gait = str(rng.choice(options, p=probs))
        if previous is None:
            gait = "run" if kind == "run" else "walk"
        elif kind != "run" and index == 2:
            gait = "idle"  # every walk and mixed clip contains at least one stop
        elif gait == "idle" and previous == "idle":
            gait = "walk"
        if gait == "idle":
            length = int(rng.integers(50, 121))
            v, w = 0.0, 0.0
        else:
            length = int(rng.integers(45, 121)) + (lead_in if previous is None else 0)
            lo, hi = (80.0, 160.0) if gait == "walk" else (250.0, 400.0)
            v = rng.uniform(lo, hi) * style.speed
            # Sharp turns only at walking pace: a runner leaning into 100 deg/s is implausible.
            max_rate = 110.0 if gait == "walk" else 60.0
            pick = rng.random()
            if previous is None or pick < 0.45:
                rate = rng.uniform(20.0, 45.0)
            elif pick < 0.75:
                rate = rng.uniform(45.0, max_rate)
            else:
                rate = 0.0
            w = math.radians(rate) * rng.choice((-1.0, 1.0))
        speed[t : t + length] = v
        turn[t : t + length] = w
        t += length
        previous, index = gait, index + 1
    return speed, turn


def integrate_path(speed, turn, psi0: float, start_xz):
    """Smoothed speed ``v (N,)`` cm/s, heading ``psi (N,)`` rad and ground points ``g (N, 3)``.

    The turn rate follows faster than the speed so that a stop does not end mid-turn.
    """
    v = np.maximum(_lag(speed, 0.22 * FPS), 0.0)
    omega = _lag(turn, 0.15 * FPS)
    # A standing character does not spin on the spot.
    omega = omega * np.clip(v / 40.0, 0.0, 1.0)
    dt = 1.0 / FPS
    psi = psi0 + np.concatenate([[0.0], np.cumsum(omega[:-1] * dt)])
    step = v[:-1] * dt
    x = start_xz[0] + np.concatenate([[0.0], np.cumsum(step * np.sin(psi[:-1]))])
    z = start_xz[1] + np.concatenate([[0.0], np.cumsum(step * np.cos(psi[:-1]))])
    g = np.stack([x, np.zeros_like(x), z], -1)
    return v, psi, omega, g


# --- 2. gait parameters and phase ------------------------------------------------------------


def gait_parameters(v, style: GaitStyle) -> dict[str, np.ndarray]:
    """Per-frame gait parameters from the smoothed speed ``v (N,)`` cm/s.

    Walking and running blend by ``run`` in ``[0, 1]`` (between 170 and 240 cm/s); ``moving``
    fades the oscillations out below 60 cm/s so that standing is still.
    """
    run = _smoothstep((v - 170.0) / 70.0)
    moving = _smoothstep(v / 60.0)
    f_walk = 0.62 + 0.33 * v / 100.0  # strides/s: 0.88 at 80 cm/s, 1.15 at 160
    f_run = 1.25 + 0.08 * v / 100.0  # 1.45 at 250 cm/s, 1.57 at 400
    return {
        "run": run,
        "moving": moving,
        "freq": _lerp(f_walk, f_run, run) * style.cadence,
        "beta": _lerp(0.64 - 0.03 * np.clip(v / 160.0, 0, 1), 0.36, run),
        "lift": _lerp(5.0 + 3.0 * np.clip(v / 160.0, 0, 1), 18.0, run),
        "toe_off": np.radians(_lerp(28.0, 42.0, run)) * moving,
        "heel_off_start": _lerp(0.5, 0.25, run),
        "crouch": _lerp(1.5, 5.0, run),
        "bob": _lerp(1.2, -3.0, run) * moving * style.bob,
        "sway": _lerp(2.5, 1.0, run) * moving * style.bob,
        "pelvis_yaw": np.radians(_lerp(5.0, 8.0, run)) * moving,
        "pelvis_roll": np.radians(_lerp(3.0, 2.0, run)) * moving,
        "lean": np.radians(_lerp(2.0, 7.0, run) + style.lean_deg * moving),
        "spine_lean": np.radians(_lerp(1.0, 5.0, run)) * moving,
        "arm_swing": np.radians(_lerp(16.0, 35.0, run)) * _smoothstep(v / 80.0) * style.arm_swing,
        "elbow": np.radians(_lerp(15.0, 85.0, run) + style.elbow_deg),
        "width": _lerp(style.step_width, 0.7 * style.step_width, run),
    }


FOOT_PHASE_OFFSETS = (0.0, 0.5)  # left, right


def integrate_phase(freq, beta, v, phi0: float, stop_speed: float = 20.0):
    """Gait phase and the stance/swing state of each foot.

    ``freq (N,)`` strides/s, ``beta (N,)`` duty factor and ``v (N,)`` speed (cm/s) per frame.
    A foot's phase is ``u = (phi + offset) mod 1`` (offsets ``FOOT_PHASE_OFFSETS``); it touches
    down when ``u`` wraps to 0 and lifts off the first time ``u >= beta``. Recording the state,
    instead of testing ``u < beta`` per frame, keeps exactly one stance and one swing per cycle
    while ``beta`` changes with speed.

    Returns ``phi (N,)`` in strides, ``stance (2, N)`` bool (left, right) and ``end (2, N)``:
    the phase at which the current stance ends (``beta`` while in stance, the latched lift-off
    phase while in swing). Below ``stop_speed`` the phase stops once both feet are down and the
    newer one is halfway through the double support, so a stopped character stands on two
    planted feet, close together, rather than stepping on the spot.
    """
    n = len(freq)
    phi = np.empty(n)
    stance = np.empty((2, n), dtype=bool)
    end = np.empty((2, n))
    p = phi0
    down = [(p + o) % 1.0 < beta[0] for o in FOOT_PHASE_OFFSETS]
    lift = [float(beta[0])] * 2
    previous_u = [(p + o) % 1.0 for o in FOOT_PHASE_OFFSETS]
    touchdown_beta = [float(beta[0])] * 2
    for i in range(n):
        phi[i] = p
        u = [(p + o) % 1.0 for o in FOOT_PHASE_OFFSETS]
        for f in range(2):
            if u[f] < previous_u[f]:  # wrapped: touchdown
                down[f], touchdown_beta[f] = True, float(beta[i])
            # A slowing runner's duty factor rises; letting one stance grow with it would leave
            # the planted foot trailing out of reach, so a stance may grow only a little.
            stop = min(float(beta[i]), touchdown_beta[f] + _MAX_DUTY_GROWTH)
            if down[f] and u[f] >= stop:
                down[f], lift[f] = False, stop
            stance[f, i] = down[f]
            end[f, i] = stop if down[f] else lift[f]
        previous_u = u
        newer = int(u[1] < u[0])
        halfway = u[newer] >= 0.5 * (beta[i] - 0.5)
        if v[i] < stop_speed and down[0] and down[1] and halfway:
            continue
        p += freq[i] / FPS
    return phi, stance, end


# --- 3. feet ---------------------------------------------------------------------------------


def foot_track(u, stance, end, gp, g, psi, side: float, style: GaitStyle):
    """World trajectory of one foot.

    ``u (N,)`` is the foot's phase in ``[0, 1)``, ``stance (N,)`` its state and ``end (N,)``
    the phase at which its stance ends (see :func:`integrate_phase`); ``side`` is +1 for the
    left foot, -1 for the right. Returns a dict with ``toe (N, 3)`` toe-joint position (cm),
    ``yaw (N,)`` foot heading, ``pitch (N,)`` foot pitch about its lateral axis (positive
    lifts the heel), ``toe_bend (N,)`` toe-joint flexion relative to the foot (rad),
    ``stance (N,)`` bool and ``swing (N,)`` swing progress in ``[0, 1]``.
    """
    n = len(u)
    starts, ends = _runs(stance)
    if len(starts) == 0:
        raise RuntimeError("a foot never touches the ground; the clip is too short")
    frames = np.arange(n, dtype=np.float64)

    # One footstep per stance interval, placed so that the flat-footed ankle is under the
    # pelvis a little before mid-stance: the leg then reaches forward at touchdown about as far
    # as it trails behind (with the heel raised) at toe-off.
    t_ref = starts + _FOOTSTEP_AT * (ends - 1 - starts)
    # While speed changes a stance can stretch over a long way; never step further ahead of
    # the touchdown point than a leg reaches.
    path = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(g, axis=0), axis=-1))])
    t_cap = np.interp(path[starts] + _MAX_STEP_AHEAD, path, frames)
    t_ref = np.minimum(t_ref, t_cap)
    gx = np.interp(t_ref, frames, g[:, 0])
    gz = np.interp(t_ref, frames, g[:, 2])
    psi_ref = np.interp(t_ref, frames, psi)
    width = np.interp(t_ref, frames, gp["width"])
    dx, dz = _yaw_apply(psi_ref, side * width, TOE_OFFSET[2])
    step_x, step_z = gx + dx, gz + dz
    step_yaw = psi_ref + side * math.radians(style.toe_out_deg)

    k = np.clip(np.searchsorted(starts, frames, side="right") - 1, 0, len(starts) - 1)
    a = k
    # Swing goes from the last footstep to the next; before the first one the foot hovers on it.
    b = np.where(stance | (frames < starts[0]), k, np.minimum(k + 1, len(starts) - 1))

    s = np.where(stance, 0.0, np.clip((u - end) / (1.0 - end), 0.0, 1.0))  # swing progress
    p = np.where(stance, np.clip(u / end, 0.0, 1.0), 1.0)  # stance progress
    blend = np.where(stance, 0.0, _quintic(s))
    toe = np.stack(
        [
            _lerp(step_x[a], step_x[b], blend),
            _TOE_HEIGHT + np.where(stance, 0.0, gp["lift"] * np.sin(math.pi * s)),
            _lerp(step_z[a], step_z[b], blend),
        ],
        -1,
    )
    yaw = _lerp(step_yaw[a], step_yaw[b], blend)

    heel = _smoothstep((p - gp["heel_off_start"]) / (1.0 - gp["heel_off_start"]))
    pitch_stance = gp["toe_off"] * heel
    # Swing: the heel-off pitch unwinds, the foot dorsiflexes a little for clearance, and it
    # arrives flat so that touchdown continues into a flat stance.
    pitch_swing = gp["toe_off"] * (1.0 - _smoothstep(s / 0.7)) - math.radians(8.0) * np.sin(math.pi * s) ** 2
    pitch = np.where(stance, pitch_stance, pitch_swing)
    # The toe segment stays flat on the ground while the heel rises, then relaxes in swing.
    toe_bend = np.where(stance, -pitch_stance, -gp["toe_off"] * (1.0 - _smoothstep(s / 0.35)))
    return {"toe": toe, "yaw": yaw, "pitch": pitch, "toe_bend": toe_bend, "stance": stance, "swing": s}


# --- 4. pelvis and legs ----------------------------------------------------------------------


def two_bone_ik(hip, ankle, pole, l1: float, l2: float):
    """Analytic IK of a hinge-kneed leg.

    ``hip, ankle, pole (N, 3)``: hip joint, ankle target (cm) and the direction the knee should
    point. Returns ``(R_thigh, R_shin, reached)``: global ``(N, 3, 3)`` rotations that carry the
    rest bones ``(0, -l, 0)`` onto hip->knee and knee->ankle, and the ankle actually reached
    (equal to the target unless it lay beyond ``l1 + l2``).
    """
    d = ankle - hip
    dist = np.linalg.norm(d, axis=-1)
    dn = d / dist[:, None]
    length = np.clip(dist, abs(l1 - l2) + 1e-6, (l1 + l2) * (1.0 - 1e-9))
    normal = normalize(np.cross(dn, pole))  # leg-plane normal; -X in the rest pose
    in_plane = np.cross(normal, dn)  # perpendicular to hip->ankle, towards the knee
    cos_a = (l1 * l1 + length * length - l2 * l2) / (2.0 * l1 * length)
    sin_a = np.sqrt(np.clip(1.0 - cos_a * cos_a, 0.0, None))
    knee = hip + l1 * (cos_a[:, None] * dn + sin_a[:, None] * in_plane)
    reached = hip + length[:, None] * dn
    return _bone_frame(knee - hip, normal), _bone_frame(reached - knee, normal), reached


def _bone_frame(bone, normal):
    """Global rotation ``(N, 3, 3)`` that maps the rest bone direction ``-Y`` onto ``bone`` and
    the rest plane normal ``-X`` onto ``normal`` (which must be perpendicular to ``bone``)."""
    b = normalize(bone)
    f = np.cross(normal, b)
    target = np.stack([b, f, normal], -1)
    rest = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # columns -Y, +Z, -X
    return target @ rest.T


def pelvis(g, psi, omega, v, phi, gp, idle_t):
    """Root position ``(N, 3)`` cm (before the reach correction) and rotation ``(N, 3, 3)``.

    Bob and sway follow the stance foot, the pelvis lists towards it and rotates with the
    swinging leg; the body banks into turns. ``idle_t (N,)`` (seconds) drives the standing sway.
    """
    beta = gp["beta"]
    c1 = np.cos(2.0 * math.pi * (phi - beta / 2.0))  # +1 at left mid-stance, -1 at right
    c2 = np.cos(4.0 * math.pi * (phi - beta / 2.0))  # +1 at each mid-stance
    still = 1.0 - gp["moving"]
    sway_x = gp["sway"] * c1 + still * 1.5 * np.sin(2.0 * math.pi * 0.23 * idle_t)
    sway_z = still * 0.8 * np.sin(2.0 * math.pi * 0.13 * idle_t + 1.0)
    ox, oz = _yaw_apply(psi, sway_x, sway_z)
    height = _HIP_HEIGHT - gp["crouch"] + gp["bob"] * c2 - 0.6
    root = np.stack([g[:, 0] + ox, height, g[:, 2] + oz], -1)

    yaw = psi - gp["pelvis_yaw"] * np.cos(2.0 * math.pi * phi)  # left hip forward at left touchdown
    bank = -0.5 * np.arctan(v * omega / 981.0)  # lean into the turn (centripetal / g)
    roll = gp["pelvis_roll"] * c1 + bank + still * math.radians(1.0) * np.sin(2.0 * math.pi * 0.23 * idle_t)
    rot = rot_y(yaw) @ rot_x(gp["lean"]) @ rot_z(roll)
    return root, rot


def hip_joints(root, rot):
    """World positions ``[(N, 3), (N, 3)]`` (left, right) of the upper-leg joints."""
    return [root + rot @ (_HIP_JOINT * [side, 1.0, 1.0]) for side in (1.0, -1.0)]


def _lowest_ankle(hip, ankle):
    """``(N,)``: the lowest height an ankle may have, at its horizontal distance from ``hip``,
    and still be within the leg's reach (``-inf`` where the horizontal distance alone is too far)."""
    reach = _REACH_FRACTION * (THIGH + SHIN)
    horizontal = np.hypot(*(ankle - hip)[:, [0, 2]].T)
    slack = reach * reach - horizontal * horizontal
    return np.where(slack > 0.0, hip[:, 1] - np.sqrt(np.clip(slack, 0.0, None)), -np.inf)


def reach_drop(hips, ankles, stances):
    """How far (cm, ``(N,)``) the pelvis must sink so that every stance ankle is within reach.

    ``hips``, ``ankles``: lists (left, right) of ``(N, 3)``; ``stances``: matching ``(N,)``
    bools. A vertical shift of the root moves both hip joints alike, so the bound is closed
    form; swing feet are left out because :func:`lift_swing_ankle` raises them instead.
    """
    need = np.zeros(len(hips[0]))
    for hip, ankle, stance in zip(hips, ankles, stances):
        # A foot horizontally beyond reach (-inf) cannot be helped by sinking; footstep
        # placement keeps stance feet within about 50 cm of the hip, far from that.
        lowest = _lowest_ankle(hip, ankle)
        need = np.maximum(need, np.where(stance, lowest - ankle[:, 1], 0.0))
    return _cover(need, radius=4, sigma=2.5)


def lift_swing_ankle(hip, ankle, swing, stance, softness: float = 3.0):
    """Raise a swing ankle target ``(N, 3)`` where it would be out of reach: the heel kick.

    The new height is a smooth maximum of the target and the lowest reachable height, which is
    never below either; its softness fades to zero at the ends of the swing (``swing (N,)``
    progress), where it becomes the plain maximum, so lift-off and touchdown stay continuous.
    """
    lowest = _lowest_ankle(hip, ankle)
    short = np.where(np.isfinite(lowest), lowest - ankle[:, 1], 0.0)
    eps = softness * np.sin(math.pi * swing) * ~stance
    out = ankle.copy()
    out[:, 1] += np.where(stance, 0.0, 0.5 * (short + np.sqrt(short * short + eps * eps)))
    return out


