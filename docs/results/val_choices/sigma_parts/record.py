"""Val: the published σ of every filled joint, and the two experts' disagreement in its units.

Streams val clips through the node's completer three times: as bundled (σ_base), with the fused σ
replaced by the root-mean-square distance per axis between the flow's and the corrected linear
expert's estimates (σ_d), and by the flow's share of the fused σ (σ_flow = w σ_f; the expert's is
then σ_lin² = σ_base² − σ_flow²), each scaled to the performer like σ. The σ has no effect on the
estimates, so the errors of all passes are the same (checked); any σ² = a_f σ_flow² + a_l σ_lin²
+ c σ_d² can then be scored without another run (``choose.py``).

A fourth pass records the flow's weight w in the mean (σ := w σ_base).

Usage: python record.py CLIPS SCALE OUT.npz [PASS ...]  (default: all four passes)
"""

import sys
from collections.abc import Callable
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

SCENARIOS = ("RA", "LL", "RA+LL", "R4M")
SCENARIOS = (
    SCENARIOS + tuple(f"{s}/bursts" for s in SCENARIOS) + tuple(f"{s}/long" for s in SCENARIOS)
)
WARMUP = 10
BUNDLED = fillers.with_linear_expert


def recording(kind: str) -> Callable[..., Estimate]:
    """The node's fusion with the independent errors' σ (the σ's parts (1, 1, 0)), its σ replaced
    by: ``base`` itself; ``disagreement`` the experts' RMS distance per axis d; ``flow`` the flow's
    share w σ_flow; ``weight`` w σ_base (w: the flow's weight in the mean)."""

    def fusion(
        estimate: Estimate,
        mask: np.ndarray,
        linear: FrameExpert | None,
        scale: float,
        factors: np.ndarray | float = 1.0,
        sigma_parts: SigmaParts | None = None,
        outliers: tuple[float, float] | None = None,
    ) -> Estimate:
        fused = BUNDLED(estimate, mask, linear, scale, factors, outliers=outliers)
        if kind == "base" or linear is None or mask.all() or not mask.any():  # w = 1, d = 0
            return (fused[0], np.zeros_like(fused[1])) if kind == "disagreement" else fused
        mean, spread = estimate
        linear_mean, linear_variance = linear.conditional(mean, mask)
        total = factors * (spread * scale) ** 2 + linear_variance
        weight = np.divide(linear_variance, total, out=np.ones_like(total), where=total > 0)
        if kind == "disagreement":
            distance = np.sqrt(((mean - linear_mean) ** 2).mean(axis=-1))
            return fused[0], np.where(mask, 0.0, distance) / scale
        return fused[0], weight * (spread if kind == "flow" else fused[1])

    return fusion


def main(num_clips: int, scale: float, out: str, wanted: list[str]) -> None:
    """Record the filled joints' axis errors and σ of every pass in ``out``."""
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
    passes = [(kind, recording(kind)) for kind in ("base", "disagreement", "flow", "weight")]
    if wanted:
        passes = [p for p in passes if p[0] in ("base", *wanted)]
    for name, fusion in passes:
        fillers.with_linear_expert = fusion
        model = StreamingCompleter.from_checkpoint(None, base, device="cpu")
        for i, scenario in enumerate(tqdm(SCENARIOS, desc=name)):
            masks = scenario_masks(scenario, i, played, data.skeleton, 0)
            errors, sigmas, joints = [], [], []
            for clip, world, mask in zip(played, worlds, masks):
                run = stream_clip(model, world, mask, clip.controls)
                missing = ~mask[WARMUP:]
                errors.append(np.abs(run.completed[WARMUP:] - world[WARMUP:])[missing])
                sigmas.append(run.uncertainty[WARMUP:][missing])
                joints.append(np.nonzero(missing)[1])
            record[f"{scenario}|{name}|error"] = np.concatenate(errors)
            record[f"{scenario}|{name}|sigma"] = np.concatenate(sigmas)
            record[f"{scenario}|joint"] = np.concatenate(joints)
    fillers.with_linear_expert = BUNDLED
    for scenario in SCENARIOS:
        for name, _ in passes[1:]:
            same = np.allclose(
                record[f"{scenario}|base|error"], record[f"{scenario}|{name}|error"]
            )
            assert same, f"{scenario}: the passes' estimates differ"
    np.savez_compressed(out, **record)


if __name__ == "__main__":
    main(int(sys.argv[1]), float(sys.argv[2]), sys.argv[3], sys.argv[4:])
