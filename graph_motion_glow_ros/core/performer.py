"""Evaluation performers: a clip played by a body of another size and other proportions.

The training data has one skeleton. To score what a user with another body gets, ``evaluate
stream`` replays each clip as a *performer*: every position of the clip (root-local joints and the
root path) scaled by ``scale``, and optionally every segment's length multiplied by its own factor
in ``1 ± jitter`` (:func:`~graph_motion_glow_ros.core.body.random_body_factors`, the same factor
for a left segment and its mirror image, drawn per clip from a seed). The controls' linear
velocities scale with the root path; yaw rates do not change. The root path follows the uniform
scale only (a jittered leg does not change the stride). Bone lengths are scored against the
performer's own bones: the clip's bones times the performer's bone factors.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Sequence

import numpy as np
import torch

from graph_motion_glow_ros.core.body import random_body_factors, rescale_bones
from graph_motion_glow_ros.core.representation import Clip
from graph_motion_glow_ros.core.skeleton import Skeleton


@dataclass(frozen=True)
class Performer:
    """A body relative to the data's: uniform ``scale`` and per-segment ``jitter`` (0 = none)."""

    scale: float = 1.0
    jitter: float = 0.0

    @property
    def name(self) -> str:
        """``x1.15`` or ``x1.15~0.1`` (scale, then the jitter when there is one)."""
        return f"x{self.scale:g}" + (f"~{self.jitter:g}" if self.jitter else "")

    @property
    def is_canonical(self) -> bool:
        return self.scale == 1.0 and self.jitter == 0.0

    def bone_factors(self, skeleton: Skeleton, seed: int, clip_index: int) -> np.ndarray:
        """(V,) performer / data length of the bone ending at each joint (seeded per clip)."""
        if not self.jitter:
            return np.full(skeleton.num_joints, self.scale)
        state = np.random.SeedSequence([seed, clip_index]).generate_state(1)[0]
        generator = torch.Generator().manual_seed(int(state))
        _, factors = random_body_factors(
            (), skeleton, (self.scale, self.scale), self.jitter, generator
        )
        return factors.double().numpy()


def performers(scales: Sequence[float], jitter: float = 0.0) -> list[Performer]:
    """One uniformly scaled performer per scale, then (``jitter`` > 0) a jittered one per scale."""
    bodies = [Performer(float(s)) for s in scales]
    if jitter > 0:
        bodies += [Performer(float(s), float(jitter)) for s in scales]
    return bodies


def perform(clip: Clip, performer: Performer, factors: np.ndarray, skeleton: Skeleton) -> Clip:
    """``clip`` played by ``performer`` with bone ``factors`` (V,) from
    :meth:`Performer.bone_factors`.

    The canonical performer returns the clip itself (bit-identical figures).
    """
    if performer.is_canonical:
        return clip
    joints = clip.joints.astype(np.float64)
    if performer.jitter:
        joints = rescale_bones(joints, np.broadcast_to(factors, joints.shape[:2]), skeleton)
    else:
        joints = joints * performer.scale
    root = clip.root.astype(np.float64).copy()
    root[:, :2] *= performer.scale
    controls = clip.controls.astype(np.float64).copy()
    controls[:, :2] *= performer.scale
    return replace(
        clip, joints=joints.astype(np.float32), controls=controls.astype(np.float32), root=root
    )


def play(clips: Sequence[Clip], performer: Performer, skeleton: Skeleton, seed: int) -> list[Clip]:
    """Every clip of ``clips`` played by ``performer``, clip i with its bone factors of
    ``(seed, i)`` (:meth:`Performer.bone_factors`)."""
    return [
        perform(clip, performer, performer.bone_factors(skeleton, seed, i), skeleton)
        for i, clip in enumerate(clips)
    ]


def performer_bone_reference(
    reference: np.ndarray, factors: np.ndarray, skeleton: Skeleton
) -> np.ndarray:
    """(n_bones,) the performer's bone lengths: ``reference`` (n_bones, in ``skeleton.bones``
    order)
    times the factor of each bone's child joint."""
    return (
        np.asarray(reference, dtype=np.float64) * factors[[child for child, _ in skeleton.bones]]
    )
