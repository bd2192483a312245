"""Offline runs of the live completion protocol (``evaluate stream``, the demo's baselines).

Every method — the flow and the baselines — runs inside the same
:class:`~graph_motion_glow_ros.core.completion.StreamingCompleter`, so they share the
causal root-frame estimate from the observed markers and the ring buffer; only the
*filler* differs. That keeps the comparison honest: no method sees the ground-truth
root frame.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from graph_motion_glow_ros.core.completion import (
    StreamingCompleter,
)
from graph_motion_glow_ros.core.future_eval import FutureScores, contact_height
from graph_motion_glow_ros.core.input_rate import resample, stream_at_input_rate
from graph_motion_glow_ros.core.masking import scenario_mask
from graph_motion_glow_ros.core.metrics import (
    bone_length_errors,
    calibration,
    calibration_scale,
    error_summary,
    filled_error_by_content,
    filled_error_by_joint,
    filled_joint_errors,
    group_calibration_scale,
    min_of_k_ade_fde,
    observed_passthrough_error,
    reference_bone_lengths,
)
from graph_motion_glow_ros.core.performer import (
    Performer,
    perform,
    performer_bone_reference,
)
from graph_motion_glow_ros.core.representation import Clip, performance_group, to_world
from graph_motion_glow_ros.core.skeleton import Skeleton
from graph_motion_glow_ros.core.turn_eval import turn_section

LOG = logging.getLogger(__name__)


@dataclass
class StreamRun:
    """World-frame outputs of one clip streamed through a completer."""

    completed: np.ndarray  # (T, V, 3)
    uncertainty: np.ndarray  # (T, V)
    futures: np.ndarray  # (T, K, H, V, 3) (K may be 0)
    inference_ms: np.ndarray  # (T,)


def stream_clip(
    completer: StreamingCompleter,
    world: np.ndarray,
    mask: np.ndarray,
    controls: np.ndarray | None = None,
    futures_every: int = 0,
) -> StreamRun:
    """Tick through a clip. world (T, V, 3) ground truth, mask (T, V) observed;
    futures every n-th tick (0 = never)."""
    completer.reset()
    count, horizon = completer.config.num_futures, completer.config.horizon
    frames, num_joints = world.shape[:2]
    completed = np.zeros_like(world, dtype=np.float64)
    uncertainty = np.zeros((frames, num_joints))
    futures = np.full((frames, count if futures_every else 0, horizon, num_joints, 3), np.nan)
    timing = np.zeros(frames)
    for t in range(frames):
        observation = np.where(mask[t][:, None], world[t], np.nan)
        want = futures_every > 0 and t % futures_every == 0
        result = completer.tick(
            observation,
            mask[t],
            None if controls is None else controls[t],
            num_futures=count if want else 0,
        )
        completed[t], uncertainty[t], timing[t] = (
            result.completed,
            result.uncertainty,
            result.inference_ms,
        )
        if want:
            futures[t] = result.futures
    return StreamRun(completed, uncertainty, futures, timing)


def first_frames(clip: Clip, frames: int) -> Clip:
    """The first ``frames`` frames of a clip (all of it when ``frames`` is 0 or more than it
    has)."""
    if not frames or frames >= clip.num_frames:
        return clip
    return replace(
        clip, joints=clip.joints[:frames], controls=clip.controls[:frames], root=clip.root[:frames]
    )


def scenario_masks(
    scenario: str, index: int, clips: Sequence[Clip], skeleton: Skeleton, seed: int
) -> list[np.ndarray]:
    """The (T, V) mask of every clip under scenario number ``index``, drawn from
    ``numpy.random.default_rng([seed, index, clip index])``."""
    return [
        scenario_mask(
            scenario, c.num_frames, c.fps, skeleton, np.random.default_rng([seed, index, i])
        )
        for i, c in enumerate(clips)
    ]


def filled_error_scores(errors_cm: np.ndarray) -> dict[str, float]:
    """Mean and 95th percentile (cm) and count of filled-joint errors ``errors_cm`` (any shape),
    under the keys the reports use."""
    summary = error_summary(errors_cm)
    return {
        "filled_error_cm_mean": summary["mean_cm"],
        "filled_error_cm_p95": summary["p95_cm"],
        "filled_joints": int(summary["count"]),
    }


def pooled_metrics(
    runs: Sequence[StreamRun],
    worlds: Sequence[np.ndarray],
    masks: Sequence[np.ndarray],
    bones: list[tuple[int, int]],
    reference: np.ndarray,
    warmup: int = 10,
    contents: Sequence[str] | None = None,
) -> dict[str, Any]:
    """Several clips' scores, pooled: filled-joint errors (cm) and bone-length RMSE of the
    completed poses against ``reference`` ((n_bones,) or one row per clip) over all frames after
    ``warmup``, each filled joint's mean error (:func:`filled_error_by_joint`) and, with the clips'
    ``contents``, each content's (:func:`filled_error_by_content`), min-of-K ADE/FDE
    at the full horizon (world, cm) over all future ticks, and the largest error at observed
    joints (0 when observations pass through unchanged)."""
    keep = slice(warmup, None)
    completed = [r.completed for r in runs]
    errors = np.concatenate(
        [
            filled_joint_errors(r.completed[keep], w[keep], m[keep])
            for r, w, m in zip(runs, worlds, masks)
        ]
    )
    result: dict[str, Any] = {
        **filled_error_scores(errors),
        "filled_error_cm_by_joint": filled_error_by_joint(completed, worlds, masks, warmup),
        "bone_rmse_cm": bone_length_errors([r.completed[keep] for r in runs], bones, reference)[
            "rmse_cm"
        ],
        "passthrough_cm_max": max(
            observed_passthrough_error(r.completed[keep], w[keep], m[keep])
            for r, w, m in zip(runs, worlds, masks)
        ),
    }
    if contents is not None:
        result["filled_error_cm_by_content"] = filled_error_by_content(
            completed, worlds, masks, contents, warmup
        )
    pairs = [
        min_of_k_ade_fde(run.futures[t], world[t + 1 : t + 1 + run.futures.shape[2]])
        for run, world in zip(runs, worlds)
        for t in future_ticks(run, len(world), warmup)
    ]
    if pairs:
        result["ade_cm"] = float(np.mean([p[0] for p in pairs]))
        result["fde_cm"] = float(np.mean([p[1] for p in pairs]))
        result["future_ticks"] = len(pairs)
    return result


def future_ticks(run: StreamRun, frames: int, warmup: int) -> list[int]:
    """Ticks after ``warmup`` with sampled futures whose whole horizon lies inside the clip."""
    if run.futures.ndim != 5 or not run.futures.shape[1]:
        return []
    horizon = run.futures.shape[2]
    return [
        t for t in range(max(warmup, 1), frames - horizon) if np.isfinite(run.futures[t]).all()
    ]


def add_future_ticks(
    scores: Sequence[FutureScores],
    runs: Sequence[StreamRun],
    worlds: Sequence[np.ndarray],
    skeleton: Skeleton,
    warmup: int = 10,
) -> None:
    """Add every future tick of several clips to each of ``scores``
    (:class:`~graph_motion_glow_ros.core.future_eval.FutureScores`)."""
    for run, world in zip(runs, worlds):
        contact = contact_height(world, skeleton.heels)
        for t in future_ticks(run, len(world), warmup):
            horizon = run.futures.shape[2]
            for accumulator in scores:
                accumulator.add(
                    run.futures[t], world[t + 1 : t + 1 + horizon], world[t], world[t - 1], contact
                )


def pooled_calibration(
    runs: Sequence[StreamRun],
    worlds: Sequence[np.ndarray],
    masks: Sequence[np.ndarray],
    warmup: int = 10,
    fit_scale: bool = False,
    groups: Sequence[str] = (),
) -> dict[str, Any]:
    """:func:`~graph_motion_glow_ros.core.metrics.calibration` of the published uncertainty at the
    filled joints of several clips (frames after ``warmup``); with ``fit_scale`` also the factor on
    the uncertainty that calibrates it best
    (:func:`~graph_motion_glow_ros.core.metrics.calibration_scale`) and, given each run's
    performance group, the median of the groups' factors
    (:func:`~graph_motion_glow_ros.core.metrics.group_calibration_scale`)."""
    keep = slice(warmup, None)
    arrays = (
        np.concatenate([r.completed[keep] for r in runs]),
        np.concatenate([r.uncertainty[keep] for r in runs]),
        np.concatenate([w[keep] for w in worlds]),
        np.concatenate([m[keep] for m in masks]),
    )
    result: dict[str, Any] = calibration(*arrays)
    if fit_scale:
        result["best_scale"] = calibration_scale(*arrays)
    if fit_scale and groups:
        frames = [np.full(len(w[keep]), g) for w, g in zip(worlds, groups, strict=True)]
        result["group_median_scale"] = group_calibration_scale(*arrays, np.concatenate(frames))
    return result


def _stream_scenario(
    methods: Mapping[str, StreamingCompleter],
    clips: Sequence[Clip],
    worlds: Sequence[np.ndarray],
    masks: Sequence[np.ndarray],
    bare: Sequence[str],
    use_controls: bool,
    futures_every: int,
    progress: Callable[[], None] | None,
) -> dict[str, list[StreamRun]]:
    """Every clip (world ``(T, V, 3)``, mask ``(T, V)``) through every method, and the methods
    named in ``bare`` once more without cmd_vel (``"<name>/no_cmd_vel"``); runs by method."""
    runs: dict[str, list[StreamRun]] = {name: [] for name in methods}
    runs.update({f"{name}/no_cmd_vel": [] for name in bare})
    for clip, world, mask in zip(clips, worlds, masks):
        controls = clip.controls.astype(np.float64) if use_controls else None
        for name, completer in methods.items():
            runs[name].append(stream_clip(completer, world, mask, controls, futures_every))
            if name in bare:
                runs[f"{name}/no_cmd_vel"].append(
                    stream_clip(completer, world, mask, None, futures_every)
                )
        if progress is not None:
            progress()
    return runs


def _future_summaries(scores: Mapping[str, FutureScores]) -> dict[str, dict[str, Any]]:
    """The summary of every method's future scores that hold at least one tick."""
    return {name: f.summary() for name, f in scores.items() if f.ticks}


