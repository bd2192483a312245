"""Offline evaluation of a recorded completion: a rosbag2 of ``~/completed_pose`` and
``~/completed_cloud``.

The bag (mcap or sqlite3, written by ``record`` or ``ros2 bag record``) is read with ``rosbags``
and
its Jazzy typestore, so no ROS installation is needed. Poses (``geometry_msgs/PoseArray``, one pose
per
model joint) and clouds (``sensor_msgs/PointCloud2`` with fields x y z float32, observed uint8,
uncertainty float32) are joined on their header stamps: every output of one tick carries the stamp
of
the input frame it completes.

A ground-truth file written by ``replay --ground-truth`` (keys ``joints`` world metres, ``masks``,
``stamps_ns``, optionally ``passes``; or the generic ``world``, ``mask``, ``stamps`` in seconds) is
joined
on the same stamps: a tick's true pose is the ground truth interpolated linearly in time between
the
model frames around its stamp (as ``replay`` interpolates what it publishes), within one replay
pass.
"""

from __future__ import annotations

import math
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from graph_motion_glow_ros.core.bag_source import open_bag
from graph_motion_glow_ros.core.baselines import RidgeCompletion
from graph_motion_glow_ros.core.checkpoint import LoadedModel
from graph_motion_glow_ros.core.completion import CompletionConfig, StreamingCompleter
from graph_motion_glow_ros.core.future_eval import FutureScores, contact_height
from graph_motion_glow_ros.core.metrics import (
    bone_length_errors,
    calibration,
    error_summary,
    filled_joint_errors,
    footstep_statistics,
    observed_passthrough_error,
    reference_bone_lengths,
)
from graph_motion_glow_ros.core.representation import estimate_root, world_to_local
from graph_motion_glow_ros.core.skeleton import Skeleton
from graph_motion_glow_ros.core.dataset import PreparedData
from graph_motion_glow_ros.core.stream_eval import (
    HoldLastFiller,
    LinearFiller,
    fit_ridge,
    stream_clip,
)
from graph_motion_glow_ros.core.stream_report import cell

POSE_TOPIC = "/completer/completed_pose"
CLOUD_TOPIC = "/completer/completed_cloud"
FUTURE_TOPIC = "/completer/future/samples"
POSE_TYPE = "geometry_msgs/msg/PoseArray"
CLOUD_TYPE = "sensor_msgs/msg/PointCloud2"
GAP_FACTOR = 1.5  # an interval longer than 1.5 nominal periods is a gap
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


def read_completion_bag(
    path: str | Path, num_joints: int, pose_topic: str = POSE_TOPIC, cloud_topic: str = CLOUD_TOPIC
) -> CompletedTrack:
    """Read completed poses and clouds of a rosbag2 folder (or file); raises ValueError naming the
    bag.

    Poses with another number of joints than ``num_joints``, non-finite positions or a stamp seen
    before are skipped and counted. Clouds are matched to poses by header stamp; a pose without a
    cloud is dropped when the bag has a cloud topic at all.
    """
    from rosbags.typesys import Stores, get_typestore

    path = Path(path)
    typestore = get_typestore(Stores.ROS2_JAZZY)
    counts = {"poses": 0, "clouds": 0, "malformed": 0, "duplicate_stamps": 0, "unmatched_poses": 0}
    poses: dict[int, np.ndarray] = {}
    received: dict[int, int] = {}
    clouds: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    order: list[int] = []
    frame_ids: set[str] = set()
    reader = open_bag(path)
    try:
        available = {c.topic: c.msgtype for c in reader.connections}
        pose_name = _resolve_topic(pose_topic, available, POSE_TYPE, path, required=True)
        cloud_name = _resolve_topic(cloud_topic, available, CLOUD_TYPE, path, required=False)
        wanted = [c for c in reader.connections if c.topic in (pose_name, cloud_name)]
        for connection, receive_ns, raw in reader.messages(connections=wanted):
            msg = typestore.deserialize_cdr(raw, connection.msgtype)
            stamp = _stamp_ns(msg.header)
            if connection.topic == pose_name:
                counts["poses"] += 1
                joints = np.array(
                    [[p.position.x, p.position.y, p.position.z] for p in msg.poses],
                    dtype=np.float64,
                )
                if joints.shape != (num_joints, 3) or not np.isfinite(joints).all():
                    counts["malformed"] += 1
                elif stamp in poses:
                    counts["duplicate_stamps"] += 1
                else:
                    poses[stamp] = joints
                    received[stamp] = int(receive_ns)
                    order.append(stamp)
                    frame_ids.add(msg.header.frame_id)
            else:
                counts["clouds"] += 1
                fields = cloud_fields(msg)
                if len(fields.get("observed", ())) != num_joints or "uncertainty" not in fields:
                    counts["malformed"] += 1
                    continue
                clouds[stamp] = (
                    fields["observed"].astype(bool),
                    fields["uncertainty"].astype(np.float64),
                )
    finally:
        reader.close()
    if cloud_name is not None:
        counts["unmatched_poses"] = sum(s not in clouds for s in order)
        order = [s for s in order if s in clouds]
    if not order:
        raise ValueError(f"{path}: no usable completed poses on {pose_name}")
    counts["ticks"] = len(order)
    has_cloud = cloud_name is not None
    return CompletedTrack(
        stamps_ns=np.array(order, dtype=np.int64),
        joints=np.stack([poses[s] for s in order]),
        observed=np.stack([clouds[s][0] for s in order]) if has_cloud else None,
        uncertainty=np.stack([clouds[s][1] for s in order]) if has_cloud else None,
        frame_id=",".join(sorted(frame_ids)),
        counts=counts,
        received_ns=np.array([received[s] for s in order], dtype=np.int64),
    )


