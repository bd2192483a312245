"""Foot contact of sampled futures (core/foot_lock.py): standing heels held, bones kept, swinging
feet and the pose the futures start from left alone; and on a real walk, futures of the bundled
model that skate less with the lock than without."""

from __future__ import annotations

import numpy as np
import pytest

from graph_motion_glow_ros.core.foot_lock import (
    FootLockConfig,
    legs_of,
    lock_feet,
    place_leg,
)
from graph_motion_glow_ros.core.skeleton import Skeleton

FPS = 20.0
SKELETON = Skeleton.load("bandai21")
LEGS = legs_of(SKELETON)


def standing_pose() -> np.ndarray:
    """(V, 3) a standing pose with bent knees, heels at z = 0.08 m."""
    rng = np.random.default_rng(3)
    pose = rng.normal(scale=0.2, size=(SKELETON.num_joints, 3))
    pose[:, 2] = np.abs(pose[:, 2]) + 0.9
    for side, (hip, knee, heel, toe) in enumerate(((1, 2, 3, 4), (5, 6, 7, 8))):
        y = 0.1 if side == 0 else -0.1
        pose[hip] = (0.0, y, 0.9)
        pose[knee] = (0.15, y, 0.5)
        pose[heel] = (0.0, y, 0.08)
        pose[toe] = (0.15, y, 0.02)
    return pose


def bone_lengths(poses: np.ndarray) -> np.ndarray:
    return np.stack(
        [np.linalg.norm(poses[..., j, :] - poses[..., p, :], axis=-1) for j, p in SKELETON.bones],
        axis=-1,
    )


def sliding_futures(count: int = 3, horizon: int = 10, speed: float = 1.0) -> np.ndarray:
    """(K, H, V, 3): the standing pose carried forward rigidly at ``speed`` m/s (feet slide)."""
    pose = standing_pose()
    steps = np.arange(1, horizon + 1)[:, None, None] / FPS * np.array([speed, 0.0, 0.0])
    return np.broadcast_to(pose[None] + steps, (count, horizon, *pose.shape)).copy()


def test_legs_of_the_model_skeleton() -> None:
    assert [(leg.hip, leg.knee, leg.heel, leg.toes) for leg in LEGS] == [
        (1, 2, 3, (4,)),
        (5, 6, 7, (8,)),
    ]


def test_sliding_standing_heels_are_held_and_bones_keep_their_lengths() -> None:
    futures = sliding_futures()
    locked = lock_feet(futures, standing_pose(), LEGS, FPS)
    heels = [leg.heel for leg in LEGS]
    # 10 frames at 1 m/s carry the hips 0.5 m; the first 4 (0.2 m) are within a leg's reach
    start = standing_pose()[heels, :2]
    held = np.linalg.norm(locked[:, :4][:, :, heels, :2] - start, axis=-1)
    assert held.max() < 1e-9
    np.testing.assert_allclose(bone_lengths(locked), bone_lengths(futures), atol=1e-9)
    # within reach the heels keep their heights; the hips and all above the legs are untouched
    np.testing.assert_allclose(locked[:, :4, heels, 2], futures[:, :4, heels, 2], atol=1e-12)
    leg_joints = {j for leg in LEGS for j in (leg.knee, leg.heel, *leg.toes)}
    others = [j for j in range(SKELETON.num_joints) if j not in leg_joints]
    np.testing.assert_array_equal(locked[:, :, others], futures[:, :, others])
    assert np.isfinite(locked).all()


def test_out_of_reach_the_leg_is_straight_and_nothing_is_nan() -> None:
    futures = sliding_futures(horizon=20, speed=3.0)  # 1 m ahead: beyond the leg's reach
    locked = lock_feet(futures, standing_pose(), LEGS, FPS, FootLockConfig(max_speed_m_s=10.0))
    assert np.isfinite(locked).all()
    np.testing.assert_allclose(bone_lengths(locked), bone_lengths(futures), atol=1e-9)
    leg = LEGS[0]
    thigh_shin = bone_lengths(futures[0, -1])[[leg.knee - 1, leg.heel - 1]].sum()
    reach = np.linalg.norm(locked[0, -1, leg.heel] - locked[0, -1, leg.hip])
    assert reach == pytest.approx(thigh_shin, abs=1e-5)


