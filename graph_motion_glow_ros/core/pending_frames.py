"""Frames between ticks, completed against the latest tick without advancing the completer.

An input frame that arrives between two model-rate ticks is taken as the next model frame after
the latest tick: :func:`frame_view` gives it a view of the completer whose root estimator and
filler it may change, :class:`PendingFrames` holds a batch of them observed and not yet filled (the
flow fills those that share the completer's ring buffer in one call), and
:func:`toward_latest_tick` moves their filled joints toward the latest tick's pose by the time
since it (docs/ros.md).
"""

from __future__ import annotations

import copy
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from graph_motion_glow_ros.core.tick_result import TickResult

if TYPE_CHECKING:
    from graph_motion_glow_ros.core.completion import Frame, StreamingCompleter


def frame_view(completer: StreamingCompleter) -> StreamingCompleter:
    """A shallow copy of ``completer`` whose own root estimator and filler (with its recurrent
    state) a frame may change, and whose ring buffer a resynchronisation replaces: the completer
    stays as it is."""
    view = copy.copy(completer)
    view.filler = copy.copy(completer.filler)
    view.estimator = copy.copy(completer.estimator)
    return view


@dataclass
class PendingFrames:
    """Frames between ticks observed against the latest tick of a completer, not yet filled:
    each in its own view (:func:`frame_view`); ``together`` lists those whose view still shares
    the completer's ring buffer (not resynchronised), which one flow call can fill."""

    views: list[StreamingCompleter]
    frames: list[Frame]
    canonical: list[np.ndarray]  # (V, 3) each, the observation in the model's body
    together: list[int]

    @classmethod
    def observe(
        cls,
        completer: StreamingCompleter,
        positions: np.ndarray,
        masks: np.ndarray,
        controls: Sequence[np.ndarray | None],
    ) -> PendingFrames:
        views = [frame_view(completer) for _ in range(len(positions))]
        frames = [
            view._observe(p, m, c, update_body=False)
            for view, p, m, c in zip(views, positions, masks, controls, strict=True)
        ]
        canonical = [frame.body.to_canonical(frame.observed_local) for frame in frames]
        together = [i for i, view in enumerate(views) if view.history is completer.history]
        return cls(views, frames, canonical, together)

    def inputs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Observed (M, V, 3), masks (M, V) and canonical controls (M, 3) of ``together``."""
        return (
            np.stack([self.canonical[i] for i in self.together]),
            np.stack([self.frames[i].mask for i in self.together]),
            np.stack([self.frames[i].canonical_control for i in self.together]),
        )

    def filled(
        self, completed: np.ndarray, uncertainty: np.ndarray
    ) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """The fill of ``together`` (completed (M, V, 3), uncertainty (M, V)) by frame index."""
        return {i: (completed[n], uncertainty[n]) for n, i in enumerate(self.together)}

    def results(
        self,
        completer: StreamingCompleter,
        filled: dict[int, tuple[np.ndarray, np.ndarray]],
        since_tick: Sequence[float] | None,
        started: float,
    ) -> list[TickResult]:
        """The frames' results: those not in ``filled`` filled one at a time in their views, the
        others moved toward the latest tick's pose by ``since_tick``."""
        for i, (view, frame) in enumerate(zip(self.views, self.frames)):
            if i not in filled:  # resynchronised in its view, or a filler of one frame at a time
                filled[i] = view.filler.complete(
                    view.history, self.canonical[i], frame.mask, frame.canonical_control
                )
        together = self.together
        if since_tick is not None and together and completer.history.poses:
            moved = toward_latest_tick(
                np.stack([filled[i][0] for i in together]),
                completer.history.poses[-1],
                np.asarray(since_tick, dtype=float)[together],
            )
            filled.update({i: (moved[n], filled[i][1]) for n, i in enumerate(together)})
        return [
            completer._result(frame, *filled[i], started) for i, frame in enumerate(self.frames)
        ]


def toward_latest_tick(
    completed: np.ndarray, latest: np.ndarray, fractions: np.ndarray
) -> np.ndarray:
    """Frames completed as the next model frame (N, V, 3), moved toward the latest tick's pose
    ``latest`` (V, 3) in proportion to how little of a model period has passed since it
    (``fractions`` (N,), clipped to [0, 1]): linear in time between the two estimates. Observed
    joints are replaced by the observations afterwards."""
    weight = np.clip(fractions, 0.0, 1.0)[:, None, None]
    return weight * completed + (1.0 - weight) * latest[None]


