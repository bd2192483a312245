"""Canonical representation: root frame, controls, mirror, time reversal (docs/data.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from graph_motion_glow_ros.core import representation as rep
from graph_motion_glow_ros.core.skeleton import Skeleton

FPS = 20.0


def body(skeleton: Skeleton, x: float = 0.0, y: float = 0.0, yaw: float = 0.0) -> np.ndarray:
    """A (V, 3) standing body facing ``yaw``, left joints at +y in its own frame."""
    rng = np.random.default_rng(0)
    local = rng.normal(scale=0.05, size=(skeleton.num_joints, 3)) + [0.0, 0.0, 1.0]
    (hip_l, hip_r), (sh_l, sh_r) = skeleton.facing_hips, skeleton.facing_shoulders
    local[skeleton.hips] = [0.0, 0.0, 0.9]
    local[hip_l], local[hip_r] = [0.0, 0.1, 0.9], [0.0, -0.1, 0.9]
    local[sh_l], local[sh_r] = [0.02, 0.2, 1.4], [0.02, -0.2, 1.4]
    return rep.local_to_world(local, np.array([x, y, yaw]))


def test_estimator_reads_position_and_facing(bandai21: Skeleton) -> None:
    estimator = rep.RootFrameEstimator(bandai21, FPS)
    for _ in range(3):
        x, y, yaw = estimator.update(body(bandai21, 1.5, -2.0, 2.0))
    assert (x, y, yaw) == pytest.approx((1.5, -2.0, 2.0), abs=1e-9)


def test_heading_is_smoothed_on_the_unit_circle(bandai21: Skeleton) -> None:
    estimator = rep.RootFrameEstimator(bandai21, FPS, heading_time_constant_s=0.25)
    estimator.update(body(bandai21, yaw=0.0))
    _, _, yaw = estimator.update(body(bandai21, yaw=math.pi / 2))
    alpha = 1.0 - math.exp(-1.0 / (FPS * 0.25))
    assert yaw == pytest.approx(math.atan2(alpha, 1.0 - alpha), abs=1e-9)
    estimator.reset()
    assert estimator.update(body(bandai21, yaw=math.pi / 2))[2] == pytest.approx(math.pi / 2)


def test_yaw_is_continuous_over_several_turns(bandai21: Skeleton) -> None:
    estimator = rep.RootFrameEstimator(bandai21, FPS, heading_time_constant_s=0.0)
    angles = np.linspace(0.0, 6 * math.pi, 200)
    yaws = [estimator.update(body(bandai21, yaw=a))[2] for a in angles]
    np.testing.assert_allclose(yaws, angles, atol=1e-9)


def test_estimator_is_causal(bandai21: Skeleton) -> None:
    rng = np.random.default_rng(1)
    world = np.stack([body(bandai21, t * 0.05, 0.0, 0.3 * math.sin(t / 5)) for t in range(40)])
    changed = world.copy()
    changed[25:] += rng.normal(scale=0.3, size=changed[25:].shape)
    a, b = rep.estimate_root(world, bandai21, FPS), rep.estimate_root(changed, bandai21, FPS)
    np.testing.assert_array_equal(a[:25], b[:25])
    assert not np.allclose(a[25:], b[25:])


def test_estimator_with_missing_markers(bandai21: Skeleton) -> None:
    estimator = rep.RootFrameEstimator(bandai21, FPS, heading_time_constant_s=0.0)
    mask = np.ones(bandai21.num_joints, dtype=bool)
    no_hips = mask.copy()
    no_hips[bandai21.hips] = False
    assert estimator.update(body(bandai21), no_hips) is None  # hips missing: the caller decides
    # Shoulders missing and misplaced: the hips alone give the facing.
    frame = body(bandai21, yaw=1.0)
    sh_l, sh_r = bandai21.facing_shoulders
    frame[sh_l], frame[sh_r] = frame[sh_r].copy(), frame[sh_l].copy()
    no_shoulders = mask.copy()
    no_shoulders[[sh_l, sh_r]] = False
    assert estimator.update(frame, no_shoulders)[2] == pytest.approx(1.0)
    # No across-vector at all: hold the previous heading, move the origin.
    hips_only = ~mask
    hips_only[bandai21.hips] = True
    x, _, yaw = estimator.update(body(bandai21, x=3.0, yaw=2.5), hips_only)
    assert (x, yaw) == pytest.approx((3.0, 1.0))
    fresh = rep.RootFrameEstimator(bandai21, FPS)
    assert fresh.update(body(bandai21), hips_only) is None


def test_controls_of_a_circle_are_known() -> None:
    speed, rate, dt = 1.2, 0.5, 1.0 / FPS
    yaw = 0.3 + rate * np.arange(30) * dt
    centre = np.array([2.0, -1.0])
    xy = centre + (speed / rate) * np.stack([np.sin(yaw), -np.cos(yaw)], axis=-1)
    controls = rep.controls_from_root(np.column_stack([xy, yaw]), FPS)
    expected_forward = speed * math.sin(rate * dt) / (rate * dt)
    expected_left = speed * (1 - math.cos(rate * dt)) / (rate * dt)
    np.testing.assert_allclose(
        controls, np.tile([expected_forward, expected_left, rate], (30, 1)), atol=1e-9
    )


def test_controls_in_the_frame_of_the_previous_root() -> None:
    t = np.arange(10) / FPS
    facing_left_walking_right = np.column_stack([t * 0.8, np.zeros(10), np.full(10, math.pi / 2)])
    controls = rep.controls_from_root(facing_left_walking_right, FPS)
    np.testing.assert_allclose(controls, [[0.0, -0.8, 0.0]] * 10, atol=1e-9)
    assert rep.controls_from_root(np.zeros((1, 3)), FPS).shape == (1, 3)


def test_integrate_controls_inverts_controls_from_root() -> None:
    rng = np.random.default_rng(2)
    steps = 200
    yaw = np.cumsum(rng.normal(0.08, 0.05, steps))  # crosses ±pi several times
    xy = np.cumsum(rng.normal(0.0, 0.05, (steps, 2)), axis=0)
    root = np.column_stack([xy, yaw])
    again = rep.integrate_controls(rep.controls_from_root(root, FPS), FPS, root[0])
    np.testing.assert_allclose(again, root, atol=1e-9)
    wrapped = root.copy()
    wrapped[:, 2] = rep.wrap_angle(wrapped[:, 2])
    again = rep.integrate_controls(rep.controls_from_root(wrapped, FPS), FPS, wrapped[0])
    np.testing.assert_allclose(rep.wrap_angle(again[:, 2] - wrapped[:, 2]), 0.0, atol=1e-9)


def test_world_round_trip_of_real_clips(bandai21: Skeleton, bandai_sample_clips) -> None:
    for clip in bandai_sample_clips:
        again = rep.clip_from_world(rep.to_world(clip), bandai21, clip.fps, clip.name, clip.label)
        np.testing.assert_allclose(again.joints, clip.joints, atol=1e-5)
        np.testing.assert_allclose(again.root, clip.root, atol=1e-6)
        # origin = hips on the floor
        assert abs(np.median(clip.joints[:, bandai21.hips, :2])) < 1e-6
        assert clip.joints.dtype == np.float32 and clip.controls.dtype == np.float32


def test_mirror_is_the_mirrored_world(bandai21: Skeleton, bandai_sample_clips) -> None:
    for clip in bandai_sample_clips:
        mirrored = rep.mirror(clip, bandai21)
        world = rep.to_world(clip)[:, bandai21.mirror_permutation] * [1.0, -1.0, 1.0]
        direct = rep.clip_from_world(world, bandai21, clip.fps, clip.name, clip.label)
        np.testing.assert_allclose(mirrored.joints, direct.joints, atol=1e-5)
        np.testing.assert_allclose(mirrored.root, direct.root, atol=1e-6)
        np.testing.assert_allclose(mirrored.controls, direct.controls, atol=1e-4)
        twice = rep.mirror(mirrored, bandai21)
        assert (
            np.abs(twice.joints - clip.joints).max() < 1e-5
            and np.abs(twice.root - clip.root).max() < 1e-5
        )
        np.testing.assert_array_equal(twice.controls, clip.controls)


def test_mirrored_turns_turn_the_other_way(bandai21: Skeleton, bandai_sample_clips) -> None:
    left = [c for c in bandai_sample_clips if c.label == "walk-turn-left"]
    assert left and all(c.controls[:, 2].mean() > 0.1 for c in left)
    assert all(rep.mirror(c, bandai21).controls[:, 2].mean() < -0.1 for c in left)


def test_time_reversal_is_exact(bandai_sample_clips) -> None:
    for clip in bandai_sample_clips:
        reversed_clip = rep.reverse_time(clip)
        np.testing.assert_array_equal(reversed_clip.root, clip.root[::-1])
        path = rep.integrate_controls(reversed_clip.controls, clip.fps, reversed_clip.root[0])
        np.testing.assert_allclose(path, reversed_clip.root, atol=1e-4)
        twice = rep.reverse_time(reversed_clip)
        for a, b in (
            (twice.joints, clip.joints),
            (twice.root, clip.root),
            (twice.controls, clip.controls),
        ):
            assert np.abs(a - b).max() < 1e-5
        if clip.label == "walk":
            assert reversed_clip.controls[:, 0].mean() == pytest.approx(
                -clip.controls[:, 0].mean(), rel=0.05
            )


@pytest.mark.parametrize(
    ("name", "label"),
    [
        ("dataset-2_walk-turn-left_active_041.bvh", "walk-turn-left"),
        ("/x/y/dataset-1_walk-back_not-confident_001.bvh", "walk-back"),
        ("dataset-2_wave-both-hands_normal_020", "wave-both-hands"),
        ("my_take_03.bvh", "my_take_03"),
    ],
)
def test_content_label(name: str, label: str) -> None:
    assert rep.content_label(name) == label
