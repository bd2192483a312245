"""``bench --only tick``: the installed ``completer`` node as a separate process, fed a real clip
as
markers by a probe node of this process, timed from each marker frame's publication (its stamp) to
the receipt of its completed pose; the node's diagnostics, CPU and RSS over the measurement.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import os
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray, Twist
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Header
from trajectory_msgs.msg import MultiDOFJointTrajectory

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
from graph_motion_glow_ros.core.processes import ProcessStats, environment, running
from graph_motion_glow_ros.core.representation import clip_from_world, content_label
from graph_motion_glow_ros.ros import conversions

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
    untrained
    realtime STMG completion model (standardiser fitted on the bench clip) written to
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
    module;
    with the environment it needs."""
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


class TickProbe(Node):
    """Publishes a clip as markers (+ cmd_vel per model frame) and times the completer's
    answers."""

    def __init__(self, clip: ReplayClip, occlusion: str, **node_kwargs: Any) -> None:
        super().__init__("bench_tick", **node_kwargs)
        self.clip = clip
        self.mapping = MarkerMapping.load(DEFAULT_MAPPING, clip.skeleton)
        self.mask = scenario_mask(
            occlusion, clip.num_frames, clip.fps, clip.skeleton, np.random.default_rng(0)
        )
        reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.markers = self.create_publisher(PoseArray, "markers", reliable)
        self.commands = self.create_publisher(Twist, "cmd_vel", reliable)
        self.create_subscription(
            PoseArray, f"/{NODE_NAME}/completed_pose", self._on_pose, reliable
        )
        for (
            message_type,
            topic,
        ) in LOADED_OUTPUTS:  # a user recording everything: the node builds every output
            self.create_subscription(
                message_type, f"/{NODE_NAME}/{topic}", lambda _: None, reliable
            )
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, reliable)
        self._lock = threading.Lock()
        self._sent: set[int] = set()  # stamps of the published marker frames
        self.measuring = False
        self.latencies_ms: list[float] = []  # completions of a published frame, while measuring
        self.unmatched = (
            0  # completions stamped by extrapolation (no new frame since the tick before)
        )
        self.diagnostics: list[tuple[float, dict[str, str]]] = []  # (monotonic receipt, values)

    def _on_pose(self, msg: PoseArray) -> None:
        receipt = self.get_clock().now().nanoseconds
        stamp = Time.from_msg(msg.header.stamp).nanoseconds
        with self._lock:
            if not self.measuring:
                return
            if stamp in self._sent:
                self.latencies_ms.append((receipt - stamp) / 1e6)
            else:
                self.unmatched += 1

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name.endswith(NODE_NAME):
                with self._lock:
                    self.diagnostics.append(
                        (time.monotonic(), {kv.key: kv.value for kv in status.values})
                    )

    def set_measuring(self, on: bool) -> None:
        with self._lock:
            self.measuring = on

    def publish_until(self, stop: threading.Event, rate_hz: float) -> int:
        """Publish the clip in a loop at ``rate_hz`` (stamp = publication time) until ``stop``;
        frames sent."""
        clip, sent = self.clip, 0
        frames = sample_frames(clip.num_frames, clip.fps, rate_hz, 1.0)
        positions, nearest = interpolate(clip.world, frames), nearest_frame(frames)
        header, previous = Header(frame_id="world"), -1
        started = time.monotonic()
        while not stop.wait(max(0.0, started + sent / rate_hz - time.monotonic())):
            i = sent % len(frames)
            if nearest[i] != previous:
                forward, left, yaw = clip.controls[nearest[i]]
                twist = Twist()
                twist.linear.x, twist.linear.y, twist.angular.z = (
                    float(forward),
                    float(left),
                    float(yaw),
                )
                self.commands.publish(twist)
                previous = nearest[i]
            stamp = self.get_clock().now().nanoseconds
            header.stamp = Time(nanoseconds=stamp).to_msg()
            with self._lock:
                self._sent.add(stamp)
            self.markers.publish(
                conversions.observation_to_pose_array(
                    header, positions[i], self.mask[nearest[i]], self.mapping
                )
            )
            sent += 1
        return sent


