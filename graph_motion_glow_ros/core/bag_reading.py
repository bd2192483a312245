"""Reading recorded completions: rosbag2 files of the completer's outputs and replay ground truths.

The bag (mcap or sqlite3, written by ``record`` or ``ros2 bag record``) is read with ``rosbags``
and its Jazzy typestore, so no ROS installation is needed. Poses (``geometry_msgs/PoseArray``, one
pose per model joint) and clouds (``sensor_msgs/PointCloud2`` with fields x y z float32, observed
uint8, uncertainty float32) are joined on their header stamps: every output of one tick carries the
stamp of the input frame it completes. Sampled futures (``~/future/samples``: fields x y z sample
step joint) are read by stamp as well.

A ground-truth file written by ``replay --ground-truth`` (keys ``joints`` world metres, ``masks``,
``stamps_ns``, optionally ``passes``; or the generic ``world``, ``mask``, ``stamps`` in seconds) is
joined on the same stamps: a tick's true pose is the ground truth interpolated linearly in time
between the model frames around its stamp (as ``replay`` interpolates what it publishes), within
one replay pass.
"""

from __future__ import annotations

import math
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from graph_motion_glow_ros.core.bag_source import open_bag

POSE_TOPIC = "/completer/completed_pose"
CLOUD_TOPIC = "/completer/completed_cloud"
FUTURE_TOPIC = "/completer/future/samples"
POSE_TYPE = "geometry_msgs/msg/PoseArray"
CLOUD_TYPE = "sensor_msgs/msg/PointCloud2"
# PointField datatype -> numpy type (sensor_msgs/PointField constants 1..8)
POINT_FIELD_TYPES = {
    1: np.int8,
    2: np.uint8,
    3: np.int16,
    4: np.uint16,
    5: np.int32,
    6: np.uint32,
    7: np.float32,
    8: np.float64,
}


# --------------------------------------------------------------------------- reading bags


@dataclass
class CompletedTrack:
    """Completed poses of a bag in bag order, joined with the clouds on header stamps."""

    stamps_ns: np.ndarray  # (T,) int64 header stamps
    joints: np.ndarray  # (T, V, 3) world metres
    observed: np.ndarray | None  # (T, V) bool (None: no cloud topic in the bag)
    uncertainty: np.ndarray | None  # (T, V) metres
    frame_id: str
    counts: dict[str, int]  # messages read, joined, skipped
    received_ns: np.ndarray | None = None  # (T,) int64 bag receive times of the poses


def cloud_fields(msg: Any) -> dict[str, np.ndarray]:
    """Every scalar field of a deserialised PointCloud2 -> flat array (height * width,)."""
    order = ">" if msg.is_bigendian else "<"
    dtype = np.dtype(
        {
            "names": [f.name for f in msg.fields],
            "formats": [
                np.dtype(POINT_FIELD_TYPES[f.datatype]).newbyteorder(order) for f in msg.fields
            ],
            "offsets": [f.offset for f in msg.fields],
            "itemsize": msg.point_step,
        }
    )
    rows = np.frombuffer(bytes(msg.data), dtype=np.uint8).reshape(msg.height, msg.row_step)
    points = np.frombuffer(rows[:, : msg.width * msg.point_step].tobytes(), dtype=dtype)
    return {name: points[name] for name in dtype.names}


def _stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _resolve_topic(
    requested: str, available: dict[str, str], msgtype: str, path: Path, required: bool
) -> str | None:
    """The bag topic for ``requested``: exact, else the one topic of ``msgtype`` ending in its last
    name."""
    if requested in available:
        if available[requested] != msgtype:
            raise ValueError(
                f"{path}: topic {requested} has type {available[requested]}, expected {msgtype}"
            )
        return requested
    suffix = "/" + requested.rstrip("/").rsplit("/", 1)[-1]
    candidates = [t for t, kind in available.items() if t.endswith(suffix) and kind == msgtype]
    if len(candidates) == 1:
        return candidates[0]
    if required:
        raise ValueError(
            f"{path}: no topic {requested} ({msgtype}); the bag has {sorted(available)}"
        )
    return None


def _jazzy_typestore() -> Any:
    """The rosbags typestore of ROS 2 Jazzy (imported on first use)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def _pose_joints(msg: Any) -> np.ndarray:
    """The positions ``(P, 3)`` of a deserialised PoseArray's poses."""
    return np.array(
        [[p.position.x, p.position.y, p.position.z] for p in msg.poses], dtype=np.float64
    )


def _cloud_flags(msg: Any, num_joints: int) -> tuple[np.ndarray, np.ndarray] | None:
    """Observed ``(V,)`` bool and uncertainty ``(V,)`` of a completed cloud; None if
    malformed."""
    fields = cloud_fields(msg)
    if len(fields.get("observed", ())) != num_joints or "uncertainty" not in fields:
        return None
    return fields["observed"].astype(bool), fields["uncertainty"].astype(np.float64)


