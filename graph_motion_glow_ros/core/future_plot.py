"""A picture of K sampled futures beside the ground truth: ``evaluate futures-plot``.

Each clip is streamed through a :class:`~graph_motion_glow_ros.core.completion.StreamingCompleter`
with every marker observed and its controls as cmd_vel up to frame t - 1; the tick at frame t
samples the K futures (H frames, world metres, the control of frame t held; without cmd_vel, the
control the completer estimates, as a live user without one gets), which are compared
with the ground truth of frames t + 1 .. t + H. One column per clip: a top view of the hips and
heel paths of the samples and of the ground truth, and a side view of the skeletons at t + H in
the ground truth's facing frame there. The footer gives each clip's min-of-K ADE over the horizon
(mean per-joint distance, cm, the best sample) beside the zero-velocity baseline's (the true pose
at t held).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from graph_motion_glow_ros.core.completion import StreamingCompleter
from graph_motion_glow_ros.core.dataset import PreparedData
from graph_motion_glow_ros.core.metrics import CM_PER_METRE
from graph_motion_glow_ros.core.representation import Clip, estimate_root, world_to_local
from graph_motion_glow_ros.core.skeleton import Skeleton

TURN_LABELS = ("walk-turn-left", "walk-turn-right")
RUN_LABELS = ("run",)
COLUMN_INCHES = 6.0  # figure width per clip
FIGURE_INCHES_HIGH = 10.0
DPI = 110


@dataclass(frozen=True)
class FutureClip:
    """A clip to draw: world joints ``(T, V, 3)``, controls ``(T, 3)`` and the tick t."""

    name: str
    world: np.ndarray
    controls: np.ndarray
    tick: int


@dataclass(frozen=True)
class SampledFutures:
    """The K futures ``(K, H, V, 3)`` sampled at a clip's tick, and their scores."""

    clip: FutureClip
    futures: np.ndarray
    scores: dict[str, float]

    @property
    def truth(self) -> np.ndarray:
        """The ground truth ``(H, V, 3)`` of frames t + 1 .. t + H."""
        tick = self.clip.tick
        return self.clip.world[tick + 1 : tick + 1 + self.futures.shape[1]]


# --------------------------------------------------------------------------- clips and sampling


