"""The methods ``evaluate stream`` compares: flow completers and baselines, and the linear
baseline's ridge with its strengths chosen on validation streams.

Every method runs in its own :class:`~graph_motion_glow_ros.core.completion.StreamingCompleter`
with the same body reference, so they share the root-frame and body estimates and differ only in
the filler (core.stream_eval).
"""

from __future__ import annotations

import logging
from dataclasses import replace
from typing import Any, Mapping, Sequence

import numpy as np

from graph_motion_glow_ros.core.baseline_fillers import (
    AdaptedLinearFiller,
    ConstantVelocityFiller,
    HoldLastFiller,
    LinearFiller,
)
from graph_motion_glow_ros.core.baselines import ALPHA_GRID, RidgeCompletion
from graph_motion_glow_ros.core.body import BodyReference
from graph_motion_glow_ros.core.checkpoint import LoadedModel
from graph_motion_glow_ros.core.completion import (
    CompletionConfig,
    StreamingCompleter,
    flow_completer,
)
from graph_motion_glow_ros.core.dataset import PreparedData
from graph_motion_glow_ros.core.fillers import Filler
from graph_motion_glow_ros.core.masking import joint_set_indices, parse_scenario
from graph_motion_glow_ros.core.metrics import filled_joint_errors
from graph_motion_glow_ros.core.performer import Performer, play
from graph_motion_glow_ros.core.representation import Clip, to_world
from graph_motion_glow_ros.core.skeleton import Skeleton
from graph_motion_glow_ros.core.stream_eval import scenario_masks, stream_clip

LOG = logging.getLogger(__name__)

# the bodies the ridge's alphas are swept on (with a body reference): those it is scored on
SWEEP_BODIES = (Performer(1.0), Performer(0.85), Performer(1.15), Performer(1.0, 0.1))


def _mean_filled_error(
    completer: StreamingCompleter,
    worlds: Sequence[np.ndarray],
    masks: Sequence[np.ndarray],
    warmup: int,
) -> float:
    """Mean filled-joint error (cm) of ``completer`` over clips (world ``(T, V, 3)``, mask
    ``(T, V)``), frames after ``warmup``."""
    filled = [
        filled_joint_errors(
            stream_clip(completer, w, m).completed[warmup:], w[warmup:], m[warmup:]
        )
        for w, m in zip(worlds, masks)
    ]
    return float(np.concatenate(filled).mean())


def _sweep_errors(
    ridge: RidgeCompletion,
    clips: Sequence[Clip],
    joint_sets: Sequence[str],
    skeleton: Skeleton,
    grid: Sequence[float],
    seed: int,
    body_reference: BodyReference | None,
    warmup: int,
    completion: CompletionConfig,
) -> np.ndarray:
    """Mean filled-joint errors (cm) ``(len(joint_sets), len(grid))`` of the linear filler with
    every alpha of ``grid`` for every joint set, streamed over ``clips`` with the ``completion``
    settings (no futures)."""
    worlds = [to_world(c) for c in clips]
    mean_pose = ridge.mean.reshape(skeleton.num_joints, 3)
    config = replace(completion, num_futures=0)
    errors = np.zeros((len(joint_sets), len(grid)))
    for row, joint_set in enumerate(joint_sets):
        masks = scenario_masks(joint_set, 1000 + row, clips, skeleton, seed)
        for col, alpha in enumerate(grid):
            filler = LinearFiller(ridge.with_alphas({}, alpha), mean_pose)
            completer = StreamingCompleter(
                skeleton, clips[0].fps, filler, config, body_reference=body_reference
            )
            errors[row, col] = _mean_filled_error(completer, worlds, masks, warmup)
    return errors


def _fixed_joint_sets(joint_sets: Sequence[str], skeleton: Skeleton) -> dict[str, tuple[int, ...]]:
    """The joint indices of every joint set that names fixed joints (not ``R<k>M``)."""
    fixed = {}
    for joint_set in joint_sets:
        try:
            fixed[joint_set] = tuple(joint_set_indices(joint_set, skeleton).tolist())
        except ValueError:  # random joints
            continue
    return fixed


