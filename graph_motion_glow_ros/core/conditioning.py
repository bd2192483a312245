"""What conditions a frame: ST-GCN history encoder, S-GCN + LSTM coupling networks, the state.

Per frame the flow is conditioned on the ``history_len`` previous poses (missing markers zeroed,
i.e. set to the standardised mean), the controls of those frames and the current one, optionally
the observed part of the current frame (``condition_on_current``), and the recurrent state of every
coupling LSTM (:class:`FlowState`, explicit: no module stores it).

- STMG/SMG: one ST-GCN :class:`HistoryEncoder` (spatial graph conv + causal temporal conv +
  residual, no norm layer) computes the history features once per frame for every step; each
  coupling's :class:`RecurrentCouplingNetwork` runs an S-GCN (:class:`SpatialFeatures`) over its
  conditioning channel and an LSTM over ``[S-GCN features, condition]``.
- MG: no graphs; the condition holds the flattened history, the LSTM sees ``[x_b1, condition]``.

Shapes and the meaning of every part: ``docs/model.md`` §3.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from graph_motion_glow_ros.core.flow import LSTMState
from graph_motion_glow_ros.core.graph import GraphConv, partition_adjacency
from graph_motion_glow_ros.core.model_config import ModelConfig


@dataclass(frozen=True)
class FlowState:
    """Recurrent state of every coupling LSTM: ``h``, ``c`` of shape ``(steps, layers, B, H)``."""

    h: torch.Tensor
    c: torch.Tensor

    @property
    def batch_size(self) -> int:
        return self.h.shape[2]

    def step(self, index: int) -> LSTMState:
        """The ``(h, c)`` of flow step ``index``, each ``(layers, B, H)``."""
        return self.h[index], self.c[index]

    def repeat_interleave(self, repeats: int) -> FlowState:
        """Each batch entry repeated ``repeats`` times in a row (e.g. K futures per person)."""
        return FlowState(
            self.h.repeat_interleave(repeats, dim=2), self.c.repeat_interleave(repeats, dim=2)
        )

    def select(self, index: torch.Tensor | slice | int) -> FlowState:
        """The state of some batch entries (index tensor, slice, or an int kept as batch 1)."""
        if isinstance(index, int):
            index = slice(index, index + 1)
        return FlowState(self.h[:, :, index], self.c[:, :, index])

    def detach(self) -> FlowState:
        return FlowState(self.h.detach(), self.c.detach())

    @staticmethod
    def stack(states: Sequence[LSTMState]) -> FlowState:
        """Per step ``(h, c)`` of ``(layers, B, H)`` tensors -> one state."""
        return FlowState(torch.stack([h for h, _ in states]), torch.stack([c for _, c in states]))


@dataclass(frozen=True)
class FrameInputs:
    """What one frame of a batch is conditioned on (standardised, time-major).

    history (B, Th, V, 3); history_mask (B, Th, V) bool, True = observed, or None (all observed);
    controls (B, Th + 1, 3) for frames t - Th .. t; current (B, V, 3) and current_mask (B, V): the
    observed part of the current frame, used only with ``condition_on_current`` (None: nothing).
    """

    history: torch.Tensor
    history_mask: torch.Tensor | None
    controls: torch.Tensor
    current: torch.Tensor | None = None
    current_mask: torch.Tensor | None = None

    @property
    def batch_size(self) -> int:
        return self.history.shape[0]

    @property
    def nothing_observed(self) -> bool:
        """True when nothing of the current frame is observed (a future frame)."""
        return self.current is None or self.current_mask is None


class SpatialFeatures(nn.Module):
    """S-GCN of a coupling's conditioning channels ``(B, T, C1 * V) -> (B, T, V * width)``."""

    def __init__(self, adjacency: np.ndarray, in_channels: int, width: int) -> None:
        super().__init__()
        self.in_channels = in_channels
        self.conv = GraphConv(adjacency, in_channels, width)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x (B, T, C1 * V) channel-major -> (B, T, V * width) joint-major."""
        joints = self.conv.num_joints
        joints_last = x.unflatten(-1, (self.in_channels, joints)).transpose(
            -1, -2
        )  # (B, T, V, C1)
        return F.relu(self.conv(joints_last.flatten(0, 1)).flatten(1).unflatten(0, x.shape[:2]))


class RecurrentCouplingNetwork(nn.Module):
    """``[features(x_b1), cond] -> LSTM -> zero-initialised linear -> [shift, raw scale]``.

    ``features`` is an S-GCN (graph variants) or ``None`` (MG: ``x_b1`` as is).
    """

    def __init__(
        self,
        features: SpatialFeatures | None,
        feature_size: int,
        cond_size: int,
        hidden: int,
        layers: int,
        out_size: int,
    ) -> None:
        super().__init__()
        self.features = features
        self.feature_size = feature_size
        self.lstm = nn.LSTM(feature_size + cond_size, hidden, layers, batch_first=True)
        self.output = nn.Linear(hidden, 2 * out_size)
        nn.init.zeros_(self.output.weight)
        nn.init.zeros_(self.output.bias)

    def forward(
        self, x_cond: torch.Tensor, cond: torch.Tensor, state: LSTMState
    ) -> tuple[torch.Tensor, LSTMState]:
        """x_cond (B, T, S1), cond (B, T, D), state (h, c) each (layers, B, H)
        -> (raw (B, T, 2 * S2), state)."""
        features = x_cond if self.features is None else self.features(x_cond)
        out, state = self.lstm(torch.cat([features, cond], dim=-1), state)
        return self.output(out), state


class STGCNLayer(nn.Module):
    """Spatial graph conv -> ReLU -> causal temporal conv -> + residual -> ReLU. No norm layer."""

    def __init__(
        self, adjacency: np.ndarray, in_channels: int, out_channels: int, temporal_kernel: int
    ) -> None:
        super().__init__()
        self.spatial = GraphConv(adjacency, in_channels, out_channels)
        self.temporal = nn.Conv2d(out_channels, out_channels, kernel_size=(temporal_kernel, 1))
        self.residual = (
            nn.Identity() if in_channels == out_channels else nn.Linear(in_channels, out_channels)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x (N, T, V, C_in) -> (N, T, V, C_out); frame t sees input frames t - kernel + 1..t."""
        n, t = x.shape[:2]
        y = (
            F.relu(self.spatial(x.flatten(0, 1))).unflatten(0, (n, t)).permute(0, 3, 1, 2)
        )  # N C T V
        y = self.temporal(F.pad(y, (0, 0, self.temporal.kernel_size[0] - 1, 0))).permute(
            0, 2, 3, 1
        )
        return F.relu(y + self.residual(x))


