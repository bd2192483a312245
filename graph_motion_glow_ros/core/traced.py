"""One sampling step of a trained flow traced to TorchScript, for the live completer.

``MotionFlow.sample_step`` (fast mode) runs a few hundred small tensor operations per frame,
each dispatched from Python. Traced once, the same operations run as one TorchScript call: no
Python between them, and the interpreter holds no Python lock while it runs, so the node's
executor thread keeps receiving markers during a tick. The numbers are the eager ones (same
operations on the same constants; ``test_traced.py`` checks it).

The trace captures the model's parameters as they are at construction: it serves a model that
is no longer trained (the completer's). The latent is an input, so a seeded generator gives the
same draws as the eager path.
"""

from __future__ import annotations

import warnings

import torch
from torch import nn

from graph_motion_glow_ros.core.model import FlowState, MotionFlow

TRACE_BATCH = 4  # batch of the example inputs; the traced graph takes any batch size


class _SampleStep(nn.Module):
    """``(history, history_mask, controls, h, c, z[, current, current_mask]) -> (pose, h, c)``."""

    def __init__(self, model: MotionFlow) -> None:
        super().__init__()
        self.model = model

    def forward(self, history, history_mask, controls, h, c, z, current=None, current_mask=None):  # noqa: ANN001
        pose, state = self.model.sample_step(
            history, history_mask, controls, FlowState(h, c), current=current, current_mask=current_mask, z=z
        )
        return pose, state.h, state.c


class TracedSampleStep:
    """``MotionFlow.sample_step`` with an explicit latent, as one TorchScript call.

    history (B, Th, V, 3), history_mask (B, Th, V) bool, controls (B, Th + 1, 3), state for B,
    z (B, V, 3) standard-normal latent already scaled by the temperature; for a model with
    ``condition_on_current`` also current (B, V, 3) and current_mask (B, V) -> (pose (B, V, 3), state).
    """

    def __init__(self, model: MotionFlow) -> None:
        self.conditioned = bool(model.config.condition_on_current)
        config, device = model.config, next(model.parameters()).device
        joints, frames = config.num_joints, config.history_len
        state = model.initial_state(TRACE_BATCH, device)
        example = [
            torch.zeros(TRACE_BATCH, frames, joints, 3, device=device),
            torch.ones(TRACE_BATCH, frames, joints, dtype=torch.bool, device=device),
            torch.zeros(TRACE_BATCH, frames + 1, 3, device=device),
            state.h.contiguous(),
            state.c.contiguous(),
            torch.zeros(TRACE_BATCH, joints, 3, device=device),
        ]
        if self.conditioned:
            example += [
                torch.zeros(TRACE_BATCH, joints, 3, device=device),
                torch.zeros(TRACE_BATCH, joints, dtype=torch.bool, device=device),
            ]
        flags = {p: p.requires_grad for p in model.parameters()}
        model.requires_grad_(False)  # parameters become constants of the trace
        try:
            with torch.inference_mode(), warnings.catch_warnings():
                model.inference_plan()  # built before the trace, so that the trace holds its result, not its making
                warnings.simplefilter("ignore", torch.jit.TracerWarning)
                warnings.simplefilter("ignore", DeprecationWarning)  # TorchScript: still in the pinned torch
                self._traced = torch.jit.trace(_SampleStep(model).eval(), tuple(example), check_trace=False)
        finally:
            for parameter, flag in flags.items():
                parameter.requires_grad_(flag)

    @torch.inference_mode()
    def __call__(
        self,
        history: torch.Tensor,
        history_mask: torch.Tensor,
        controls: torch.Tensor,
        state: FlowState,
        z: torch.Tensor,
        current: torch.Tensor | None = None,
        current_mask: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, FlowState]:
        inputs = [history, history_mask, controls, state.h.contiguous(), state.c.contiguous(), z]
        if self.conditioned:
            if current is None or current_mask is None:
                current, current_mask = torch.zeros_like(z), torch.zeros(z.shape[:2], dtype=torch.bool, device=z.device)
            inputs += [current, current_mask]
        pose, h, c = self._traced(*inputs)
        return pose, FlowState(h, c)