@dataclass
class _Collected:
    """What :func:`read_completion_bag` gathers, by header stamp, while it reads a bag."""

    num_joints: int
    counts: dict[str, int]
    poses: dict[int, np.ndarray]  # stamp -> (V, 3)
    received: dict[int, int]  # stamp -> receive time, ns
    clouds: dict[int, tuple[np.ndarray, np.ndarray]]  # stamp -> observed (V,), uncertainty (V,)
    order: list[int]  # pose stamps in bag order
    frame_ids: set[str]

    @classmethod
    def empty(cls, num_joints: int) -> "_Collected":
        """Nothing read yet, every count 0."""
        counts = dict.fromkeys(
            ("poses", "clouds", "malformed", "duplicate_stamps", "unmatched_poses"), 0
        )
        return cls(num_joints, counts, {}, {}, {}, [], set())

    def add_pose(self, msg: Any, stamp: int, receive_ns: int) -> None:
        """Keep a pose of the right shape with finite positions and a new stamp; count it."""
        self.counts["poses"] += 1
        joints = _pose_joints(msg)
        if joints.shape != (self.num_joints, 3) or not np.isfinite(joints).all():
            self.counts["malformed"] += 1
        elif stamp in self.poses:
            self.counts["duplicate_stamps"] += 1
        else:
            self.poses[stamp] = joints
            self.received[stamp] = int(receive_ns)
            self.order.append(stamp)
            self.frame_ids.add(msg.header.frame_id)

    def add_cloud(self, msg: Any, stamp: int) -> None:
        """Keep the observed flags and uncertainty of a well-formed cloud; count it."""
        self.counts["clouds"] += 1
        flags = _cloud_flags(msg, self.num_joints)
        if flags is None:
            self.counts["malformed"] += 1
        else:
            self.clouds[stamp] = flags

    def track(self, has_cloud: bool) -> CompletedTrack | None:
        """The poses (with a cloud, when ``has_cloud``) as a track; None when none is left."""
        order, clouds = self.order, self.clouds
        if has_cloud:
            self.counts["unmatched_poses"] = sum(s not in clouds for s in order)
            order = [s for s in order if s in clouds]
        if not order:
            return None
        self.counts["ticks"] = len(order)
        return CompletedTrack(
            stamps_ns=np.array(order, dtype=np.int64),
            joints=np.stack([self.poses[s] for s in order]),
            observed=np.stack([clouds[s][0] for s in order]) if has_cloud else None,
            uncertainty=np.stack([clouds[s][1] for s in order]) if has_cloud else None,
            frame_id=",".join(sorted(self.frame_ids)),
            counts=self.counts,
            received_ns=np.array([self.received[s] for s in order], dtype=np.int64),
        )


def read_completion_bag(
    path: str | Path, num_joints: int, pose_topic: str = POSE_TOPIC, cloud_topic: str = CLOUD_TOPIC
) -> CompletedTrack:
    """Read completed poses and clouds of a rosbag2 folder (or file); raises ValueError naming the
    bag.

    Poses with another number of joints than ``num_joints``, non-finite positions or a stamp seen
    before are skipped and counted. Clouds are matched to poses by header stamp; a pose without a
    cloud is dropped when the bag has a cloud topic at all.
    """
    path = Path(path)
    typestore = _jazzy_typestore()
    collected = _Collected.empty(num_joints)
    reader = open_bag(path)
    try:
        available = {c.topic: c.msgtype for c in reader.connections}
        pose_name = _resolve_topic(pose_topic, available, POSE_TYPE, path, required=True)
        cloud_name = _resolve_topic(cloud_topic, available, CLOUD_TYPE, path, required=False)
        wanted = [c for c in reader.connections if c.topic in (pose_name, cloud_name)]
        for connection, receive_ns, raw in reader.messages(connections=wanted):
            msg = typestore.deserialize_cdr(raw, connection.msgtype)
            if connection.topic == pose_name:
                collected.add_pose(msg, _stamp_ns(msg.header), receive_ns)
            else:
                collected.add_cloud(msg, _stamp_ns(msg.header))
    finally:
        reader.close()
    track = collected.track(cloud_name is not None)
    if track is None:
        raise ValueError(f"{path}: no usable completed poses on {pose_name}")
    return track


@dataclass
class FutureTrack:
    """Sampled futures of a bag (``~/future/samples``), one entry per header stamp."""

    stamps_ns: np.ndarray  # (N,) int64
    samples: np.ndarray  # (N, K, H, V, 3) world metres
    skipped: int  # clouds of another shape than the most common one, or malformed


def _future_samples(msg: Any, num_joints: int) -> np.ndarray | None:
    """A ``~/future/samples`` cloud (fields x y z sample step joint) -> (K, H, V, 3),
    None if malformed."""
    fields = cloud_fields(msg)
    if not {"x", "y", "z", "sample", "step", "joint"} <= set(fields) or not len(fields["x"]):
        return None
    sample, step, joint = (fields[k].astype(np.int64) for k in ("sample", "step", "joint"))
    count, horizon = int(sample.max()) + 1, int(step.max()) + 1
    if len(sample) != count * horizon * num_joints or joint.max() >= num_joints:
        return None
    samples = np.full((count, horizon, num_joints, 3), np.nan)
    samples[sample, step, joint] = np.stack(
        [fields[k].astype(np.float64) for k in ("x", "y", "z")], axis=-1
    )
    return samples if np.isfinite(samples).all() else None


