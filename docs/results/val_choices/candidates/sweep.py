"""Filled errors and calibration on val for completer settings, one completer per setting.

Usage: python sweep.py SCALE JITTER OUT.json NAME=VALUE[,NAME=VALUE...] ...
(e.g. ``1.0 0.0 out.json num_candidates=16 num_candidates=32 candidate_temperature=0.7``;
an empty string is the bundled config). Stores per setting and scenario the summed filled error
(cm), the count and the 1σ/2σ coverage counts of the published uncertainty.
"""

import json
import sys
from dataclasses import replace

import numpy as np
import torch
from tqdm import tqdm

from graph_motion_glow_ros.core.completion import CompletionConfig, StreamingCompleter
from graph_motion_glow_ros.core.dataset import load_prepared
from graph_motion_glow_ros.core.evaluation_inputs import sample_clips
from graph_motion_glow_ros.core.performer import perform, performers
from graph_motion_glow_ros.core.representation import to_world
from graph_motion_glow_ros.core.stream_eval import scenario_masks, stream_clip
from graph_motion_glow_ros.evaluate import completion_config

SCENARIOS = (
    "RA LL RA+LL R4M RA/bursts LL/bursts RA+LL/bursts R4M/bursts "
    "RA/long LL/long RA+LL/long R4M/long"
).split()
WARMUP = 10
DEFAULTS = CompletionConfig()


def parsed(setting: str) -> dict[str, object]:
    """``a=1,b=0.5`` as typed overrides of the completion config."""
    result: dict[str, object] = {}
    for item in filter(None, setting.split(",")):
        name, value = item.split("=")
        result[name] = type(getattr(DEFAULTS, name))(value)
    return result


def main(scale: float, jitter: float, out: str, settings: list[str]) -> None:
    """Stream the val clips through one completer per setting; write ``out``."""
    torch.set_num_threads(1)
    data = load_prepared("data/bandai_all.npz")
    clips = sample_clips(data.clips_of("val"), 10, 0, 0)
    base = replace(completion_config(None), num_futures=0)
    models = {
        s: StreamingCompleter.from_checkpoint(None, replace(base, **parsed(s)), device="cpu")
        for s in settings
    }
    body = next(b for b in performers([scale], jitter) if b.jitter == jitter)
    played = [
        perform(c, body, body.bone_factors(data.skeleton, 0, i), data.skeleton)
        for i, c in enumerate(clips)
    ]
    worlds = [to_world(c) for c in played]
    keys = ("error", "count", "within_1sigma", "within_2sigma")
    result = {s: {k: [0.0] * len(SCENARIOS) for k in keys} for s in settings}
    for i, scenario in enumerate(tqdm(SCENARIOS)):
        masks = scenario_masks(scenario, i, played, data.skeleton, 0)
        for clip, world, mask in zip(played, worlds, masks):
            missing = ~mask[WARMUP:]
            for s, model in models.items():
                run = stream_clip(model, world, mask, clip.controls)
                axis_error = np.abs(run.completed[WARMUP:] - world[WARMUP:])[missing]
                sigma = run.uncertainty[WARMUP:][missing][:, None]
                row = result[s]
                row["error"][i] += float(100 * np.linalg.norm(axis_error, axis=-1).sum())
                row["count"][i] += int(missing.sum())
                row["within_1sigma"][i] += float((axis_error <= sigma).mean(-1).sum())
                row["within_2sigma"][i] += float((axis_error <= 2 * sigma).mean(-1).sum())
    with open(out, "w") as file:
        json.dump({"scale": scale, "jitter": jitter, "scenarios": SCENARIOS, "runs": result}, file)


if __name__ == "__main__":
    main(float(sys.argv[1]), float(sys.argv[2]), sys.argv[3], sys.argv[4:])
