"""The traced sampling step (core/traced.py) gives the eager numbers: every variant, any batch."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from test_model import HISTORY, tiny_model

from graph_motion_glow_ros.core.completion import CompletionConfig, StreamingCompleter
from graph_motion_glow_ros.core.model import VARIANTS
from graph_motion_glow_ros.core.representation import Clip, to_world
from graph_motion_glow_ros.core.traced import TRACE_BATCH, TracedSampleStep

pytestmark = pytest.mark.usefixtures("single_torch_thread")


def step_inputs(model, batch: int, seed: int = 3) -> dict[str, torch.Tensor]:
    generator = torch.Generator().manual_seed(seed)
    state = model.initial_state(batch)
    state.h.normal_(generator=generator)
    state.c.normal_(generator=generator)
    return {
        "history": torch.randn((batch, HISTORY, 21, 3), generator=generator),
        "history_mask": torch.rand((batch, HISTORY, 21), generator=generator) > 0.3,
        "controls": torch.randn((batch, HISTORY + 1, 3), generator=generator),
        "state": state,
        "z": torch.randn((batch, 21, 3), generator=generator),
        "current": torch.randn((batch, 21, 3), generator=generator),
        "current_mask": torch.rand((batch, 21), generator=generator) > 0.5,
    }


@pytest.mark.parametrize("conditioned", [False, True])
@pytest.mark.parametrize("variant", VARIANTS)
def test_traced_step_equals_eager_at_any_batch(variant: str, conditioned: bool) -> None:
    model = tiny_model(variant, mask_aware=True, condition_on_current=conditioned)
    traced = TracedSampleStep(model)
    for batch in (1, TRACE_BATCH + 1):
        inputs = step_inputs(model, batch)
        if not conditioned:
            inputs.pop("current"), inputs.pop("current_mask")
        with torch.inference_mode():
            expected, expected_state = model.sample_step(**inputs, fast=False)
        pose, state = traced(**inputs)
        assert pose.shape == (batch, 21, 3)
        torch.testing.assert_close(pose, expected, atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(state.h, expected_state.h, atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(state.c, expected_state.c, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("variant", VARIANTS)
def test_draws_sharing_a_frame_condition_equal_the_repeated_inputs(variant: str) -> None:
    """Inputs of N frames with N·r latents and states: each frame's condition is computed once for
    its r adjacent draws, with the numbers of inputs repeated r times (traced and fast alike)."""
    model = tiny_model(variant, mask_aware=True, condition_on_current=True)
    frames, draws = 2, 3
    shared = step_inputs(model, frames)
    full = step_inputs(model, frames * draws, seed=4)
    repeated = {
        name: shared[name].repeat_interleave(draws, 0)
        for name in ("history", "history_mask", "controls", "current", "current_mask")
    }
    with torch.inference_mode():
        expected, expected_state = model.sample_step(
            **repeated, state=full["state"], z=full["z"], fast=False
        )
        fast, _ = model.sample_step(
            **{name: shared[name] for name in repeated}, state=full["state"], z=full["z"]
        )
    few = {name: shared[name] for name in repeated}
    pose, state = TracedSampleStep(model)(**few, state=full["state"], z=full["z"])
    assert pose.shape == (frames * draws, 21, 3)
    torch.testing.assert_close(fast, expected, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(pose, expected, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(state.h, expected_state.h, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("conditioned", [False, True])
def test_traced_rollout_equals_eager_loop(conditioned: bool) -> None:
    model = tiny_model("stmg", mask_aware=True, condition_on_current=conditioned)
    inputs = step_inputs(model, 3)
    z = torch.randn((4, 3, 21, 3), generator=torch.Generator().manual_seed(5))
    history, mask, controls, state = (
        inputs["history"],
        inputs["history_mask"],
        inputs["controls"],
        inputs["state"],
    )
    poses, final = TracedSampleStep(model).rollout(history, mask, controls, state, z)
    expected = []
    with torch.inference_mode():
        for latent in z:
            pose, state = model.sample_step(history, mask, controls, state, z=latent, fast=False)
            expected.append(pose)
            history = torch.cat([history[:, 1:], pose[:, None]], dim=1)
            mask = torch.cat([mask[:, 1:], torch.ones_like(mask[:, :1])], dim=1)
            controls = torch.cat([controls[:, 1:], controls[:, -1:]], dim=1)
    assert poses.shape == (3, 4, 21, 3)
    torch.testing.assert_close(poses, torch.stack(expected, dim=1), atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(final.h, state.h, atol=1e-5, rtol=1e-5)


def test_traced_step_without_current_observes_nothing() -> None:
    model = tiny_model("stmg", condition_on_current=True)
    inputs = step_inputs(model, 2)
    inputs.pop("current"), inputs.pop("current_mask")
    with torch.inference_mode():
        expected, _ = model.sample_step(**inputs)
    torch.testing.assert_close(
        TracedSampleStep(model)(**inputs)[0], expected, atol=1e-5, rtol=1e-5
    )


def test_tracing_leaves_the_model_trainable() -> None:
    model = tiny_model("stmg")
    model.steps[0].actnorm.bias.requires_grad_(False)
    before = {name: p.requires_grad for name, p in model.named_parameters()}
    TracedSampleStep(model)
    assert {name: p.requires_grad for name, p in model.named_parameters()} == before


def test_streaming_completer_traced_equals_eager(
    fixture_clips: list[Clip], tiny_checkpoint: Path
) -> None:
    world = to_world(fixture_clips[0])[:12]
    mask = np.ones(21, dtype=bool)
    mask[[14, 15, 16, 17]] = False  # right arm
    results = {}
    for traced in (False, True):
        completer = StreamingCompleter.from_checkpoint(
            tiny_checkpoint, CompletionConfig(traced=traced)
        )
        results[traced] = [
            completer.tick(np.where(mask[:, None], frame, np.nan), mask) for frame in world
        ]
    for eager, traced in zip(results[False], results[True]):
        np.testing.assert_allclose(traced.completed, eager.completed, atol=1e-4)
        np.testing.assert_allclose(traced.futures, eager.futures, atol=1e-4)
