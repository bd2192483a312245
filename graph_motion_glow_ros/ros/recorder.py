"""The ``record`` tool: ROS topics -> rosbag2 (mcap or sqlite3), written with rosbags.

A stand-in for ``ros2 bag record`` (not on PyPI).  Each topic is subscribed to as soon
as a publisher appears, with serialized (``raw``) messages and a QoS that matches the
publishers (reliable when they all are, else best effort; keep-all history), and every
message is written with its receive time on the node clock.  SIGINT, SIGTERM,
``--duration`` or ``--max-messages`` stop it; messages already received are then
drained from the subscriptions and the bag is closed cleanly.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from graph_motion_glow_ros.ros.spinning import init_with_stop_event, until_shutdown

BAG_VERSION = 9  # the rosbag2 metadata version of Jazzy
STORAGE = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
DRAIN_LIMIT_S = 2.0  # longest time spent taking already received messages after a stop


def parse_topic(text: str) -> tuple[str, str | None]:
    """``'markers'`` -> ('markers', None); ``'markers:geometry_msgs/msg/PoseArray'`` -> (name,
    type)."""
    name, _, msgtype = text.partition(":")
    if not name or (msgtype and msgtype.count("/") != 2):
        raise argparse.ArgumentTypeError(
            f"invalid topic {text!r}: expected NAME or NAME:pkg/msg/Type"
        )
    return name, msgtype or None


def message_class(msgtype: str) -> type:
    """'pkg/msg/Type' -> the rclpy message class."""
    package, interface, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.{interface}"), name)


def matching_qos(publishers: list[Any]) -> QoSProfile:
    """Keep-all subscription QoS compatible with every publisher of a topic."""
    profiles = [p.qos_profile for p in publishers]
    reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in profiles)
    latched = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in profiles)
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


class Recorder(Node):
    """Subscribes to the requested topics once they have publishers and writes every message."""

    def __init__(
        self,
        writer: Writer,
        topics: list[tuple[str, str | None]],
        max_messages: int = 0,
        **node_kwargs: Any,
    ) -> None:
        super().__init__("record", **node_kwargs)
        self.writer = writer
        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        self.max_messages = max_messages
        self.counts: Counter = Counter()
        self._pending = {self.resolve_topic_name(name): msgtype for name, msgtype in topics}
        self._warned = False
        self._started = time.monotonic()
        self._discovery = self.create_timer(
            0.05, self._discover, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    @property
    def full(self) -> bool:
        return 0 < self.max_messages <= self.total

    def _discover(self) -> None:
        for topic, msgtype in list(self._pending.items()):
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue
            types = sorted({p.topic_type for p in publishers})
            if msgtype is None and len(types) > 1:
                self.get_logger().error(
                    f"{topic}: publishers disagree on the type {types}; give it explicitly"
                )
                del self._pending[topic]
                continue
            self._subscribe(topic, msgtype or types[0], matching_qos(publishers))
            del self._pending[topic]
        if self._pending and not self._warned and time.monotonic() - self._started > 5.0:
            self.get_logger().warning(f"still waiting for publishers on {sorted(self._pending)}")
            self._warned = True

    def stop_discovery(self) -> None:
        """Subscribe to nothing new (before draining)."""
        self.destroy_timer(self._discovery)

    def record(self, executor: Executor, stop: threading.Event, duration_s: float) -> None:
        """Spin until ``stop``, ``duration_s`` (0 = no limit) or ``max_messages``; then stop the
        discovery and drain what the subscriptions already hold (at most ``DRAIN_LIMIT_S``)."""
        deadline = time.monotonic() + duration_s if duration_s > 0 else float("inf")
        with until_shutdown(executor):
            while not stop.is_set() and not self.full and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.05)
            self.stop_discovery()
            drain_until, idle = time.monotonic() + DRAIN_LIMIT_S, 0
            while not self.full and idle < 3 and time.monotonic() < drain_until:
                before = self.total
                executor.spin_once(timeout_sec=0.0)
                idle = idle + 1 if self.total == before else 0

    def _subscribe(self, topic: str, msgtype: str, qos: QoSProfile) -> None:
        try:
            msg_class = message_class(msgtype)
            connection = self.writer.add_connection(topic, msgtype, typestore=self.typestore)
        except Exception as exc:  # noqa: BLE001 - unknown type: skip the topic, keep recording
            self.get_logger().error(f"{topic}: cannot record type {msgtype!r} ({exc})")
            return

        def write(data: bytes) -> None:
            if self.full:
                return
            self.writer.write(connection, self.get_clock().now().nanoseconds, data)
            self.counts[topic] += 1

        self.create_subscription(msg_class, topic, write, qos, raw=True)
        self.get_logger().info(f"recording {topic} [{msgtype}] ({qos.reliability.name.lower()})")


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``record``."""
    parser = argparse.ArgumentParser(prog="record", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--output", "-o", required=True, type=Path, help="bag directory to create (must not exist)"
    )
    parser.add_argument(
        "--topics",
        nargs="+",
        required=True,
        type=parse_topic,
        metavar="TOPIC[:pkg/msg/Type]",
        help="topics to record; the type is discovered from the graph unless given",
    )
    parser.add_argument(
        "--storage", choices=sorted(STORAGE), default="mcap", help="storage plugin (default mcap)"
    )
    parser.add_argument(
        "--duration",
        type=float,
        default=0.0,
        help="stop after this many seconds (0 = until SIGINT)",
    )
    parser.add_argument(
        "--max-messages", type=int, default=0, help="stop after this many messages (0 = no limit)"
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    """Record the topics that ``argv`` names until shutdown; the exit status."""
    argv = sys.argv[1:] if argv is None else argv
    args = build_parser().parse_args(rclpy.utilities.remove_ros_args(argv))
    if args.output.exists():
        print(f"record: error: {args.output} already exists", file=sys.stderr)
        return 1
    stop = init_with_stop_event(argv)
    writer = Writer(args.output, version=BAG_VERSION, storage_plugin=STORAGE[args.storage])
    writer.open()
    node = Recorder(writer, args.topics, args.max_messages)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        node.record(executor, stop, args.duration)
    finally:
        writer.close()
        summary = (
            ", ".join(f"{topic}: {count}" for topic, count in sorted(node.counts.items()))
            or "nothing"
        )
        print(f"record: wrote {node.total} messages to {args.output} ({summary})", file=sys.stderr)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
