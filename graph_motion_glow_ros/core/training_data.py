"""The data side of a training run: the windows of the prepared file's train and val splits and
the batches drawn from them (dequantisation noise, random bodies, occlusion masks), every batch a
deterministic function of ``(seed, step)``."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import torch

from graph_motion_glow_ros.core.body import BodyReference, random_body_factors, rescale_bones
from graph_motion_glow_ros.core.checkpoint import file_sha256
from graph_motion_glow_ros.core.dataset import Standardiser, WindowDataset, augment, load_prepared
from graph_motion_glow_ros.core.masking import MaskConfig, random_training_mask
from graph_motion_glow_ros.core.model import MotionFlow
from graph_motion_glow_ros.core.train_config import TrainConfig


@dataclass
class Batch:
    """One training batch of windows, standardised."""

    poses: torch.Tensor  # (B, T, V, 3) standardised targets (with dequantisation noise)
    # (B, T, V, 3) the same without noise: what the current-frame condition sees
    clean_poses: torch.Tensor
    controls: torch.Tensor  # (B, T, 3) standardised
    mask: torch.Tensor | None  # (B, T, V) history validity, True = observed
    current_mask: torch.Tensor | None  # (B, T, V) what the condition sees of each target frame

    def share(self, rank: int, world_size: int) -> "Batch":
        """One rank's part of a global batch: every ``world_size``-th sample from ``rank`` on."""
        parts = (getattr(self, f.name) for f in fields(self))
        return Batch(*(None if part is None else part[rank::world_size] for part in parts))

    def log_prob(self, flow: MotionFlow, observed_weight: float = 1.0) -> torch.Tensor:
        """The flow's log-likelihood of the batch's predicted frames, (B, T - history) nats; with
        ``observed_weight`` < 1 the per-joint terms of the joints the current-frame condition sees
        count that much (the others 1)."""
        weighted = observed_weight != 1.0 and self.current_mask is not None
        logp, _ = flow.log_prob(
            self.poses,
            self.controls,
            self.mask,
            current_mask=self.current_mask,
            current_poses=self.clean_poses,
            per_joint=weighted,
        )
        if not weighted:
            return logp
        seen = self.current_mask[:, flow.config.history_len :]
        return (logp * torch.where(seen, observed_weight, 1.0)).sum(dim=-1)


