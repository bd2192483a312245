"""The canonical clip representation (docs/data.md), shared by training and the live node.

World joints (T, V, 3) are metres in REP 103 axes (x forward, y left, z up, floor at z = 0).
The root frame of frame t is ``root[t] = (x, y, yaw)``: origin = the hips projected on the
floor, yaw = the causally smoothed facing direction. Yaw is continuous (unwrapped), so a
root path can be integrated and compared without wrapping. Root-local joints are the world
joints translated by -(x, y, 0) and rotated by -yaw about z.

``controls[t]`` = the root's motion from frame t-1 to t, expressed in frame t-1's root frame,
per second: (forward m/s, left m/s, yaw rate rad/s counter-clockwise) = Twist (linear.x,
linear.y, angular.z). ``controls[0] = controls[1]``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .skeleton import Skeleton

DEFAULT_HEADING_TIME_CONSTANT_S = 0.2
_BANDAI_NAME = re.compile(r"^dataset-\d+_(?P<content>[^_]+)_(?P<style>[^_]+)_(?P<id>\d+)$")


@dataclass(frozen=True, eq=False)
class Clip:
    """One motion clip in the canonical representation."""

    name: str
    label: str
    joints: np.ndarray  # (T, V, 3) float32, root-local metres
    controls: np.ndarray  # (T, 3) float32: forward m/s, left m/s, yaw rate rad/s
    root: np.ndarray  # (T, 3) float64: world x, y (m), continuous yaw (rad)
    fps: float

    @property
    def num_frames(self) -> int:
        return int(self.joints.shape[0])


def wrap_angle(angle: np.ndarray | float) -> np.ndarray:
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def rotate_xy(xy: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotate (..., 2) vectors counter-clockwise by ``angle`` (...)."""
    c, s = np.cos(angle), np.sin(angle)
    x, y = xy[..., 0], xy[..., 1]
    rotated = np.empty((*np.broadcast(x, c).shape, 2), dtype=np.result_type(xy, c))
    rotated[..., 0] = c * x - s * y
    rotated[..., 1] = s * x + c * y
    return rotated


class RootFrameEstimator:
    """Causal root-frame estimate, one frame at a time (offline preparation and the live node).

    Facing = the horizontal direction perpendicular to the mean of the unit hip and shoulder
    across-vectors (left minus right): facing = across × z_up, which points forward for a
    left-is-+y body. The facing unit vector is smoothed exponentially with time constant
    ``heading_time_constant_s`` (on the unit circle: the vector, not the angle, is averaged).

    With a mask (True = observed): if the hips are missing ``update`` returns None and keeps
    its state (the caller decides, e.g. dead-reckoning); if only one across pair is observed it
    alone gives the facing; if neither is, the previous heading is held (None before the first
    heading).
    """

    def __init__(
        self,
        skeleton: Skeleton,
        fps: float,
        heading_time_constant_s: float = DEFAULT_HEADING_TIME_CONSTANT_S,
    ) -> None:
        if fps <= 0 or heading_time_constant_s < 0:
            raise ValueError("fps must be > 0 and heading_time_constant_s >= 0")
        self.hips = skeleton.hips
        self.pairs = (tuple(skeleton.facing_hips), tuple(skeleton.facing_shoulders))
        self.fps = fps
        self.heading_time_constant_s = heading_time_constant_s
        dt = 1.0 / fps
        self.alpha = (
            1.0 if heading_time_constant_s == 0 else 1.0 - math.exp(-dt / heading_time_constant_s)
        )
        self.reset()

    def reset(self) -> None:
        self._heading: np.ndarray | None = None  # smoothed facing vector (2,)
        self._yaw: float | None = None  # continuous yaw of the last estimate

    def _facing(self, joints: np.ndarray, mask: np.ndarray | None) -> np.ndarray | None:
        across = np.zeros(2)
        used = 0
        for left, right in self.pairs:
            if mask is not None and not (mask[left] and mask[right]):
                continue
            vector = joints[left, :2] - joints[right, :2]
            norm = float(np.hypot(vector[0], vector[1]))
            if norm > 1e-6 and np.isfinite(norm):
                across += vector / norm
                used += 1
        if used == 0:
            return None
        facing = np.array([across[1], -across[0]])  # across × z_up
        norm = float(np.hypot(facing[0], facing[1]))
        return facing / norm if norm > 1e-9 else None

    def update(
        self, world_joints: np.ndarray, mask: np.ndarray | None = None
    ) -> tuple[float, float, float] | None:
        """world_joints (V, 3) metres, mask (V,) bool or None → (x, y, yaw) or None (hips
        missing)."""
        hips = world_joints[self.hips]
        if (mask is not None and not mask[self.hips]) or not np.all(np.isfinite(hips[:2])):
            return None
        facing = self._facing(world_joints, mask)
        if facing is not None:
            if self._heading is None:
                self._heading = facing
            else:
                blended = (1.0 - self.alpha) * self._heading + self.alpha * facing
                norm = float(np.hypot(blended[0], blended[1]))
                if norm > 1e-6:  # an exact reversal leaves the previous heading in place
                    self._heading = blended / norm
        if self._heading is None:
            return None
        yaw = math.atan2(self._heading[1], self._heading[0])
        if self._yaw is not None:
            yaw = self._yaw + float(wrap_angle(yaw - self._yaw))
        self._yaw = yaw
        return float(hips[0]), float(hips[1]), yaw


