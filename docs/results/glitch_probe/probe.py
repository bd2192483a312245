"""Glitched whole ticks and the adapted expert: the right arm's completion after them.

A val clip streamed through the bundled model's completer, every joint observed except the right
arm in every third tick; whole ticks 5–8 carry glitches (5 and 6: every position × 1000, 7: 5 m of
noise on every joint, 8: the hands swapped), or none (``clean``). Prints the right arm's error in
the ticks that miss it, at a few ticks, and the worst after tick 20.

Usage: PYTHONPATH=. python probe.py glitched|clean
"""

import sys
from dataclasses import replace

import numpy as np
import torch

from graph_motion_glow_ros.core.completion import StreamingCompleter
from graph_motion_glow_ros.core.dataset import load_prepared
from graph_motion_glow_ros.core.representation import to_world
from graph_motion_glow_ros.evaluate import completion_config

RIGHT_ARM = [18, 19, 20]


def main(glitched: bool) -> None:
    """Stream the clip and print the right arm's error."""
    torch.set_num_threads(1)
    data = load_prepared("data/bandai_all.npz")
    clip = data.clips_of("val")[5]
    world = to_world(clip)
    config = replace(completion_config(None), num_futures=0)
    completer = StreamingCompleter.from_checkpoint(None, config, device="cpu")
    rng = np.random.default_rng(0)
    every = np.ones(21, dtype=bool)
    arm_missing = every.copy()
    arm_missing[RIGHT_ARM] = False
    worst = 0.0
    for t in range(300):
        pose = world[t % len(world)].copy()
        mask = every if t % 3 else arm_missing
        if glitched and t in (5, 6):
            pose *= 1000.0
        if glitched and t == 7:
            pose += rng.normal(0.0, 5.0, pose.shape)
        if glitched and t == 8:
            pose[[16, 20]] = pose[[20, 16]]
        result = completer.tick(pose, mask, clip.controls[t % len(world)])
        assert np.isfinite(result.completed).all() and np.isfinite(result.uncertainty).all()
        if t > 20 and not mask.all():
            error = 100 * np.linalg.norm(result.completed[RIGHT_ARM] - pose[RIGHT_ARM], axis=-1)
            worst = max(worst, float(error.mean()))
            if t % 60 == 0:
                learned = completer.body_diagnostics()["performer_expert_ticks"]
                print(
                    f"tick {t}: right arm {error.mean():.1f} cm (expert learned {learned} ticks)"
                )
    print(f"worst after tick 20: {worst:.1f} cm")


if __name__ == "__main__":
    main(sys.argv[1] == "glitched")
