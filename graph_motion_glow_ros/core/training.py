"""Offline maximum-likelihood training of STMG / SMG / MG.

Single process or distributed (``torchrun``, DistributedDataParallel, gloo on CPU
and nccl on CUDA). Every batch is a deterministic function of ``(seed, step)``,
so a resumed run continues exactly where the killed one stopped, and a
distributed run sees the same global batches as a single-process run.
"""

from __future__ import annotations

import logging
import math
import os
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
import yaml
from torch import nn

from graph_motion_glow_ros.core.body import BodyReference, random_body_factors, rescale_bones
from graph_motion_glow_ros.core.checkpoint import (
    CheckpointError,
    file_sha256,
    make_payload,
    read_payload,
    save_atomic,
)
from graph_motion_glow_ros.core.config_files import (
    reject_unknown_keys,
    resolve_config,
    resolve_device,
)
from graph_motion_glow_ros.core.dataset import Standardiser, WindowDataset, augment, load_prepared
from graph_motion_glow_ros.core.masking import MaskConfig, random_training_mask
from graph_motion_glow_ros.core.model import ModelConfig, MotionFlow

LOG = logging.getLogger("graph_motion_glow_ros.train")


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
    validation_windows: int = 512
    target_noise_m: float = 0.001
    mirror: bool = True
    reverse_time: bool = True
    mask_aware: bool = False
    condition_on_current: bool = False
    # samples whose current frame is wholly unseen (the futures' case)
    prediction_fraction: float = 0.25
    # training windows given a random body (bone lengths), the rest canonical
    body_fraction: float = 0.0
    # uniform body scale, log-uniform in this range
    body_scale_range: tuple[float, float] = (0.8, 1.25)
    bone_length_jitter: float = 0.1  # per-segment length factor 1 ± this (left and right alike)
    mask: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def load(cls, path: str | Path | None = None, **overrides: Any) -> "TrainConfig":
        path = resolve_config("", path or "train", "training config")
        data = yaml.safe_load(path.read_text()) or {}
        reject_unknown_keys(cls, data, f"{path}: training config")
        data.update({k: v for k, v in overrides.items() if v is not None})
        if "body_scale_range" in data:
            data["body_scale_range"] = tuple(float(v) for v in data["body_scale_range"])
        return cls(**data)


def learning_rate(config: TrainConfig, step: int, total_steps: int | None) -> float:
    """Linear warm-up to the base rate, then constant, or cosine decay to the minimum when the
    length is known."""
    warm = min(1.0, (step + 1) / max(1, config.warmup_steps))
    if total_steps is None or step < config.warmup_steps:
        return config.learning_rate * warm
    progress = min(1.0, (step - config.warmup_steps) / max(1, total_steps - config.warmup_steps))
    low, high = config.min_learning_rate, config.learning_rate
    return low + 0.5 * (high - low) * (1.0 + math.cos(math.pi * progress))


