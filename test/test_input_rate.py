"""Completion at the capture rate offline (core/input_rate.py): resampling, every frame completed
against the latest tick, and its accuracy against the model-rate figures on real clips."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from model_fixtures import count_frame_batches

from graph_motion_glow_ros.core.baseline_fillers import LinearFiller
from graph_motion_glow_ros.core.baselines import RidgeCompletion
from graph_motion_glow_ros.core.completion import CompletionConfig, StreamingCompleter
from graph_motion_glow_ros.core.input_rate import resample, stream_at_input_rate
from graph_motion_glow_ros.core.representation import Clip, to_world
from graph_motion_glow_ros.core.skeleton import Skeleton
from graph_motion_glow_ros.core.stream_eval import stream_clip

RIGHT_ARM = (18, 19, 20)  # UpperArm_R, LowerArm_R, Hand_R of bandai21


def test_resample_interpolates_positions_and_takes_the_nearest_frames_occlusion() -> None:
    world = np.arange(4, dtype=float)[:, None, None] * np.ones((4, 2, 3))
    mask = np.array([[True, True], [True, False], [False, False], [True, True]])
    controls = np.arange(12, dtype=float).reshape(4, 3)
    clip = resample(world, mask, controls, fps=20.0, rate_hz=100.0)
    assert len(clip.world) == 16 and clip.rate_hz == 100.0  # 0.15 s at 100 Hz
    np.testing.assert_array_equal(clip.stamps_ns, np.arange(16) * 10_000_000)
    np.testing.assert_allclose(clip.world[:, 0, 0], np.arange(16) / 5.0)
    nearest = np.floor(np.arange(16) / 5.0 + 0.5).astype(int)
    np.testing.assert_array_equal(clip.mask, mask[nearest])
    np.testing.assert_array_equal(clip.controls, controls[nearest])
    assert resample(world, mask, None, 20.0, 100.0).controls is None


def _linear_completer(clips: list[Clip], skeleton: Skeleton) -> StreamingCompleter:
    frames = np.concatenate([c.joints for c in clips]).astype(np.float64)
    ridge = RidgeCompletion.fit(frames, {"RA": RIGHT_ARM}, alpha=1e-2)
    return StreamingCompleter(
        skeleton, 20.0, LinearFiller(ridge, frames.mean(axis=0)), CompletionConfig(num_futures=0)
    )


def test_every_input_frame_is_completed_about_as_well_as_at_the_model_rate(
    bandai_sample_clips: list[Clip], bandai21: Skeleton
) -> None:
    """The right arm occluded on a held-out walk at 200 Hz: every frame completed, observed joints
    passed through, and the filled error within 10 % of the same completer's at 20 fps."""
    held_out = next(c for c in bandai_sample_clips if c.label == "walk")
    completer = _linear_completer([c for c in bandai_sample_clips if c is not held_out], bandai21)
    world = to_world(held_out)
    mask = np.ones(world.shape[:2], dtype=bool)
    mask[:, list(RIGHT_ARM)] = False
    fast = resample(world, mask, held_out.controls.astype(float), held_out.fps, 200.0)
    completed, uncertainty = stream_at_input_rate(completer, fast)
    assert completed.shape == fast.world.shape and np.isfinite(completed).all()
    np.testing.assert_allclose(completed[fast.mask], fast.world[fast.mask], atol=1e-9)
    assert (uncertainty[fast.mask] == 0).all()
    missing = ~fast.mask
    error_fast = np.linalg.norm(completed - fast.world, axis=-1)[100:][missing[100:]].mean()
    run = stream_clip(completer, world, mask, held_out.controls.astype(float))
    error_tick = np.linalg.norm(run.completed - world, axis=-1)[10:][~mask[10:]].mean()
    assert error_fast == pytest.approx(error_tick, rel=0.1)


def test_the_flow_completes_the_frames_of_a_tick_period_in_one_call(
    tiny_checkpoint: Path, fixture_clips: list[Clip]
) -> None:
    completer = StreamingCompleter.from_checkpoint(
        tiny_checkpoint,
        CompletionConfig(num_candidates=2, num_futures=0, frame_fill="flow"),
        device="cpu",
    )
    world = to_world(fixture_clips[0])[:12]
    mask = np.ones(world.shape[:2], dtype=bool)
    mask[:, [18, 19, 20]] = False
    batches = count_frame_batches(completer.filler)
    clip = resample(world, mask, None, 20.0, 100.0)
    completed, _ = stream_at_input_rate(completer, clip)
    assert np.isfinite(completed).all() and sum(batches) == len(clip.world) == 56
    assert batches == [5] * 11 + [1]  # five 100 Hz frames per tick period, the last one alone
    assert len(completer.history.poses) == 10  # the ticks advanced it, one per period
