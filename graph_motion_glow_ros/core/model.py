"""MotionFlow: one parameterised autoregressive normalizing flow for STMG, SMG and MG.

Data outside the model is time-major and standardised: poses ``(B, T, V, 3)``, controls
``(B, T, 3)``, masks ``(B, T, V)`` bool with True = observed. Per frame the flow maps a pose to a
latent of the same shape through ``num_steps`` flow steps (``core/flow.py``), conditioned on the
history, the controls, optionally the observed part of the current frame, and the recurrent state
of every coupling LSTM (``core/conditioning.py``).

- STMG: frames ``(C=3, V)``; each coupling runs an S-GCN over its conditioning channel, and one
  ST-GCN history encoder feeds every step.
- SMG: STMG with temporal kernel 1 (no temporal convolution).
- MG (MoGlow): frames ``(C=63, 1)``; no graphs.

The recurrent state is explicit (:class:`FlowState`). One-frame sampling and encoding run either
eagerly on the modules (``fast=False``) or through a cached :class:`FastSampler` (``fast=True``,
under ``torch.inference_mode``): the same weights folded into fused per-frame constants.
Generation and the paper's reconstruction are functions over a flow in ``core/generation.py``.
See ``docs/model.md``.
"""

from __future__ import annotations

import math
from typing import Sequence

import torch
from torch import nn

from graph_motion_glow_ros.core.conditioning import (
    FlowState,
    FrameInputs,
    HistoryEncoder,
    condition_size,
    coupling_network,
    frame_condition,
    history_encoder,
)
from graph_motion_glow_ros.core.fast_sampler import FastSampler, fast_mode
from graph_motion_glow_ros.core.flow import FlowStep, frames_to_poses, poses_to_frames
from graph_motion_glow_ros.core.model_config import VARIANTS, ModelConfig, parse_graph_scales

__all__ = [
    "VARIANTS",
    "FlowState",
    "FrameInputs",
    "ModelConfig",
    "MotionFlow",
    "parse_graph_scales",
    "standard_normal_log_prob",
]

LOG_2PI = math.log(2.0 * math.pi)


def standard_normal_log_prob(z: torch.Tensor, event_dims: int = 2) -> torch.Tensor:
    """log N(z; 0, I) in nats, summed over the last ``event_dims`` dimensions (a pose: 2)."""
    return -0.5 * (z.pow(2) + LOG_2PI).sum(dim=tuple(range(-event_dims, 0)))


