"""The ``completer`` node's parameters as data: names, defaults, descriptions, choices.

``config/completer.yaml`` lists every one of them (``ros__parameters`` of ``completer``); the node
declares them from :func:`parameter_table`, and offline tools read the same file with
:func:`read_completer_file` (unknown names rejected) and :func:`completion_config`.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from graph_motion_glow_ros.core.completion import CompletionConfig
from graph_motion_glow_ros.core.config_files import DEVICES, reject_unknown_names, resolve_config
from graph_motion_glow_ros.core.live_lanes import FRAME_LANES
from graph_motion_glow_ros.core.marker_mapping import MAX_ABS_POSITION_M

NODE_NAME = "completer"
COMPLETER_FILE = "completer"  # config/completer.yaml

# name: (default, description, read_only)
NODE_PARAMETERS: dict[str, tuple[Any, str, bool]] = {
    "model_path": ("", "checkpoint file; empty = the bundled realtime model", True),
    "device": ("auto", f"torch device: {DEVICES}", True),
    "torch_threads": (
        1,
        "torch CPU threads for inference (1 is fastest for the small per-tick batches)",
        True,
    ),
    "switch_interval_ms": (
        1.0,
        "Python thread switch interval: "
        "the longest the inference thread waits for the executor's lock",
        True,
    ),
    "futures_nice": (
        0,
        "niceness added to the futures lane's thread (Linux): with the CPU contended the "
        "completions get it first",
        True,
    ),
    "marker_type": (
        "posearray",
        "input message type on 'markers': posearray or markerarray",
        True,
    ),
    "marker_mapping": (
        "joints21",
        "marker slots -> joints: a name in config/markers/ or a YAML path",
        True,
    ),
    "cmd_vel_type": ("twist", "input message type on 'cmd_vel': twist or twist_stamped", True),
    "input_qos": ("sensor_data", "input QoS: sensor_data (best effort) or reliable", True),
    "input_depth": (10, "input queue depth", True),
    "output_depth": (10, "output queue depth (reliable)", True),
    "default_frame_id": ("world", "frame of the outputs when the input header has none", True),
    "zero_is_missing": (False, "treat a marker at exactly (0, 0, 0) as missing", False),
    "max_abs_position_m": (
        MAX_ABS_POSITION_M,
        "coordinates beyond this (metres) are corrupt",
        False,
    ),
    "staleness_s": (0.05, "a joint not observed for this long (input stamps) is missing", False),
    "stamp_jump_s": (
        1.0,
        "input stamps drifting from the node clock by more than this resynchronise",
        False,
    ),
    "cmd_vel_timeout_s": (
        0.5,
        "a cmd_vel older than this is ignored (estimated control is used)",
        False,
    ),
    "tick_budget": (
        0.8,
        "fraction of the tick period after which the number of futures is reduced",
        False,
    ),
    "min_futures": (0, "fewest futures a degraded tick computes before ticks are skipped", False),
    "tick_queue": (
        1,
        "ticks that may wait for a running one (then run late) before further ticks are skipped",
        True,
    ),
    "completion_rate": (
        "input",
        "input: every marker frame completed on arrival with its own stamp; "
        "tick: one completion per model frame (20 Hz)",
        True,
    ),
    "max_completion_rate_hz": (
        0.0,
        "above this input rate every n-th frame is completed, the others counted (0: no limit)",
        False,
    ),
    "completion_budget_ms": (
        10.0,
        "a frame completed later than this after its arrival halves the futures (once per tick)",
        False,
    ),
    "frame_lane": (
        "thread",
        "where frames filled by attachment are completed: thread (the frame lane's own) or "
        "callback (the markers callback: lower latency where a core is free, frames dropped by "
        "the middleware when the CPU is contended); frame_fill: flow always uses the thread",
        True,
    ),
    "frame_batch": (
        16,
        "frames that arrived while a completion ran are completed together in one call, at most "
        "this many (an older waiting frame is dropped and counted)",
        True,
    ),
}
# CompletionConfig fields exposed as parameters (defaults come from the dataclass).
COMPLETION_PARAMETERS: dict[str, str] = {
    "num_candidates": (
        "flow draws per tick for the completion estimate, each from its own recurrent state"
    ),
    "frame_candidates": "flow draws per input frame completed between ticks (the frame lane)",
    "frame_fill": (
        "frames between ticks: flow (frame_candidates draws) or attached (the latest ticks' "
        "completion carried by the observed markers, no flow call)"
    ),
    "num_futures": "K sampled futures per tick",
    "horizon": "H future frames",
    "temperature": "sampling temperature of the futures",
    "antithetic_futures": (
        "draw the futures in antithetic pairs (sample k + K/2 takes the negated noise of sample k)"
    ),
    "foot_lock": "hold the standing heels of every sampled future in place (two-bone leg IK)",
    "foot_height_margin_m": "a future's heel this close to its lowest heel is low (foot_lock)",
    "foot_max_speed_m_s": "a low heel moving faster than this is not standing (foot_lock)",
    "foot_release": "share of a heel's correction kept per frame after its contact (foot_lock)",
    "estimated_control_window_s": (
        "futures without cmd_vel or a learned control hold the root's mean motion over this (s)"
    ),
    "estimated_yaw_rate_factor": (
        "that motion's yaw rate times this in futures without cmd_vel (chosen on val)"
    ),
    "learned_future_control": (
        "futures without cmd_vel hold the control the model file learned from the pose, if any"
    ),
    "future_control_spread": (
        "σ of each future's own deviation from the held control, drawn per future and tick "
        "(3 numbers, training body: forward m/s, sideways m/s, yaw rad/s; 0: all hold it)"
    ),
    "candidate_temperature": "sampling temperature of the completion candidates",
    "agreement_sigma_m": (
        "distance scale weighting candidates by agreement with the observed markers"
    ),
    "lost_after_s": "all markers missing longer than this: pure prediction, then resynchronise",
    "seed": "random seed of the completer",
    "traced": (
        "run the flow's sampling step as one TorchScript call (false: eager PyTorch, same numbers)"
    ),
    "uncertainty_scale": "published uncertainty = candidate spread x this (calibrated on val)",
    "body_estimation": (
        "estimate the performer's bone lengths online and map them into the model's proportions"
    ),
    "body_window": "bone-length samples per bone in the running median",
    "body_min_samples": "samples before a bone is calibrated and outliers are rejected",
    "body_outlier_ratio": "relative distance from a calibrated bone length that rejects a sample",
    "bone_fit": "move the filled joints so that their bones have the estimated lengths",
    "linear_expert": (
        "fuse the flow's filled joints with the model file's linear regression from the observed "
        "joints, each weighted by its precision"
    ),
    "expert_correction": (
        "refine the linear expert with the model file's learned correction (where it has one)"
    ),
    "linear_expert_factors": (
        "per joint (21, model order): factor of the flow's variance in the linear expert's "
        "weighting (0: the flow alone at that joint; chosen on val)"
    ),
    "expert_outlier_probability": (
        "in the linear expert's fusion, the probability that either estimate is wrong by a mode "
        "(its posterior moves the mean towards the other; 0: the precision-weighted mean alone)"
    ),
    "expert_outlier_sigma_m": "σ per axis (m) of such an error",
    "expert_adaptation_prior_frames": (
        "worth of the model file's linear expert statistics, in frames, beside the performer's "
        "when the expert is refitted to them"
    ),
    "expert_adaptation_update_frames": (
        "the linear expert refitted to the performer after every this many ticks that observe "
        "every joint (0: the stored expert always)"
    ),
    "expert_adaptation_variance_factors": (
        "per joint (21, model order): once the expert is adapted, its variance times this in the "
        "fusion, weights and σ (near 0: the adapted expert alone at that joint; chosen on val)"
    ),
    "expert_adaptation_outlier_probability": (
        "once the expert is adapted, expert_outlier_probability's value in the fusion"
    ),
    "expert_adaptation_uncertainty_factors": (
        "once the expert is adapted, uncertainty_factors' 9 numbers for its fusion (chosen on val)"
    ),
    "uncertainty_factors": (
        "published uncertainty of a fused joint: factors of the flow's share, the expert's share "
        "and the two estimates' distance (3 numbers) for a filled joint with 0, then 1, then 2 or "
        "more observed neighbours (9 numbers; chosen on val)"
    ),
}
CHOICES = {
    "frame_fill": ("flow", "attached"),
    "marker_type": ("posearray", "markerarray"),
    "cmd_vel_type": ("twist", "twist_stamped"),
    "input_qos": ("sensor_data", "reliable"),
    "completion_rate": ("input", "tick"),
    "frame_lane": FRAME_LANES,
}


def _as_parameter(value: Any) -> Any:
    return list(value) if isinstance(value, tuple) else value


def parameter_table() -> list[tuple[str, Any, str, bool]]:
    """(name, default, description, read_only) of every declared parameter."""
    completion = CompletionConfig()
    table = [
        (name, default, description, read_only)
        for name, (default, description, read_only) in NODE_PARAMETERS.items()
    ]
    table += [  # a tuple as the list that YAML and ROS parameters give
        (name, _as_parameter(getattr(completion, name)), description, True)
        for name, description in COMPLETION_PARAMETERS.items()
    ]
    return table


def parameter_defaults() -> dict[str, Any]:
    """Every declared parameter with its default (what config/completer.yaml lists)."""
    return {name: default for name, default, _, _ in parameter_table()}


def check_choices(values: Mapping[str, Any]) -> None:
    """Raise ValueError for a parameter of :data:`CHOICES` set to anything else."""
    for name, choices in CHOICES.items():
        if name in values and values[name] not in choices:
            raise ValueError(f"parameter {name}={values[name]!r}: expected one of {choices}")


def read_completer_file(name_or_path: str | Path = COMPLETER_FILE) -> dict[str, Any]:
    """The ``ros__parameters`` of the completer's parameter file (named or a path); unknown names
    and
    choices outside :data:`CHOICES` raise ValueError naming the file."""
    path = resolve_config("", name_or_path, "completer parameter file")
    with open(path, encoding="utf-8") as handle:
        data = yaml.safe_load(handle) or {}
    section = data.get(NODE_NAME, data.get("/**", {})) if isinstance(data, dict) else None
    parameters = section.get("ros__parameters", {}) if isinstance(section, dict) else None
    if not isinstance(parameters, dict):
        raise ValueError(f"{path}: expected '{NODE_NAME}: ros__parameters:' with a mapping")
    reject_unknown_names(parameters, parameter_defaults(), f"{path}: completer parameters")
    try:
        check_choices(parameters)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc
    return parameters


def completion_config(parameters: Mapping[str, Any]) -> CompletionConfig:
    """The CompletionConfig part of the node's parameters (the others are ignored here)."""
    return CompletionConfig.from_mapping(
        {k: v for k, v in parameters.items() if k in COMPLETION_PARAMETERS}
    )