@dataclass
class FutureTrack:
    """Sampled futures of a bag (``~/future/samples``), one entry per header stamp."""

    stamps_ns: np.ndarray  # (N,) int64
    samples: np.ndarray  # (N, K, H, V, 3) world metres
    skipped: int  # clouds of another shape than the most common one, or malformed


def _future_samples(msg: Any, num_joints: int) -> np.ndarray | None:
    """A ``~/future/samples`` cloud (fields x y z sample step joint) -> (K, H, V, 3), None if
    malformed."""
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
    from rosbags.typesys import Stores, get_typestore

    path = Path(path)
    typestore = get_typestore(Stores.ROS2_JAZZY)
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
            f"{path}: inconsistent shapes world {world.shape}, mask {mask.shape}, stamps {stamps.shape}"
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


# --------------------------------------------------------------------------- metrics


def segments(stamps_ns: np.ndarray, gap_s: float) -> list[slice]:
    """Runs of consecutive ticks without a gap (interval > ``gap_s`` or stamps going back)."""
    intervals = np.diff(stamps_ns) / 1e9
    breaks = np.nonzero((intervals > gap_s) | (intervals <= 0))[0] + 1
    bounds = np.concatenate([[0], breaks, [len(stamps_ns)]])
    return [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]


def heel_speeds(world: np.ndarray, stamps_ns: np.ndarray, heels: Sequence[int]) -> np.ndarray:
    """Horizontal heel speeds ``(T-1, J)`` in cm/s from world joints ``(T, V, 3)`` at their
    stamps."""
    steps = np.linalg.norm(np.diff(world[:, list(heels), :2], axis=0), axis=-1)
    return 100.0 * steps / (np.diff(stamps_ns) / 1e9)[:, None]


def footsteps_at_stamps(
    world: np.ndarray, stamps_ns: np.ndarray, heels: Sequence[int], gap_s: float, fps: float
) -> dict[str, Any] | None:
    """Footstep statistics over the gap-free segments (None when no heel ever stands still)."""
    speeds = [
        heel_speeds(world[s], stamps_ns[s], heels)
        for s in segments(stamps_ns, gap_s)
        if s.stop - s.start > 1
    ]
    if not speeds:
        return None
    try:
        stats = footstep_statistics(speeds, fps)
    except ValueError:
        return None
    stats.pop("curve")
    return stats


