"""Per-joint filled errors on val for uniform ``linear_expert_factors``, one completer per factor.

Usage: python per_joint_errors.py SCALE JITTER FACTORS OUT.json  (e.g. 1.0 0.0 0,0.5,2,8 out.json)
Stores, per scenario and joint, the summed filled error (cm) of every factor and the count.
"""

import json
import sys
from dataclasses import replace

import numpy as np
import torch
from tqdm import tqdm

from graph_motion_glow_ros.core.completion import StreamingCompleter
from graph_motion_glow_ros.core.dataset import load_prepared
from graph_motion_glow_ros.core.evaluation_inputs import sample_clips
from graph_motion_glow_ros.core.performer import perform, performers
from graph_motion_glow_ros.core.representation import to_world
from graph_motion_glow_ros.core.stream_eval import scenario_masks, stream_clip
from graph_motion_glow_ros.evaluate import completion_config

SCENARIOS = (
    "RA LL RA+LL R4M RA/bursts LL/bursts RA+LL/bursts R4M/bursts RA/long LL/long RA+LL/long R4M/long"
).split()
WARMUP = 10


def main(scale: float, jitter: float, grid: list[float], out: str) -> None:
    torch.set_num_threads(1)
    data = load_prepared("data/bandai_all.npz")
    clips = sample_clips(data.clips_of("val"), 10, 0, 0)
    base = replace(completion_config(None), num_futures=0)
    models = {
        a: StreamingCompleter.from_checkpoint(
            None, replace(base, linear_expert_factors=(a,) * 21), device="cpu"
        )
        for a in grid
    }
    body = next(b for b in performers([scale], jitter) if b.jitter == jitter)
    played = [
        perform(c, body, body.bone_factors(data.skeleton, 0, i), data.skeleton)
        for i, c in enumerate(clips)
    ]
    worlds = [to_world(c) for c in played]
    total = {a: np.zeros((len(SCENARIOS), 21)) for a in grid}
    count = np.zeros((len(SCENARIOS), 21))
    for s, scenario in enumerate(tqdm(SCENARIOS)):
        masks = scenario_masks(scenario, s, played, data.skeleton, 0)
        for clip, world, mask in zip(played, worlds, masks):
            missing = ~mask[WARMUP:]
            count[s] += missing.sum(axis=0)
            for a, model in models.items():
                run = stream_clip(model, world, mask, clip.controls)
                error = 100 * np.linalg.norm(run.completed[WARMUP:] - world[WARMUP:], axis=-1)
                total[a][s] += (error * missing).sum(axis=0)
    result = {
        "grid": grid,
        "scenarios": SCENARIOS,
        "count": count.tolist(),
        "total": {str(a): t.tolist() for a, t in total.items()},
    }
    with open(out, "w") as file:
        json.dump(result, file)


if __name__ == "__main__":
    main(float(sys.argv[1]), float(sys.argv[2]), [float(a) for a in sys.argv[3].split(",")],
         sys.argv[4])
