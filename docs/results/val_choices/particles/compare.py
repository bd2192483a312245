"""Val: the recurrent state after a tick — one state, from the candidate nearest the estimate (the
bundled code), or every candidate's state kept as a particle that draws the next tick's candidate.

Usage: python compare.py SCALE CLIPS VARIANT OUT.json   (VARIANT: nearest, particles, linear;
_T1 appended: candidates at temperature 1)
"""

import json
import sys
import types
from collections import defaultdict
from dataclasses import replace

import numpy as np
import torch
import yaml
from tqdm import tqdm

from graph_motion_glow_ros.core.dataset import load_prepared
from graph_motion_glow_ros.core.completion import load_checkpoint
from graph_motion_glow_ros.core.evaluation_inputs import sample_clips
from graph_motion_glow_ros.core.performer import perform, performers
from graph_motion_glow_ros.core.representation import to_world
from graph_motion_glow_ros.core.stream_eval import pooled_calibration, scenario_masks, stream_clip
from graph_motion_glow_ros.core.stream_setup import build_stream_methods
from graph_motion_glow_ros.evaluate import completion_config

SCENARIOS = "RA LL RA+LL R4M".split()
WARMUP = 10


def particle_reset(self):
    """Every candidate starts from the initial state."""
    self.state = self.model.initial_state(1, self.device).repeat_interleave(
        self.config.num_candidates
    )


def particle_complete(self, history, observed, mask, control):
    """One draw per particle; the particles go on from their own draws."""
    count = self.config.num_candidates
    inputs = self._tensors(history, np.asarray(control, float)[None])
    if self.conditioned:
        inputs += self._current(observed[None], mask[None])
    samples, states = self._sample(inputs, self.state, self.config.candidate_temperature, count)
    candidates = self.standardiser.denormalise_poses(samples.double().cpu().numpy())
    self.state = states
    return self._with_linear_expert(self._estimate(candidates, observed, mask), mask)


def main(scale: float, clips_count: int, variant: str, out: str) -> None:
    torch.set_num_threads(1)
    data = load_prepared("data/bandai_all.npz")
    clips = sample_clips(data.clips_of("val"), clips_count, 0, 0)
    config = replace(completion_config(None), num_futures=0)
    if variant.endswith("_T1"):  # candidates at temperature 1: the flow's own spread
        config = replace(config, candidate_temperature=1.0)
    loaded = {"flow": load_checkpoint(None, "cpu")}
    with open("config/ridge_alphas.yaml") as file:
        alphas = yaml.safe_load(file)
    methods, _ = build_stream_methods(
        data, config, loaded, baselines=variant == "linear", scenarios=SCENARIOS,
        stored_alphas=alphas,
    )
    model = methods["linear" if variant == "linear" else "flow"]
    if variant.startswith("particles"):
        filler = model.filler
        filler.reset = types.MethodType(particle_reset, filler)
        filler.complete = types.MethodType(torch.inference_mode()(particle_complete), filler)
    body = next(b for b in performers([scale]) if b.jitter == 0.0)
    played = [
        perform(c, body, body.bone_factors(data.skeleton, 0, i), data.skeleton)
        for i, c in enumerate(clips)
    ]
    worlds = [to_world(c) for c in played]
    sums = {s: defaultdict(lambda: [0.0, 0]) for s in SCENARIOS}
    streamed = []  # (run, world, mask) of every clip and scenario, for the calibration
    for i, scenario in enumerate(tqdm(SCENARIOS)):
        masks = scenario_masks(scenario, i, played, data.skeleton, 0)
        for clip, world, mask in zip(played, worlds, masks):
            missing = ~mask[WARMUP:]
            run = stream_clip(model, world, mask, clip.controls)
            streamed.append((run, world, mask))
            error = 100 * np.linalg.norm(run.completed[WARMUP:] - world[WARMUP:], axis=-1)
            for key in ("all", clip.label):
                sums[scenario][key][0] += float((error * missing).sum())
                sums[scenario][key][1] += int(missing.sum())
    calibration = pooled_calibration(*zip(*streamed), warmup=WARMUP)
    result = {"variant": variant, "scale": scale, "clips": clips_count, "sums": sums}
    with open(out, "w") as file:
        json.dump({**result, "calibration": calibration}, file)
    print(variant, "calibration", calibration)
    for scenario, rows in sums.items():
        print(variant, scenario, " ".join(f"{k} {e / n:.2f}" for k, (e, n) in rows.items()))


if __name__ == "__main__":
    main(float(sys.argv[1]), int(sys.argv[2]), sys.argv[3], sys.argv[4])
