"""Val and test: what a ghost or swapped marker does to the learned control, and how often
clean frames leave the range of training (``LearnedControl.covers``).

For 3000 val frames (of :func:`training_frames`, drawn at random) the latest pose is glitched:
two markers swapped, one marker moved by a Gaussian of 30 cm, or of 1 m per axis (a third
each), in the pose and in its change alike (the glitch is new in the latest tick). Printed: the
change of the predicted yaw rate (the map bounded by ``limit``) and of the unbounded map, and
the share of glitched frames whose features leave the training range (where the completer holds
the mean motion instead). Then the share of clean val and test frames that leave it.

Usage: PYTHONPATH=. python glitches.py > glitches.txt
"""

import numpy as np

from graph_motion_glow_ros.core.checkpoint import read_payload
from graph_motion_glow_ros.core.dataset import load_prepared
from graph_motion_glow_ros.core.future_control import (
    FutureControlConfig,
    stored_future_control,
    training_frames,
)

GLITCHES = ("two markers swapped", "one marker ~30 cm off", "one marker ~1 m off")


def glitched(features: np.ndarray, joints: int, kind: int, rng: np.random.Generator) -> np.ndarray:
    """``features`` (F,) with the latest pose glitched by ``kind`` (an index of GLITCHES)."""
    pose = features[: 3 * joints].reshape(joints, 3).copy()
    if kind == 0:
        a, b = rng.choice(joints, 2, replace=False)
        pose[[a, b]] = pose[[b, a]]
    else:
        pose[rng.integers(joints)] += rng.normal(0, 0.3 if kind == 1 else 1.0, 3)
    out = features.copy()
    out[: 3 * joints] = pose.ravel()
    out[3 * joints : 6 * joints] += pose.ravel() - features[: 3 * joints]
    return out


def main() -> None:
    """Print the glitches' effects and the clean frames out of range."""
    data = load_prepared("data/bandai_all.npz")
    learned = stored_future_control(
        read_payload("graph_motion_glow_ros/models/stmg_realtime.pt"), wanted=True
    )
    config, joints = FutureControlConfig(mirrored=False), data.skeleton.num_joints
    rng = np.random.default_rng(0)
    val, _ = training_frames(data.clips_of("val"), data.skeleton, config)
    print(f"limit (forward m/s, left m/s, yaw rad/s): {np.round(learned.limit, 2).tolist()}")
    for kind, name in enumerate(GLITCHES):
        bounded, unbounded, left = [], [], []
        for row in rng.integers(len(val), size=1000):
            clean, bad = val[row], glitched(val[row], joints, kind, rng)
            raw = learned.unbounded(bad)
            bounded.append(abs(learned.predict(bad)[2] - learned.predict(clean)[2]))
            unbounded.append(abs(raw[2] - learned.predict(clean)[2]))
            left.append(not learned.covers(bad))
        kept = [change for change, out in zip(bounded, left) if not out]
        print(
            f"{name:24s} yaw change rad/s median {np.median(bounded):.2f}, max {max(bounded):.2f} "
            f"(unbounded max {max(unbounded):.1f}); out of range {100 * np.mean(left):.1f} %, "
            f"the rest's yaw change median {np.median(kept):.2f}"
        )
    for split in ("val", "test"):
        frames, _ = training_frames(data.clips_of(split), data.skeleton, config)
        left = np.mean([not learned.covers(row) for row in frames])
        print(f"clean {split} frames out of range: {100 * left:.3f} % of {len(frames)}")


if __name__ == "__main__":
    main()
