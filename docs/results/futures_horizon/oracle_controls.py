"""Val: whether the futures keep the stride's phase when given the true future controls.

The futures hold one control for their whole horizon; the training windows never do (a walk's
speed and yaw rate swing within every stride). This streams val clips under RA and LL with the
clip's control as ``cmd_vel`` and, every 10th tick, samples K = 8 futures twice from the same
state: with the control held (the node) and with the clip's true controls of the next H frames
(in the rollout and in the root path). Prints min-of-8 and mean-trajectory FDE (root-relative and
world, cm) at 0.5 s and 1 s beside zero velocity.

Usage: python oracle_controls.py CLIPS [CHECKPOINT]   (default: the bundled model)
"""

import sys
from dataclasses import replace

import numpy as np
import torch

from graph_motion_glow_ros.core import completion, fillers, traced
from graph_motion_glow_ros.core.completion import StreamingCompleter
from graph_motion_glow_ros.core.dataset import load_prepared
from graph_motion_glow_ros.core.evaluation_inputs import sample_clips
from graph_motion_glow_ros.core.future_eval import root_relative
from graph_motion_glow_ros.core.model import FlowState
from graph_motion_glow_ros.core.performer import perform, performers
from graph_motion_glow_ros.core.representation import integrate_controls, local_to_world, to_world
from graph_motion_glow_ros.core.stream_eval import scenario_masks
from graph_motion_glow_ros.evaluate import completion_config

WARMUP, EVERY, CM = 10, 10, 100.0
FUTURE: dict[str, np.ndarray | None] = {"normalised": None, "raw": None}
HELD_TO_WORLD = completion.futures_to_world
# mode -> (the true controls in the rollout, the true controls in the root path)
MODES = {
    "held": (False, False),
    "true path": (False, True),
    "true rollout": (True, False),
    "true controls": (True, True),
}


def rollout(model, history, history_mask, controls, state, z):  # noqa: ANN001, ANN201
    """``traced.eager_rollout`` whose appended controls are ``FUTURE['normalised']`` when set."""
    step = traced._SampleStep(model.fast_sampler(), observed=False)
    current, current_mask = traced._unobserved_frame(z[0])
    given = FUTURE["normalised"]
    future = None if given is None else torch.as_tensor(given, dtype=controls.dtype)
    if future is not None:
        controls = torch.cat([controls[:, :-1], future[0].expand(len(controls), 1, 3)], dim=1)
    observed = torch.ones_like(history_mask[:, :1])
    h, c, frames = state.h, state.c, []
    for index in range(z.shape[0]):
        pose, h, c = step(history, history_mask, controls, h, c, z[index], current, current_mask)
        frames.append(pose)
        history = torch.cat([history[:, 1:], pose.unsqueeze(1)], dim=1)
        history_mask = torch.cat([history_mask[:, 1:], observed], dim=1)
        following = controls[:, -1:] if future is None else future[min(index + 1, len(future) - 1)]
        controls = torch.cat([controls[:, 1:], following.expand(len(controls), 1, 3)], dim=1)
    return torch.stack(frames, dim=1), FlowState(h, c)


def to_world_with(local, root, control, fps):  # noqa: ANN001, ANN201
    """``completion.futures_to_world`` along ``FUTURE['raw']`` when set."""
    raw = FUTURE["raw"]
    if raw is None:
        return HELD_TO_WORLD(local, root, control, fps)
    roots = integrate_controls(np.concatenate([raw[:1], raw]), fps, root)[1:]
    return local_to_world(local, np.broadcast_to(roots, (*local.shape[:2], 3)))


def fde(prediction: np.ndarray, truth: np.ndarray, step: int) -> np.ndarray:
    """Mean per-joint distance (cm) at ``step`` (1-based): (..., H, V, 3), (H, V, 3) -> (...)."""
    return CM * np.linalg.norm(prediction[..., step - 1, :, :] - truth[step - 1], axis=-1).mean(-1)


def main(num_clips: int, checkpoint: str | None) -> None:
    """Stream, sample both ways, print the pooled scores."""
    torch.set_num_threads(1)
    fillers.eager_rollout = rollout
    completion.futures_to_world = to_world_with
    data = load_prepared("data/bandai_all.npz")
    clips = sample_clips(data.clips_of("val"), num_clips, 0, 0)
    body = next(b for b in performers([1.0], 0.0))
    played = [
        perform(c, body, body.bone_factors(data.skeleton, 0, i), data.skeleton)
        for i, c in enumerate(clips)
    ]
    worlds = [to_world(c) for c in played]
    config = replace(completion_config(None), traced=False)
    model = StreamingCompleter.from_checkpoint(checkpoint, config, device="cpu")
    standardiser = model.filler.standardiser
    horizon, scores = config.horizon, {}
    for s, scenario in enumerate(("RA", "LL")):
        masks = scenario_masks(scenario, s, played, data.skeleton, 0)
        for clip, world, mask in zip(played, worlds, masks):
            model.reset()
            for t in range(len(world) - horizon - 1):
                want = t >= WARMUP and t % EVERY == 0
                observation = np.where(mask[t][:, None], world[t], np.nan)
                model.tick(observation, mask[t], clip.controls[t], num_futures=0)
                if not want:
                    continue
                truth = world[t + 1 : t + 1 + horizon]
                raw = clip.controls[t + 1 : t + 1 + horizon]
                for mode, (true_rollout, true_path) in MODES.items():
                    FUTURE["raw"] = raw if true_path else None
                    FUTURE["normalised"] = (
                        standardiser.normalise_controls(raw) if true_rollout else None
                    )
                    futures = model.sample_futures(8)
                    for frame, convert in (
                        ("world", lambda x: x),
                        ("root_relative", lambda x: root_relative(x, data.skeleton.hips)),
                    ):
                        f, g = convert(futures), convert(truth)
                        held = convert(np.broadcast_to(world[t], truth.shape))
                        for step in (10, 20):
                            row = scores.setdefault((mode, frame, step), [])
                            row.append(
                                (
                                    fde(f, g, step).min(),
                                    fde(f.mean(0), g, step),
                                    fde(held, g, step),
                                )
                            )
                FUTURE["raw"] = FUTURE["normalised"] = None
        print(scenario, "done", flush=True)
    print("mode, coordinates, horizon: FDE min-of-8 / mean trajectory / zero velocity (cm), ticks")
    for (mode, frame, step), rows in scores.items():
        m = np.mean(rows, axis=0)
        print(
            f"{mode:>13} {frame:>13} {step / 20:.1f}s: {m[0]:.2f} / {m[1]:.2f} / {m[2]:.2f}"
            f"  ({m[0] / m[2]:.2f}x)  {len(rows)}"
        )


if __name__ == "__main__":
    main(int(sys.argv[1]), sys.argv[2] if len(sys.argv) > 2 else None)
