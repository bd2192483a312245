"""What one completion gives: :class:`TickResult` (a tick's, or a frame's between ticks)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class TickResult:
    """Outputs of one tick; world frame, metres."""

    completed: np.ndarray  # (V, 3)
    observed: np.ndarray  # (V,) bool
    uncertainty: np.ndarray  # (V,) metres, 0 for observed joints
    futures: np.ndarray  # (K, H, V, 3)
    future_mean: np.ndarray  # (H, V, 3)
    predicted_only: bool
    inference_ms: float
    estimated_control: np.ndarray  # (3,) forward m/s, left m/s, yaw rad/s
    root: np.ndarray = field(default_factory=lambda: np.zeros(3))  # (x, y, yaw)
    local: np.ndarray | None = None  # (V, 3) completed pose in the root frame
