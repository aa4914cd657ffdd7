"""Tests of :mod:`motion_transition.evaluation.metrics` against hand-computed values on tiny arrays."""

import math

import re
from pathlib import Path

import numpy as np
import pytest

from motion_transition.evaluation import metrics
from motion_transition.evaluation.metrics import (
    LAFAN1_REFERENCE,
    foot_skate,
    foot_skate_per_window,
    interpolate_between,
    interpolation,
    interpolation_weights,
    l2p,
    l2q,
    npss,
    position_stats,
    zero_velocity,
)

IDENTITY = [1.0, 0.0, 0.0, 0.0]


def _yaw_quat(deg):
    half = math.radians(deg) / 2
    return [math.cos(half), 0.0, math.sin(half), 0.0]


def _random_unit_quats(rng, shape):
    q = rng.normal(size=shape + (4,))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


# --- L2Q ---------------------------------------------------------------------------------------


def test_l2q_hand_computed():
    # 1 window, 2 frames, 2 joints; ground truth is the identity everywhere.
    gt = np.array([[[IDENTITY, IDENTITY], [IDENTITY, IDENTITY]]])
    pred = np.array(
        [
            [
                # frame 0: joint 1 differs by (-1, 1, 0, 0) -> squared sum 2
                [IDENTITY, [0.0, 1.0, 0.0, 0.0]],
                # frame 1: (-0.2, 0, 0.6, 0) -> 0.40 and (-0.4, 0, 0, 0.8) -> 0.80; total 1.2
                [[0.8, 0.0, 0.6, 0.0], [0.6, 0.0, 0.0, 0.8]],
            ]
        ]
    )
    expected = (math.sqrt(2.0) + math.sqrt(1.2)) / 2  # 1.2548293...
    assert l2q(pred, gt) == pytest.approx(expected, abs=1e-12)
    assert l2q(gt, pred) == pytest.approx(expected, abs=1e-12)


def test_l2q_is_sign_sensitive():
    q = np.array([[[_yaw_quat(30)]]])
    # -q is the same rotation but L2Q sees |2 q| = 2; callers must fix signs first.
    assert l2q(-q, q) == pytest.approx(2.0)


# --- L2P ---------------------------------------------------------------------------------------


def test_position_stats_hand_computed():
    # 2 windows x 1 frame x 2 joints: coordinates (0, 0, 0, 0, 0, 0) and (2, 4, 6, 10, 10, 10).
    x = np.zeros((2, 1, 2, 3))
    x[1, 0] = [[2.0, 4.0, 6.0], [10.0, 10.0, 10.0]]
    mean, std = position_stats(x)
    assert mean.shape == (6,) and std.shape == (6,)
    np.testing.assert_allclose(mean, [1, 2, 3, 5, 5, 5])
    np.testing.assert_allclose(std, [1, 2, 3, 5, 5, 5])  # population std of two values


def test_position_stats_pools_windows_and_frames():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(3, 4, 2, 3))
    mean, std = position_stats(x)
    joint1_y = x[:, :, 1, 1].ravel()  # flattened index 1 * 3 + 1 = 4
    assert mean[4] == pytest.approx(joint1_y.mean())
    assert std[4] == pytest.approx(joint1_y.std())


def test_l2p_hand_computed():
    # 1 window, 2 frames, 2 joints. Flattened order is joint-major: (j0x, j0y, j0z, j1x, ...).
    mean = np.array([5.0, -3.0, 7.0, 100.0, 0.0, 0.0])
    std = np.array([1.0, 1.0, 1.0, 10.0, 1.0, 1.0])
    gt = np.array([[[[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]], [[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]]]])
    pred = gt.copy()
    # frame 0: joint 0 x off by 3 cm (z = 3), joint 1 x off by 40 cm with std 10 (z = 4) -> 5
    pred[0, 0, 0, 0] += 3.0
    pred[0, 0, 1, 0] += 40.0
    # frame 1: exact -> 0
    assert l2p(pred, gt, mean, std) == pytest.approx((5.0 + 0.0) / 2, abs=1e-12)


def test_l2p_averages_windows_and_frames():
    mean, std = np.zeros(3), np.full(3, 2.0)
    gt = np.zeros((2, 1, 1, 3))
    pred = np.zeros((2, 1, 1, 3))
    pred[0, 0, 0] = [6.0, 8.0, 0.0]  # z-diff (3, 4, 0) -> 5
    pred[1, 0, 0] = [0.0, 0.0, 2.0]  # z-diff (0, 0, 1) -> 1
    assert l2p(pred, gt, mean, std) == pytest.approx(3.0)


# --- NPSS --------------------------------------------------------------------------------------


