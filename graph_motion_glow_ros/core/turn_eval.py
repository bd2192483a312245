"""Do the futures follow a changed ``cmd_vel``? The mean future's heading after a yaw-rate step.

At ticks of a clip streamed with its own controls, the completer is forked (core.live_lanes.fork)
and the same frame is ticked once with the clip's linear velocity and a zero yaw rate and once per
commanded yaw rate ``r``, every fork of a tick drawing the same random numbers; the turn is the
facing change (hips and shoulders) from the completed pose to the last frame of the mean future
(``H / fps`` seconds later), taken relative to the zero-rate future. A future that follows the
command turns by ``r · H / fps``. The futures' root is dead-reckoned along the held command
(core.future_paths.futures_to_world), so that part of the turn is exact by construction;
``body_rad`` is the rest, the turn of the pose the model samples in its own root frame (0 for a
method that holds the pose).
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from graph_motion_glow_ros.core.future_eval import heading
from graph_motion_glow_ros.core.live_lanes import fork, lane_generator
from graph_motion_glow_ros.core.representation import Clip, to_world, wrap_angle
from graph_motion_glow_ros.core.skeleton import Skeleton


def clip_turns(
    completer: Any,
    world: np.ndarray,
    controls: np.ndarray,
    rates: Sequence[float],
    pairs: Sequence[tuple[int, int]],
    every: int,
    warmup: int,
) -> dict[float, list[float]]:
    """Turn (rad, relative to the zero-rate future) of the mean future per commanded yaw rate,
    one value per tested tick. world (T, V, 3) every joint observed, controls (T, 3)."""
    completer.reset()
    observed = np.ones(world.shape[1], dtype=bool)
    horizon = completer.config.horizon
    turns: dict[float, list[float]] = {rate: [] for rate in rates}
    for t in range(len(world)):
        if t >= warmup and (t - warmup) % every == 0 and t + horizon < len(world):
            facing = {}
            for rate in (0.0, *rates):
                command = np.array([controls[t, 0], controls[t, 1], rate])
                same_draws = lane_generator(completer, lane=1000 + t)
                result = fork(completer, same_draws).tick(world[t], observed, command)
                facing[rate] = heading(result.future_mean[-1], pairs) - heading(
                    result.completed, pairs
                )
            for rate in rates:
                turns[rate].append(float(wrap_angle(facing[rate] - facing[0.0])))
        completer.tick(world[t], observed, controls[t], num_futures=0)
    return turns


def turn_summary(turns: Sequence[float], rate: float, seconds: float) -> dict[str, float]:
    """Mean and spread of the turns at one yaw rate against the commanded ``rate · seconds``."""
    values = np.asarray(turns, dtype=np.float64)
    expected = rate * seconds
    ratio = values / expected
    return {
        "yaw_rate_rad_s": rate,
        "expected_rad": expected,
        "turn_rad_mean": float(values.mean()),
        "turn_ratio_mean": float(ratio.mean()),
        "turn_ratio_median": float(np.median(ratio)),
        "within_25pct_fraction": float((np.abs(ratio - 1.0) <= 0.25).mean()),
        "body_rad_mean": float(values.mean() - expected),
        "ticks": int(len(values)),
    }


def turn_section(
    methods: Mapping[str, Any],
    clips: Sequence[Clip],
    rates: Sequence[float],
    skeleton: Skeleton,
    every: int = 20,
    warmup: int = 10,
) -> dict[str, dict[str, dict[str, float]]]:
    """``{method: {"<rate>": turn_summary}}`` over every clip (streamed with its own controls),
    for the yaw rates ``±rates``."""
    signed = sorted({sign * abs(r) for r in rates for sign in (-1.0, 1.0)})
    pairs = (skeleton.facing_hips, skeleton.facing_shoulders)
    section: dict[str, dict[str, dict[str, float]]] = {}
    for name, completer in methods.items():
        if completer.config.num_futures <= 0:
            continue
        pooled: dict[float, list[float]] = {rate: [] for rate in signed}
        for clip in clips:
            controls = clip.controls.astype(np.float64)
            for rate, values in clip_turns(
                completer, to_world(clip), controls, signed, pairs, every, warmup
            ).items():
                pooled[rate] += values
        seconds = completer.config.horizon / float(completer.fps)
        section[name] = {
            f"{rate:+g}": turn_summary(values, rate, seconds)
            for rate, values in pooled.items()
            if values
        }
    return section
