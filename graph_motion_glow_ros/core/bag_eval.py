"""Offline evaluation of a recorded completion: ``evaluate bag``.

A bag of ``~/completed_pose``, ``~/completed_cloud`` and optionally ``~/future/samples`` (read
by core.bag_reading) is scored on its own (tick timing, latency, bone lengths, footsteps) and, with
a replay ground truth joined on the header stamps, against it: filled-joint error, calibration, the
hold-last and linear baselines of the same frames and the futures (core.future_eval).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from graph_motion_glow_ros.core.bag_reading import (
    CompletedTrack,
    FutureTrack,
    GroundTruth,
    join_ground_truth,
)
from graph_motion_glow_ros.core.baselines import RidgeCompletion
from graph_motion_glow_ros.core.checkpoint import LoadedModel
from graph_motion_glow_ros.core.completion import CompletionConfig, StreamingCompleter
from graph_motion_glow_ros.core.dataset import PreparedData
from graph_motion_glow_ros.core.future_eval import FutureScores, contact_height
from graph_motion_glow_ros.core.metrics import (
    bone_length_errors,
    calibration,
    error_summary,
    filled_joint_errors,
    footstep_statistics,
    observed_passthrough_error,
    reference_bone_lengths,
)
from graph_motion_glow_ros.core.representation import estimate_root, world_to_local
from graph_motion_glow_ros.core.skeleton import Skeleton
from graph_motion_glow_ros.core.stream_eval import (
    HoldLastFiller,
    LinearFiller,
    stream_clip,
)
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
        summary = error_summary(filled_joint_errors(run.completed, world, mask))
        out[name] = {
            "filled_error_cm_mean": summary["mean_cm"],
            "filled_error_cm_p95": summary["p95_cm"],
            "filled_joints": int(summary["count"]),
        }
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
    fps = timing.get("rate_hz", nominal_fps)
    fps = fps if math.isfinite(fps) else nominal_fps
    result: dict[str, Any] = {
        "messages": track.counts,
        "frame_id": track.frame_id,
        "timing": timing,
        "latency_ms": latency_summary(track),
        "observed_fraction": None if track.observed is None else float(track.observed.mean()),
    }
    if truth is None:
        reference = reference_bone_lengths(track.joints, skeleton.bones)
        result["bone_length_reference"] = "median bone lengths of the bag's completed poses"
    else:
        reference = reference_bone_lengths(truth.world, skeleton.bones)
        result["bone_length_reference"] = "median bone lengths of the ground truth"
    result["bone_lengths"] = _bones(track.joints, track.stamps_ns, skeleton, reference, gap_s)
    result["footsteps"] = footsteps_at_stamps(
        track.joints, track.stamps_ns, skeleton.heels, gap_s, fps
    )
    if truth is None:
        return result
    ticks, world, truth_mask = join_ground_truth(truth, track.stamps_ns)
    if not len(ticks):
        raise ValueError(
            "no tick stamp lies within the ground truth's time range: wrong file or clock?"
        )
    completed, stamps = track.joints[ticks], track.stamps_ns[ticks]
    observed = truth_mask if track.observed is None else track.observed[ticks]
    errors = error_summary(filled_joint_errors(completed, world, observed))
    comparison: dict[str, Any] = {
        "joined_ticks": int(len(ticks)),
        "filled_set": "ground-truth mask"
        if track.observed is None
        else "joints the cloud flags as not observed",
        "mask_agreement": float((observed == truth_mask).mean()),
        "model": {
            "filled_error_cm_mean": errors["mean_cm"],
            "filled_error_cm_p95": errors["p95_cm"],
            "filled_joints": int(errors["count"]),
            "passthrough_cm_max": observed_passthrough_error(completed, world, observed),
        },
        "ground_truth_bone_lengths": _bones(world, stamps, skeleton, reference, gap_s),
        "ground_truth_footsteps": footsteps_at_stamps(world, stamps, skeleton.heels, gap_s, fps),
    }
    if track.uncertainty is not None:
        comparison["calibration"] = calibration(
            completed, track.uncertainty[ticks], world, observed
        )
    if mean_pose is not None:
        comparison.update(
            baseline_errors(world, observed, skeleton, nominal_fps, mean_pose, ridge)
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

    count = len(track.stamps_ns)
    candidates = np.arange(count)
    if track.observed is not None:
        # completions of frames that had markers and missed some: not pure predictions
        partly = (~track.observed).any(axis=1) & track.observed.any(axis=1)
        if partly.any():
            candidates = np.nonzero(partly)[0]
    chosen = candidates[
        np.round(np.linspace(0, len(candidates) - 1, min(frames, len(candidates)))).astype(int)
    ]
    root = estimate_root(track.joints, skeleton, 20.0, heading_time_constant_s=0.0)
    local = world_to_local(track.joints, root)
    truth_local = None
    if truth is not None:
        ticks, world, _ = join_ground_truth(truth, track.stamps_ns)
        truth_local = np.full_like(local, np.nan)
        truth_local[ticks] = world_to_local(world, root[ticks])
    top = float(np.nanmax(local[chosen][..., 2])) + 0.1
    figure, axes = plt.subplots(
        1, len(chosen), figsize=(1.5 * len(chosen), 3.2), sharey=True, squeeze=False
    )
    for axis, tick in zip(axes[0], chosen):
        observed = (
            np.ones(skeleton.num_joints, bool) if track.observed is None else track.observed[tick]
        )
        if truth_local is not None and np.isfinite(truth_local[tick]).all():
            for child, parent in skeleton.bones:
                axis.plot(
                    truth_local[tick, [child, parent], 0],
                    truth_local[tick, [child, parent], 2],
                    color="0.6",
                    alpha=0.4,
                    linewidth=3,
                )
        for child, parent in skeleton.bones:
            axis.plot(
                local[tick, [child, parent], 0],
                local[tick, [child, parent], 2],
                color="0.25",
                linewidth=1,
            )
        axis.scatter(
            local[tick, observed, 0],
            local[tick, observed, 2],
            s=12,
            color="tab:blue",
            label="observed",
        )
        axis.scatter(
            local[tick, ~observed, 0],
            local[tick, ~observed, 2],
            s=16,
            color="tab:orange",
            label="filled",
        )
        axis.set_title(
            f"t = {(track.stamps_ns[tick] - track.stamps_ns[0]) / 1e9:.2f} s", fontsize=8
        )
        axis.set_aspect("equal")
        axis.set_xlim(-0.6, 0.6)
        axis.set_ylim(-0.05, top)
        axis.set_xlabel("forward (m)", fontsize=7)
        axis.tick_params(labelsize=6)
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