def tick_timing(stamps_ns: np.ndarray, nominal_fps: float) -> dict[str, Any]:
    """Tick count, rate and gaps (intervals longer than ``GAP_FACTOR`` nominal periods) of header
    stamps."""
    intervals = np.diff(stamps_ns) / 1e9
    limit = GAP_FACTOR / nominal_fps
    gaps = np.nonzero(intervals > limit)[0]
    result: dict[str, Any] = {
        "ticks": int(len(stamps_ns)),
        "duration_s": float((stamps_ns[-1] - stamps_ns[0]) / 1e9),
        "gap_limit_s": limit,
        "gaps": int(len(gaps)),
        "stamps_going_back": int((intervals <= 0).sum()),
        "first_gaps": [
            {"at_s": float((stamps_ns[i] - stamps_ns[0]) / 1e9), "interval_s": float(intervals[i])}
            for i in gaps[:10]
        ],
    }
    if len(intervals):
        positive = intervals[intervals > 0]
        result.update(
            rate_hz=float(1.0 / np.median(positive)) if len(positive) else math.nan,
            interval_ms_median=float(1e3 * np.median(intervals)),
            interval_ms_max=float(1e3 * intervals.max()),
        )
    return result


def latency_summary(track: CompletedTrack) -> dict[str, float] | None:
    """Receive time minus header stamp of the completed poses, ms: with a live recorder and stamps
    from the
    marker source's clock (same machine), the end-to-end latency from marker frame to recorded
    completion."""
    if track.received_ns is None or not len(track.received_ns):
        return None
    latency = (track.received_ns - track.stamps_ns) / 1e6
    return {
        "p50": float(np.percentile(latency, 50)),
        "p99": float(np.percentile(latency, 99)),
        "max": float(latency.max()),
    }


def _bones(
    world: np.ndarray,
    stamps_ns: np.ndarray,
    skeleton: Skeleton,
    reference: np.ndarray,
    gap_s: float,
) -> dict[str, float]:
    return bone_length_errors(
        [world[s] for s in segments(stamps_ns, gap_s)], skeleton.bones, reference
    )


def baseline_errors(
    world: np.ndarray,
    mask: np.ndarray,
    skeleton: Skeleton,
    fps: float,
    mean_pose: np.ndarray,
    ridge: RidgeCompletion | None,
) -> dict[str, dict[str, float]]:
    """Hold-last and (with ``ridge``) linear completion of the joined ground truth under the mask
    the
    completer reported, through the same streaming completer; filled-joint error summaries (cm)."""
    fillers = {"hold_last": HoldLastFiller(mean_pose)}
    if ridge is not None:
        fillers["linear"] = LinearFiller(ridge, mean_pose)
    config = CompletionConfig(num_futures=0)
    out = {}
    for name, filler in fillers.items():
        run = stream_clip(StreamingCompleter(skeleton, fps, filler, config), world, mask)
        summary = error_summary(filled_joint_errors(run.completed, world, mask))
        out[name] = {
            "filled_error_cm_mean": summary["mean_cm"],
            "filled_error_cm_p95": summary["p95_cm"],
            "filled_joints": int(summary["count"]),
        }
    return out


def future_scores(
    futures: FutureTrack, truth: GroundTruth, skeleton: Skeleton
) -> dict[str, Any] | None:
    """:class:`~graph_motion_glow_ros.core.future_eval.FutureScores` of recorded futures against
    the
    ground truth interpolated at each tick's stamp, the one before (one model period) and the H
    future
    offsets ``(h + 1) / fps``; ticks whose window leaves the ground truth or crosses a replay loop
    are
    skipped. None when no tick can be scored."""
    period_ns = 1e9 / truth.fps
    horizon = futures.samples.shape[2]
    offsets = np.round(np.arange(-1, horizon + 1) * period_ns).astype(np.int64)
    scores = FutureScores(truth.fps, skeleton.hips, skeleton.heels)
    contact = contact_height(truth.world, skeleton.heels)
    for stamp, samples in zip(futures.stamps_ns, futures.samples):
        ticks, world, _ = join_ground_truth(truth, stamp + offsets)
        nearest = np.clip(
            np.searchsorted(truth.stamps_ns, stamp + offsets), 0, len(truth.stamps_ns) - 1
        )
        if len(ticks) == len(offsets) and len(set(truth.passes[nearest].tolist())) == 1:
            scores.add(samples, world[2:], world[1], world[0], contact)
    return scores.summary() if scores.ticks else None


