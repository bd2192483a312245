"""A serialized ``visualization_msgs/MarkerArray`` (ROS 2 Jazzy) read without message objects.

rclpy turns every ``Marker`` of a MarkerArray into a dozen Python objects (header, pose, scale,
colour, lifetime, the texture image, the mesh file, ...), about 1.7 ms for 39 markers, all of it
holding Python's lock. The completer needs four things per marker: id, action and position, and
the first marker's header. :func:`decode_marker_array` walks the CDR bytes for exactly those and
skips the rest by its encoded sizes, with precompiled ``struct`` readers and the alignment
arithmetic inline, since a Python call per field would be most of the cost (for 39 markers
0.27–0.30× the time of a reader method per field on the 2-core test machine).

CDR (as rclpy writes it): a 4-byte encapsulation header (byte 1: 1 = little endian, 0 = big),
then the fields in declaration order, each aligned to its own size (8 for float64) relative to the
end of that header; strings as uint32 length (with the NUL) and bytes; sequences as uint32 count
and elements. A malformed or truncated message raises ``ValueError``.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

_ORIGIN = 4  # alignment is relative to the end of the encapsulation header
# pose.position (3 float64) then orientation and scale (7 float64), color (4 float32), lifetime
# (int32, uint32) and frame_locked (1 byte): fixed sizes with no padding after an aligned position
_POSITION_TO_POINTS = 24 + 56 + 16 + 8 + 1


@dataclass(frozen=True)
class DecodedMarkers:
    """What the completer reads of a MarkerArray: the first marker's header and per marker."""

    stamp_ns: int  # header stamp of the first marker (0 without markers)
    frame_id: str
    ids: np.ndarray  # (N,) int
    actions: np.ndarray  # (N,) int
    positions: np.ndarray  # (N, 3) float64, pose.position


def _walker(
    data: bytes, order: str
) -> tuple[Callable[[int], int], Callable[[int, int, int], int]]:
    """Two offset steps in ``data``: ``string(pos)`` and ``sequence(pos, element size,
    alignment)``, each from the offset of the field to the offset after it, their alignment
    arithmetic inline rather than in a call of its own."""
    uint32 = struct.Struct(order + "I").unpack_from

    def string(pos: int) -> int:
        pos += -(pos - _ORIGIN) % 4
        return pos + 4 + uint32(data, pos)[0]

    def sequence(pos: int, element: int, align: int) -> int:
        pos += -(pos - _ORIGIN) % 4
        count = uint32(data, pos)[0]
        pos += 4
        return pos + (-(pos - _ORIGIN) % align) + count * element if count else pos

    return string, sequence


def _first_header(data: bytes, order: str, pos: int) -> tuple[int, str]:
    """Stamp (ns) and frame_id of the header at ``pos`` (4-aligned)."""
    sec, nanosec, length = struct.unpack_from(order + "iII", data, pos)
    text = bytes(data[pos + 12 : pos + 12 + max(length - 1, 0)])
    return sec * 1_000_000_000 + nanosec, text.decode("utf-8", "replace")


def decode_marker_array(data: bytes) -> DecodedMarkers:
    """The header of the first marker and the id, action and position of every marker of a
    serialized MarkerArray."""
    if len(data) < _ORIGIN:
        raise ValueError("shorter than the CDR encapsulation header")
    order = "<" if data[1] == 1 else ">"
    string, sequence = _walker(data, order)
    triple, xyz = struct.Struct(order + "iii").unpack_from, struct.Struct(order + "3d").unpack_from
    try:
        count = struct.unpack_from(order + "I", data, _ORIGIN)[0]
        if count * 4 > len(data):
            raise ValueError(f"{count} markers cannot fit in {len(data)} bytes")
        ids, actions = np.zeros(count, dtype=np.int64), np.zeros(count, dtype=np.int64)
        positions = np.zeros((count, 3))
        stamp_ns, frame_id = _first_header(data, order, _ORIGIN + 4) if count else (0, "")
        pos = _ORIGIN + 4
        for index in range(count):
            pos = string(string(pos + (-(pos - _ORIGIN) % 4) + 8))  # header (stamp, frame_id), ns
            pos += -(pos - _ORIGIN) % 4
            ids[index], _, actions[index] = triple(data, pos)  # id, type, action
            pos += 12
            pos += -(pos - _ORIGIN) % 8
            positions[index] = xyz(data, pos)
            pos = sequence(pos + _POSITION_TO_POINTS, 24, 8)  # points
            pos = string(sequence(pos, 16, 4))  # colors, texture_resource
            pos = string(pos + (-(pos - _ORIGIN) % 4) + 8)  # texture.header (stamp, frame_id)
            pos = sequence(sequence(string(pos), 1, 1), 8, 4)  # format, data, uv_coordinates
            pos = string(string(string(pos)))  # text, mesh_resource, mesh_file.filename
            pos = sequence(pos, 1, 1) + 1  # mesh_file.data, mesh_use_embedded_materials
            if pos > len(data):
                raise ValueError(f"marker {index} runs past the end of the message")
    except struct.error as exc:
        raise ValueError(f"truncated: {exc}") from exc
    return DecodedMarkers(stamp_ns, frame_id, ids, actions, positions)
