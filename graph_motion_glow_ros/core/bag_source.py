"""Input recordings: the raw marker and ``cmd_vel`` messages of a rosbag2, read with rosbags.

A bag of what a motion-capture driver published (``record --topics /markers /cmd_vel``, or
``ros2 bag record``), mcap or sqlite3, is read without a ROS installation: each message stays
serialized (CDR, byte-compatible with rclpy), with the bag's receive time. ``replay --bag``
publishes these bytes as they are; ``complete_bag`` deserialises them with the node's own
message classes (PoseArray through :func:`decode_pose_array`, a numpy view of the CDR bytes, since
building 21 rclpy ``Pose`` objects per frame costs more than the completion). Markers are
``geometry_msgs/PoseArray`` or ``visualization_msgs/MarkerArray``,
commands ``geometry_msgs/Twist`` or ``TwistStamped``; the topic names are chosen by the caller.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

MARKERS = "markers"
CMD_VEL = "cmd_vel"
DEFAULT_TOPICS = {MARKERS: "/markers", CMD_VEL: "/cmd_vel"}
ACCEPTED_TYPES = {
    MARKERS: ("geometry_msgs/msg/PoseArray", "visualization_msgs/msg/MarkerArray"),
    CMD_VEL: ("geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped"),
}


@dataclass(frozen=True)
class BagTopic:
    """A topic of the bag and its message type (``pkg/msg/Type``)."""

    name: str
    msgtype: str


@dataclass(frozen=True)
class BagMessage:
    """One serialized message: its role (``markers`` or ``cmd_vel``) and receive time."""

    role: str
    log_ns: int  # the bag's receive timestamp, ns
    data: bytes  # CDR, as published


@dataclass
class InputBag:
    """The marker and command messages of a bag, in receive-time order."""

    path: Path
    topics: dict[str, BagTopic]  # role -> topic; ``cmd_vel`` absent when the bag has none
    messages: list[BagMessage]

    @property
    def start_ns(self) -> int:
        return self.messages[0].log_ns

    @property
    def duration_s(self) -> float:
        return (self.messages[-1].log_ns - self.messages[0].log_ns) / 1e9

    def count(self, role: str) -> int:
        return sum(message.role == role for message in self.messages)


def open_bag(path: Path) -> Any:
    """An opened ``rosbags.rosbag2.Reader``; ValueError naming the bag when it cannot be read."""
    from rosbags.rosbag2 import Reader

    try:
        reader = Reader(path)
        reader.open()
    except Exception as exc:  # rosbags raises its own error types
        raise ValueError(f"{path}: not a readable rosbag2 ({type(exc).__name__}: {exc})") from exc
    return reader


def find_topic(
    requested: str, available: dict[str, str], role: str, path: Path
) -> BagTopic | None:
    """The bag topic named ``requested`` (with or without the leading slash) of an accepted type.

    None when the bag has no such topic; ValueError when it has one of another type.
    """
    for name in (requested, "/" + requested.lstrip("/"), requested.lstrip("/")):
        if name in available:
            if available[name] not in ACCEPTED_TYPES[role]:
                raise ValueError(
                    f"{path}: topic {name} has type {available[name]}; {role} must be one of "
                    f"{ACCEPTED_TYPES[role]}"
                )
            return BagTopic(name, available[name])
    return None


def read_input_bag(
    path: str | Path,
    markers_topic: str = DEFAULT_TOPICS[MARKERS],
    cmd_vel_topic: str | None = DEFAULT_TOPICS[CMD_VEL],
) -> InputBag:
    """The markers (required) and commands (optional; None = ignore) of a rosbag2 folder or file.

    Raises ValueError naming the bag when it is unreadable, lacks the marker topic or holds no
    marker message.
    """
    path = Path(path)
    reader = open_bag(path)
    try:
        available = {c.topic: c.msgtype for c in reader.connections}
        topics = {MARKERS: find_topic(markers_topic, available, MARKERS, path)}
        if topics[MARKERS] is None:
            raise ValueError(
                f"{path}: no marker topic {markers_topic!r}; the bag has "
                f"{ {name: kind for name, kind in sorted(available.items())} }"
            )
        if cmd_vel_topic is not None:
            topics[CMD_VEL] = find_topic(cmd_vel_topic, available, CMD_VEL, path)
        topics = {role: topic for role, topic in topics.items() if topic is not None}
        roles = {topic.name: role for role, topic in topics.items()}
        wanted = [c for c in reader.connections if c.topic in roles]
        messages = [
            BagMessage(roles[connection.topic], int(log_ns), bytes(data))
            for connection, log_ns, data in reader.messages(connections=wanted)
        ]
    finally:
        reader.close()
    messages.sort(key=lambda message: message.log_ns)  # stable: equal times keep the bag's order
    bag = InputBag(path, topics, messages)
    if not bag.count(MARKERS):
        raise ValueError(f"{path}: topic {topics[MARKERS].name} holds no message")
    return bag


def decode_pose_array(data: bytes) -> tuple[int, str, np.ndarray]:
    """(header stamp ns, frame_id, positions (N, 3) float64) of a serialized PoseArray.

    Layout after the 4-byte encapsulation header (alignment relative to its end): stamp int32 sec,
    uint32 nanosec; frame_id uint32 length (with the NUL) and bytes; uint32 pose count, aligned to
    4; then per pose 7 float64 (position x y z, orientation x y z w), aligned to 8.
    """
    order = "<" if data[1] == 1 else ">"  # encapsulation 0x0001 = CDR little endian, 0x0000 = big
    body = memoryview(data)[4:]
    sec, nanosec, length = struct.unpack_from(order + "iII", body, 0)
    frame_id = bytes(body[12 : 12 + max(length - 1, 0)]).decode("utf-8", errors="replace")
    offset = (12 + length + 3) & ~3
    (count,) = struct.unpack_from(order + "I", body, offset)
    offset = (offset + 4 + 7) & ~7
    poses = np.frombuffer(
        body, dtype=np.dtype(order + "f8"), count=7 * count, offset=offset if count else 0
    )
    return (
        sec * 1_000_000_000 + nanosec,
        frame_id,
        poses.reshape(count, 7)[:, :3].astype(np.float64),
    )
