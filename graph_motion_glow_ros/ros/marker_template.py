"""Source marker frames serialized without message objects (replay, bench).

A source publishing 39 markers at 120 Hz spends most of its time building ``Marker`` objects and
serializing them (about 1.3 ms per frame in Python). Every frame of one mapping has the same
layout — one SPHERE per slot, the same ids, names and frame — and differs only in the stamps, the
actions (ADD / DELETE) and the positions, so :class:`MarkerArrayTemplate` serializes the two
variants of the frame once (every slot added, every slot deleted), finds where those fields lie,
and writes each frame into a copy. The bytes equal the serialization of
:func:`conversions.observation_to_marker_array` for the same frame (tested).
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from builtin_interfaces.msg import Time
from rclpy.serialization import serialize_message
from std_msgs.msg import Header

from graph_motion_glow_ros.core.marker_mapping import MarkerMapping
from graph_motion_glow_ros.ros import conversions

_SECONDS, _NANOSECONDS = 0x5EC0_7D5A, 0x0A05_EC5A  # stamp values that occur nowhere else


def _offsets(data: bytes, pattern: bytes, count: int, what: str) -> np.ndarray:
    """The ``count`` offsets of ``pattern`` in ``data`` (in order); ValueError otherwise."""
    found, start = [], data.find(pattern)
    while start >= 0:
        found.append(start)
        start = data.find(pattern, start + 1)
    if len(found) != count:
        raise ValueError(f"marker template: {what} found {len(found)} times, expected {count}")
    return np.asarray(found)


class MarkerArrayTemplate:
    """Serialized MarkerArrays of one mapping's slots: :meth:`serialize` of a frame."""

    def __init__(self, frame_id: str, mapping: MarkerMapping) -> None:
        self.mapping = mapping
        slots, num_joints = mapping.num_slots, mapping.num_joints
        joints = np.zeros((num_joints, 3))
        header = Header(frame_id=frame_id, stamp=Time(sec=_SECONDS, nanosec=_NANOSECONDS))
        mask = np.ones(num_joints, dtype=bool)
        added = conversions.observation_to_marker_array(header, joints, mask, mapping)
        # a sentinel position per slot locates the slot's position in the bytes
        sentinels = 1e6 + np.arange(slots * 3, dtype=np.float64).reshape(slots, 3)
        for marker, sentinel in zip(added.markers, sentinels):
            marker.pose.position.x, marker.pose.position.y, marker.pose.position.z = sentinel
        self._added = bytearray(serialize_message(added))
        deleted = conversions.observation_to_marker_array(header, joints, ~mask, mapping)
        self._deleted = bytes(serialize_message(deleted))
        if len(self._deleted) != len(self._added):
            raise ValueError("marker template: added and deleted frames differ in layout")
        stamp = np.array([_SECONDS, _NANOSECONDS], dtype="<u4").tobytes()
        self._stamps = _offsets(self._deleted, stamp, slots, "the stamp")
        added_bytes = bytes(self._added)
        self._positions = np.array(
            [_offsets(added_bytes, s.astype("<f8").tobytes(), 1, "a slot")[0] for s in sentinels]
        )
        ends = np.append(self._stamps[1:], len(self._deleted))
        self._spans = [slice(int(a), int(b)) for a, b in zip(self._stamps, ends)]

    def serialize(self, stamp_ns: int, joints: np.ndarray, mask: np.ndarray) -> bytes:
        """joints (V, 3) model frame, mask (V,) observed -> the serialized MarkerArray of
        :func:`conversions.observation_to_marker_array` with this stamp."""
        mapping = self.mapping
        data = bytearray(self._added)
        positions = mapping.joints_to_slots(joints)
        observed = np.asarray(mask)[np.asarray(mapping.slot_joints)]
        for slot, span in enumerate(self._spans):
            if not observed[slot]:
                data[span] = self._deleted[span]
        view = np.frombuffer(data, dtype=np.uint8)
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        stamp = np.frombuffer(np.array([sec, nanosec], dtype="<u4").tobytes(), dtype=np.uint8)
        view[self._stamps[:, None] + np.arange(8)] = stamp
        values = np.where(observed[:, None], positions, 0.0).astype("<f8")
        view[self._positions[:, None] + np.arange(24)] = values.view(np.uint8).reshape(-1, 24)
        return bytes(data)


FrameSerializer = Callable[[int, np.ndarray, np.ndarray], bytes]


def frame_serializer(marker_type: str, frame_id: str, mapping: MarkerMapping) -> FrameSerializer:
    """``(stamp ns, joints (V, 3) model frame, mask (V,) observed) -> bytes`` of a serialized
    source frame: a PoseArray (``posearray``, NaN for the slots of missing joints) or a
    MarkerArray (``markerarray``, DELETE for them)."""
    if marker_type == "markerarray":
        return MarkerArrayTemplate(frame_id, mapping).serialize

    def poses(stamp_ns: int, joints: np.ndarray, mask: np.ndarray) -> bytes:
        return conversions.serialized_observation_poses(stamp_ns, frame_id, joints, mask, mapping)

    return poses