def evaluate_track(
    track: CompletedTrack,
    skeleton: Skeleton,
    truth: GroundTruth | None = None,
    nominal_fps: float = 20.0,
    mean_pose: np.ndarray | None = None,
    ridge: RidgeCompletion | None = None,
    futures: FutureTrack | None = None,
) -> dict[str, Any]:
    """Everything ``evaluate bag`` reports about one recorded completion (plain data)."""
    gap_s = GAP_FACTOR / nominal_fps
    timing = tick_timing(track.stamps_ns, nominal_fps)
    fps = timing.get("rate_hz", nominal_fps)
    fps = fps if math.isfinite(fps) else nominal_fps
    result: dict[str, Any] = {
        "messages": track.counts,
        "frame_id": track.frame_id,
        "timing": timing,
        "latency_ms": latency_summary(track),
        "observed_fraction": None if track.observed is None else float(track.observed.mean()),
    }
    if truth is None:
        reference = reference_bone_lengths(track.joints, skeleton.bones)
        result["bone_length_reference"] = "median bone lengths of the bag's completed poses"
    else:
        reference = reference_bone_lengths(truth.world, skeleton.bones)
        result["bone_length_reference"] = "median bone lengths of the ground truth"
    result["bone_lengths"] = _bones(track.joints, track.stamps_ns, skeleton, reference, gap_s)
    result["footsteps"] = footsteps_at_stamps(
        track.joints, track.stamps_ns, skeleton.heels, gap_s, fps
    )
    if truth is None:
        return result
    ticks, world, truth_mask = join_ground_truth(truth, track.stamps_ns)
    if not len(ticks):
        raise ValueError(
            "no tick stamp lies within the ground truth's time range: wrong file or clock?"
        )
    completed, stamps = track.joints[ticks], track.stamps_ns[ticks]
    observed = truth_mask if track.observed is None else track.observed[ticks]
    errors = error_summary(filled_joint_errors(completed, world, observed))
    comparison: dict[str, Any] = {
        "joined_ticks": int(len(ticks)),
        "filled_set": "ground-truth mask"
        if track.observed is None
        else "joints the cloud flags as not observed",
        "mask_agreement": float((observed == truth_mask).mean()),
        "model": {
            "filled_error_cm_mean": errors["mean_cm"],
            "filled_error_cm_p95": errors["p95_cm"],
            "filled_joints": int(errors["count"]),
            "passthrough_cm_max": observed_passthrough_error(completed, world, observed),
        },
        "ground_truth_bone_lengths": _bones(world, stamps, skeleton, reference, gap_s),
        "ground_truth_footsteps": footsteps_at_stamps(world, stamps, skeleton.heels, gap_s, fps),
    }
    if track.uncertainty is not None:
        comparison["calibration"] = calibration(
            completed, track.uncertainty[ticks], world, observed
        )
    if mean_pose is not None:
        comparison.update(
            baseline_errors(world, observed, skeleton, nominal_fps, mean_pose, ridge)
        )
    if futures is not None:
        comparison["futures"] = future_scores(futures, truth, skeleton)
        comparison["futures_skipped_clouds"] = futures.skipped
    result["ground_truth"] = comparison
    return result


def bag_baselines(
    skeleton: Skeleton,
    baseline_data: PreparedData | None,
    data_label: Any,
    loaded: LoadedModel | None,
) -> tuple[np.ndarray | None, RidgeCompletion | None, str]:
    """Mean pose, ridge and their source for the bag's baselines: ``baseline_data`` (ridge fitted
    on its
    train split, alphas on its val split) wins over a ridge stored in the checkpoint ``loaded``
    (payload
    key ``ridge``, RidgeCompletion.to_dict())."""
    if baseline_data is not None:
        ridge = fit_ridge(baseline_data)
        return (
            ridge.mean.reshape(skeleton.num_joints, 3),
            ridge,
            f"fitted on the train split of {data_label}",
        )
    if loaded is not None:
        if "ridge" in loaded.payload:
            ridge = RidgeCompletion.from_dict(loaded.payload["ridge"])
            return ridge.mean.reshape(skeleton.num_joints, 3), ridge, f"stored in {loaded.path}"
        return loaded.standardiser.pose_mean, None, f"{loaded.path} holds no ridge: hold-last only"
    return None, None, "no --baseline-data or --checkpoint: baselines skipped"


