"""The performer's body: bone rescaling, the online bone-length estimate and the canonical map."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pytest
import torch

from graph_motion_glow_ros.core.body import (
    BodyEstimator,
    BodyMap,
    BodyReference,
    bone_lengths,
    fit_bone_lengths,
    random_body_factors,
    rescale_bones,
    subtrees,
)
from graph_motion_glow_ros.core.representation import Clip
from graph_motion_glow_ros.core.skeleton import Skeleton

if TYPE_CHECKING:
    from graph_motion_glow_ros.core.completion import StreamingCompleter

RIGHT_ARM = (18, 19, 20)
LEFT_ARM = (14, 15, 16)


@pytest.fixture(scope="module")
def clip(bandai_sample_clips: list[Clip]) -> Clip:
    return next(c for c in bandai_sample_clips if c.label == "walk")


@pytest.fixture(scope="module")
def reference(clip: Clip, bandai21: Skeleton) -> BodyReference:
    return BodyReference.from_poses(clip.joints.astype(np.float64), bandai21)


def test_uniform_factor_scales_the_pose_about_the_floor_point_under_the_hips(
    clip: Clip, bandai21: Skeleton
) -> None:
    joints = clip.joints.astype(np.float64)
    scaled = rescale_bones(joints, np.full(joints.shape[:2], 1.15), bandai21)
    np.testing.assert_allclose(scaled, 1.15 * joints, atol=1e-9)


def test_one_bone_factor_changes_that_bone_only_and_keeps_every_direction(
    clip: Clip, bandai21: Skeleton
) -> None:
    joints = clip.joints[:5].astype(np.float64)
    factors = np.ones(joints.shape[:2])
    factors[:, 15] = 1.3  # the left upper arm (the bone UpperArm_L -> LowerArm_L ends at joint 15)
    scaled = rescale_bones(joints, factors, bandai21)
    ratio = bone_lengths(scaled, bandai21)[:, 1:] / bone_lengths(joints, bandai21)[:, 1:]
    expected = np.ones(20)
    expected[15 - 1] = 1.3
    np.testing.assert_allclose(ratio, np.broadcast_to(expected, ratio.shape), atol=1e-9)
    for child, parent in bandai21.bones:
        before = joints[:, child] - joints[:, parent]
        after = scaled[:, child] - scaled[:, parent]
        cosine = (
            (before * after).sum(-1)
            / np.linalg.norm(before, axis=-1)
            / np.linalg.norm(after, axis=-1)
        )
        np.testing.assert_allclose(cosine, 1.0, atol=1e-9)
    # the joints above that bone and the other arm did not move
    np.testing.assert_allclose(scaled[:, LEFT_ARM[0]], joints[:, LEFT_ARM[0]], atol=1e-12)
    np.testing.assert_allclose(scaled[:, RIGHT_ARM], joints[:, RIGHT_ARM], atol=1e-12)


def test_rescale_bones_agrees_on_numpy_and_torch(clip: Clip, bandai21: Skeleton) -> None:
    generator = torch.Generator().manual_seed(3)
    _, factors = random_body_factors((4,), bandai21, (0.8, 1.25), 0.1, generator)
    joints = np.repeat(clip.joints[None, :6].astype(np.float64), 4, axis=0)
    per_frame = factors[:, None, :].expand(-1, 6, -1)
    from_torch = rescale_bones(torch.as_tensor(joints), per_frame.double(), bandai21).numpy()
    np.testing.assert_allclose(
        from_torch, rescale_bones(joints, per_frame.numpy().astype(float), bandai21), atol=1e-9
    )


def test_random_bodies_stay_in_range_and_symmetric(bandai21: Skeleton) -> None:
    scale, factors = random_body_factors(
        (500,), bandai21, (0.8, 1.25), 0.1, torch.Generator().manual_seed(0)
    )
    assert 0.8 <= float(scale.min()) and float(scale.max()) <= 1.25
    relative = factors / scale[:, None]
    assert float((relative - 1).abs().max()) <= 0.1 + 1e-6
    for left, right in bandai21.mirror_pairs:
        torch.testing.assert_close(factors[:, left], factors[:, right])
    assert float(relative[:, 19].std()) > 0.03  # segments really vary


def test_estimator_starts_canonical_and_finds_a_uniform_scale(
    clip: Clip, bandai21: Skeleton, reference: BodyReference
) -> None:
    estimator = BodyEstimator(reference, bandai21)
    np.testing.assert_array_equal(estimator.bone_factors(), np.ones(21))
    assert estimator.scale == 1.0 and not estimator.calibrated.any()
    joints = 1.12 * clip.joints.astype(np.float64)
    mask = np.ones(21, dtype=bool)
    for frame in joints[:20]:
        factors = estimator.update(frame, mask)
    np.testing.assert_allclose(factors[1:], 1.12, rtol=2e-3)
    assert estimator.scale == pytest.approx(1.12, rel=2e-3)
    assert estimator.summary()["uncalibrated_bones"] == []


def test_estimator_rejects_outliers(
    clip: Clip, bandai21: Skeleton, reference: BodyReference
) -> None:
    estimator = BodyEstimator(reference, bandai21, min_samples=5, outlier_ratio=0.25)
    mask = np.ones(21, dtype=bool)
    for frame in clip.joints[:10].astype(np.float64):
        estimator.update(frame, mask)
    before = estimator.bone_factors().copy()
    for frame in clip.joints[10:14].astype(np.float64):
        ghost = frame.copy()
        ghost[20] += np.array([0.0, 0.0, 0.6])  # a ghost marker 60 cm above the right hand
        estimator.update(ghost, mask)
    assert estimator.rejected == 4
    np.testing.assert_allclose(estimator.bone_factors(), before, atol=0.02)


def test_an_occluded_limb_takes_its_mirror_image_then_the_body_scale(
    clip: Clip, bandai21: Skeleton, reference: BodyReference
) -> None:
    joints = rescale_bones(
        clip.joints.astype(np.float64), np.full(clip.joints.shape[:2], 0.9), bandai21
    )
    joints = rescale_bones(joints, _factors_with({15: 1.2, 19: 1.2}), bandai21)  # long forearms
    mask = np.ones(21, dtype=bool)
    mask[list(RIGHT_ARM)] = False
    estimator = BodyEstimator(reference, bandai21)
    for frame in joints[:30]:
        factors = estimator.update(frame, mask)
    # the unseen right forearm = the left one
    assert factors[19] == pytest.approx(factors[15], rel=1e-9)
    assert factors[15] == pytest.approx(0.9 * 1.2, rel=5e-3)
    no_arms = np.ones(21, dtype=bool)
    no_arms[list(RIGHT_ARM + LEFT_ARM)] = False
    estimator.reset()
    for frame in joints[:30]:
        factors = estimator.update(frame, no_arms)
    assert factors[19] == pytest.approx(0.9, rel=5e-3)  # neither arm seen: the body scale


def _factors_with(values: dict[int, float]) -> np.ndarray:
    factors = np.ones(21)
    for joint, value in values.items():
        factors[joint] = value
    return factors


def test_body_map_is_exact_for_a_scaled_body_and_invertible(
    clip: Clip, bandai21: Skeleton, reference: BodyReference
) -> None:
    body = BodyMap(reference, bandai21)
    body.set_bone_factors(np.full(21, 1.15))
    joints = clip.joints.astype(np.float64)
    np.testing.assert_allclose(body.to_canonical(1.15 * joints), joints, atol=1e-9)
    np.testing.assert_allclose(body.to_performer(joints), 1.15 * joints, atol=1e-9)
    control = np.array([1.0, -0.2, 0.4])
    np.testing.assert_allclose(body.control_to_canonical(control), [1.0 / 1.15, -0.2 / 1.15, 0.4])
    body.set_bone_factors(np.random.default_rng(0).uniform(0.8, 1.2, 21))
    np.testing.assert_allclose(body.to_performer(body.to_canonical(joints)), joints, atol=1e-9)


def test_body_map_reduces_the_error_of_other_proportions(
    clip: Clip, bandai21: Skeleton, reference: BodyReference
) -> None:
    """Long legs and short arms: mapped back with the estimated bones, the pose is much closer to
    the canonical pose than the raw performer pose is."""
    joints = clip.joints.astype(np.float64)
    factors = _factors_with(
        {1: 1.1, 2: 1.1, 3: 1.1, 5: 1.1, 6: 1.1, 7: 1.1, 15: 0.9, 16: 0.9, 19: 0.9, 20: 0.9}
    )
    performer = rescale_bones(joints, np.broadcast_to(factors, joints.shape[:2]), bandai21)
    estimator = BodyEstimator(reference, bandai21)
    for frame in performer[:20]:
        estimator.update(frame, np.ones(21, dtype=bool))
    body = BodyMap(reference, bandai21)
    body.set_bone_factors(estimator.bone_factors())
    raw = np.linalg.norm(performer - joints, axis=-1).mean()
    mapped = np.linalg.norm(body.to_canonical(performer) - joints, axis=-1).mean()
    assert mapped < 0.35 * raw


@pytest.mark.parametrize(
    "missing",
    [RIGHT_ARM, (2, 3, 4), (2, 19, 14, 7), (19,), (0, 1, 9)],
    ids=["right arm", "left leg", "four random", "an elbow between seen joints", "hips"],
)
def test_fitted_bones_take_their_lengths_and_the_seen_joints_stay(
    clip: Clip, bandai21: Skeleton, missing: tuple[int, ...]
) -> None:
    """Filled joints 2 cm off (a random direction per joint): after the fit every bone has its
    length (exactly, or to RMS 1 mm where a free joint has several seen neighbours, as the hips),
    the seen joints are where they were, and the filled joints are no farther
    from the truth than before on average; a free branch keeps its bone directions."""
    joints = clip.joints[:50].astype(np.float64)
    lengths = bone_lengths(joints, bandai21).mean(axis=0)  # every frame given exactly these
    joints = rescale_bones(
        joints, lengths / np.maximum(bone_lengths(joints, bandai21), 1e-9), bandai21
    )
    fixed = np.ones(21, dtype=bool)
    fixed[list(missing)] = False
    rng = np.random.default_rng(1)
    noise = rng.normal(size=joints.shape)
    noisy = joints + np.where(
        fixed[:, None], 0.0, 0.02 * noise / np.linalg.norm(noise, axis=-1)[..., None]
    )
    fitted = fit_bone_lengths(noisy, fixed, lengths, bandai21.bones, subtrees(bandai21))
    free_bones = [
        child for child, parent in bandai21.bones if not (fixed[child] and fixed[parent])
    ]
    residual = np.abs(bone_lengths(fitted, bandai21) - lengths)[:, free_bones]
    assert np.sqrt((residual**2).mean()) < 1e-3 and residual.max() < 5e-3  # from 1-2 cm
    np.testing.assert_array_equal(fitted[:, fixed], noisy[:, fixed])
    before = np.linalg.norm(noisy - joints, axis=-1)[:, ~fixed].mean()
    assert np.linalg.norm(fitted - joints, axis=-1)[:, ~fixed].mean() < 1.1 * before
    if missing == RIGHT_ARM:  # hangs from the seen shoulder: every direction kept
        for child, parent in bandai21.bones[-3:]:
            before_dir = noisy[:, child] - noisy[:, parent]
            after_dir = fitted[:, child] - fitted[:, parent]
            cosine = (before_dir * after_dir).sum(-1) / (
                np.linalg.norm(before_dir, axis=-1) * np.linalg.norm(after_dir, axis=-1)
            )
            np.testing.assert_allclose(cosine, 1.0, atol=1e-9)


def test_a_pose_with_a_non_finite_joint_is_left_unfitted_and_the_others_fitted(
    clip: Clip, bandai21: Skeleton
) -> None:
    joints = clip.joints[:3].astype(np.float64)
    lengths = 1.1 * bone_lengths(joints, bandai21).mean(axis=0)
    fixed = np.ones(21, dtype=bool)
    fixed[list(RIGHT_ARM)] = False
    broken = joints.copy()
    broken[1, 19] = np.nan
    fitted = fit_bone_lengths(broken, fixed, lengths, bandai21.bones, subtrees(bandai21))
    np.testing.assert_array_equal(fitted[1], broken[1])  # NaN where it was, nowhere else
    for pose in (0, 2):
        np.testing.assert_allclose(
            bone_lengths(fitted[pose], bandai21)[list(RIGHT_ARM)], lengths[list(RIGHT_ARM)]
        )
    single = fit_bone_lengths(broken[1], fixed, lengths, bandai21.bones, subtrees(bandai21))
    np.testing.assert_array_equal(single, broken[1])


def test_a_body_map_fits_the_filled_bones_to_the_estimated_body(
    clip: Clip, bandai21: Skeleton, reference: BodyReference
) -> None:
    body = BodyMap(reference, bandai21)
    body.set_bone_factors(np.full(21, 1.15))
    joints = 1.15 * clip.joints[:5].astype(np.float64)
    seen = np.ones(21, dtype=bool)
    seen[list(RIGHT_ARM)] = False
    stretched = joints.copy()
    stretched[:, list(RIGHT_ARM)] += 0.03
    fitted = body.fit_bones(stretched, seen)
    np.testing.assert_allclose(
        bone_lengths(fitted, bandai21)[:, list(RIGHT_ARM)],
        np.broadcast_to(1.15 * reference.bone_lengths[list(RIGHT_ARM)], (5, 3)),
        atol=1e-9,
    )


def _linear_completer(
    train: list[Clip], bandai21: Skeleton, body: BodyReference | None, bone_fit: bool = False
) -> "StreamingCompleter":
    from graph_motion_glow_ros.core.baseline_fillers import LinearFiller
    from graph_motion_glow_ros.core.baselines import RidgeCompletion
    from graph_motion_glow_ros.core.completion import CompletionConfig, StreamingCompleter

    frames = np.concatenate([c.joints for c in train]).astype(np.float64)
    ridge = RidgeCompletion.fit(frames, {"RA": RIGHT_ARM}, alpha=1e-2)
    config = CompletionConfig(num_futures=0, bone_fit=bone_fit)
    return StreamingCompleter(
        bandai21, 20.0, LinearFiller(ridge, frames.mean(axis=0)), config, body_reference=body
    )


def test_the_completer_maps_a_taller_performer_into_the_training_body(
    bandai_sample_clips: list[Clip], bandai21: Skeleton
) -> None:
    """A performer 15 % taller with the right arm occluded: with the online body estimate the
    ridge's filled-joint error stays near its error on the training body; without, it grows
    several-fold. Fitting the filled bones to the estimated lengths lowers it further."""
    from graph_motion_glow_ros.core.representation import to_world

    held_out = next(c for c in bandai_sample_clips if c.label == "walk")
    train = [c for c in bandai_sample_clips if c is not held_out]
    reference = BodyReference.from_poses(
        np.concatenate([c.joints for c in train]).astype(float), bandai21
    )
    world = to_world(held_out)
    mask = np.ones(world.shape[:2], dtype=bool)
    mask[:, list(RIGHT_ARM)] = False

    def error(completer: "StreamingCompleter", scale: float) -> float:
        completer.reset()
        errors = []
        for frame, seen in zip(scale * world, mask):
            result = completer.tick(np.where(seen[:, None], frame, np.nan), seen)
            errors.append(np.linalg.norm(result.completed - frame, axis=-1)[~seen].mean())
        return float(np.mean(errors[10:]))

    with_body = _linear_completer(train, bandai21, reference)
    without_body = _linear_completer(train, bandai21, None)
    canonical = error(with_body, 1.0)
    assert error(without_body, 1.0) == pytest.approx(canonical, rel=0.05)
    taller_with, taller_without = error(with_body, 1.15), error(without_body, 1.15)
    assert with_body.body is not None and with_body.body.scale == pytest.approx(1.15, rel=0.01)
    diagnostics = with_body.body_diagnostics()
    assert diagnostics["body_scale"] == pytest.approx(1.15, rel=0.01)
    assert diagnostics["body_uncalibrated"] == "UpperArm_R LowerArm_R Hand_R"  # occluded: mirrored
    assert without_body.body_diagnostics()["body_estimation"].startswith("off")
    assert taller_with < 1.3 * 1.15 * canonical  # errors grow with the body, little more
    assert taller_without > 2.0 * taller_with
    assert error(_linear_completer(train, bandai21, reference, bone_fit=True), 1.15) < taller_with


def test_frames_between_ticks_use_the_body_the_ticks_estimated(
    bandai_sample_clips: list[Clip], bandai21: Skeleton
) -> None:
    """``complete_frame`` maps a taller performer with the ticks' body estimate, as accurately as
    a tick, and leaves the estimate as it was."""
    from graph_motion_glow_ros.core.representation import to_world

    held_out = next(c for c in bandai_sample_clips if c.label == "walk")
    train = [c for c in bandai_sample_clips if c is not held_out]
    reference = BodyReference.from_poses(
        np.concatenate([c.joints for c in train]).astype(float), bandai21
    )
    world = 1.15 * to_world(held_out)
    seen = np.ones(21, dtype=bool)
    seen[list(RIGHT_ARM)] = False
    completer = _linear_completer(train, bandai21, reference)
    tick_errors, frame_errors = [], []
    for t in range(40):
        frame = np.where(seen[:, None], world[t], np.nan)
        if t >= 10:
            before = completer.body_diagnostics()
            between = completer.complete_frame(frame, seen).completed
            frame_errors.append(np.linalg.norm(between - world[t], axis=-1)[~seen].mean())
            assert completer.body_diagnostics() == before
        completed = completer.tick(frame, seen).completed
        if t >= 10:
            tick_errors.append(np.linalg.norm(completed - world[t], axis=-1)[~seen].mean())
    assert completer.body.scale == pytest.approx(1.15, rel=0.01)
    assert np.mean(frame_errors) == pytest.approx(np.mean(tick_errors), rel=0.1)


def test_the_flow_fillers_candidates_take_the_training_bones(clip: Clip) -> None:
    """A missing elbow between a seen shoulder and hand (bundled model, the same draws with and
    without ``bone_fit``): each fitted candidate lies on the circle where both arm bones have the
    training body's lengths, so the spread is much smaller and the estimate no worse. The flow's
    candidates alone (the linear expert's σ is not fitted), 64 of them: at temperature 1 the
    spread of 16 draws varies by more than the margin (0.68-0.81 of the plain one over seeds,
    with the expert)."""
    from graph_motion_glow_ros.core.completion import CompletionConfig, load_checkpoint
    from graph_motion_glow_ros.core.fillers import FlowFiller, History

    loaded = load_checkpoint(None, "cpu")
    truth = clip.joints.astype(np.float64)
    seen = np.ones(21, dtype=bool)
    seen[19] = False  # LowerArm_R: between UpperArm_R and Hand_R

    def complete(bone_fit: bool) -> tuple[np.ndarray, np.ndarray]:
        config = CompletionConfig(
            traced=False, bone_fit=bone_fit, linear_expert=False, num_candidates=64
        )
        filler = FlowFiller(loaded, config)
        history = History(10)
        for t in range(10, 20):
            history.push(truth[t], np.ones(21, dtype=bool), clip.controls[t].astype(float))
        observed = np.where(seen[:, None], truth[20], 0.0)
        return filler.complete(history, observed, seen, clip.controls[20].astype(float))

    (fitted, fitted_spread), (plain, plain_spread) = complete(True), complete(False)
    assert fitted_spread[19] < 0.7 * plain_spread[19]
    assert (
        np.linalg.norm(fitted[19] - truth[20, 19])
        <= np.linalg.norm(plain[19] - truth[20, 19]) + 0.005
    )
    np.testing.assert_array_equal(fitted[seen], truth[20, seen])
