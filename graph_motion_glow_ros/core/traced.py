"""The fast sampling step of a trained flow, and whole future rollouts, compiled to TorchScript.

``FastSampler.sample`` (``core/fast_sampler.py``) runs a few hundred small tensor operations per
frame, each dispatched from Python. Traced once, the same operations run as one TorchScript call:
no Python between them, and the interpreter holds no Python lock while it runs. A rollout of H
frames (the futures of a tick) is one scripted loop over that traced step, so it takes the
Python lock once per tick rather than once per frame: in the node another thread (the executor
receiving markers) holds that lock often, and every re-acquisition can wait for Python's switch
interval. The numbers are the eager ones (same operations on the same constants;
``test_traced.py`` checks it).

The trace captures the sampler's constants, i.e. the model's parameters as they are at
construction: it serves a model that is no longer trained (the completer's). The latents are
inputs, so a seeded generator gives the same draws as the eager path.
"""

from __future__ import annotations

import contextlib
import warnings
from typing import Iterator

import torch
from torch import nn

from graph_motion_glow_ros.core.conditioning import FlowState, FrameInputs
from graph_motion_glow_ros.core.fast_sampler import FastSampler
from graph_motion_glow_ros.core.model import MotionFlow

TRACE_BATCH = 4  # batch of the example inputs; the traced graph takes any batch size
WARMUP_CALLS = (
    2  # TorchScript profiles the first calls of a graph (tens of ms each): done at construction
)


