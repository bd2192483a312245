"""A learned correction of the linear expert (``expert_correction``, docs/model.md §14).

The linear expert (:class:`~graph_motion_glow_ros.core.baselines.RidgeCompletion`, stored in the
model file) completes a frame's missing joints from its observed ones with one linear map per
missing set. :class:`ExpertCorrection` is a small network that reads that completion and the
validity mask and adds a correction to the missing joints, with a per-joint error variance; its
output layers start at zero, so an untrained correction is the ridge itself. It is fitted on the
training split's frames (mirrored as well, a share of them with other bodies) under random missing
sets: whole limbs, pairs of limbs and random joints. :class:`CorrectedLinearExpert` is what the
completer fuses with the flow (``core/fillers.py``): the ridge, then the correction.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Any, Protocol

import numpy as np
import torch
from torch import nn

from graph_motion_glow_ros.core.baselines import RidgeCompletion
from graph_motion_glow_ros.core.body import random_body_factors, rescale_bones
from graph_motion_glow_ros.core.config_files import reject_unknown_keys
from graph_motion_glow_ros.core.masking import joint_set_indices
from graph_motion_glow_ros.core.representation import Clip, mirror
from graph_motion_glow_ros.core.skeleton import Skeleton

_MIN_LOG_VARIANCE = -20.0
_INITIAL_LOG_VARIANCE = 2.0 * float(np.log(0.05))  # (5 cm)² per axis before training


@dataclass(frozen=True)
class CorrectionConfig:
    """Size of the correction network and how it is fitted (config/expert_correction.yaml)."""

    hidden: int = 512  # width of every hidden layer
    layers: int = 2  # hidden layers
    steps: int = 8000  # optimiser steps
    masks_per_batch: int = 8  # missing sets per batch (the ridge is solved once per set)
    frames_per_mask: int = 64
    learning_rate: float = 2e-3  # peak of a one-cycle schedule
    weight_decay: float = 1e-4
    input_noise: float = 0.03  # Gaussian noise on the standardised inputs
    mirror: bool = True  # train on the mirrored frames too
    body_fraction: float = 0.5  # share of the frames given another body
    body_scale_range: tuple[float, float] = (0.95, 1.05)  # what the online estimate leaves
    bone_length_jitter: float = 0.05
    limb_fraction: float = 0.5  # share of the missing sets drawn from limb_sets
    limb_sets: tuple[str, ...] = ("RA", "LA", "LL", "RL", "RA+LL", "LA+RL", "arms", "legs")
    max_random_joints: int = 6  # the other sets: 1 … this many random joints
    seed: int = 0

    @classmethod
    def from_mapping(cls, values: dict[str, Any]) -> "CorrectionConfig":
        reject_unknown_keys(cls, values, "expert correction config")
        values = dict(values)
        if "body_scale_range" in values:
            values["body_scale_range"] = tuple(float(v) for v in values["body_scale_range"])
        if "limb_sets" in values:
            values["limb_sets"] = tuple(str(v) for v in values["limb_sets"])
        return cls(**values)


class ExpertCorrection(nn.Module):
    """Correction of a standardised ridge completion.

    forward: ``completed (B, V·3)`` standardised by the ridge's mean and scale, ``mask (B, V)``
    (1 = observed) → the corrected completion ``(B, V·3)`` (observed coordinates unchanged) and the
    log variance per joint and axis of its error in metres² ``(B, V)``.
    """

    def __init__(self, num_joints: int, hidden: int, layers: int) -> None:
        super().__init__()
        blocks: list[nn.Module] = []
        width = num_joints * 4
        for _ in range(layers):
            blocks += [nn.Linear(width, hidden), nn.GELU()]
            width = hidden
        self.body = nn.Sequential(*blocks)
        self.correction = nn.Linear(width, num_joints * 3)
        self.log_variance = nn.Linear(width, num_joints)
        for layer in (self.correction, self.log_variance):
            nn.init.zeros_(layer.weight)
            nn.init.zeros_(layer.bias)
        nn.init.constant_(self.log_variance.bias, _INITIAL_LOG_VARIANCE)

    def forward(
        self, completed: torch.Tensor, mask: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        features = self.body(torch.cat([completed, mask], dim=-1))
        missing = 1.0 - mask.repeat_interleave(3, dim=-1)
        corrected = completed + self.correction(features) * missing
        # the variance head reads the features without shaping them: the means come first
        log_variance = self.log_variance(features.detach())
        return corrected, log_variance.clamp_min(_MIN_LOG_VARIANCE)


class FrameExpert(Protocol):
    """What the completer fuses with the flow: a completion of one frame with its variance."""

    def conditional(self, pose: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``pose (V, 3)``, ``mask (V,)`` observed → completion (V, 3), variance per axis (V,)."""
        ...


