"""Completion baselines: the streaming fillers (core/baseline_fillers.py) on hand-made frames, the
ridge (core/baselines.py) on a synthetic linear world, and the fusion with the linear expert."""

from __future__ import annotations

import json

import numpy as np
import pytest

from graph_motion_glow_ros.core.baseline_fillers import ConstantVelocityFiller, HoldLastFiller
from graph_motion_glow_ros.core.baselines import DEFAULT_ALPHAS, RidgeCompletion
from graph_motion_glow_ros.core.completion import CompletionConfig
from graph_motion_glow_ros.core.completion_config import expert_outliers
from graph_motion_glow_ros.core.fillers import History, SigmaParts, fuse_estimates, robust_mean

NAN = np.nan


def line_sequence(num_frames: int, num_joints: int = 2) -> np.ndarray:
    """Joint j at frame t sits at (t + 10 j, -t, 2 t) metres."""
    t = np.arange(num_frames, dtype=float)[:, None]
    j = np.arange(num_joints, dtype=float)[None, :]
    return np.stack([t + 10 * j, -t + 0 * j, 2 * t + 0 * j], axis=-1)


def history_of(poses: np.ndarray) -> History:
    """A ring buffer holding ``poses (T, V, 3)``, every joint observed, zero controls."""
    history = History(length=10)
    for pose in poses:
        history.push(pose, np.ones(len(pose), dtype=bool), np.zeros(3))
    return history


def test_hold_last_keeps_the_last_frame_and_starts_from_the_mean_pose() -> None:
    mean_pose = np.full((2, 3), 7.0)
    filler = HoldLastFiller(mean_pose)
    frames = line_sequence(4)
    observed = np.full((2, 3), NAN)
    observed[1] = frames[3, 1]
    mask = np.array([False, True])  # missing values are never read
    completed, uncertainty = filler.complete(History(length=10), observed, mask, np.zeros(3))
    np.testing.assert_array_equal(completed, [[7.0, 7.0, 7.0], frames[3, 1]])
    completed, _ = filler.complete(history_of(frames[:3]), observed, mask, np.zeros(3))
    np.testing.assert_array_equal(completed, [frames[2, 0], frames[3, 1]])
    assert np.isfinite(completed).all() and not uncertainty.any()
    futures = filler.futures(history_of(frames[:3]), np.zeros(3), count=2, horizon=3)
    np.testing.assert_array_equal(futures, np.broadcast_to(frames[2], (2, 3, 2, 3)))


def test_constant_velocity_continues_the_last_step() -> None:
    filler = ConstantVelocityFiller(np.zeros((3, 3)))
    frames = line_sequence(14, num_joints=3)
    mask = np.array([True, False, False])
    observed = np.where(mask[:, None], frames[10], NAN)
    completed, _ = filler.complete(history_of(frames[:10]), observed, mask, np.zeros(3))
    np.testing.assert_allclose(completed, frames[10])  # a line is extrapolated exactly
    futures = filler.futures(history_of(frames[:10]), np.zeros(3), count=2, horizon=4)
    np.testing.assert_allclose(futures, np.broadcast_to(frames[10:14], (2, 4, 3, 3)))
    completed, _ = filler.complete(history_of(frames[:1]), observed, mask, np.zeros(3))
    np.testing.assert_allclose(completed[1:], frames[0, 1:])  # one frame seen: held


# ---------------------------------------------------------------------------------------------
# Ridge regression


def linear_world(num_frames: int, rng: np.random.Generator, noise: float = 0.0) -> np.ndarray:
    """Poses ``(N, 21, 3)`` that are a fixed linear function of 5 latent variables (plus noise);
    joint 0 keeps x = y = 0 like the root-local hips."""
    basis = np.random.default_rng(123).normal(size=(5, 63))
    offset = np.random.default_rng(456).normal(size=63)
    poses = (rng.normal(size=(num_frames, 5)) @ basis + offset).reshape(num_frames, 21, 3)
    poses[:, 0, :2] = 0.0
    return poses + noise * rng.normal(size=poses.shape)


SETS = {"RA": (18, 19, 20), "LL": (2, 3, 4)}


