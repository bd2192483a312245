"""Per-joint filled errors on val for uniform ``linear_expert_factors``, one completer per factor.

Usage: python per_joint_errors.py SCALE JITTER FACTORS OUT.json [CLIPS [SCENARIO ...]]
(e.g. 1.0 0.0 0,0.5,2,8 out.json; CLIPS 10 and the 12 scenarios below by default; the environment
variable MODEL names another model file than the bundled one).
Stores, per scenario and joint, the summed filled error (cm) of every factor and the count, also
for the frames where the joint is *bracketed*: filled with its parent and every child observed.
"""

import json
import os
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


def bracketed(mask: np.ndarray, parents: tuple[int, ...]) -> np.ndarray:
    """(T, V): filled joints with at least one child whose parent (if any) and children are
    observed."""
    result = ~mask.copy()
    for j in range(mask.shape[1]):
        children = [c for c, p in enumerate(parents) if p == j]
        result[:, j] &= bool(children) & mask[:, children].all(axis=1)
        if parents[j] >= 0:
            result[:, j] &= mask[:, parents[j]]
    return result


def main(
    scale: float, jitter: float, grid: list[float], out: str, num_clips: int, scenarios: list[str]
) -> None:
    torch.set_num_threads(1)
    data = load_prepared("data/bandai_all.npz")
    clips = sample_clips(data.clips_of("val"), num_clips, 0, 0)
    base = replace(completion_config(None), num_futures=0)
    models = {
        a: StreamingCompleter.from_checkpoint(
            os.environ.get("MODEL"), replace(base, linear_expert_factors=(a,) * 21), device="cpu"
        )
        for a in grid
    }
    body = next(b for b in performers([scale], jitter) if b.jitter == jitter)
    played = [
        perform(c, body, body.bone_factors(data.skeleton, 0, i), data.skeleton)
        for i, c in enumerate(clips)
    ]
    worlds = [to_world(c) for c in played]
    total = {a: np.zeros((len(scenarios), 21)) for a in grid}
    count = np.zeros((len(scenarios), 21))
    pinned_total = {a: np.zeros((len(scenarios), 21)) for a in grid}
    pinned_count = np.zeros((len(scenarios), 21))
    for s, scenario in enumerate(tqdm(scenarios)):
        masks = scenario_masks(scenario, s, played, data.skeleton, 0)
        for clip, world, mask in zip(played, worlds, masks):
            missing = ~mask[WARMUP:]
            count[s] += missing.sum(axis=0)
            pinned = bracketed(mask[WARMUP:], data.skeleton.parents)
            pinned_count[s] += pinned.sum(axis=0)
            for a, model in models.items():
                run = stream_clip(model, world, mask, clip.controls)
                error = 100 * np.linalg.norm(run.completed[WARMUP:] - world[WARMUP:], axis=-1)
                total[a][s] += (error * missing).sum(axis=0)
                pinned_total[a][s] += (error * pinned).sum(axis=0)
    result = {
        "grid": grid,
        "scenarios": scenarios,
        "clips": [c.name for c in clips],
        "count": count.tolist(),
        "total": {str(a): t.tolist() for a, t in total.items()},
        "bracketed_count": pinned_count.tolist(),
        "bracketed_total": {str(a): t.tolist() for a, t in pinned_total.items()},
    }
    with open(out, "w") as file:
        json.dump(result, file)


if __name__ == "__main__":
    main(
        float(sys.argv[1]),
        float(sys.argv[2]),
        [float(a) for a in sys.argv[3].split(",")],
        sys.argv[4],
        int(sys.argv[5]) if len(sys.argv) > 5 else 10,
        sys.argv[6:] or SCENARIOS,
    )
