"""Glow building blocks on flat per-frame tensors: ActNorm, LU-decomposed 1x1 convolution, affine coupling.

A frame is ``C`` channels over ``V`` columns stored flat and channel-major, ``(..., C * V)`` with
element ``(c, v)`` at ``c * V + v``: ``C=3, V=21`` (xyz channels over joints) for the graph variants,
``C=63, V=1`` (flattened pose features) for MG. Leading dimensions are batch and time. Every block
maps forward (data -> latent) with a log-determinant per frame and inverts exactly. The coupling
network is recurrent, so couplings take and return its state explicitly.

The optional ``plan`` arguments carry constants precomputed once for inference (ActNorm and the
1x1 convolution folded into one dense affine map per direction, the network's own plan); without a
plan every quantity is recomputed from the parameters (the 1x1 inverse included).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

SCALE_OFFSET = 2.0  # s = sigmoid(raw + 2) starts close to 1 (0.88), as in MoGlow
SCALE_EPS = 1e-6
ACTNORM_EPS = 1e-6

LSTMState = tuple[Any, Any]  # (h, c): each (layers, B, H), or per-layer (B, H) tuples on an inference plan


def affine(x: torch.Tensor, weight_t: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """``x (..., In) @ weight_t (In, Out) + bias (Out,)`` as one ``addmm`` on a pre-transposed weight.

    The inference plans store weights this way: for the few-row products of per-frame sampling it is
    markedly faster than ``F.linear`` on an ``(Out, In)`` weight.
    """
    if x.dim() == 2:
        return torch.addmm(bias, x, weight_t)
    return torch.addmm(bias, x.reshape(-1, x.shape[-1]), weight_t).view(*x.shape[:-1], weight_t.shape[1])


def affine_weights(linear: nn.Linear) -> tuple[torch.Tensor, torch.Tensor]:
    """``linear``'s weight pre-transposed for :func:`affine` ``(In, Out)``, and its bias."""
    return linear.weight.T.contiguous(), linear.bias


class ActNorm(nn.Module):
    """Per-element affine ``y = (x + bias) * exp(log_scale)`` with parameters of shape ``(C, V)``.

    Data-dependent initialisation: the first forward in training mode sets ``bias`` and
    ``log_scale`` so that this batch has zero mean and unit variance per element; afterwards they are
    ordinary trainable parameters. The ``initialised`` flag is a buffer, so checkpoints keep it.
    """

    def __init__(self, channels: int, columns: int) -> None:
        super().__init__()
        self.bias = nn.Parameter(torch.zeros(channels, columns))
        self.log_scale = nn.Parameter(torch.zeros(channels, columns))
        self.register_buffer("initialised", torch.tensor(False))

    @torch.no_grad()
    def initialise(self, x: torch.Tensor) -> None:
        """Set the parameters from a batch of frames ``x (..., C * V)``."""
        frames = x.detach().reshape(-1, self.bias.numel())
        mean = frames.mean(dim=0)
        std = (frames - mean).pow(2).mean(dim=0).sqrt()
        self.bias.copy_(-mean.view_as(self.bias))
        self.log_scale.copy_(-torch.log(std + ACTNORM_EPS).view_as(self.log_scale))
        self.initialised.fill_(True)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """x (..., C * V) -> (y (..., C * V), log-determinant per frame, a scalar)."""
        if self.training and not bool(self.initialised):
            self.initialise(x)
        return (x + self.bias.flatten()) * torch.exp(self.log_scale.flatten()), self.log_scale.sum()

    def inverse(self, y: torch.Tensor) -> torch.Tensor:
        return y * torch.exp(-self.log_scale.flatten()) - self.bias.flatten()