class TrainingData:
    """The prepared data file of one run: windows of the augmented train split (mirror, time
    reversal) and of the val split, standardised with the statistics of the augmented train split,
    and the batches of either split on ``device``."""

    def __init__(
        self, path: str | Path, config: TrainConfig, seed: int, device: torch.device
    ) -> None:
        self.path = Path(path)
        self.config, self.seed, self.device = config, seed, device
        prepared = load_prepared(self.path)  # first: names a missing or corrupt file clearly
        self.sha256 = file_sha256(self.path)
        self.skeleton = prepared.skeleton
        self.fps = float(prepared.fps)
        train_clips, val_clips = prepared.clips_of("train"), prepared.clips_of("val")
        if not train_clips or not val_clips:
            raise ValueError(f"{self.path}: needs clips in both the train and val splits")
        train_clips = augment(
            train_clips, self.skeleton, mirror=config.mirror, reverse=config.reverse_time
        )
        # replaced by the checkpoint's on resume
        self.standardiser = Standardiser.fit(train_clips)
        self.body_reference = BodyReference.from_poses(
            np.concatenate([c.joints for c in train_clips]), self.skeleton
        )
        self.train_set = WindowDataset(
            train_clips, self.standardiser, config.window_frames, config.window_stride
        )
        self.val_set = WindowDataset(
            val_clips, self.standardiser, config.window_frames, config.window_frames
        )
        if len(self.train_set) < config.batch_size:
            raise ValueError(f"{self.path}: {len(self.train_set)} training windows < batch size")
        self.mask_config = MaskConfig.from_dict(config.mask)

    def batch(self, step: int, split: str = "train") -> Batch:
        """The global batch of ``step``: windows, noise, bodies (train only) and masks
        deterministic in ``(seed, step)``, every window once per epoch."""
        dataset = self.train_set if split == "train" else self.val_set
        size = self.config.batch_size
        epoch, offset = divmod(step * size, len(dataset))
        order = np.random.default_rng([self.seed, epoch]).permutation(len(dataset))
        indices = np.concatenate(
            [order, np.random.default_rng([self.seed, epoch + 1]).permutation(len(dataset))]
        )
        chosen = indices[offset : offset + size]
        generator = torch.Generator().manual_seed(self.seed * 1_000_003 + step)
        return self._make_batch(
            [dataset[int(i)] for i in chosen], generator, training=split == "train"
        )

    def validation_batches(self) -> Iterator[Batch]:
        """The fixed validation set: the first ``validation_windows`` val windows in order, in
        batches, with masks seeded by the batch's position."""
        count = min(len(self.val_set), self.config.validation_windows)
        size = self.config.batch_size
        for start in range(0, count, size):
            generator = torch.Generator().manual_seed(self.seed + 7919 + start)
            yield self._make_batch(
                [self.val_set[i] for i in range(start, min(count, start + size))], generator
            )

    def _make_batch(
        self,
        items: list[tuple[torch.Tensor, torch.Tensor]],
        generator: torch.Generator,
        training: bool = False,
    ) -> Batch:
        """Stack (poses (T, V, 3), controls (T, 3)) windows into a batch on the device; a
        ``training`` batch also gets random bodies and held controls where configured."""
        clean = poses = torch.stack([p for p, _ in items])
        controls = torch.stack([c for _, c in items])
        if training and self.config.body_fraction > 0:
            clean, controls = self._random_bodies(clean, controls, generator)
            poses = clean
        if self.config.target_noise_m > 0:
            # Dequantisation noise in metres: bounds the density of the two constant hip
            # coordinates (the root-frame origin is the hips' floor projection) and of mocap's ~1
            # mm precision.
            scale = self.config.target_noise_m / torch.as_tensor(
                self.standardiser.pose_std, dtype=poses.dtype
            )
            poses = poses + scale * torch.randn(poses.shape, generator=generator)
        mask = current = None
        predicting = torch.ones(poses.shape[0], 1, 1, dtype=torch.bool)
        if self.config.mask_aware or self.config.condition_on_current:
            mask = random_training_mask(
                poses.shape[0], poses.shape[1], self.skeleton, generator, self.mask_config
            )
            if self.config.condition_on_current:
                predicting = (
                    torch.rand(poses.shape[0], 1, 1, generator=generator)
                    < self.config.prediction_fraction
                )
                current = mask & ~predicting
        if training and self.config.held_control_fraction > 0:
            controls = self._held_controls(controls, predicting[:, 0, 0], generator)

        def move(t: torch.Tensor | None) -> torch.Tensor | None:
            return None if t is None else t.to(self.device)

        return Batch(move(poses), move(clean), move(controls), move(mask), move(current))

    def _held_controls(
        self, controls: torch.Tensor, candidates: torch.Tensor, generator: torch.Generator
    ) -> torch.Tensor:
        """``held_control_fraction`` of the ``candidates`` (B,) windows hold their control from a
        random frame k in 1..T-1 on (frames k.. take frame k-1's), as a sampled future holds the
        command of its tick. controls (B, T, 3) -> (B, T, 3)."""
        count, frames = controls.shape[:2]
        held = candidates & (
            torch.rand(count, generator=generator) < self.config.held_control_fraction
        )
        start = torch.randint(1, frames, (count,), generator=generator)
        source = torch.arange(frames).expand(count, frames)
        source = torch.where(
            held[:, None] & (source >= start[:, None]), start[:, None] - 1, source
        )
        return torch.gather(controls, 1, source[..., None].expand(-1, -1, controls.shape[-1]))

    def _random_bodies(
        self, poses: torch.Tensor, controls: torch.Tensor, generator: torch.Generator
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Give ``body_fraction`` of the windows another body: bone lengths scaled (uniform scale
        and per-segment jitter), linear velocities scaled with the body. poses (B, T, V, 3) and
        controls (B, T, 3) standardised in and out."""
        count = poses.shape[0]
        scale, factors = random_body_factors(
            (count,),
            self.skeleton,
            self.config.body_scale_range,
            self.config.bone_length_jitter,
            generator,
        )
        keep = torch.rand(count, generator=generator) >= self.config.body_fraction
        scale = torch.where(keep, torch.ones_like(scale), scale)
        factors = torch.where(keep[:, None], torch.ones_like(factors), factors)
        metres = self.standardiser.denormalise_poses(poses)
        metres = rescale_bones(
            metres, factors[:, None, :].expand(-1, poses.shape[1], -1), self.skeleton
        )
        velocity = self.standardiser.denormalise_controls(controls)
        velocity = torch.cat([velocity[..., :2] * scale[:, None, None], velocity[..., 2:]], dim=-1)
        return self.standardiser.normalise_poses(metres), self.standardiser.normalise_controls(
            velocity
        )
