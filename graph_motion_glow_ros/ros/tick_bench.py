"""``bench --only tick``: the installed ``completer`` node as a separate process, fed a real clip
as markers by a probe node of this process, timed from each marker frame's publication (its stamp)
to the receipt of its completed pose; the node's diagnostics, CPU and RSS over the measurement.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import os
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray, Twist
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2
from trajectory_msgs.msg import MultiDOFJointTrajectory
from visualization_msgs.msg import MarkerArray

from graph_motion_glow_ros.core.benchmarks import Row
from graph_motion_glow_ros.core.checkpoint import untrained_checkpoint
from graph_motion_glow_ros.core.clips import (
    ReplayClip,
    interpolate,
    load_clip,
    nearest_frame,
    sample_frames,
)
from graph_motion_glow_ros.core.completer_parameters import NODE_NAME
from graph_motion_glow_ros.core.completion import BUNDLED_MODEL
from graph_motion_glow_ros.core.dataset import load_prepared
from graph_motion_glow_ros.core.marker_mapping import DEFAULT_MAPPING, MarkerMapping
from graph_motion_glow_ros.core.masking import scenario_mask
from graph_motion_glow_ros.core.model import ModelConfig
from graph_motion_glow_ros.core.processes import ProcessStats, busy_processes, environment, running
from graph_motion_glow_ros.core.representation import clip_from_world, content_label
from graph_motion_glow_ros.ros.marker_template import frame_serializer

PACKAGE_PARENT = Path(__file__).resolve().parents[2]
SAMPLES_DIR = PACKAGE_PARENT / "graph_motion_glow_ros" / "samples"
SHARED_TICK_CLIP = (
    PACKAGE_PARENT.parent
    / "shared"
    / "data"
    / "bandai-namco-locomotion"
    / "dataset-2"
    / "dataset-2_walk_active_001.bvh"
)
# outputs the probe subscribes to besides the completed pose (docs/ros.md; RViz markers excluded)
LOADED_OUTPUTS = (
    (PointCloud2, "completed_cloud"),
    (PointCloud2, "future/samples"),
    (MultiDOFJointTrajectory, "future/mean"),
)


def default_tick_clip() -> Path | None:
    """The bundled sample clips (``samples/``), else the Bandai walk next to a source checkout."""
    samples = sorted(SAMPLES_DIR.glob("*.bvh")) + sorted(SAMPLES_DIR.glob("*.npz"))
    if samples:
        return samples[0]
    return SHARED_TICK_CLIP if SHARED_TICK_CLIP.is_file() else None


def tick_model(
    checkpoint: Path | None, clip: ReplayClip, directory: Path
) -> tuple[Path, str, str]:
    """(checkpoint path, source, description): ``--checkpoint``, else the bundled model, else an
    untrained realtime STMG completion model (standardiser fitted on the bench clip) written to
    ``directory``.
    """
    if checkpoint is not None:
        return checkpoint, "checkpoint", str(checkpoint)
    if BUNDLED_MODEL.is_file():
        return BUNDLED_MODEL, "bundled", f"bundled {BUNDLED_MODEL}"
    skeleton = clip.skeleton
    config = ModelConfig.from_preset(
        "realtime",
        "stmg",
        num_joints=skeleton.num_joints,
        mask_aware=True,
        condition_on_current=True,
    )
    local = clip_from_world(clip.world, skeleton, clip.fps, clip.name, content_label(clip.name))
    path = untrained_checkpoint(
        directory / "stmg_realtime_untrained.pt", config, [local], skeleton, "realtime"
    )
    return (
        path,
        "untrained",
        f"untrained realtime STMG (freshly initialised, no {BUNDLED_MODEL.name} bundled)",
    )


def completer_command() -> tuple[list[str], dict[str, str]]:
    """The installed ``completer`` executable (what ``ros2 run`` starts), else this package's
    module; with the environment it needs."""
    try:
        from ament_index_python.packages import get_package_prefix

        installed = (
            Path(get_package_prefix("graph_motion_glow_ros"))
            / "lib"
            / "graph_motion_glow_ros"
            / "completer"
        )
        if installed.is_file():
            return [str(installed)], dict(os.environ)
    except Exception:  # noqa: BLE001 - ament index absent or package not installed
        pass
    path = os.pathsep.join(filter(None, [str(PACKAGE_PARENT), os.environ.get("PYTHONPATH")]))
    return [sys.executable, "-m", "graph_motion_glow_ros.completer"], {
        **os.environ,
        "PYTHONPATH": path,
    }


def stamp_of(data: bytes) -> int:
    """The header stamp (ns) of a CDR-serialized message that starts with a std_msgs/Header."""
    order = "<" if data[1] == 1 else ">"
    sec, nanosec = struct.unpack_from(order + "iI", data, 4)
    return sec * 1_000_000_000 + nanosec


def cloud_height_of(data: bytes) -> int:
    """The ``height`` of a CDR-serialized sensor_msgs/PointCloud2 (for ``~/future/samples``: K)."""
    order = "<" if data[1] == 1 else ">"
    (frame_id_length,) = struct.unpack_from(order + "I", data, 12)
    offset = 16 + frame_id_length
    offset += -(offset - 4) % 4  # CDR aligns the uint32 to 4 bytes after the 4-byte encapsulation
    (height,) = struct.unpack_from(order + "I", data, offset)
    return int(height)


@dataclass
class Timings:
    """What the probe saw: frames sent and answered, futures, diagnostics."""

    sent: set[int] = field(default_factory=set)  # stamps of the frames published while measuring
    completed: set[int] = field(default_factory=set)  # of those, the ones a completion came for
    completion_ms: list[float] = field(default_factory=list)  # frame publication -> its pose
    # the same, to the pose's reception in the middleware (before this process's executor)
    received_ms: list[float] = field(default_factory=list)
    unmatched: int = 0  # completions stamped by extrapolation (no new frame since the tick)
    futures_ms: list[float] = field(default_factory=list)  # stamp -> futures receipt
    futures_at: list[float] = field(default_factory=list)  # monotonic receipts of futures
    futures_k: list[int] = field(default_factory=list)  # samples in each futures message
    diagnostics: list[tuple[float, dict[str, str]]] = field(default_factory=list)


class TickProbe(Node):
    """Publishes a clip as markers (+ cmd_vel per model frame) and times the completer's answers
    (serialized subscriptions: the probe spends as little of the shared CPU as it can)."""

    def __init__(
        self, clip: ReplayClip, occlusion: str, marker_type: str, mapping: str, **node_kwargs: Any
    ) -> None:
        super().__init__("bench_tick", **node_kwargs)
        self.clip = clip
        self.mapping = MarkerMapping.load(mapping, clip.skeleton)
        self.marker_type = marker_type
        # source frames serialized without message objects, as a mocap driver in C++ would send
        self._frame = frame_serializer(marker_type, "world", self.mapping)
        self.mask = scenario_mask(
            occlusion, clip.num_frames, clip.fps, clip.skeleton, np.random.default_rng(0)
        )
        reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        marker_msg = PoseArray if marker_type == "posearray" else MarkerArray
        self.markers = self.create_publisher(marker_msg, "markers", reliable)
        self.commands = self.create_publisher(Twist, "cmd_vel", reliable)
        topic = f"/{NODE_NAME}/"
        self.create_subscription(
            PoseArray, topic + "completed_pose", self._on_pose, reliable, raw=True
        )
        self.create_subscription(
            PointCloud2, topic + "future/samples", self._on_futures, reliable, raw=True
        )
        for message_type, name in LOADED_OUTPUTS:  # a user recording everything
            self.create_subscription(
                message_type, topic + name, lambda _: None, reliable, raw=True
            )
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, reliable)
        self._lock = threading.Lock()
        self.measuring = False
        self.seen = Timings()

    def _on_pose(self, data: bytes, info: dict[str, int]) -> None:
        receipt, stamp = self.get_clock().now().nanoseconds, stamp_of(data)
        received = int(info.get("received_timestamp", 0))  # 0: the middleware does not tell
        with self._lock:
            if stamp in self.seen.sent:
                self.seen.completed.add(stamp)
                self.seen.completion_ms.append((receipt - stamp) / 1e6)
                if received > 0:
                    self.seen.received_ms.append((received - stamp) / 1e6)
            elif self.measuring:
                self.seen.unmatched += 1

    def _on_futures(self, data: bytes) -> None:
        receipt, stamp = self.get_clock().now().nanoseconds, stamp_of(data)
        with self._lock:
            if self.measuring:
                self.seen.futures_ms.append((receipt - stamp) / 1e6)
                self.seen.futures_at.append(time.monotonic())
                self.seen.futures_k.append(cloud_height_of(data))

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name.endswith(NODE_NAME):
                values = {kv.key: kv.value for kv in status.values}
                with self._lock:
                    self.seen.diagnostics.append((time.monotonic(), values))

    def set_measuring(self, on: bool) -> None:
        with self._lock:
            self.measuring = on

    def _command(self, control: np.ndarray) -> None:
        twist = Twist()
        twist.linear.x, twist.linear.y, twist.angular.z = (float(v) for v in control)
        self.commands.publish(twist)

    def publish_until(self, stop: threading.Event, rate_hz: float) -> int:
        """Publish the clip in a loop at ``rate_hz`` (stamp = publication time) until ``stop``;
        frames sent."""
        clip, sent, previous = self.clip, 0, -1
        frames = sample_frames(clip.num_frames, clip.fps, rate_hz, 1.0)
        positions, nearest = interpolate(clip.world, frames), nearest_frame(frames)
        started = time.monotonic()
        while not stop.wait(max(0.0, started + sent / rate_hz - time.monotonic())):
            i = sent % len(frames)
            if nearest[i] != previous:
                self._command(clip.controls[nearest[i]])
                previous = nearest[i]
            stamp = self.get_clock().now().nanoseconds
            message = self._frame(stamp, positions[i], self.mask[nearest[i]])
            with self._lock:
                if self.measuring:
                    self.seen.sent.add(stamp)
            self.markers.publish(message)
            sent += 1
        return sent


def percentiles(values: list[float], prefix: str) -> Row:
    """``{prefix}p50_ms``, ``p99_ms`` and ``max_ms`` of ``values`` (NaN when empty)."""
    data = np.asarray(values, dtype=float)
    if not data.size:
        return {f"{prefix}{k}_ms": float("nan") for k in ("p50", "p99", "max")}
    p50, p99 = np.percentile(data, [50, 99])
    return {
        f"{prefix}p50_ms": float(p50),
        f"{prefix}p99_ms": float(p99),
        f"{prefix}max_ms": float(data.max()),
    }


def tick_summary(seen: Timings, started: float, ended: float) -> Row:
    """Completion and futures latency percentiles of the measurement, the fraction of the frames
    sent that were completed, and the node's diagnostics over it."""
    before = [v for t, v in seen.diagnostics if t <= started]
    during = [v for t, v in seen.diagnostics if started + 1.0 < t <= ended + 1.0]  # inside
    if not during:
        raise RuntimeError("bench tick: no diagnostics from the completer during the measurement")

    def total(key: str) -> int:
        return int(during[-1][key]) - (int(before[-1][key]) if before else 0)

    def mean(key: str) -> float:
        return float(np.mean([float(v[key]) for v in during]))

    maxima = np.array([float(v["inference_ms_max"]) for v in during])
    intervals = np.diff(seen.futures_at) * 1e3
    full_k = max(seen.futures_k, default=0)
    full = [ms for ms, k in zip(seen.futures_ms, seen.futures_k, strict=True) if k == full_k]
    return {
        **percentiles(seen.completion_ms, ""),
        **percentiles(seen.received_ms, "received_"),
        "frames_sent": len(seen.sent),
        "completed_fraction": len(seen.completed & seen.sent) / max(1, len(seen.sent)),
        **percentiles(seen.futures_ms, "futures_"),
        "futures_interval_p99_ms": float(np.percentile(intervals, 99)) if intervals.size else 0.0,
        # the ticks whose futures came with all K samples, and their latency
        "futures_full_k": full_k,
        "futures_full_fraction": len(full) / max(1, len(seen.futures_k)),
        **percentiles(full, "futures_full_"),
        "futures_lane_ms_mean": mean("futures_ms_mean"),
        "futures_lane_ms_max": max(float(v["futures_ms_max"]) for v in during),
        "ticks": len(seen.futures_ms) if seen.futures_ms else len(seen.completion_ms),
        "extrapolated": seen.unmatched,
        "skipped": total("skipped_ticks"),
        "skipped_frames": total("skipped_frames"),
        "missed_frames": total("missed_frames"),  # by the stamps of the frames the node took
        "degraded": total("degraded_ticks"),
        "min_num_futures": min(int(v["num_futures"]) for v in during),
        "inference_mean_ms": mean("inference_ms_mean"),
        # each 1 s window's maximum bounds its ticks, so this bounds the per-tick p99 from above
        "inference_p99_ms": float(np.percentile(maxima, 99)),
        "inference_max_ms": float(maxima.max()),
        "input_rate_hz": mean("input_rate_hz"),
        "completion_rate_hz": mean("completion_rate_hz"),
        # inside the node: a frame's arrival in its callback -> its completion published
        "node_completion_ms_mean": mean("completion_ms_mean"),
        "node_completion_ms_max": max(float(v["completion_ms_max"]) for v in during),
        "model_id": during[-1]["model_id"],
    }