class _SampleStep(nn.Module):
    """``(history, history_mask, controls, h, c, z, current, current_mask) -> (pose, h, c)``.

    ``current`` and ``current_mask`` are ignored by a model without ``condition_on_current``, and
    with ``observed=False`` (a frame of which nothing is observed: the condition skips that part).
    """

    def __init__(self, sampler: FastSampler, observed: bool) -> None:
        super().__init__()
        self.sampler = sampler
        self.observed = observed

    def forward(
        self,
        history: torch.Tensor,
        history_mask: torch.Tensor,
        controls: torch.Tensor,
        h: torch.Tensor,
        c: torch.Tensor,
        z: torch.Tensor,
        current: torch.Tensor,
        current_mask: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        if self.observed:
            inputs = FrameInputs(history, history_mask, controls, current, current_mask)
        else:
            inputs = FrameInputs(history, history_mask, controls)
        pose, state = self.sampler.sample(inputs, FlowState(h, c), z)
        return pose, state.h, state.c


class _Rollout(nn.Module):
    """H frames sampled in a row, each fed back as an observed history frame, the controls held.

    ``(history (B, Th, V, 3), history_mask (B, Th, V), controls (B, Th + 1, 3), h, c,
    z (H, B, V, 3), current (B, V, 3), current_mask (B, V)) -> (poses (B, H, V, 3), h, c)``; the
    current frame of every sampled frame is the given one (for futures: nothing observed).
    """

    def __init__(self, step: torch.jit.ScriptModule) -> None:
        super().__init__()
        self.step = step

    def forward(
        self,
        history: torch.Tensor,
        history_mask: torch.Tensor,
        controls: torch.Tensor,
        h: torch.Tensor,
        c: torch.Tensor,
        z: torch.Tensor,
        current: torch.Tensor,
        current_mask: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        observed = torch.ones_like(history_mask[:, :1])
        held = controls[:, -1:]
        frames: list[torch.Tensor] = []
        for index in range(z.shape[0]):
            pose, h, c = self.step(
                history, history_mask, controls, h, c, z[index], current, current_mask
            )
            frames.append(pose)
            history = torch.cat([history[:, 1:], pose.unsqueeze(1)], dim=1)
            history_mask = torch.cat([history_mask[:, 1:], observed], dim=1)
            controls = torch.cat([controls[:, 1:], held], dim=1)
        return torch.stack(frames, dim=1), h, c


def _unobserved_frame(z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """A current frame (zeros) and mask (all False): nothing observed, like ``z (B, V, 3)``."""
    return z.new_zeros(z.shape), torch.zeros(z.shape[:-1], dtype=torch.bool, device=z.device)


@torch.inference_mode()
def eager_rollout(
    model: MotionFlow,
    history: torch.Tensor,
    history_mask: torch.Tensor,
    controls: torch.Tensor,
    state: FlowState,
    z: torch.Tensor,
) -> tuple[torch.Tensor, FlowState]:
    """:meth:`TracedSampleStep.rollout` without TorchScript: the same loop, on the fast sampler."""
    poses, h, c = _Rollout(_SampleStep(model.fast_sampler(), observed=False))(
        history, history_mask, controls, state.h, state.c, z, *_unobserved_frame(z[0])
    )
    return poses, FlowState(h, c)


@contextlib.contextmanager
def _quiet_compilation() -> Iterator[None]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        warnings.simplefilter(
            "ignore", DeprecationWarning
        )  # TorchScript: still in the pinned torch
        yield


def _trace(step: _SampleStep, example: tuple[torch.Tensor, ...]) -> torch.jit.ScriptModule:
    return torch.jit.trace(step.eval(), example, check_trace=False)


class TracedSampleStep:
    """The fast ``MotionFlow.sample_step`` with a given latent as one TorchScript call; rollouts.

    history (B, Th, V, 3), history_mask (B, Th, V) bool, controls (B, Th + 1, 3), state for B,
    z (B, V, 3) standard-normal latent already scaled by the temperature; for a model with
    ``condition_on_current`` also current (B, V, 3) and current_mask (B, V)
    -> (pose (B, V, 3), state).
    """

    def __init__(self, model: MotionFlow) -> None:
        config, device = model.config, next(model.parameters()).device
        joints, frames = config.num_joints, config.history_len
        state = model.initial_state(TRACE_BATCH, device)
        example = (
            torch.zeros(TRACE_BATCH, frames, joints, 3, device=device),
            torch.ones(TRACE_BATCH, frames, joints, dtype=torch.bool, device=device),
            torch.zeros(TRACE_BATCH, frames + 1, 3, device=device),
            state.h.contiguous(),
            state.c.contiguous(),
            torch.zeros(TRACE_BATCH, joints, 3, device=device),
            torch.zeros(TRACE_BATCH, joints, 3, device=device),
            torch.zeros(TRACE_BATCH, joints, dtype=torch.bool, device=device),
        )
        with torch.inference_mode(), _quiet_compilation():
            sampler = model.fast_sampler()  # its constants (no parameters) enter the trace
            self._step = _trace(_SampleStep(sampler, observed=True), example)
            self._rollout = torch.jit.script(
                _Rollout(_trace(_SampleStep(sampler, False), example))
            )
            for _ in range(WARMUP_CALLS):
                self._step(*example)
                self._rollout(*example[:5], example[5][None].expand(2, -1, -1, -1), *example[6:])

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
        if current is None or current_mask is None:
            current, current_mask = _unobserved_frame(z)
        pose, h, c = self._step(
            history,
            history_mask,
            controls,
            state.h.contiguous(),
            state.c.contiguous(),
            z,
            current,
            current_mask,
        )
        return pose, FlowState(h, c)

    @torch.inference_mode()
    def rollout(
        self,
        history: torch.Tensor,
        history_mask: torch.Tensor,
        controls: torch.Tensor,
        state: FlowState,
        z: torch.Tensor,
    ) -> tuple[torch.Tensor, FlowState]:
        """``z (H, B, V, 3)`` -> H frames ``(B, H, V, 3)`` sampled in a row, none observed,
        each fed back as history, the last control held; and the state after the last."""
        poses, h, c = self._rollout(
            history,
            history_mask,
            controls,
            state.h.contiguous(),
            state.c.contiguous(),
            z,
            *_unobserved_frame(z[0]),
        )
        return poses, FlowState(h, c)
