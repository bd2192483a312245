"""Prepared data: npz files, by-file splits, augmentation, standardisation, training windows,
and the loader for MoGlow's preprocessed locomotion npz files.

Prepared npz layout (no pickles): ``joints`` (N, V, 3) float32, ``controls`` (N, 3) float32,
``root`` (N, 3) float64 — all clips concatenated, clip c = rows ``offsets[c]:offsets[c+1]``;
``offsets`` (clips+1,) int64; ``names``, ``labels``, ``splits`` (clips,) str; ``fps``;
``skeleton_json``; ``source`` (JSON); ``content_hash`` (sha256, checked on load);
``format_version``.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import zipfile
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, NamedTuple, Sequence, TypeVar

import numpy as np
import torch

from .representation import Clip, controls_from_root, performance_group, reverse_time, rotate_xy
from .representation import mirror as mirror_clip
from .skeleton import Skeleton

LOG = logging.getLogger(__name__)
FORMAT_VERSION = 1
SPLITS = ("train", "val", "test")
SPLIT_BY = ("group", "file")
STD_FLOOR = 1e-3
MIRROR_SUFFIX = "~mirror"
REVERSE_SUFFIX = "~reverse"

# MoGlow's 21-joint tree (reference-notes §1.3). It differs from bandai21 only in where the
# arms attach: MoGlow joints 13 and 17 hang off joint 11 (neck), bandai21's off 10 (chest).
MOGLOW_PARENTS = (-1, 0, 1, 2, 3, 0, 5, 6, 7, 0, 9, 10, 11, 11, 13, 14, 15, 11, 17, 18, 19)
# Estimated, unverified: 1 m ≈ 17.7 MoGlow units (reference-notes §1.4).
MOGLOW_UNITS_PER_METRE = 17.7

Array = TypeVar("Array", np.ndarray, torch.Tensor)


# --------------------------------------------------------------------------- standardisation


def _like(values: np.ndarray, reference: Array) -> Array:
    """``values`` as the type, dtype and device of ``reference``."""
    if isinstance(reference, torch.Tensor):
        return torch.as_tensor(values, dtype=reference.dtype, device=reference.device)
    dtype = reference.dtype if np.issubdtype(reference.dtype, np.floating) else np.float32
    return values.astype(dtype, copy=False)


@dataclass(frozen=True, eq=False)
class Standardiser:
    """Per-coordinate standardisation of poses (V, 3) and controls (3,)."""

    pose_mean: np.ndarray
    pose_std: np.ndarray
    control_mean: np.ndarray
    control_std: np.ndarray

    @classmethod
    def fit(cls, clips: Sequence[Clip], std_floor: float = STD_FLOOR) -> "Standardiser":
        """Fit on all frames of ``clips`` (pass the augmented training split)."""
        if not clips:
            raise ValueError("cannot fit a Standardiser on no clips")
        joints = np.concatenate([c.joints for c in clips]).astype(np.float64)
        controls = np.concatenate([c.controls for c in clips]).astype(np.float64)
        return cls(
            pose_mean=joints.mean(axis=0),
            pose_std=np.maximum(joints.std(axis=0), std_floor),
            control_mean=controls.mean(axis=0),
            control_std=np.maximum(controls.std(axis=0), std_floor),
        )

    def normalise_poses(self, poses: Array) -> Array:
        """(..., V, 3) metres → standardised."""
        return (poses - _like(self.pose_mean, poses)) / _like(self.pose_std, poses)

    def denormalise_poses(self, poses: Array) -> Array:
        return poses * _like(self.pose_std, poses) + _like(self.pose_mean, poses)

    def normalise_controls(self, controls: Array) -> Array:
        """(..., 3) m/s, m/s, rad/s → standardised."""
        return (controls - _like(self.control_mean, controls)) / _like(self.control_std, controls)

    def denormalise_controls(self, controls: Array) -> Array:
        return controls * _like(self.control_std, controls) + _like(self.control_mean, controls)

    def to_dict(self) -> dict[str, list]:
        return {
            "pose_mean": self.pose_mean.tolist(),
            "pose_std": self.pose_std.tolist(),
            "control_mean": self.control_mean.tolist(),
            "control_std": self.control_std.tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "Standardiser":
        keys = ("pose_mean", "pose_std", "control_mean", "control_std")
        try:
            out = cls(**{k: np.asarray(data[k], dtype=np.float64) for k in keys})
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"invalid standardiser: {exc}") from exc
        poses_ok = out.pose_mean.ndim == 2 and out.pose_mean.shape == out.pose_std.shape
        if not poses_ok or out.control_mean.shape != (3,) or out.control_std.shape != (3,):
            raise ValueError("invalid standardiser: inconsistent shapes")
        return out


# ------------------------------------------------------------------------- splits and augmentation


def split_of(
    name: str, val_fraction: float = 0.1, test_fraction: float = 0.1, split_by: str = "file"
) -> str:
    """'train', 'val' or 'test' for a clip file name, by a stable hash (sha1) of the name.

    ``split_by="group"`` hashes the clip's performance group (``performance_group``: dataset,
    content and style without the take number) instead, so that every take of a performance lands
    on one side.
    """
    if val_fraction < 0 or test_fraction < 0 or val_fraction + test_fraction > 1:
        raise ValueError("split fractions must be >= 0 and sum to at most 1")
    if split_by not in SPLIT_BY:
        raise ValueError(f"unknown split_by {split_by!r}; expected one of {SPLIT_BY}")
    key = performance_group(name) if split_by == "group" else name
    unit = int(hashlib.sha1(key.encode("utf-8")).hexdigest()[:12], 16) / float(16**12)
    if unit < test_fraction:
        return "test"
    if unit < test_fraction + val_fraction:
        return "val"
    return "train"


def augment(
    clips: Sequence[Clip], skeleton: Skeleton, mirror: bool = True, reverse: bool = True
) -> list[Clip]:
    """Originals, then their mirrors, then the time reversals of all of those (up to ×4 clips).

    Augmented clips keep their label; their names get ``~mirror`` / ``~reverse`` suffixes.
    """
    out = list(clips)
    if mirror:
        out += [replace(mirror_clip(c, skeleton), name=c.name + MIRROR_SUFFIX) for c in clips]
    if reverse:
        out += [replace(reverse_time(c), name=c.name + REVERSE_SUFFIX) for c in out]
    return out


# --------------------------------------------------------------------------- prepared files


@dataclass(eq=False)
class PreparedData:
    """Clips of a prepared file with their splits, skeleton, frame rate and content hash."""

    clips: list[Clip]
    splits: list[str]
    skeleton: Skeleton
    fps: float
    content_hash: str
    source: dict[str, Any] = field(default_factory=dict)

    def clips_of(self, split: str) -> list[Clip]:
        if split not in SPLITS:
            raise ValueError(f"unknown split {split!r}; expected one of {SPLITS}")
        return [c for c, s in zip(self.clips, self.splits) if s == split]


def _content_hash(arrays: dict[str, np.ndarray]) -> str:
    digest = hashlib.sha256()
    for key in sorted(arrays):
        value = np.ascontiguousarray(arrays[key])
        digest.update(key.encode())
        digest.update(str(value.dtype).encode() + str(value.shape).encode())
        digest.update(value.tobytes())
    return digest.hexdigest()


def _hashed_arrays(clips: Sequence[Clip], splits: Sequence[str]) -> dict[str, np.ndarray]:
    lengths = [c.num_frames for c in clips]
    return {
        "joints": np.concatenate([c.joints for c in clips]).astype(np.float32),
        "controls": np.concatenate([c.controls for c in clips]).astype(np.float32),
        "root": np.concatenate([c.root for c in clips]).astype(np.float64),
        "offsets": np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
        "names": np.array([c.name for c in clips], dtype=np.str_),
        "labels": np.array([c.label for c in clips], dtype=np.str_),
        "splits": np.array(list(splits), dtype=np.str_),
    }


def save_prepared(
    path: str | Path,
    clips: Sequence[Clip],
    skeleton: Skeleton,
    source_info: dict[str, Any],
    splits: Sequence[str] | None = None,
) -> str:
    """Write clips (one frame rate) to an npz file atomically; returns the content hash.

    ``splits`` defaults to ``split_of(clip.name)``; ``source_info`` is stored as JSON
    (where the data came from, its licence, preparation settings).
    """
    if not clips:
        raise ValueError("no clips to save")
    fps = {c.fps for c in clips}
    if len(fps) != 1:
        raise ValueError(f"clips have different frame rates {sorted(fps)}")
    if splits is None:
        splits = [split_of(c.name) for c in clips]
    if len(splits) != len(clips) or any(s not in SPLITS for s in splits):
        raise ValueError(f"one split per clip, each one of {SPLITS}")
    arrays = _hashed_arrays(clips, splits)
    content_hash = _content_hash(arrays)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(path.name + ".tmp")
    with open(temporary, "wb") as handle:
        np.savez(
            handle,
            **arrays,
            fps=np.float64(fps.pop()),
            skeleton_json=np.str_(json.dumps(skeleton.to_dict())),
            source=np.str_(json.dumps(source_info)),
            content_hash=np.str_(content_hash),
            format_version=np.int64(FORMAT_VERSION),
        )
    os.replace(temporary, path)
    return content_hash


def load_prepared(path: str | Path) -> PreparedData:
    """Read a file written by ``save_prepared``; a wrong or corrupt file raises ValueError naming
    it."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: prepared data file not found")
    try:
        with np.load(path, allow_pickle=False) as data:
            version = int(data["format_version"])
            if version != FORMAT_VERSION:
                raise ValueError(f"format version {version}, this code reads {FORMAT_VERSION}")
            arrays = {
                k: data[k]
                for k in ("joints", "controls", "root", "offsets", "names", "labels", "splits")
            }
            fps = float(data["fps"])
            skeleton = Skeleton.from_dict(json.loads(str(data["skeleton_json"])))
            source = json.loads(str(data["source"]))
            stored_hash = str(data["content_hash"])
    except (OSError, KeyError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise ValueError(f"{path}: not a readable prepared-data file ({exc})") from exc
    if _content_hash(arrays) != stored_hash:
        raise ValueError(f"{path}: content hash mismatch (file corrupt or modified)")
    offsets = arrays["offsets"]
    count = len(arrays["names"])
    shapes_ok = len(offsets) == count + 1 and offsets[-1] == len(arrays["joints"])
    if not shapes_ok or arrays["joints"].shape[1:] != (skeleton.num_joints, 3):
        raise ValueError(f"{path}: inconsistent array shapes")
    clips = [
        Clip(
            name=str(arrays["names"][c]),
            label=str(arrays["labels"][c]),
            joints=arrays["joints"][offsets[c] : offsets[c + 1]],
            controls=arrays["controls"][offsets[c] : offsets[c + 1]],
            root=arrays["root"][offsets[c] : offsets[c + 1]],
            fps=fps,
        )
        for c in range(count)
    ]
    return PreparedData(
        clips, [str(s) for s in arrays["splits"]], skeleton, fps, stored_hash, source
    )


# --------------------------------------------------------------------------- training windows


class Window(NamedTuple):
    """One training window of a clip."""

    poses: torch.Tensor  # (W, V, 3) standardised
    controls: torch.Tensor  # (W, 3) standardised


class WindowDataset(torch.utils.data.Dataset):
    """Standardised fixed-length windows of clips (window = history + predicted frames).

    Clips shorter than ``window`` are skipped and counted in ``skipped_clips``.
    """

    def __init__(
        self, clips: Sequence[Clip], standardiser: Standardiser, window: int, stride: int = 1
    ) -> None:
        if window < 1 or stride < 1:
            raise ValueError("window and stride must be >= 1")
        self.window = window
        kept = [c for c in clips if c.num_frames >= window]
        self.skipped_clips = len(clips) - len(kept)
        if not kept:
            self.poses = torch.zeros((0, 0, 3))
            self.controls = torch.zeros((0, 3))
            self.starts = torch.zeros(0, dtype=torch.long)
            return
        starts, offset = [], 0
        for clip in kept:
            starts.append(np.arange(0, clip.num_frames - window + 1, stride) + offset)
            offset += clip.num_frames
        poses = standardiser.normalise_poses(
            np.concatenate([c.joints for c in kept]).astype(np.float32)
        )
        controls = standardiser.normalise_controls(
            np.concatenate([c.controls for c in kept]).astype(np.float32)
        )
        self.poses = torch.from_numpy(poses)
        self.controls = torch.from_numpy(controls)
        self.starts = torch.from_numpy(np.concatenate(starts))

    def __len__(self) -> int:
        return int(self.starts.shape[0])

    def __getitem__(self, index: int) -> Window:
        start = int(self.starts[index])
        return Window(
            self.poses[start : start + self.window], self.controls[start : start + self.window]
        )


# --------------------------------------------------------------------------- MoGlow npz


def load_moglow_npz(
    path: str | Path,
    skeleton: Skeleton,
    fps: float = 20.0,
    units_per_metre: float = MOGLOW_UNITS_PER_METRE,
    label: str = "moglow-locomotion",
) -> list[Clip]:
    """Clips from MoGlow's ``all_locomotion_{train,test}_20fps.npz`` (key ``clips``, (N, T, 66)).

    Per frame: 21 joints × (x lateral, +x = the character's left; y up; z forward) in the
    root-local frame, then sideways, forward (units/frame) and yaw (rad/frame) motion to the
    next frame. As in MoGlow's own plotting, frame i+1's heading is heading_i - yaw_i (a
    positive MoGlow yaw turns clockwise seen from above) and its root is root_i plus the
    (sideways, forward) step rotated by heading_{i+1}. The root path starts at (0, 0, 0); the
    controls are recomputed from it in this project's convention. Joints map by index
    (MoGlow's order equals the model order; see ``MOGLOW_PARENTS``).
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            raw = np.asarray(data["clips"], dtype=np.float64)
    except (OSError, KeyError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise ValueError(f"{path}: not a MoGlow locomotion npz with key 'clips' ({exc})") from exc
    if raw.ndim != 3 or raw.shape[2] != 3 * skeleton.num_joints + 3:
        raise ValueError(
            f"{path}: expected clips of shape (N, T, {3 * skeleton.num_joints + 3}), got "
            f"{raw.shape}"
        )
    if not np.isfinite(raw).all():
        raise ValueError(f"{path}: non-finite values in 'clips'")
    if tuple(skeleton.parents) != MOGLOW_PARENTS:
        LOG.info(
            "%s: skeleton %r parents differ from MoGlow's tree; joints map by index",
            path,
            skeleton.name,
        )
    local = raw[:, :, :-3].reshape(raw.shape[0], raw.shape[1], skeleton.num_joints, 3)
    joints = local[..., [2, 0, 1]] / units_per_metre  # (x fwd, y left, z up) = (z, x, y)_moglow
    clips = []
    for n in range(raw.shape[0]):
        sideways, forward, turn = (
            raw[n, :, -3] / units_per_metre,
            raw[n, :, -2] / units_per_metre,
            raw[n, :, -1],
        )
        root = np.zeros((raw.shape[1], 3))
        root[1:, 2] = -np.cumsum(turn[:-1])
        steps = np.stack([forward[:-1], sideways[:-1]], axis=-1)
        root[1:, :2] = np.cumsum(rotate_xy(steps, root[1:, 2]), axis=0)
        clips.append(
            Clip(
                name=f"{path.stem}_{n:05d}",
                label=label,
                joints=joints[n].astype(np.float32),
                controls=controls_from_root(root, fps).astype(np.float32),
                root=root,
                fps=fps,
            )
        )
    return clips