def _add_futures(
    futures: Mapping[str, FutureScores],
    pooled: Mapping[str, FutureScores],
    runs: Mapping[str, list[StreamRun]],
    worlds: Sequence[np.ndarray],
    skeleton: Skeleton,
    warmup: int,
) -> None:
    """Add the future ticks of every method's runs to its scores in ``futures`` and
    ``pooled``."""
    for name, scores in futures.items():
        add_future_ticks([scores, pooled[name]], runs[name], worlds, skeleton, warmup)


def _calibrate_all(
    calibrations: dict[str, dict[str, Any]],
    collected: Mapping[str, list[tuple[StreamRun, np.ndarray, np.ndarray, str]]],
    warmup: int,
) -> None:
    """Calibration of each method over all its (run, world, mask, performance group) of every
    scenario, with the best scales, as ``calibrations[method]["all"]``."""
    for name, items in collected.items():
        if items:
            runs, worlds, masks, groups = zip(*items)
            calibrations[name]["all"] = pooled_calibration(
                runs, worlds, masks, warmup=warmup, fit_scale=True, groups=groups
            )


def _future_scores(
    names: Sequence[str], fps: float, skeleton: Skeleton
) -> dict[str, FutureScores]:
    """Empty future scores for every method named."""
    return {name: FutureScores(fps, skeleton.hips, skeleton.heels) for name in names}