class InvertibleConv1x1(nn.Module):
    """Invertible ``C x C`` channel mixing shared over the ``V`` columns, LU-decomposed (Glow).

    ``W = P (L + I) (U + diag(sign * exp(log_abs_diag)))`` with a fixed permutation ``P`` and
    signs; ``log|det| = V * sum(log_abs_diag)`` per frame. Initialised to a random rotation.
    """

    def __init__(self, channels: int, columns: int) -> None:
        super().__init__()
        self.columns = columns
        rotation = torch.linalg.qr(torch.randn(channels, channels))[0]
        permutation, lower, upper = torch.linalg.lu(rotation)
        diagonal = torch.diagonal(upper)
        self.register_buffer("permutation", permutation)
        self.register_buffer("sign", torch.sign(diagonal))
        self.register_buffer("lower_mask", torch.tril(torch.ones(channels, channels), diagonal=-1))
        self.lower = nn.Parameter(lower)
        self.upper = nn.Parameter(torch.triu(upper, diagonal=1))
        self.log_abs_diag = nn.Parameter(torch.log(diagonal.abs()))

    def weight(self) -> torch.Tensor:
        """The ``(C, C)`` mixing matrix recomputed from its LU factors."""
        eye = torch.eye(self.lower.shape[0], dtype=self.lower.dtype, device=self.lower.device)
        lower = self.lower * self.lower_mask + eye
        upper = self.upper * self.lower_mask.T + torch.diag(self.sign * torch.exp(self.log_abs_diag))
        return self.permutation @ lower @ upper

    def weight_inverse(self) -> torch.Tensor:
        """``W^-1``, inverted in double precision."""
        weight = self.weight()
        return torch.linalg.inv(weight.double()).to(weight.dtype)

    def log_abs_det(self) -> torch.Tensor:
        """log|det| of the map on one frame (all ``V`` columns)."""
        return self.columns * self.log_abs_diag.sum()

    def _mix(self, weight: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        return (weight @ x.unflatten(-1, (weight.shape[0], self.columns))).flatten(-2)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """x (..., C * V) -> (W applied to every column, log-determinant per frame)."""
        return self._mix(self.weight(), x), self.log_abs_det()

    def inverse(self, y: torch.Tensor) -> torch.Tensor:
        return self._mix(self.weight_inverse(), y)

    def dense(self, weight: torch.Tensor) -> torch.Tensor:
        """``weight`` (C, C) as the ``(C*V, C*V)`` matrix acting on flat channel-major frames."""
        return torch.kron(weight.contiguous(), torch.eye(self.columns, dtype=weight.dtype, device=weight.device))


def coupling_scale(raw_scale: torch.Tensor) -> torch.Tensor:
    """``sigmoid(raw + 2) + eps``: the positive coupling scale."""
    return torch.sigmoid(raw_scale + SCALE_OFFSET) + SCALE_EPS


class AffineCoupling(nn.Module):
    """Channel-split affine coupling ``[x1, x2] -> [x1, (x2 + shift) * scale]``.

    ``x1`` is the first ``conditioning_size`` values of the flat frame (whole channels) and is passed
    through. The network is called as ``network(x1 (B, T, S1), cond (B, T, D), state, plan) ->
    (raw (B, T, 2 * S2), state)``, ``raw`` = [shift, raw scale] for ``x2``, and offers ``plan()``.
    """

    def __init__(self, network: nn.Module, conditioning_size: int) -> None:
        super().__init__()
        self.network = network
        self.conditioning_size = conditioning_size

    def _shift_scale(
        self, x_cond: torch.Tensor, cond: torch.Tensor, state: LSTMState, plan: Any
    ) -> tuple[torch.Tensor, torch.Tensor, LSTMState]:
        raw, state = self.network(x_cond, cond, state, plan)
        shift, raw_scale = raw.chunk(2, dim=-1)
        return shift, coupling_scale(raw_scale), state

    def _split(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return x[..., : self.conditioning_size], x[..., self.conditioning_size:]

    def forward(
        self, x: torch.Tensor, cond: torch.Tensor, state: LSTMState, plan: Any = None
    ) -> tuple[torch.Tensor, torch.Tensor, LSTMState]:
        """x (..., F) -> (y (..., F), log-determinant (...), state); leading dims (B, T), or (B,) on a plan."""
        x_cond, x_change = self._split(x)
        shift, scale, state = self._shift_scale(x_cond, cond, state, plan)
        y = torch.cat([x_cond, (x_change + shift) * scale], dim=-1)
        return y, torch.log(scale).sum(dim=-1), state

    def inverse(
        self, y: torch.Tensor, cond: torch.Tensor, state: LSTMState, plan: Any = None
    ) -> tuple[torch.Tensor, LSTMState]:
        y_cond, y_change = self._split(y)
        shift, scale, state = self._shift_scale(y_cond, cond, state, plan)
        return torch.cat([y_cond, y_change / scale - shift], dim=-1), state


@dataclass(frozen=True)
class StepPlan:
    """Inference constants of one flow step: ActNorm then 1x1 conv folded into one affine map per
    direction, weights pre-transposed for :func:`affine`."""

    forward_weight: torch.Tensor  # (F, F): x -> W (x + bias) * exp(log_scale), as x @ forward_weight + forward_bias
    forward_bias: torch.Tensor  # (F,)
    forward_logdet: torch.Tensor  # scalar, ActNorm + 1x1 conv
    inverse_weight: torch.Tensor  # (F, F): the exact inverse map, as y @ inverse_weight + inverse_bias
    inverse_bias: torch.Tensor  # (F,)
    network: Any  # the coupling network's own plan


class FlowStep(nn.Module):
    """ActNorm -> invertible 1x1 convolution -> affine coupling, on flat frames ``(B, T, C * V)``."""

    def __init__(self, channels: int, columns: int, network: nn.Module, conditioning_channels: int) -> None:
        super().__init__()
        self.actnorm = ActNorm(channels, columns)
        self.invconv = InvertibleConv1x1(channels, columns)
        self.coupling = AffineCoupling(network, conditioning_channels * columns)

    def forward(
        self, x: torch.Tensor, cond: torch.Tensor, state: LSTMState, plan: StepPlan | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, LSTMState]:
        """x (B, T, F), cond (B, T, D) -> (y, log-determinant (B, T), state)."""
        if plan is None:
            x, logdet_norm = self.actnorm(x)
            x, logdet_mix = self.invconv(x)
            logdet = logdet_norm + logdet_mix
        else:
            x, logdet = affine(x, plan.forward_weight, plan.forward_bias), plan.forward_logdet
        y, logdet_coupling, state = self.coupling(x, cond, state, None if plan is None else plan.network)
        return y, logdet_coupling + logdet, state

    def inverse(
        self, y: torch.Tensor, cond: torch.Tensor, state: LSTMState, plan: StepPlan | None = None
    ) -> tuple[torch.Tensor, LSTMState]:
        x, state = self.coupling.inverse(y, cond, state, None if plan is None else plan.network)
        if plan is None:
            return self.actnorm.inverse(self.invconv.inverse(x)), state
        return affine(x, plan.inverse_weight, plan.inverse_bias), state

    @torch.no_grad()
    def plan(self) -> StepPlan:
        scale = torch.exp(self.actnorm.log_scale.flatten())
        bias = self.actnorm.bias.flatten()
        mix = self.invconv.dense(self.invconv.weight())
        unmix = self.invconv.dense(self.invconv.weight_inverse())
        return StepPlan(
            forward_weight=(mix * scale[None, :]).T.contiguous(),
            forward_bias=mix @ (bias * scale),
            forward_logdet=self.actnorm.log_scale.sum() + self.invconv.log_abs_det(),
            inverse_weight=(unmix / scale[:, None]).T.contiguous(),
            inverse_bias=-bias,
            network=self.coupling.network.plan(),
        )