def test_raised_and_fast_heels_are_not_held() -> None:
    futures = sliding_futures()
    raised = futures.copy()
    raised[:, :, [3, 4], 2] += 0.2  # the left foot in the air: only the right heel stands
    locked = lock_feet(raised, standing_pose(), LEGS, FPS)
    np.testing.assert_array_equal(locked[:, :, [2, 3, 4]], raised[:, :, [2, 3, 4]])
    assert not np.array_equal(locked[:, :, 7], raised[:, :, 7])
    fast = sliding_futures(speed=3.0)  # faster than max_speed_m_s: a slide, not a stance
    np.testing.assert_array_equal(lock_feet(fast, standing_pose(), LEGS, FPS), fast)


def test_a_released_heel_returns_to_the_sample_gradually() -> None:
    futures = sliding_futures(count=1, horizon=12)
    futures[:, 6:, [3, 4], 2] += 0.2  # the left foot lifts after 6 frames
    locked = lock_feet(futures, standing_pose(), LEGS, FPS, FootLockConfig(release=0.5))
    offsets = np.linalg.norm(locked[0, :, 3, :2] - futures[0, :, 3, :2], axis=-1)
    assert offsets[5] > 0.2  # held 0.3 m behind the sample at the last standing frame
    np.testing.assert_allclose(offsets[6:9], offsets[5] * 0.5 ** np.arange(1, 4), rtol=1e-9)


def test_place_leg_reaches_a_target_within_reach_exactly() -> None:
    hip, knee, heel = (np.array([[0.0, 0, 0.9]]), np.array([[0.05, 0, 0.5]]), np.zeros((1, 3)))
    target = np.array([[0.2, 0.05, 0.15]])
    new_knee, new_heel = place_leg(hip, knee, heel, target)
    np.testing.assert_allclose(new_heel, target, atol=1e-12)
    assert np.linalg.norm(new_knee - hip) == pytest.approx(np.linalg.norm(knee - hip))
    assert np.linalg.norm(new_heel - new_knee) == pytest.approx(np.linalg.norm(heel - knee))
    assert new_knee[0, 0] > 0.0  # bends forward, like the input knee


@pytest.mark.usefixtures("single_torch_thread")
def test_the_bundled_models_futures_skate_less_with_the_lock(shared_data) -> None:
    """A walk: the futures' heels in contact (FutureScores' measure) move at most 0.65 as fast
    with the lock, the min-of-K world error no more than 5 % higher."""
    from graph_motion_glow_ros.core.clips import convert_bvh_file
    from graph_motion_glow_ros.core.completion import CompletionConfig, StreamingCompleter
    from graph_motion_glow_ros.core.future_eval import FutureScores, contact_height
    from graph_motion_glow_ros.core.representation import to_world

    clip = convert_bvh_file(shared_data / "dataset-2" / "dataset-2_walk_active_001.bvh", SKELETON)
    world, controls = to_world(clip), clip.controls.astype(np.float64)
    observed = np.ones(SKELETON.num_joints, dtype=bool)
    contact = contact_height(world, SKELETON.heels)
    summaries = {}
    for lock in (False, True):
        completer = StreamingCompleter.from_checkpoint(
            None, CompletionConfig(seed=0, foot_lock=lock), device="cpu"
        )
        scores = FutureScores(FPS, SKELETON.hips, SKELETON.heels)
        for t in range(len(world) - 21):
            futures = 8 if t >= 10 and t % 5 == 0 else 0
            result = completer.tick(world[t], observed, controls[t], num_futures=futures)
            if futures:
                scores.add(result.futures, world[t + 1 : t + 21], world[t], world[t - 1], contact)
        summaries[lock] = scores.summary()
    skating = {lock: s["feet"]["samples"]["skating_cm_s"] for lock, s in summaries.items()}
    error = {lock: s["world"]["samples"]["ade_min_1s"] for lock, s in summaries.items()}
    print("skating cm/s (without, with the lock):", skating, "min-of-8 ADE cm:", error)
    assert skating[True] <= 0.65 * skating[False]  # 0.54 measured
    assert error[True] <= 1.05 * error[False]