def world_to_local(world: np.ndarray, root: np.ndarray) -> np.ndarray:
    """world (..., V, 3), root (..., 3) → root-local joints (..., V, 3)."""
    shifted = (
        world
        - np.concatenate([root[..., :2], np.zeros_like(root[..., :1])], axis=-1)[..., None, :]
    )
    xy = rotate_xy(shifted[..., :2], -root[..., 2:3])
    return np.concatenate([xy, shifted[..., 2:]], axis=-1)


def local_to_world(local: np.ndarray, root: np.ndarray) -> np.ndarray:
    """Inverse of ``world_to_local``: local (..., V, 3), root (..., 3) → world (..., V, 3)."""
    xy = rotate_xy(local[..., :2], root[..., 2:3]) + root[..., None, :2]
    return np.concatenate([xy, local[..., 2:]], axis=-1)


def controls_from_root(root: np.ndarray, fps: float) -> np.ndarray:
    """root (T, 3) world (x, y, yaw) → controls (T, 3): motion t-1 → t in frame t-1, per second."""
    root = np.asarray(root, dtype=np.float64)
    controls = np.zeros((root.shape[0], 3))
    if root.shape[0] < 2:
        return controls
    displacement = np.diff(root[:, :2], axis=0)
    controls[1:, :2] = rotate_xy(displacement, -root[:-1, 2]) * fps
    controls[1:, 2] = wrap_angle(np.diff(root[:, 2])) * fps
    controls[0] = controls[1]
    return controls


def integrate_controls(controls: np.ndarray, fps: float, root0: np.ndarray) -> np.ndarray:
    """Inverse of ``controls_from_root``: controls (..., T, 3), root0 (3,) = root[0] → root
    (..., T, 3), every leading index a path of its own from ``root0``."""
    controls = np.asarray(controls, dtype=np.float64)
    dt = 1.0 / fps
    lead = controls.shape[:-2]
    turns = np.cumsum(controls[..., 1:, 2] * dt, axis=-1)
    yaw = root0[2] + np.concatenate([np.zeros((*lead, 1)), turns], axis=-1)
    steps = rotate_xy(controls[..., 1:, :2] * dt, yaw[..., :-1])
    walked = np.cumsum(steps, axis=-2)
    xy = root0[:2] + np.concatenate([np.zeros((*lead, 1, 2)), walked], axis=-2)
    return np.concatenate([xy, yaw[..., None]], axis=-1)


