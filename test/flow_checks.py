"""One check for every flow layer: the inverse recovers the input, both log-determinants exact."""

from __future__ import annotations

from typing import Callable

import torch

LayerMap = Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor]]  # x -> (y, log-det)


def brute_force_log_det(
    frame_map: Callable[[torch.Tensor], torch.Tensor], frame: torch.Tensor
) -> float:
    """log|det| of the Jacobian of ``frame_map`` (F,) -> (F,) at ``frame``, from autograd."""
    jacobian = torch.autograd.functional.jacobian(frame_map, frame)
    sign, log_abs_det = torch.slogdet(jacobian)
    assert sign.item() != 0, "the map is not invertible at this frame"
    return log_abs_det.item()


def check_flow_layer(
    forward: LayerMap, inverse: LayerMap, x: torch.Tensor, atol: float = 1e-4
) -> None:
    """``forward`` and ``inverse`` map frames ``(B, T, F)`` to (frames, log-det to (B, T)).

    Asserts that ``inverse(forward(x))`` recovers ``x``, that the inverse's log-determinant is the
    negated forward one, and that the forward log-determinant of the first frame equals the
    brute-force Jacobian log|det| (use float64 inputs for a tight check).
    """
    y, logdet = forward(x)
    recovered, inverse_logdet = inverse(y)
    torch.testing.assert_close(recovered, x, atol=atol, rtol=atol)
    frames = x.shape[:-1]
    torch.testing.assert_close(
        torch.broadcast_to(inverse_logdet, frames),
        -torch.broadcast_to(logdet, frames),
        atol=atol,
        rtol=atol,
    )
    first = x[:1, :1]
    brute = brute_force_log_det(
        lambda frame: forward(frame.view_as(first))[0].flatten(), first.flatten()
    )
    first_logdet = torch.broadcast_to(forward(first)[1], (1, 1)).item()
    assert abs(first_logdet - brute) <= atol, (first_logdet, brute)
