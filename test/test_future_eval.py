"""Future scores (core/future_eval.py) on hand-made futures with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from graph_motion_glow_ros.core.future_eval import (
    FutureScores,
    average_pairwise_distance,
    baseline_futures,
    heading,
)
from graph_motion_glow_ros.core.skeleton import Skeleton

FPS = 20.0
SKELETON = Skeleton.load("bandai21")


def walking_line(frames: int, speed: float = 1.0) -> np.ndarray:
    """(frames, V, 3): a rigid random pose translated along x at ``speed`` m/s,
    heels on the floor."""
    pose = np.random.default_rng(0).normal(scale=0.3, size=(SKELETON.num_joints, 3))
    pose[:, 2] = np.abs(pose[:, 2]) + 0.3
    pose[list(SKELETON.heels), 2] = 0.05
    t = np.arange(frames)[:, None, None] / FPS
    return pose[None] + t * np.array([speed, 0.0, 0.0])


def scores_of(samples: np.ndarray, world: np.ndarray, t: int = 5, contact_m: float = 0.07) -> dict:
    scores = FutureScores(FPS, SKELETON.hips, SKELETON.heels)
    horizon = samples.shape[1]
    scores.add(samples, world[t + 1 : t + 1 + horizon], world[t], world[t - 1], contact_m)
    return scores.summary()


def test_exact_futures_score_zero_and_constant_velocity_is_exact_on_a_line() -> None:
    world = walking_line(40)
    truth = world[6:26]
    summary = scores_of(np.stack([truth, truth]), world)
    for coordinates in ("world", "root_relative"):
        samples = summary[coordinates]["samples"]
        assert all(value == pytest.approx(0.0, abs=1e-9) for value in samples.values())
        assert summary[coordinates]["apd_cm"] == pytest.approx(0.0, abs=1e-9)
        assert summary[coordinates]["constant_velocity"]["fde_1s"] == pytest.approx(0.0, abs=1e-9)
    # the pose held: after h steps it lags h * 5 cm; ADE over 10 and 20 steps, FDE at step 10 and
    # 20
    zero = summary["world"]["zero_velocity"]
    assert zero["fde_0.5s"] == pytest.approx(50.0) and zero["fde_1s"] == pytest.approx(100.0)
    assert zero["ade_0.5s"] == pytest.approx(27.5) and zero["ade_1s"] == pytest.approx(52.5)
    assert summary["root_relative"]["zero_velocity"]["ade_1s"] == pytest.approx(
        0.0, abs=1e-9
    )  # rigid motion
    feet = summary["feet"]
    assert feet["samples"]["skating_cm_s"] == pytest.approx(
        100.0
    )  # heels slide at 1 m/s in contact
    assert feet["ground_truth"]["contact_fraction"] == pytest.approx(1.0)


def test_min_mean_and_trajectory_of_offset_samples() -> None:
    world = walking_line(40, speed=0.0)
    truth = world[6:26]
    offsets = np.array([0.02, -0.04])  # samples 2 cm ahead and 4 cm behind along y
    samples = np.stack([truth + np.array([0.0, d, 0.0]) for d in offsets])
    summary = scores_of(samples, world)
    world_scores = summary["world"]["samples"]
    assert world_scores["ade_min_1s"] == pytest.approx(2.0) and world_scores[
        "fde_min_0.5s"
    ] == pytest.approx(2.0)
    assert world_scores["ade_mean_1s"] == pytest.approx(3.0)
    assert world_scores["ade_traj_1s"] == pytest.approx(1.0)  # the mean trajectory is 1 cm off
    assert summary["world"]["apd_cm"] == pytest.approx(6.0)
    assert summary["root_relative"]["samples"]["ade_min_1s"] == pytest.approx(0.0, abs=1e-9)
    assert summary["feet"]["samples"]["skating_cm_s"] == pytest.approx(0.0, abs=1e-9)


def test_baselines_and_apd_shapes() -> None:
    current, previous = np.ones((21, 3)), np.zeros((21, 3))
    futures = baseline_futures(current, previous, 3)
    np.testing.assert_allclose(futures["constant_velocity"][:, 0, 0], [2.0, 3.0, 4.0])
    np.testing.assert_allclose(futures["zero_velocity"], np.ones((3, 21, 3)))
    assert math.isnan(average_pairwise_distance(np.zeros((1, 3, 21, 3))))


def test_heading_of_a_pose() -> None:
    pose = np.zeros((21, 3))
    for left, right in (SKELETON.facing_hips, SKELETON.facing_shoulders):
        pose[left, :2], pose[right, :2] = (0.0, 0.1), (0.0, -0.1)  # left is +y: facing +x
    assert heading(pose, (SKELETON.facing_hips, SKELETON.facing_shoulders)) == pytest.approx(0.0)
    turned = pose.copy()
    turned[..., :2] = pose[..., :2] @ np.array([[0.0, 1.0], [-1.0, 0.0]])  # rotated by +90°
    assert heading(turned, (SKELETON.facing_hips, SKELETON.facing_shoulders)) == pytest.approx(
        math.pi / 2
    )
