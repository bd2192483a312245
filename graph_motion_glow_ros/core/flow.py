"""Glow layers on flat per-frame tensors: ActNorm, LU-decomposed 1x1 convolution, affine coupling.

A frame is ``C`` channels over ``V`` columns stored flat and channel-major, ``(..., C * V)`` with
element ``(c, v)`` at ``c * V + v``: ``C=3, V=21`` (xyz channels over joints) for the graph
variants, ``C=63, V=1`` (flattened pose features) for MG. Leading dimensions are batch and time.

Every layer maps forward (data -> latent) and inverse (latent -> data), and both directions
return the output with the log-determinant of their own map per frame (the inverse's is the
negated forward one), so one generic check covers them all. Forward maps can also return it per
column (``per_column=True``, ``(..., V)``, summing to the frame's): every layer's Jacobian is
block-triangular with one block per element or per column, so the log-likelihood of a frame splits
exactly into per-joint terms (the training objective can weight them). The coupling network is
recurrent: couplings take and return its state explicitly.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

SCALE_OFFSET = 2.0  # s = sigmoid(raw + 2) starts close to 1 (0.88), as in MoGlow
SCALE_EPS = 1e-6
ACTNORM_EPS = 1e-6

LSTMState = tuple[
    Any, Any
]  # (h, c): each (layers, B, H); per-layer (B, H) tuples on a FastSampler


def poses_to_frames(poses: torch.Tensor, graph: bool) -> torch.Tensor:
    """Poses ``(..., V, 3)`` -> flat channel-major flow frames ``(..., 3 * V)``.

    Graph variants: xyz channels over joints; MG: 63 channels ``3 j + axis``, one column.
    """
    if graph:
        return poses.transpose(-1, -2).flatten(-2)
    return poses.flatten(-2)


def frames_to_poses(frames: torch.Tensor, graph: bool, joints: int) -> torch.Tensor:
    """The inverse of :func:`poses_to_frames`: ``(..., 3 * V)`` -> ``(..., V, 3)``."""
    if graph:
        return frames.unflatten(-1, (3, joints)).transpose(-1, -2)
    return frames.unflatten(-1, (joints, 3))


class ActNorm(nn.Module):
    """Per-element affine ``y = (x + bias) * exp(log_scale)`` with parameters of shape ``(C, V)``.

    Data-dependent initialisation: the first forward in training mode sets ``bias`` and
    ``log_scale`` so that this batch has zero mean and unit variance per element; afterwards they
    are ordinary trainable parameters. The ``initialised`` flag is a buffer: checkpoints keep it.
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

    def forward(
        self, x: torch.Tensor, per_column: bool = False
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """x (..., C * V) -> (y (..., C * V), log-determinant per frame, a scalar, or per column,
        (V,))."""
        if self.training and not bool(self.initialised):
            self.initialise(x)
        y = (x + self.bias.flatten()) * torch.exp(self.log_scale.flatten())
        return y, self.log_scale.sum(dim=0) if per_column else self.log_scale.sum()

    def inverse(self, y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """y (..., C * V) -> (x (..., C * V), its log-determinant per frame, a scalar)."""
        return y * torch.exp(
            -self.log_scale.flatten()
        ) - self.bias.flatten(), -self.log_scale.sum()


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
        diagonal = torch.diag(self.sign * torch.exp(self.log_abs_diag))
        return self.permutation @ lower @ (self.upper * self.lower_mask.T + diagonal)

    def weight_inverse(self) -> torch.Tensor:
        """``W^-1``, inverted in double precision."""
        weight = self.weight()
        return torch.linalg.inv(weight.double()).to(weight.dtype)

    def log_abs_det(self) -> torch.Tensor:
        """log|det| of the map on one frame (all ``V`` columns)."""
        return self.columns * self.log_abs_diag.sum()

    def dense(self, weight: torch.Tensor) -> torch.Tensor:
        """``weight`` (C, C) as the ``(C*V, C*V)`` matrix acting on flat channel-major frames."""
        eye = torch.eye(self.columns, dtype=weight.dtype, device=weight.device)
        return torch.kron(weight.contiguous(), eye)

    def _mix(self, weight: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        return (weight @ x.unflatten(-1, (weight.shape[0], self.columns))).flatten(-2)

    def forward(
        self, x: torch.Tensor, per_column: bool = False
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """x (..., C * V) -> (W applied to every column, log-determinant per frame, or per column
        (V,))."""
        if per_column:
            return self._mix(self.weight(), x), self.log_abs_diag.sum().expand(self.columns)
        return self._mix(self.weight(), x), self.log_abs_det()

    def inverse(self, y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """y (..., C * V) -> (W^-1 applied to every column, log-determinant per frame)."""
        return self._mix(self.weight_inverse(), y), -self.log_abs_det()


def coupling_shift_scale(raw: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Coupling network output ``[shift, raw scale]`` -> (shift, ``sigmoid(raw + 2) + eps``)."""
    shift, raw_scale = raw.chunk(2, dim=-1)
    return shift, torch.sigmoid(raw_scale + SCALE_OFFSET) + SCALE_EPS


class AffineCoupling(nn.Module):
    """Channel-split affine coupling ``[x1, x2] -> [x1, (x2 + shift) * scale]``.

    ``x1`` is the first ``conditioning_size`` values of the flat frame (whole channels of
    ``columns`` values each) and is passed through. The network is called as
    ``network(x1 (B, T, S1), cond (B, T, D), state) -> (raw (B, T, 2 * S2), state)``,
    ``raw`` = [shift, raw scale] for ``x2``.
    """

    def __init__(self, network: nn.Module, conditioning_size: int, columns: int = 1) -> None:
        super().__init__()
        self.network = network
        self.conditioning_size = conditioning_size
        self.columns = columns

    def split(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """x (..., F) -> (the passed-through x1 (..., S1), the transformed x2 (..., S2))."""
        return x[..., : self.conditioning_size], x[..., self.conditioning_size :]

    def forward(
        self, x: torch.Tensor, cond: torch.Tensor, state: LSTMState, per_column: bool = False
    ) -> tuple[torch.Tensor, torch.Tensor, LSTMState]:
        """x (B, T, F), cond (B, T, D) -> (y (B, T, F), log-determinant (B, T) or per column
        (B, T, V), state)."""
        x_cond, x_change = self.split(x)
        raw, state = self.network(x_cond, cond, state)
        shift, scale = coupling_shift_scale(raw)
        y = torch.cat([x_cond, (x_change + shift) * scale], dim=-1)
        log_scale = torch.log(scale)
        if per_column:
            return y, log_scale.unflatten(-1, (-1, self.columns)).sum(dim=-2), state
        return y, log_scale.sum(dim=-1), state

    def inverse(
        self, y: torch.Tensor, cond: torch.Tensor, state: LSTMState
    ) -> tuple[torch.Tensor, torch.Tensor, LSTMState]:
        """y (B, T, F), cond (B, T, D) -> (x (B, T, F), log-determinant (B, T), state)."""
        y_cond, y_change = self.split(y)
        raw, state = self.network(y_cond, cond, state)
        shift, scale = coupling_shift_scale(raw)
        x = torch.cat([y_cond, y_change / scale - shift], dim=-1)
        return x, -torch.log(scale).sum(dim=-1), state


class FlowStep(nn.Module):
    """ActNorm -> invertible 1x1 convolution -> affine coupling on frames ``(B, T, C * V)``."""

    def __init__(
        self, channels: int, columns: int, network: nn.Module, conditioning_channels: int
    ) -> None:
        super().__init__()
        self.actnorm = ActNorm(channels, columns)
        self.invconv = InvertibleConv1x1(channels, columns)
        self.coupling = AffineCoupling(network, conditioning_channels * columns, columns)

    def forward(
        self, x: torch.Tensor, cond: torch.Tensor, state: LSTMState, per_column: bool = False
    ) -> tuple[torch.Tensor, torch.Tensor, LSTMState]:
        """x (B, T, F), cond (B, T, D) -> (y, log-determinant (B, T) or per column (B, T, V),
        state)."""
        x, logdet_norm = self.actnorm(x, per_column)
        x, logdet_mix = self.invconv(x, per_column)
        y, logdet_coupling, state = self.coupling(x, cond, state, per_column)
        return y, logdet_coupling + (logdet_norm + logdet_mix), state

    def inverse(
        self, y: torch.Tensor, cond: torch.Tensor, state: LSTMState
    ) -> tuple[torch.Tensor, torch.Tensor, LSTMState]:
        """y (B, T, F), cond (B, T, D) -> (x, log-determinant of the inverse (B, T), state)."""
        x, logdet_coupling, state = self.coupling.inverse(y, cond, state)
        x, logdet_mix = self.invconv.inverse(x)
        x, logdet_norm = self.actnorm.inverse(x)
        return x, logdet_coupling + (logdet_mix + logdet_norm), state
