"""Helpers of the tests that run real ROS: tools as processes, an in-process harness node,
collectors.

- :class:`RosTool` runs a tool in its own process group, either from the source tree
  (``python -m graph_motion_glow_ros.<tool>``) or as the installed executable that
  ``ros2 run graph_motion_glow_ros <tool>`` resolves (``installed=True``, with the environment
  ``source install/setup.bash`` gives);
- :func:`in_process_ros` yields a node of a fresh rclpy context spun in a thread;
- :class:`Collector` keeps every message of a topic.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Header
from trajectory_msgs.msg import MultiDOFJointTrajectory
from visualization_msgs.msg import MarkerArray

from graph_motion_glow_ros.ros.completer_node import CompleterNode

REPO = Path(__file__).resolve().parents[1]
PACKAGE = "graph_motion_glow_ros"
INSTALL_PREFIX = REPO / "install" / PACKAGE
RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
# every output of the completer (docs/ros.md): name -> (message type, topic)
COMPLETER_OUTPUTS = {
    "pose": (PoseArray, "/completer/completed_pose"),
    "cloud": (PointCloud2, "/completer/completed_cloud"),
    "samples": (PointCloud2, "/completer/future/samples"),
    "mean": (MultiDOFJointTrajectory, "/completer/future/mean"),
    "vis": (MarkerArray, "/completer/visualization"),
    "diagnostics": (DiagnosticArray, "/diagnostics"),
}


def wait_for(predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.02)


def _prepend(env: dict[str, str], variable: str, path: Path) -> None:
    paths = [p for p in env.get(variable, "").split(os.pathsep) if p and p != str(path)]
    env[variable] = os.pathsep.join([str(path), *paths])


def installed_env(env: dict[str, str]) -> dict[str, str]:
    """``env`` plus what ``source install/setup.bash`` adds for this package (ament prefix,
    site-packages)."""
    env = dict(env)
    _prepend(env, "AMENT_PREFIX_PATH", INSTALL_PREFIX)
    for site in (INSTALL_PREFIX / "lib").glob("python3*/site-packages"):
        _prepend(env, "PYTHONPATH", site)
    return env


def installed_executable(tool: str) -> Path:
    """``lib/graph_motion_glow_ros/<tool>`` of the install prefix (what ``ros2 run`` executes)."""
    path = INSTALL_PREFIX / "lib" / PACKAGE / tool
    if not (path.is_file() and os.access(path, os.X_OK)):
        pytest.fail(f"{path} missing: build the package first (./run.sh setup)")
    return path


class RosTool:
    """A tool with ``args`` in its own process group: ``python -m graph_motion_glow_ros.<tool>``
    from the source tree, or the installed executable with the sourced environment
    (``installed=True``)."""

    def __init__(
        self, tool: str, args: list[str], env: dict[str, str], installed: bool = False
    ) -> None:
        if installed:
            self.command = [str(installed_executable(tool)), *args]
            self.env = installed_env(env)
        else:
            self.command = [sys.executable, "-m", f"{PACKAGE}.{tool}", *args]
            self.env = {
                **env,
                "PYTHONPATH": os.pathsep.join(filter(None, [str(REPO), env.get("PYTHONPATH")])),
            }
        self._output = tempfile.TemporaryFile()
        self.process: subprocess.Popen | None = None

    def __enter__(self) -> "RosTool":
        self.process = subprocess.Popen(
            self.command,
            env=self.env,
            cwd=REPO,
            stdout=self._output,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        return self

    def wait(self, timeout_s: float) -> int:
        try:
            return self.process.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.stop()
            raise AssertionError(
                f"{self.command} still running after {timeout_s} s:\n{self.stderr()}"
            ) from None

    def stop(self, timeout_s: float = 10.0) -> int:
        """SIGINT to the process group, SIGKILL after ``timeout_s``; the exit code."""
        if self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGINT)
            try:
                self.process.wait(timeout_s)
            except subprocess.TimeoutExpired:
                os.killpg(self.process.pid, signal.SIGKILL)
                self.process.wait()
        return self.process.returncode

    def stderr(self) -> str:
        """Everything the tool printed (stdout and stderr)."""
        self._output.seek(0)
        return self._output.read().decode(errors="replace")

    def __exit__(self, *exc: object) -> None:
        if self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGKILL)
            self.process.wait()


class RosHarness:
    """An rclpy context with an executor spinning in a background thread."""

    def __init__(self) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.node = Node("test_harness", context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self.executor.spin, daemon=True)

    def add(self, node: Node) -> Node:
        self.executor.add_node(node)
        return node

    def close(self) -> None:
        self.executor.shutdown()
        for node in list(self.executor.get_nodes()):
            if isinstance(node, CompleterNode):
                node.close()
            node.destroy_node()
        self.context.try_shutdown()
        self._thread.join(5.0)


@contextlib.contextmanager
def in_process_ros(
    env: dict[str, str], monkeypatch: pytest.MonkeyPatch, spin: bool = True
) -> Iterator[Node]:
    """A node of a fresh context in ``env``'s domain (spun in a thread);
    yields the harness node."""
    for key in (
        "ROS_DOMAIN_ID",
        "ROS_AUTOMATIC_DISCOVERY_RANGE",
        "RMW_IMPLEMENTATION",
        "ROS_LOG_DIR",
    ):
        monkeypatch.setenv(key, env[key])
    harness = RosHarness()
    harness._thread.start()
    try:
        yield harness.node
    finally:
        harness.close()


class Collector:
    """Every message of a topic, in arrival order."""

    def __init__(self, node: Node, msg_type: type, topic: str) -> None:
        self.messages: list = []
        self._lock = threading.Lock()
        node.create_subscription(msg_type, topic, self._on_message, RELIABLE)

    def _on_message(self, msg: object) -> None:
        with self._lock:
            self.messages.append(msg)

    def snapshot(self) -> list:
        with self._lock:
            return list(self.messages)


def stamp_ns(header: Header) -> int:
    return Time.from_msg(header.stamp).nanoseconds