def tick_summary(probe: TickProbe, started: float, ended: float) -> Row:
    """Latency percentiles of the measurement and the node's diagnostics over it."""
    latencies = np.asarray(probe.latencies_ms)
    before = [v for t, v in probe.diagnostics if t <= started]
    during = [
        v for t, v in probe.diagnostics if started + 1.0 < t <= ended + 1.0
    ]  # windows inside the run
    if not during:
        raise RuntimeError("bench tick: no diagnostics from the completer during the measurement")
    counter = lambda values, key: int(values[-1][key]) if values else 0  # noqa: E731
    maxima = np.array([float(v["inference_ms_max"]) for v in during])
    return {
        "p50_ms": float(np.percentile(latencies, 50)) if latencies.size else float("nan"),
        "p99_ms": float(np.percentile(latencies, 99)) if latencies.size else float("nan"),
        "max_ms": float(latencies.max()) if latencies.size else float("nan"),
        "ticks": int(latencies.size + probe.unmatched),
        "extrapolated": probe.unmatched,
        "skipped": counter(during, "skipped_ticks") - counter(before, "skipped_ticks"),
        "degraded": counter(during, "degraded_ticks") - counter(before, "degraded_ticks"),
        "min_num_futures": min(int(v["num_futures"]) for v in during),
        "inference_mean_ms": float(np.mean([float(v["inference_ms_mean"]) for v in during])),
        # each 1 s window's maximum bounds its ticks, so this bounds the per-tick p99 from above
        "inference_p99_ms": float(np.percentile(maxima, 99)),
        "inference_max_ms": float(maxima.max()),
        "input_rate_hz": float(np.mean([float(v["input_rate_hz"]) for v in during])),
        "model_id": during[-1]["model_id"],
    }


@contextlib.contextmanager
def spinning(clip: ReplayClip, occlusion: str, ros_env: dict[str, str]) -> Iterator[TickProbe]:
    """A :class:`TickProbe` in its own rclpy context of ``ros_env``'s domain, spun in a thread."""
    context = rclpy.Context()
    with environment(**ros_env):
        rclpy.init(context=context)
    probe = TickProbe(clip, occlusion, context=context)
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
    """Markers for ``--warmup`` + ``--duration`` s once the node is up; the summary of the measured
    part."""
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
    while not any(t > ended for t, _ in probe.diagnostics) and time.monotonic() < deadline:
        time.sleep(0.05)
    row = tick_summary(probe, started, ended)
    row.update(
        rss_mb=max(rss),
        cpu_percent=100.0 * (cpu_ended - cpu_started) / (ended - started),
        duration_s=ended - started,
    )
    return row


def bench_tick(args: argparse.Namespace) -> list[Row]:
    """The installed completer as a separate process at 20 Hz, fed markers at ``--marker-rate`` by
    this
    process; latency from a frame's publication (its stamp) to the receipt of its completed pose.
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
        for assignment in args.node_param:
            command += ["-p", assignment]
        node_env.update(ros_env, OMP_NUM_THREADS=str(args.threads))
        log_path = Path(tmp) / "completer.log"
        with spinning(clip, args.occlusion, ros_env) as probe, running(
            command, node_env, log_path
        ) as node:
            row = measure_tick(probe, node, log_path, args)
    row.update(
        {
            "marker_rate_hz": args.marker_rate,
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
        "--node-param",
        action="append",
        default=[],
        metavar="NAME:=VALUE",
        help="a completer parameter, e.g. traced:=false (repeatable)",
    )
    tick.add_argument(
        "--domain-id", type=int, help="ROS_DOMAIN_ID of the run (default: private, from the pid)"
    )