def test_ridge_recovers_a_linear_world_exactly() -> None:
    rng = np.random.default_rng(0)
    model = RidgeCompletion.fit(linear_world(500, rng), SETS)
    assert model.alphas == {
        "RA": min(DEFAULT_ALPHAS),
        "LL": min(DEFAULT_ALPHAS),
    }  # no noise: least shrinkage
    test = linear_world(50, rng)
    mask = np.ones((50, 21), dtype=bool)
    mask[:20, [18, 19, 20]] = False  # RA
    mask[20:40, [2, 3, 4, 18, 19, 20]] = False  # RA+LL, not fitted by name
    mask[40:, [0, 5, 9, 12]] = False  # four other joints (R4M-like), hips included
    observed = np.where(mask[..., None], test, NAN)
    out = model.predict(observed, mask)
    np.testing.assert_array_equal(out[mask], test[mask])
    np.testing.assert_allclose(out, test, atol=1e-3)
    assert len(model._weights) == 3  # one solve per distinct missing set, cached


def test_ridge_beats_hold_last_and_handles_total_loss() -> None:
    rng = np.random.default_rng(1)
    train = linear_world(400, rng, noise=0.05)
    model = RidgeCompletion.fit(train, SETS)
    test = linear_world(60, rng, noise=0.05)
    mask = np.ones((60, 21), dtype=bool)
    mask[1:, [2, 3, 4]] = False
    ridge = np.linalg.norm(model.predict(test, mask) - test, axis=-1)[~mask].mean()
    held = np.where(mask[..., None], test, test[:1])  # the leg held where it was last seen
    hold = np.linalg.norm(held - test, axis=-1)[~mask].mean()
    assert ridge < 0.2 * hold
    nothing = np.zeros((60, 21), dtype=bool)
    np.testing.assert_allclose(
        model.predict(test, nothing), np.broadcast_to(train.mean(axis=0), test.shape)
    )


def test_ridge_fixed_alpha_and_round_trip() -> None:
    rng = np.random.default_rng(2)
    model = RidgeCompletion.fit(linear_world(200, rng, noise=0.01), SETS, alpha=0.1)
    assert model.alphas == {"RA": 0.1, "LL": 0.1} and model.default_alpha == 0.1
    restored = RidgeCompletion.from_dict(json.loads(json.dumps(model.to_dict())))
    test = linear_world(10, rng)
    mask = rng.random((10, 21)) < 0.7
    np.testing.assert_allclose(restored.predict(test, mask), model.predict(test, mask), atol=1e-12)
    with pytest.raises(ValueError, match="missing key 'scale'"):
        RidgeCompletion.from_dict({k: v for k, v in model.to_dict().items() if k != "scale"})
    with pytest.raises(ValueError, match="fitted on 21 joints"):
        model.predict(test[:, :5], mask[:, :5])
    with pytest.raises(ValueError, match="too few"):
        RidgeCompletion.fit(test[:2], SETS)


def test_ridge_conditional_of_a_frame_and_its_residual_variance() -> None:
    """One frame's completion equals ``predict``; the residual variance predicts the held-out
    squared error of each filled joint (noisy linear world: the error is the noise plus the
    shrinkage), and a constant coordinate has none."""
    rng = np.random.default_rng(3)
    train = linear_world(4000, rng, noise=0.05)
    train[:, 0, 2] = 0.25  # a constant coordinate (the hips' height, say)
    model = RidgeCompletion.fit(train, {}, alpha=1e-3)
    test = linear_world(2000, rng, noise=0.05)
    test[:, 0, 2] = 0.25
    mask = np.ones(21, dtype=bool)
    mask[[0, 18, 19, 20]] = False
    filled, variance = model.conditional(test[0], mask)
    np.testing.assert_allclose(filled, model.predict(test[:1], mask[None])[0], atol=1e-12)
    assert np.array_equal(filled[mask], test[0][mask]) and (variance[mask] == 0).all()
    predicted = model.predict(test, np.broadcast_to(mask, test.shape[:2]))
    squared = ((predicted - test) ** 2)[:, ~mask]  # (N, 4, 3)
    measured = squared.mean(axis=(0, 2))
    measured[0] = squared[:, 0, :2].mean() * 2 / 3  # the constant z contributes nothing
    np.testing.assert_allclose(variance[~mask], measured, rtol=0.15)


