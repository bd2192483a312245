"""The baselines as fillers of the streaming completer: hold-last, constant velocity, ridge (also
adapted to the performer).

They run inside the same :class:`~graph_motion_glow_ros.core.completion.StreamingCompleter` as the
flow (same root frame, ring buffer and body map), so that ``evaluate stream`` and ``evaluate bag``
compare only what fills the missing joints.
"""

from __future__ import annotations

import numpy as np

from graph_motion_glow_ros.core.baselines import RidgeCompletion
from graph_motion_glow_ros.core.fillers import History
from graph_motion_glow_ros.core.performer_expert import LearnsPerformer, PerformerExpert


class HoldLastFiller:
    """Missing joints keep their last root-local position (the mean pose before any is seen)."""

    def __init__(self, mean_pose: np.ndarray) -> None:
        self.mean_pose = np.asarray(mean_pose, dtype=np.float64)

    def reset(self) -> None:
        pass

    def observe_performer(self, observed: np.ndarray, mask: np.ndarray) -> None:
        pass  # a baseline learns nothing from the performer

    def forget_performer(self) -> None:
        pass

    def performer_diagnostics(self) -> dict[str, object]:
        return {}

    def _previous(self, history: History) -> np.ndarray:
        return history.poses[-1] if history.poses else self.mean_pose

    def complete(
        self, history: History, observed: np.ndarray, mask: np.ndarray, control: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        return np.where(mask[:, None], observed, self._previous(history)), np.zeros(len(mask))

    def futures(
        self, history: History, control: np.ndarray, count: int, horizon: int
    ) -> np.ndarray:
        return np.broadcast_to(
            self._previous(history), (count, horizon, *self.mean_pose.shape)
        ).copy()


class ConstantVelocityFiller(HoldLastFiller):
    """Missing joints continue their last root-local velocity (from the last two frames)."""

    def _velocity(self, history: History) -> np.ndarray:
        if len(history.poses) < 2:
            return np.zeros_like(self.mean_pose)
        return history.poses[-1] - history.poses[-2]

    def complete(
        self, history: History, observed: np.ndarray, mask: np.ndarray, control: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        guess = self._previous(history) + self._velocity(history)
        return np.where(mask[:, None], observed, guess), np.zeros(len(mask))

    def futures(
        self, history: History, control: np.ndarray, count: int, horizon: int
    ) -> np.ndarray:
        steps = np.arange(1, horizon + 1)[:, None, None]
        path = self._previous(history)[None] + steps * self._velocity(history)[None]
        return np.broadcast_to(path, (count, *path.shape)).copy()


class LinearFiller(HoldLastFiller):
    """Per-frame ridge regression of the missing joints from the observed joints of the same
    frame."""

    def __init__(self, ridge: RidgeCompletion, mean_pose: np.ndarray) -> None:
        super().__init__(mean_pose)
        self.linear: RidgeCompletion | PerformerExpert = ridge  # its completion of a frame

    def complete(
        self, history: History, observed: np.ndarray, mask: np.ndarray, control: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        if mask.all():
            return observed.copy(), np.zeros(len(mask))
        if not mask.any():
            return super().complete(history, observed, mask, control)
        predicted = self.linear.conditional(observed, mask)[0]
        return np.where(mask[:, None], observed, predicted), np.zeros(len(mask))


class AdaptedLinearFiller(LearnsPerformer, LinearFiller):
    """:class:`LinearFiller` whose ridge is adapted online to the performer's whole ticks as the
    completer's linear expert is (``core.performer_expert.PerformerExpert``): the baseline a
    reviewer tries against that expert."""

    def __init__(
        self, ridge: RidgeCompletion, mean_pose: np.ndarray, prior_frames: float, update: int
    ) -> None:
        super().__init__(ridge, mean_pose)
        self.linear = PerformerExpert(ridge, prior_frames, update)
