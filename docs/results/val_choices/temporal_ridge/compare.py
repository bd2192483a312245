"""A ridge from the observed joints of the current and the previous ``lags`` frames against the
per-frame one, on val ground truth (root-local, no body estimate, no bone fit).

Usage: python compare.py  (prints, per lag count and alpha, the mean filled error in cm per set
and per joint)
"""

from collections.abc import Sequence

import numpy as np

from graph_motion_glow_ros.core.baselines import RidgeCompletion
from graph_motion_glow_ros.core.dataset import load_prepared
from graph_motion_glow_ros.core.representation import Clip

SETS = {"RA": [18, 19, 20], "LL": [2, 3, 4], "RA+LL": [2, 3, 4, 18, 19, 20], "LA": [14, 15, 16]}


def stacked(clips: Sequence[Clip], lags: int) -> np.ndarray:
    """Frames (N, (lags + 1) V, 3): each frame's joints, then its previous frames'."""
    rows = []
    for clip in clips:
        joints = clip.joints.astype(np.float64)
        if len(joints) > lags:
            frames = len(joints)
            shifted = [joints[lags - k : frames - k] for k in range(lags + 1)]
            rows.append(np.concatenate(shifted, axis=1))
    return np.concatenate(rows)


def main() -> None:
    """Print the table."""
    data = load_prepared("data/bandai_all.npz")
    num_joints = data.skeleton.num_joints
    for lags in (0, 1, 2, 4):
        train, val = stacked(data.clips_of("train"), lags), stacked(data.clips_of("val"), lags)
        for alpha in (1e-3, 1e-2, 1e-1, 1.0):
            ridge = RidgeCompletion.fit(train, {}, alpha=alpha)
            cells = []
            for name, joints in SETS.items():
                mask = np.ones(val.shape[:2], dtype=bool)
                for k in range(lags + 1):  # the set is missing in every frame used
                    mask[:, [j + k * num_joints for j in joints]] = False
                filled = ridge.predict(val, mask)
                error = 100 * np.linalg.norm(filled[:, joints] - val[:, joints], axis=-1)
                per_joint = " ".join(f"{e:.1f}" for e in error.mean(0))
                cells.append(f"{name} {error.mean():.2f} ({per_joint})")
            print(lags, alpha, " | ".join(cells), flush=True)


if __name__ == "__main__":
    main()