def sweep_ridge_alphas(
    ridge: RidgeCompletion,
    clips: Sequence[Clip],
    joint_sets: Sequence[str],
    skeleton: Skeleton,
    grid: Sequence[float] = ALPHA_GRID,
    seed: int = 0,
    body_reference: BodyReference | None = None,
    warmup: int = 10,
    completion: CompletionConfig | None = None,
) -> RidgeCompletion:
    """Ridge strengths chosen on validation streams: for every joint set (a skeleton set, a union,
    or ``R<k>M``: k random joints per clip) the alpha of ``grid`` with the lowest mean filled-joint
    error of the linear filler streamed through the completer (estimated root frame and body, as in
    the evaluation, with the ``completion`` settings, default: the defaults) over ``clips``, which
    must not be the scored ones. Fixed sets keep their alpha;
    every other set (random ones) takes the alpha of the random sets (or the best on average).

    Returns the ridge with these alphas and its ``sweep``: grid, errors (cm) per set, the choice,
    and the sets whose optimum lies at an edge of the grid (the grid then needs widening).
    """
    completion = completion or CompletionConfig()
    errors = _sweep_errors(
        ridge, clips, joint_sets, skeleton, grid, seed, body_reference, warmup, completion
    )
    best = errors.argmin(axis=1)
    chosen = {joint_set: float(grid[b]) for joint_set, b in zip(joint_sets, best)}
    fixed = _fixed_joint_sets(joint_sets, skeleton)
    random_sets = [j for j in joint_sets if j not in fixed]
    default = (
        float(np.median([chosen[j] for j in random_sets]))
        if random_sets
        else float(grid[int(errors.mean(axis=0).argmin())])
    )
    at_edge = [j for j, b in zip(joint_sets, best) if b in (0, len(grid) - 1)]
    if at_edge:
        LOG.warning("ridge alpha sweep: the optimum of %s lies at an edge of the grid", at_edge)
    sweep = {
        "grid": [float(a) for a in grid],
        "errors_cm": {j: errors[r].tolist() for r, j in enumerate(joint_sets)},
        "chosen": chosen,
        "default_alpha": default,
        "at_edge": at_edge,
        "clips": len(clips),
    }
    return ridge.with_alphas(
        {j: chosen[j] for j in fixed}, default, missing_sets=fixed, sweep=sweep
    )


def scenario_joint_sets(scenarios: Sequence[str], skeleton: Skeleton) -> list[str]:
    """The joint sets of ``scenarios`` (default: the skeleton's named missing sets), then ``R4M``,
    which sets the alpha of every set that is not named."""
    if scenarios:
        sets = [parse_scenario(s).joint_set for s in scenarios]
    else:
        sets = [
            name
            for name, joints in skeleton.missing_sets.items()
            if 0 < len(joints) < skeleton.num_joints
        ]
    return [
        j for i, j in enumerate([*sets, "R4M"]) if j not in ("all", "none") and j not in sets[:i]
    ]


def fit_ridge(
    data: PreparedData,
    scenarios: Sequence[str] = (),
    body_reference: BodyReference | None = None,
    sweep_clips: int = 12,
    seed: int = 0,
    stored: Mapping[str, Any] | None = None,
    completion: CompletionConfig | None = None,
) -> RidgeCompletion:
    """The linear baseline: ridge statistics of the train split (root-local joints) with alphas
    swept on ``sweep_clips`` clips of the val split (:func:`sweep_ridge_alphas` for the joint sets
    of :func:`scenario_joint_sets`, random ones included), streamed with the online body estimate
    and the bone fit the evaluation gives it, each clip played by every body of ``SWEEP_BODIES``
    (``body_reference``; None: at the data's own body only, without either, about 12x faster), with
    the ``completion`` settings of the evaluation (default: the defaults, the bone fit included).

    ``stored``: alphas chosen before (``{"alphas": {set: alpha}, "default_alpha": a,
    "sweep": ...}``, e.g. config/ridge_alphas.yaml) instead of a sweep. Without a val split the
    alphas are swept on held-out blocks of the train split (:meth:`RidgeCompletion.fit`). Raises
    ValueError without a train split."""
    train = data.clips_of("train")
    if not train:
        raise ValueError("the data file has no train split to fit the linear baseline on")
    frames = np.concatenate([c.joints for c in train]).astype(np.float64)
    joint_sets = scenario_joint_sets(scenarios, data.skeleton)
    if stored is not None:
        alphas = {str(k): float(v) for k, v in stored["alphas"].items()}
        sets = {name: tuple(joint_set_indices(name, data.skeleton).tolist()) for name in alphas}
        statistics = RidgeCompletion.fit(frames, {}, alpha=1.0)
        return statistics.with_alphas(
            alphas, float(stored["default_alpha"]), sets, stored.get("sweep")
        )
    val = data.clips_of("val")
    if not val:
        LOG.warning(
            "no val split: the ridge's alphas are swept on held-out blocks of the train split"
        )
        fixed = {
            name: tuple(data.skeleton.missing_sets[name])
            for name in joint_sets
            if name in data.skeleton.missing_sets
        }
        return RidgeCompletion.fit(frames, fixed)
    order = np.random.default_rng(seed).permutation(len(val))
    chosen = [val[i] for i in sorted(order[:sweep_clips])] if sweep_clips else val
    if body_reference is not None:  # tuned for every body it is scored on, not only the data's
        skeleton = data.skeleton
        chosen = [clip for body in SWEEP_BODIES for clip in play(chosen, body, skeleton, seed)]
    statistics = RidgeCompletion.fit(frames, {}, alpha=1.0)
    return sweep_ridge_alphas(
        statistics,
        chosen,
        joint_sets,
        data.skeleton,
        seed=seed,
        body_reference=body_reference,
        completion=completion,
    )


