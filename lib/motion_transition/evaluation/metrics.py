"""Evaluation metrics and naive baselines of the LaFAN1 benchmark (Harvey et al. 2020), plus the
foot-skate measure of Tang et al. 2022 (Eq. 15).

All functions are pure NumPy (quaternion SLERP goes through :mod:`motion_transition.data.rotations`),
take arrays whose leading dimension is the window (batch) ``B`` and whose second is time ``T``,
and compute in float64 whatever the input dtype. Conventions are those of
:mod:`motion_transition.conventions`: w-first unit quaternions, centimetres, Y up, 30 fps.

Benchmark protocol, as published
--------------------------------
* Test windows of 65 frames (offset 40) from subject 5; frames ``0..9`` are context, the
  transition of length ``n`` follows, and frame ``10 + n`` is the target.
* ``L2Q`` compares *global* quaternions of the transition frames; quaternion signs must be made
  continuous in time (:func:`motion_transition.data.rotations.quat_fix_sign`) for both sequences
  before the comparison, because ``q`` and ``-q`` differ in this metric.
* ``L2P`` compares *global* positions after z-scoring each coordinate with statistics of the
  training windows (50 frames, offset 20), see :func:`position_stats`.
* ``NPSS`` (Gopalakrishnan et al. 2019) compares power spectra of the global quaternions.

Official reference values
-------------------------
Table 1 of Harvey et al. 2020 for the two baselines, at transition lengths ``n = 5/15/30/45``:

==========  ===========================  ===================================  ================================
baseline    L2Q                          L2P                                  NPSS
==========  ===========================  ===================================  ================================
Zero-Vel    0.56 / 1.10 / 1.51 / 1.81    1.5230 / 3.6944 / 6.6002 / 9.3289    0.0053 / 0.0522 / 0.2318 / 0.4918
Interp.     0.22 / 0.62 / 0.98 / 1.25    0.3729 / 1.2488 / 2.3158 / 3.4469    0.0023 / 0.0391 / 0.2013 / 0.4493
==========  ===========================  ===================================  ================================

They are exposed as :data:`LAFAN1_REFERENCE` so that a reproduced table can be checked against
them (``LAFAN1_REFERENCE["interp"]["L2P"][30] == 2.3158``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from motion_transition.conventions import FOOT_SKATE_HEIGHT_CM, UP_AXIS
from motion_transition.data.rotations import quat_normalize, quat_slerp

LAFAN1_REFERENCE: dict[str, dict[str, dict[int, float]]] = {
    "zerovel": {
        "L2Q": {5: 0.56, 15: 1.10, 30: 1.51, 45: 1.81},
        "L2P": {5: 1.5230, 15: 3.6944, 30: 6.6002, 45: 9.3289},
        "NPSS": {5: 0.0053, 15: 0.0522, 30: 0.2318, 45: 0.4918},
    },
    "interp": {
        "L2Q": {5: 0.22, 15: 0.62, 30: 0.98, 45: 1.25},
        "L2P": {5: 0.3729, 15: 1.2488, 30: 2.3158, 45: 3.4469},
        "NPSS": {5: 0.0023, 15: 0.0391, 30: 0.2013, 45: 0.4493},
    },
}
"""Harvey et al. 2020, Table 1: ``LAFAN1_REFERENCE[baseline][metric][n]``."""


def _as_float64(*arrays):
    return tuple(np.asarray(a, dtype=np.float64) for a in arrays)


# --- benchmark metrics -------------------------------------------------------------------------


def l2q(pred_global_quats, gt_global_quats) -> float:
    """Global-quaternion error ``L2Q`` of the LaFAN1 benchmark.

    ``pred_global_quats, gt_global_quats``: ``(B, T, J, 4)`` w-first global quaternions of the
    scored (transition) frames. Per window and frame, the Euclidean norm of the difference over
    all ``J * 4`` numbers; the result is the mean over windows and frames (dimensionless).

    The metric is sign sensitive; make both sequences sign-continuous in time first.
    """
    pred, gt = _as_float64(pred_global_quats, gt_global_quats)
    per_frame = np.sqrt(np.sum((pred - gt) ** 2, axis=(-2, -1)))
    return float(np.mean(per_frame))


def position_stats(global_positions) -> tuple[np.ndarray, np.ndarray]:
    """Per-coordinate mean and standard deviation used to z-score positions for ``L2P``.

    ``global_positions``: ``(B, T, J, 3)`` in cm; the benchmark uses the training windows
    (50 frames, offset 20). Returns ``(mean, std)``, each ``(J * 3,)`` in cm, in the order of
    ``global_positions.reshape(B, T, J * 3)``, taken over every window and frame together
    (population std, ``ddof = 0``).
    """
    (x,) = _as_float64(global_positions)
    flat = x.reshape(-1, x.shape[-2] * x.shape[-1])
    return flat.mean(axis=0), flat.std(axis=0)


def l2p(pred_global_positions, gt_global_positions, mean, std) -> float:
    """Normalised global-position error ``L2P`` of the LaFAN1 benchmark.

    ``pred_global_positions, gt_global_positions``: ``(B, T, J, 3)`` in cm; ``mean, std``:
    ``(J * 3,)`` from :func:`position_stats`. Each flattened coordinate is z-scored, then per
    window and frame the Euclidean norm over the ``J * 3`` coordinates of the difference is
    taken; the result is the mean over windows and frames (in units of std, dimensionless).
    """
    pred, gt, mean, std = _as_float64(pred_global_positions, gt_global_positions, mean, std)
    shape = pred.shape[:-2] + (pred.shape[-2] * pred.shape[-1],)
    # The mean cancels in the difference but is kept so the formula reads as the benchmark's.
    z_pred = (pred.reshape(shape) - mean) / std
    z_gt = (gt.reshape(shape) - mean) / std
    per_frame = np.sqrt(np.sum((z_pred - z_gt) ** 2, axis=-1))
    return float(np.mean(per_frame))


def _normalised_power_cdf(x):
    """``(B, T, D) -> (cdf (B, T, D), total power (B, 1, D))`` along axis 1."""
    power = np.real(np.fft.fft(x, axis=1)) ** 2
    total = power.sum(axis=1, keepdims=True)
    # A feature with no power at all (a component that is exactly zero throughout) has no
    # spectrum to normalise; leave it at zero instead of producing NaN. For the ground truth
    # its weight is zero anyway.
    safe = np.where(total > 0, total, 1.0)
    return np.cumsum(power / safe, axis=1), total


def npss(gt_global_quats, pred_global_quats) -> float:
    """Normalised Power Spectrum Similarity (Gopalakrishnan et al. 2019) as in LaFAN1.

    ``gt_global_quats, pred_global_quats``: ``(B, T, J, 4)`` (any trailing feature shape is
    flattened to ``D``). Along time: the power is the square of the *real part* of the full
    FFT, each (window, feature) spectrum is divided by its total power and accumulated over
    frequency; the earth mover's distance per (window, feature) is the L1 norm over
    frequencies of the difference of the two cumulative spectra. The result is the average of
    those distances weighted by the ground truth's total power per (window, feature).

    Note the argument order: ground truth first, as in the benchmark.
    """
    gt, pred = _as_float64(gt_global_quats, pred_global_quats)
    gt = gt.reshape(gt.shape[0], gt.shape[1], -1)
    pred = pred.reshape(pred.shape[0], pred.shape[1], -1)
    gt_cdf, gt_total = _normalised_power_cdf(gt)
    pred_cdf, _ = _normalised_power_cdf(pred)
    emd = np.sum(np.abs(pred_cdf - gt_cdf), axis=1)
    return float(np.average(emd, weights=gt_total[:, 0, :]))


# --- foot skate (Tang et al. 2022, Eq. 15) ---------------------------------------------------


def foot_skate_per_window(
    global_positions,
    foot_joints: Sequence[int],
    height_cm: float = FOOT_SKATE_HEIGHT_CM,
    up_axis: int = UP_AXIS,
) -> np.ndarray:
    """Foot skate of each window, ``v_f * clamp(2 - 2 h / H, 0, 1)`` (paper Eq. 15).

    ``global_positions``: ``(B, T, J, 3)`` in cm. Frame 0 is the frame *before* the scored
    ones, so frames ``1..T-1`` are scored. ``v_f`` is the horizontal speed of a foot joint,
    ``|x_t - x_{t-1}|`` over the two axes other than ``up_axis``, in cm/frame; ``h`` is its
    height (the ``up_axis`` coordinate) at frame ``t`` above the ground plane at 0;
    ``H = height_cm``. Feet above ``H`` count for nothing, feet at or below ``H / 2`` in full.

    Returns ``(B,)`` in cm/frame: the mean over scored frames and the listed ``foot_joints``.
    """
    (x,) = _as_float64(global_positions)
    feet = x[..., list(foot_joints), :]
    horizontal = [a for a in range(3) if a != up_axis]
    step = feet[..., 1:, :, :] - feet[..., :-1, :, :]
    speed = np.linalg.norm(step[..., horizontal], axis=-1)
    height = feet[..., 1:, :, up_axis]
    weight = np.clip(2.0 - 2.0 * height / height_cm, 0.0, 1.0)
    return np.mean(speed * weight, axis=(-2, -1))


def foot_skate(
    global_positions,
    foot_joints: Sequence[int],
    height_cm: float = FOOT_SKATE_HEIGHT_CM,
    up_axis: int = UP_AXIS,
) -> float:
    """Mean foot skate in cm/frame over windows, scored frames and feet; see
    :func:`foot_skate_per_window` for shapes and conventions."""
    # Every window has the same number of scored frames and feet, so the mean of the
    # per-window means is the mean over everything.
    return float(np.mean(foot_skate_per_window(global_positions, foot_joints, height_cm, up_axis)))


# --- naive baselines -------------------------------------------------------------------------


def _check_length(t: int, n_context: int, n_transition: int) -> None:
    if n_context < 1 or n_transition < 1 or t < n_context + n_transition + 1:
        raise ValueError(
            f"need n_context >= 1, n_transition >= 1 and T >= n_context + n_transition + 1, "
            f"got T={t}, n_context={n_context}, n_transition={n_transition}"
        )


def zero_velocity(local_quats, root_positions, n_context: int, n_transition: int):
    """Zero-velocity baseline: hold the last context frame for the whole transition.

    ``local_quats``: ``(B, T, J, 4)`` w-first parent-relative quaternions; ``root_positions``:
    ``(B, T, 3)`` in cm; frames ``0..n_context-1`` are context. Returns
    ``(quats (B, n_transition, J, 4), root (B, n_transition, 3))``, each frame a copy of frame
    ``n_context - 1``.
    """
    q, r = np.asarray(local_quats), np.asarray(root_positions)
    _check_length(q.shape[1], n_context, n_transition)
    last = n_context - 1
    quats = np.repeat(q[:, last : last + 1], n_transition, axis=1)
    root = np.repeat(r[:, last : last + 1], n_transition, axis=1)
    return quats, root


def interpolation_weights(n_transition: int) -> np.ndarray:
    """``(n_transition,)`` blend weights of the interpolation baseline, strictly between 0
    (last context frame) and 1 (target frame): ``linspace(0, 1, n_transition + 2)[1:-1]``."""
    return np.linspace(0.0, 1.0, n_transition + 2)[1:-1]


def interpolate_between(q0, q1, p0, p1, weights):
    """Blend poses: SLERP of quaternions (shortest arc, unit length) and LERP of positions.

    ``q0, q1``: ``(B, J, 4)``; ``p0, p1``: ``(B, 3)``; ``weights``: ``(N,)`` with 0 giving the
    start. Returns ``(quats (B, N, J, 4), positions (B, N, 3))``.
    """
    q0, q1, p0, p1, w = _as_float64(q0, q1, p0, p1, weights)
    q0, q1 = quat_normalize(q0), quat_normalize(q1)
    quats = quat_slerp(q0[:, None], q1[:, None], w[None, :, None])
    positions = p0[:, None] + w[None, :, None] * (p1 - p0)[:, None]
    return quats, positions


def interpolation(local_quats, root_positions, n_context: int, n_transition: int):
    """Interpolation baseline of LaFAN1: between the last context frame ``n_context - 1`` and
    the target frame ``n_context + n_transition``, LERP the root position and SLERP each
    joint's local quaternion (shortest arc), at weights :func:`interpolation_weights`.

    ``local_quats``: ``(B, T, J, 4)`` w-first; ``root_positions``: ``(B, T, 3)`` in cm; ``T >=
    n_context + n_transition + 1``. Returns ``(quats (B, n_transition, J, 4), root (B,
    n_transition, 3))`` in float64.
    """
    q, r = np.asarray(local_quats), np.asarray(root_positions)
    _check_length(q.shape[1], n_context, n_transition)
    start, target = n_context - 1, n_context + n_transition
    return interpolate_between(
        q[:, start], q[:, target], r[:, start], r[:, target], interpolation_weights(n_transition)
    )


def arrival_error(pred_positions, true_positions):
    """Arrival: mean over windows of the mean over joints of the distance between the last
    generated frame and the ground truth's same frame (cm).

    pred_positions, true_positions : (B, n, J, 3) global positions of the generated frames.
    A transition that lands where the data did scores 0; the target itself is frame n, one
    frame later, so this measures how well the motion has arrived one frame before it.
    """
    pred, true = np.asarray(pred_positions, dtype=np.float64), np.asarray(true_positions, dtype=np.float64)
    return float(np.linalg.norm(pred[:, -1] - true[:, -1], axis=-1).mean())
