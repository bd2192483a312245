"""The live completer at the capture rate, offline: every input frame completed, as the node does.

A clip at the model rate (20 fps) is resampled to the marker rate (``resample``: positions
linearly interpolated, each frame's occlusion that of its nearest model frame, as ``replay
--rate`` publishes it). :func:`stream_at_input_rate` then follows the node with
``completion_rate: input``: a tick every model period advances the completer on the newest frame
(the frame lane's figures depend on it), and every input frame is completed against the latest
tick before it, the frames of one tick period together (``StreamingCompleter.complete_frames``,
as the frame lane completes the frames that wait for it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graph_motion_glow_ros.core.clips import interpolate, nearest_frame, sample_frames
from graph_motion_glow_ros.core.completion import StreamingCompleter


@dataclass(frozen=True)
class ResampledClip:
    """A clip at the input rate: ground truth, occlusion and controls of every input frame."""

    world: np.ndarray  # (M, V, 3) metres
    mask: np.ndarray  # (M, V) True = observed
    controls: np.ndarray | None  # (M, 3), or None: no cmd_vel
    stamps_ns: np.ndarray  # (M,) int64 nanoseconds from the first frame
    rate_hz: float


def resample(
    world: np.ndarray,
    mask: np.ndarray,
    controls: np.ndarray | None,
    fps: float,
    rate_hz: float,
) -> ResampledClip:
    """world (T, V, 3), mask (T, V), controls (T, 3) or None at ``fps`` -> the same clip at
    ``rate_hz``."""
    frames = sample_frames(len(world), fps, rate_hz, 1.0)
    nearest = np.minimum(nearest_frame(frames), len(world) - 1)
    return ResampledClip(
        world=interpolate(world, frames),
        mask=mask[nearest],
        controls=None if controls is None else controls[nearest],
        stamps_ns=np.round(frames / fps * 1e9).astype(np.int64),
        rate_hz=float(rate_hz),
    )


def stream_at_input_rate(
    completer: StreamingCompleter, clip: ResampledClip
) -> tuple[np.ndarray, np.ndarray]:
    """Complete every frame of ``clip`` -> completed (M, V, 3) world metres, uncertainty (M, V).

    Ticks fire at every model period (the first with the first frame); a frame at or after a
    tick's time is completed against that tick, which took the newest frame before it.
    """
    completer.reset()
    period_ns = int(round(1e9 / completer.fps))
    frames = len(clip.world)
    completed = np.zeros_like(clip.world, dtype=np.float64)
    uncertainty = np.zeros(clip.mask.shape)
    observations = np.where(clip.mask[..., None], clip.world, np.nan)
    tick_ns = np.arange(0, int(clip.stamps_ns[-1]) + period_ns, period_ns, dtype=np.int64)
    tick_frames = np.searchsorted(clip.stamps_ns, tick_ns)
    bounds = [*np.unique(np.minimum(tick_frames, frames)).tolist(), frames]
    for start, stop in zip(bounds[:-1], bounds[1:]):
        if start > 0:  # a tick on the newest frame before this period's first frame
            control = None if clip.controls is None else clip.controls[start - 1]
            completer.tick(observations[start - 1], clip.mask[start - 1], control, num_futures=0)
        if stop <= start:
            continue
        span = slice(start, stop)
        controls = [None] * (stop - start) if clip.controls is None else list(clip.controls[span])
        since = (clip.stamps_ns[span] - clip.stamps_ns[max(start - 1, 0)]) / period_ns
        results = completer.complete_frames(
            observations[span], clip.mask[span], controls, since.tolist()
        )
        completed[span] = np.stack([r.completed for r in results])
        uncertainty[span] = np.stack([r.uncertainty for r in results])
    return completed, uncertainty
