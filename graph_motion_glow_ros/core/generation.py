"""Generation and the paper's time-reversal reconstruction as functions over a ``MotionFlow``.

Both run the flow one frame at a time through ``MotionFlow.sample_step`` and ``encode_step``;
``fast`` selects the fused :class:`~graph_motion_glow_ros.core.fast_sampler.FastSampler` (default)
or the eager modules. Inputs are standardised and time-major as everywhere in the model.
"""

from __future__ import annotations

import torch

from graph_motion_glow_ros.core.fast_sampler import fast_mode
from graph_motion_glow_ros.core.model import FlowState, MotionFlow


def _shift_in(window: torch.Tensor, frame: torch.Tensor) -> torch.Tensor:
    """window (B, T, ...) without its first frame, then frame (B, ...) appended."""
    return torch.cat([window[:, 1:], frame[:, None]], dim=1)


def generate(
    model: MotionFlow,
    seed_poses: torch.Tensor,
    seed_mask: torch.Tensor | None,
    controls: torch.Tensor,
    temperature: float = 1.0,
    generator: torch.Generator | None = None,
    state: FlowState | None = None,
    *,
    fast: bool = True,
) -> torch.Tensor:
    """Autoregressive generation: seed (B, Th, V, 3), controls (B, Th + N, 3) -> (B, N, V, 3).

    ``seed_mask`` (B, Th, V) or None (all observed). Every sample is fed back as a fully observed
    history frame, ``z ~ N(0, temperature^2 I)`` drawn with ``generator``; ``state`` defaults to
    zeros.
    """
    th = model.config.history_len
    horizon = controls.shape[1] - th
    if seed_poses.shape[1] != th or horizon < 0:
        raise ValueError(
            f"generate needs a {th}-frame seed and {th} + N controls, got "
            f"{seed_poses.shape[1]} and {controls.shape[1]}"
        )
    with fast_mode(fast):
        history = seed_poses
        mask = torch.ones(seed_poses.shape[:3], dtype=torch.bool, device=seed_poses.device)
        mask = mask if seed_mask is None else seed_mask
        observed = torch.ones_like(mask[:, :1])
        frames = []
        for n in range(horizon):
            pose, state = model.sample_step(
                history,
                mask,
                controls[:, n : n + th + 1],
                state,
                temperature,
                generator=generator,
                fast=fast,
            )
            frames.append(pose)
            history = _shift_in(history, pose)
            mask = torch.cat([mask[:, 1:], observed], dim=1)
        if not frames:
            return seed_poses.new_zeros((seed_poses.shape[0], 0, *seed_poses.shape[2:]))
        return torch.stack(frames, dim=1)


def reconstruct_history(
    model: MotionFlow,
    history: torch.Tensor,
    history_mask: torch.Tensor,
    controls: torch.Tensor,
    reversed_controls: torch.Tensor,
    temperature: float = 1.0,
    generator: torch.Generator | None = None,
    *,
    fast: bool = True,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The paper's time-reversal reconstruction of the missing markers of a history.

    history (B, Th, V, 3) with history_mask (B, Th, V); controls (B, Th + N, 3) for the history
    and N >= Th future frames; reversed_controls (B, Th + N, 3): the controls of the time-reversed
    sequence (reversed frame k = forward frame Th + N - 1 - k), computed by the caller from the
    root path.

    1. generate the N future frames forward from the masked history;
    2. reverse them in time, encode the reversed frames after the first Th to warm a fresh state;
    3. sample the Th reversed-past frames (with ``condition_on_current`` conditioned on each
       frame's observed markers);
    4. keep observed markers, fill the missing ones from the backward samples.

    Returns (reconstructed history (B, Th, V, 3), generated future (B, N, V, 3)).
    """
    th = model.config.history_len
    horizon = controls.shape[1] - th
    if horizon < th:
        raise ValueError(
            f"reconstruction needs N >= history_len={th} future controls, got N={horizon}"
        )
    if reversed_controls.shape != controls.shape:
        raise ValueError(
            f"reversed_controls {tuple(reversed_controls.shape)} != "
            f"controls {tuple(controls.shape)}"
        )
    generated = generate(model, history, history_mask, controls, temperature, generator, fast=fast)
    with fast_mode(fast):
        backward = generated.flip(1)
        state = _encode_reversed(model, backward, reversed_controls, fast)
        window = backward[:, horizon - th :]
        window_mask = torch.ones(window.shape[:3], dtype=torch.bool, device=window.device)
        past = []
        for j in range(th):
            k = horizon + j
            frame = th - 1 - j  # forward index of the history frame sampled now
            pose, state = model.sample_step(
                window, window_mask, reversed_controls[:, k - th : k + 1], state, temperature,
                history[:, frame], history_mask[:, frame], generator, fast=fast,
            )  # fmt: skip
            past.append(pose)
            window = _shift_in(window, pose)
        filled = torch.stack(past[::-1], dim=1)
        return torch.where(history_mask[..., None], history, filled), generated


def _encode_reversed(
    model: MotionFlow, backward: torch.Tensor, reversed_controls: torch.Tensor, fast: bool
) -> FlowState | None:
    """The state after encoding the time-reversed frames ``backward (B, N, V, 3)`` after Th."""
    th = model.config.history_len
    observed = torch.ones(backward.shape[:3], dtype=torch.bool, device=backward.device)
    state = None
    for k in range(th, backward.shape[1]):
        _, _, state = model.encode_step(
            backward[:, k], backward[:, k - th : k], observed[:, k - th : k],
            reversed_controls[:, k - th : k + 1], state, fast=fast,
        )  # fmt: skip
    return state