def complete_frames_then_tick(
    completer: StreamingCompleter,
    frames: tuple[np.ndarray, np.ndarray, Sequence[np.ndarray | None], Sequence[float] | None],
    positions: np.ndarray,
    mask: np.ndarray,
    control: np.ndarray | None = None,
    num_futures: int | None = None,
) -> tuple[list[TickResult], TickResult]:
    """``completer.complete_frames(*frames)``, then ``completer.tick(positions, mask, control,
    num_futures)``, with one flow call for both where the filler can (``complete_with_frames``):
    offline, where the next tick's frame is known when the frames before it are completed."""
    seen = np.asarray(mask, dtype=bool) & np.isfinite(positions).all(axis=1)
    resynchronises = completer.returns_after_loss(seen)
    merged = completer.config.frame_fill == "flow" and len(frames[0]) > 0
    merged = merged and hasattr(completer.filler, "complete_with_frames")
    if resynchronises or not merged:
        results = completer.complete_frames(*frames)
        return results, completer.tick(positions, mask, control, num_futures)
    started = time.perf_counter()
    pending = PendingFrames.observe(completer, *frames[:3])
    if completer.body is not None:  # the frames keep the body map of the latest tick
        completer.body.map = copy.copy(completer.body.map)
    frame = completer._observe(positions, mask, control, update_body=True)
    observed = frame.body.to_canonical(frame.observed_local)
    completer.filler.observe_performer(observed, frame.mask)
    (canonical, uncertainty), (completed, spread) = completer.filler.complete_with_frames(
        completer.history,
        observed,
        frame.mask,
        frame.canonical_control,
        *pending.inputs(),
    )
    results = pending.results(completer, pending.filled(completed, spread), frames[3], started)
    tick = completer._advance(frame, canonical, uncertainty, control, num_futures, started)
    return results, tick


def attached_fill(
    parents: Sequence[int],
    latest: np.ndarray,
    previous: np.ndarray | None,
    fractions: np.ndarray,
    positions: np.ndarray,
    masks: np.ndarray,
) -> np.ndarray:
    """Frames between ticks filled from the latest tick's completion without the flow.

    Each missing joint keeps its offset from its nearest observed ancestor in the latest tick's
    completion ``latest`` (V, 3), extrapolated by how that offset changed since the tick before
    (``previous`` (V, 3) or None) over ``fractions`` (N,) of a model period, and is carried by
    that ancestor as observed in the frame; a joint without an observed ancestor moves with the
    mean of the observed joints (or stays, when none is). positions (N, V, 3) world metres (NaN =
    missing), masks (N, V) -> completed (N, V, 3), observed joints unchanged. ``parents`` must
    list every joint after its parent.
    """
    masks = masks & np.isfinite(positions).all(axis=-1)
    frames, joints = masks.shape
    anchor = np.full((frames, joints), -1)
    for joint, parent in enumerate(parents):
        inherited = anchor[:, parent] if parent >= 0 else -1
        anchor[:, joint] = np.where(masks[:, joint], joint, inherited)
    rows = np.arange(frames)[:, None]
    safe = np.maximum(anchor, 0)
    offset = latest[None] - latest[safe]
    if previous is not None:
        change = offset - (previous[None] - previous[safe])
        offset = offset + np.clip(fractions, 0.0, 1.0)[:, None, None] * change
    observed = np.where(masks[..., None], positions, 0.0)
    count = masks.sum(axis=1, keepdims=True)[..., None]
    shift = (observed - np.where(masks[..., None], latest[None], 0.0)).sum(axis=1, keepdims=True)
    drifted = latest[None] + shift / np.maximum(count, 1)
    carried = np.where((anchor >= 0)[..., None], positions[rows, safe] + offset, drifted)
    return np.where(masks[..., None], positions, carried)


def attached_results(
    completer: StreamingCompleter,
    positions: np.ndarray,
    masks: np.ndarray,
    since_tick: Sequence[float] | None,
    started: float,
) -> list[TickResult]:
    """``completer.complete_frames`` with ``frame_fill: attached`` (:func:`attached_fill`, then
    the filled bones fitted to the body estimate as a tick's are): the filled joints carry the
    latest tick's uncertainty; no flow call, nothing advanced."""
    fractions = np.ones(len(positions)) if since_tick is None else np.asarray(since_tick, float)
    masks = np.asarray(masks, dtype=bool) & np.isfinite(positions).all(axis=-1)
    completed = attached_fill(
        completer.skeleton.parents,
        completer.latest_world,
        completer.previous_world,
        fractions,
        positions,
        masks,
    )
    if completer.body is not None and completer.config.bone_fit:
        body = completer.body.map  # bone lengths do not change with the root frame
        completed = np.stack([body.fit_bones(pose, mask) for pose, mask in zip(completed, masks)])
    horizon, elapsed = completer.config.horizon, 1000.0 * (time.perf_counter() - started)
    empty = np.zeros((0, horizon, completer.skeleton.num_joints, 3))
    return [
        TickResult(
            completed=pose,
            observed=mask,
            uncertainty=np.where(mask, 0.0, completer.latest_uncertainty),
            futures=empty,
            future_mean=np.repeat(pose[None], horizon, axis=0),
            predicted_only=not mask.any(),
            inference_ms=elapsed,
            estimated_control=completer.control,
            root=completer.root,
        )
        for pose, mask in zip(completed, masks, strict=True)
    ]
