"""Val: the published σ of every filled joint beside its distance to the plain ridge's estimate.

The flow and the corrected linear expert can both commit to one mode (the unseen arm of a two-hand
gesture left hanging); the plain ridge of the observed joints cannot, it carries the seen arm over
in part. Its distance to the published estimate is then a sign of an error the σ does not know.
This streams val clips through the node's completer twice: as bundled (the published σ) and with
the σ replaced by the RMS distance per axis between the fused estimate and the plain ridge's
(σ_r), scaled to the performer like σ. The σ has no effect on the estimates, so the errors of the
two passes are the same (checked).

Usage: python record.py CLIPS SCALE OUT.npz SCENARIO [SCENARIO ...]
"""

import sys
from dataclasses import replace

import numpy as np
import torch
from tqdm import tqdm

from graph_motion_glow_ros.core import fillers
from graph_motion_glow_ros.core.completion import StreamingCompleter
from graph_motion_glow_ros.core.dataset import load_prepared
from graph_motion_glow_ros.core.evaluation_inputs import sample_clips
from graph_motion_glow_ros.core.expert_correction import FrameExpert
from graph_motion_glow_ros.core.fillers import Estimate, SigmaParts
from graph_motion_glow_ros.core.performer import perform, performers
from graph_motion_glow_ros.core.representation import to_world
from graph_motion_glow_ros.core.stream_eval import scenario_masks, stream_clip
from graph_motion_glow_ros.evaluate import completion_config

WARMUP = 10
BUNDLED = fillers.with_linear_expert


def ridge_distance(
    estimate: Estimate,
    mask: np.ndarray,
    linear: FrameExpert | None,
    scale: float,
    factors: np.ndarray | float = 1.0,
    sigma_parts: SigmaParts | None = None,
    outliers: tuple[float, float] | None = None,
) -> Estimate:
    """The node's fusion, its σ replaced by the RMS distance per axis to the plain ridge."""
    fused = BUNDLED(estimate, mask, linear, scale, factors, sigma_parts, outliers)
    if linear is None or mask.all() or not mask.any():
        return fused[0], np.zeros_like(fused[1])
    ridge = getattr(linear, "ridge", linear)
    plain, _ = ridge.conditional(fused[0], mask)
    distance = np.sqrt(((fused[0] - plain) ** 2).mean(axis=-1))
    return fused[0], np.where(mask, 0.0, distance) / scale


def main(num_clips: int, scale: float, out: str, scenarios: list[str]) -> None:
    """Record the filled joints' axis errors, σ and σ_r of every scenario in ``out``."""
    torch.set_num_threads(1)
    data = load_prepared("data/bandai_all.npz")
    clips = sample_clips(data.clips_of("val"), num_clips, 0, 0)
    base = replace(completion_config(None), num_futures=0)
    body = next(iter(performers([scale], 0.0)))
    played = [
        perform(c, body, body.bone_factors(data.skeleton, 0, i), data.skeleton)
        for i, c in enumerate(clips)
    ]
    worlds = [to_world(c) for c in played]
    record = {}
    for name, fusion in (("base", BUNDLED), ("ridge", ridge_distance)):
        fillers.with_linear_expert = fusion
        model = StreamingCompleter.from_checkpoint(None, base, device="cpu")
        for i, scenario in enumerate(tqdm(scenarios, desc=name)):
            masks = scenario_masks(scenario, i, played, data.skeleton, 0)
            errors, sigmas = [], []
            for clip, world, mask in zip(played, worlds, masks):
                run = stream_clip(model, world, mask, clip.controls)
                missing = ~mask[WARMUP:]
                errors.append(np.abs(run.completed[WARMUP:] - world[WARMUP:])[missing])
                sigmas.append(run.uncertainty[WARMUP:][missing])
            record[f"{scenario}|{name}|error"] = np.concatenate(errors)
            record[f"{scenario}|{name}|sigma"] = np.concatenate(sigmas)
    fillers.with_linear_expert = BUNDLED
    for scenario in scenarios:
        same = np.allclose(record[f"{scenario}|base|error"], record[f"{scenario}|ridge|error"])
        assert same, f"{scenario}: the passes' estimates differ"
    np.savez_compressed(out, **record)


if __name__ == "__main__":
    main(int(sys.argv[1]), float(sys.argv[2]), sys.argv[3], sys.argv[4:])
