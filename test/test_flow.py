"""Glow blocks (core/flow.py): ActNorm, LU 1x1 convolution, affine coupling, flow step."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from graph_motion_glow_ros.core.flow import ActNorm, AffineCoupling, FlowStep, InvertibleConv1x1


pytestmark = pytest.mark.usefixtures("single_torch_thread")


class LinearNetwork(nn.Module):
    """A recurrent-shaped toy coupling network: raw = Linear([x1, cond]); the state passes through."""

    def __init__(self, in_size: int, cond_size: int, out_size: int) -> None:
        super().__init__()
        self.linear = nn.Linear(in_size + cond_size, 2 * out_size)

    def forward(self, x_cond, cond, state, plan=None):
        return self.linear(torch.cat([x_cond, cond], dim=-1)), state

    def plan(self):
        return None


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
    torch.testing.assert_close(norm.inverse(y), x, atol=1e-4, rtol=1e-5)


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
    assert conv.log_abs_det().item() == pytest.approx(columns * torch.slogdet(weight)[1].item(), abs=1e-4)
    x = torch.randn(4, 2, channels * columns)
    y, _ = conv(x)
    torch.testing.assert_close(conv.inverse(y), x, atol=1e-4, rtol=1e-4)
    # the same channel mixing on every column
    expected = torch.einsum("ij,btjv->btiv", weight, x.unflatten(-1, (channels, columns))).flatten(-2)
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
    torch.testing.assert_close(logdet, torch.full((2, 5), 4 * math.log(scale)), atol=1e-5, rtol=1e-5)


def make_step(channels: int, columns: int, cond_size: int = 3) -> FlowStep:
    torch.manual_seed(2)
    conditioning = channels // 2
    network = LinearNetwork(conditioning * columns, cond_size, (channels - conditioning) * columns)
    step = FlowStep(channels, columns, network, conditioning)
    with torch.no_grad():
        step.actnorm.bias.normal_()
        step.actnorm.log_scale.normal_(std=0.3)
    return step


@pytest.mark.parametrize("channels, columns", [(3, 21), (63, 1)])
def test_flow_step_inverts_and_its_plan_matches(channels: int, columns: int) -> None:
    step = make_step(channels, columns)
    x, cond = torch.randn(3, 1, channels * columns), torch.randn(3, 1, 3)
    state = (torch.zeros(1), torch.zeros(1))
    y, logdet, _ = step(x, cond, state)
    recovered, _ = step.inverse(y, cond, state)
    torch.testing.assert_close(recovered, x, atol=1e-4, rtol=1e-4)
    plan = step.plan()
    y_fast, logdet_fast, _ = step(x, cond, state, plan)
    torch.testing.assert_close(y_fast, y, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(logdet_fast, logdet, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(step.inverse(y, cond, state, plan)[0], x, atol=1e-4, rtol=1e-4)


def test_flow_step_log_det_equals_the_jacobian() -> None:
    step = make_step(3, 4).double()
    cond = torch.randn(1, 1, 3, dtype=torch.float64)
    state = (torch.zeros(1), torch.zeros(1))
    x = torch.randn(12, dtype=torch.float64)
    jacobian = torch.autograd.functional.jacobian(lambda v: step(v.view(1, 1, 12), cond, state)[0].flatten(), x)
    _, logdet, _ = step(x.view(1, 1, 12), cond, state)
    assert logdet.item() == pytest.approx(torch.slogdet(jacobian)[1].item(), abs=1e-6)
