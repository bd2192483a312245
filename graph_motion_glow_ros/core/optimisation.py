"""The training objective and its optimisation: negative log-likelihood, Adam, the learning-rate
schedule (linear warm-up, then cosine decay) and gradient clipping."""

from __future__ import annotations

import math

import torch
from torch import nn

from graph_motion_glow_ros.core.model import MotionFlow
from graph_motion_glow_ros.core.train_config import TrainConfig
from graph_motion_glow_ros.core.training_data import Batch


class NegativeLogLikelihood(nn.Module):
    """Wraps the flow so that DistributedDataParallel sees the likelihood as ``forward``;
    ``observed_weight`` weights the per-joint terms of the joints the current-frame condition sees
    (1: the exact likelihood, :meth:`Batch.log_prob`)."""

    def __init__(self, flow: MotionFlow, observed_weight: float = 1.0) -> None:
        super().__init__()
        self.flow = flow
        self.observed_weight = observed_weight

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
        clean = poses if clean_poses is None else clean_poses
        batch = Batch(poses, clean, controls, mask, current_mask)
        return -batch.log_prob(self.flow, self.observed_weight).mean()


def learning_rate(config: TrainConfig, step: int, total_steps: int | None) -> float:
    """Linear warm-up to the base rate, then constant, or cosine decay to the minimum when the
    length is known."""
    warm = min(1.0, (step + 1) / max(1, config.warmup_steps))
    if total_steps is None or step < config.warmup_steps:
        return config.learning_rate * warm
    progress = min(1.0, (step - config.warmup_steps) / max(1, total_steps - config.warmup_steps))
    low, high = config.min_learning_rate, config.learning_rate
    return low + 0.5 * (high - low) * (1.0 + math.cos(math.pi * progress))


def make_optimiser(flow: MotionFlow, config: TrainConfig) -> torch.optim.Optimizer:
    """Adam over every parameter of the flow at the base learning rate."""
    return torch.optim.Adam(flow.parameters(), lr=config.learning_rate)


def set_learning_rate(optimiser: torch.optim.Optimizer, rate: float) -> None:
    """Give every parameter group the learning rate ``rate``."""
    for group in optimiser.param_groups:
        group["lr"] = rate


def optimisation_step(
    objective: nn.Module, optimiser: torch.optim.Optimizer, batch: Batch, config: TrainConfig
) -> torch.Tensor:
    """One step on ``batch``: the loss, its gradients clipped by value and then by norm, the
    update; returns the loss (a scalar with its graph)."""
    loss = objective(
        batch.poses, batch.controls, batch.mask, batch.current_mask, batch.clean_poses
    )
    optimiser.zero_grad(set_to_none=True)
    loss.backward()
    parameters = [p for group in optimiser.param_groups for p in group["params"]]
    if config.grad_clip_value > 0:
        nn.utils.clip_grad_value_(parameters, config.grad_clip_value)
    if config.grad_clip_norm > 0:
        nn.utils.clip_grad_norm_(parameters, config.grad_clip_norm)
    optimiser.step()
    return loss
