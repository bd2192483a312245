"""MotionFlow: one parameterised autoregressive normalizing flow for STMG, SMG and MG (DESIGN §4).

Data outside the model is time-major and standardised: poses ``(B, T, V, 3)``, controls
``(B, T, 3)``, masks ``(B, T, V)`` bool with True = observed. Per frame the flow maps a pose to a
latent of the same shape conditioned on the ``history_len`` previous poses (missing markers zeroed,
i.e. set to the standardised mean), the controls of those frames and the current one, optionally the
observed part of the current frame, and the recurrent state of every coupling LSTM.

- STMG: frames ``(C=3, V)``; each coupling runs an S-GCN over its conditioning channel, and one
  ST-GCN history encoder (spatial graph conv + causal temporal conv + residual, no BatchNorm) feeds
  every step; the coupling LSTM sees ``[S-GCN features, history features, controls]``.
- SMG: STMG with temporal kernel 1 (no temporal convolution).
- MG (MoGlow): frames ``(C=63, 1)``; no graphs; the coupling LSTM sees ``[x_b1, history, controls]``.

The recurrent state is explicit (:class:`FlowState`); no module stores it. Sampling and encoding run
either eagerly on the modules (``fast=False``) or through a cached :class:`InferencePlan`
(``fast=True``, under ``torch.inference_mode``): the same modules and weights, with ActNorm and the
1x1 convolution (and its inverse) folded into one dense map, the couplings' graph convolutions folded
into dense matmuls and the encoder's kept factorised (channel map, then graph aggregation), the
futures' condition without the all-zero current-frame part, the recurrent and condition terms of
every LSTM gate computed for all steps in one batched matmul per frame, and LSTM cells stepped with
fused gates. Plan weights are stored pre-transposed for ``addmm`` (``flow.affine``).
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass, field
from typing import Any, Iterator, Sequence

import torch
from torch import nn
from torch.nn import functional as F

from graph_motion_glow_ros.core.flow import FlowStep, LSTMState, StepPlan, affine, affine_weights
from graph_motion_glow_ros.core.graph import GraphConv, partition_adjacency
from graph_motion_glow_ros.core.model_config import VARIANTS, ModelConfig, parse_graph_scales

__all__ = ["VARIANTS", "FlowState", "ModelConfig", "MotionFlow", "parse_graph_scales", "standard_normal_log_prob"]

LOG_2PI = math.log(2.0 * math.pi)


@dataclass(frozen=True)
class FlowState:
    """Recurrent state of every coupling LSTM: ``h``, ``c`` of shape ``(num_steps, lstm_layers, B, H)``."""

    h: torch.Tensor
    c: torch.Tensor

    @property
    def batch_size(self) -> int:
        return self.h.shape[2]

    def step(self, index: int) -> LSTMState:
        return self.h[index], self.c[index]

    def repeat_interleave(self, repeats: int) -> "FlowState":
        """Each batch entry repeated ``repeats`` times in a row (e.g. K futures per person)."""
        return FlowState(self.h.repeat_interleave(repeats, dim=2), self.c.repeat_interleave(repeats, dim=2))

    def select(self, index: torch.Tensor | slice | int) -> "FlowState":
        """The state of some batch entries (an index tensor, a slice, or one int kept as batch 1)."""
        if isinstance(index, int):
            index = slice(index, index + 1)
        return FlowState(self.h[:, :, index], self.c[:, :, index])

    def detach(self) -> "FlowState":
        return FlowState(self.h.detach(), self.c.detach())

    def per_layer(self) -> list[LSTMState]:
        """Per step ``(h, c)`` as tuples of per-layer ``(B, H)`` views (the inference plan's layout)."""
        steps, layers = self.h.shape[:2]
        hs, cs = self.h.flatten(0, 1).unbind(0), self.c.flatten(0, 1).unbind(0)
        return [(hs[k * layers: (k + 1) * layers], cs[k * layers: (k + 1) * layers]) for k in range(steps)]

    @staticmethod
    def stack(states: Sequence[LSTMState]) -> "FlowState":
        """Per step states, either ``(layers, B, H)`` tensors or per-layer tuples, stacked in one go."""
        if isinstance(states[0][0], torch.Tensor):
            return FlowState(torch.stack([h for h, _ in states]), torch.stack([c for _, c in states]))
        shape = (len(states), len(states[0][0]))
        h = torch.stack([layer for hs, _ in states for layer in hs]).unflatten(0, shape)
        return FlowState(h, torch.stack([layer for _, cs in states for layer in cs]).unflatten(0, shape))


class SpatialFeatures(nn.Module):
    """S-GCN of a coupling's conditioning channels: flat ``(B, T, C1 * V)`` -> ``(B, T, V * width)``, ReLU."""

    def __init__(self, adjacency: Any, in_channels: int, width: int) -> None:
        super().__init__()
        self.in_channels = in_channels
        self.conv = GraphConv(adjacency, in_channels, width)

    def forward(self, x: torch.Tensor, dense: tuple[torch.Tensor, torch.Tensor] | None = None) -> torch.Tensor:
        if dense is not None:
            return affine(x, *dense).relu_()
        joints_last = x.unflatten(-1, (self.in_channels, self.conv.num_joints)).transpose(-1, -2)  # (B, T, V, C1)
        return F.relu(self.conv(joints_last.flatten(0, 1)).flatten(1).unflatten(0, x.shape[:2]))

    @torch.no_grad()
    def dense(self) -> tuple[torch.Tensor, torch.Tensor]:
        """:func:`affine` weight ``(C1 * V, V * width)`` (channel-major input) and bias."""
        weight, bias = self.conv.dense()  # rows in joint-major (v, c) order
        joints = self.conv.num_joints
        weight = weight.unflatten(0, (joints, self.in_channels)).transpose(0, 1).flatten(0, 1)
        return weight.contiguous(), bias


def fused_lstm_cell(
    x: torch.Tensor, c: torch.Tensor, weight: torch.Tensor, gate_input: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """One LSTM cell (gate order i, f, g, o) whose recurrent part is precomputed.

    x (B, In), c (B, H), weight (In, 4H), gate_input (B, 4H) = biases + W_hh h + any other
    precomputed input. The cell-gate columns are pre-scaled by 2 so that one sigmoid serves all gates
    (``tanh(a) = 2 sigmoid(2a) - 1``). Returns (h, c).
    """
    gates = torch.addmm(gate_input, x, weight).sigmoid_()
    in_gate, forget_gate, cell_gate, out_gate = gates.chunk(4, dim=-1)
    c = torch.addcmul(forget_gate * c, in_gate, cell_gate, value=2.0).sub_(in_gate)  # f c + i (2 g' - 1)
    return out_gate * torch.tanh(c), c


def _fuse_gates(weight: torch.Tensor) -> torch.Tensor:
    """A PyTorch LSTM weight ``(4H, In)`` (or bias ``(4H,)``) with the cell-gate rows doubled, transposed."""
    fused = weight.clone()
    hidden = weight.shape[0] // 4
    fused[2 * hidden: 3 * hidden] *= 2.0
    return fused.T.contiguous() if fused.dim() == 2 else fused


@dataclass(frozen=True)
class NetworkPlan:
    """Inference constants of a coupling network: dense S-GCN, fused-gate LSTM input weights, output."""

    features: tuple[torch.Tensor, torch.Tensor] | None  # affine weight, bias of the dense S-GCN
    input_weights: tuple[torch.Tensor, ...]  # per layer (In, 4H); layer 0: the x_b1 features only
    output: tuple[torch.Tensor, torch.Tensor]  # affine weight (H, 2 * S2), bias


@dataclass(frozen=True)
class RecurrentWeights:
    """The parts of a coupling LSTM that do not depend on the current frame, fused-gate layout."""

    cond: torch.Tensor  # (D, 4H): the condition's part of layer 0
    hidden: torch.Tensor  # (layers, H, 4H): W_hh per layer
    bias: torch.Tensor  # (layers, 1, 4H): b_ih + b_hh per layer


class RecurrentCouplingNetwork(nn.Module):
    """Coupling network: ``[features(x_b1), cond] -> LSTM -> zero-initialised linear -> [shift, raw scale]``.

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
        self, x_cond: torch.Tensor, cond: torch.Tensor, state: LSTMState, plan: NetworkPlan | None = None
    ) -> tuple[torch.Tensor, LSTMState]:
        """x_cond (B, T, S1), cond (B, T, D), state (h, c) each (layers, B, H) -> (raw (B, T, 2 * S2), state).

        With a plan the call is one frame without a time axis: x_cond (B, S1) -> raw (B, 2 * S2);
        ``cond`` is every layer's precomputed gate input (biases, recurrent term and, for layer 0, the
        condition term), per layer ``(B, 4H)`` (``InferencePlan.gate_inputs``), and the states in and
        out are tuples of per-layer ``(B, H)`` tensors (``FlowState.per_layer``).
        """
        if plan is not None:
            return self._step_cells(x_cond, cond, state, plan)
        features = x_cond if self.features is None else self.features(x_cond)
        out, state = self.lstm(torch.cat([features, cond], dim=-1), state)
        return self.output(out), state

    def _step_cells(
        self, x_cond: torch.Tensor, gate_inputs: Sequence[torch.Tensor], state: LSTMState, plan: NetworkPlan
    ) -> tuple[torch.Tensor, LSTMState]:
        layer_input = x_cond if self.features is None else self.features(x_cond, plan.features)
        hs, cs = [], []
        for layer, weight in enumerate(plan.input_weights):
            layer_input, c = fused_lstm_cell(layer_input, state[1][layer], weight, gate_inputs[layer])
            hs.append(layer_input)
            cs.append(c)
        return affine(layer_input, *plan.output), (tuple(hs), tuple(cs))

    @torch.no_grad()
    def recurrent_weights(self) -> RecurrentWeights:
        lstm = self.lstm
        layers = range(lstm.num_layers)
        return RecurrentWeights(
            cond=_fuse_gates(lstm.weight_ih_l0[:, self.feature_size:]),
            hidden=torch.stack([_fuse_gates(getattr(lstm, f"weight_hh_l{k}")) for k in layers]),
            bias=torch.stack(
                [_fuse_gates(getattr(lstm, f"bias_ih_l{k}") + getattr(lstm, f"bias_hh_l{k}")) for k in layers]
            )[:, None],
        )

    @torch.no_grad()
    def plan(self) -> NetworkPlan:
        lstm = self.lstm
        inputs = [lstm.weight_ih_l0[:, : self.feature_size]]
        inputs += [getattr(lstm, f"weight_ih_l{k}") for k in range(1, lstm.num_layers)]
        return NetworkPlan(
            features=None if self.features is None else self.features.dense(),
            input_weights=tuple(_fuse_gates(w) for w in inputs),
            output=affine_weights(self.output),
        )


@dataclass(frozen=True)
class LayerPlan:
    """Inference constants of an ST-GCN layer, weights pre-transposed for :func:`affine`.

    The spatial convolution stays factorised: one channel map for all subsets at once, then the graph
    aggregation as one ``(V, V * K)`` matrix (a third of the multiply-adds of the dense map over joints
    and channels). The causal temporal convolution is a block-Toeplitz matrix over (frame, channel).
    """

    channels: torch.Tensor  # (C_in, K * C): per-subset features in (subset, channel) order
    aggregate: torch.Tensor  # (V, V * K): [target, source * K + subset] = A[subset, target, source]
    spatial_bias: torch.Tensor  # (C,)
    temporal: tuple[torch.Tensor, torch.Tensor]  # (T * C, T * C) pre-transposed, bias (T * C,)
    residual: tuple[torch.Tensor, torch.Tensor] | None  # (C_in, C), bias; None: identity


class STGCNLayer(nn.Module):
    """Spatial graph conv -> ReLU -> causal temporal conv over frames -> + residual -> ReLU. No norm layer."""

    def __init__(self, adjacency: Any, in_channels: int, out_channels: int, temporal_kernel: int) -> None:
        super().__init__()
        self.spatial = GraphConv(adjacency, in_channels, out_channels)
        self.temporal = nn.Conv2d(out_channels, out_channels, kernel_size=(temporal_kernel, 1))
        self.residual = nn.Identity() if in_channels == out_channels else nn.Linear(in_channels, out_channels)

    def forward(self, x: torch.Tensor, plan: LayerPlan | None = None) -> torch.Tensor:
        """x (N, T, V, C_in) -> (N, T, V, C_out); output frame t sees input frames t - kernel + 1 .. t."""
        if plan is not None:
            return self._planned(x, plan)
        n, t = x.shape[:2]
        y = F.relu(self.spatial(x.flatten(0, 1))).unflatten(0, (n, t)).permute(0, 3, 1, 2)  # (N, C, T, V)
        y = self.temporal(F.pad(y, (0, 0, self.temporal.kernel_size[0] - 1, 0))).permute(0, 2, 3, 1)
        return F.relu(y + self.residual(x))

    @staticmethod
    def _planned(x: torch.Tensor, plan: LayerPlan) -> torch.Tensor:
        n, t, v, c_in = x.shape
        c_out = plan.spatial_bias.shape[0]
        per_subset = (x.reshape(-1, c_in) @ plan.channels).view(n * t, -1, c_out)  # (N*T, V*K, C)
        y = torch.matmul(plan.aggregate, per_subset).add_(plan.spatial_bias).relu_()  # (N*T, V, C)
        y = affine(y.view(n, t, v, c_out).transpose(1, 2).reshape(n, v, t * c_out), *plan.temporal)
        y = y.view(n, v, t, c_out).transpose(1, 2)  # (N, T, V, C)
        residual = x if plan.residual is None else affine(x, *plan.residual)
        return torch.add(residual, y).relu_()

    @torch.no_grad()
    def plan(self, frames: int) -> LayerPlan:
        weight = self.spatial.weight  # (K, C_in, C)
        subsets, c_in, c_out = weight.shape
        joints = self.spatial.num_joints
        kernel = self.temporal.kernel_size[0]
        taps = self.temporal.weight[..., 0]  # (C_out, C, kernel)
        toeplitz = taps.new_zeros(frames, c_out, frames, c_out)  # [out frame, out channel, in frame, in channel]
        for out_frame in range(frames):
            for tap in range(kernel):
                in_frame = out_frame - (kernel - 1) + tap
                if in_frame >= 0:
                    toeplitz[out_frame, :, in_frame, :] = taps[:, :, tap]
        return LayerPlan(
            channels=weight.permute(1, 0, 2).reshape(c_in, subsets * c_out).contiguous(),
            aggregate=self.spatial.adjacency.permute(1, 2, 0).reshape(joints, joints * subsets).contiguous(),
            spatial_bias=self.spatial.bias,
            temporal=(toeplitz.reshape(frames * c_out, -1).T.contiguous(), self.temporal.bias.repeat(frames)),
            residual=affine_weights(self.residual) if isinstance(self.residual, nn.Linear) else None,
        )


@dataclass(frozen=True)
class EncoderPlan:
    """Inference constants of the history encoder: its layers and the projection (pre-transposed)."""

    layers: tuple[LayerPlan, ...]
    project: tuple[torch.Tensor, torch.Tensor]  # (T * V * C, features), bias


class HistoryEncoder(nn.Module):
    """ST-GCN over the history frames: ``(N, T_in, V, C_in) -> (N, features)`` (flatten, then linear)."""

    def __init__(
        self, adjacency: Any, in_channels: int, hidden: int, layers: int, temporal_kernel: int, frames: int,
        features: int,
    ) -> None:
        super().__init__()
        widths = [in_channels] + [hidden] * layers
        self.frames = frames
        self.layers = nn.ModuleList(
            STGCNLayer(adjacency, widths[i], widths[i + 1], temporal_kernel) for i in range(layers)
        )
        self.project = nn.Linear(frames * adjacency.shape[1] * hidden, features)

    def forward(self, x: torch.Tensor, plan: EncoderPlan | None = None) -> torch.Tensor:
        if plan is None:
            for layer in self.layers:
                x = layer(x)
            return self.project(x.flatten(1))
        for layer, layer_plan in zip(self.layers, plan.layers):
            x = layer(x, layer_plan)
        return affine(x.flatten(1), *plan.project)

    @torch.no_grad()
    def plan(self) -> EncoderPlan:
        return EncoderPlan(
            layers=tuple(layer.plan(self.frames) for layer in self.layers),
            project=affine_weights(self.project),
        )


@dataclass(frozen=True)
class InferencePlan:
    """Per-frame constants for fast sampling, valid while the parameters are unchanged (see ``key``)."""

    key: tuple
    steps: tuple[StepPlan, ...]
    cond_weight: torch.Tensor  # (D, K * 4H): every step's layer-0 gate weights for the condition
    hidden_weight: torch.Tensor  # (K * L, H, 4H): every step's and layer's W_hh
    hidden_bias: torch.Tensor  # (K * L, 1, 4H)
    encoder: EncoderPlan | None = field(default=None)

    @classmethod
    def build(cls, model: "MotionFlow", key: tuple) -> "InferencePlan":
        recurrent = [step.coupling.network.recurrent_weights() for step in model.steps]
        return cls(
            key=key,
            steps=tuple(step.plan() for step in model.steps),
            cond_weight=torch.cat([r.cond for r in recurrent], dim=1),
            hidden_weight=torch.cat([r.hidden for r in recurrent]),
            hidden_bias=torch.cat([r.bias for r in recurrent]),
            encoder=None if model.encoder is None else model.encoder.plan(),
        )

    def gate_inputs(self, cond: torch.Tensor, state: "FlowState") -> list[tuple[torch.Tensor, ...]]:
        """Everything of the LSTM gates known before the frame's flow runs, for all steps in a few ops.

        cond (B, D') with D' <= D (a condition whose trailing entries are zero may leave them out), state h
        (K, L, B, H) -> per step, per layer (B, 4H): biases + W_hh h, plus the condition term on layer 0.
        """
        steps, layers, batch, hidden = state.h.shape
        gates = torch.baddbmm(self.hidden_bias, state.h.reshape(steps * layers, batch, hidden), self.hidden_weight)
        gates = gates.view(steps, layers, batch, -1)
        gates[:, 0] += (cond @ self.cond_weight[: cond.shape[-1]]).view(batch, steps, -1).transpose(0, 1)
        per_layer = gates.flatten(0, 1).unbind(0)
        return [per_layer[k * layers: (k + 1) * layers] for k in range(steps)]


def standard_normal_log_prob(z: torch.Tensor, event_dims: int = 2) -> torch.Tensor:
    """log N(z; 0, I) in nats, summed over the last ``event_dims`` dimensions (a pose ``(..., V, 3)``: 2)."""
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
            raise ValueError(f"model config has {config.num_joints} joints but the skeleton has {len(parents)}")
        self.config = config
        joints = config.num_joints
        history_frames = config.history_len + int(config.condition_on_current)
        controls_size = 3 * (config.history_len + 1)
        current_size = 4 * joints if config.condition_on_current else 0
        if config.uses_graph:
            self.channels, self.columns = 3, joints
            self.encoder: HistoryEncoder | None = HistoryEncoder(
                partition_adjacency(parents, centre, config.history_graph_scale, config.graph_normalisation),
                3 + int(config.mask_aware or config.condition_on_current),
                config.history_hidden,
                config.history_layers,
                config.temporal_kernel,
                history_frames,
                config.history_features,
            )
            cond_size = config.history_features + controls_size + current_size
        else:
            self.channels, self.columns = 3 * joints, 1
            self.encoder = None
            history_mask_size = config.history_len * joints if config.mask_aware else 0
            cond_size = config.history_len * 3 * joints + history_mask_size + controls_size + current_size
        conditioning_channels = self.channels // 2
        steps = []
        for index in range(config.num_steps):
            features, feature_size = None, conditioning_channels * self.columns
            if config.uses_graph:
                scale = config.graph_scales[index]
                adjacency = partition_adjacency(parents, centre, scale, config.graph_normalisation)
                features = SpatialFeatures(adjacency, conditioning_channels, config.gcn_hidden)
                feature_size = joints * config.gcn_hidden
            network = RecurrentCouplingNetwork(
                features, feature_size, cond_size, config.lstm_hidden, config.lstm_layers,
                (self.channels - conditioning_channels) * self.columns,
            )
            steps.append(FlowStep(self.channels, self.columns, network, conditioning_channels))
        self.steps = nn.ModuleList(steps)
        self.cond_size = cond_size
        self._plan: InferencePlan | None = None
        self._plan_modules = [m for m in self.modules() if m._parameters]  # whose parameters key the plan

    # ------------------------------------------------------------------ layout helpers
    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def _to_frames(self, poses: torch.Tensor) -> torch.Tensor:
        """(..., V, 3) -> flat channel-major flow frames (..., C * columns)."""
        if self.config.uses_graph:
            return poses.transpose(-1, -2).flatten(-2)  # xyz channels over joints
        return poses.flatten(-2)  # 63 channels, joint-major (3 j + axis), one column

    def _from_frames(self, x: torch.Tensor) -> torch.Tensor:
        if self.config.uses_graph:
            return x.unflatten(-1, (3, self.config.num_joints)).transpose(-1, -2)
        return x.unflatten(-1, (self.config.num_joints, 3))

    def initial_state(self, batch_size: int, device: torch.device | str | None = None) -> FlowState:
        """Zero LSTM state for ``batch_size`` sequences."""
        reference = next(self.parameters())
        shape = (self.config.num_steps, self.config.lstm_layers, batch_size, self.config.lstm_hidden)
        zeros = torch.zeros(shape, dtype=reference.dtype, device=reference.device if device is None else device)
        return FlowState(zeros, zeros.clone())

    # ------------------------------------------------------------------ condition
    def condition(
        self,
        history: torch.Tensor,
        history_mask: torch.Tensor | None,
        controls: torch.Tensor,
        current: torch.Tensor | None = None,
        current_mask: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """The per-frame condition shared by every flow step.

        history (N, Th, V, 3); history_mask (N, Th, V) or None (all observed); controls (N, Th + 1, 3)
        for frames t - Th .. t; current (N, V, 3) and current_mask (N, V), used only with
        ``condition_on_current`` (None: nothing of the current frame observed) -> (N, cond_size).
        """
        return self._condition(history, history_mask, controls, current, current_mask, None)

    def _condition(
        self,
        history: torch.Tensor,
        history_mask: torch.Tensor | None,
        controls: torch.Tensor,
        current: torch.Tensor | None,
        current_mask: torch.Tensor | None,
        plan: InferencePlan | None,
    ) -> torch.Tensor:
        config = self.config
        n, frames, joints = history.shape[:3]
        if frames != config.history_len or joints != config.num_joints:
            raise ValueError(
                f"history must be (N, {config.history_len}, {config.num_joints}, 3), got {tuple(history.shape)}"
            )
        if controls.shape[1:] != (config.history_len + 1, 3):
            raise ValueError(f"controls must be (N, {config.history_len + 1}, 3), got {tuple(controls.shape)}")
        if history_mask is None:
            history_mask = torch.ones(history.shape[:3], dtype=torch.bool, device=history.device)
        masked = torch.where(history_mask[..., None], history, torch.zeros((), dtype=history.dtype, device=history.device))
        parts: list[torch.Tensor] = []
        # On a plan, a frame with nothing observed leaves the current-frame part of the condition out (it
        # is zero, and it comes last): the gate products then skip those rows (InferencePlan.gate_inputs).
        nothing_observed = current is None or current_mask is None
        if config.condition_on_current:
            if nothing_observed:
                current = torch.zeros_like(history[:, 0])
                current_mask = torch.zeros((n, joints), dtype=torch.bool, device=history.device)
            current_masked = torch.where(current_mask[..., None], current, torch.zeros_like(current))
            current_flag = current_mask.to(history.dtype)
        if self.encoder is not None:
            frames_in = masked
            if config.mask_aware or config.condition_on_current:
                flag = history_mask.to(history.dtype) if config.mask_aware else torch.ones_like(masked[..., 0])
                frames_in = torch.cat([masked, flag[..., None]], dim=-1)
            if config.condition_on_current:
                current_in = torch.cat([current_masked, current_flag[..., None]], dim=-1)
                frames_in = torch.cat([frames_in, current_in[:, None]], dim=1)
            parts.append(self.encoder(frames_in, None if plan is None else plan.encoder))
        else:
            parts.append(masked.flatten(1))
            if config.mask_aware:
                parts.append(history_mask.flatten(1).to(history.dtype))
        parts.append(controls.flatten(1))
        if config.condition_on_current and not (plan is not None and nothing_observed):
            parts += [current_masked.flatten(1), current_flag]
        return torch.cat(parts, dim=-1)

    # ------------------------------------------------------------------ flow passes
    def _flow_forward(
        self, x: torch.Tensor, cond: torch.Tensor, state: FlowState, plan: InferencePlan | None
    ) -> tuple[torch.Tensor, torch.Tensor, FlowState]:
        """x (B, T, F), cond (B, T, D) -> (z, log-determinant (B, T), state); with a plan one frame
        without the time axis: x (B, F), cond (B, D) -> log-determinant (B,)."""
        conds, states = self._per_step(cond, state, plan)
        logdet = torch.zeros(x.shape[:-1], dtype=x.dtype, device=x.device)
        new_states = []
        for index, step in enumerate(self.steps):
            x, step_logdet, step_state = step(x, conds[index], states[index], None if plan is None else plan.steps[index])
            logdet = logdet + step_logdet
            new_states.append(step_state)
        return x, logdet, FlowState.stack(new_states)

    def _flow_inverse(
        self, z: torch.Tensor, cond: torch.Tensor, state: FlowState, plan: InferencePlan | None
    ) -> tuple[torch.Tensor, FlowState]:
        conds, states = self._per_step(cond, state, plan)
        new_states = list(states)
        for index in reversed(range(len(self.steps))):
            z, new_states[index] = self.steps[index].inverse(
                z, conds[index], states[index], None if plan is None else plan.steps[index]
            )
        return z, FlowState.stack(new_states)

    def _per_step(
        self, cond: torch.Tensor, state: FlowState, plan: InferencePlan | None
    ) -> tuple[Sequence[Any], list[LSTMState]]:
        """What each step's coupling network receives: the condition and the state of its LSTM."""
        if plan is None:
            return [cond] * len(self.steps), [state.step(index) for index in range(len(self.steps))]
        return plan.gate_inputs(cond, state), state.per_layer()

    # ------------------------------------------------------------------ training
    def log_prob(
        self,
        poses: torch.Tensor,
        controls: torch.Tensor,
        mask: torch.Tensor | None = None,
        state: FlowState | None = None,
        current_mask: torch.Tensor | None = None,
        current_poses: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, FlowState]:
        """Teacher-forced log-likelihood of every frame after the first ``history_len``.

        poses (B, T, V, 3), controls (B, T, 3), mask (B, T, V) masks the history frames,
        current_mask (B, T, V) says which joints of each target frame the condition sees
        (``condition_on_current`` only), current_poses (B, T, V, 3) the values it sees there (default
        ``poses``; training passes the clean poses when the targets carry dequantisation noise)
        -> (logp (B, T - Th) in nats per frame, state after the last frame).
        All frames are conditioned at once and every coupling LSTM runs over the whole sequence.
        """
        th = self.config.history_len
        batch, length = poses.shape[:2]
        targets = length - th
        if targets < 1:
            raise ValueError(f"log_prob needs more than history_len={th} frames, got {length}")
        history = poses.unfold(1, th, 1)[:, :targets].movedim(-1, 2)  # (B, T', Th, V, 3)
        windows = controls.unfold(1, th + 1, 1).movedim(-1, 2)  # (B, T', Th + 1, 3)
        history_mask = None if mask is None else mask.unfold(1, th, 1)[:, :targets].movedim(-1, 2)
        current = current_flags = None
        if self.config.condition_on_current and current_mask is not None:
            seen = poses if current_poses is None else current_poses
            current, current_flags = seen[:, th:].flatten(0, 1), current_mask[:, th:].flatten(0, 1)
        cond = self.condition(
            history.flatten(0, 1),
            None if history_mask is None else history_mask.flatten(0, 1),
            windows.flatten(0, 1),
            current,
            current_flags,
        ).unflatten(0, (batch, targets))
        state = self.initial_state(batch) if state is None else state
        z, logdet, state = self._flow_forward(self._to_frames(poses[:, th:]), cond, state, None)
        return standard_normal_log_prob(z, event_dims=1) + logdet, state

    # ------------------------------------------------------------------ inference
    def inference_plan(self) -> InferencePlan:
        """The cached inference plan, rebuilt when any parameter changed (optimiser step, load, move)."""
        key = tuple(
            (p.data_ptr(), p._version) for m in self._plan_modules for p in m._parameters.values() if p is not None
        )
        if self._plan is None or self._plan.key != key:
            with torch.no_grad():
                self._plan = InferencePlan.build(self, key)
        return self._plan

    @contextlib.contextmanager
    def _mode(self, fast: bool) -> Iterator[InferencePlan | None]:
        if not fast:
            yield None
            return
        with torch.inference_mode():
            yield self.inference_plan()

    def _latent(
        self, batch: int, temperature: float, generator: torch.Generator | None, reference: torch.Tensor
    ) -> torch.Tensor:
        shape = (batch, self.config.num_joints, 3)
        device = reference.device if generator is None else generator.device
        z = torch.randn(shape, generator=generator, device=device, dtype=reference.dtype)
        return z.to(reference.device) * temperature

    def _sample(
        self, history, history_mask, controls, state, temperature, current, current_mask, generator, z, plan
    ) -> tuple[torch.Tensor, FlowState]:
        state = self.initial_state(history.shape[0], history.device) if state is None else state
        cond = self._condition(history, history_mask, controls, current, current_mask, plan)
        if z is None:
            z = self._latent(history.shape[0], temperature, generator, history)
        if plan is not None:  # the plan takes one frame without a time axis
            x, state = self._flow_inverse(self._to_frames(z), cond, state, plan)
            return self._from_frames(x), state
        x, state = self._flow_inverse(self._to_frames(z)[:, None], cond[:, None], state, plan)
        return self._from_frames(x[:, 0]), state

    def _encode(
        self, pose, history, history_mask, controls, state, current, current_mask, plan
    ) -> tuple[torch.Tensor, torch.Tensor, FlowState]:
        state = self.initial_state(history.shape[0], history.device) if state is None else state
        cond = self._condition(history, history_mask, controls, current, current_mask, plan)
        if plan is not None:  # the plan takes one frame without a time axis
            z, logdet, state = self._flow_forward(self._to_frames(pose), cond, state, plan)
            return self._from_frames(z), logdet, state
        z, logdet, state = self._flow_forward(self._to_frames(pose)[:, None], cond[:, None], state, plan)
        return self._from_frames(z[:, 0]), logdet[:, 0], state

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
        """Sample one frame: history (B, Th, V, 3), controls (B, Th + 1, 3) -> (pose (B, V, 3), state).

        The latent is ``z ~ N(0, temperature^2 I)`` drawn with ``generator``, or ``z (B, V, 3)`` as given
        (then ``temperature`` is not applied). ``fast`` runs the inference plan under inference mode.
        """
        with self._mode(fast) as plan:
            return self._sample(
                history, history_mask, controls, state, temperature, current, current_mask, generator, z, plan
            )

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
        """Forward direction for one known frame: pose (B, V, 3) -> (z (B, V, 3), log-determinant (B,), state).

        Advances the state exactly as sampling ``pose`` would, so it warms the state on known frames;
        ``standard_normal_log_prob(z) + logdet`` is the frame's log-likelihood.
        """
        with self._mode(fast) as plan:
            return self._encode(pose, history, history_mask, controls, state, current, current_mask, plan)