def _npss_loop(gt, pred):
    """Straightforward NPSS: explicit DFT (real part), loops over windows and features."""
    b, t = gt.shape[:2]
    gt = gt.reshape(b, t, -1)
    pred = pred.reshape(b, t, -1)
    weighted, weights = 0.0, 0.0
    for i in range(b):
        for d in range(gt.shape[2]):
            spectra = []
            for x in (gt[i, :, d], pred[i, :, d]):
                real = [sum(x[n] * math.cos(2 * math.pi * k * n / t) for n in range(t)) for k in range(t)]
                power = [r * r for r in real]
                total = sum(power)
                cdf, acc = [], 0.0
                for p in power:
                    acc += p / total
                    cdf.append(acc)
                spectra.append((cdf, total))
            (cdf_gt, total_gt), (cdf_pred, _) = spectra
            emd = sum(abs(a - c) for a, c in zip(cdf_gt, cdf_pred))
            weighted += total_gt * emd
            weights += total_gt
    return weighted / weights


def test_npss_identical_is_zero():
    rng = np.random.default_rng(1)
    q = _random_unit_quats(rng, (3, 12, 4))
    assert npss(q, q) == pytest.approx(0.0, abs=1e-12)


def test_npss_hand_computed():
    # Feature 0 carries the signal; features 1..3 of the ground truth are zero (zero weight).
    gt = np.zeros((2, 2, 1, 4))
    pred = np.zeros((2, 2, 1, 4))
    # window 0: gt (1, 0): Re FFT (1, 1), power (1, 1), total 2, cdf (.5, 1)
    #           pred (1, 1): Re FFT (2, 0), power (4, 0), cdf (1, 1)          -> EMD 0.5
    gt[0, :, 0, 0] = [1.0, 0.0]
    pred[0, :, 0, 0] = [1.0, 1.0]
    # window 1: gt (2, 0): power (4, 4), total 8, cdf (.5, 1)
    #           pred (3, -1): Re FFT (2, 4), power (4, 16), cdf (.2, 1)       -> EMD 0.3
    gt[1, :, 0, 0] = [2.0, 0.0]
    pred[1, :, 0, 0] = [3.0, -1.0]
    pred[:, :, 0, 1] = [[0.3, -0.7], [1.1, 0.2]]  # ignored: ground-truth power 0
    expected = (2 * 0.5 + 8 * 0.3) / (2 + 8)  # 0.34
    assert npss(gt, pred) == pytest.approx(expected, abs=1e-12)


def test_npss_matches_loop_implementation():
    rng = np.random.default_rng(2)
    gt = _random_unit_quats(rng, (3, 9, 2))
    pred = _random_unit_quats(rng, (3, 9, 2))
    assert npss(gt, pred) == pytest.approx(_npss_loop(gt, pred), rel=1e-10)
    # not symmetric: weights come from the first argument
    assert npss(pred, gt) == pytest.approx(_npss_loop(pred, gt), rel=1e-10)


def test_perfect_prediction_scores_zero():
    rng = np.random.default_rng(3)
    q = _random_unit_quats(rng, (4, 15, 5))
    x = rng.normal(scale=50.0, size=(4, 15, 5, 3))
    mean, std = position_stats(x)
    assert l2q(q, q) == 0.0
    assert l2p(x, x, mean, std) == 0.0
    assert npss(q, q) == pytest.approx(0.0, abs=1e-12)


# --- foot skate --------------------------------------------------------------------------------


def _sliding_foot(height, step=(1.8, 0.0, 2.4)):
    """1 window, 2 frames, 1 joint: a foot moving 3 cm horizontally at a given height."""
    x = np.zeros((1, 2, 1, 3))
    x[0, 0, 0] = [0.0, height, 0.0]
    x[0, 1, 0] = np.add([0.0, height, 0.0], step)
    return x


@pytest.mark.parametrize(
    "height, expected",
    [(0.0, 3.0), (1.25, 3.0), (1.875, 1.5), (2.5, 0.0), (4.0, 0.0), (-1.0, 3.0)],
)
def test_foot_skate_height_weight(height, expected):
    # weight clamp(2 - 2 h / 2.5, 0, 1): 1 up to h = 1.25, 0.5 at 1.875, 0 from 2.5 on
    assert foot_skate(_sliding_foot(height), [0]) == pytest.approx(expected)


def test_foot_skate_ignores_vertical_motion_and_uses_current_height():
    x = np.zeros((1, 2, 1, 3))
    x[0, 1, 0, 1] = 1.0  # moving only up
    assert foot_skate(x, [0]) == 0.0
    x = np.zeros((1, 2, 1, 3))
    x[0, 0, 0] = [0.0, 10.0, 0.0]  # in the air at the previous frame
    x[0, 1, 0] = [3.0, 0.0, 0.0]  # on the ground now, 3 cm away horizontally
    assert foot_skate(x, [0]) == pytest.approx(3.0)


