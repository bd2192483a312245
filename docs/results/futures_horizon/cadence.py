"""Do the sampled walks lag or lead the performer's stride? (docs/results.md §2).

The val clips of walks, runs and dashes (N drawn, seed 0), RA, body x1.0, the node's settings,
futures every 10th tick: the root-relative distance (cm) of each sample's last frame (t + H) to
the truth at t + H + d for d = -6..6 frames, per d for the mean and the best of the 8 samples and
for zero velocity, and the d at which each sample lies nearest. From the repository root:
PYTHONPATH=. python docs/results/futures_horizon/cadence.py val 20 > OUT.txt   (~3 minutes)
"""

import sys

import numpy as np
import torch

from graph_motion_glow_ros.core.completion import StreamingCompleter
from graph_motion_glow_ros.core.dataset import load_prepared
from graph_motion_glow_ros.core.evaluation_inputs import sample_clips
from graph_motion_glow_ros.core.future_eval import root_relative
from graph_motion_glow_ros.core.performer import perform, performers
from graph_motion_glow_ros.core.representation import to_world
from graph_motion_glow_ros.core.stream_eval import future_ticks, scenario_masks, stream_clip
from graph_motion_glow_ros.evaluate import completion_config

SHIFTS = np.arange(-6, 7)
GAITS = ("walk", "run", "dash")


def main(split: str, count: int) -> None:
    """Print the distances by shift and the samples' nearest shifts."""
    torch.set_num_threads(1)
    data = load_prepared("data/bandai_all.npz")
    body = next(b for b in performers([1.0], 0.0))
    gaits = [c for c in data.clips_of(split) if any(k in c.name for k in GAITS)]
    clips = sample_clips(gaits, count, 0, 0)
    played = [
        perform(c, body, body.bone_factors(data.skeleton, 0, i), data.skeleton)
        for i, c in enumerate(clips)
    ]
    model = StreamingCompleter.from_checkpoint(None, completion_config(None), device="cpu")
    masks = scenario_masks("RA", 0, played, data.skeleton, 0)
    samples, held = [], []
    for clip, mask in zip(played, masks):
        world = to_world(clip)
        run = stream_clip(model, world, mask, clip.controls, futures_every=10)
        horizon = run.futures.shape[2]
        local = root_relative(world, data.skeleton.hips)
        for t in future_ticks(run, len(world), 10):
            if t + horizon + SHIFTS[-1] >= len(world):
                continue
            last = root_relative(run.futures[t], data.skeleton.hips)[:, horizon - 1]  # (K, V, 3)
            truth = local[t + horizon + SHIFTS]  # (D, V, 3)
            samples.append(100 * np.linalg.norm(last[:, None] - truth[None], axis=-1).mean(-1))
            held.append(100 * np.linalg.norm(local[t][None] - truth, axis=-1).mean(-1))
    errors, zero = np.stack(samples), np.stack(held)  # (N, K, D), (N, D)
    print(f"{split}: {len(clips)} clips, {len(errors)} ticks")
    print("shift d (frames):    ", " ".join(f"{d:5d}" for d in SHIFTS))
    print("mean of 8, cm:       ", " ".join(f"{v:5.2f}" for v in errors.mean((0, 1))))
    print("min of 8, cm:        ", " ".join(f"{v:5.2f}" for v in errors.min(1).mean(0)))
    print("zero velocity, cm:   ", " ".join(f"{v:5.2f}" for v in zero.mean(0)))
    nearest = SHIFTS[errors.argmin(2)].ravel()
    median = np.median(nearest)
    print(f"each sample's nearest shift: mean {nearest.mean():.2f}, median {median:.0f}")
    print("histogram:", {int(d): int((nearest == d).sum()) for d in SHIFTS})


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]))
