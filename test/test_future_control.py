"""The control that futures without cmd_vel hold, learned from the pose (core.future_control)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest_data import BANDAI_DATA

from graph_motion_glow_ros.core.clips import convert_bvh_file, find_bvh_files
from graph_motion_glow_ros.core.future_control import (
    POSE_LAG,
    FutureControlConfig,
    LearnedControl,
    control_features,
    fit_future_control,
    stored_future_control,
    training_frames,
)
from graph_motion_glow_ros.core.future_paths import RecentMotion
from graph_motion_glow_ros.core.representation import (
    Clip,
    content_label,
    integrate_controls,
    mirror,
)
from graph_motion_glow_ros.core.skeleton import Skeleton

CONFIG = FutureControlConfig()


def _root_errors_cm(held: np.ndarray, clips, config: FutureControlConfig) -> float:
    """Mean distance (cm) between the root dead-reckoned with each frame's held control (N, 3)
    for ``horizon_frames`` and the clip's root that far on, over the frames of training_frames."""
    errors, row = [], 0
    for clip in clips:
        for t in range(config.past_frames, len(clip.joints) - config.horizon_frames):
            path = np.repeat(held[row][None], config.horizon_frames + 1, axis=0)
            reached = integrate_controls(path, 20.0, clip.root[t])[-1]
            errors.append(np.linalg.norm(reached[:2] - clip.root[t + config.horizon_frames, :2]))
            row += 1
    assert row == len(held)
    return 100 * float(np.mean(errors))


@pytest.fixture(scope="module")
def ten_takes(bandai21: Skeleton) -> dict[str, list[Clip]]:
    """The first ten locomotion files of every content label (about 90 clips), by label."""
    if not BANDAI_DATA.is_dir():
        pytest.skip(f"shared mocap data not found at {BANDAI_DATA}")
    chosen: dict[str, list[Path]] = {}
    for path in find_bvh_files(BANDAI_DATA):
        takes = chosen.setdefault(content_label(path.name), [])
        if len(takes) < 10:
            takes.append(path)
    return {
        label: [convert_bvh_file(p, bandai21) for p in paths] for label, paths in chosen.items()
    }


def test_the_learned_control_beats_the_recent_motion_on_other_takes(ten_takes, bandai21) -> None:
    """Fitted on the third to tenth files of every content label, the learned control puts the
    root one second on nearer the performer's, on the first two files (other styles), than the
    mean motion of the latest second with a quarter of its yaw rate (what futures held before)
    and than none."""
    fitted_on = [clip for takes in ten_takes.values() for clip in takes[2:]]
    held_out = [clip for takes in ten_takes.values() for clip in takes[:2]]
    fitted = fit_future_control(fitted_on, bandai21, CONFIG)
    features, _ = training_frames(held_out, bandai21, replace(CONFIG, mirrored=False))
    learned = _root_errors_cm(fitted.predict(features), held_out, CONFIG)
    recent = _root_errors_cm(features[:, -3:] * [1.0, 1.0, 0.25], held_out, CONFIG)
    none = _root_errors_cm(np.zeros((len(features), 3)), held_out, CONFIG)
    assert learned < 0.9 * recent < none, (learned, recent, none)


def test_a_mirrored_fit_predicts_the_mirrored_control(bandai_sample_clips, bandai21) -> None:
    """With ``mirrored`` the regression is symmetric: a mirrored clip's controls are predicted
    as the clip's mirrored (forward kept, left and yaw rate negated)."""
    clips = bandai_sample_clips[:6]
    fitted = fit_future_control(clips, bandai21, CONFIG)
    plain = replace(CONFIG, mirrored=False)
    features, _ = training_frames(clips, bandai21, plain)
    mirrored, _ = training_frames([mirror(c, bandai21) for c in clips], bandai21, plain)
    expected = fitted.predict(features) * [1.0, -1.0, -1.0]
    assert np.abs(fitted.predict(mirrored) - expected).max() < 1e-3


def test_the_model_file_entry_round_trips_and_is_checked(bandai_sample_clips, bandai21) -> None:
    fitted = fit_future_control(bandai_sample_clips[:4], bandai21, replace(CONFIG, mirrored=False))
    stored = fitted.to_dict()
    again = stored_future_control({"future_control": stored}, wanted=True)
    assert isinstance(again, LearnedControl) and again.past_frames == CONFIG.past_frames
    features, _ = training_frames(
        bandai_sample_clips[4:5], bandai21, replace(CONFIG, mirrored=False)
    )
    assert np.allclose(again.predict(features), fitted.predict(features))
    assert stored_future_control({"future_control": stored}, wanted=False) is None
    assert stored_future_control({}, wanted=True) is None
    with pytest.raises(ValueError, match="future_control"):
        LearnedControl.from_dict(stored | {"weights": np.zeros((5, 3)).tolist()})
    with pytest.raises(ValueError, match="future_control"):
        LearnedControl.from_dict(stored | {"centre": [0.0, float("nan"), 0.0]})
    without = {key: value for key, value in stored.items() if key != "limit"}
    with pytest.raises(ValueError, match="missing limit"):
        LearnedControl.from_dict(without)
    with pytest.raises(ValueError, match="unknown keys"):
        FutureControlConfig.from_mapping({"horizon": 20})


def test_a_ghost_marker_cannot_send_the_control_out_of_the_training_range(
    bandai_sample_clips, bandai21
) -> None:
    """A pose with markers metres off (a ghost) would make the linear map predict a control far
    outside anything seen in training: the prediction stays within the training targets'
    magnitudes, and the recent motion holds the mean motion instead, as for training frames it
    holds the prediction."""
    config = replace(CONFIG, mirrored=False)
    fitted = fit_future_control(bandai_sample_clips[:4], bandai21, config)
    clip, t = bandai_sample_clips[0], 30  # a training frame
    recent = RecentMotion(config.past_frames, 0.25, fitted)
    for motion in clip.controls[t - config.past_frames + 1 : t + 1]:
        recent.append(motion)
    poses = [clip.joints[t - POSE_LAG], clip.joints[t - 1], clip.joints[t]]
    mean_motion = clip.controls[t - config.past_frames + 1 : t + 1].mean(axis=0) * [1, 1, 0.25]
    features = control_features(poses[-1], poses[0], clip.controls[t], mean_motion / [1, 1, 0.25])
    assert fitted.covers(features)
    assert np.allclose(recent.control(poses), fitted.predict(features))
    ghost = clip.joints[t].copy()
    ghost[:, 0] += 3.0  # every marker 3 m ahead of the root
    glitched = control_features(ghost, poses[0], clip.controls[t], mean_motion / [1, 1, 0.25])
    raw = fitted.unbounded(glitched)
    assert (np.abs(raw) > fitted.limit).any()  # what an unbounded map would hold
    assert (np.abs(fitted.predict(glitched)) <= fitted.limit).all()
    assert not fitted.covers(glitched)
    assert np.allclose(recent.control([*poses[:2], ghost]), mean_motion)
