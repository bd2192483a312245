"""What an offline evaluation scores, read and checked: checkpoints against the prepared data they
are scored on, a seeded sample of a split's clips, the clips of a futures picture, stored ridge
alphas, a recorded completion bag with what it is scored against (``evaluate``)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from graph_motion_glow_ros.core.bag_eval import bag_baselines
from graph_motion_glow_ros.core.bag_reading import (
    CompletedTrack,
    FutureTrack,
    GroundTruth,
    load_ground_truth,
    read_completion_bag,
    read_future_bag,
)
from graph_motion_glow_ros.core.baselines import RidgeCompletion
from graph_motion_glow_ros.core.checkpoint import LoadedModel, load_model
from graph_motion_glow_ros.core.config_files import resolve_device
from graph_motion_glow_ros.core.dataset import PreparedData, load_prepared
from graph_motion_glow_ros.core.future_plot import FutureClip, choose_clips, default_tick
from graph_motion_glow_ros.core.representation import Clip, mean_controls, to_world
from graph_motion_glow_ros.core.skeleton import Skeleton
from graph_motion_glow_ros.core.stream_eval import first_frames

BANDAI_ATTRIBUTION = "Bandai Namco Research Motion Dataset, CC BY-NC 4.0, modified"


def check_compatible(loaded: LoadedModel, data: PreparedData) -> None:
    """ValueError unless ``loaded`` was trained on the skeleton and frame rate of ``data``."""
    if loaded.skeleton.joints != data.skeleton.joints:
        raise ValueError(
            f"{loaded.path}: skeleton {loaded.skeleton.name!r} differs from the data's "
            f"{data.skeleton.name!r}"
        )
    fps = float(loaded.payload.get("fps", data.fps))
    if abs(fps - data.fps) > 1e-6:
        raise ValueError(f"{loaded.path}: trained at {fps:g} fps, the data is at {data.fps:g} fps")


def load_checked(path: Path, data: PreparedData, device: str) -> LoadedModel:
    """The checkpoint ``path`` on ``device``, checked against ``data`` (ValueError)."""
    loaded = load_model(path, device)
    check_compatible(loaded, data)
    return loaded


def load_checked_models(
    paths: Mapping[str, Path | None], data: PreparedData, device: str
) -> dict[str, LoadedModel]:
    """The checkpoints of ``paths`` that are given (not None), by name, on ``device`` (``auto``,
    ``cpu``, ``cuda``), each checked against ``data``."""
    device = str(resolve_device(device))
    return {name: load_checked(p, data, device) for name, p in paths.items() if p is not None}


def labelled_models(
    paths: Sequence[Path], data: PreparedData, device: str, labels: Sequence[str] = ()
) -> dict[str, LoadedModel]:
    """The checkpoints ``paths`` by label: ``labels`` (one per path), else each model's variant in
    capitals; a label already taken gets the checkpoint's index appended."""
    if labels and len(labels) != len(paths):
        raise ValueError(f"{len(labels)} labels for {len(paths)} checkpoints")
    device = str(resolve_device(device))
    models: dict[str, LoadedModel] = {}
    for index, path in enumerate(paths):
        loaded = load_checked(path, data, device)
        label = labels[index] if labels else str(loaded.payload.get("variant", path.stem)).upper()
        if label in models:
            label = f"{label}-{index}"
        models[label] = loaded
    return models


def sample_clips(clips: Sequence[Clip], count: int, seed: int, max_frames: int) -> list[Clip]:
    """``count`` of ``clips`` drawn with ``seed`` (0 = all), in their order, each cut to its first
    ``max_frames`` frames (0 = all)."""
    order = np.random.default_rng(seed).permutation(len(clips))
    chosen = [clips[i] for i in sorted(order[:count])] if count else list(clips)
    return [first_frames(c, max_frames) for c in chosen]


def commanded(clip: Clip, window_s: float, ahead: bool = False) -> Clip:
    """``clip`` with each frame's control (T, 3) the mean of its controls over ``window_s``
    (:func:`~graph_motion_glow_ros.core.representation.mean_controls`): the latest, a velocity
    command as a user publishes one, without the stride's sway of a control measured on one
    frame; or with ``ahead`` the next, the command the clip's motion follows. 0 = the clip as it
    is."""
    controls = mean_controls(clip.controls, round(window_s * clip.fps), ahead)
    return clip if controls is clip.controls else replace(clip, controls=controls)


def future_clips(
    data: PreparedData, names: Sequence[str] | None, horizon: int, tick: int | None = None
) -> list[FutureClip]:
    """The test clips ``names`` (default: the first turn and the first run) in world coordinates,
    each with the frame its futures are sampled at: ``tick``, else the clip's middle moved back so
    that ``horizon`` frames fit."""
    return [
        FutureClip(
            clip.name,
            to_world(clip),
            clip.controls,
            default_tick(clip.num_frames, horizon) if tick is None else tick,
        )
        for clip in choose_clips(data, names, "test")
    ]


def attribution_note(data: PreparedData) -> str:
    """The licence note of a figure drawn from ``data``: the Bandai Namco data's, else none."""
    return BANDAI_ATTRIBUTION if "Bandai Namco" in str(data.source) else ""


def read_stored_alphas(path: Path) -> dict[str, Any]:
    """The ridge alphas of a YAML/JSON with ``alphas`` and ``default_alpha``
    (config/ridge_alphas.yaml) or of an ``evaluate stream`` result (``settings.methods.linear``),
    for ``stream_setup.fit_ridge(stored=...)``; ValueError naming the file."""
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
        data = data.get("settings", {}).get("methods", {}).get("linear", data)
        return {
            "alphas": data["alphas"],
            "default_alpha": data["default_alpha"],
            "sweep": {**(data.get("sweep") or {}), "from": str(path)},
        }
    except (OSError, yaml.YAMLError, AttributeError, KeyError, TypeError) as exc:
        raise ValueError(f"{path}: not a file of ridge alphas ({exc})") from exc


@dataclass(frozen=True)
class ScoredBag:
    """A recorded completion and, with a ground truth, its futures and baselines."""

    track: CompletedTrack
    truth: GroundTruth | None = None
    futures: FutureTrack | None = None
    mean_pose: np.ndarray | None = None
    ridge: RidgeCompletion | None = None
    baselines: str = ""  # where the mean pose and the ridge come from


def read_scored_bag(
    bag: Path,
    skeleton: Skeleton,
    topics: tuple[str, str, str],
    ground_truth: Path | None = None,
    baseline_data: Path | None = None,
    loaded: LoadedModel | None = None,
) -> ScoredBag:
    """The completed poses and clouds of ``bag`` on ``topics`` (pose, cloud, futures); with a
    ``ground_truth`` also the futures and the baselines (``bag_eval.bag_baselines``: fitted on
    ``baseline_data``, else the ridge stored in ``loaded``). A bad file: ValueError."""
    pose_topic, cloud_topic, future_topic = topics
    track = read_completion_bag(bag, skeleton.num_joints, pose_topic, cloud_topic)
    if ground_truth is None:
        return ScoredBag(track)
    truth = load_ground_truth(ground_truth)
    data = None
    if baseline_data is not None:
        try:
            data = load_prepared(baseline_data)
        except OSError as exc:
            raise ValueError(str(exc)) from exc
    mean_pose, ridge, source = bag_baselines(skeleton, data, baseline_data, loaded)
    futures = read_future_bag(bag, skeleton.num_joints, future_topic)
    return ScoredBag(track, truth, futures, mean_pose, ridge, source)
