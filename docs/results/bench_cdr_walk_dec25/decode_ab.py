"""The MarkerArray reader of code 5be4c88 against this one's (docs/results.md §3).

The decode time of one 39-marker frame (5 x 2000 decodes alternating, medians), then 20 000
random messages (test/test_cdr_markers.py's markers, 1-3 bytes overwritten, 30 % truncated), which
both must decode alike or both reject with ValueError. From the repository root:
PYTHONPATH=.:test python docs/results/bench_cdr_walk_dec25/decode_ab.py
"""

import subprocess
import sys
import time
import types
from collections.abc import Callable

import numpy as np
from rclpy.serialization import serialize_message
from test_cdr_markers import random_marker
from visualization_msgs.msg import MarkerArray

from graph_motion_glow_ros.core.cdr_markers import decode_marker_array
from graph_motion_glow_ros.core.marker_mapping import MarkerMapping
from graph_motion_glow_ros.core.skeleton import Skeleton
from graph_motion_glow_ros.ros.marker_template import MarkerArrayTemplate

before = types.ModuleType("cdr_markers_5be4c88")
sys.modules[before.__name__] = before  # dataclasses look their module up
source = ["git", "show", "5be4c88:graph_motion_glow_ros/core/cdr_markers.py"]
exec(subprocess.run(source, check=True, capture_output=True, text=True).stdout, before.__dict__)

skeleton = Skeleton.load()
mapping = MarkerMapping.load("markers39_mm_yup", skeleton)
mask = np.ones(skeleton.num_joints, dtype=bool)
mask[[3, 4, 5]] = False
joints = np.random.default_rng(0).normal(size=(skeleton.num_joints, 3))
data = MarkerArrayTemplate("world", mapping).serialize(123_456_789, joints, mask)

old, new = before.decode_marker_array(data), decode_marker_array(data)
assert (old.stamp_ns, old.frame_id) == (new.stamp_ns, new.frame_id)
assert np.array_equal(old.ids, new.ids) and np.array_equal(old.actions, new.actions)
assert np.array_equal(old.positions, new.positions)


def ms_per_decode(decode: Callable[[bytes], object], repeats: int = 2000) -> float:
    """Mean milliseconds of one decode of the frame."""
    decode(data)
    start = time.perf_counter()
    for _ in range(repeats):
        decode(data)
    return 1e3 * (time.perf_counter() - start) / repeats


runs = {"5be4c88": [], "now": []}
for _ in range(5):
    runs["5be4c88"].append(ms_per_decode(before.decode_marker_array))
    runs["now"].append(ms_per_decode(decode_marker_array))
medians = {name: float(np.median(values)) for name, values in runs.items()}
print(
    {name: round(value, 4) for name, value in medians.items()},
    "ratio",
    round(medians["now"] / medians["5be4c88"], 3),
)


def outcome(decode: Callable[[bytes], object], message: bytes) -> tuple:
    """What ``decode`` gives for ``message``: its fields, or that it raised ValueError."""
    try:
        got = decode(message)
    except ValueError:
        return ("ValueError",)
    return (
        got.stamp_ns,
        got.frame_id,
        got.ids.tolist(),
        got.actions.tolist(),
        got.positions.tobytes(),
    )


rng = np.random.default_rng(7)
for trial in range(20_000):
    markers = [random_marker(rng) for _ in range(int(rng.integers(0, 4)))]
    message = bytearray(serialize_message(MarkerArray(markers=markers)))
    for _ in range(int(rng.integers(1, 4))):
        message[int(rng.integers(0, len(message)))] = int(rng.integers(0, 256))
    if rng.random() < 0.3:
        message = message[: int(rng.integers(0, len(message) + 1))]
    message = bytes(message)
    old, new = outcome(before.decode_marker_array, message), outcome(decode_marker_array, message)
    assert old == new, (trial, old[:1], new[:1])
print("20000 random messages: the same output or the same ValueError from both readers")
