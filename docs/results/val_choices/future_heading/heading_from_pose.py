"""Val: what predicts the root's heading change over the next second (a lead for the futures).

For every frame t of the train and val clips with 20 frames before and H = 20 after, the target
is the root's yaw change from t to t + H (rad). Predictions: none (0), the frame's yaw rate held
for 1 s, a quarter of it, and ridge regressions fitted on train from the root-local pose (63), its
change over two frames (63) and the controls (the frame's and the mean of the last 20), or from
the controls alone. Prints the RMS error (rad) on val.

Usage: PYTHONPATH=. python heading_from_pose.py > heading_from_pose.txt
"""

import numpy as np

from graph_motion_glow_ros.core.dataset import PreparedData, load_prepared
from graph_motion_glow_ros.core.representation import wrap_angle

HORIZON = 20
PAST = 20


def frames_of(data: PreparedData, split: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Features (N, 132), the heading change (N,) and the frame's yaw rate (N,) of a split."""
    features, change, yaw_rate = [], [], []
    for clip in data.clips_of(split):
        joints, controls, root = clip.joints, clip.controls, clip.root
        t = np.arange(PAST, len(joints) - HORIZON)
        if not len(t):
            continue
        past = np.mean([controls[t - k] for k in range(PAST)], axis=0)
        pose = joints[t].reshape(len(t), -1)
        moved = (joints[t] - joints[t - 2]).reshape(len(t), -1)
        features.append(np.concatenate([pose, moved, controls[t], past], axis=1))
        change.append(wrap_angle(root[t + HORIZON, 2] - root[t, 2]))
        yaw_rate.append(controls[t, 2])
    return np.concatenate(features), np.concatenate(change), np.concatenate(yaw_rate)


def rms(error: np.ndarray) -> float:
    """Root mean square."""
    return float(np.sqrt(np.mean(error**2)))


def main() -> None:
    """Print the RMS error (rad) of each prediction on val."""
    data = load_prepared("data/bandai_all.npz")
    seconds = HORIZON / data.fps
    train, target, _ = frames_of(data, "train")
    val, truth, yaw_rate = frames_of(data, "val")
    print(f"val, heading change over {seconds:g} s, RMS error (rad), {len(truth)} frames")
    print(f"  none (0): {rms(truth):.3f}")
    print(f"  the frame's yaw rate held: {rms(truth - yaw_rate * seconds):.3f}")
    print(f"  a quarter of it: {rms(truth - 0.25 * yaw_rate * seconds):.3f}")
    mean, scale = train.mean(axis=0), train.std(axis=0) + 1e-6
    for name, columns in (
        ("pose, its change, controls", slice(None)),
        ("pose and its change", slice(0, 126)),
        ("controls alone", slice(126, None)),
    ):
        a = (train[:, columns] - mean[columns]) / scale[columns]
        b = (val[:, columns] - mean[columns]) / scale[columns]
        for strength in (1e-8, 1e-7, 1e-5, 1e-3, 1e-1):
            weights = np.linalg.solve(
                a.T @ a + strength * len(a) * np.eye(a.shape[1]), a.T @ (target - target.mean())
            )
            predicted = b @ weights + target.mean()
            print(f"  ridge from {name}, strength {strength:g}: {rms(truth - predicted):.3f}")


if __name__ == "__main__":
    main()
