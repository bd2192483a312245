"""Where sampled futures go in the world: the root path of the control they hold, and their feet.

A future is a sequence of poses in its own root frames (the flow's output). It is placed on the
root path dead-reckoned from one held control: the ``cmd_vel`` as given, or without one the
control learned from the pose (core.future_control) or the mean of the root's recent motion
(:class:`RecentMotion`), each future with its own deviation from it where
:class:`ControlSpread` asks for one; its standing heels are then held where they
stood (core.foot_lock).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence

import numpy as np

from graph_motion_glow_ros.core.body import IDENTITY_BODY, BodyMap, IdentityBodyMap
from graph_motion_glow_ros.core.foot_lock import FootLockConfig, legs_of, lock_feet
from graph_motion_glow_ros.core.future_control import POSE_LAG, LearnedControl, control_features
from graph_motion_glow_ros.core.representation import integrate_controls, local_to_world
from graph_motion_glow_ros.core.skeleton import Skeleton


class RecentMotion:
    """The root's motion (3,) over the latest ``frames`` ticks, and the control a future holds
    when none is given: with a ``learned`` control (the model file's), its prediction from the
    latest poses and this motion (core.future_control); without one, before the ring buffer
    has the poses it needs, or where the poses lie outside what it was fitted on, the mean
    motion with its yaw rate times ``yaw_rate_factor`` (a performer's facing wavers more than
    it keeps turning)."""

    def __init__(
        self, frames: int, yaw_rate_factor: float, learned: LearnedControl | None = None
    ) -> None:
        self.frames, self.learned = max(1, frames), learned
        self.motions: deque[np.ndarray] = deque(
            maxlen=max(self.frames, learned.past_frames if learned else 0)
        )
        self.factors = np.array([1.0, 1.0, yaw_rate_factor])

    def append(self, motion: np.ndarray) -> None:
        self.motions.append(motion)

    def control(
        self, poses: Sequence[np.ndarray] = (), body: BodyMap | IdentityBodyMap = IDENTITY_BODY
    ) -> np.ndarray:
        """The held control (3,) of the performer, once a motion has been appended; ``poses``
        the ring buffer's (V, 3) root-local in the training body (the latest last), ``body``
        the performer's map."""
        motions = list(self.motions)
        mean_motion = np.mean(motions[-self.frames :], axis=0) * self.factors
        if self.learned is None or len(poses) <= POSE_LAG:
            return mean_motion
        past = np.mean(motions[-self.learned.past_frames :], axis=0)
        features = control_features(
            poses[-1],
            poses[-1 - POSE_LAG],
            body.control_to_canonical(motions[-1]),
            body.control_to_canonical(past),
        )
        if not self.learned.covers(features):  # a ghost or swapped marker, most likely
            return mean_motion
        return body.control_to_performer(self.learned.predict(features))


class ControlSpread:
    """Each future's own held control: the tick's control plus a deviation drawn per future and
    tick, N(0, diag(``spread``²)) in the training body (forward, sideways m/s, yaw rad/s); with
    ``antithetic`` future k + K/2 takes the negated deviation of future k, so that the futures'
    controls average to the tick's. A performer follows a command, or keeps a motion, only so
    far: the spread puts that uncertainty into the futures' root paths. All zero: every future
    holds the tick's control and nothing is drawn."""

    def __init__(self, spread: Sequence[float], antithetic: bool, seed: int) -> None:
        self.spread = np.asarray(spread, dtype=np.float64).reshape(3)
        self.antithetic = antithetic
        self.generator = np.random.default_rng(seed)

    def deviations(self, count: int) -> np.ndarray:
        """``count`` futures' deviations (K, 3) from the held control, training body."""
        if not self.spread.any() or count <= 0:
            return np.zeros((max(count, 0), 3))
        deviations = self.generator.standard_normal((count, 3)) * self.spread
        if self.antithetic:
            half = count // 2
            deviations[half : 2 * half] = -deviations[:half]
        return deviations


def futures_to_world(
    local: np.ndarray, root: np.ndarray, controls: np.ndarray, fps: float
) -> np.ndarray:
    """Futures ``(K, H, V, 3)`` in their own root frames -> world, each root dead-reckoned from
    ``root`` with its control of ``controls`` (K, 3) held (one (3,): the same for every future)."""
    count, horizon = local.shape[:2]
    held = np.broadcast_to(np.asarray(controls, dtype=np.float64)[..., None, :], (count, 1, 3))
    roots = integrate_controls(np.repeat(held, horizon + 1, axis=1), fps, root)[:, 1:]
    return local_to_world(local, roots)


def held_feet(
    futures: np.ndarray,
    current: np.ndarray,
    skeleton: Skeleton,
    fps: float,
    lock: FootLockConfig | None,
) -> np.ndarray:
    """World futures (K, H, V, 3) after the pose ``current`` (V, 3) with their standing heels held
    where they stood (core.foot_lock) with the settings ``lock``; None: as they are."""
    if lock is None:
        return futures
    return lock_feet(futures, current, legs_of(skeleton), fps, lock)
