"""Optimisation settings of a training run: ``TrainConfig``, read from ``config/train.yaml``."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from graph_motion_glow_ros.core.config_files import reject_unknown_keys, resolve_config


@dataclass
class TrainConfig:
    """Optimisation settings (defaults in ``config/train.yaml``)."""

    batch_size: int = 64
    window_frames: int = 40
    window_stride: int = 10
    learning_rate: float = 1e-3
    warmup_steps: int = 200
    min_learning_rate: float = 1e-4
    grad_clip_value: float = 5.0
    grad_clip_norm: float = 100.0
    validate_every: int = 200
    checkpoint_every: int = 200
    snapshot_every: int = 0  # also keep OUT/step<N>.pt every this many steps (0: never)
    validation_windows: int = 512
    target_noise_m: float = 0.001
    mirror: bool = True
    reverse_time: bool = True
    mask_aware: bool = False
    condition_on_current: bool = False
    # samples whose current frame is wholly unseen (the futures' case)
    prediction_fraction: float = 0.25
    # of those (without condition_on_current: of all windows), the share whose controls are held
    # from a random frame on, as a future holds one command (0: the clip's controls throughout)
    held_control_fraction: float = 0.0
    # weight of the joints the current-frame condition sees in the per-joint log-likelihood
    # (1: the exact likelihood; below 1 the objective puts its weight on the joints to fill)
    observed_joint_weight: float = 1.0
    # training windows given a random body (bone lengths), the rest canonical
    body_fraction: float = 0.0
    # uniform body scale, log-uniform in this range
    body_scale_range: tuple[float, float] = (0.8, 1.25)
    bone_length_jitter: float = 0.1  # per-segment length factor 1 ± this (left and right alike)
    mask: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def load(cls, path: str | Path | None = None, **overrides: Any) -> "TrainConfig":
        """The YAML at ``path`` (default ``config/train.yaml``) with the non-None overrides."""
        path = resolve_config("", path or "train", "training config")
        data = yaml.safe_load(path.read_text()) or {}
        reject_unknown_keys(cls, data, f"{path}: training config")
        data.update({k: v for k, v in overrides.items() if v is not None})
        if "body_scale_range" in data:
            data["body_scale_range"] = tuple(float(v) for v in data["body_scale_range"])
        config = cls(**data)
        if not 0.0 <= config.held_control_fraction <= 1.0:
            raise ValueError(
                f"held_control_fraction must be in [0, 1], got {config.held_control_fraction}"
            )
        if not 0.0 <= config.observed_joint_weight <= 1.0:
            raise ValueError(
                f"observed_joint_weight must be in [0, 1], got {config.observed_joint_weight}"
            )
        return config