class CorrectedLinearExpert:
    """The linear expert with its learned correction: ``conditional`` as
    :meth:`RidgeCompletion.conditional` (one frame, root-local metres)."""

    def __init__(self, ridge: RidgeCompletion, correction: ExpertCorrection) -> None:
        self.ridge = ridge
        self.correction = correction.eval()
        self._mean = torch.as_tensor(ridge.mean, dtype=torch.float32)
        self._scale = torch.as_tensor(ridge.scale, dtype=torch.float32)

    @torch.inference_mode()
    def conditional(self, pose: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``pose (V, 3)`` with ``mask (V,)`` observed → the completion (V, 3) (observed joints
        passed through) and its error variance per axis (V,) (0 where observed)."""
        completed, _ = self.ridge.conditional(pose, mask)
        if mask.all():
            return completed, np.zeros(len(mask))
        flat = torch.as_tensor(completed.reshape(1, -1), dtype=torch.float32)
        corrected, log_variance = self.correction(
            (flat - self._mean) / self._scale, torch.as_tensor(mask[None], dtype=torch.float32)
        )
        metres = (corrected[0] * self._scale + self._mean).double().numpy().reshape(-1, 3)
        out = np.where(mask[:, None], pose, metres)
        return out, np.where(mask, 0.0, np.exp(log_variance[0].double().numpy()))


def correction_to_dict(correction: ExpertCorrection, config: CorrectionConfig) -> dict[str, Any]:
    """What the model file stores under ``expert_correction``."""
    return {"config": asdict(config), "state": correction.state_dict()}


def correction_from_dict(data: dict[str, Any], num_joints: int) -> ExpertCorrection:
    """The stored correction (:func:`correction_to_dict`); ValueError if it does not fit."""
    try:
        config = CorrectionConfig.from_mapping(dict(data["config"]))
        correction = ExpertCorrection(num_joints, config.hidden, config.layers)
        correction.load_state_dict(data["state"])
    except (KeyError, TypeError, RuntimeError, ValueError) as exc:
        raise ValueError(f"expert_correction does not fit {num_joints} joints: {exc}") from exc
    return correction


def stored_linear_expert(
    payload: dict[str, Any], linear: bool, corrected: bool
) -> RidgeCompletion | CorrectedLinearExpert | None:
    """The model file's linear expert (its ``ridge``), with its ``expert_correction`` when
    ``corrected`` and stored; None without ``linear`` or a stored ridge."""
    stored = payload.get("ridge") if linear else None
    if stored is None:
        return None
    ridge = RidgeCompletion.from_dict(stored)
    if not corrected or "expert_correction" not in payload:
        return ridge
    return CorrectedLinearExpert(
        ridge, correction_from_dict(payload["expert_correction"], ridge.num_joints)
    )


def random_missing_set(
    num_joints: int, limbs: list[np.ndarray], config: CorrectionConfig, rng: np.random.Generator
) -> np.ndarray:
    """A validity mask (V,) bool: one of ``limbs`` missing (``limb_fraction`` of the draws), else
    1 … ``max_random_joints`` random joints."""
    mask = np.ones(num_joints, dtype=bool)
    if limbs and rng.random() < config.limb_fraction:
        mask[limbs[int(rng.integers(len(limbs)))]] = False
    else:
        count = int(rng.integers(1, config.max_random_joints + 1))
        mask[rng.choice(num_joints, count, replace=False)] = False
    return mask


def _training_frames(
    clips: Sequence[Clip], skeleton: Skeleton, config: CorrectionConfig
) -> np.ndarray:
    """The root-local frames (N, V, 3) of ``clips``, then those of their mirror images
    (core.representation.mirror) when ``config.mirror``."""
    if config.mirror:
        clips = [*clips, *(mirror(c, skeleton) for c in clips)]
    return np.concatenate([c.joints for c in clips]).astype(np.float64)


def _with_bodies(
    frames: np.ndarray, skeleton: Skeleton, config: CorrectionConfig, generator: torch.Generator
) -> np.ndarray:
    """``body_fraction`` of ``frames (B, V, 3)`` rescaled to random bodies."""
    _, factors = random_body_factors(  # the bone factors carry the body's scale
        (len(frames),), skeleton, config.body_scale_range, config.bone_length_jitter, generator
    )
    keep = torch.rand(len(frames), generator=generator) >= config.body_fraction
    factors = torch.where(keep[:, None], torch.ones_like(factors), factors).numpy()
    return rescale_bones(frames, factors.astype(np.float64), skeleton)


def fit_correction(
    ridge: RidgeCompletion,
    clips: Sequence[Clip],
    skeleton: Skeleton,
    config: CorrectionConfig,
    progress: Callable[[int, float], None] | None = None,
) -> ExpertCorrection:
    """Fit a correction of ``ridge`` on the frames of training ``clips`` (root-local metres): the
    mean Euclidean error of the missing joints, and the Gaussian likelihood of that error under
    the predicted variance (the correction held fixed in that term). ``progress(step, loss)``
    after every step."""
    rng = np.random.default_rng(config.seed)
    generator = torch.Generator().manual_seed(config.seed)
    torch.manual_seed(config.seed)
    frames = _training_frames(clips, skeleton, config)
    limbs = [joint_set_indices(name, skeleton) for name in config.limb_sets]
    num_joints = skeleton.num_joints
    correction = ExpertCorrection(num_joints, config.hidden, config.layers)
    optimiser = torch.optim.AdamW(
        correction.parameters(), config.learning_rate, weight_decay=config.weight_decay
    )
    schedule = torch.optim.lr_scheduler.OneCycleLR(optimiser, config.learning_rate, config.steps)
    mean = torch.as_tensor(ridge.mean, dtype=torch.float32)
    scale = torch.as_tensor(ridge.scale, dtype=torch.float32)
    per_batch = config.masks_per_batch * config.frames_per_mask
    noise = config.input_noise * ridge.scale.reshape(-1, 3)
    correction.train()
    for step in range(config.steps):
        picked = frames[rng.integers(0, len(frames), per_batch)]
        truth = _with_bodies(picked, skeleton, config, generator)
        sets = [
            random_missing_set(num_joints, limbs, config, rng)
            for _ in range(config.masks_per_batch)
        ]
        masks = np.repeat(np.stack(sets), config.frames_per_mask, axis=0)
        completed = ridge.predict(truth + noise * rng.standard_normal(truth.shape), masks)
        mask = torch.as_tensor(masks, dtype=torch.float32)
        corrected, log_variance = correction(_standardised(completed, mean, scale), mask)
        error = (corrected - _standardised(truth, mean, scale)) * scale
        loss = _loss(error.reshape(per_batch, num_joints, 3), log_variance, 1.0 - mask)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        schedule.step()
        if progress is not None:
            progress(step, loss.item())
    return correction.eval()


def _standardised(frames: np.ndarray, mean: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    """Frames ``(B, V, 3)`` metres → ``(B, V·3)`` standardised float32."""
    flat = torch.as_tensor(frames.reshape(len(frames), -1), dtype=torch.float32)
    return (flat - mean) / scale


def _loss(error: torch.Tensor, log_variance: torch.Tensor, missing: torch.Tensor) -> torch.Tensor:
    """Mean Euclidean error of the missing joints (metres) plus the Gaussian negative
    log-likelihood of the detached squared error per axis. error (B, V, 3); log_variance,
    missing (B, V)."""
    squared = error.pow(2).sum(dim=-1)
    distance = (squared + 1e-10).sqrt()
    nll = 0.5 * (log_variance + squared.detach() / 3.0 * torch.exp(-log_variance))
    count = missing.sum().clamp_min(1.0)
    return ((distance + nll) * missing).sum() / count