class NegativeLogLikelihood(nn.Module):
    """Wraps the flow so that DistributedDataParallel sees the likelihood as ``forward``."""

    def __init__(self, flow: MotionFlow) -> None:
        super().__init__()
        self.flow = flow

    def forward(
        self,
        poses: torch.Tensor,
        controls: torch.Tensor,
        mask: torch.Tensor | None,
        current_mask: torch.Tensor | None,
        clean_poses: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Mean negative log-likelihood in nats per frame. poses (B, T, V, 3),
        controls (B, T, 3)."""
        logp, _ = self.flow.log_prob(
            poses, controls, mask, current_mask=current_mask, current_poses=clean_poses
        )
        return -logp.mean()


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


class Trainer:
    """Owns the data, the model, the optimiser and the checkpoint folder of one training run."""

    def __init__(
        self,
        data_path: str | Path,
        out_dir: str | Path,
        variant: str,
        preset: str,
        config: TrainConfig,
        seed: int = 0,
        device: str = "auto",
        resume: bool = False,
        model_overrides: dict[str, Any] | None = None,
        init_from: str | Path | None = None,
    ) -> None:
        self.config = config
        self.seed = seed
        self.out_dir = Path(out_dir)
        self.preset = preset
        self.rank, self.world_size = _distributed_rank()
        self.device = _resolve_device(device, self.rank)
        self.data_path = Path(data_path)
        prepared = load_prepared(self.data_path)  # first: names a missing or corrupt file clearly
        self.data_hash = file_sha256(self.data_path)
        self.skeleton = prepared.skeleton
        self.fps = float(prepared.fps)
        train_clips = [c for c, s in zip(prepared.clips, prepared.splits) if s == "train"]
        val_clips = [c for c, s in zip(prepared.clips, prepared.splits) if s == "val"]
        if not train_clips or not val_clips:
            raise ValueError(f"{self.data_path}: needs clips in both the train and val splits")
        train_clips = augment(
            train_clips, self.skeleton, mirror=config.mirror, reverse=config.reverse_time
        )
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
        if config.batch_size % self.world_size:
            # DDP averages the ranks' mean losses: the global mean only when every rank has as many
            # samples.
            raise ValueError(
                f"batch size {config.batch_size} is not a multiple of the {self.world_size} ranks"
            )
        if len(self.train_set) < config.batch_size:
            raise ValueError(
                f"{self.data_path}: {len(self.train_set)} training windows < batch size"
            )
        self.mask_config = MaskConfig.from_dict(config.mask)

        overrides = dict(model_overrides or {})
        overrides.update(
            mask_aware=config.mask_aware, condition_on_current=config.condition_on_current
        )
        model_config = ModelConfig.from_preset(
            preset, variant, num_joints=self.skeleton.num_joints, **overrides
        )
        self.step = 0
        self.best_val = math.inf
        self.history: list[dict[str, float]] = []
        checkpoint = self.out_dir / "latest.pt"
        payload = None
        if resume and checkpoint.is_file():
            payload = read_payload(checkpoint)
            self._check_resumable(payload, checkpoint, variant, preset)
            model_config = ModelConfig.from_dict(payload["model_config"])
            self.standardiser = Standardiser.from_dict(payload["standardiser"])
        # the initial weights are a function of the seed alone
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.flow = MotionFlow(model_config, self.skeleton.parents, self.skeleton.centre).to(
                self.device
            )
        self.optimiser = torch.optim.Adam(self.flow.parameters(), lr=config.learning_rate)
        if payload is not None:
            self.flow.load_state_dict(payload["model_state"])
            self.optimiser.load_state_dict(payload["optimiser"])
            self.step = int(payload["step"])
            self.best_val = float(payload.get("best_val_nll", math.inf))
            self.history = list(payload.get("history", []))
            LOG.info("resumed %s at step %d", checkpoint, self.step)
        else:
            if init_from is not None:
                self._warm_start(Path(init_from))
            self._initialise_actnorm()  # the ActNorms not taken from init_from
        self.objective: nn.Module = NegativeLogLikelihood(self.flow)
        if self.world_size > 1:
            # DDP broadcasts rank 0's parameters (ActNorm already initialised) to every rank here.
            device_ids = [self.device.index] if self.device.type == "cuda" else None
            self.objective = nn.parallel.DistributedDataParallel(
                self.objective, device_ids=device_ids
            )

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def frames_per_window(self) -> int:
        return self.config.window_frames - self.flow.config.history_len

    def _check_resumable(
        self, payload: dict[str, Any], path: Path, variant: str, preset: str
    ) -> None:
        if "optimiser" not in payload or "step" not in payload:
            raise CheckpointError(f"{path}: has no trainer state, cannot resume")
        if payload.get("variant") != variant or payload.get("preset") != preset:
            raise CheckpointError(
                f"{path}: is {payload.get('variant')}/{payload.get('preset')}, asked to resume "
                f"{variant}/{preset}"
            )
        if payload.get("data_hash") != self.data_hash:
            raise CheckpointError(
                f"{path}: was trained on other data than {self.data_path} (hash mismatch)"
            )

    def batch(self, step: int, split: str = "train", shard: bool = True) -> Batch:
        """The global batch of ``step`` (windows, noise and masks deterministic in
        ``(seed, step)``), restricted to this rank's share unless ``shard`` is False. The whole
        batch is drawn on every rank and then split, so a distributed run trains on exactly the
        samples of a single-process run."""
        dataset = self.train_set if split == "train" else self.val_set
        size = self.config.batch_size
        epoch, offset = divmod(step * size, len(dataset))
        order = np.random.default_rng([self.seed, epoch]).permutation(len(dataset))
        indices = np.concatenate(
            [order, np.random.default_rng([self.seed, epoch + 1]).permutation(len(dataset))]
        )
        chosen = indices[offset : offset + size]
        generator = torch.Generator().manual_seed(self.seed * 1_000_003 + step)
        batch = self._make_batch(
            [dataset[int(i)] for i in chosen], generator, random_bodies=split == "train"
        )
        return batch.share(self.rank, self.world_size) if shard else batch

    def _make_batch(
        self,
        items: list[tuple[torch.Tensor, torch.Tensor]],
        generator: torch.Generator,
        random_bodies: bool = False,
    ) -> Batch:
        clean = poses = torch.stack([p for p, _ in items])
        controls = torch.stack([c for _, c in items])
        if random_bodies and self.config.body_fraction > 0:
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
        if self.config.mask_aware or self.config.condition_on_current:
            mask = random_training_mask(
                poses.shape[0], poses.shape[1], self.skeleton, generator, self.mask_config
            )
            if self.config.condition_on_current:
                unseen = (
                    torch.rand(poses.shape[0], 1, 1, generator=generator)
                    < self.config.prediction_fraction
                )
                current = mask & ~unseen

        def move(t: torch.Tensor | None) -> torch.Tensor | None:
            return None if t is None else t.to(self.device)

        return Batch(move(poses), move(clean), move(controls), move(mask), move(current))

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

    def _warm_start(self, path: Path) -> None:
        """Start from the weights of another checkpoint wherever a tensor has the same name and
        shape (e.g. a model with one history-encoder layer fewer); the rest keeps its fresh
        initialisation."""
        payload = read_payload(path)
        source = payload["model_state"]
        own = self.flow.state_dict()
        taken = {
            name: value
            for name, value in source.items()
            if name in own and own[name].shape == value.shape
        }
        # An ActNorm counts as initialised only if its own parameters came along (else:
        # data-dependent init).
        for flag in [name for name in taken if name.endswith(".initialised")]:
            prefix = flag[: -len("initialised")]
            if not {prefix + "bias", prefix + "log_scale"} <= taken.keys():
                del taken[flag]
        if not taken:
            raise CheckpointError(f"{path}: no tensor of it fits this model")
        self.flow.load_state_dict(taken, strict=False)
        if payload.get("standardiser") != self.standardiser.to_dict():
            LOG.warning(
                "%s was trained with another standardiser (other data?): its weights may fit "
                "poorly",
                path,
            )
        LOG.info(
            "warm start from %s: %d of %d tensors (%d of %d values)",
            path,
            len(taken),
            len(own),
            sum(v.numel() for v in taken.values()),
            sum(v.numel() for v in own.values()),
        )

    def _initialise_actnorm(self) -> None:
        """Data-dependent ActNorm initialisation from the whole first global batch, once,
        before any DDP wrapping."""
        batch = self.batch(0, shard=False)
        self.flow.train()
        with torch.no_grad():
            self.flow.log_prob(
                batch.poses,
                batch.controls,
                batch.mask,
                current_mask=batch.current_mask,
                current_poses=batch.clean_poses,
            )

    def validate(self) -> float:
        """Mean validation NLL in nats per frame over a fixed, seeded set of windows and masks."""
        self.flow.eval()
        count = min(len(self.val_set), self.config.validation_windows)
        total, frames = 0.0, 0
        with torch.no_grad():
            for start in range(0, count, self.config.batch_size):
                generator = torch.Generator().manual_seed(self.seed + 7919 + start)
                batch = self._make_batch(
                    [
                        self.val_set[i]
                        for i in range(start, min(count, start + self.config.batch_size))
                    ],
                    generator,
                )
                logp, _ = self.flow.log_prob(
                    batch.poses,
                    batch.controls,
                    batch.mask,
                    current_mask=batch.current_mask,
                    current_poses=batch.clean_poses,
                )
                total -= float(logp.sum())
                frames += logp.numel()
        self.flow.train()
        return total / max(1, frames)

    def save(self, name: str = "latest.pt") -> Path:
        extra = {
            "step": self.step,
            "optimiser": self.optimiser.state_dict(),
            "best_val_nll": self.best_val,
            "history": self.history,
            "train_config": asdict(self.config),
            "seed": self.seed,
            "data_path": str(self.data_path),
            "body_reference": self.body_reference.to_dict(),
        }
        payload = make_payload(
            self.flow,
            self.skeleton,
            self.standardiser,
            preset=self.preset,
            data_hash=self.data_hash,
            fps=self.fps,
            extra=extra,
        )
        path = self.out_dir / name
        save_atomic(payload, path)
        return path

    def train(
        self, max_steps: int | None = None, max_minutes: float | None = None, progress: bool = True
    ) -> dict:
        """Optimise until ``max_steps`` or ``max_minutes``; returns a summary dict."""
        from tqdm import tqdm

        start = time.monotonic()
        start_step = self.step
        bar = tqdm(
            total=max_steps,
            initial=self.step,
            disable=not (progress and self.is_main),
            unit="step",
        )
        loss_value = float("nan")
        self.flow.train()
        while max_steps is None or self.step < max_steps:
            if max_minutes is not None and time.monotonic() - start > 60.0 * max_minutes:
                break
            lr = learning_rate(self.config, self.step, max_steps)
            for group in self.optimiser.param_groups:
                group["lr"] = lr
            batch = self.batch(self.step)
            loss = self.objective(
                batch.poses, batch.controls, batch.mask, batch.current_mask, batch.clean_poses
            )
            self.optimiser.zero_grad(set_to_none=True)
            loss.backward()
            if self.config.grad_clip_value > 0:
                nn.utils.clip_grad_value_(self.flow.parameters(), self.config.grad_clip_value)
            if self.config.grad_clip_norm > 0:
                nn.utils.clip_grad_norm_(self.flow.parameters(), self.config.grad_clip_norm)
            self.optimiser.step()
            self.step += 1
            loss_value = _global_mean(loss.detach(), self.world_size)
            elapsed = time.monotonic() - start
            fps = (
                (self.step - start_step)
                * self.config.batch_size
                * self.frames_per_window
                / max(elapsed, 1e-9)
            )
            bar.update(1)
            bar.set_postfix(
                nll=f"{loss_value:.2f}",
                bpd=f"{self._bits_per_dim(loss_value):.3f}",
                fps=f"{fps:.0f}",
                lr=f"{lr:.1e}",
            )
            if self.step % self.config.validate_every == 0:
                self._record_validation(loss_value, elapsed)
            if self.is_main and self.step % self.config.checkpoint_every == 0:
                self.save()
        bar.close()
        elapsed = time.monotonic() - start
        if not self.history or self.history[-1]["step"] != self.step:
            self._record_validation(loss_value, elapsed)
        if self.is_main:
            self.save()
        frames = (self.step - start_step) * self.config.batch_size * self.frames_per_window
        return {
            "step": self.step,
            "train_nll": loss_value,
            "val_nll": self.history[-1]["val_nll"] if self.history else float("nan"),
            "best_val_nll": self.best_val,
            "minutes": elapsed / 60.0,
            "frames_per_s": frames / max(elapsed, 1e-9),
            "params": sum(p.numel() for p in self.flow.parameters()),
        }

    def _bits_per_dim(self, nats_per_frame: float) -> float:
        return nats_per_frame / (math.log(2.0) * 3 * self.skeleton.num_joints)

    def _record_validation(self, train_nll: float, elapsed: float) -> None:
        val = self.validate()
        entry = {
            "step": self.step,
            "train_nll": train_nll,
            "val_nll": val,
            "minutes": elapsed / 60.0,
        }
        self.history.append(entry)
        if self.is_main:
            LOG.info(
                "step %d  train NLL %.3f  val NLL %.3f nats/frame (%.4f bits/dim)",
                self.step,
                train_nll,
                val,
                self._bits_per_dim(val),
            )
            if val < self.best_val:
                self.best_val = val
                self.save("best.pt")


def _distributed_rank() -> tuple[int, int]:
    """Initialise the process group when launched by torchrun; returns (rank, world size)."""
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    if world_size <= 1:
        return 0, 1
    if not dist.is_initialized():
        backend = "nccl" if torch.cuda.is_available() else "gloo"
        dist.init_process_group(backend=backend)
    return dist.get_rank(), dist.get_world_size()


def _resolve_device(name: str, rank: int) -> torch.device:
    return resolve_device(name, int(os.environ.get("LOCAL_RANK", rank)))


def _global_mean(value: torch.Tensor, world_size: int) -> float:
    if world_size > 1:
        value = value.clone()
        dist.all_reduce(value)
        value /= world_size
    return float(value)


def compare_runs(runs: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Validation NLL of training runs side by side, at equal steps and at equal wall time.

    ``runs``: label -> {"history": the trainer's validation entries (step, val_nll, minutes),
    "params": ..., any other keys copied}. Per run: steps, minutes, best and final validation NLL,
    the NLL at the largest step every run validated at, and the last NLL each run had reached by
    the shortest run's wall time.
    """
    if not runs or any(not run["history"] for run in runs.values()):
        raise ValueError("every run needs at least one validation entry")
    common_steps = set.intersection(
        *({entry["step"] for entry in run["history"]} for run in runs.values())
    )
    common_step = max(common_steps) if common_steps else None
    common_minutes = min(run["history"][-1]["minutes"] for run in runs.values())
    table = {}
    for label, run in runs.items():
        history = run["history"]
        by_minutes = [entry for entry in history if entry["minutes"] <= common_minutes + 1e-9]
        table[label] = {
            **{key: value for key, value in run.items() if key != "history"},
            "steps": history[-1]["step"],
            "minutes": history[-1]["minutes"],
            "best_val_nll": min(entry["val_nll"] for entry in history),
            "final_val_nll": history[-1]["val_nll"],
            "val_nll_at_common_step": next(
                (entry["val_nll"] for entry in history if entry["step"] == common_step), None
            ),
            "val_nll_at_common_minutes": by_minutes[-1]["val_nll"] if by_minutes else None,
        }
    return {"common_step": common_step, "common_minutes": common_minutes, "runs": table}
