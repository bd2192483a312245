"""The turn test (core/turn_eval.py) on a real straight walk: a held pose carried along the
commanded path turns exactly by the command; the bundled model's mean future turns by it within
25 %."""

from __future__ import annotations

import numpy as np
import pytest

from graph_motion_glow_ros.core.baseline_fillers import HoldLastFiller
from graph_motion_glow_ros.core.completion import CompletionConfig, StreamingCompleter
from graph_motion_glow_ros.core.representation import Clip, wrap_angle
from graph_motion_glow_ros.core.skeleton import Skeleton
from graph_motion_glow_ros.core.turn_eval import turn_section

SKELETON = Skeleton.load("bandai21")


@pytest.fixture(scope="module")
def straight_walk(shared_data) -> Clip:
    """The first 4 s of a straight walk."""
    from graph_motion_glow_ros.core.clips import convert_bvh_file
    from graph_motion_glow_ros.core.stream_eval import first_frames

    clip = convert_bvh_file(shared_data / "dataset-2" / "dataset-2_walk_active_001.bvh", SKELETON)
    return first_frames(clip, 80)


def test_wrapped_angles() -> None:
    assert wrap_angle(3 * np.pi / 2) == pytest.approx(-np.pi / 2)
    assert wrap_angle(-0.25) == pytest.approx(-0.25)


def test_a_held_pose_on_the_commanded_path_turns_exactly(straight_walk) -> None:
    mean_pose = straight_walk.joints[0]
    holding = StreamingCompleter(
        SKELETON, 20.0, HoldLastFiller(mean_pose), CompletionConfig(num_futures=2, foot_lock=False)
    )
    section = turn_section({"hold_last": holding}, [straight_walk], [0.5], SKELETON)
    for rate in ("-0.5", "+0.5"):
        summary = section["hold_last"][rate]
        assert summary["ticks"] == 3  # ticks 10, 30, 50 (the horizon must fit in the 80 frames)
        assert summary["turn_ratio_mean"] == pytest.approx(1.0, abs=1e-6)
        assert summary["body_rad_mean"] == pytest.approx(0.0, abs=1e-6)


@pytest.mark.usefixtures("single_torch_thread")
def test_a_yaw_rate_step_turns_the_bundled_models_mean_future(straight_walk) -> None:
    """cmd_vel yaw rate ±0.5 rad/s on a straight walk: after 1 s the mean future's facing has
    turned by the integrated 0.5 rad (within 25 %) relative to the future under a zero yaw
    rate, at every tested tick."""
    model = StreamingCompleter.from_checkpoint(None, CompletionConfig(seed=0), device="cpu")
    section = turn_section({"model": model}, [straight_walk], [0.5], SKELETON)
    print("turn test of the bundled model:", section)
    for rate in ("-0.5", "+0.5"):
        assert section["model"][rate]["within_25pct_fraction"] == 1.0, section
