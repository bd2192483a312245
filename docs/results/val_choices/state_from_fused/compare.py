"""Val: the recurrent state goes on from the candidate nearest the flow's own estimate (the
bundled code) or from the one nearest the estimate fused with the linear expert.

Usage: python compare.py SCALE JITTER SPLIT OUT.json  (e.g. 1.0 0.0 val out.json)
"""

import json
import sys
import types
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


def continue_from_fused(self, candidates, states, observed, mask):
    """FlowFiller._continue_from with the state taken nearest the fused estimate."""
    estimate = self._with_linear_expert(self._estimate(candidates, observed, mask), mask)
    self.state = states.select(int(((candidates - estimate[0]) ** 2).sum(axis=(1, 2)).argmin()))
    return estimate


def main(scale: float, jitter: float, split: str, out: str) -> None:
    torch.set_num_threads(1)
    data = load_prepared("data/bandai_all.npz")
    clips = sample_clips(data.clips_of(split), 10, 0, 0)
    base = replace(completion_config(None), num_futures=0)
    models = {k: StreamingCompleter.from_checkpoint(None, base, device="cpu") for k in ("flow", "fused")}
    models["fused"].filler._continue_from = types.MethodType(continue_from_fused, models["fused"].filler)
    body = next(b for b in performers([scale], jitter) if b.jitter == jitter)
    played = [
        perform(c, body, body.bone_factors(data.skeleton, 0, i), data.skeleton)
        for i, c in enumerate(clips)
    ]
    worlds = [to_world(c) for c in played]
    sums = {k: [[0.0, 0] for _ in SCENARIOS] for k in models}
    for i, scenario in enumerate(tqdm(SCENARIOS)):
        masks = scenario_masks(scenario, i, played, data.skeleton, 0)
        for clip, world, mask in zip(played, worlds, masks):
            missing = ~mask[WARMUP:]
            for name, model in models.items():
                run = stream_clip(model, world, mask, clip.controls)
                error = 100 * np.linalg.norm(run.completed[WARMUP:] - world[WARMUP:], axis=-1)
                sums[name][i][0] += float((error * missing).sum())
                sums[name][i][1] += int(missing.sum())
    with open(out, "w") as file:
        json.dump({"scenarios": SCENARIOS, "runs": sums}, file)
    for name, rows in sums.items():
        print(name, " ".join(f"{s} {e / n:.3f}" for s, (e, n) in zip(SCENARIOS, rows)))


if __name__ == "__main__":
    main(float(sys.argv[1]), float(sys.argv[2]), sys.argv[3], sys.argv[4])