def read_future_bag(
    path: str | Path, num_joints: int, topic: str = FUTURE_TOPIC
) -> FutureTrack | None:
    """The sampled futures of a rosbag2 (None when it has no such topic or no usable cloud)."""
    path = Path(path)
    typestore = _jazzy_typestore()
    futures: dict[int, np.ndarray] = {}
    skipped = 0
    reader = open_bag(path)
    try:
        available = {c.topic: c.msgtype for c in reader.connections}
        name = _resolve_topic(topic, available, CLOUD_TYPE, path, required=False)
        wanted = [c for c in reader.connections if c.topic == name]
        for connection, _, raw in reader.messages(connections=wanted) if wanted else ():
            msg = typestore.deserialize_cdr(raw, connection.msgtype)
            samples = _future_samples(msg, num_joints)
            stamp = _stamp_ns(msg.header)
            if samples is None or stamp in futures:
                skipped += 1
            else:
                futures[stamp] = samples
    finally:
        reader.close()
    if not futures:
        return None
    shapes = [f.shape for f in futures.values()]
    common = max(set(shapes), key=shapes.count)
    stamps = sorted(s for s, f in futures.items() if f.shape == common)
    skipped += len(futures) - len(stamps)
    return FutureTrack(
        np.array(stamps, dtype=np.int64), np.stack([futures[s] for s in stamps]), skipped
    )


# --------------------------------------------------------------------------- ground truth


@dataclass
class GroundTruth:
    """What was played, per model frame."""

    stamps_ns: np.ndarray  # (F,) int64
    world: np.ndarray  # (F, V, 3) metres
    mask: np.ndarray  # (F, V) bool, True = observed
    passes: np.ndarray  # (F,) int, replay pass of each frame (0 when not looped)
    fps: float


def load_ground_truth(path: str | Path) -> GroundTruth:
    """A ``replay --ground-truth`` npz (``joints``, ``masks``, ``stamps_ns``[, ``passes``,
    ``fps``]) or a
    generic one (``world``, ``mask``, ``stamps`` in seconds); raises ValueError naming the file."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            keys = set(data.files)
            world = data["world"] if "world" in keys else data["joints"]
            mask = data["mask"] if "mask" in keys else data["masks"]
            stamps = (
                data["stamps_ns"].astype(np.int64)
                if "stamps_ns" in keys
                else np.round(data["stamps"].astype(np.float64) * 1e9).astype(np.int64)
            )
            passes = (
                data["passes"].astype(np.int64)
                if "passes" in keys
                else np.zeros(len(stamps), dtype=np.int64)
            )
            fps = float(data["fps"]) if "fps" in keys else math.nan
    except (OSError, KeyError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise ValueError(
            f"{path}: not a ground-truth npz with world joints, mask and stamps ({exc})"
        ) from exc
    world, mask = np.asarray(world, dtype=np.float64), np.asarray(mask, dtype=bool)
    if (
        world.ndim != 3
        or world.shape[-1] != 3
        or mask.shape != world.shape[:2]
        or stamps.shape != world.shape[:1]
    ):
        raise ValueError(
            f"{path}: inconsistent shapes world {world.shape}, mask {mask.shape}, "
            f"stamps {stamps.shape}"
        )
    if len(stamps) < 2 or np.any(np.diff(stamps) <= 0):
        raise ValueError(f"{path}: need at least two frames with increasing stamps")
    if not math.isfinite(fps):
        fps = 1e9 / float(np.median(np.diff(stamps)))
    return GroundTruth(stamps, world, mask, passes, fps)


def join_ground_truth(
    truth: GroundTruth, stamps_ns: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ground truth at tick stamps: (indices of the ticks inside the ground truth's time range,
    world
    (N, V, 3) interpolated in time within a pass, mask (N, V) of the nearest frame)."""
    half_frame = 0.5e9 / truth.fps
    inside = (stamps_ns >= truth.stamps_ns[0] - half_frame) & (
        stamps_ns <= truth.stamps_ns[-1] + half_frame
    )
    ticks = np.nonzero(inside)[0]
    origin = truth.stamps_ns[0]  # offsets keep nanosecond precision in float64
    stamps = (stamps_ns[ticks] - origin).astype(np.float64)
    frames = (truth.stamps_ns - origin).astype(np.float64)
    upper = np.clip(np.searchsorted(frames, stamps, side="right"), 1, len(frames) - 1)
    lower = upper - 1
    weight = np.clip((stamps - frames[lower]) / (frames[upper] - frames[lower]), 0.0, 1.0)
    across_passes = truth.passes[lower] != truth.passes[upper]
    weight = np.where(across_passes, np.round(weight), weight)  # no interpolation across a loop
    world = (
        truth.world[lower] * (1.0 - weight)[:, None, None]
        + truth.world[upper] * weight[:, None, None]
    )
    nearest = np.where(weight < 0.5, lower, upper)
    return ticks, world, truth.mask[nearest]