@contextlib.contextmanager
def spinning(
    clip: ReplayClip, args: argparse.Namespace, ros_env: dict[str, str]
) -> Iterator[TickProbe]:
    """A :class:`TickProbe` in its own rclpy context of ``ros_env``'s domain, spun in a thread."""
    context = rclpy.Context()
    with environment(**ros_env):
        rclpy.init(args=[], context=context)  # the bench's own options are not ROS arguments
    probe = TickProbe(clip, args.occlusion, args.marker_type, args.marker_mapping, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(probe)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        yield probe
    finally:
        executor.shutdown()
        probe.destroy_node()
        context.try_shutdown()
        spinner.join(5.0)


def measure_tick(
    probe: TickProbe, node: subprocess.Popen, log_path: Path, args: argparse.Namespace
) -> Row:
    """Markers for ``--warmup`` + ``--duration`` s once the node is up;
    the summary of the measured part."""
    deadline = time.monotonic() + 60.0
    while (
        probe.markers.get_subscription_count() == 0
        or probe.count_publishers(f"/{NODE_NAME}/completed_pose") == 0
    ):
        if node.poll() is not None or time.monotonic() > deadline:
            raise RuntimeError(
                f"bench tick: the completer did not come up: {log_path.read_text().strip()}"
            )
        time.sleep(0.1)
    stats, stop = ProcessStats(node.pid), threading.Event()
    gc.collect()
    # the probe's own full collections (~100 ms with torch loaded) would delay markers and receipts
    gc.freeze()
    publisher = threading.Thread(
        target=probe.publish_until, args=(stop, args.marker_rate), daemon=True
    )
    publisher.start()
    try:
        time.sleep(args.warmup)
        probe.set_measuring(True)
        started, cpu_started, rss = time.monotonic(), stats.cpu_s(), [stats.rss_mb()]
        while time.monotonic() < started + args.duration:
            time.sleep(min(1.0, max(0.0, started + args.duration - time.monotonic())))
            rss.append(stats.rss_mb())
        ended, cpu_ended = time.monotonic(), stats.cpu_s()
        probe.set_measuring(False)
    finally:
        stop.set()
        publisher.join()
    deadline = time.monotonic() + 2.0  # the diagnostics window that holds the last measured ticks
    while not any(t > ended for t, _ in probe.seen.diagnostics) and time.monotonic() < deadline:
        time.sleep(0.05)
    row = tick_summary(probe.seen, started, ended)
    row.update(
        rss_mb=max(rss),
        cpu_percent=100.0 * (cpu_ended - cpu_started) / (ended - started),
        duration_s=ended - started,
    )
    return row


def bench_tick(args: argparse.Namespace) -> list[Row]:
    """The installed completer as a separate process at 20 Hz, fed markers at ``--marker-rate`` by
    this process; latency from a frame's publication (its stamp) to the receipt of its completed
    pose.
    """
    clip_path = args.clip or default_tick_clip()
    if clip_path is None:
        raise SystemExit(
            "bench: error: no clip for the tick part: pass --clip FILE (.bvh or prepared .npz)"
        )
    clip_name = args.clip_name
    if clip_name is None and clip_path.suffix.lower() == ".npz":
        clip_name = load_prepared(clip_path).clips[0].name
    clip = load_clip(clip_path, clip_name)
    domain = str(args.domain_id if args.domain_id is not None else 101 + os.getpid() % 100)
    ros_env = {"ROS_DOMAIN_ID": domain, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    with tempfile.TemporaryDirectory(prefix="bench_tick_") as tmp:
        model_path, source, description = tick_model(args.checkpoint, clip, Path(tmp))
        command, node_env = completer_command()
        command += ["--ros-args", "-p", f"model_path:={model_path}"]
        command += ["-p", f"marker_type:={args.marker_type}"]
        command += ["-p", f"marker_mapping:={args.marker_mapping}"]
        for assignment in args.node_param:
            command += ["-p", assignment]
        node_env.update(ros_env, OMP_NUM_THREADS=str(args.threads))
        log_path = Path(tmp) / "completer.log"
        with spinning(clip, args, ros_env) as probe, running(command, node_env, log_path) as node:
            with busy_processes(args.load):
                row = measure_tick(probe, node, log_path, args)
    row.update(
        {
            "marker_rate_hz": args.marker_rate,
            "marker_type": args.marker_type,
            "marker_mapping": args.marker_mapping,
            "load_processes": args.load,
            "occlusion": args.occlusion,
            "node_threads": args.threads,
            "node_parameters": list(args.node_param),
            "model": description,
            "model_source": source,
            "clip": f"{clip_path}" + (f":{clip_name}" if clip_name else ""),
            "node_command": " ".join(command),
        }
    )
    return [row]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``bench`` that only the tick part uses."""
    tick = parser.add_argument_group(
        "tick", "the completer node end to end (its torch threads: --threads)"
    )
    tick.add_argument("--duration", type=float, default=60.0, help="measured seconds (default 60)")
    tick.add_argument(
        "--warmup", type=float, default=5.0, help="seconds of markers before measuring (default 5)"
    )
    tick.add_argument(
        "--checkpoint",
        type=Path,
        help="model file (default: the bundled model if present, else "
        "an untrained realtime STMG written to a temporary file)",
    )
    tick.add_argument(
        "--clip",
        type=Path,
        help="clip published as markers (.bvh or prepared .npz; default: the "
        "bundled samples, else the Bandai walk of ../shared/data)",
    )
    tick.add_argument("--clip-name", help="clip of a prepared .npz (default: its first)")
    tick.add_argument(
        "--occlusion", default="RA", help="core.masking scenario of the markers (default RA)"
    )
    tick.add_argument(
        "--marker-rate", type=float, default=200.0, help="marker frames per second (default 200)"
    )
    tick.add_argument(
        "--marker-type",
        choices=("posearray", "markerarray"),
        default="posearray",
        help="message type of the markers (default posearray)",
    )
    tick.add_argument(
        "--marker-mapping",
        default=DEFAULT_MAPPING,
        help="config/markers/<name>.yaml or a YAML path, e.g. markers39_mm_yup for 39 markers in "
        f"mm, Y up (default {DEFAULT_MAPPING})",
    )
    tick.add_argument(
        "--load",
        type=int,
        default=0,
        metavar="N",
        help="N busy-loop processes beside the node for the whole measurement (default 0)",
    )
    tick.add_argument(
        "--node-param",
        action="append",
        default=[],
        metavar="NAME:=VALUE",
        help="a completer parameter, e.g. traced:=false (repeatable)",
    )
    tick.add_argument(
        "--domain-id", type=int, help="ROS_DOMAIN_ID of the run (default: private, from the pid)"
    )