def test_fusing_two_estimates_weights_them_by_precision() -> None:
    flow, linear = np.zeros((3, 3)), np.ones((3, 3))
    mean, sigma = fuse_estimates(
        flow, np.array([0.1, 0.1, 0.0]), linear, np.array([0.01, 0.03, 0.0])
    )
    np.testing.assert_allclose(mean[:, 0], [0.5, 0.25, 0.0])  # equal; flow 3x as precise; seen
    np.testing.assert_allclose(sigma, [np.sqrt(0.005), np.sqrt(0.0075), 0.0])


def test_the_cache_of_missing_sets_is_bounded(monkeypatch: pytest.MonkeyPatch) -> None:
    """A live stream meets many occlusion patterns: the solved sets are kept up to a bound."""
    from graph_motion_glow_ros.core import baselines

    monkeypatch.setattr(baselines, "CACHED_SETS", 4)
    rng = np.random.default_rng(4)
    model = RidgeCompletion.fit(linear_world(200, rng, noise=0.01), {}, alpha=0.1)
    pose = linear_world(1, rng)[0]
    for joint in range(1, 11):
        mask = np.ones(21, dtype=bool)
        mask[joint] = False
        model.conditional(pose, mask)
    assert len(model._weights) == 4  # one cache: weights and error variances of each set
    assert frozenset({10}) in model._weights and frozenset({1}) not in model._weights


def test_the_sigma_parts_weight_each_share_and_the_experts_distance() -> None:
    """σ² = (k_f w σ_flow)² + (k_l (1 - w) σ_lin)² + k_d² d² per joint; the mean is untouched
    and an observed joint (no variance on either side) keeps σ 0 however far the experts are."""
    flow, linear = np.zeros((3, 3)), np.array([[0.3] * 3, [0.3] * 3, [0.3] * 3])
    sigma, variance = np.array([0.1, 0.1, 0.0]), np.array([0.01, 0.01, 0.0])
    parts = np.array([[1.0, 1.0, 0.0], [2.0, 0.5, 1.0], [2.0, 0.5, 1.0]])
    plain_mean, plain = fuse_estimates(flow, sigma, linear, variance)
    mean, fused = fuse_estimates(flow, sigma, linear, variance, sigma_parts=parts)
    np.testing.assert_array_equal(mean, plain_mean)
    assert fused[0] == plain[0] and fused[2] == 0.0
    expected = np.sqrt((2.0 * 0.5 * 0.1) ** 2 + (0.5 * 0.5 * 0.1) ** 2 + 0.3**2)
    np.testing.assert_allclose(fused[1], expected)


def test_sigma_parts_count_the_observed_neighbours_of_each_joint() -> None:
    """A chain 0-1-2-3 and a branch 1-4: each joint's row of the table is that of its observed
    neighbours, 2 or more sharing the last row."""
    table = np.array([[0.0] * 3, [1.0] * 3, [2.0] * 3])
    parts = SigmaParts(table, (-1, 0, 1, 2, 1))
    mask = np.array([True, False, True, False, True])
    np.testing.assert_array_equal(parts(mask)[:, 0], [0.0, 2.0, 0.0, 1.0, 0.0])
    np.testing.assert_array_equal(parts(np.zeros(5, dtype=bool))[:, 0], 0.0)
    np.testing.assert_array_equal(parts(mask, adapted=True), parts(mask))  # no table of its own
    adapted = SigmaParts(table, (-1, 0, 1, 2, 1), table + 10.0)
    np.testing.assert_array_equal(adapted(mask), parts(mask))
    np.testing.assert_array_equal(
        adapted(mask, adapted=True)[:, 0], [10.0, 12.0, 10.0, 11.0, 10.0]
    )