def mean_controls(controls: np.ndarray, frames: int, ahead: bool = False) -> np.ndarray:
    """Each frame's control (T, 3) averaged over ``frames`` frames: the latest (the frame and
    those before it; fewer at the start), or with ``ahead`` the next (the frames after it; fewer
    towards the end, the last frame keeps its own). Under one frame (causal: two) the controls
    as they are."""
    if frames <= (0 if ahead else 1):
        return controls
    count = len(controls)
    totals = np.cumsum(np.concatenate([np.zeros((1, 3)), controls]), axis=0)
    index = np.arange(count)
    if ahead:
        start = np.minimum(index + 1, count - 1)
        end = np.minimum(start + frames, count)
    else:
        end = index + 1
        start = np.maximum(end - frames, 0)
    return ((totals[end] - totals[start]) / (end - start)[:, None]).astype(controls.dtype)


def estimate_root(
    world: np.ndarray,
    skeleton: Skeleton,
    fps: float,
    heading_time_constant_s: float = DEFAULT_HEADING_TIME_CONSTANT_S,
) -> np.ndarray:
    """Causal root path (T, 3) of complete world joints (T, V, 3)."""
    estimator = RootFrameEstimator(skeleton, fps, heading_time_constant_s)
    root = [estimator.update(frame) for frame in world]
    if any(r is None for r in root):
        raise ValueError("root frame undefined: non-finite hips or no usable across-vector")
    return np.array(root, dtype=np.float64).reshape(-1, 3)


def clip_from_world(
    world: np.ndarray,
    skeleton: Skeleton,
    fps: float,
    name: str,
    label: str,
    heading_time_constant_s: float = DEFAULT_HEADING_TIME_CONSTANT_S,
) -> Clip:
    """World joints (T, V, 3) → ``Clip`` with the causal root frame and its controls."""
    root = estimate_root(world, skeleton, fps, heading_time_constant_s)
    return Clip(
        name=name,
        label=label,
        joints=world_to_local(world, root).astype(np.float32),
        controls=controls_from_root(root, fps).astype(np.float32),
        root=root,
        fps=fps,
    )


def to_world(clip: Clip) -> np.ndarray:
    """World joints (T, V, 3) of a clip."""
    return local_to_world(clip.joints.astype(np.float64), clip.root)


def mirror(clip: Clip, skeleton: Skeleton) -> Clip:
    """Lateral mirror: swap left/right joints, negate y of every joint, root (x, -y, -yaw)."""
    joints = clip.joints[:, skeleton.mirror_permutation] * np.array(
        [1.0, -1.0, 1.0], dtype=clip.joints.dtype
    )
    return replace(
        clip,
        joints=joints,
        controls=clip.controls * np.array([1.0, -1.0, -1.0], dtype=clip.controls.dtype),
        root=clip.root * np.array([1.0, -1.0, -1.0]),
    )


def reverse_time(clip: Clip) -> Clip:
    """Exact time reversal: reversed frames, controls recomputed from the reversed root path."""
    root = clip.root[::-1].copy()
    return replace(
        clip,
        joints=clip.joints[::-1].copy(),
        root=root,
        controls=controls_from_root(root, clip.fps).astype(clip.controls.dtype),
    )


def content_label(file_name: str | Path) -> str:
    """Content label of a clip file: ``dataset-2_walk-turn-left_active_041.bvh`` →
    ``walk-turn-left``.

    Names outside the Bandai pattern ``dataset-{n}_{content}_{style}_{id}`` give their stem.
    """
    stem = Path(file_name).stem
    match = _BANDAI_NAME.match(stem)
    return match.group("content") if match else stem


def performance_group(name: str | Path) -> str:
    """The performance a take belongs to: ``dataset-2_walk_active_041`` →
    ``dataset-2_walk_active``.

    Repeat takes of one (dataset, content, style) are near-duplicates, so splits keep a group on
    one side. Names outside the Bandai pattern drop a trailing ``_<digits>`` take number, if any.
    """
    stem = Path(name).stem
    match = _BANDAI_NAME.match(stem)
    if match:
        return stem[: match.start("id") - 1]
    return re.sub(r"_\d+$", "", stem)
