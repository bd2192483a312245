"""``core.cdr_markers``: a serialized MarkerArray read without message objects gives every
marker's id, action and position and the first header, whatever else the markers carry."""

from __future__ import annotations

import numpy as np
import pytest
from geometry_msgs.msg import Point
from rclpy.serialization import serialize_message
from rclpy.time import Time
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray, UVCoordinate

from graph_motion_glow_ros.core.cdr_markers import decode_marker_array


def random_marker(rng: np.random.Generator) -> Marker:
    """A marker with strings, sequences and nested messages of random sizes (every field that
    moves the next marker's offset)."""

    def text(n: int) -> str:
        return "abcdefgh"[: int(rng.integers(0, n))]

    m = Marker(ns=text(9), id=int(rng.integers(-5, 50)), action=int(rng.integers(0, 4)))
    m.header.frame_id = text(7)
    m.header.stamp = Time(nanoseconds=int(rng.integers(0, 2**40))).to_msg()
    position = m.pose.position
    position.x, position.y, position.z = (float(v) for v in rng.normal(size=3))
    m.points = [Point(x=float(i)) for i in range(int(rng.integers(0, 3)))]
    m.colors = [ColorRGBA(r=0.5) for _ in range(int(rng.integers(0, 3)))]
    m.texture_resource, m.text, m.mesh_resource = text(5), text(6), text(4)
    m.texture.header.frame_id, m.texture.format = text(5), text(4)
    m.texture.data = bytes(int(rng.integers(0, 7)))
    m.uv_coordinates = [UVCoordinate(u=0.1) for _ in range(int(rng.integers(0, 3)))]
    m.mesh_file.filename, m.mesh_file.data = text(4), bytes(int(rng.integers(0, 5)))
    m.frame_locked = bool(rng.integers(0, 2))
    m.mesh_use_embedded_materials = bool(rng.integers(0, 2))
    return m


@pytest.mark.parametrize("seed", range(20))
def test_decoded_markers_equal_the_message(seed: int) -> None:
    rng = np.random.default_rng(seed)
    count = int(rng.integers(0, 6)) if seed < 15 else 60  # the last five: a mocap frame's size
    msg = MarkerArray(markers=[random_marker(rng) for _ in range(count)])
    decoded = decode_marker_array(serialize_message(msg))
    assert decoded.ids.tolist() == [m.id for m in msg.markers]
    assert decoded.actions.tolist() == [m.action for m in msg.markers]
    expected = [(m.pose.position.x, m.pose.position.y, m.pose.position.z) for m in msg.markers]
    assert np.array_equal(decoded.positions, np.array(expected).reshape(-1, 3))
    if msg.markers:
        first = msg.markers[0].header
        assert decoded.frame_id == first.frame_id
        assert decoded.stamp_ns == Time.from_msg(first.stamp).nanoseconds
    else:
        assert (decoded.stamp_ns, decoded.frame_id) == (0, "")


def test_a_truncated_or_absurd_message_raises_value_error() -> None:
    data = serialize_message(MarkerArray(markers=[random_marker(np.random.default_rng(1))]))
    for broken in (data[:3], data[:40], data[:-2], data[:4] + b"\xff\xff\xff\x7f" + data[8:]):
        with pytest.raises(ValueError):
            decode_marker_array(broken)