def default_tick(frames: int, horizon: int) -> int:
    """The middle frame of a clip, moved back so that the whole horizon lies inside it."""
    tick = min(frames // 2, frames - 1 - horizon)
    if tick < 1:
        raise ValueError(f"a clip of {frames} frames is too short for a {horizon}-frame horizon")
    return tick


def choose_clips(
    data: PreparedData, names: Sequence[str] | None = None, split: str = "test"
) -> list[Clip]:
    """The clips ``names`` of ``split``; by default its first turn and its first run."""
    clips = data.clips_of(split)
    if names:
        by_name = {c.name: c for c in clips}
        missing = [n for n in names if n not in by_name]
        if missing:
            raise ValueError(f"not in the {split} split: {', '.join(missing)}")
        return [by_name[n] for n in names]
    chosen = []
    for labels in (TURN_LABELS, RUN_LABELS):
        found = next((c for c in clips if c.label in labels), None)
        if found is None:
            raise ValueError(f"the {split} split has no clip labelled {' or '.join(labels)}")
        chosen.append(found)
    return chosen


def sample_at_tick(
    completer: StreamingCompleter, world: np.ndarray, controls: np.ndarray | None, tick: int
) -> np.ndarray:
    """Stream ``world`` ``(T, V, 3)`` (every marker observed, ``controls`` ``(T, 3)`` as cmd_vel,
    None for none) up to frame ``tick`` - 1, then return the K futures ``(K, H, V, 3)`` sampled
    at ``tick``."""
    horizon = completer.config.horizon
    if not 0 <= tick < len(world) - horizon:
        raise ValueError(
            f"tick {tick}: the {horizon}-frame horizon must lie inside the clip's "
            f"{len(world)} frames (0 <= tick < {len(world) - horizon})"
        )
    completer.reset()
    everything = np.ones(world.shape[1], dtype=bool)
    given = [None] * len(world) if controls is None else controls
    for t in range(tick):
        completer.tick(world[t], everything, given[t], num_futures=0)
    count = completer.config.num_futures
    return completer.tick(world[tick], everything, given[tick], num_futures=count).futures


def future_errors(futures: np.ndarray, truth: np.ndarray, current: np.ndarray) -> dict[str, float]:
    """ADE over the horizon (cm, world): the best of the K ``futures`` ``(K, H, V, 3)``, their
    mean, and the zero-velocity baseline (``current`` ``(V, 3)`` held) against ``truth``
    ``(H, V, 3)``."""
    per_sample = CM_PER_METRE * np.linalg.norm(futures - truth, axis=-1).mean(axis=(1, 2))
    held = CM_PER_METRE * np.linalg.norm(current - truth, axis=-1).mean()
    return {
        "ade_min_cm": float(per_sample.min()),
        "ade_mean_cm": float(per_sample.mean()),
        "zero_velocity_ade_cm": float(held),
    }


def sample_clip(
    completer: StreamingCompleter, clip: FutureClip, with_cmd_vel: bool = True
) -> SampledFutures:
    """The futures of one clip at its tick (its controls as cmd_vel ``with_cmd_vel``), with
    :func:`future_errors`."""
    controls = clip.controls if with_cmd_vel else None
    futures = sample_at_tick(completer, clip.world, controls, clip.tick)
    truth = clip.world[clip.tick + 1 : clip.tick + 1 + futures.shape[1]]
    return SampledFutures(clip, futures, future_errors(futures, truth, clip.world[clip.tick]))


# --------------------------------------------------------------------------- drawing


def _draw_top(axis: Any, sampled: SampledFutures, skeleton: Skeleton, colours: list) -> None:
    """Top view (x, y): the hips of the past half horizon faint, the hips (thick, a dot at t + H)
    and heels (thin) of the ground truth (black, underneath) and of the samples, the pose at t."""
    world, tick, hips = sampled.clip.world, sampled.clip.tick, skeleton.hips
    current = world[tick]
    past = world[max(0, tick - sampled.futures.shape[1] // 2) : tick + 1, hips]
    axis.plot(past[:, 0], past[:, 1], color="0.6", linewidth=1.5, label="hips, past")
    _draw_paths(axis, sampled.truth, current, skeleton, "black", 4.0, 1.6, label="ground truth")
    for k, (future, colour) in enumerate(zip(sampled.futures, colours)):
        label = f"{len(sampled.futures)} samples" if k == 0 else None
        _draw_paths(axis, future, current, skeleton, colour, 1.8, 0.6, label=label, alpha=0.8)
    for child, parent in skeleton.bones:
        axis.plot(*current[[child, parent], :2].T, color="0.25", linewidth=1.0, zorder=3)
    axis.scatter(
        *current[hips, :2], s=110, marker="*", color="gold", edgecolor="black", zorder=4,
        label="pose at t",
    )  # fmt: skip
    axis.set_aspect("equal", adjustable="datalim")
    axis.set_xlabel("x (m)", fontsize=8)
    axis.set_ylabel("y (m)", fontsize=8)
    axis.tick_params(labelsize=7)
    axis.grid(alpha=0.3)


def _draw_paths(
    axis: Any,
    future: np.ndarray,
    current: np.ndarray,
    skeleton: Skeleton,
    colour: Any,
    hips_width: float,
    heel_width: float,
    label: str | None = None,
    alpha: float = 1.0,
) -> None:
    """The hips and heel paths (x, y) of one future ``(H, V, 3)`` from the pose at t ``(V, 3)``,
    a dot at the hips' last frame."""
    path = np.concatenate([current[None], future])
    hips = path[:, skeleton.hips]
    axis.plot(hips[:, 0], hips[:, 1], color=colour, linewidth=hips_width, label=label)
    axis.scatter(*hips[-1, :2], s=4 * hips_width**2, color=colour, zorder=2.5)
    for heel in skeleton.heels:
        axis.plot(path[:, heel, 0], path[:, heel, 1], color=colour, linewidth=heel_width,
                  alpha=alpha)  # fmt: skip


def _draw_side(
    axis: Any, sampled: SampledFutures, skeleton: Skeleton, fps: float, colours: list
) -> None:
    """Side view at t + H: forward (the ground truth's facing there) against up, the ground-truth
    skeleton black (underneath), the sampled ones thin."""
    truth = sampled.truth[-1]
    root = estimate_root(truth[None], skeleton, fps, heading_time_constant_s=0.0)[0]
    poses = world_to_local(np.concatenate([truth[None], sampled.futures[:, -1]]), root)
    _draw_bones(axis, poses[0], skeleton, color="black", linewidth=3.5)
    for pose, colour in zip(poses[1:], colours):
        _draw_bones(axis, pose, skeleton, color=colour, linewidth=1.0, alpha=0.9)
    axis.axhline(0.0, color="0.5", linewidth=0.8)
    axis.set_aspect("equal", adjustable="datalim")
    axis.set_xlabel("forward (m), the ground truth's facing at t + H", fontsize=8)
    axis.set_ylabel("up (m)", fontsize=8)
    axis.tick_params(labelsize=7)
    axis.grid(alpha=0.3)


def _draw_bones(axis: Any, pose: np.ndarray, skeleton: Skeleton, **style: Any) -> None:
    """The bones of one pose ``(V, 3)``, forward (x) against up (z)."""
    for child, parent in skeleton.bones:
        axis.plot(pose[[child, parent], 0], pose[[child, parent], 2], **style)


def _sample_colours(plt: Any, count: int) -> list:
    """One colour per sample: tab10 without its grey (kept for the past path) up to 9, else
    evenly spaced on viridis."""
    if count <= 9:
        return [plt.get_cmap("tab10")(k) for k in (0, 1, 2, 3, 4, 5, 6, 8, 9)[:count]]
    return [plt.get_cmap("viridis")(x) for x in np.linspace(0.0, 0.9, count)]


def _footer(results: Sequence[SampledFutures], seconds: float, note: str) -> str:
    """The scores of every clip in one or two lines, then ``note``."""
    parts = [
        f"{r.clip.name}: min-of-K {r.scores['ade_min_cm']:.1f} cm "
        f"(mean of K {r.scores['ade_mean_cm']:.1f}), "
        f"zero velocity {r.scores['zero_velocity_ade_cm']:.1f} cm"
        for r in results
    ]
    head = f"ADE at {seconds:g} s (mean per-joint distance, world):"
    return "\n".join([head, *parts] + ([note] if note else []))


def plot_futures(
    completer: StreamingCompleter,
    clips: Sequence[FutureClip],
    path: str | Path,
    note: str = "",
    with_cmd_vel: bool = True,
) -> dict[str, dict[str, float]]:
    """Sample the futures of every clip at its tick (the clip's controls as cmd_vel, or none
    without ``with_cmd_vel``) and draw them beside the ground truth (one column per clip: top
    view above, side view at t + H below) into the PNG ``path``, with ``note`` (e.g. the data's
    attribution) under the scores. Returns each clip's tick and :func:`future_errors`, by clip
    name."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    config, fps, skeleton = completer.config, completer.fps, completer.skeleton
    results = [sample_clip(completer, clip, with_cmd_vel) for clip in clips]
    held = "the clip's cmd_vel held" if with_cmd_vel else "no cmd_vel: the estimated control held"
    colours = _sample_colours(plt, config.num_futures)
    seconds = config.horizon / fps
    figure, axes = plt.subplots(
        2, len(clips), figsize=(COLUMN_INCHES * len(clips), FIGURE_INCHES_HIGH), squeeze=False
    )
    for column, result in zip(axes.T, results):
        _draw_top(column[0], result, skeleton, colours)
        _draw_side(column[1], result, skeleton, fps, colours)
        column[0].set_title(
            f"{result.clip.name}, t = {result.clip.tick / fps:.2f} s\n"
            f"K = {config.num_futures} futures, temperature {config.temperature:g}, {held}:\n"
            f"hips (thick) and heels (thin), next {seconds:g} s",
            fontsize=9,
        )
        column[1].set_title(f"skeletons {seconds:g} s ahead (t + H): truth black", fontsize=9)
    axes[0][0].legend(fontsize=7, loc="best")
    figure.text(0.5, 0.01, _footer(results, seconds, note), ha="center", va="bottom", fontsize=8)
    figure.tight_layout(rect=(0.0, 0.08, 1.0, 1.0))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=DPI)
    plt.close(figure)
    return {r.clip.name: {"tick": r.clip.tick, **r.scores} for r in results}