def summary(result: dict[str, Any]) -> str:
    """A few lines of text: timing, bones, errors against the ground truth, futures."""
    timing, bones = result["timing"], result["bone_lengths"]
    lines = [
        f"ticks {timing['ticks']} over {timing['duration_s']:.1f} s, "
        f"rate {cell(timing.get('rate_hz'))} Hz, "
        f"gaps {timing['gaps']} (> {1e3 * timing['gap_limit_s']:.0f} ms)",
        f"observed fraction {cell(result['observed_fraction'], 3)}; "
        f"bone RMSE {bones['rmse_cm']:.2f} cm, "
        f"σ {bones['sigma_cm']:.2f} cm",
    ]
    comparison = result.get("ground_truth")
    if comparison:
        for name in ("model", "hold_last", "linear"):
            if name in comparison:
                entry = comparison[name]
                lines.append(
                    f"{name}: filled-joint error {cell(entry['filled_error_cm_mean'])} cm mean, "
                    f"{cell(entry['filled_error_cm_p95'])} cm p95 "
                    f"({entry['filled_joints']} joints)"
                )
        futures = comparison.get("futures")
        if futures:
            world = futures["world"]
            lines.append(
                f"futures ({futures['ticks']} ticks, world): min-of-K ADE/FDE 1 s "
                f"{cell(world['samples']['ade_min_1s'])} / "
                f"{cell(world['samples']['fde_min_1s'])} cm, zero velocity "
                f"{cell(world['zero_velocity']['ade_1s'])} / "
                f"{cell(world['zero_velocity']['fde_1s'])} cm, "
                f"APD {cell(world['apd_cm'])} cm"
            )
    return "\n".join(lines)


# --------------------------------------------------------------------------- plot


def plot_strip(
    track: CompletedTrack,
    skeleton: Skeleton,
    path: str | Path,
    truth: GroundTruth | None = None,
    frames: int = 8,
) -> Path:
    """Side view (forward vs up, each frame in its own facing frame) of ``frames`` ticks spread
    over the
    bag, preferring ticks with filled joints: observed joints blue, filled orange, ground truth
    faint."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    count = len(track.stamps_ns)
    candidates = np.arange(count)
    if track.observed is not None and (~track.observed).any(axis=1).any():
        candidates = np.nonzero((~track.observed).any(axis=1))[0]
    chosen = candidates[
        np.round(np.linspace(0, len(candidates) - 1, min(frames, len(candidates)))).astype(int)
    ]
    root = estimate_root(track.joints, skeleton, 20.0, heading_time_constant_s=0.0)
    local = world_to_local(track.joints, root)
    truth_local = None
    if truth is not None:
        ticks, world, _ = join_ground_truth(truth, track.stamps_ns)
        truth_local = np.full_like(local, np.nan)
        truth_local[ticks] = world_to_local(world, root[ticks])
    top = float(np.nanmax(local[chosen][..., 2])) + 0.1
    figure, axes = plt.subplots(
        1, len(chosen), figsize=(1.5 * len(chosen), 3.2), sharey=True, squeeze=False
    )
    for axis, tick in zip(axes[0], chosen):
        observed = (
            np.ones(skeleton.num_joints, bool) if track.observed is None else track.observed[tick]
        )
        if truth_local is not None and np.isfinite(truth_local[tick]).all():
            for child, parent in skeleton.bones:
                axis.plot(
                    truth_local[tick, [child, parent], 0],
                    truth_local[tick, [child, parent], 2],
                    color="0.6",
                    alpha=0.4,
                    linewidth=3,
                )
        for child, parent in skeleton.bones:
            axis.plot(
                local[tick, [child, parent], 0],
                local[tick, [child, parent], 2],
                color="0.25",
                linewidth=1,
            )
        axis.scatter(
            local[tick, observed, 0],
            local[tick, observed, 2],
            s=12,
            color="tab:blue",
            label="observed",
        )
        axis.scatter(
            local[tick, ~observed, 0],
            local[tick, ~observed, 2],
            s=16,
            color="tab:orange",
            label="filled",
        )
        axis.set_title(
            f"t = {(track.stamps_ns[tick] - track.stamps_ns[0]) / 1e9:.2f} s", fontsize=8
        )
        axis.set_aspect("equal")
        axis.set_xlim(-0.6, 0.6)
        axis.set_ylim(-0.05, top)
        axis.set_xlabel("forward (m)", fontsize=7)
        axis.tick_params(labelsize=6)
    axes[0][0].set_ylabel("up (m)", fontsize=7)
    axes[0][0].legend(fontsize=6, loc="lower left")
    figure.suptitle(
        "completed poses (side view): observed blue, filled orange, ground truth grey", fontsize=9
    )
    figure.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path