def test_a_factor_of_zero_keeps_the_flow_and_larger_ones_trust_it_less() -> None:
    flow, linear = np.zeros((2, 3)), np.ones((2, 3))
    sigma, variance = np.array([0.1, 0.1]), np.array([0.01, 0.01])
    mean, fused = fuse_estimates(flow, sigma, linear, variance, np.array([0.0, 3.0]))
    np.testing.assert_allclose(mean[:, 0], [0.0, 0.75])
    np.testing.assert_allclose(fused, [0.1, np.sqrt(0.25**2 * 0.01 + 0.75**2 * 0.01)])


def _three_hypotheses(
    flow: np.ndarray, linear: np.ndarray, variance: float, p: float, s: float
) -> np.ndarray:
    """The posterior mean of one joint over (both right, flow wrong, expert wrong), written out
    with Gaussian densities of the experts' distance (3 axes) and the weighted mean of both."""
    distance = np.linalg.norm(flow - linear)

    def density(v: float) -> float:
        return (2 * np.pi * v) ** -1.5 * np.exp(-(distance**2) / (2 * v))

    weights = np.array([(1 - p) ** 2 * density(variance), p * density(s**2), p * density(s**2)])
    weights /= weights.sum()
    weighted = (flow + linear) / 2  # equal variances on both sides
    return weights[0] * weighted + weights[1] * linear + weights[2] * flow


def test_robust_fusion_moves_a_far_disagreement_towards_the_midpoint() -> None:
    """Two experts of equal variance: close together the mean is the precision-weighted one;
    where they disagree by far more than their σ but within the outliers' σ, the posterior says
    one of them is wrong, either equally likely, and the mean moves to the midpoint; both as the
    three hypotheses written out give it. Observed joints (no variance) pass."""
    flow = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    linear = np.array([[0.002, 0.0, 0.0], [0.15, 0.0, 0.0], [0.5, 0.0, 0.0]])
    sigma, variance = np.array([0.02, 0.02, 0.0]), np.array([4e-4, 4e-4, 0.0])
    plain, plain_sigma = fuse_estimates(flow, sigma, linear, variance)
    mean, robust_sigma = fuse_estimates(flow, sigma, linear, variance, outliers=(0.02, 0.2))
    np.testing.assert_array_equal(robust_sigma, plain_sigma)  # the σ is the node's own
    for joint in (0, 1):
        expected = _three_hypotheses(flow[joint], linear[joint], 8e-4, 0.02, 0.2)
        np.testing.assert_allclose(mean[joint], expected, atol=1e-12)
    np.testing.assert_allclose(mean[0], plain[0], atol=1e-6)
    assert plain[1, 0] == pytest.approx(0.075) and mean[1, 0] == pytest.approx(0.075)
    np.testing.assert_array_equal(mean[2], plain[2])
    unequal = fuse_estimates(flow, sigma, linear, np.array([1e-4, 1e-4, 0.0]))[0]
    moved = fuse_estimates(flow, sigma, linear, np.array([1e-4, 1e-4, 0.0]), outliers=(0.02, 0.2))
    assert unequal[1, 0] == pytest.approx(0.12)  # precision-weighted: 4/5 of the expert
    assert 0.075 < moved[0][1, 0] < 0.0751  # towards the midpoint, by the posterior
    assert np.isclose(moved[0][0, 0], unequal[0, 0], rtol=1e-3)
    far = 1e3 * linear
    squared = ((flow - far) ** 2).sum(axis=-1)
    assert np.isfinite(robust_mean(flow, far, plain, np.full(3, 1e-12), squared, 0.02, 0.2)).all()


def test_expert_outliers_are_checked_and_zero_turns_them_off() -> None:
    assert expert_outliers(CompletionConfig(expert_outlier_probability=0.0)) is None
    assert expert_outliers(CompletionConfig()) == (0.02, 0.2)
    for probability, sigma in ((-0.1, 0.2), (0.5, 0.2), (0.02, 0.0), (float("nan"), 0.2)):
        config = CompletionConfig(
            expert_outlier_probability=probability, expert_outlier_sigma_m=sigma
        )
        with pytest.raises(ValueError, match="expert_outlier_probability must be in"):
            expert_outliers(config)
