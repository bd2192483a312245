"""A tick's cost back to back against ticks spaced as the node spaces them (docs/results.md §3).

One process, one thread, the bundled model, a bundled walk with the right arm missing: every frame
of the clip is ticked (no futures) with 0, 10 or 50 ms of sleep before each tick, the spacings
alternated three times; the median tick per spacing and round. From the repository root:
PYTHONPATH=. python docs/results/tick_spacing_dec25/tick_spacing.py
"""

import time

import numpy as np
import torch

from graph_motion_glow_ros.core.clips import load_clip
from graph_motion_glow_ros.core.completion import StreamingCompleter
from graph_motion_glow_ros.core.masking import joint_set_indices

torch.set_num_threads(1)
completer = StreamingCompleter.from_checkpoint(None)
clip = load_clip(
    "graph_motion_glow_ros/samples/bandai_samples.npz", "dataset-2_walk-turn-left_active_022"
)
mask = np.ones(clip.skeleton.num_joints, dtype=bool)
mask[list(joint_set_indices("RA", clip.skeleton))] = False


def median_tick_ms(sleep_s: float) -> float:
    """The median tick (ms) over the clip's frames after its first 10, ``sleep_s`` before each."""
    completer.reset()
    times = []
    for t in range(clip.num_frames):
        positions = np.where(mask[:, None], clip.world[t], np.nan)
        if sleep_s:
            time.sleep(sleep_s)
        started = time.perf_counter()
        completer.tick(positions, mask, clip.controls[t], num_futures=0)
        times.append(time.perf_counter() - started)
    return 1e3 * float(np.median(times[10:]))


spacings = (0.0, 0.01, 0.05)
rounds = [[median_tick_ms(s) for s in spacings] for _ in range(3)]
for spacing, column in zip(spacings, np.array(rounds).T):
    runs = " / ".join(f"{v:.2f}" for v in column)
    print(f"sleep {1000 * spacing:4.0f} ms before each tick: median tick {runs} ms")
