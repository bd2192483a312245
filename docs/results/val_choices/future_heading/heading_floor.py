"""The heading's share of the futures' root-relative error: the true future pose on the held path.

At every 10th tick (from frame 10) of the clips, the clip's own root-local poses of the next second
are placed on the root path dead-reckoned from the tick's control held (as
``completion.futures_to_world`` places a sample), and on the same path with a zero yaw rate. Prints
their root-relative FDE at 1 s (mean per-joint distance, cm, every joint minus the hips) beside
zero velocity, and the residual heading change (true − held yaw rate × 1 s, rad).

Usage: python heading_floor.py   (val: 30 sampled clips and all; test: 10 and all)
"""

import numpy as np

from graph_motion_glow_ros.core.dataset import load_prepared
from graph_motion_glow_ros.core.evaluation_inputs import sample_clips
from graph_motion_glow_ros.core.future_eval import root_relative
from graph_motion_glow_ros.core.representation import integrate_controls, local_to_world, to_world

WARMUP, EVERY, HORIZON, CM = 10, 10, 20, 100.0


def distance(a: np.ndarray, b: np.ndarray, hips: int) -> float:
    """Mean per-joint root-relative distance (cm) of two poses (V, 3)."""
    return float(
        CM * np.linalg.norm(root_relative(a, hips) - root_relative(b, hips), axis=-1).mean()
    )


def main() -> None:
    """Both splits, printed."""
    data = load_prepared("data/bandai_all.npz")
    hips = data.skeleton.hips
    for split, count in (("val", 30), ("val", 0), ("test", 10), ("test", 0)):
        clips = data.clips_of(split)
        clips = sample_clips(clips, count, 0, 0) if count else clips
        held, straight, zero, residual = [], [], [], []
        for clip in clips:
            world = to_world(clip)
            for t in range(WARMUP, len(world) - HORIZON - 1, EVERY):
                truth = world[t + HORIZON]
                for yaw_rate, out in ((clip.controls[t, 2], held), (0.0, straight)):
                    control = np.array([*clip.controls[t, :2], yaw_rate])
                    path = np.repeat(control[None], HORIZON + 1, axis=0)
                    end = integrate_controls(path, clip.fps, clip.root[t])[-1]
                    out.append(
                        distance(local_to_world(clip.joints[t + HORIZON], end), truth, hips)
                    )
                zero.append(distance(world[t], truth, hips))
                turn = clip.root[t + HORIZON, 2] - clip.root[t, 2]
                residual.append(turn - clip.controls[t, 2] * HORIZON / clip.fps)
        base = np.mean(zero)
        r = np.abs(residual)
        print(
            f"{split} {len(clips)} clips, {len(zero)} ticks: true pose on the held path"
            f" {np.mean(held):.2f} cm ({np.mean(held) / base:.2f}x), with a zero yaw rate"
            f" {np.mean(straight):.2f} ({np.mean(straight) / base:.2f}x),"
            f" zero velocity {base:.2f};"
            f" heading residual RMS {np.sqrt(np.mean(np.square(residual))):.2f} rad,"
            f" median |.| {np.median(r):.2f}, p90 {np.percentile(r, 90):.2f}"
        )


if __name__ == "__main__":
    main()