class HistoryEncoder(nn.Module):
    """ST-GCN over the history frames ``(N, T_in, V, C_in) -> (N, features)`` (flatten, linear)."""

    def __init__(
        self,
        adjacency: np.ndarray,
        in_channels: int,
        hidden: int,
        layers: int,
        temporal_kernel: int,
        frames: int,
        features: int,
    ) -> None:
        super().__init__()
        widths = [in_channels] + [hidden] * layers
        self.frames = frames
        self.layers = nn.ModuleList(
            STGCNLayer(adjacency, widths[i], widths[i + 1], temporal_kernel) for i in range(layers)
        )
        self.project = nn.Linear(frames * adjacency.shape[1] * hidden, features)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x (N, T_in, V, C_in) -> (N, features)."""
        for layer in self.layers:
            x = layer(x)
        return self.project(x.flatten(1))


def history_encoder(config: ModelConfig, parents: Sequence[int], centre: int) -> HistoryEncoder:
    """The ST-GCN history encoder of a graph variant (input: xyz, then the mask channel if any)."""
    return HistoryEncoder(
        partition_adjacency(
            parents, centre, config.history_graph_scale, config.graph_normalisation
        ),
        3 + int(config.mask_aware or config.condition_on_current),
        config.history_hidden,
        config.history_layers,
        config.temporal_kernel,
        config.history_len + int(config.condition_on_current),
        config.history_features,
    )


def condition_size(config: ModelConfig) -> int:
    """Length of the per-frame condition vector that every coupling LSTM receives."""
    joints = config.num_joints
    controls = 3 * (config.history_len + 1)
    current = 4 * joints if config.condition_on_current else 0
    if config.uses_graph:
        return config.history_features + controls + current
    history_mask = config.history_len * joints if config.mask_aware else 0
    return config.history_len * 3 * joints + history_mask + controls + current


def coupling_network(
    config: ModelConfig,
    parents: Sequence[int],
    centre: int,
    step: int,
    channels: int,
    columns: int,
) -> RecurrentCouplingNetwork:
    """The coupling network of flow step ``step`` on frames of ``channels`` over ``columns``."""
    conditioning_channels = channels // 2
    features, feature_size = None, conditioning_channels * columns
    if config.uses_graph:
        scale = config.graph_scales[step]
        adjacency = partition_adjacency(parents, centre, scale, config.graph_normalisation)
        features = SpatialFeatures(adjacency, conditioning_channels, config.gcn_hidden)
        feature_size = config.num_joints * config.gcn_hidden
    return RecurrentCouplingNetwork(
        features,
        feature_size,
        condition_size(config),
        config.lstm_hidden,
        config.lstm_layers,
        (channels - conditioning_channels) * columns,
    )


def _check_shapes(config: ModelConfig, inputs: FrameInputs) -> None:
    frames, joints = inputs.history.shape[1:3]
    if frames != config.history_len or joints != config.num_joints:
        raise ValueError(
            f"history must be (N, {config.history_len}, {config.num_joints}, 3), "
            f"got {tuple(inputs.history.shape)}"
        )
    if inputs.controls.shape[1:] != (config.history_len + 1, 3):
        raise ValueError(
            f"controls must be (N, {config.history_len + 1}, 3), "
            f"got {tuple(inputs.controls.shape)}"
        )


def _observed_current(inputs: FrameInputs) -> tuple[torch.Tensor, torch.Tensor]:
    """The current frame with unobserved joints zeroed (N, V, 3) and its mask as floats (N, V)."""
    history = inputs.history
    current, current_mask = inputs.current, inputs.current_mask
    if current is None or current_mask is None:
        current = torch.zeros_like(history[:, 0])
        current_mask = torch.zeros(
            history.shape[:1] + history.shape[2:3], dtype=torch.bool, device=history.device
        )
    masked = torch.where(current_mask[..., None], current, torch.zeros_like(current))
    return masked, current_mask.to(history.dtype)


def frame_condition(
    config: ModelConfig,
    encoder: Callable[[torch.Tensor], torch.Tensor] | None,
    inputs: FrameInputs,
    drop_unobserved_current: bool = False,
) -> torch.Tensor:
    """The per-frame condition shared by every flow step: ``(N, condition_size)``.

    ``encoder`` maps the encoder input ``(N, T_in, V, C_in)`` to ``(N, history_features)`` (graph
    variants; None for MG). With ``drop_unobserved_current`` a frame of which nothing is observed
    leaves the all-zero current-frame part out (it comes last), which a fused sampler exploits.
    """
    _check_shapes(config, inputs)
    history, history_mask = inputs.history, inputs.history_mask
    if history_mask is None:
        history_mask = torch.ones(history.shape[:3], dtype=torch.bool, device=history.device)
    zero = torch.zeros((), dtype=history.dtype, device=history.device)
    masked = torch.where(history_mask[..., None], history, zero)
    if config.condition_on_current:
        current_masked, current_flag = _observed_current(inputs)
    parts: list[torch.Tensor] = []
    if encoder is not None:
        frames_in = masked
        if config.mask_aware or config.condition_on_current:
            flag = (
                history_mask.to(history.dtype)
                if config.mask_aware
                else torch.ones_like(masked[..., 0])
            )
            frames_in = torch.cat([masked, flag[..., None]], dim=-1)
        if config.condition_on_current:
            current_in = torch.cat([current_masked, current_flag[..., None]], dim=-1)
            frames_in = torch.cat([frames_in, current_in[:, None]], dim=1)
        parts.append(encoder(frames_in))
    else:
        parts.append(masked.flatten(1))
        if config.mask_aware:
            parts.append(history_mask.flatten(1).to(history.dtype))
    parts.append(inputs.controls.flatten(1))
    if config.condition_on_current and not (drop_unobserved_current and inputs.nothing_observed):
        parts += [current_masked.flatten(1), current_flag]
    return torch.cat(parts, dim=-1)
