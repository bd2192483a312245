"""The ``record`` tool as a separate process: every published message reaches the bag (mcap,
sqlite3)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import Pose, PoseArray, Twist
from rclpy.duration import Duration
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from ros_helpers import RosTool, in_process_ros, wait_for
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

NUM_MESSAGES = 150
POSES = "/test_record/poses"
TWIST = "/test_record/cmd_vel"
SENSOR = "/test_record/sensor"


def pose_array(i: int) -> PoseArray:
    msg = PoseArray()
    msg.header.frame_id = "world"
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1000 + i, 7 * i
    msg.poses = [Pose() for _ in range(3)]
    for j, pose in enumerate(msg.poses):
        pose.position.x, pose.position.y, pose.position.z = float(i), float(j), i * 0.5 + j
    return msg


def read_bag(path: Path) -> dict[str, list]:
    """topic -> [(receive time ns, message)] in bag order, plus the stored message definitions."""
    typestore = get_typestore(Stores.ROS2_JAZZY)
    found: dict[str, list] = {}
    with Reader(path) as reader:
        for connection in reader.connections:
            assert connection.msgdef.data, f"{connection.topic}: no message definition stored"
        for connection, timestamp, data in reader.messages():
            found.setdefault(connection.topic, []).append(
                (timestamp, typestore.deserialize_cdr(data, connection.msgtype))
            )
    return found


@pytest.mark.parametrize(
    ("storage", "stop"), [("mcap", "sigint"), ("sqlite3", "max_messages"), ("sqlite3", "sigint")]
)
def test_record_round_trip(
    tmp_path: Path, ros_env: dict[str, str], monkeypatch, storage: str, stop: str
) -> None:
    bag = tmp_path / "bag"
    args = [
        "--output",
        str(bag),
        "--storage",
        storage,
        "--topics",
        POSES,
        f"{TWIST}:geometry_msgs/msg/Twist",
        SENSOR,
    ]
    if stop == "max_messages":
        args += ["--max-messages", str(2 * NUM_MESSAGES)]
    with in_process_ros(ros_env, monkeypatch) as node, RosTool("record", args, ros_env) as tool:
        reliable = QoSProfile(depth=NUM_MESSAGES, reliability=ReliabilityPolicy.RELIABLE)
        poses = node.create_publisher(PoseArray, POSES, reliable)
        twist = node.create_publisher(Twist, TWIST, reliable)
        sensor = node.create_publisher(PoseArray, SENSOR, qos_profile_sensor_data)  # best effort
        publishers = (poses, twist, sensor)
        wait_for(
            lambda: all(p.get_subscription_count() > 0 for p in publishers),
            20.0,
            "recorder subscriptions",
        )
        for i in range(NUM_MESSAGES):
            poses.publish(pose_array(i))
            command = Twist()
            command.linear.x, command.angular.z = float(i), -0.01 * i
            twist.publish(command)
            if stop == "sigint":  # with max_messages only the reliable topics are counted on
                sensor.publish(pose_array(i))
        for publisher in (poses, twist):
            assert publisher.wait_for_all_acked(Duration(seconds=10.0))
        if stop == "max_messages":
            assert tool.wait(20.0) == 0
        else:
            time.sleep(0.2)
            assert tool.stop() == 0
    found = read_bag(bag)
    stamps = [(m.header.stamp.sec, m.header.stamp.nanosec) for _, m in found[POSES]]
    assert stamps == [(1000 + i, 7 * i) for i in range(NUM_MESSAGES)]
    last = found[POSES][-1][1]
    assert [p.position.z for p in last.poses] == [(NUM_MESSAGES - 1) * 0.5 + j for j in range(3)]
    assert [(m.linear.x, m.angular.z) for _, m in found[TWIST]] == [
        (float(i), -0.01 * i) for i in range(NUM_MESSAGES)
    ]
    receive_times = np.array([t for t, _ in found[POSES]])
    assert np.all(np.diff(receive_times) >= 0) and receive_times[0] > 0
    if stop == "sigint":
        assert len(found[SENSOR]) > 0  # best-effort publisher matched
    else:
        assert SENSOR not in found


def test_record_refuses_existing_output(tmp_path: Path, ros_env: dict[str, str]) -> None:
    with RosTool("record", ["--output", str(tmp_path), "--topics", "x"], ros_env) as tool:
        assert tool.wait(20.0) == 1
    assert "already exists" in tool.stderr()
