"""Evaluation metrics (core/metrics.py) on hand-made data with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from graph_motion_glow_ros.core import metrics
from graph_motion_glow_ros.core.skeleton import Skeleton

FPS = 20.0


# ---------------------------------------------------------------------------------------------
# Bone lengths


def rest_pose(skeleton: Skeleton, rng: np.random.Generator) -> np.ndarray:
    """A pose ``(V, 3)`` with random bone directions and bone b of length 0.1 + 0.01 b metres."""
    pose = np.zeros((skeleton.num_joints, 3))
    for b, (child, parent) in enumerate(skeleton.bones):
        direction = rng.normal(size=3)
        pose[child] = pose[parent] + (0.1 + 0.01 * b) * direction / np.linalg.norm(direction)
    return pose


def test_bone_lengths_and_reference() -> None:
    skeleton = Skeleton.load()
    rng = np.random.default_rng(0)
    sequence = np.stack([rest_pose(skeleton, rng) + rng.normal(size=3) for _ in range(30)])
    lengths = metrics.bone_lengths(sequence, skeleton.bones)
    expected = 0.1 + 0.01 * np.arange(20)
    assert lengths.shape == (30, 20)
    np.testing.assert_allclose(lengths, np.broadcast_to(expected, (30, 20)), atol=1e-12)
    np.testing.assert_allclose(
        metrics.reference_bone_lengths([sequence, sequence[:5]], skeleton.bones), expected
    )
    errors = metrics.bone_length_errors(sequence, skeleton.bones, expected)
    assert errors["rmse_cm"] == pytest.approx(0.0, abs=1e-9) and errors[
        "sigma_cm"
    ] == pytest.approx(0.0, abs=1e-9)


def test_stretched_bone_gives_the_predicted_rmse_and_sigma() -> None:
    skeleton = Skeleton.load()
    rng = np.random.default_rng(1)
    reference = 0.1 + 0.01 * np.arange(20)
    sequences = np.stack(
        [np.stack([rest_pose(skeleton, rng) for _ in range(40)]) for _ in range(3)]
    )
    stretch = 0.02  # metres, on bone 19 (Hand_R), in every second frame
    hand, elbow = skeleton.bones[19]
    direction = sequences[:, 1::2, hand] - sequences[:, 1::2, elbow]
    sequences[:, 1::2, hand] += (
        stretch * direction / np.linalg.norm(direction, axis=-1, keepdims=True)
    )
    errors = metrics.bone_length_errors(sequences, skeleton.bones, reference)
    # half of the frames of one bone in 20 are 2 cm off: RMSE = 2 cm * sqrt(1/2 * 1/20)
    assert errors["rmse_cm"] == pytest.approx(2.0 * math.sqrt(0.5 / 20), rel=1e-9)
    # that bone alternates between l and l + 2 cm: std 1 cm, averaged over 20 bones
    assert errors["sigma_cm"] == pytest.approx(1.0 / 20, rel=1e-9)
    as_list = metrics.bone_length_errors(list(sequences), skeleton.bones, reference)
    assert as_list == pytest.approx(errors)


# ---------------------------------------------------------------------------------------------
# Footsteps


def walker_heels(
    steps: int, contact_frames: int, swing_frames: int, speed: float = 1.5
) -> np.ndarray:
    """World heels ``(T, 2, 3)`` that each alternate ``contact_frames`` speed samples at rest and
    ``swing_frames`` samples moving forward at ``speed`` m/s (plus a vertical bob, which must not
    count), starting and ending with a swing: exactly ``steps`` footsteps per heel."""
    velocity = np.concatenate(
        [np.full(swing_frames, speed)]
        + [
            np.concatenate([np.zeros(contact_frames), np.full(swing_frames, speed)])
            for _ in range(steps)
        ]
    )
    x = np.concatenate([[0.0], np.cumsum(velocity) / FPS])
    heels = np.zeros((len(x), 2, 3))
    heels[:, 0, 0], heels[:, 1, 0] = x, x + 0.3
    heels[:, 1, 1] = 0.2
    heels[:, :, 2] = 0.05 + 0.05 * np.sin(np.arange(len(x)))[:, None]
    return heels


def test_horizontal_speed_ignores_height() -> None:
    heels = walker_heels(steps=2, contact_frames=4, swing_frames=3)
    speeds = metrics.horizontal_speeds(heels, FPS)
    assert speeds.shape == (len(heels) - 1, 2)
    np.testing.assert_allclose(np.unique(speeds.round(9)), [0.0, 150.0])  # cm/s


def test_footstep_counts_and_durations_are_exact() -> None:
    speeds = [
        metrics.horizontal_speeds(walker_heels(steps=5, contact_frames=6, swing_frames=8), FPS)
    ] * 3
    tolerances = np.array([0.0, 1.0, 100.0, 149.0, 151.0])
    np.testing.assert_allclose(metrics.footstep_curve(speeds, tolerances), [0, 10, 10, 10, 2])
    stats = metrics.footstep_statistics(speeds, FPS, tolerances)
    assert stats["f_est"] == 10  # 5 steps on each of 2 heels
    assert stats["v_tol95"] == 1.0
    assert stats["step_duration_mean_s"] == pytest.approx(6 / FPS)
    assert stats["step_duration_std_s"] == pytest.approx(0.0, abs=1e-12)
    assert stats["curve"][1].shape == tolerances.shape


def test_footstep_curve_rises_peaks_and_merges() -> None:
    """Two contact speeds and single-peaked swings: steps appear as v_tol passes each contact
    speed,
    then merge into one run per heel once v_tol exceeds the swing peak."""
    swing = [50.0, 60.0, 70.0, 70.0, 60.0, 50.0]
    column = np.concatenate([np.r_[swing, np.full(5, rest)] for rest in [2.0, 10.0] * 3])[
        len(swing) :
    ]
    speeds = np.stack([column, column], axis=1)
    curve = metrics.footstep_curve([speeds], np.array([1.0, 5.0, 20.0, 90.0]))
    np.testing.assert_allclose(curve, [0, 6, 12, 2])
    stats = metrics.footstep_statistics([speeds], FPS, np.arange(0.0, 100.0, 0.5))
    assert stats["f_est"] == 12 and stats["v_tol95"] == 10.5
    assert stats["step_duration_mean_s"] == pytest.approx(5 / FPS)


def test_footstep_run_lengths_and_errors() -> None:
    speeds = np.array([[0, 9], [0, 0], [9, 0], [0, 9], [0, 0]], dtype=float)
    assert sorted(metrics.contact_run_lengths(speeds, 1.0).tolist()) == [1, 2, 2, 2]
    with pytest.raises(ValueError, match="no heel"):
        metrics.footstep_statistics([np.full((10, 2), 500.0)], FPS)
    with pytest.raises(ValueError, match="no sequences"):
        metrics.footstep_curve([])


# ---------------------------------------------------------------------------------------------
# Completion, futures, calibration


def test_filled_joint_errors_and_passthrough() -> None:
    truth = np.zeros((4, 3, 3))
    pred = truth.copy()
    mask = np.ones((4, 3), dtype=bool)
    mask[1, 2] = mask[3, 0] = False
    pred[1, 2] = [0.03, 0.04, 0.0]  # 5 cm
    pred[3, 0] = [0.0, 0.0, -0.1]  # 10 cm
    pred[0, 0] = [0.01, 0.0, 0.0]  # observed joint altered by 1 cm
    errors = metrics.filled_joint_errors(pred, truth, mask)
    np.testing.assert_allclose(sorted(errors), [5.0, 10.0])
    summary = metrics.error_summary(errors)
    assert summary["mean_cm"] == pytest.approx(7.5) and summary["count"] == 2
    assert summary["p95_cm"] == pytest.approx(9.75)
    assert metrics.observed_passthrough_error(pred, truth, mask) == pytest.approx(1.0)
    assert math.isnan(metrics.error_summary(np.array([]))["mean_cm"])


def test_min_of_k_ade_fde() -> None:
    truth = np.zeros((4, 2, 3))
    samples = np.zeros((3, 4, 2, 3))
    samples[0, :, :, 0] = 0.10  # 10 cm everywhere: ADE 10, FDE 10
    samples[1, :3, :, 0] = 0.02  # ADE (3*2 + 30)/4 = 9, FDE 30
    samples[1, 3, :, 0] = 0.30
    samples[2, :, 0, 1] = 0.04  # joint 0 off by 4 cm at every step,
    samples[2, 3, 1, 1] = (
        0.08  # joint 1 off by 8 cm at the last step: ADE (4*4 + 8)/8 = 3, FDE (4 + 8)/2 = 6
    )
    ade, fde = metrics.min_of_k_ade_fde(samples, truth)
    assert ade == pytest.approx(3.0) and fde == pytest.approx(6.0)
    ade, fde = metrics.min_of_k_ade_fde(samples[:2], truth)
    assert ade == pytest.approx(9.0) and fde == pytest.approx(10.0)  # min over K taken separately


def gaussian_predictions(seed: int, frames: int) -> tuple[np.ndarray, ...]:
    """Predictions (T, V, 3) with Gaussian errors of a known σ (T, V) per joint, truth, and a
    mask."""
    rng = np.random.default_rng(seed)
    sigma = rng.uniform(0.01, 0.1, size=(frames, 21))
    truth = rng.normal(size=(frames, 21, 3))
    pred = truth + sigma[..., None] * rng.normal(size=truth.shape)
    return pred, sigma, truth, rng.random((frames, 21)) < 0.5


def test_calibration_of_a_calibrated_gaussian() -> None:
    pred, sigma, truth, mask = gaussian_predictions(0, 4000)
    result = metrics.calibration(pred, sigma, truth, mask)
    assert result["count"] == (~mask).sum()
    assert result["within_1sigma"] == pytest.approx(result["nominal_1sigma"], abs=0.01)
    assert result["within_2sigma"] == pytest.approx(result["nominal_2sigma"], abs=0.005)
    assert result["nominal_1sigma"] == pytest.approx(0.6827, abs=1e-4)
    overconfident = metrics.calibration(pred, sigma / 2, truth, mask)
    assert overconfident["within_1sigma"] == pytest.approx(math.erf(0.5 / math.sqrt(2)), abs=0.01)


def test_calibration_scale_undoes_a_wrong_spread() -> None:
    pred, sigma, truth, mask = gaussian_predictions(1, 3000)
    assert metrics.calibration_scale(pred, sigma, truth, mask)["factor"] == pytest.approx(
        1.0, abs=0.05
    )
    fitted = metrics.calibration_scale(pred, sigma / 2, truth, mask)  # overconfident by 2x
    assert fitted["factor"] == pytest.approx(2.0, abs=0.1)
    assert (
        fitted["within_1sigma"] == pytest.approx(0.683, abs=0.02)
        and fitted["within_2sigma"] > 0.93
    )
    assert math.isnan(metrics.calibration_scale(pred, sigma, truth, np.ones_like(mask))["factor"])


def test_the_group_median_scale_calibrates_the_typical_group_not_the_heavy_one() -> None:
    """Three groups calibrated at factor 1 and one, with most frames, overconfident by 4x: the
    pooled factor follows the heavy group, the median over groups does not."""
    parts = [gaussian_predictions(seed, frames) for seed, frames in ((2, 800), (3, 800), (4, 800))]
    pred, sigma, truth, mask = gaussian_predictions(5, 4000)
    parts.append((pred, sigma / 4, truth, mask))
    arrays = [np.concatenate([part[k] for part in parts]) for k in range(4)]
    groups = np.concatenate([np.full(len(part[0]), f"g{i}") for i, part in enumerate(parts)])
    pooled = metrics.calibration_scale(*arrays)["factor"]
    typical = metrics.group_calibration_scale(*arrays, groups)
    assert pooled > 2.0 and typical["factor"] == pytest.approx(1.0, abs=0.1)
    assert typical["group_factors"]["g3"] == pytest.approx(4.0, abs=0.2)
    assert len(typical["group_factors"]) == 4 and 0 < typical["within_1sigma"] < 1
