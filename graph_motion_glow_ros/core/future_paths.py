"""Where sampled futures go in the world: the root path of the control they hold, and their feet.

A future is a sequence of poses in its own root frames (the flow's output). It is placed on the
root path dead-reckoned from one held control: the ``cmd_vel`` as given, or without one the mean
of the root's recent motion (:class:`RecentMotion`); its standing heels are then held where they
stood (core.foot_lock).
"""

from __future__ import annotations

from collections import deque

import numpy as np

from graph_motion_glow_ros.core.foot_lock import FootLockConfig, legs_of, lock_feet
from graph_motion_glow_ros.core.representation import integrate_controls, local_to_world
from graph_motion_glow_ros.core.skeleton import Skeleton


class RecentMotion:
    """The root's motion (3,) over the latest ``frames`` ticks. Their mean, its yaw rate times
    ``yaw_rate_factor``, is the control a future holds when none is given (a performer's facing
    wavers more than it keeps turning)."""

    def __init__(self, frames: int, yaw_rate_factor: float) -> None:
        self.motions: deque[np.ndarray] = deque(maxlen=max(1, frames))
        self.factors = np.array([1.0, 1.0, yaw_rate_factor])

    def append(self, motion: np.ndarray) -> None:
        self.motions.append(motion)

    def control(self) -> np.ndarray:
        """The held control (3,), once a motion has been appended."""
        return np.mean(self.motions, axis=0) * self.factors


def futures_to_world(
    local: np.ndarray, root: np.ndarray, control: np.ndarray, fps: float
) -> np.ndarray:
    """Futures ``(K, H, V, 3)`` in their own root frames -> world, the root dead-reckoned from
    ``root`` with ``control`` held."""
    horizon = local.shape[1] if local.ndim == 4 else 0
    roots = integrate_controls(np.repeat(control[None], horizon + 1, axis=0), fps, root)[1:]
    return local_to_world(local, np.broadcast_to(roots, (*local.shape[:2], 3)))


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
