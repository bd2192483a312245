"""Glow layers (core/flow.py): ActNorm, LU 1x1 convolution, affine coupling, flow step.

Every layer goes through one check (``flow_checks.check_flow_layer``): inverse(forward(x)) = x,
the inverse's log-determinant is the negated forward one, and the forward one is the brute-force
Jacobian log|det|.
"""

from __future__ import annotations

import math

import pytest
import torch
from flow_checks import check_flow_layer
from torch import nn

from graph_motion_glow_ros.core.conditioning import RecurrentCouplingNetwork, SpatialFeatures
from graph_motion_glow_ros.core.flow import ActNorm, AffineCoupling, FlowStep, InvertibleConv1x1
from graph_motion_glow_ros.core.graph import partition_adjacency
from graph_motion_glow_ros.core.skeleton import Skeleton

pytestmark = pytest.mark.usefixtures("single_torch_thread")


class LinearNetwork(nn.Module):
    """A recurrent-shaped toy coupling network: raw = Linear([x1, cond]), state passed on."""

    def __init__(self, in_size: int, cond_size: int, out_size: int) -> None:
        super().__init__()
        self.linear = nn.Linear(in_size + cond_size, 2 * out_size)

    def forward(self, x_cond, cond, state):
        return self.linear(torch.cat([x_cond, cond], dim=-1)), state


def test_actnorm_initialises_from_the_first_training_batch_only() -> None:
    torch.manual_seed(0)
    norm = ActNorm(3, 4).train()
    x = 2.0 + 5.0 * torch.randn(64, 7, 12)
    y, logdet = norm(x)
    flat = y.reshape(-1, 12)
    torch.testing.assert_close(flat.mean(0), torch.zeros(12), atol=1e-4, rtol=0)
    torch.testing.assert_close(flat.std(0, unbiased=False), torch.ones(12), atol=1e-4, rtol=0)
    assert bool(norm.initialised) and "initialised" in norm.state_dict()
    assert logdet.item() == pytest.approx(norm.log_scale.sum().item())
    before = norm.bias.detach().clone()
    norm(x + 100.0)  # a second batch does not re-initialise
    torch.testing.assert_close(norm.bias.detach(), before)
    torch.testing.assert_close(norm.inverse(y)[0], x, atol=1e-4, rtol=1e-5)


def test_actnorm_in_eval_mode_is_identity_until_initialised() -> None:
    norm = ActNorm(3, 2).eval()
    x = torch.randn(5, 6)
    y, logdet = norm(x)
    torch.testing.assert_close(y, x)
    assert logdet.item() == 0.0 and not bool(norm.initialised)


@pytest.mark.parametrize("channels, columns", [(3, 21), (63, 1)])
def test_invertible_conv_log_det_and_inverse(channels: int, columns: int) -> None:
    torch.manual_seed(1)
    conv = InvertibleConv1x1(channels, columns)
    with torch.no_grad():
        for parameter in (conv.lower, conv.upper, conv.log_abs_diag):
            parameter.add_(0.1 * torch.randn_like(parameter))
    weight = conv.weight()
    assert conv.log_abs_det().item() == pytest.approx(
        columns * torch.slogdet(weight)[1].item(), abs=1e-4
    )
    x = torch.randn(4, 2, channels * columns)
    y, _ = conv(x)
    torch.testing.assert_close(conv.inverse(y)[0], x, atol=1e-4, rtol=1e-4)
    # the same channel mixing on every column
    expected = torch.einsum("ij,btjv->btiv", weight, x.unflatten(-1, (channels, columns))).flatten(
        -2
    )
    torch.testing.assert_close(y, expected, atol=1e-5, rtol=1e-5)


def test_invertible_conv_starts_as_a_rotation() -> None:
    conv = InvertibleConv1x1(5, 3)
    weight = conv.weight()
    torch.testing.assert_close(weight @ weight.T, torch.eye(5), atol=1e-5, rtol=0)


