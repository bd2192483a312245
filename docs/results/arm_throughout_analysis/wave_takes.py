"""Takes of the wave and raise gestures per split, content and style (docs/results.md §2).

From the repository root: PYTHONPATH=. python docs/results/arm_throughout_analysis/wave_takes.py
"""

import re
from collections import Counter

from graph_motion_glow_ros.core.dataset import load_prepared

data = load_prepared("data/bandai_all.npz")
for split in ("train", "val", "test"):
    takes: Counter = Counter()
    for clip in data.clips_of(split):
        match = re.match(r"dataset-\d_((?:wave|raise-up)-[a-z-]+)_([a-z]+)_\d+", clip.name)
        if match:
            takes[match.groups()] += 1
    print(
        split,
        ", ".join(f"{content} {style}: {n}" for (content, style), n in sorted(takes.items())),
    )
