"""Clip files and their playback: a BVH file or a prepared npz -> a world-frame clip at the model
rate, resampled to any marker rate.

``convert_bvh_file`` is the one BVH -> canonical ``Clip`` conversion (``prepare_data`` converts
whole folders with it); ``load_clip`` gives a :class:`ReplayClip` (world joints ``(T, V, 3)``
metres, REP 103, controls ``(T, 3)``) that ``replay``, ``bench`` and the tests publish;
``sample_frames``/``interpolate``/``nearest_frame`` resample it to a marker rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from graph_motion_glow_ros.core.bvh import BvhError, bvh_to_world_joints, parse_bvh
from graph_motion_glow_ros.core.dataset import load_prepared
from graph_motion_glow_ros.core.representation import (
    DEFAULT_HEADING_TIME_CONSTANT_S,
    Clip,
    clip_from_world,
    content_label,
    to_world,
)
from graph_motion_glow_ros.core.skeleton import Skeleton

MODEL_FPS = 20.0


def find_bvh_files(directory: Path) -> list[Path]:
    """Every ``.bvh`` file below ``directory``, sorted."""
    return sorted(p for p in directory.rglob("*") if p.suffix.lower() == ".bvh" and p.is_file())


def convert_bvh_file(
    path: Path,
    skeleton: Skeleton,
    fps: float = 20.0,
    scale: float = 0.01,
    up_axis: str = "y",
    heading_time_constant_s: float = DEFAULT_HEADING_TIME_CONSTANT_S,
) -> Clip:
    """One BVH file → Clip named by the file stem, labelled by ``content_label``."""
    world = bvh_to_world_joints(parse_bvh(path), skeleton, fps=fps, scale=scale, up_axis=up_axis)
    if world.shape[0] < 2:
        raise BvhError(f"{path}: shorter than 2 frames at {fps:g} fps")
    return clip_from_world(
        world, skeleton, fps, path.stem, content_label(path.name), heading_time_constant_s
    )


@dataclass
class ReplayClip:
    """A clip in world coordinates at the model rate."""

    name: str
    world: np.ndarray  # (T, V, 3) metres, REP 103
    controls: np.ndarray  # (T, 3) forward m/s, left m/s, yaw rate rad/s
    fps: float
    skeleton: Skeleton

    @property
    def num_frames(self) -> int:
        return int(self.world.shape[0])


def load_clip(
    path: str | Path, clip_name: str | None = None, skeleton: Skeleton | None = None
) -> ReplayClip:
    """A BVH file (converted as ``prepare_data`` does) or the clip ``clip_name`` of a prepared
    npz."""
    path = Path(path)
    if path.suffix.lower() == ".bvh":
        skeleton = skeleton or Skeleton.load()
        clip = convert_bvh_file(path, skeleton, fps=MODEL_FPS)
    elif path.suffix.lower() == ".npz":
        data = load_prepared(path)
        names = [c.name for c in data.clips]
        if clip_name is None and len(names) != 1:
            raise ValueError(
                f"{path}: holds {len(names)} clips; "
                f"choose one with --clip-name (e.g. {names[0]!r})"
            )
        clip = (
            data.clips[0]
            if clip_name is None
            else next((c for c in data.clips if c.name == clip_name), None)
        )
        if clip is None:
            more = " ..." if len(names) > 5 else ""
            raise ValueError(f"{path}: no clip named {clip_name!r} (it has {names[:5]}{more})")
        skeleton = data.skeleton
    else:
        raise ValueError(f"{path}: expected a .bvh or a prepared .npz file")
    return ReplayClip(
        clip.name, to_world(clip), clip.controls.astype(np.float64), clip.fps, skeleton
    )


def sample_frames(num_frames: int, fps: float, rate: float, speed: float) -> np.ndarray:
    """Fractional frame positions (M,) of one pass at ``rate`` Hz of wall time, ``speed`` x real
    time."""
    duration = (num_frames - 1) / fps
    count = int(math.floor(duration * rate / speed + 1e-9)) + 1
    return np.minimum(np.arange(count) * speed / rate * fps, num_frames - 1)


def interpolate(world: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """world (T, V, 3) at fractional frame positions (M,) -> (M, V, 3), linear."""
    lower = np.floor(frames).astype(int)
    upper = np.minimum(lower + 1, len(world) - 1)
    weight = (frames - lower)[:, None, None]
    return world[lower] * (1.0 - weight) + world[upper] * weight


def nearest_frame(frames: np.ndarray) -> np.ndarray:
    """Nearest model frame (M,) int of fractional positions (rounding half up)."""
    return np.floor(frames + 0.5).astype(int)
