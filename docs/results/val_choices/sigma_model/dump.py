"""Val (or test): the published σ's ingredients for every filled joint, saved for an offline fit.

Streams the clips as ``evaluate stream`` does (model rate, node settings, no futures) under
RA / LL / RA+LL / R4M and stores, per filled joint of every frame after the warm-up: the joint,
the axis errors (m, world), the published σ (m), and in the training body's proportions the
flow's σ (spread x ``uncertainty_scale``), the linear expert's variance, the flow's fused weight
and the squared distance between the two experts' estimates per axis.

Usage: python dump.py SPLIT CLIPS SCALE OUT.npz
"""

import sys
from dataclasses import replace

import numpy as np
import torch

from graph_motion_glow_ros.core import fillers
from graph_motion_glow_ros.core.completion import StreamingCompleter
from graph_motion_glow_ros.core.dataset import load_prepared
from graph_motion_glow_ros.core.evaluation_inputs import sample_clips
from graph_motion_glow_ros.core.performer import perform, performers
from graph_motion_glow_ros.core.representation import to_world
from graph_motion_glow_ros.core.stream_eval import scenario_masks, stream_clip
from graph_motion_glow_ros.evaluate import completion_config

SCENARIOS = ("RA", "LL", "RA+LL", "R4M")
WARMUP = 10
BUNDLED = fillers.with_linear_expert


class Recorder:
    """Wraps ``fillers.with_linear_expert``; one row of ingredients per call (one per tick)."""

    def __init__(self) -> None:
        self.rows: list[np.ndarray] = []

    def __call__(
        self,
        estimate: fillers.Estimate,
        mask: np.ndarray,
        linear: fillers.RidgeCompletion | None,
        scale: float,
        factors: np.ndarray | float = 1.0,
    ) -> fillers.Estimate:
        """Record the ingredients, then fuse as the node does."""
        mean, spread = estimate
        flow_sigma = spread * scale
        row = np.zeros((len(mask), 4))
        row[:, 0] = flow_sigma
        row[:, 2] = 1.0
        if linear is not None and not mask.all() and mask.any():
            linear_mean, linear_variance = linear.conditional(mean, mask)
            total = factors * flow_sigma**2 + linear_variance
            row[:, 1] = linear_variance
            row[:, 2] = np.divide(linear_variance, total, out=np.ones_like(total), where=total > 0)
            row[:, 3] = ((mean - linear_mean) ** 2).mean(axis=-1)
        self.rows.append(row)
        return BUNDLED(estimate, mask, linear, scale, factors)


def main(split: str, num_clips: int, scale: float, out: str) -> None:
    """Stream ``num_clips`` clips of ``split`` at body ``scale`` and save the dump to ``out``."""
    torch.set_num_threads(1)
    data = load_prepared("data/bandai_all.npz")
    clips = sample_clips(data.clips_of(split), num_clips, 0, 0)
    config = replace(completion_config(None), num_futures=0)
    body = next(b for b in performers([scale], 0.0))
    played = [
        perform(c, body, body.bone_factors(data.skeleton, 0, i), data.skeleton)
        for i, c in enumerate(clips)
    ]
    worlds = [to_world(c) for c in played]
    recorder = Recorder()
    fillers.with_linear_expert = recorder
    model = StreamingCompleter.from_checkpoint(None, config, device="cpu")
    names = ("scenario", "clip", "joint", "error", "sigma", "parts")
    columns: dict[str, list] = {k: [] for k in names}
    for s, scenario in enumerate(SCENARIOS):
        masks = scenario_masks(scenario, s, played, data.skeleton, 0)
        for c, (clip, world, mask) in enumerate(zip(played, worlds, masks)):
            recorder.rows.clear()
            run = stream_clip(model, world, mask, clip.controls)
            parts = np.stack(recorder.rows)
            assert len(parts) == len(world), (len(parts), len(world))
            missing = ~mask[WARMUP:]
            frames, joints = np.nonzero(missing)
            columns["scenario"].append(np.full(len(frames), s))
            columns["clip"].append(np.full(len(frames), c))
            columns["joint"].append(joints)
            columns["error"].append((run.completed[WARMUP:] - world[WARMUP:])[missing])
            columns["sigma"].append(run.uncertainty[WARMUP:][missing])
            columns["parts"].append(parts[WARMUP:][missing])
        print(scenario, "done", flush=True)
    np.savez_compressed(
        out,
        scenarios=np.array(SCENARIOS),
        groups=np.array([clip.name for clip in clips]),
        **{k: np.concatenate(v) for k, v in columns.items()},
    )


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), sys.argv[4])