def _input_rate_section(
    methods: Mapping[str, StreamingCompleter],
    clips: Sequence[Clip],
    worlds: Sequence[np.ndarray],
    scenarios: Sequence[str],
    rate_hz: float,
    use_controls: bool,
    skeleton: Skeleton,
    seed: int,
    references: np.ndarray,
    warmup: int,
) -> dict[str, dict[str, dict[str, float]]]:
    """``{scenario: {method: scores}}`` at ``rate_hz``, each scenario with the masks of
    :func:`scenario_masks` (the same as at the model rate)."""
    return {
        scenario: _input_rate_scores(
            methods,
            clips,
            worlds,
            scenario_masks(scenario, s, clips, skeleton, seed),
            rate_hz,
            use_controls,
            skeleton.bones,
            references,
            warmup,
        )
        for s, scenario in enumerate(scenarios)
    }


def _input_rate_scores(
    methods: Mapping[str, StreamingCompleter],
    clips: Sequence[Clip],
    worlds: Sequence[np.ndarray],
    masks: Sequence[np.ndarray],
    rate_hz: float,
    use_controls: bool,
    bones: list[tuple[int, int]],
    references: np.ndarray,
    warmup: int,
) -> dict[str, dict[str, float]]:
    """Every method's scores with every frame of the clips at ``rate_hz`` completed
    (core.input_rate), against the ground truth resampled to that rate."""
    resampled = [
        resample(w, m, c.controls.astype(np.float64) if use_controls else None, c.fps, rate_hz)
        for c, w, m in zip(clips, worlds, masks)
    ]
    input_warmup = int(round(warmup * rate_hz / clips[0].fps))
    worlds_at_rate, masks_at_rate = [r.world for r in resampled], [r.mask for r in resampled]
    scores: dict[str, dict[str, float]] = {}
    for name, completer in methods.items():
        runs = []
        for clip in resampled:
            completed, uncertainty = stream_at_input_rate(completer, clip)
            empty = np.zeros((len(completed), 0, 0, *completed.shape[1:]))
            runs.append(StreamRun(completed, uncertainty, empty, np.zeros(len(completed))))
        scores[name] = pooled_metrics(
            runs, worlds_at_rate, masks_at_rate, bones, references, input_warmup
        )
    return scores


