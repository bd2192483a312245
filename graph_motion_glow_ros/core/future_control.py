"""The control a future holds when no ``cmd_vel`` is given, learned from the pose (ROS-free).

A ridge regression fitted on the training split: from the root-local pose of the latest frame
(V, 3), its change over the two frames before and the root's motion (the frame's control and the
mean control of the latest ``past_frames``), to the mean control of the next ``horizon_frames``,
all in the training body. A performer's body says where they go next (a turning torso, a step
under way) better than their root's recent motion does: on val, the root one second on lands
7.5 cm from the performer's against 10.9 cm for the mean recent motion with a quarter of its yaw
rate, its heading 0.20 against 0.29 rad RMS (``docs/results/val_choices/learned_control/``).
The model file stores it as ``future_control`` (``train --export-from … --future-control``).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from graph_motion_glow_ros.core.config_files import reject_unknown_keys
from graph_motion_glow_ros.core.representation import Clip, mirror
from graph_motion_glow_ros.core.skeleton import Skeleton

POSE_LAG = 2  # frames between the pose and the pose its change is taken from


@dataclass(frozen=True)
class FutureControlConfig:
    """How the learned control is fitted (``config/future_control.yaml``)."""

    horizon_frames: int = 20  # the mean control of this many frames after the latest is the target
    past_frames: int = 20  # the mean control of the latest this many frames is a feature
    strength: float = 1e-3  # ridge strength on standardised features, times the frame count
    mirrored: bool = True  # mirrored copies of the training clips added (a symmetric regression)

    @classmethod
    def from_mapping(cls, values: dict[str, Any]) -> "FutureControlConfig":
        reject_unknown_keys(cls, values, "future control settings")
        return cls(**values)


def control_features(
    pose: np.ndarray, pose_before: np.ndarray, control: np.ndarray, past_mean: np.ndarray
) -> np.ndarray:
    """Features (..., 6V + 6): pose (..., V, 3) root-local, its change since ``pose_before``
    (POSE_LAG frames earlier), the frame's control (..., 3) and the latest mean (..., 3)."""
    lead = pose.shape[:-2]
    return np.concatenate(
        [pose.reshape(*lead, -1), (pose - pose_before).reshape(*lead, -1), control, past_mean],
        axis=-1,
    )


@dataclass(frozen=True)
class LearnedControl:
    """The fitted regression: standardised features @ weights + centre = the held control (3,),
    bounded by the training targets' largest magnitudes. :meth:`covers` says whether features
    lie in the range of training (a ghost or swapped marker in the pose most often does not:
    the caller then holds something else)."""

    mean: np.ndarray  # (F,) feature means
    scale: np.ndarray  # (F,) feature standard deviations
    weights: np.ndarray  # (F, 3)
    centre: np.ndarray  # (3,) the targets' mean
    low: np.ndarray  # (F,) the smallest value of each feature in training
    high: np.ndarray  # (F,) the largest
    limit: np.ndarray  # (3,) the largest magnitude of each target in training
    past_frames: int
    horizon_frames: int

    def unbounded(self, features: np.ndarray) -> np.ndarray:
        """(..., F) features → (..., 3) the regression's output before its bound."""
        return ((features - self.mean) / self.scale) @ self.weights + self.centre

    def predict(self, features: np.ndarray) -> np.ndarray:
        """(..., F) features → (..., 3) forward, left m/s and yaw rad/s (training body)."""
        return np.clip(self.unbounded(features), -self.limit, self.limit)

    def covers(self, features: np.ndarray) -> bool:
        """Whether every feature (F,) lies within its range in training (on val and test
        frames 99.96 % do)."""
        return bool(np.all((features >= self.low) & (features <= self.high)))

    def to_dict(self) -> dict[str, Any]:
        return {key: np.asarray(value).tolist() for key, value in asdict(self).items()}

    @classmethod
    def from_dict(cls, stored: dict[str, Any]) -> "LearnedControl":
        """The model file's entry; ValueError when it lacks a part or its shapes do not fit."""
        names = {"mean": 1, "scale": 1, "low": 1, "high": 1, "weights": 3, "centre": 0, "limit": 0}
        missing = sorted(set(names) - set(stored))
        if missing:
            raise ValueError(f"future_control: missing {', '.join(missing)}")
        arrays = {k: np.asarray(stored[k], dtype=np.float64) for k in names}
        count = arrays["mean"].shape[0]
        for key, columns in names.items():
            wanted = (3,) if columns == 0 else (count,) if columns == 1 else (count, 3)
            if arrays[key].shape != wanted or not np.isfinite(arrays[key]).all():
                raise ValueError(f"future_control: {key} is not {wanted} finite numbers")
        return cls(
            **arrays,
            past_frames=int(stored["past_frames"]),
            horizon_frames=int(stored["horizon_frames"]),
        )


def training_frames(
    clips: Iterable[Clip], skeleton: Skeleton, config: FutureControlConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Features (N, F) and targets (N, 3) of every frame with ``past_frames`` before it and
    ``horizon_frames`` after it (mirrored copies added with ``mirrored``)."""
    clips = list(clips)
    if config.mirrored:
        clips += [mirror(clip, skeleton) for clip in clips]
    past, ahead = config.past_frames, config.horizon_frames
    features, targets = [], []
    for clip in clips:
        t = np.arange(max(past, POSE_LAG), len(clip.joints) - ahead)
        if not len(t):
            continue
        controls = clip.controls
        latest = np.mean([controls[t - k] for k in range(past)], axis=0)
        targets.append(np.mean([controls[t + k] for k in range(1, ahead + 1)], axis=0))
        features.append(
            control_features(clip.joints[t], clip.joints[t - POSE_LAG], controls[t], latest)
        )
    if not features:
        raise ValueError("future control: no clip is long enough to fit on")
    return np.concatenate(features), np.concatenate(targets)


def fit_future_control(
    clips: Iterable[Clip], skeleton: Skeleton, config: FutureControlConfig
) -> LearnedControl:
    """The ridge regression of :func:`training_frames`' targets on its features."""
    features, targets = training_frames(clips, skeleton, config)
    mean, scale = features.mean(axis=0), features.std(axis=0) + 1e-6
    standard, centre = (features - mean) / scale, targets.mean(axis=0)
    gram = standard.T @ standard + config.strength * len(standard) * np.eye(standard.shape[1])
    weights = np.linalg.solve(gram, standard.T @ (targets - centre))
    low, high, limit = features.min(axis=0), features.max(axis=0), np.abs(targets).max(axis=0)
    return LearnedControl(
        mean, scale, weights, centre, low, high, limit, config.past_frames, config.horizon_frames
    )


def stored_future_control(payload: dict[str, Any], wanted: bool) -> LearnedControl | None:
    """The model file's learned control when ``wanted`` and present, else None."""
    stored = payload.get("future_control")
    return LearnedControl.from_dict(stored) if wanted and stored is not None else None
