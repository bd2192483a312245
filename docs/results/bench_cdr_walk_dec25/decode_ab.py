"""Decode time of one 39-marker MarkerArray frame, the reader of code 5be4c88 against this one's.

5 x 2000 decodes alternating, medians (docs/results.md §3). From the repository root:
PYTHONPATH=. python docs/results/bench_cdr_walk_dec25/decode_ab.py
"""

import subprocess
import sys
import time
import types
from collections.abc import Callable

import numpy as np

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