class MotionFlow(nn.Module):
    """STMG / SMG / MG normalizing flow over single frames with explicit recurrent state.

    Args:
        config: architecture.
        parents: skeleton parents in model joint order (-1 for the root).
        centre: graph centre joint for the spatial-configuration partition.
    """

    def __init__(self, config: ModelConfig, parents: Sequence[int], centre: int) -> None:
        super().__init__()
        if len(parents) != config.num_joints:
            raise ValueError(
                f"model config has {config.num_joints} joints but the skeleton has {len(parents)}"
            )
        self.config = config
        graph = config.uses_graph
        self.channels, self.columns = (
            (3, config.num_joints) if graph else (3 * config.num_joints, 1)
        )
        self.encoder: HistoryEncoder | None = (
            history_encoder(config, parents, centre) if graph else None
        )
        self.steps = nn.ModuleList(
            FlowStep(
                self.channels,
                self.columns,
                coupling_network(config, parents, centre, index, self.channels, self.columns),
                self.channels // 2,
            )
            for index in range(config.num_steps)
        )
        self.cond_size = condition_size(config)
        self._fast: tuple[tuple, FastSampler] | None = None  # (parameter key, sampler)
        self._keyed_modules = [m for m in self.modules() if m._parameters]  # key the sampler

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def initial_state(
        self, batch_size: int, device: torch.device | str | None = None
    ) -> FlowState:
        """Zero LSTM state for ``batch_size`` sequences."""
        reference = next(self.parameters())
        config = self.config
        shape = (config.num_steps, config.lstm_layers, batch_size, config.lstm_hidden)
        device = reference.device if device is None else device
        zeros = torch.zeros(shape, dtype=reference.dtype, device=device)
        return FlowState(zeros, zeros.clone())

    def condition(
        self,
        history: torch.Tensor,
        history_mask: torch.Tensor | None,
        controls: torch.Tensor,
        current: torch.Tensor | None = None,
        current_mask: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """The per-frame condition shared by every flow step (eager; see :class:`FrameInputs`).

        history (N, Th, V, 3); history_mask (N, Th, V) or None (all observed); controls
        (N, Th + 1, 3) for frames t - Th .. t; current (N, V, 3) and current_mask (N, V), used only
        with ``condition_on_current`` (None: nothing of the current frame observed)
        -> (N, cond_size).
        """
        inputs = FrameInputs(history, history_mask, controls, current, current_mask)
        return frame_condition(self.config, self.encoder, inputs)

    def _flow_forward(
        self, x: torch.Tensor, cond: torch.Tensor, state: FlowState, per_column: bool = False
    ) -> tuple[torch.Tensor, torch.Tensor, FlowState]:
        """x (B, T, F), cond (B, T, D) -> (z (B, T, F), log-determinant (B, T) or per column
        (B, T, V), state)."""
        shape = (*x.shape[:-1], self.columns) if per_column else x.shape[:-1]
        logdet = torch.zeros(shape, dtype=x.dtype, device=x.device)
        new_states = []
        for index, step in enumerate(self.steps):
            x, step_logdet, step_state = step(x, cond, state.step(index), per_column)
            logdet = logdet + step_logdet
            new_states.append(step_state)
        return x, logdet, FlowState.stack(new_states)

    def _flow_inverse(
        self, z: torch.Tensor, cond: torch.Tensor, state: FlowState
    ) -> tuple[torch.Tensor, FlowState]:
        """z (B, T, F), cond (B, T, D) -> (x (B, T, F), state)."""
        new_states = [state.step(index) for index in range(len(self.steps))]
        for index in reversed(range(len(self.steps))):
            z, _, new_states[index] = self.steps[index].inverse(z, cond, new_states[index])
        return z, FlowState.stack(new_states)

    def log_prob(
        self,
        poses: torch.Tensor,
        controls: torch.Tensor,
        mask: torch.Tensor | None = None,
        state: FlowState | None = None,
        current_mask: torch.Tensor | None = None,
        current_poses: torch.Tensor | None = None,
        per_joint: bool = False,
    ) -> tuple[torch.Tensor, FlowState]:
        """Teacher-forced log-likelihood of every frame after the first ``history_len``.

        poses (B, T, V, 3), controls (B, T, 3), mask (B, T, V) masks the history frames,
        current_mask (B, T, V) says which joints of each target frame the condition sees
        (``condition_on_current`` only), current_poses (B, T, V, 3) the values it sees there
        (default ``poses``; training passes the clean poses when the targets carry
        dequantisation noise) -> (logp (B, T - Th) in nats per frame, state after the last frame).
        ``per_joint`` (graph variants): logp (B, T - Th, V), each frame's split into the exact
        per-joint terms of its change of variables (they sum to the frame's log-likelihood).
        All frames are conditioned at once and every coupling LSTM runs over the whole sequence.
        """
        if per_joint and not self.config.uses_graph:
            raise ValueError("per-joint log-likelihoods need a graph variant (stmg or smg)")
        th = self.config.history_len
        batch, length = poses.shape[:2]
        targets = length - th
        if targets < 1:
            raise ValueError(f"log_prob needs more than history_len={th} frames, got {length}")

        def windows(values: torch.Tensor, size: int) -> torch.Tensor:  # (B, T', size, ...) flat
            return values.unfold(1, size, 1)[:, :targets].movedim(-1, 2).flatten(0, 1)

        current = current_flags = None
        if self.config.condition_on_current and current_mask is not None:
            seen = poses if current_poses is None else current_poses
            current, current_flags = seen[:, th:].flatten(0, 1), current_mask[:, th:].flatten(0, 1)
        inputs = FrameInputs(
            windows(poses, th),
            None if mask is None else windows(mask, th),
            windows(controls, th + 1),
            current,
            current_flags,
        )
        cond = frame_condition(self.config, self.encoder, inputs).unflatten(0, (batch, targets))
        state = self.initial_state(batch) if state is None else state
        frames = poses_to_frames(poses[:, th:], self.config.uses_graph)
        z, logdet, state = self._flow_forward(frames, cond, state, per_joint)
        if per_joint:
            by_joint = z.unflatten(-1, (self.channels, self.columns)).transpose(-1, -2)
            prior = standard_normal_log_prob(by_joint, event_dims=1)  # (B, T', V)
            return prior + logdet, state
        return standard_normal_log_prob(z, event_dims=1) + logdet, state

    def fast_sampler(self) -> FastSampler:
        """The cached :class:`FastSampler`, rebuilt when a parameter changed (step, load, move)."""
        key = tuple(
            (p.data_ptr(), p._version)
            for m in self._keyed_modules
            for p in m._parameters.values()
            if p is not None
        )
        if self._fast is None or self._fast[0] != key:
            self._fast = (key, FastSampler(self.config, self.encoder, self.steps))
        return self._fast[1]

    def _latent(
        self,
        batch: int,
        temperature: float,
        generator: torch.Generator | None,
        reference: torch.Tensor,
    ) -> torch.Tensor:
        shape = (batch, self.config.num_joints, 3)
        device = reference.device if generator is None else generator.device
        z = torch.randn(shape, generator=generator, device=device, dtype=reference.dtype)
        return z.to(reference.device) * temperature

    def sample_step(
        self,
        history: torch.Tensor,
        history_mask: torch.Tensor | None,
        controls: torch.Tensor,
        state: FlowState | None = None,
        temperature: float = 1.0,
        current: torch.Tensor | None = None,
        current_mask: torch.Tensor | None = None,
        generator: torch.Generator | None = None,
        z: torch.Tensor | None = None,
        *,
        fast: bool = True,
    ) -> tuple[torch.Tensor, FlowState]:
        """One frame: history (B, Th, V, 3), controls (B, Th + 1, 3) -> (pose (B, V, 3), state).

        The latent is ``z ~ N(0, temperature^2 I)`` drawn with ``generator``, or ``z (B, V, 3)`` as
        given (then ``temperature`` is not applied). ``fast`` runs the :class:`FastSampler` under
        inference mode; the other inputs as in :meth:`condition`.
        """
        inputs = FrameInputs(history, history_mask, controls, current, current_mask)
        with fast_mode(fast):
            if state is None:
                state = self.initial_state(inputs.batch_size, history.device)
            if z is None:
                z = self._latent(inputs.batch_size, temperature, generator, history)
            if fast:
                return self.fast_sampler().sample(inputs, state, z)
            cond = frame_condition(self.config, self.encoder, inputs)
            x, state = self._flow_inverse(
                poses_to_frames(z, self.config.uses_graph)[:, None], cond[:, None], state
            )
            return frames_to_poses(x[:, 0], self.config.uses_graph, self.config.num_joints), state

    def encode_step(
        self,
        pose: torch.Tensor,
        history: torch.Tensor,
        history_mask: torch.Tensor | None,
        controls: torch.Tensor,
        state: FlowState | None = None,
        current: torch.Tensor | None = None,
        current_mask: torch.Tensor | None = None,
        *,
        fast: bool = True,
    ) -> tuple[torch.Tensor, torch.Tensor, FlowState]:
        """The forward direction for a known frame: pose (B, V, 3) -> (z, log-det (B,), state).

        Advances the state exactly as sampling ``pose`` would, so it warms the state on known
        frames; ``standard_normal_log_prob(z) + logdet`` is the frame's log-likelihood.
        """
        inputs = FrameInputs(history, history_mask, controls, current, current_mask)
        with fast_mode(fast):
            if state is None:
                state = self.initial_state(inputs.batch_size, history.device)
            if fast:
                return self.fast_sampler().encode(pose, inputs, state)
            cond = frame_condition(self.config, self.encoder, inputs)
            frames = poses_to_frames(pose, self.config.uses_graph)[:, None]
            z, logdet, state = self._flow_forward(frames, cond[:, None], state)
            z = frames_to_poses(z[:, 0], self.config.uses_graph, self.config.num_joints)
            return z, logdet[:, 0], state