def test_zero_initialised_coupling_scales_by_sigmoid_two() -> None:
    network = LinearNetwork(2, 3, 4)
    nn.init.zeros_(network.linear.weight)
    nn.init.zeros_(network.linear.bias)
    coupling = AffineCoupling(network, 2)
    x, cond = torch.randn(2, 5, 6), torch.randn(2, 5, 3)
    y, logdet, _ = coupling(x, cond, (torch.zeros(1), torch.zeros(1)))
    scale = 1.0 / (1.0 + math.exp(-2.0))
    torch.testing.assert_close(y[..., :2], x[..., :2])
    torch.testing.assert_close(y[..., 2:], x[..., 2:] * scale, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(
        logdet, torch.full((2, 5), 4 * math.log(scale)), atol=1e-5, rtol=1e-5
    )


def perturbed(layer: nn.Module) -> nn.Module:
    """``layer`` in float64 with every parameter moved off its initial value."""
    layer = layer.double()
    with torch.no_grad():
        for parameter in layer.parameters():
            parameter.add_(0.3 * torch.randn_like(parameter))
    return layer


LAYER_SHAPES = [(3, 21), (63, 1), (3, 4)]


@pytest.mark.parametrize("channels, columns", LAYER_SHAPES)
def test_actnorm_is_an_exact_flow_layer(channels: int, columns: int) -> None:
    torch.manual_seed(3)
    norm = perturbed(ActNorm(channels, columns)).eval()
    check_flow_layer(
        norm, norm.inverse, torch.randn(2, 3, channels * columns, dtype=torch.float64)
    )


@pytest.mark.parametrize("channels, columns", LAYER_SHAPES)
def test_invertible_conv_is_an_exact_flow_layer(channels: int, columns: int) -> None:
    torch.manual_seed(4)
    conv = perturbed(InvertibleConv1x1(channels, columns))
    check_flow_layer(
        conv, conv.inverse, torch.randn(2, 3, channels * columns, dtype=torch.float64)
    )


def coupling_networks(channels: int, columns: int, cond_size: int) -> dict[str, nn.Module]:
    """The toy linear network, and the model's recurrent network (with an S-GCN for 21 joints)."""
    conditioning = channels // 2
    in_size, out_size = conditioning * columns, (channels - conditioning) * columns
    networks = {
        "linear": LinearNetwork(in_size, cond_size, out_size),
        "recurrent": RecurrentCouplingNetwork(None, in_size, cond_size, 5, 2, out_size),
    }
    if columns == 21:
        skeleton = Skeleton.load("bandai21")
        adjacency = partition_adjacency(skeleton.parents, skeleton.centre, 2)
        features = SpatialFeatures(adjacency, conditioning, 3)
        networks["s-gcn"] = RecurrentCouplingNetwork(features, 21 * 3, cond_size, 5, 2, out_size)
    return networks


@pytest.mark.parametrize("channels, columns", LAYER_SHAPES)
def test_couplings_and_flow_steps_are_exact_flow_layers(channels: int, columns: int) -> None:
    torch.manual_seed(5)
    cond = torch.randn(2, 3, 4, dtype=torch.float64)
    x = torch.randn(2, 3, channels * columns, dtype=torch.float64)
    for name, network in coupling_networks(channels, columns, 4).items():
        state = (0.5 * torch.randn(2, 2, 5, dtype=torch.float64),) * 2
        coupling = perturbed(AffineCoupling(network, channels // 2 * columns))
        step = perturbed(FlowStep(channels, columns, network, channels // 2))
        for layer in (coupling, step):

            def forward(v: torch.Tensor, layer: nn.Module = layer, state: tuple = state):
                return layer(v, cond[: v.shape[0], : v.shape[1]], _states(state, v))[:2]

            def inverse(v: torch.Tensor, layer: nn.Module = layer, state: tuple = state):
                return layer.inverse(v, cond[: v.shape[0], : v.shape[1]], _states(state, v))[:2]

            check_flow_layer(forward, inverse, x)
        _, logdet, _ = step(x, cond, state)
        assert logdet.abs().min().item() > 1e-3, name  # the checks are not trivially 0 = 0


def _states(state: tuple[torch.Tensor, torch.Tensor], x: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """The LSTM state of the first ``x.shape[0]`` sequences."""
    return tuple(s[:, : x.shape[0]] for s in state)