def test_foot_skate_means_over_feet_frames_and_windows():
    x = np.zeros((2, 3, 3, 3))
    # window 0, joint 1 (a foot): frame 1 slides 3 cm on the ground, frame 2 stands still
    x[0, 2, 1] = x[0, 1, 1] = [3.0, 0.0, 0.0]
    # window 0, joint 2 (a foot): still
    # window 1, joint 2: slides 2 cm per frame for both scored frames at h = 1.875 (weight 0.5)
    x[1, :, 2] = [[0.0, 1.875, 0.0], [0.0, 1.875, 2.0], [0.0, 1.875, 4.0]]
    # joint 0 is not a foot: a big slide that must be ignored
    x[:, :, 0, 0] = [0.0, 50.0, 100.0]
    per_window = foot_skate_per_window(x, [1, 2])
    # window 0: (3 + 0 + 0 + 0) / 4 ; window 1: (0 + 0 + 1 + 1) / 4
    np.testing.assert_allclose(per_window, [0.75, 0.5])
    assert foot_skate(x, [1, 2]) == pytest.approx(0.625)


def test_foot_skate_custom_height_and_up_axis():
    x = np.zeros((1, 2, 1, 3))
    x[0, :, 0, 2] = 0.5  # Z up, height 0.5 cm with H = 1 -> weight clamp(2 - 1) = 1
    x[0, 1, 0, :2] = [3.0, 4.0]  # 5 cm in the XY plane
    assert foot_skate(x, [0], height_cm=1.0, up_axis=2) == pytest.approx(5.0)


# --- baselines ---------------------------------------------------------------------------------


def test_zero_velocity_repeats_last_context_frame():
    rng = np.random.default_rng(4)
    q = _random_unit_quats(rng, (2, 20, 3))
    r = rng.normal(size=(2, 20, 3))
    quats, root = zero_velocity(q, r, n_context=10, n_transition=5)
    assert quats.shape == (2, 5, 3, 4) and root.shape == (2, 5, 3)
    for t in range(5):
        np.testing.assert_array_equal(quats[:, t], q[:, 9])
        np.testing.assert_array_equal(root[:, t], r[:, 9])


def test_baselines_reject_short_windows():
    q = np.zeros((1, 15, 1, 4))
    r = np.zeros((1, 15, 3))
    with pytest.raises(ValueError):
        zero_velocity(q, r, 10, 5)  # target frame 15 is missing
    with pytest.raises(ValueError):
        interpolation(q, r, 10, 5)


def test_interpolation_weights():
    np.testing.assert_allclose(interpolation_weights(1), [0.5])
    np.testing.assert_allclose(interpolation_weights(3), [0.25, 0.5, 0.75])


def _one_joint_window(start_quat, target_quat, start_root, target_root):
    """T = 4, n_context = 2, n_transition = 1: start is frame 1, target frame 3; frames 0 and
    2 hold decoys that the baseline must not use."""
    decoy_q = _yaw_quat(-120)
    q = np.array([[[decoy_q], [start_quat], [decoy_q], [target_quat]]], dtype=np.float64)
    r = np.array([[[99.0, 99.0, 99.0], start_root, [-99.0, 0.0, 5.0], target_root]], dtype=np.float64)
    return q, r


def test_interpolation_slerp_halfway_is_45_degrees():
    q, r = _one_joint_window(_yaw_quat(0), _yaw_quat(90), [0.0, 0.0, 0.0], [10.0, 20.0, -30.0])
    quats, root = interpolation(q, r, n_context=2, n_transition=1)
    assert quats.shape == (1, 1, 1, 4) and root.shape == (1, 1, 3)
    np.testing.assert_allclose(quats[0, 0, 0], [math.cos(math.pi / 8), 0.0, math.sin(math.pi / 8), 0.0], atol=1e-12)
    angle = math.degrees(2 * math.acos(quats[0, 0, 0, 0]))
    assert angle == pytest.approx(45.0)
    np.testing.assert_allclose(root[0, 0], [5.0, 10.0, -15.0])  # LERP midpoint


