"""A serialized ``visualization_msgs/MarkerArray`` (ROS 2 Jazzy) read without message objects.

rclpy turns every ``Marker`` of a MarkerArray into a dozen Python objects (header, pose, scale,
colour, lifetime, the texture image, the mesh file, ...), about 1.7 ms for 39 markers, all of it
holding Python's lock. The completer needs four things per marker: id, action and position, and
the first marker's header. :func:`decode_marker_array` walks the CDR bytes for exactly those and
skips the rest by its encoded sizes.

CDR (as rclpy writes it): a 4-byte encapsulation header (byte 1: 1 = little endian, 0 = big),
then the fields in declaration order, each aligned to its own size (8 for float64) relative to the
end of that header; strings as uint32 length (with the NUL) and bytes; sequences as uint32 count
and elements. A malformed or truncated message raises ``ValueError``.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

_ORIGIN = 4  # alignment is relative to the end of the encapsulation header


@dataclass(frozen=True)
class DecodedMarkers:
    """What the completer reads of a MarkerArray: the first marker's header and per marker."""

    stamp_ns: int  # header stamp of the first marker (0 without markers)
    frame_id: str
    ids: np.ndarray  # (N,) int
    actions: np.ndarray  # (N,) int
    positions: np.ndarray  # (N, 3) float64, pose.position


class _Reader:
    """Aligned reads from a CDR buffer."""

    def __init__(self, data: bytes) -> None:
        if len(data) < _ORIGIN:
            raise ValueError("shorter than the CDR encapsulation header")
        self.data = memoryview(data)
        self.order = "<" if data[1] == 1 else ">"
        self.pos = _ORIGIN

    def align(self, size: int) -> None:
        self.pos += -(self.pos - _ORIGIN) % size

    def unpack(self, fmt: str, size: int, align: int) -> tuple:
        self.align(align)
        try:
            values = struct.unpack_from(self.order + fmt, self.data, self.pos)
        except struct.error as exc:
            raise ValueError(f"truncated at byte {self.pos}: {exc}") from exc
        self.pos += size
        return values

    def uint32(self) -> int:
        return self.unpack("I", 4, 4)[0]

    def skip(self, count: int, element: int, align: int) -> None:
        """Skip a sequence payload of ``count`` elements of ``element`` bytes."""
        if count:
            self.align(align)
            self.pos += count * element
        if self.pos > len(self.data):
            raise ValueError("a sequence runs past the end of the message")

    def string(self) -> str:
        length = self.uint32()
        start = self.pos
        self.skip(length, 1, 1)
        return bytes(self.data[start : start + max(length - 1, 0)]).decode("utf-8", "replace")

    def skip_string(self) -> None:
        self.skip(self.uint32(), 1, 1)

    def header(self) -> tuple[int, str]:
        sec, nanosec = self.unpack("iI", 8, 4)
        return sec * 1_000_000_000 + nanosec, self.string()


def decode_marker_array(data: bytes) -> DecodedMarkers:
    """The header of the first marker and the id, action and position of every marker of a
    serialized MarkerArray."""
    reader = _Reader(data)
    count = reader.uint32()
    if count * 4 > len(data):
        raise ValueError(f"{count} markers cannot fit in {len(data)} bytes")
    stamp_ns, frame_id = 0, ""
    ids, actions = np.zeros(count, dtype=np.int64), np.zeros(count, dtype=np.int64)
    positions = np.zeros((count, 3))
    for index in range(count):
        header = reader.header()
        if index == 0:
            stamp_ns, frame_id = header
        reader.skip_string()  # ns
        ids[index], _, actions[index] = reader.unpack("iii", 12, 4)  # id, type, action
        positions[index] = reader.unpack("3d", 24, 8)
        reader.skip(4 + 3, 8, 8)  # orientation, scale
        reader.skip(4, 4, 4)  # color
        reader.skip(2, 4, 4)  # lifetime
        reader.skip(1, 1, 1)  # frame_locked
        reader.skip(reader.uint32(), 24, 8)  # points
        reader.skip(reader.uint32(), 16, 4)  # colors
        reader.skip_string()  # texture_resource
        reader.header()  # texture.header
        reader.skip_string()  # texture.format
        reader.skip(reader.uint32(), 1, 1)  # texture.data
        reader.skip(reader.uint32(), 8, 4)  # uv_coordinates
        reader.skip_string()  # text
        reader.skip_string()  # mesh_resource
        reader.skip_string()  # mesh_file.filename
        reader.skip(reader.uint32(), 1, 1)  # mesh_file.data
        reader.skip(1, 1, 1)  # mesh_use_embedded_materials
    return DecodedMarkers(stamp_ns, frame_id, ids, actions, positions)
