"""The spread's unit: how far the next second's mean control lies from a frame's own (train split).

Usage: PYTHONPATH=. python spread_scale.py [data/bandai_all.npz]
Prints, per split, the std of (mean control over the next 20 frames - the frame's control) and
of (that mean - the latest 20 frames' mean), per component (forward m/s, sideways m/s, yaw rad/s).
"""

import sys

import numpy as np

from graph_motion_glow_ros.core.representation import mean_controls

HORIZON = 20  # one second at 20 fps


def main() -> None:
    """Print the residuals' std of the train and val splits."""
    data = np.load(sys.argv[1] if len(sys.argv) > 1 else "data/bandai_all.npz")
    offsets, controls, splits = data["offsets"], data["controls"], data["splits"]
    for split in ("train", "val"):
        own, past = [], []
        for i in np.flatnonzero(splits == split):
            clip = controls[offsets[i] : offsets[i + 1]].astype(np.float64)
            if len(clip) <= HORIZON:
                continue
            ahead = mean_controls(clip, HORIZON, ahead=True)[:-HORIZON]
            own.append(ahead - clip[:-HORIZON])
            past.append(ahead - mean_controls(clip, HORIZON)[:-HORIZON])
        print(
            f"{split}: next second's mean - the frame's control, std "
            f"{np.concatenate(own).std(axis=0).round(3)}; - the latest second's mean, std "
            f"{np.concatenate(past).std(axis=0).round(3)}"
        )


if __name__ == "__main__":
    main()
