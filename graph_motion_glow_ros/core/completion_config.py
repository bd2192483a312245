"""The streaming completer's settings (``CompletionConfig``: the node's parameters of the same
names, defaults in ``config/completer.yaml``), ROS-free."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from graph_motion_glow_ros.core.config_files import reject_unknown_keys
from graph_motion_glow_ros.core.foot_lock import FootLockConfig
from graph_motion_glow_ros.core.future_control import LearnedControl
from graph_motion_glow_ros.core.future_paths import ControlSpread, RecentMotion


@dataclass
class CompletionConfig:
    """Streaming completion settings (the node's parameters of the same names)."""

    num_candidates: int = 16  # flow draws per tick for the completion estimate
    frame_candidates: int = 4  # flow draws per input frame between ticks (the frame lane)
    # how a frame between ticks is filled: "attached" (the latest ticks' completions carried by
    # each missing joint's nearest observed ancestor; no flow call) or "flow" (frame_candidates
    # draws conditioned on the frame's markers)
    frame_fill: str = "attached"
    num_futures: int = 8  # K
    horizon: int = 20  # H frames (1 s at 20 fps)
    temperature: float = 1.0  # futures
    # futures in antithetic pairs: sample k + K/2 draws the negated noise of sample k (each still
    # an exact draw; chosen on val: docs/results/val_choices/antithetic_futures/)
    antithetic_futures: bool = True
    # futures: a heel standing in a sample is held where it stood (core.foot_lock; two-bone IK)
    foot_lock: bool = True
    foot_height_margin_m: float = 0.03  # a heel this close to the sample's lowest heel is low
    foot_max_speed_m_s: float = 2.0  # a low heel moving faster is not standing
    foot_release: float = 0.5  # share of a heel's correction kept per frame after its contact
    # futures without a given control hold the root's mean motion over this window (s), its yaw
    # rate times estimated_yaw_rate_factor (a performer's heading wanders more than it keeps
    # turning; both chosen on val: docs/results/val_choices/estimated_control/)
    estimated_control_window_s: float = 1.0
    estimated_yaw_rate_factor: float = 0.25
    # futures without a given control hold the model file's control learned from the pose
    # ("future_control", core.future_control) when it has one (chosen on val:
    # docs/results/val_choices/learned_control/); the mean motion above before the ring buffer
    # holds three frames, where the pose leaves the ranges of training, or with this off
    learned_future_control: bool = True
    # σ of each future's own deviation from the held control, drawn per future and tick
    # (training body: forward m/s, sideways m/s, yaw rad/s; antithetic with antithetic_futures,
    # so that the futures' controls average to the held one; core.future_paths.ControlSpread);
    # 0, every future on the held control, chosen on val (docs/results/val_choices/control_spread/)
    future_control_spread: tuple[float, ...] = (0.0, 0.0, 0.0)
    candidate_temperature: float = 1.0  # completion candidates (their spread is rescaled by 1/T)
    agreement_sigma_m: float = 0.05  # weighting of candidates by distance to the observed markers
    lost_after_s: float = 0.5  # all markers missing longer than this: pure prediction, then resync
    seed: int = 0
    traced: bool = True  # the flow's sampling step as one TorchScript call (core.traced)
    # published spread = candidate spread x this (for the bundled model, chosen on val streams)
    uncertainty_scale: float = 2.25
    body_estimation: bool = True  # the performer's bones estimated online, mapped to the model's
    body_window: int = 200  # length samples per bone in the running median (10 s at 20 fps)
    # samples before a bone counts as calibrated and outliers are rejected
    body_min_samples: int = 5
    # a sample this far (relative) from a calibrated estimate is rejected
    body_outlier_ratio: float = 0.25
    bone_fit: bool = True  # filled joints moved so that their bones have the estimated lengths
    # the flow's estimate of the filled joints fused with the checkpoint's per-frame linear
    # regression from the observed joints (its stored "ridge"), each weighted by its precision
    linear_expert: bool = True
    # the linear expert refined by the model file's learned correction ("expert_correction",
    # core.expert_correction), where the file has one
    expert_correction: bool = True
    # per joint (model order), the factor of the flow's variance in that weighting (0: the flow
    # alone, 1000: the expert alone); the bundled model's chosen on val streams
    linear_expert_factors: tuple[float, ...] = (
        0.5,  # hips
        *(8.0, 0.5, 0.5, 0.5),  # left leg: upper leg, lower leg, foot, toes
        *(8.0, 0.5, 0.5, 0.5),  # right leg
        *(1000.0, 1000.0, 1000.0, 8.0),  # spine, chest, neck, head
        *(1000.0, 1000.0, 1.0, 0.5),  # left arm: shoulder, upper arm, lower arm, hand
        *(1000.0, 1000.0, 1.0, 0.5),  # right arm
    )
    # in that fusion each expert is wrong, with this probability, by an error of this σ per axis
    # (core.fillers.robust_mean; 0: the precision-weighted mean alone; chosen on val streams)
    expert_outlier_probability: float = 0.02
    expert_outlier_sigma_m: float = 0.2
    # the linear expert refitted after every expert_adaptation_update_frames ticks that observe
    # every joint, from the stored statistics worth expert_adaptation_prior_frames frames and the
    # performer's (core.performer_expert; 0 update frames: off; chosen on val streams:
    # docs/results/val_choices/performer_ridge/)
    expert_adaptation_prior_frames: float = 1.0
    expert_adaptation_update_frames: int = 1
    # once adapted, the adapted expert's variance per joint (model order) times these in the
    # fusion (its weights and σ; the arms' near 0: the adapted expert alone there), and the
    # fusion's outlier probability (chosen on val streams, as above)
    expert_adaptation_variance_factors: tuple[float, ...] = (
        1.0,  # hips
        *(4.0,) * 8,  # legs
        *(1.0,) * 4,  # spine, chest, neck, head
        *(0.001,) * 8,  # arms
    )
    expert_adaptation_outlier_probability: float = 0.0
    # once adapted, uncertainty_factors' table for the adapted fusion (chosen on val streams:
    # docs/results/val_choices/sigma_adapted/)
    expert_adaptation_uncertainty_factors: tuple[float, ...] = (
        *(0.4, 0.4, 0.75),  # no observed neighbour
        *(0.6, 0.2, 0.5),  # one
        *(0.1, 0.1, 0.5),  # two or more
    )
    # the published σ of a joint the linear expert fused: factors of the flow's share, the
    # expert's share and the two estimates' distance (core.fillers.fuse_estimates), for a filled
    # joint with 0, 1, 2 or more observed skeleton neighbours; the bundled model's chosen on val
    # streams (docs/results/val_choices/sigma_parts/)
    uncertainty_factors: tuple[float, ...] = (
        *(0.4, 2.0, 0.5),  # no observed neighbour (an occluded limb's elbow or hand)
        *(0.6, 0.4, 1.0),  # one (an occluded chain's first joint, a hand whose elbow is seen)
        *(1.2, 0.1, 0.25),  # two or more (a joint between observed ones)
    )

    def __post_init__(self) -> None:
        # a YAML or ROS list (or array) of factors, as the tuple of the default
        self.linear_expert_factors = tuple(float(f) for f in self.linear_expert_factors)
        self.future_control_spread = tuple(float(f) for f in self.future_control_spread)
        self.uncertainty_factors = tuple(float(f) for f in self.uncertainty_factors)
        self.expert_adaptation_variance_factors = tuple(
            float(f) for f in self.expert_adaptation_variance_factors
        )
        self.expert_adaptation_uncertainty_factors = tuple(
            float(f) for f in self.expert_adaptation_uncertainty_factors
        )

    @classmethod
    def from_mapping(cls, values: dict[str, Any]) -> "CompletionConfig":
        reject_unknown_keys(cls, values, "completion config")
        return cls(**values)

    def foot_lock_settings(self) -> FootLockConfig | None:
        """The futures' foot contact settings; None with ``foot_lock`` off."""
        if not self.foot_lock:
            return None
        return FootLockConfig(
            self.foot_height_margin_m, self.foot_max_speed_m_s, self.foot_release
        )

    def recent_motion(self, fps: float, learned: LearnedControl | None = None) -> RecentMotion:
        """An empty window of the root's motion for the futures' control without ``cmd_vel``
        (``learned``: the model file's learned control, see ``learned_future_control``)."""
        frames = round(self.estimated_control_window_s * fps)
        return RecentMotion(frames, self.estimated_yaw_rate_factor, learned)

    def control_spread(self) -> ControlSpread:
        """Each future's deviation from the held control (``future_control_spread``);
        CompletionSettingError unless three numbers >= 0."""
        meaning = "forward m/s, sideways m/s, yaw rad/s"
        spread = checked_factors(self.future_control_spread, 3, "future_control_spread", meaning)
        return ControlSpread(spread, self.antithetic_futures, self.seed)


class CompletionSettingError(ValueError):
    """A completion setting the completer cannot use; the message names the setting."""


def checked_factors(values: Sequence[float], count: int, name: str, meaning: str) -> np.ndarray:
    """``values`` as a (count,) array; CompletionSettingError naming ``name`` unless ``count``
    numbers >= 0."""
    factors = np.asarray(values, dtype=np.float64).reshape(-1)
    if factors.shape != (count,) or not (np.isfinite(factors) & (factors >= 0)).all():
        raise CompletionSettingError(
            f"{name}: expected {count} numbers >= 0 ({meaning}), got {list(values)}"
        )
    return factors


def expert_outliers(config: CompletionConfig, adapted: bool = False) -> tuple[float, float] | None:
    """(p, S) of the fusion's outlier hypotheses (``core.fillers.robust_mean``) from the config
    (``adapted``: ``expert_adaptation_outlier_probability`` as p), None with p = 0;
    CompletionSettingError unless 0 <= p < 0.5 and S > 0."""
    name = "expert_adaptation_outlier_probability" if adapted else "expert_outlier_probability"
    probability, sigma = getattr(config, name), config.expert_outlier_sigma_m
    if not (0.0 <= probability < 0.5 and sigma > 0.0):
        raise CompletionSettingError(
            f"{name} must be in [0, 0.5) and expert_outlier_sigma_m > 0, "
            f"got {probability} and {sigma}"
        )
    return (float(probability), float(sigma)) if probability > 0 else None
