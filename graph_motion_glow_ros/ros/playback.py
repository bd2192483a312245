"""What ``replay`` does around publishing, for a clip (``replay_node``) and for a bag
(``bag_player``): waiting for subscribers, publishing until done or stopped, flushing the reliable
publishers, and rclpy's shutdown whatever happens."""

from __future__ import annotations

import sys
import threading
import time

import rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.publisher import Publisher

SUBSCRIBER_WAIT_S = 30.0  # --wait-for-subscribers waits this long at most
FLUSH_TIMEOUT_S = (
    5.0  # at the end, reliable subscribers get this long to acknowledge the last messages
)


class Playback(Node):
    """A ``replay`` node: :meth:`run` publishes on :meth:`outputs` until done or stopped."""

    def outputs(self) -> list[Publisher]:
        """The publishers that subscribers are waited for on and that are flushed at the end."""
        raise NotImplementedError

    def run(self, stop: threading.Event) -> int:
        """Publish until done or ``stop``; the count :meth:`published` reports."""
        raise NotImplementedError

    def published(self, sent: int) -> str:
        """The log line after :meth:`run` returned ``sent``."""
        raise NotImplementedError

    def unacknowledged(self) -> str:
        """The warning when a subscriber did not acknowledge everything in time."""
        return f"some messages were not acknowledged within {FLUSH_TIMEOUT_S} s"

    def finish(self) -> None:
        """After publishing and flushing (e.g. write what was played); nothing by default."""

    def wait_for_subscribers(self, count: int, timeout_s: float, stop: threading.Event) -> bool:
        """Wait until every output has ``count`` subscribers; False after ``timeout_s`` or stop."""
        deadline = time.monotonic() + timeout_s
        while not all(p.get_subscription_count() >= count for p in self.outputs()):
            if stop.wait(0.05) or time.monotonic() > deadline:
                return False
        return True

    def flush(self, timeout_s: float) -> bool:
        """Wait until reliable subscribers have acknowledged every message (before the publishers
        go away)."""
        timeout = Duration(nanoseconds=int(timeout_s * 1e9))
        return all(p.wait_for_all_acked(timeout) for p in self.outputs())


def play(node: Playback, stop: threading.Event, subscribers: int) -> int:
    """Wait for ``subscribers`` on every output (0: none), run, flush and finish ``node``; it is
    destroyed and rclpy shut down whatever happens. The exit status (1: no subscribers)."""
    try:
        if subscribers and not node.wait_for_subscribers(subscribers, SUBSCRIBER_WAIT_S, stop):
            print("replay: error: no subscribers appeared", file=sys.stderr)
            return 1
        sent = node.run(stop)
        node.get_logger().info(node.published(sent))
        if not node.flush(FLUSH_TIMEOUT_S):
            node.get_logger().warn(node.unacknowledged())
        node.finish()
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
