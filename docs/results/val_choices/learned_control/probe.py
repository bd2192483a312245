"""Val: which held control puts a future's root nearest the performer's one second on.

A future without ``cmd_vel`` holds one control for its H = 20 frames. For every frame t of the
val clips with 20 frames before and H after, the root is dead-reckoned from root[t] with the held
control and scored against root[t + H]: position error (cm) and heading error (rad RMS).
Controls: none; the root's mean motion over the latest second with its yaw rate times 0.25 (what
the completer held before, ``estimated_yaw_rate_factor``) or times 1; the true mean of the next
second (what a command the motion follows gives: a bound); and the learned control of
``core/future_control.py`` (fitted on train with mirrored copies) at every ridge strength of a
grid.

Usage: PYTHONPATH=. python probe.py > probe.txt (``probe.py test`` scores the test split with
the strength chosen here, as docs/results/learned_control_test/probe_test.txt does)
"""

import sys
from dataclasses import replace

import numpy as np

from graph_motion_glow_ros.core.dataset import load_prepared
from graph_motion_glow_ros.core.future_control import (
    FutureControlConfig,
    fit_future_control,
    training_frames,
)
from graph_motion_glow_ros.core.representation import Clip, integrate_controls, wrap_angle

STRENGTHS = (1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1)


def roots_of(clips: list[Clip], config: FutureControlConfig) -> tuple[np.ndarray, np.ndarray]:
    """The roots (N, 3) at t and t + H of the frames of :func:`training_frames`, in its order."""
    start, end = [], []
    for clip in clips:
        t = np.arange(config.past_frames, len(clip.joints) - config.horizon_frames)
        start.append(clip.root[t])
        end.append(clip.root[t + config.horizon_frames])
    return np.concatenate(start), np.concatenate(end)


def scored(
    held: np.ndarray, start: np.ndarray, end: np.ndarray, horizon: int, fps: float
) -> tuple[float, float]:
    """Mean root position error (cm) and RMS heading error (rad) after ``horizon`` frames."""
    errors, headings = [], []
    for control, root0, root1 in zip(held, start, end):
        reached = integrate_controls(np.repeat(control[None], horizon + 1, 0), fps, root0)[-1]
        errors.append(np.linalg.norm(reached[:2] - root1[:2]))
        headings.append(wrap_angle(reached[2] - root1[2]))
    return 100 * float(np.mean(errors)), float(np.sqrt(np.mean(np.square(headings))))


def main(split: str = "val") -> None:
    """Print each held control's errors on ``split`` (on test only the chosen strength)."""
    data = load_prepared("data/bandai_all.npz")
    config = FutureControlConfig()
    train, clips = data.clips_of("train"), data.clips_of(split)
    strengths = STRENGTHS if split == "val" else (config.strength,)
    features, truth = training_frames(clips, data.skeleton, replace(config, mirrored=False))
    start, end = roots_of(clips, config)
    past = features[:, -3:]
    print(
        f"{split}, {len(truth)} frames, root after {config.horizon_frames / data.fps:g} s: "
        "position error cm, heading error rad RMS"
    )
    rows = {
        "none": np.zeros_like(truth),
        "recent motion, yaw rate x 0.25": past * [1, 1, 0.25],
        "recent motion, yaw rate x 1": past,
        "the next second's true mean": truth,
    }
    for strength in strengths:
        fitted = fit_future_control(train, data.skeleton, replace(config, strength=strength))
        rows[f"learned, strength {strength:g}"] = fitted.predict(features)
    for name, held in rows.items():
        position, heading = scored(held, start, end, config.horizon_frames, data.fps)
        print(f"  {name:32s} {position:6.2f} cm  {heading:.3f} rad")


if __name__ == "__main__":
    main(*sys.argv[1:])
