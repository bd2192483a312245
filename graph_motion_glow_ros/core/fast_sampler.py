"""The fused inference path of a ``MotionFlow`` (``core/model.py``), one frame at a time.

A :class:`FastSampler` is built from the flow's modules and holds per-frame constants (tensors
that require no gradient, so a trace can hold them), valid while the parameters do not change
(``MotionFlow.fast_sampler`` caches one and rebuilds it after any change). It runs the same
network as the modules' eager ``forward``/``inverse`` with:

- ActNorm and the 1x1 convolution folded into one dense affine map per direction (the inverse
  computed once, in double precision);
- every coupling's graph convolution folded into a single dense matmul; the history encoder's kept
  factorised (one channel map for all subsets, then the graph aggregation as one ``(V, V * K)``
  matrix); the causal temporal convolution as a block-Toeplitz matmul per joint;
- a frame of which nothing is observed (a future) leaves the all-zero current-frame part out of
  the condition, and the gate product uses only the matching rows;
- for all steps and layers at once, one batched matmul per frame for the recurrent term
  ``W_hh h + b`` of every LSTM gate and one matmul for the condition's term of every first layer;
  each cell then needs one ``addmm`` on its own input and one sigmoid for all four gates;
- weights stored pre-transposed for ``addmm`` (:func:`affine`), markedly faster than ``F.linear``
  for these few-row products.

The same latent gives the eager pose to 1e-4 (``test/test_model.py``); ``core/traced.py`` traces
:meth:`FastSampler.sample` to TorchScript for the live completer.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import torch
from torch import nn

from graph_motion_glow_ros.core.conditioning import (
    FlowState,
    FrameInputs,
    HistoryEncoder,
    RecurrentCouplingNetwork,
    SpatialFeatures,
    STGCNLayer,
    frame_condition,
)
from graph_motion_glow_ros.core.flow import (
    FlowStep,
    coupling_shift_scale,
    frames_to_poses,
    poses_to_frames,
)
from graph_motion_glow_ros.core.model_config import ModelConfig

Affine = tuple[
    torch.Tensor, torch.Tensor
]  # (In, Out) weight pre-transposed for affine, (Out,) bias
LayerStates = tuple[tuple[torch.Tensor, ...], tuple[torch.Tensor, ...]]  # per-layer (B, H) h and c


def fast_mode(fast: bool) -> contextlib.AbstractContextManager:
    """Inference mode for the fast path (its outputs are inference tensors); a no-op otherwise."""
    return torch.inference_mode() if fast else contextlib.nullcontext()


def affine(x: torch.Tensor, weight_t: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """``x (..., In) @ weight_t (In, Out) + bias (Out,)`` as one ``addmm``."""
    if x.dim() == 2:
        return torch.addmm(bias, x, weight_t)
    flat = torch.addmm(bias, x.reshape(-1, x.shape[-1]), weight_t)
    return flat.view(*x.shape[:-1], weight_t.shape[1])


def affine_weights(linear: nn.Linear) -> Affine:
    """``linear``'s weight pre-transposed for :func:`affine` ``(In, Out)``, and its bias."""
    return linear.weight.T.contiguous(), linear.bias.detach()