def baseline_fillers(ridge: RidgeCompletion, config: CompletionConfig) -> dict[str, Filler]:
    """Hold-last, constant velocity, the ridge and, while the config adapts the model's linear
    expert to the performer, the ridge adapted alike (``linear_adapted``)."""
    mean_pose = ridge.mean.reshape(-1, 3)
    fillers: dict[str, Filler] = {
        "hold_last": HoldLastFiller(mean_pose),
        "const_velocity": ConstantVelocityFiller(mean_pose),
        "linear": LinearFiller(ridge, mean_pose),
    }
    prior, update = config.expert_adaptation_prior_frames, config.expert_adaptation_update_frames
    if update:
        fillers["linear_adapted"] = AdaptedLinearFiller(ridge, mean_pose, prior, update)
    return fillers


def build_stream_methods(
    data: PreparedData,
    config: CompletionConfig,
    models: Mapping[str, LoadedModel],
    baselines: bool = True,
    scenarios: Sequence[str] = (),
    sweep_clips: int = 12,
    seed: int = 0,
    stored_alphas: Mapping[str, Any] | None = None,
) -> tuple[dict[str, StreamingCompleter], dict[str, Any]]:
    """The flow completer of every model and (``baselines``) hold-last, constant velocity and the
    linear baseline (:func:`fit_ridge`; futures: a held pose, no foot lock), each in its own
    StreamingCompleter, all (the ridge's sweep too) with one body reference: the first model's
    stored one, else the train split's. Returns them and their description."""
    stored = [loaded.body_reference for loaded in models.values()]
    train = data.clips_of("train")
    body = next((b for b in stored if b is not None), None)
    if body is None and train:
        body = BodyReference.from_poses(np.concatenate([c.joints for c in train]), data.skeleton)
    methods: dict[str, StreamingCompleter] = {}
    described: dict[str, Any] = {}
    for name, loaded in models.items():
        methods[name] = flow_completer(loaded, config, data.skeleton, data.fps, body)
        described[name] = {
            "checkpoint": str(loaded.path),
            "model_id": loaded.model_id,
            "mask_aware": loaded.model.config.mask_aware,
            "condition_on_current": loaded.model.config.condition_on_current,
        }
    described["body_reference"] = (
        "checkpoint" if any(b is not None for b in stored) else "train split"
    )
    if not baselines:
        return methods, described
    ridge = fit_ridge(data, scenarios, body, sweep_clips, seed, stored_alphas, config)
    unlocked = replace(config, foot_lock=False)  # the lock is made for walking samples
    for name, filler in baseline_fillers(ridge, config).items():
        methods[name] = StreamingCompleter(
            data.skeleton, data.fps, filler, unlocked, body_reference=body
        )
    described["linear"] = {
        "alphas": ridge.alphas,
        "default_alpha": ridge.default_alpha,
        "sweep": ridge.sweep,
    }
    return methods, described