def test_interpolation_short_arc_with_negated_target():
    target = -np.array(_yaw_quat(90))  # same rotation, opposite hemisphere
    q, r = _one_joint_window(_yaw_quat(0), target, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    quats, _ = interpolation(q, r, n_context=2, n_transition=1)
    # The long arc would pass through a 225-degree rotation (w = cos 112.5 deg < 0).
    np.testing.assert_allclose(quats[0, 0, 0], [math.cos(math.pi / 8), 0.0, math.sin(math.pi / 8), 0.0], atol=1e-12)


def test_interpolation_root_lerp_several_frames():
    r = np.zeros((1, 6, 3))
    r[0, 1] = [0.0, 100.0, 0.0]
    r[0, 5] = [40.0, 100.0, -8.0]
    q = np.tile(np.array(IDENTITY), (1, 6, 2, 1))
    quats, root = interpolation(q, r, n_context=2, n_transition=3)
    np.testing.assert_allclose(root[0], [[10.0, 100.0, -2.0], [20.0, 100.0, -4.0], [30.0, 100.0, -6.0]])
    np.testing.assert_allclose(quats, np.tile(np.array(IDENTITY), (1, 3, 2, 1)), atol=1e-12)


def test_interpolation_full_weight_range_reproduces_endpoints():
    rng = np.random.default_rng(5)
    q0 = _random_unit_quats(rng, (2, 3))
    q1 = _random_unit_quats(rng, (2, 3))
    q1 = np.where(np.sum(q0 * q1, -1, keepdims=True) < 0, -q1, q1)  # so the target keeps its sign
    p0, p1 = rng.normal(size=(2, 3)), rng.normal(size=(2, 3))
    full = np.linspace(0.0, 1.0, 5 + 2)  # interpolation_weights(5) plus its two ends
    quats, pos = interpolate_between(q0, q1, p0, p1, full)
    np.testing.assert_allclose(quats[:, 0], q0, atol=1e-9)
    np.testing.assert_allclose(quats[:, -1], q1, atol=1e-9)
    np.testing.assert_allclose(pos[:, 0], p0, atol=1e-12)
    np.testing.assert_allclose(pos[:, -1], p1, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(quats, axis=-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(full[1:-1], interpolation_weights(5))


def test_interpolation_per_joint_matches_pairwise_slerp():
    rng = np.random.default_rng(6)
    q = _random_unit_quats(rng, (2, 8, 3))
    r = rng.normal(size=(2, 8, 3))
    quats, _ = interpolation(q, r, n_context=3, n_transition=4)
    # Each output is a unit quaternion whose angle to the start is w * (angle start->target).
    start, target = q[:, 2], q[:, 7]
    full_angle = np.arccos(np.clip(np.abs(np.sum(start * target, -1)), 0, 1))
    for i, w in enumerate(interpolation_weights(4)):
        part = np.arccos(np.clip(np.abs(np.sum(start * quats[:, i], -1)), 0, 1))
        np.testing.assert_allclose(part, w * full_angle, atol=1e-9)


# --- reference values --------------------------------------------------------------------------


SPEC = Path(__file__).resolve().parents[2] / "shared" / "docs" / "paper-spec.md"


@pytest.mark.skipif(not SPEC.is_file(), reason="the study's specification (../shared/docs) is not beside the checkout")
def test_reference_constants_are_the_official_lafan1_values_of_the_spec():
    # The spec quotes the LaFAN1 benchmark's official baseline values (Harvey et al. 2020,
    # Table 1); every typed constant must be the number it quotes.
    text = " ".join(SPEC.read_text(encoding="utf-8").split())
    quoted = text[text.index("Official reference values"):]
    quoted = quoted[: quoted.index("The paper adds")]
    lengths = (5, 15, 30, 45)
    for label, baseline in (("Zero-Vel", "zerovel"), ("Interp", "interp")):
        block = quoted[quoted.index(label):]
        for metric in ("L2Q", "L2P", "NPSS"):
            number = r"(\d+\.\d+)"
            numbers = re.search(rf"{metric} {number}/{number}/{number}/{number}", block).groups()
            assert [LAFAN1_REFERENCE[baseline][metric][n] for n in lengths] == [float(x) for x in numbers], \
                (baseline, metric)
    assert set(LAFAN1_REFERENCE) == {"zerovel", "interp"}


def test_arrival_error_by_hand():
    from motion_transition.evaluation.metrics import arrival_error

    true = np.zeros((2, 3, 2, 3))
    pred = np.zeros((2, 3, 2, 3))
    pred[0, -1, 0] = [3.0, 4.0, 0.0]   # window 0: joints 5 cm and 0 cm off at the last frame -> 2.5
    pred[1, -1, 1] = [0.0, 0.0, 1.0]   # window 1: 0 and 1 cm -> 0.5
    pred[1, 0, 0] = [100.0, 0.0, 0.0]  # an earlier frame does not count
    assert arrival_error(pred, true) == pytest.approx((2.5 + 0.5) / 2)