def fused_lstm_cell(
    x: torch.Tensor, c: torch.Tensor, weight: torch.Tensor, gate_input: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """One LSTM cell (gate order i, f, g, o) whose recurrent part is precomputed.

    x (B, In), c (B, H), weight (In, 4H), gate_input (B, 4H) = biases + W_hh h + any other
    precomputed input. The cell-gate columns are pre-scaled by 2 so that one sigmoid serves all
    gates (``tanh(a) = 2 sigmoid(2a) - 1``). Returns (h, c).
    """
    gates = torch.addmm(gate_input, x, weight).sigmoid_()
    in_gate, forget_gate, cell_gate, out_gate = gates.chunk(4, dim=-1)
    c = torch.addcmul(forget_gate * c, in_gate, cell_gate, value=2.0).sub_(
        in_gate
    )  # f c + i (2g - 1)
    return out_gate * torch.tanh(c), c


def _fuse_gates(weight: torch.Tensor) -> torch.Tensor:
    """An LSTM weight ``(4H, In)`` (or bias ``(4H,)``), cell-gate rows doubled, transposed."""
    fused = weight.clone()
    hidden = weight.shape[0] // 4
    fused[2 * hidden : 3 * hidden] *= 2.0
    return fused.T.contiguous() if fused.dim() == 2 else fused


def per_layer(state: FlowState) -> list[LayerStates]:
    """Per step ``(h, c)`` as tuples of per-layer ``(B, H)`` views (the fused cells' layout)."""
    steps, layers = state.h.shape[:2]
    hs, cs = state.h.flatten(0, 1).unbind(0), state.c.flatten(0, 1).unbind(0)
    return [
        (hs[k * layers : (k + 1) * layers], cs[k * layers : (k + 1) * layers])
        for k in range(steps)
    ]


def stack_layers(states: list[LayerStates]) -> FlowState:
    """The inverse of :func:`per_layer`: per step, per layer ``(B, H)`` -> one state."""
    shape = (len(states), len(states[0][0]))
    h = torch.stack([layer for hs, _ in states for layer in hs]).unflatten(0, shape)
    return FlowState(
        h, torch.stack([layer for _, cs in states for layer in cs]).unflatten(0, shape)
    )


@dataclass(frozen=True)
class _LayerConstants:
    """An ST-GCN layer: factorised spatial conv, block-Toeplitz temporal conv, residual."""

    channels: torch.Tensor  # (C_in, K * C): per-subset features in (subset, channel) order
    aggregate: (
        torch.Tensor
    )  # (V, V * K): [target, source * K + subset] = A[subset, target, source]
    spatial_bias: torch.Tensor  # (C,)
    temporal: Affine  # (T * C, T * C), bias (T * C,)
    residual: Affine | None  # (C_in, C), bias; None: identity

    @classmethod
    def build(cls, layer: STGCNLayer, frames: int) -> _LayerConstants:
        weight = layer.spatial.weight  # (K, C_in, C)
        subsets, c_in, c_out = weight.shape
        joints = layer.spatial.num_joints
        kernel = layer.temporal.kernel_size[0]
        taps = layer.temporal.weight[..., 0]  # (C_out, C, kernel)
        toeplitz = taps.new_zeros(frames, c_out, frames, c_out)  # [out t, out c, in t, in c]
        for out_frame in range(frames):
            for tap in range(kernel):
                in_frame = out_frame - (kernel - 1) + tap
                if in_frame >= 0:
                    toeplitz[out_frame, :, in_frame, :] = taps[:, :, tap]
        adjacency = layer.spatial.adjacency.permute(1, 2, 0)
        residual = layer.residual
        return cls(
            channels=weight.permute(1, 0, 2).reshape(c_in, subsets * c_out).contiguous(),
            aggregate=adjacency.reshape(joints, joints * subsets).contiguous(),
            spatial_bias=layer.spatial.bias.detach(),
            temporal=(
                toeplitz.reshape(frames * c_out, -1).T.contiguous(),
                layer.temporal.bias.repeat(frames),
            ),
            residual=affine_weights(residual) if isinstance(residual, nn.Linear) else None,
        )

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        """x (N, T, V, C_in) -> (N, T, V, C), as ``STGCNLayer.forward``."""
        n, t, v, c_in = x.shape
        c_out = self.spatial_bias.shape[0]
        per_subset = (x.reshape(-1, c_in) @ self.channels).view(n * t, -1, c_out)  # N*T, V*K, C
        y = torch.matmul(self.aggregate, per_subset).add_(self.spatial_bias).relu_()  # N*T, V, C
        y = affine(y.view(n, t, v, c_out).transpose(1, 2).reshape(n, v, t * c_out), *self.temporal)
        y = y.view(n, v, t, c_out).transpose(1, 2)  # (N, T, V, C)
        residual = x if self.residual is None else affine(x, *self.residual)
        return torch.add(residual, y).relu_()


@dataclass(frozen=True)
class _EncoderConstants:
    """The history encoder: its layers, then the projection of the flattened features."""

    layers: tuple[_LayerConstants, ...]
    project: Affine  # (T * V * C, features), bias

    @classmethod
    def build(cls, encoder: HistoryEncoder) -> _EncoderConstants:
        layers = tuple(_LayerConstants.build(layer, encoder.frames) for layer in encoder.layers)
        return cls(layers=layers, project=affine_weights(encoder.project))

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        """x (N, T_in, V, C_in) -> (N, features), as ``HistoryEncoder.forward``."""
        for layer in self.layers:
            x = layer(x)
        return affine(x.flatten(1), *self.project)


def _spatial_dense(features: SpatialFeatures) -> Affine:
    """The S-GCN as one :func:`affine` weight ``(C1 * V, V * width)`` (channel-major in), bias."""
    weight, bias = features.conv.dense()  # rows in joint-major (v, c) order
    joints = features.conv.num_joints
    weight = weight.unflatten(0, (joints, features.in_channels)).transpose(0, 1).flatten(0, 1)
    return weight.contiguous(), bias


@dataclass(frozen=True)
class _StepConstants:
    """One flow step: ActNorm + 1x1 conv as one affine map per direction, the coupling network."""

    forward: Affine  # x -> W (x + bias) * exp(log_scale)
    forward_logdet: torch.Tensor  # scalar, ActNorm + 1x1 conv
    inverse: Affine  # the exact inverse map
    conditioning_size: int  # S1: the coupling's passed-through part
    features: Affine | None  # the dense S-GCN; None: x_b1 as is (MG)
    input_weights: tuple[torch.Tensor, ...]  # per layer (In, 4H); layer 0: the x_b1 features only
    output: Affine  # (H, 2 * S2), bias

    @classmethod
    def build(cls, step: FlowStep) -> _StepConstants:
        scale = torch.exp(step.actnorm.log_scale.flatten())
        bias = step.actnorm.bias.flatten()
        mix = step.invconv.dense(step.invconv.weight())
        unmix = step.invconv.dense(step.invconv.weight_inverse())
        network: RecurrentCouplingNetwork = step.coupling.network
        lstm = network.lstm
        inputs = [lstm.weight_ih_l0[:, : network.feature_size]]
        inputs += [getattr(lstm, f"weight_ih_l{k}") for k in range(1, lstm.num_layers)]
        return cls(
            forward=((mix * scale[None, :]).T.contiguous(), mix @ (bias * scale)),
            forward_logdet=step.actnorm.log_scale.sum() + step.invconv.log_abs_det(),
            inverse=((unmix / scale[:, None]).T.contiguous(), -bias),
            conditioning_size=step.coupling.conditioning_size,
            features=None if network.features is None else _spatial_dense(network.features),
            input_weights=tuple(_fuse_gates(w) for w in inputs),
            output=affine_weights(network.output),
        )

    def coupling_raw(
        self, x_cond: torch.Tensor, gate_inputs: tuple[torch.Tensor, ...], state: LayerStates
    ) -> tuple[torch.Tensor, LayerStates]:
        """The coupling network on one frame: x_cond (B, S1) -> (raw (B, 2 * S2), state)."""
        layer_input = x_cond if self.features is None else affine(x_cond, *self.features).relu_()
        hs, cs = [], []
        for layer, weight in enumerate(self.input_weights):
            layer_input, c = fused_lstm_cell(
                layer_input, state[1][layer], weight, gate_inputs[layer]
            )
            hs.append(layer_input)
            cs.append(c)
        return affine(layer_input, *self.output), (tuple(hs), tuple(cs))


def _recurrent_weights(network: RecurrentCouplingNetwork) -> tuple[torch.Tensor, ...]:
    """A coupling LSTM's condition part of layer 0 ``(D, 4H)``, its ``W_hh`` per layer
    ``(L, H, 4H)`` and biases ``(L, 1, 4H)``, in the fused-gate layout."""
    lstm = network.lstm
    layers = range(lstm.num_layers)
    biases = [getattr(lstm, f"bias_ih_l{k}") + getattr(lstm, f"bias_hh_l{k}") for k in layers]
    return (
        _fuse_gates(lstm.weight_ih_l0[:, network.feature_size :]),
        torch.stack([_fuse_gates(getattr(lstm, f"weight_hh_l{k}")) for k in layers]),
        torch.stack([_fuse_gates(b) for b in biases])[:, None],
    )


class FastSampler:
    """One-frame sampling and encoding on constants precomputed from a flow's modules.

    Args:
        config: the flow's architecture.
        encoder: its ST-GCN history encoder (None for MG).
        steps: its flow steps, in forward order.
    """

    @torch.no_grad()
    def __init__(
        self, config: ModelConfig, encoder: HistoryEncoder | None, steps: nn.ModuleList
    ) -> None:
        self.config = config
        self.steps = tuple(_StepConstants.build(step) for step in steps)
        self.encoder = None if encoder is None else _EncoderConstants.build(encoder)
        recurrent = [_recurrent_weights(step.coupling.network) for step in steps]
        self.cond_weight = torch.cat([r[0] for r in recurrent], dim=1)  # (D, K * 4H)
        self.hidden_weight = torch.cat([r[1] for r in recurrent])  # (K * L, H, 4H)
        self.hidden_bias = torch.cat([r[2] for r in recurrent])  # (K * L, 1, 4H)

    def condition(self, inputs: FrameInputs) -> torch.Tensor:
        """The frame's condition (N, D'); ``D' < D`` when nothing of the frame is observed."""
        return frame_condition(self.config, self.encoder, inputs, drop_unobserved_current=True)

    def gate_inputs(self, cond: torch.Tensor, state: FlowState) -> list[tuple[torch.Tensor, ...]]:
        """Everything of the LSTM gates known before the frame's flow runs, for all steps at once.

        cond (N, D') with D' <= D (a condition whose trailing entries are zero may leave them
        out) and N dividing B: each condition row serves B / N adjacent batch entries (draws of
        one frame share its condition, computed once); state h (K, L, B, H) -> per step, per layer
        (B, 4H): biases + W_hh h, plus the condition term on layer 0.
        """
        steps, layers, batch, hidden = state.h.shape
        flat_h = state.h.reshape(steps * layers, batch, hidden)
        gates = torch.baddbmm(self.hidden_bias, flat_h, self.hidden_weight).view(
            steps, layers, batch, -1
        )
        cond_term = (cond @ self.cond_weight[: cond.shape[-1]]).repeat_interleave(
            batch // cond.shape[0], dim=0
        )
        gates[:, 0] += cond_term.view(batch, steps, -1).transpose(0, 1)
        flat = gates.flatten(0, 1).unbind(0)
        return [flat[k * layers : (k + 1) * layers] for k in range(steps)]

    def sample(
        self, inputs: FrameInputs, state: FlowState, z: torch.Tensor
    ) -> tuple[torch.Tensor, FlowState]:
        """Latent z (B, V, 3) -> (pose (B, V, 3), state), as ``MotionFlow.sample_step``; the
        inputs may hold N rows with N dividing B, each shared by B / N adjacent draws."""
        gates = self.gate_inputs(self.condition(inputs), state)
        states = per_layer(state)
        new_states = list(states)
        x = poses_to_frames(z, self.config.uses_graph)
        for index in reversed(range(len(self.steps))):
            step = self.steps[index]
            y_cond, y_change = x[..., : step.conditioning_size], x[..., step.conditioning_size :]
            raw, new_states[index] = step.coupling_raw(y_cond, gates[index], states[index])
            shift, scale = coupling_shift_scale(raw)
            x = affine(torch.cat([y_cond, y_change / scale - shift], dim=-1), *step.inverse)
        pose = frames_to_poses(x, self.config.uses_graph, self.config.num_joints)
        return pose, stack_layers(new_states)

    def encode(
        self, pose: torch.Tensor, inputs: FrameInputs, state: FlowState
    ) -> tuple[torch.Tensor, torch.Tensor, FlowState]:
        """Pose (B, V, 3) -> (z (B, V, 3), log-det (B,), state), as ``MotionFlow.encode_step``."""
        gates = self.gate_inputs(self.condition(inputs), state)
        states = per_layer(state)
        x = poses_to_frames(pose, self.config.uses_graph)
        logdet = torch.zeros(x.shape[:-1], dtype=x.dtype, device=x.device)
        new_states = []
        for index, step in enumerate(self.steps):
            x = affine(x, *step.forward)
            x_cond, x_change = x[..., : step.conditioning_size], x[..., step.conditioning_size :]
            raw, step_state = step.coupling_raw(x_cond, gates[index], states[index])
            shift, scale = coupling_shift_scale(raw)
            x = torch.cat([x_cond, (x_change + shift) * scale], dim=-1)
            logdet = logdet + (torch.log(scale).sum(dim=-1) + step.forward_logdet)
            new_states.append(step_state)
        z = frames_to_poses(x, self.config.uses_graph, self.config.num_joints)
        return z, logdet, stack_layers(new_states)
