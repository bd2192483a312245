"""Futures' final displacement error by horizon, beside zero velocity (test split).

Part 1, the ground truth alone: the zero-velocity baseline's root-relative FDE (the true pose of a
tick held, every frame's joints minus its hips, cm) for horizons of 1–40 frames (2 s), at every
10th frame of every test clip. Part 2, the bundled model under the node's settings: the same 10
test clips, RA / LL / RA+LL / R4M, futures every 10th tick as in ``evaluate stream --clips 10
--futures-every 10``; per horizon 1–20 frames the min-of-8 and mean-trajectory FDE, root-relative
and world, beside zero velocity at the same ticks. Writes a JSON and a picture.

Usage: python horizon.py OUT.json OUT.png
"""

import json
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import torch

from graph_motion_glow_ros.core.completion import StreamingCompleter
from graph_motion_glow_ros.core.dataset import load_prepared
from graph_motion_glow_ros.core.evaluation_inputs import sample_clips
from graph_motion_glow_ros.core.future_eval import root_relative
from graph_motion_glow_ros.core.performer import perform, performers
from graph_motion_glow_ros.core.representation import to_world
from graph_motion_glow_ros.core.stream_eval import (
    future_ticks,
    scenario_masks,
    stream_clip,
)
from graph_motion_glow_ros.evaluate import completion_config

SCENARIOS = ("RA", "LL", "RA+LL", "R4M")
WARMUP, EVERY, LONG = 10, 10, 40
CM = 100.0


def final_errors(prediction: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Mean per-joint distance (cm) at every step: (..., H, V, 3) against (H, V, 3) -> (..., H)."""
    return CM * np.linalg.norm(prediction - truth, axis=-1).mean(axis=-1)


def zero_velocity_curve(worlds: list[np.ndarray], hips: int) -> np.ndarray:
    """Root-relative zero-velocity FDE (cm) for horizons 1..LONG frames, over every 10th tick."""
    rows = []
    for world in worlds:
        local = root_relative(world, hips)
        for t in range(WARMUP, len(world) - LONG, EVERY):
            rows.append(final_errors(local[t][None], local[t + 1 : t + 1 + LONG]))
    return np.mean(rows, axis=0)


def main(out_json: str, out_png: str) -> None:
    """Both parts, written to ``out_json`` and drawn into ``out_png``."""
    torch.set_num_threads(1)
    data = load_prepared("data/bandai_all.npz")
    body = next(b for b in performers([1.0], 0.0))
    every_clip = data.clips_of("test")
    long_curve = zero_velocity_curve([to_world(c) for c in every_clip], data.skeleton.hips)
    clips = sample_clips(every_clip, 10, 0, 0)
    played = [
        perform(c, body, body.bone_factors(data.skeleton, 0, i), data.skeleton)
        for i, c in enumerate(clips)
    ]
    worlds = [to_world(c) for c in played]
    model = StreamingCompleter.from_checkpoint(None, completion_config(None), device="cpu")
    curves: dict[str, list[np.ndarray]] = {}
    for s, scenario in enumerate(SCENARIOS):
        masks = scenario_masks(scenario, s, played, data.skeleton, 0)
        for clip, world, mask in zip(played, worlds, masks):
            run = stream_clip(model, world, mask, clip.controls, futures_every=EVERY)
            horizon = run.futures.shape[2]
            for t in future_ticks(run, len(world), WARMUP):
                truth = world[t + 1 : t + 1 + horizon]
                held = np.broadcast_to(world[t], truth.shape)
                for frame, convert in (
                    ("world", lambda x: x),
                    ("root_relative", lambda x: root_relative(x, data.skeleton.hips)),
                ):
                    samples, target = convert(run.futures[t]), convert(truth)
                    rows = {
                        "min_of_8": final_errors(samples, target).min(axis=0),
                        "mean_trajectory": final_errors(samples.mean(axis=0), target),
                        "zero_velocity": final_errors(convert(held), target),
                    }
                    for name, row in rows.items():
                        curves.setdefault(f"{frame}/{name}", []).append(row)
        print(scenario, "done", flush=True)
    result = {
        "fps": data.fps,
        "ticks": len(curves["world/min_of_8"]),
        "zero_velocity_root_relative_all_test_clips": long_curve.round(3).tolist(),
        **{k: np.mean(v, axis=0).round(3).tolist() for k, v in curves.items()},
    }
    with open(out_json, "w") as f:
        json.dump(result, f, indent=1)
    seconds = np.arange(1, LONG + 1) / data.fps
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(seconds, long_curve, "k--", label="zero velocity, every test clip")
    short = seconds[: len(result["root_relative/min_of_8"])]
    for key, style in (("zero_velocity", "k-"), ("mean_trajectory", "C1-"), ("min_of_8", "C0-")):
        ax.plot(
            short,
            result[f"root_relative/{key}"],
            style,
            label=f"{key.replace('_', ' ')}, 10 clips × 4 scenarios",
        )
    ax.set_xlabel("horizon (s)")
    ax.set_ylabel("root-relative FDE (cm)")
    ax.set_title("Futures by horizon, test split, ×1.0")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    credit = "Bandai Namco Research Motion Dataset, CC BY-NC 4.0, modified"
    fig.text(0.01, 0.01, credit, fontsize=6)
    fig.tight_layout()
    fig.savefig(out_png, dpi=120)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
