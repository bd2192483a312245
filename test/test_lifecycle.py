"""The managed completer over DDS: a lifecycle manager (this test) drives ``completer_managed``
in its own process through ``lifecycle_msgs`` services, with the tiny real checkpoint and a
corrupt one."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import PoseArray
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.node import Node
from rclpy.time import Time
from ros_helpers import RELIABLE, Collector, RosTool, in_process_ros, wait_for
from std_msgs.msg import Header

from graph_motion_glow_ros.core.marker_mapping import DEFAULT_MAPPING, MarkerMapping
from graph_motion_glow_ros.core.representation import Clip, to_world
from graph_motion_glow_ros.core.skeleton import Skeleton
from graph_motion_glow_ros.ros import conversions

COMPLETER_ENV = {"OMP_NUM_THREADS": "1"}
POSES = "/completer/completed_pose"
SERVICE_TIMEOUT_S = 60.0  # configure loads the model: slow on a busy machine


class LifecycleManager:
    """Calls ``/completer/change_state`` and ``/completer/get_state`` like a lifecycle manager."""

    def __init__(self, node: Node) -> None:
        self.change = node.create_client(ChangeState, "/completer/change_state")
        self.get = node.create_client(GetState, "/completer/get_state")
        for client in (self.change, self.get):
            assert client.wait_for_service(timeout_sec=60.0), f"{client.srv_name} did not appear"
        # A request sent before the reply path is matched can lose its reply: repeat harmless
        # requests (a state query; deactivate, which an unconfigured node refuses) until both
        # services answer.
        self._answered(self.get, GetState.Request())
        self._answered(
            self.change,
            ChangeState.Request(transition=Transition(id=Transition.TRANSITION_DEACTIVATE)),
        )

    @staticmethod
    def _answered(client, request, tries: int = 30) -> None:
        for _ in range(tries):
            future = client.call_async(request)
            deadline = time.monotonic() + 2.0
            while not future.done() and time.monotonic() < deadline:
                time.sleep(0.02)
            if future.done():
                return
            client.remove_pending_request(future)
        raise AssertionError(f"{client.srv_name} never answered")

    @staticmethod
    def _call(client, request):
        future = client.call_async(request)
        wait_for(future.done, SERVICE_TIMEOUT_S, f"{client.srv_name}")
        return future.result()

    def state(self) -> int:
        return self._call(self.get, GetState.Request()).current_state.id

    def transition(self, transition_id: int) -> bool:
        return self._call(
            self.change, ChangeState.Request(transition=Transition(id=transition_id))
        ).success


def publish_markers(node: Node, clip: Clip, frames: int) -> None:
    """``frames`` frames of a real clip at 20 Hz on ``markers`` (all markers observed)."""
    publisher = node.create_publisher(PoseArray, "/markers", RELIABLE)
    mapping = MarkerMapping.load(DEFAULT_MAPPING, Skeleton.load())
    world = to_world(clip)
    stamp0 = time.time_ns()
    for i in range(frames):
        header = Header(frame_id="world", stamp=Time(nanoseconds=stamp0 + i * 50_000_000).to_msg())
        publisher.publish(
            conversions.observation_to_pose_array(header, world[i], np.ones(21, bool), mapping)
        )
        time.sleep(0.05)
    node.destroy_publisher(publisher)


def test_lifecycle_transitions(
    ros_env: dict[str, str],
    monkeypatch,
    tiny_checkpoint: Path,
    fixture_clips: list[Clip],
) -> None:
    args = ["--ros-args", "-p", f"model_path:={tiny_checkpoint}", "-p", "input_qos:=reliable"]
    with (
        in_process_ros(ros_env, monkeypatch) as node,
        RosTool("completer_managed", args, {**ros_env, **COMPLETER_ENV}) as completer,
    ):
        manager = LifecycleManager(node)
        poses = Collector(node, PoseArray, POSES)
        assert manager.state() == State.PRIMARY_STATE_UNCONFIGURED
        assert node.count_publishers(POSES) == 0 and node.count_subscribers("/markers") == 0

        assert manager.transition(Transition.TRANSITION_CONFIGURE)
        assert manager.state() == State.PRIMARY_STATE_INACTIVE
        wait_for(lambda: node.count_publishers(POSES) == 1, 20.0, "the publishers after configure")
        assert node.count_subscribers("/markers") == 0  # inactive: no input yet

        assert manager.transition(Transition.TRANSITION_ACTIVATE)
        assert manager.state() == State.PRIMARY_STATE_ACTIVE
        wait_for(lambda: node.count_subscribers("/markers") == 1, 20.0, "the markers subscription")
        publish_markers(node, fixture_clips[0], 30)
        wait_for(lambda: len(poses.snapshot()) >= 10, 30.0, "completed poses while active")

        assert manager.transition(Transition.TRANSITION_DEACTIVATE)
        assert manager.state() == State.PRIMARY_STATE_INACTIVE
        wait_for(lambda: node.count_subscribers("/markers") == 0, 20.0, "the subscription removed")
        time.sleep(0.5)  # a tick in flight at the transition may still arrive
        before = len(poses.snapshot())
        publish_markers(node, fixture_clips[0], 20)
        time.sleep(0.5)
        assert len(poses.snapshot()) == before, "published while inactive"

        started = time.monotonic()
        assert manager.transition(Transition.TRANSITION_ACTIVATE)  # the model is still loaded
        reactivation_s = time.monotonic() - started
        wait_for(lambda: node.count_subscribers("/markers") == 1, 20.0, "the subscription again")
        publish_markers(node, fixture_clips[0], 30)
        wait_for(
            lambda: len(poses.snapshot()) >= before + 10,
            30.0,
            "completed poses after reactivation",
        )

        assert manager.transition(Transition.TRANSITION_DEACTIVATE)
        assert manager.transition(Transition.TRANSITION_CLEANUP)
        assert manager.state() == State.PRIMARY_STATE_UNCONFIGURED
        wait_for(lambda: node.count_publishers(POSES) == 0, 20.0, "the publishers freed")
        assert manager.transition(Transition.TRANSITION_CONFIGURE)  # configure again after cleanup
        assert manager.transition(Transition.TRANSITION_INACTIVE_SHUTDOWN)
        assert manager.state() == State.PRIMARY_STATE_FINALIZED
        assert completer.stop(60.0) == 0
    log = completer.stderr()
    assert log.count("configured: model") == 2, log  # once per configure, not on activate
    assert log.count("cleaned up: model freed") >= 1
    assert reactivation_s < SERVICE_TIMEOUT_S


@pytest.mark.parametrize("problem", ["a corrupt model file", "a bad completion setting"])
def test_configure_fails_cleanly_and_leaves_the_node_unconfigured(
    tmp_path: Path, ros_env: dict[str, str], monkeypatch, tiny_checkpoint: Path, problem: str
) -> None:
    if problem == "a corrupt model file":
        corrupt = tmp_path / "corrupt.pt"
        corrupt.write_bytes(b"\x80\x04 not a checkpoint")
        args, named = ["--ros-args", "-p", f"model_path:={corrupt}"], str(corrupt)
    else:
        args = ["--ros-args", "-p", f"model_path:={tiny_checkpoint}"]
        args += ["-p", "uncertainty_factors:=[1.0]"]
        named = "parameter uncertainty_factors: expected 9 numbers"
    with (
        in_process_ros(ros_env, monkeypatch) as node,
        RosTool("completer_managed", args, {**ros_env, **COMPLETER_ENV}) as completer,
    ):
        manager = LifecycleManager(node)
        assert manager.transition(Transition.TRANSITION_CONFIGURE) is False
        assert manager.state() == State.PRIMARY_STATE_UNCONFIGURED
        assert manager.transition(Transition.TRANSITION_ACTIVATE) is False  # not from unconfigured
        assert node.count_publishers(POSES) == 0
        assert manager.transition(Transition.TRANSITION_UNCONFIGURED_SHUTDOWN)
        assert completer.stop(60.0) == 0
    log = completer.stderr()
    assert "configure failed" in log and named in log and "Traceback" not in log, log


def test_installed_managed_executable_starts_unconfigured(
    ros_env: dict[str, str], monkeypatch
) -> None:
    """``ros2 run graph_motion_glow_ros completer_managed`` resolves and serves its services."""
    with (
        in_process_ros(ros_env, monkeypatch) as node,
        RosTool(
            "completer_managed", [], {**ros_env, **COMPLETER_ENV}, installed=True
        ) as completer,
    ):
        assert LifecycleManager(node).state() == State.PRIMARY_STATE_UNCONFIGURED
        assert completer.stop(60.0) == 0
