"""The ``replay`` tool: publish a clip as live motion capture, with chosen occlusions.

The clip (a BVH file, or one clip of a prepared ``.npz``) is taken at the model rate,
in world coordinates (metres, REP 103), and published on ``markers`` at ``--rate``
(linear interpolation between model frames), with stamps on a regular grid from the
node clock and a random publication delay of up to ``--jitter-ms`` (arrival jitter of
a real system).  ``cmd_vel`` (Twist) carries the clip's controls whenever the nearest
model frame changes (with ``--cmd-vel-window`` their mean over the latest or, with
``--cmd-vel-ahead``, the next seconds, as ``evaluate stream`` passes them).  Occlusions
come from ``core.masking.scenario_mask`` at the model rate; a sample is observed where its
nearest model frame is.

``--ground-truth OUT.npz`` records what was played so offline evaluation can join on
stamps: per model frame the world joints, the mask, the controls and the stamp of that
frame's instant; per published sample its stamp and fractional frame position.
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from geometry_msgs.msg import PoseArray, Twist
from rclpy.publisher import Publisher
from rclpy.qos import QoSProfile, ReliabilityPolicy
from visualization_msgs.msg import MarkerArray

from graph_motion_glow_ros.core.clips import (
    ReplayClip,
    interpolate,
    load_clip,
    nearest_frame,
    sample_frames,
)
from graph_motion_glow_ros.core.marker_mapping import DEFAULT_MAPPING, MarkerMapping
from graph_motion_glow_ros.core.masking import scenario_mask
from graph_motion_glow_ros.core.representation import mean_controls
from graph_motion_glow_ros.ros import bag_player
from graph_motion_glow_ros.ros.marker_template import frame_serializer
from graph_motion_glow_ros.ros.playback import FLUSH_TIMEOUT_S, Playback, play
from graph_motion_glow_ros.ros.spinning import init_with_stop_event


@dataclass
class GroundTruth:
    """What was played; arrays grow per pass."""

    joints: list = field(default_factory=list)  # (T, V, 3) per pass
    masks: list = field(default_factory=list)  # (T, V) per pass
    frame_stamps: list = field(default_factory=list)  # (T,) int64 ns per pass
    sample_stamps: list = field(default_factory=list)  # int ns per published sample
    # int ns: node clock right after its publication
    sample_published: list = field(default_factory=list)
    sample_frames: list = field(default_factory=list)  # float per published sample
    sample_passes: list = field(default_factory=list)  # int per published sample

    def save(self, path: Path, clip: ReplayClip, meta: dict[str, Any]) -> None:
        """Model frames up to the last published sample, and every sample; written atomically."""
        passes, count, v = len(self.joints), clip.num_frames, clip.skeleton.num_joints
        frame_index = np.tile(np.arange(count), passes)
        pass_index = np.repeat(np.arange(passes), count)
        played = np.ones(passes * count, dtype=bool)
        if self.sample_passes:
            played &= (pass_index < self.sample_passes[-1]) | (
                frame_index <= self.sample_frames[-1] + 1e-9
            )

        def per_frame(items: list, empty_shape: tuple[int, ...]) -> np.ndarray:
            return np.concatenate(items)[played] if items else np.zeros(empty_shape)

        arrays = {
            "joints": per_frame(self.joints, (0, v, 3)),
            "masks": per_frame(self.masks, (0, v)).astype(bool),
            "stamps_ns": per_frame(self.frame_stamps, (0,)).astype(np.int64),
            "controls": per_frame([clip.controls] * passes, (0, 3)),
            "frames": frame_index[played],
            "passes": pass_index[played],
            "sample_stamps_ns": np.asarray(self.sample_stamps, dtype=np.int64),
            "sample_published_ns": np.asarray(self.sample_published, dtype=np.int64),
            "sample_frames": np.asarray(self.sample_frames, dtype=np.float64),
            "sample_passes": np.asarray(self.sample_passes, dtype=np.int64),
            "joint_names": np.array(clip.skeleton.joints, dtype=np.str_),
            "fps": np.float64(clip.fps),
            **{key: np.asarray(value) for key, value in meta.items()},
        }
        path.parent.mkdir(parents=True, exist_ok=True)
        temporary = path.with_name(path.name + ".tmp")
        with open(temporary, "wb") as handle:
            np.savez(handle, **arrays)
        os.replace(temporary, path)


class Replayer(Playback):
    """Publishes one clip on ``markers`` and ``cmd_vel``."""

    def __init__(self, clip: ReplayClip, args: argparse.Namespace, **node_kwargs: Any) -> None:
        super().__init__("replay", **node_kwargs)
        self.clip, self.args = clip, args
        self.mapping = MarkerMapping.load(args.marker_mapping, clip.skeleton)
        self.rng = np.random.default_rng(args.seed)
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        # frames serialized without message objects: 39 markers at 240 Hz stay cheap
        self._frame = frame_serializer(args.marker_type, args.frame_id, self.mapping)
        marker_msg = MarkerArray if args.marker_type == "markerarray" else PoseArray
        self.markers_pub = self.create_publisher(marker_msg, "markers", qos)
        self.cmd_vel_pub = self.create_publisher(Twist, "cmd_vel", qos)
        self.truth = GroundTruth()

    def outputs(self) -> list[Publisher]:
        return [self.markers_pub, self.cmd_vel_pub]

    def published(self, sent: int) -> str:
        return f"published {sent} marker frames of {self.clip.name}"

    def unacknowledged(self) -> str:
        return f"some frames were not acknowledged by a subscriber within {FLUSH_TIMEOUT_S} s"

    def finish(self) -> None:
        """Write what was played to ``--ground-truth`` (if given)."""
        args = self.args
        if args.ground_truth is not None:
            meta = {
                "clip_name": self.clip.name,
                "source": str(args.clip),
                "scenario": args.occlusion,
                "rate": args.rate,
                "speed": args.speed,
                "marker_type": args.marker_type,
                "frame_id": args.frame_id,
                "cmd_vel_window_s": args.cmd_vel_window,
                "cmd_vel_ahead": args.cmd_vel_ahead,
            }
            self.truth.save(args.ground_truth, self.clip, meta)

    def _publish_control(self, frame: int) -> None:
        forward, left, yaw = self.clip.controls[frame] * self.args.speed
        twist = Twist()
        twist.linear.x, twist.linear.y, twist.angular.z = float(forward), float(left), float(yaw)
        self.cmd_vel_pub.publish(twist)

    def run(self, stop: threading.Event) -> int:
        """Publish until the clip ends (or forever with --loop), ``--duration`` or ``stop``;
        samples sent."""
        args, clip = self.args, self.clip
        frames = sample_frames(clip.num_frames, clip.fps, args.rate, args.speed)
        nearest = nearest_frame(frames)
        stamp0 = self.get_clock().now().nanoseconds
        started = time.monotonic()
        end = started + args.duration if args.duration > 0 else float("inf")
        sent, passes = 0, 0
        while not stop.is_set() and (passes == 0 or args.loop):
            mask = scenario_mask(
                args.occlusion, clip.num_frames, clip.fps, clip.skeleton, self.rng
            )
            pass_start_ns = stamp0 + int(round(sent / args.rate * 1e9))
            self.truth.joints.append(clip.world)
            self.truth.masks.append(mask)
            self.truth.frame_stamps.append(
                pass_start_ns
                + np.round(np.arange(clip.num_frames) / clip.fps / args.speed * 1e9).astype(
                    np.int64
                )
            )
            positions = interpolate(clip.world, frames)
            previous_frame = -1
            for i in range(len(frames)):
                due = started + sent / args.rate + self.rng.uniform(0.0, args.jitter_ms / 1000.0)
                if due > end or stop.wait(max(0.0, due - time.monotonic())):
                    stop.set()
                    break
                stamp = stamp0 + int(round(sent / args.rate * 1e9))
                if nearest[i] != previous_frame:
                    self._publish_control(nearest[i])
                    previous_frame = nearest[i]
                self.markers_pub.publish(self._frame(stamp, positions[i], mask[nearest[i]]))
                self.truth.sample_stamps.append(stamp)
                self.truth.sample_published.append(self.get_clock().now().nanoseconds)
                self.truth.sample_frames.append(float(frames[i]))
                self.truth.sample_passes.append(passes)
                sent += 1
            passes += 1
        return sent


def add_command_arguments(parser: argparse.ArgumentParser) -> None:
    """The options that turn the clip's controls into the ``cmd_vel`` published."""
    parser.add_argument(
        "--cmd-vel-window",
        type=float,
        default=0.0,
        metavar="S",
        help="cmd_vel = the clip's controls averaged over the latest S seconds, a command "
        "without the stride's sway (default 0: each frame's own control)",
    )
    parser.add_argument(
        "--cmd-vel-ahead",
        action="store_true",
        help="with --cmd-vel-window: average the next S seconds instead, the command the "
        "clip's motion follows (a steered performer's cmd_vel)",
    )


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``replay``."""
    parser = argparse.ArgumentParser(prog="replay", description=__doc__.split("\n\n")[0])
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--clip", type=Path, help=".bvh file or prepared .npz")
    source.add_argument(
        "--bag",
        type=Path,
        help="rosbag2 of markers and cmd_vel (mcap or sqlite3), played "
        "with its recorded timing (options below)",
    )
    parser.add_argument("--clip-name", help="clip of a prepared .npz with several clips")
    parser.add_argument(
        "--rate", type=float, default=200.0, help="marker rate in Hz (default 200)"
    )
    parser.add_argument(
        "--jitter-ms", type=float, default=2.0, help="random publication delay, ms (default 2)"
    )
    parser.add_argument(
        "--speed", type=float, default=1.0, help="playback speed factor (default 1)"
    )
    parser.add_argument("--loop", action="store_true", help="start over at the end of the clip")
    parser.add_argument(
        "--duration", type=float, default=0.0, help="stop after this many seconds (0 = clip end)"
    )
    parser.add_argument(
        "--occlusion",
        default="none",
        help="core.masking scenario, e.g. RA, RA+LL, R4M, RA/bursts, total_loss:5 (default none)",
    )
    add_command_arguments(parser)
    parser.add_argument("--marker-type", choices=("posearray", "markerarray"), default="posearray")
    parser.add_argument(
        "--marker-mapping",
        default=DEFAULT_MAPPING,
        help="config/markers/<name>.yaml or a YAML path: the source's slots, units and up axis",
    )
    parser.add_argument("--frame-id", default="world")
    parser.add_argument("--seed", type=int, default=0, help="occlusion and jitter seed")
    parser.add_argument("--ground-truth", type=Path, help="write what was played to this .npz")
    parser.add_argument(
        "--wait-for-subscribers",
        type=int,
        default=0,
        metavar="N",
        help="wait (up to 30 s) until markers and cmd_vel have N subscribers each",
    )
    bag_player.add_arguments(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Replay the clip that ``argv`` names until it ends or shutdown; the exit status."""
    argv = sys.argv[1:] if argv is None else argv
    args = build_parser().parse_args(rclpy.utilities.remove_ros_args(argv))
    if args.rate <= 0 or args.speed <= 0 or args.jitter_ms < 0 or args.cmd_vel_window < 0:
        print(
            "replay: error: --rate and --speed must be positive, --jitter-ms and "
            "--cmd-vel-window non-negative",
            file=sys.stderr,
        )
        return 2
    if args.bag is not None:
        return bag_player.main(args, argv)
    try:
        clip = load_clip(args.clip, args.clip_name)
        window = round(args.cmd_vel_window * clip.fps)
        clip = replace(clip, controls=mean_controls(clip.controls, window, args.cmd_vel_ahead))
        scenario_mask(
            args.occlusion, clip.num_frames, clip.fps, clip.skeleton, np.random.default_rng(0)
        )
        MarkerMapping.load(args.marker_mapping, clip.skeleton)
    except (OSError, ValueError) as exc:
        print(f"replay: error: {exc}", file=sys.stderr)
        return 1
    stop = init_with_stop_event(argv)
    return play(Replayer(clip, args), stop, args.wait_for_subscribers)
