"""Offline evaluation of a recorded completion: ``evaluate bag``.

A bag of ``~/completed_pose``, ``~/completed_cloud`` and optionally ``~/future/samples`` (read
by core.bag_reading) is scored on its own (tick timing, latency, bone lengths, footsteps) and, with
a replay ground truth joined on the header stamps, against it: filled-joint error, calibration, the
hold-last and linear baselines of the same frames and the futures (core.future_eval).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from graph_motion_glow_ros.core.bag_reading import (
    CompletedTrack,
    FutureTrack,
    GroundTruth,
    join_ground_truth,
)
from graph_motion_glow_ros.core.baseline_fillers import HoldLastFiller, LinearFiller
from graph_motion_glow_ros.core.baselines import RidgeCompletion
from graph_motion_glow_ros.core.checkpoint import LoadedModel
from graph_motion_glow_ros.core.completion import CompletionConfig, StreamingCompleter
from graph_motion_glow_ros.core.dataset import PreparedData
from graph_motion_glow_ros.core.future_eval import FutureScores, contact_height
from graph_motion_glow_ros.core.metrics import (
    bone_length_errors,
    calibration,
    filled_joint_errors,
    footstep_statistics,
    observed_passthrough_error,
    reference_bone_lengths,
)
from graph_motion_glow_ros.core.representation import estimate_root, world_to_local
from graph_motion_glow_ros.core.skeleton import Skeleton
from graph_motion_glow_ros.core.stream_eval import filled_error_scores, stream_clip
from graph_motion_glow_ros.core.stream_report import cell
from graph_motion_glow_ros.core.stream_setup import fit_ridge

GAP_FACTOR = 1.5  # an interval longer than 1.5 nominal periods is a gap
# --------------------------------------------------------------------------- metrics


def segments(stamps_ns: np.ndarray, gap_s: float) -> list[slice]:
    """Runs of consecutive ticks without a gap (interval > ``gap_s`` or stamps going back)."""
    intervals = np.diff(stamps_ns) / 1e9
    breaks = np.nonzero((intervals > gap_s) | (intervals <= 0))[0] + 1
    bounds = np.concatenate([[0], breaks, [len(stamps_ns)]])
    return [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]


def heel_speeds(world: np.ndarray, stamps_ns: np.ndarray, heels: Sequence[int]) -> np.ndarray:
    """Horizontal heel speeds ``(T-1, J)`` in cm/s from world joints ``(T, V, 3)`` at their
    stamps."""
    steps = np.linalg.norm(np.diff(world[:, list(heels), :2], axis=0), axis=-1)
    return 100.0 * steps / (np.diff(stamps_ns) / 1e9)[:, None]


def footsteps_at_stamps(
    world: np.ndarray, stamps_ns: np.ndarray, heels: Sequence[int], gap_s: float, fps: float
) -> dict[str, Any] | None:
    """Footstep statistics over the gap-free segments (None when no heel ever stands still)."""
    speeds = [
        heel_speeds(world[s], stamps_ns[s], heels)
        for s in segments(stamps_ns, gap_s)
        if s.stop - s.start > 1
    ]
    if not speeds:
        return None
    try:
        stats = footstep_statistics(speeds, fps)
    except ValueError:
        return None
    stats.pop("curve")
    return stats


def tick_timing(stamps_ns: np.ndarray, nominal_fps: float) -> dict[str, Any]:
    """Tick count, rate and gaps (intervals longer than ``GAP_FACTOR`` nominal periods) of header
    stamps."""
    intervals = np.diff(stamps_ns) / 1e9
    limit = GAP_FACTOR / nominal_fps
    gaps = np.nonzero(intervals > limit)[0]
    result: dict[str, Any] = {
        "ticks": int(len(stamps_ns)),
        "duration_s": float((stamps_ns[-1] - stamps_ns[0]) / 1e9),
        "gap_limit_s": limit,
        "gaps": int(len(gaps)),
        "stamps_going_back": int((intervals <= 0).sum()),
        "first_gaps": [
            {"at_s": float((stamps_ns[i] - stamps_ns[0]) / 1e9), "interval_s": float(intervals[i])}
            for i in gaps[:10]
        ],
    }
    if len(intervals):
        positive = intervals[intervals > 0]
        result.update(
            rate_hz=float(1.0 / np.median(positive)) if len(positive) else math.nan,
            interval_ms_median=float(1e3 * np.median(intervals)),
            interval_ms_max=float(1e3 * intervals.max()),
        )
    return result


def latency_summary(track: CompletedTrack) -> dict[str, float] | None:
    """Receive time minus header stamp of the completed poses, ms: with a live recorder and stamps
    from the marker source's clock (same machine), the end-to-end latency from marker frame to
    recorded
    completion."""
    if track.received_ns is None or not len(track.received_ns):
        return None
    latency = (track.received_ns - track.stamps_ns) / 1e6
    return {
        "p50": float(np.percentile(latency, 50)),
        "p99": float(np.percentile(latency, 99)),
        "max": float(latency.max()),
    }


def _bones(
    world: np.ndarray,
    stamps_ns: np.ndarray,
    skeleton: Skeleton,
    reference: np.ndarray,
    gap_s: float,
) -> dict[str, float]:
    return bone_length_errors(
        [world[s] for s in segments(stamps_ns, gap_s)], skeleton.bones, reference
    )


def baseline_errors(
    world: np.ndarray,
    mask: np.ndarray,
    skeleton: Skeleton,
    fps: float,
    mean_pose: np.ndarray,
    ridge: RidgeCompletion | None,
) -> dict[str, dict[str, float]]:
    """Hold-last and (with ``ridge``) linear completion of the joined ground truth under the mask
    the
    completer reported, through the same streaming completer; filled-joint error summaries (cm)."""
    fillers = {"hold_last": HoldLastFiller(mean_pose)}
    if ridge is not None:
        fillers["linear"] = LinearFiller(ridge, mean_pose)
    config = CompletionConfig(num_futures=0)
    out = {}
    for name, filler in fillers.items():
        run = stream_clip(StreamingCompleter(skeleton, fps, filler, config), world, mask)
        out[name] = filled_error_scores(filled_joint_errors(run.completed, world, mask))
    return out


def future_scores(
    futures: FutureTrack, truth: GroundTruth, skeleton: Skeleton
) -> dict[str, Any] | None:
    """:class:`~graph_motion_glow_ros.core.future_eval.FutureScores` of recorded futures against
    the ground truth interpolated at each tick's stamp, the one before (one model period) and the H
    future offsets ``(h + 1) / fps``; ticks whose window leaves the ground truth or crosses a
    replay loop are
    skipped. None when no tick can be scored."""
    period_ns = 1e9 / truth.fps
    horizon = futures.samples.shape[2]
    offsets = np.round(np.arange(-1, horizon + 1) * period_ns).astype(np.int64)
    scores = FutureScores(truth.fps, skeleton.hips, skeleton.heels)
    contact = contact_height(truth.world, skeleton.heels)
    for stamp, samples in zip(futures.stamps_ns, futures.samples):
        ticks, world, _ = join_ground_truth(truth, stamp + offsets)
        nearest = np.clip(
            np.searchsorted(truth.stamps_ns, stamp + offsets), 0, len(truth.stamps_ns) - 1
        )
        if len(ticks) == len(offsets) and len(set(truth.passes[nearest].tolist())) == 1:
            scores.add(samples, world[2:], world[1], world[0], contact)
    return scores.summary() if scores.ticks else None


def _tick_rate(timing: dict[str, Any], nominal_fps: float) -> float:
    """The measured tick rate of ``timing`` (:func:`tick_timing`), else ``nominal_fps``."""
    fps = timing.get("rate_hz", nominal_fps)
    return fps if math.isfinite(fps) else nominal_fps


def _bone_reference(
    track: CompletedTrack, skeleton: Skeleton, truth: GroundTruth | None
) -> tuple[np.ndarray, str]:
    """Reference bone lengths ``(n_bones,)``: the ground truth's, else the bag's own; and what
    they are."""
    if truth is None:
        reference = reference_bone_lengths(track.joints, skeleton.bones)
        return reference, "median bone lengths of the bag's completed poses"
    reference = reference_bone_lengths(truth.world, skeleton.bones)
    return reference, "median bone lengths of the ground truth"


def _messages(track: CompletedTrack, timing: dict[str, Any]) -> dict[str, Any]:
    """Message counts, frame, tick ``timing``, latency and observed fraction of a track."""
    return {
        "messages": track.counts,
        "frame_id": track.frame_id,
        "timing": timing,
        "latency_ms": latency_summary(track),
        "observed_fraction": None if track.observed is None else float(track.observed.mean()),
    }


@dataclass(frozen=True)
class _Joined:
    """The ticks of a track inside the ground truth, with the ground truth at their stamps."""

    ticks: np.ndarray  # (N,) indices into the track
    completed: np.ndarray  # (N, V, 3) world metres
    stamps_ns: np.ndarray  # (N,) int64
    world: np.ndarray  # (N, V, 3) ground truth, world metres
    truth_mask: np.ndarray  # (N, V) bool, the ground truth's mask
    observed: np.ndarray  # (N, V) bool, the completer's mask (else the ground truth's)
    filled_set: str  # where ``observed`` comes from


def _join(track: CompletedTrack, truth: GroundTruth) -> _Joined:
    """The track joined with ``truth`` on its stamps; ValueError when no tick lies inside it."""
    ticks, world, truth_mask = join_ground_truth(truth, track.stamps_ns)
    if not len(ticks):
        raise ValueError(
            "no tick stamp lies within the ground truth's time range: wrong file or clock?"
        )
    if track.observed is None:
        observed, filled_set = truth_mask, "ground-truth mask"
    else:
        observed, filled_set = track.observed[ticks], "joints the cloud flags as not observed"
    completed, stamps = track.joints[ticks], track.stamps_ns[ticks]
    return _Joined(ticks, completed, stamps, world, truth_mask, observed, filled_set)


def _joined_scores(
    joined: _Joined, skeleton: Skeleton, reference: np.ndarray, gap_s: float, fps: float
) -> dict[str, Any]:
    """The model's filled-joint errors on the joined ticks, and the ground truth's own bone
    lengths (against ``reference`` ``(n_bones,)``) and footsteps there."""
    completed, world, observed = joined.completed, joined.world, joined.observed
    model = filled_error_scores(filled_joint_errors(completed, world, observed))
    model["passthrough_cm_max"] = observed_passthrough_error(completed, world, observed)
    stamps = joined.stamps_ns
    return {
        "joined_ticks": int(len(joined.ticks)),
        "filled_set": joined.filled_set,
        "mask_agreement": float((observed == joined.truth_mask).mean()),
        "model": model,
        "ground_truth_bone_lengths": _bones(world, stamps, skeleton, reference, gap_s),
        "ground_truth_footsteps": footsteps_at_stamps(world, stamps, skeleton.heels, gap_s, fps),
    }


def evaluate_track(
    track: CompletedTrack,
    skeleton: Skeleton,
    truth: GroundTruth | None = None,
    nominal_fps: float = 20.0,
    mean_pose: np.ndarray | None = None,
    ridge: RidgeCompletion | None = None,
    futures: FutureTrack | None = None,
) -> dict[str, Any]:
    """Everything ``evaluate bag`` reports about one recorded completion (plain data)."""
    gap_s = GAP_FACTOR / nominal_fps
    timing = tick_timing(track.stamps_ns, nominal_fps)
    fps = _tick_rate(timing, nominal_fps)
    reference, described = _bone_reference(track, skeleton, truth)
    result = _messages(track, timing)
    result["bone_length_reference"] = described
    result["bone_lengths"] = _bones(track.joints, track.stamps_ns, skeleton, reference, gap_s)
    result["footsteps"] = footsteps_at_stamps(
        track.joints, track.stamps_ns, skeleton.heels, gap_s, fps
    )
    if truth is None:
        return result
    joined = _join(track, truth)
    comparison = _joined_scores(joined, skeleton, reference, gap_s, fps)
    if track.uncertainty is not None:
        comparison["calibration"] = calibration(
            joined.completed, track.uncertainty[joined.ticks], joined.world, joined.observed
        )
    if mean_pose is not None:
        comparison.update(
            baseline_errors(joined.world, joined.observed, skeleton, nominal_fps, mean_pose, ridge)
        )
    if futures is not None:
        comparison["futures"] = future_scores(futures, truth, skeleton)
        comparison["futures_skipped_clouds"] = futures.skipped
    result["ground_truth"] = comparison
    return result


def bag_baselines(
    skeleton: Skeleton,
    baseline_data: PreparedData | None,
    data_label: Any,
    loaded: LoadedModel | None,
) -> tuple[np.ndarray | None, RidgeCompletion | None, str]:
    """Mean pose, ridge and their source for the bag's baselines: ``baseline_data`` (ridge fitted
    on its train split, alphas on its val split) wins over a ridge stored in the checkpoint
    ``loaded`` (payload
    key ``ridge``, RidgeCompletion.to_dict())."""
    if baseline_data is not None:
        ridge = fit_ridge(baseline_data)
        return (
            ridge.mean.reshape(skeleton.num_joints, 3),
            ridge,
            f"fitted on the train split of {data_label}",
        )
    if loaded is not None:
        if "ridge" in loaded.payload:
            ridge = RidgeCompletion.from_dict(loaded.payload["ridge"])
            return ridge.mean.reshape(skeleton.num_joints, 3), ridge, f"stored in {loaded.path}"
        return loaded.standardiser.pose_mean, None, f"{loaded.path} holds no ridge: hold-last only"
    return None, None, "no --baseline-data or --checkpoint: baselines skipped"


def summary(result: dict[str, Any]) -> str:
    """A few lines of text: timing, bones, errors against the ground truth, futures."""
    timing, bones = result["timing"], result["bone_lengths"]
    lines = [
        f"ticks {timing['ticks']} over {timing['duration_s']:.1f} s, "
        f"rate {cell(timing.get('rate_hz'))} Hz, "
        f"gaps {timing['gaps']} (> {1e3 * timing['gap_limit_s']:.0f} ms)",
        f"observed fraction {cell(result['observed_fraction'], 3)}; "
        f"bone RMSE {bones['rmse_cm']:.2f} cm, "
        f"σ {bones['sigma_cm']:.2f} cm",
    ]
    comparison = result.get("ground_truth")
    if comparison:
        for name in ("model", "hold_last", "linear"):
            if name in comparison:
                entry = comparison[name]
                lines.append(
                    f"{name}: filled-joint error {cell(entry['filled_error_cm_mean'])} cm mean, "
                    f"{cell(entry['filled_error_cm_p95'])} cm p95 "
                    f"({entry['filled_joints']} joints)"
                )
        futures = comparison.get("futures")
        if futures:
            world = futures["world"]
            lines.append(
                f"futures ({futures['ticks']} ticks, world): min-of-K ADE/FDE 1 s "
                f"{cell(world['samples']['ade_min_1s'])} / "
                f"{cell(world['samples']['fde_min_1s'])} cm, zero velocity "
                f"{cell(world['zero_velocity']['ade_1s'])} / "
                f"{cell(world['zero_velocity']['fde_1s'])} cm, "
                f"APD {cell(world['apd_cm'])} cm"
            )
    return "\n".join(lines)


# --------------------------------------------------------------------------- plot


def _strip_ticks(track: CompletedTrack, frames: int) -> np.ndarray:
    """Up to ``frames`` tick indices spread over the bag, from the ticks with both observed and
    filled joints when there are any."""
    candidates = np.arange(len(track.stamps_ns))
    if track.observed is not None:
        # completions of frames that had markers and missed some: not pure predictions
        partly = (~track.observed).any(axis=1) & track.observed.any(axis=1)
        if partly.any():
            candidates = np.nonzero(partly)[0]
    return candidates[
        np.round(np.linspace(0, len(candidates) - 1, min(frames, len(candidates)))).astype(int)
    ]


def _facing_frames(
    track: CompletedTrack, skeleton: Skeleton, truth: GroundTruth | None
) -> tuple[np.ndarray, np.ndarray | None]:
    """The completed poses ``(T, V, 3)`` in their own facing frames and, with ``truth``, the
    ground truth in the same frames (NaN at ticks outside it)."""
    root = estimate_root(track.joints, skeleton, 20.0, heading_time_constant_s=0.0)
    local = world_to_local(track.joints, root)
    if truth is None:
        return local, None
    ticks, world, _ = join_ground_truth(truth, track.stamps_ns)
    truth_local = np.full_like(local, np.nan)
    truth_local[ticks] = world_to_local(world, root[ticks])
    return local, truth_local


def _draw_bones(axis: Any, pose: np.ndarray, skeleton: Skeleton, **style: Any) -> None:
    """The bones of one pose ``(V, 3)``, forward (x) against up (z)."""
    for child, parent in skeleton.bones:
        axis.plot(pose[[child, parent], 0], pose[[child, parent], 2], **style)


def _draw_joints(axis: Any, pose: np.ndarray, which: np.ndarray, **style: Any) -> None:
    """The joints ``which`` ``(V,)`` bool of one pose ``(V, 3)``, forward against up."""
    axis.scatter(pose[which, 0], pose[which, 2], **style)


def _draw_tick(
    axis: Any,
    pose: np.ndarray,
    truth: np.ndarray | None,
    observed: np.ndarray,
    skeleton: Skeleton,
    title: str,
    top: float,
) -> None:
    """One panel: the ground truth ``(V, 3)`` faint (when known), the completed pose ``(V, 3)``
    with its ``observed`` ``(V,)`` joints blue and the filled ones orange."""
    if truth is not None and np.isfinite(truth).all():
        _draw_bones(axis, truth, skeleton, color="0.6", alpha=0.4, linewidth=3)
    _draw_bones(axis, pose, skeleton, color="0.25", linewidth=1)
    _draw_joints(axis, pose, observed, s=12, color="tab:blue", label="observed")
    _draw_joints(axis, pose, ~observed, s=16, color="tab:orange", label="filled")
    axis.set_title(title, fontsize=8)
    axis.set_aspect("equal")
    axis.set_xlim(-0.6, 0.6)
    axis.set_ylim(-0.05, top)
    axis.set_xlabel("forward (m)", fontsize=7)
    axis.tick_params(labelsize=6)


def plot_strip(
    track: CompletedTrack,
    skeleton: Skeleton,
    path: str | Path,
    truth: GroundTruth | None = None,
    frames: int = 8,
) -> Path:
    """Side view (forward vs up, each frame in its own facing frame) of ``frames`` ticks spread
    over the bag, preferring ticks with both observed and filled joints: observed joints blue,
    filled orange, ground truth faint."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    chosen = _strip_ticks(track, frames)
    local, truth_local = _facing_frames(track, skeleton, truth)
    top = float(np.nanmax(local[chosen][..., 2])) + 0.1
    figure, axes = plt.subplots(
        1, len(chosen), figsize=(1.5 * len(chosen), 3.2), sharey=True, squeeze=False
    )
    everything = np.ones(skeleton.num_joints, bool)
    for axis, tick in zip(axes[0], chosen):
        observed = everything if track.observed is None else track.observed[tick]
        title = f"t = {(track.stamps_ns[tick] - track.stamps_ns[0]) / 1e9:.2f} s"
        truth_pose = None if truth_local is None else truth_local[tick]
        _draw_tick(axis, local[tick], truth_pose, observed, skeleton, title, top)
    axes[0][0].set_ylabel("up (m)", fontsize=7)
    axes[0][0].legend(fontsize=6, loc="lower left")
    figure.suptitle(
        "completed poses (side view): observed blue, filled orange, ground truth grey", fontsize=9
    )
    figure.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path
