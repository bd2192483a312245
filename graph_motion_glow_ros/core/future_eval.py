"""Scores of sampled futures as in human-motion prediction (docs/evaluation.md).

At every scored tick the K sampled futures ``(K, H, V, 3)`` (world metres) are compared with the
ground truth of the next H frames. Distances are mean per-joint Euclidean distances in cm, in two
coordinate systems: ``world`` and ``root_relative`` (every frame's joints minus its hips, world
axes: the pose without the path). Per horizon (0.5 s and 1 s):

- ``ade_min`` / ``fde_min``: best of the K samples (each minimised independently), averaged over
  ticks; ``ade_mean`` / ``fde_mean``: the average sample; ``ade_traj`` / ``fde_traj``: the mean
  trajectory (the node's ``~/future/mean``);
- ``zero_velocity`` (the true current pose held) and ``constant_velocity`` (every joint continues
  its true last step) baselines at the same ticks; ``apd_cm``: average pairwise distance of the
  samples.

Feet: the heels' horizontal speed (cm/s) while in contact (heel below the clip's contact height) —
foot skating: its mean, median and 90th percentile — and the paper's footstep statistics of every
sampled future, beside the ground truth's over the same windows.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from graph_motion_glow_ros.core.metrics import (
    CM_PER_METRE,
    footstep_statistics,
    horizontal_speeds,
)

HORIZONS_S = (0.5, 1.0)
CONTACT_MARGIN_M = (
    0.025  # a heel within this of its clip's low height (5th percentile) is in contact
)
COORDINATES = ("world", "root_relative")


def contact_height(world: np.ndarray, heels: Sequence[int]) -> float:
    """Contact height (m) of a clip's heels: their 5th-percentile height plus
    ``CONTACT_MARGIN_M``."""
    return float(np.percentile(world[:, list(heels), 2], 5) + CONTACT_MARGIN_M)


def root_relative(joints: np.ndarray, hips: int) -> np.ndarray:
    """Poses (..., V, 3) -> every joint minus the ``hips`` joint of its pose (world axes kept)."""
    return joints - joints[..., hips : hips + 1, :]


def _displacement_errors(
    prediction: np.ndarray, truth: np.ndarray, steps: int
) -> tuple[np.ndarray, np.ndarray]:
    """ADE and FDE (cm) over the first ``steps`` frames of predictions (..., H, V, 3) against (H,
    V, 3)."""
    errors = CM_PER_METRE * np.linalg.norm(prediction[..., :steps, :, :] - truth[:steps], axis=-1)
    return errors.mean(axis=(-1, -2)), errors[..., steps - 1, :].mean(axis=-1)


def average_pairwise_distance(samples: np.ndarray) -> float:
    """APD (cm): mean per-joint distance between two different samples of (K, H, V, 3), over
    pairs."""
    count = len(samples)
    if count < 2:
        return math.nan
    first, second = np.triu_indices(count, k=1)
    return float(CM_PER_METRE * np.linalg.norm(samples[first] - samples[second], axis=-1).mean())


def baseline_futures(
    current: np.ndarray, previous: np.ndarray, horizon: int
) -> dict[str, np.ndarray]:
    """Zero-velocity and constant-velocity futures (H, V, 3) from the true current and previous
    pose."""
    steps = np.arange(1, horizon + 1, dtype=np.float64)[:, None, None]
    return {
        "zero_velocity": np.broadcast_to(current, (horizon, *current.shape)),
        "constant_velocity": current + steps * (current - previous),
    }


class FutureScores:
    """Accumulates the future scores of many ticks; :meth:`summary` pools them (means over
    ticks)."""

    def __init__(
        self, fps: float, hips: int, heels: Sequence[int], horizons_s: Sequence[float] = HORIZONS_S
    ) -> None:
        self.fps = fps
        self.hips = hips
        self.heels = list(heels)
        self.horizons_s = tuple(horizons_s)
        self._values: dict[str, list[float]] = {}
        self._feet: dict[str, list[np.ndarray]] = {"samples": [], "ground_truth": []}
        self._contact: dict[str, list[np.ndarray]] = {"samples": [], "ground_truth": []}
        self.ticks = 0

    def _add(self, key: str, value: float) -> None:
        self._values.setdefault(key, []).append(float(value))

    def add(
        self,
        samples: np.ndarray,
        truth: np.ndarray,
        current: np.ndarray,
        previous: np.ndarray,
        contact_m: float,
    ) -> None:
        """samples (K, H, V, 3), truth (H, V, 3) of the next H frames, current / previous (V, 3)
        true poses of this tick and the one before, ``contact_m`` the clip's contact height; world
        metres."""
        horizon = truth.shape[0]
        baselines = baseline_futures(current, previous, horizon)
        for coordinates in COORDINATES:
            convert = (
                (lambda x: x)
                if coordinates == "world"
                else (lambda x: root_relative(x, self.hips))
            )
            sampled, target = convert(samples), convert(truth)
            self._add(f"{coordinates}/apd_cm", average_pairwise_distance(sampled))
            for seconds in self.horizons_s:
                steps = min(horizon, max(1, int(round(seconds * self.fps))))
                tag = f"{seconds:g}s"
                ade, fde = _displacement_errors(sampled, target, steps)
                for stat, reduce in (("min", np.min), ("mean", np.mean)):
                    self._add(f"{coordinates}/samples/ade_{stat}_{tag}", reduce(ade))
                    self._add(f"{coordinates}/samples/fde_{stat}_{tag}", reduce(fde))
                ade, fde = _displacement_errors(sampled.mean(axis=0), target, steps)
                self._add(f"{coordinates}/samples/ade_traj_{tag}", ade)
                self._add(f"{coordinates}/samples/fde_traj_{tag}", fde)
                for name, future in baselines.items():
                    ade, fde = _displacement_errors(convert(future), target, steps)
                    self._add(f"{coordinates}/{name}/ade_{tag}", ade)
                    self._add(f"{coordinates}/{name}/fde_{tag}", fde)
        for who, futures in (("samples", samples), ("ground_truth", truth[None])):
            for future in futures:
                heels = future[:, self.heels]
                self._feet[who].append(horizontal_speeds(heels, self.fps))
                self._contact[who].append(
                    (heels[1:, :, 2] < contact_m) & (heels[:-1, :, 2] < contact_m)
                )
        self.ticks += 1

    def _feet_summary(self, who: str) -> dict[str, Any]:
        speeds, contact = self._feet[who], self._contact[who]
        in_contact = (
            np.concatenate([s[c] for s, c in zip(speeds, contact)]) if speeds else np.zeros(0)
        )
        result: dict[str, Any] = {
            "skating_cm_s": float(in_contact.mean()) if in_contact.size else math.nan,
            # the distribution: a still stance has a median near 0; touch-down and push-off (fast
            # heels below the contact height, in the ground truth too) fill the upper tail
            "skating_p50_cm_s": float(np.median(in_contact)) if in_contact.size else math.nan,
            "skating_p90_cm_s": float(np.percentile(in_contact, 90))
            if in_contact.size
            else math.nan,
            "contact_fraction": float(np.mean([c.mean() for c in contact]))
            if contact
            else math.nan,
        }
        try:
            stats = footstep_statistics(speeds, self.fps)
            stats.pop("curve")
            result.update(stats)
        except ValueError:  # no sequences, or no heel below any tolerance
            pass
        return result

    def summary(self) -> dict[str, Any]:
        """Nested means: ``{coordinates: {"samples" | "zero_velocity" | "constant_velocity": {stat:
        cm},
        "apd_cm": cm}, "feet": {"samples" | "ground_truth": {...}}, "ticks": n}``."""
        result: dict[str, Any] = {"ticks": self.ticks}
        for key, values in self._values.items():
            *path, stat = key.split("/")
            node = result
            for part in path:
                node = node.setdefault(part, {})
            node[stat] = float(np.mean(values))
        if self.ticks:
            result["feet"] = {who: self._feet_summary(who) for who in self._feet}
        return result


def heading(world: np.ndarray, pairs: Sequence[tuple[int, int]]) -> float:
    """Facing yaw (rad) of one world pose (V, 3) from the mean unit across-vector of ``pairs``
    (left, right joints), facing = across × z_up."""
    across = np.zeros(2)
    for left, right in pairs:
        vector = world[left, :2] - world[right, :2]
        across += vector / max(float(np.linalg.norm(vector)), 1e-9)
    return math.atan2(-across[0], across[1])