def evaluate_streams(
    methods: Mapping[str, StreamingCompleter],
    clips: Sequence[Clip],
    scenarios: Sequence[str],
    skeleton: Skeleton,
    seed: int = 0,
    futures_every: int = 5,
    warmup: int = 10,
    use_controls: bool = True,
    calibrate: Sequence[str] = (),
    progress: Callable[[], None] | None = None,
    references: np.ndarray | None = None,
    futures_without_cmd_vel: Sequence[str] = (),
    input_rate_hz: float = 0.0,
) -> dict[str, Any]:
    """The live protocol offline: every clip under every occlusion scenario through every method.

    Masks come from :func:`scenario_masks` and are shared by all methods. Clip controls are passed
    as the ``cmd_vel`` of every tick when ``use_controls``; the methods named in
    ``futures_without_cmd_vel`` are streamed once more without it, for their futures' scores
    (``"<name>/no_cmd_vel"``). Bone lengths are scored against ``references`` ((n_bones,) or one
    row per clip; default: the median bone lengths of the clips' ground truth). Returns
    ``{"scenarios": {scenario: {method: pooled_metrics}}, "futures": {scenario | "all": {method:
    FutureScores.summary}}, "calibration": {method: {scenario: ..., "all": ...}}}`` with
    calibration for the methods named in ``calibrate``; with ``input_rate_hz`` also
    ``"input_rate": {scenario: {method: pooled_metrics}}``, every frame at that rate completed.
    """
    worlds = [to_world(c) for c in clips]
    if references is None:
        references = reference_bone_lengths([c.joints for c in clips], skeleton.bones)
    bare = [name for name in futures_without_cmd_vel if use_controls and futures_every > 0]
    names = [*methods, *(f"{name}/no_cmd_vel" for name in bare)]
    all_futures = _future_scores(names, clips[0].fps, skeleton)
    calibrations: dict[str, dict[str, Any]] = {name: {} for name in calibrate}
    result: dict[str, Any] = {"scenarios": {}, "futures": {}, "calibration": calibrations}
    collected: dict[str, list[tuple[StreamRun, np.ndarray, np.ndarray, str]]] = {
        name: [] for name in calibrate
    }
    groups = [performance_group(c.name) for c in clips]
    scoring = (skeleton.bones, references, warmup, [c.label for c in clips])  # content labels
    for s, scenario in enumerate(scenarios):
        masks = scenario_masks(scenario, s, clips, skeleton, seed)
        runs = _stream_scenario(
            methods, clips, worlds, masks, bare, use_controls, futures_every, progress
        )
        result["scenarios"][scenario] = {
            name: pooled_metrics(runs[name], worlds, masks, *scoring) for name in methods
        }
        futures = _future_scores(names, clips[0].fps, skeleton)
        _add_futures(futures, all_futures, runs, worlds, skeleton, warmup)
        result["futures"][scenario] = _future_summaries(futures)
        for name in calibrate:
            calibrations[name][scenario] = pooled_calibration(runs[name], worlds, masks, warmup)
            collected[name] += list(zip(runs[name], worlds, masks, groups))
    _calibrate_all(calibrations, collected, warmup)
    result["futures"]["all"] = _future_summaries(all_futures)
    if input_rate_hz > 0:
        settings = (input_rate_hz, use_controls, skeleton, seed, references, warmup)
        result["input_rate"] = _input_rate_section(methods, clips, worlds, scenarios, *settings)
    return result


def evaluate_performers(
    methods: Mapping[str, StreamingCompleter],
    clips: Sequence[Clip],
    scenarios: Sequence[str],
    skeleton: Skeleton,
    bodies: Sequence[Performer],
    seed: int = 0,
    turn_rates: Sequence[float] = (),
    **options: Any,
) -> dict[str, Any]:
    """:func:`evaluate_streams` once per performer (core.performer), every other setting equal,
    and with ``turn_rates`` the turn test of every method's futures (``"turns"``,
    core.turn_eval.turn_section: yaw rates ``±turn_rates``, every joint observed).

    Bone lengths are scored against each performer's own bones (the clips' median bone lengths
    times its bone factors). Returns ``{"performers": {name: {"scale", "jitter",
    **evaluate_streams}}}``.
    """
    reference = reference_bone_lengths([c.joints for c in clips], skeleton.bones)
    result: dict[str, Any] = {"performers": {}}
    for body in bodies:
        factors = [body.bone_factors(skeleton, seed, i) for i in range(len(clips))]
        performed = [perform(c, body, f, skeleton) for c, f in zip(clips, factors)]
        references = np.stack([performer_bone_reference(reference, f, skeleton) for f in factors])
        scores = evaluate_streams(
            methods, performed, scenarios, skeleton, seed=seed, references=references, **options
        )
        if turn_rates:
            warmup = options.get("warmup", 10)
            scores["turns"] = turn_section(methods, performed, turn_rates, skeleton, warmup=warmup)
        result["performers"][body.name] = {"scale": body.scale, "jitter": body.jitter, **scores}
    return result
