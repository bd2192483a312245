"""``replay --bag``: publish the markers and ``cmd_vel`` of a rosbag2 with their recorded timing.

Messages are read with ``core.bag_source`` and published as the serialized bytes the bag holds
(header stamps unchanged), on ``markers`` and ``cmd_vel`` with the bag's message types, each at its
receive time relative to the first message divided by ``--speed``. With ``--clock`` the tool also
publishes ``/clock`` (bag receive time, right before each message and at ``--clock-rate`` Hz
between them), so a completer with ``use_sim_time:=true`` runs on the bag's time. ``--loop`` starts
over at the end: the clock (with ``--clock``) or the input stamps (without) jump back, which the
completer detects and resynchronises on (docs/ros.md).
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from typing import Any

from rclpy.publisher import Publisher
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from rosgraph_msgs.msg import Clock

from graph_motion_glow_ros.core.bag_source import (
    CMD_VEL,
    DEFAULT_TOPICS,
    MARKERS,
    InputBag,
    read_input_bag,
)
from graph_motion_glow_ros.ros.playback import Playback, play
from graph_motion_glow_ros.ros.recorder import message_class
from graph_motion_glow_ros.ros.spinning import init_with_stop_event

CLOCK_TOPIC = "/clock"
PUBLISHER_DEPTH = 1000  # reliable history: a subscriber may fall this many messages behind


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``replay`` that only a bag uses."""
    group = parser.add_argument_group("bag replay (--bag)")
    group.add_argument(
        "--markers-topic",
        default=DEFAULT_TOPICS[MARKERS],
        help="bag topic of the markers, PoseArray or MarkerArray (default /markers)",
    )
    group.add_argument(
        "--cmd-vel-topic",
        default=DEFAULT_TOPICS[CMD_VEL],
        help="bag topic of the commands, Twist or TwistStamped; '' = none (default /cmd_vel)",
    )
    group.add_argument(
        "--clock",
        action="store_true",
        help="publish /clock with the bag's time (run the completer with use_sim_time:=true)",
    )
    group.add_argument(
        "--clock-rate",
        type=float,
        default=100.0,
        help="/clock messages per second of wall time between bag messages (default 100)",
    )


class BagPlayer(Playback):
    """Publishes the messages of one input bag on ``markers`` and ``cmd_vel`` (and ``/clock``)."""

    def __init__(self, bag: InputBag, args: argparse.Namespace, **node_kwargs: Any) -> None:
        super().__init__("replay", **node_kwargs)
        self.bag, self.args = bag, args
        qos = QoSProfile(depth=PUBLISHER_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
        self.publishers_by_role = {
            role: self.create_publisher(message_class(topic.msgtype), role, qos)
            for role, topic in bag.topics.items()
        }
        self.clock_pub = self.create_publisher(Clock, CLOCK_TOPIC, 10) if args.clock else None
        self.passes = 0

    def outputs(self) -> list[Publisher]:
        return list(self.publishers_by_role.values())

    def published(self, sent: int) -> str:
        return f"published {sent} marker messages in {self.passes} pass(es)"

    def _publish_clock(self, bag_ns: int) -> None:
        if self.clock_pub is not None:
            self.clock_pub.publish(Clock(clock=Time(nanoseconds=bag_ns).to_msg()))

    def _wait_until(self, due: float, pass_started: float, stop: threading.Event) -> bool:
        """Sleep until monotonic ``due``, publishing /clock meanwhile; False when stopped."""
        step = 1.0 / self.args.clock_rate if self.clock_pub is not None else float("inf")
        while True:
            remaining = due - time.monotonic()
            if remaining <= 0:
                return True
            if stop.wait(min(remaining, step)):
                return False
            if remaining > step:
                elapsed_ns = int((time.monotonic() - pass_started) * self.args.speed * 1e9)
                self._publish_clock(self.bag.start_ns + elapsed_ns)

    def run(self, stop: threading.Event) -> int:
        """Publish until the bag ends (never with --loop), ``--duration`` or ``stop``; markers."""
        args, bag = self.args, self.bag
        end = time.monotonic() + args.duration if args.duration > 0 else float("inf")
        sent = 0
        while not stop.is_set() and (self.passes == 0 or args.loop):
            pass_started = time.monotonic()
            for message in bag.messages:
                due = pass_started + (message.log_ns - bag.start_ns) / 1e9 / args.speed
                if due > end or not self._wait_until(due, pass_started, stop):
                    stop.set()
                    break
                self._publish_clock(message.log_ns)
                self.publishers_by_role[message.role].publish(message.data)
                sent += message.role == MARKERS
            self.passes += 1
        return sent


def describe(bag: InputBag) -> str:
    """One line: what the bag holds."""
    topics = ", ".join(
        f"{bag.topics[role].name} [{bag.topics[role].msgtype}] x{bag.count(role)}"
        for role in (MARKERS, CMD_VEL)
        if role in bag.topics
    )
    return f"{bag.path}: {topics}, {bag.duration_s:.2f} s"


def main(args: argparse.Namespace, argv: list[str]) -> int:
    """``replay --bag``: the parsed ``replay`` options; exit code."""
    if args.clock_rate <= 0:
        print("replay: error: --clock-rate must be positive", file=sys.stderr)
        return 2
    try:
        bag = read_input_bag(args.bag, args.markers_topic, args.cmd_vel_topic or None)
    except ValueError as exc:
        print(f"replay: error: {exc}", file=sys.stderr)
        return 1
    stop = init_with_stop_event(argv)
    node = BagPlayer(bag, args)
    node.get_logger().info(describe(bag))
    return play(node, stop, args.wait_for_subscribers)
