"""Val: coverage of the published σ when the fused σ also counts the two experts' disagreement.

The fused σ² of the linear expert (``fillers.fuse_estimates``) is that of a weighted sum of
independent errors, ``w² v_flow + (1 - w)² v_lin``; this adds ``c w (1 - w) d²`` per axis, with d²
the squared distance between the flow's and the regression's estimates per axis (c = 1: the
variance of the two-component mixture). The estimates are unchanged; only the σ differs.

Usage: python coverage.py CLIPS C [C ...]  (C = 0: the bundled σ)
"""

import functools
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
BUNDLED = fillers.fuse_estimates


def with_disagreement(
    flow_mean: np.ndarray,
    flow_sigma: np.ndarray,
    linear_mean: np.ndarray,
    linear_variance: np.ndarray,
    factors: np.ndarray | float = 1.0,
    c: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """``fuse_estimates`` with the disagreement term in σ²."""
    mean, sigma = BUNDLED(flow_mean, flow_sigma, linear_mean, linear_variance, factors)
    total = factors * flow_sigma**2 + linear_variance
    weight = np.divide(linear_variance, total, out=np.ones_like(total), where=total > 0)
    squared = ((flow_mean - linear_mean) ** 2).mean(axis=-1)
    return mean, np.sqrt(sigma**2 + c * weight * (1.0 - weight) * squared)


def main(num_clips: int, factors: list[float]) -> None:
    """Print the 1σ / 2σ coverage of the filled joints per scenario and overall for each c."""
    torch.set_num_threads(1)
    data = load_prepared("data/bandai_all.npz")
    clips = sample_clips(data.clips_of("val"), num_clips, 0, 0)
    base = replace(completion_config(None), num_futures=0)
    body = next(b for b in performers([1.0], 0.0))
    played = [
        perform(c, body, body.bone_factors(data.skeleton, 0, i), data.skeleton)
        for i, c in enumerate(clips)
    ]
    worlds = [to_world(c) for c in played]
    for c in factors:
        fillers.fuse_estimates = functools.partial(with_disagreement, c=c)
        model = StreamingCompleter.from_checkpoint(None, base, device="cpu")
        overall = np.zeros(3)
        for i, scenario in enumerate(SCENARIOS):
            masks = scenario_masks(scenario, i, played, data.skeleton, 0)
            counts = np.zeros(3)
            for clip, world, mask in zip(played, worlds, masks):
                run = stream_clip(model, world, mask, clip.controls)
                missing = ~mask[WARMUP:]
                error = np.abs(run.completed[WARMUP:] - world[WARMUP:])[missing]
                sigma = run.uncertainty[WARMUP:][missing][:, None]
                within = [(error <= k * sigma).mean(axis=-1).sum() for k in (1, 2)]
                counts += [*within, missing.sum()]
            overall += counts
            share = counts[:2] / counts[2]
            print(f"c={c} {scenario}: 1σ {share[0]:.3f} 2σ {share[1]:.3f}")
        print(f"c={c} all: 1σ {overall[0] / overall[2]:.3f} 2σ {overall[1] / overall[2]:.3f}")
    fillers.fuse_estimates = BUNDLED


if __name__ == "__main__":
    main(int(sys.argv[1]), [float(c) for c in sys.argv[2:]])
