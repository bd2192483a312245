"""MotionFlow (core/model.py): configs, presets, invertibility, exact likelihood, state, sampling.

Also the fast sampler (core/fast_sampler.py) against the eager modules, and generation and
reconstruction (core/generation.py).
"""

from __future__ import annotations

import math

import pytest
import torch
from flow_checks import brute_force_log_det
from torch import nn

from graph_motion_glow_ros.core.generation import generate, reconstruct_history
from graph_motion_glow_ros.core.graph import GraphConv
from graph_motion_glow_ros.core.model import (
    VARIANTS,
    FlowState,
    ModelConfig,
    MotionFlow,
    parse_graph_scales,
    standard_normal_log_prob,
)
from graph_motion_glow_ros.core.skeleton import Skeleton

SKELETON = Skeleton.load("bandai21")
HISTORY = 4


pytestmark = pytest.mark.usefixtures("single_torch_thread")


def tiny_config(variant: str, **overrides) -> ModelConfig:
    values = dict(
        variant=variant,
        num_steps=3,
        lstm_hidden=8,
        graph_scales=[1, 2, 3],
        gcn_hidden=2,
        history_len=HISTORY,
        history_hidden=4,
        history_layers=2,
        history_features=6,
        temporal_kernel=3,
    )
    values.update(overrides)
    return ModelConfig(**values)


def tiny_model(variant: str, seed: int = 0, perturb: bool = True, **overrides) -> MotionFlow:
    """A tiny model with non-trivial ActNorm and non-zero couplings (zero-init perturbed)."""
    torch.manual_seed(seed)
    model = MotionFlow(tiny_config(variant, **overrides), SKELETON.parents, SKELETON.centre).eval()
    if perturb:
        with torch.no_grad():
            for step in model.steps:
                step.actnorm.bias.normal_(std=0.3)
                step.actnorm.log_scale.normal_(std=0.3)
                step.coupling.network.output.weight.normal_(std=0.3)
                step.coupling.network.output.bias.normal_(std=0.3)
    return model


def random_inputs(batch: int, frames: int, seed: int = 1):
    generator = torch.Generator().manual_seed(seed)
    poses = torch.randn((batch, frames, 21, 3), generator=generator)
    controls = torch.randn((batch, frames, 3), generator=generator)
    mask = torch.rand((batch, frames, 21), generator=generator) > 0.3
    return poses, controls, mask


def smooth_clip(frames: int) -> tuple[torch.Tensor, torch.Tensor]:
    """A deterministic walking-like clip: each coordinate a sinusoid with its own phase, 20 fps."""
    t = torch.arange(frames, dtype=torch.float32)[:, None, None] / 20.0
    joint = torch.arange(21, dtype=torch.float32)[None, :, None]
    axis = torch.arange(3, dtype=torch.float32)[None, None, :]
    poses = torch.sin(2 * math.pi * 1.2 * t + 0.3 * joint + 1.1 * axis) + 0.1 * joint / 21
    controls = torch.stack(
        [torch.full((frames,), 1.0), 0.2 * torch.sin(t[:, 0, 0]), torch.zeros(frames)], -1
    )
    return poses, controls


# ---------------------------------------------------------------------------- configs and presets
def test_graph_scales_compact_spec() -> None:
    assert parse_graph_scales("1x10,2x4,3x2", 16) == (1,) * 10 + (2,) * 4 + (3,) * 2
    assert parse_graph_scales(["1x2", 3], 3) == (1, 1, 3)
    assert parse_graph_scales(2, 4) == (2, 2, 2, 2)
    with pytest.raises(ValueError, match="bad graph_scales item"):
        parse_graph_scales("1y3", 2)


@pytest.mark.parametrize("preset", ["paper", "realtime"])
@pytest.mark.parametrize("variant", VARIANTS)
def test_presets_load_for_every_variant(preset: str, variant: str) -> None:
    config = ModelConfig.from_preset(preset, variant)
    assert config.variant == variant and config.num_joints == 21 and config.history_len == 10
    assert config.lstm_layers == 2
    assert config.temporal_kernel == (
        1 if variant == "smg" else 9 if preset == "paper" else config.temporal_kernel
    )
    assert ModelConfig.from_dict(config.to_dict()) == config


def test_paper_preset_follows_the_paper() -> None:
    config = ModelConfig.from_preset("paper", "stmg")
    assert (config.num_steps, config.lstm_hidden, config.temporal_kernel) == (16, 512, 9)
    assert config.graph_scales == (1,) * 10 + (2,) * 4 + (3,) * 2


def test_preset_overrides_and_errors(tmp_path) -> None:
    assert ModelConfig.from_preset("realtime", "stmg", mask_aware=True).mask_aware
    with pytest.raises(ValueError, match="realtime.yaml.*unknown keys"):
        ModelConfig.from_preset("realtime", "stmg", hidden=3)
    with pytest.raises(FileNotFoundError, match="no-such-preset"):
        ModelConfig.from_preset("no-such-preset", "stmg")
    with pytest.raises(ValueError, match="variant"):
        ModelConfig(variant="glow")
    with pytest.raises(ValueError, match="graph_scales gives 2 scales for 3 steps"):
        ModelConfig(num_steps=3, graph_scales=[1, 2])
    bad = tmp_path / "bad.yaml"
    bad.write_text("- a list\n")
    with pytest.raises(ValueError, match="bad.yaml"):
        ModelConfig.from_preset(bad, "stmg")


def test_smg_differs_from_stmg_only_in_the_temporal_kernel() -> None:
    stmg, smg = tiny_config("stmg", temporal_kernel=5), tiny_config("smg", temporal_kernel=5)
    differing = {k for k, v in stmg.to_dict().items() if smg.to_dict()[k] != v}
    assert differing == {"variant", "temporal_kernel"} and smg.temporal_kernel == 1

    def shapes(model: MotionFlow) -> dict[str, tuple[int, ...]]:
        return {k: tuple(v.shape) for k, v in model.state_dict().items()}

    a = shapes(MotionFlow(stmg, SKELETON.parents, SKELETON.centre))
    b = shapes(MotionFlow(smg, SKELETON.parents, SKELETON.centre))
    assert a.keys() == b.keys()
    assert {k for k in a if a[k] != b[k]} == {
        f"encoder.layers.{i}.temporal.weight" for i in range(2)
    }


def test_mg_has_no_graph_modules_and_stmg_has_them() -> None:
    assert not any(isinstance(m, GraphConv) for m in tiny_model("mg").modules())
    assert tiny_model("mg").encoder is None
    graph_convs = [m for m in tiny_model("stmg").modules() if isinstance(m, GraphConv)]
    assert len(graph_convs) == 3 + 2  # one S-GCN per coupling, one per ST-GCN layer
    scales = [
        m.adjacency.shape[0]
        for m in tiny_model("stmg").steps.modules()
        if isinstance(m, GraphConv)
    ]
    assert scales == [3, 5, 7]  # 1 + 2D subsets for D = 1, 2, 3


@pytest.mark.parametrize("variant", VARIANTS)
def test_no_batch_norm_anywhere(variant: str) -> None:
    for config in (tiny_config(variant), ModelConfig.from_preset("realtime", variant)):
        model = MotionFlow(config, SKELETON.parents, SKELETON.centre)
        assert not any(isinstance(m, nn.modules.batchnorm._BatchNorm) for m in model.modules())


def test_mismatched_skeleton_is_rejected() -> None:
    with pytest.raises(ValueError, match="21 joints but the skeleton has 3"):
        MotionFlow(ModelConfig(), [-1, 0, 1], 0)


# ---------------------------------------------------------------------------- exactness
CASES = [
    pytest.param(variant, flags, id=f"{variant}-{name}")
    for variant in VARIANTS
    for name, flags in (
        ("plain", {}),
        ("mask-current", {"mask_aware": True, "condition_on_current": True}),
    )
]


@pytest.mark.parametrize("variant, flags", CASES)
def test_inverse_of_forward_recovers_the_pose(variant: str, flags: dict) -> None:
    model = tiny_model(variant, **flags)
    poses, controls, mask = random_inputs(3, HISTORY + 1)
    args = (poses[:, :HISTORY], mask[:, :HISTORY], controls)
    for fast in (False, True):
        z, _, _ = model.encode_step(
            poses[:, HISTORY],
            *args,
            current=poses[:, HISTORY],
            current_mask=mask[:, HISTORY],
            fast=fast,
        )
        pose, _ = model.sample_step(
            *args, current=poses[:, HISTORY], current_mask=mask[:, HISTORY], z=z, fast=fast
        )
        torch.testing.assert_close(pose, poses[:, HISTORY], atol=1e-4, rtol=0)


@pytest.mark.parametrize("variant, flags", CASES)
def test_log_determinant_equals_the_brute_force_jacobian(variant: str, flags: dict) -> None:
    model = tiny_model(variant, **flags).double()
    poses, controls, mask = random_inputs(1, HISTORY + 1)
    poses, controls = poses.double(), controls.double()
    history, target = poses[:, :HISTORY], poses[0, HISTORY]
    state = model.initial_state(1)
    with torch.no_grad():
        for h in (state.h, state.c):
            h.normal_(std=0.5)

    def encode(pose: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, FlowState]:
        current = dict(current=poses[:, HISTORY], current_mask=mask[:, HISTORY])
        return model.encode_step(
            pose, history, mask[:, :HISTORY], controls, state, **current, fast=False
        )

    brute = brute_force_log_det(lambda v: encode(v.view(1, 21, 3))[0].flatten(), target.flatten())
    _, logdet, _ = encode(target[None])
    assert logdet.item() == pytest.approx(brute, abs=1e-3)
    assert abs(brute) > 1.0  # the check is not trivially 0 = 0


@pytest.mark.parametrize("variant", VARIANTS)
def test_log_prob_is_finite_and_has_one_value_per_target_frame(variant: str) -> None:
    model = tiny_model(variant)
    poses, controls, mask = random_inputs(2, HISTORY + 6)
    logp, state = model.log_prob(poses, controls, mask)
    assert logp.shape == (2, 6) and torch.isfinite(logp).all()
    assert state.h.shape == (3, 2, 2, 8)


@pytest.mark.parametrize("variant", ["stmg", "smg"])
def test_per_joint_log_likelihoods_sum_to_the_frames(variant: str) -> None:
    """The per-joint split of a frame's log-likelihood is exact: its terms sum to the frame's, and
    a joint's term moves most when that joint's value does."""
    model = tiny_model(variant, mask_aware=True, condition_on_current=True)
    poses, controls, mask = random_inputs(2, HISTORY + 3)
    current = torch.rand(mask.shape, generator=torch.Generator().manual_seed(5)) > 0.5
    whole, _ = model.log_prob(poses, controls, mask, current_mask=current)
    joints, _ = model.log_prob(poses, controls, mask, current_mask=current, per_joint=True)
    assert joints.shape == (2, 3, SKELETON.num_joints)
    torch.testing.assert_close(joints.sum(dim=-1), whole, atol=1e-4, rtol=1e-5)
    moved = poses.clone()
    moved[:, HISTORY:, 7] += 0.5
    shifted, _ = model.log_prob(moved, controls, mask, current_mask=current, per_joint=True)
    change = (shifted - joints).abs().mean(dim=(0, 1))
    assert int(change.argmax()) == 7


def test_per_joint_log_likelihoods_need_a_graph_variant() -> None:
    model = tiny_model("mg")
    poses, controls, mask = random_inputs(1, HISTORY + 2)
    with pytest.raises(ValueError, match="graph variant"):
        model.log_prob(poses, controls, mask, per_joint=True)


@pytest.mark.parametrize("variant", VARIANTS)
def test_log_prob_does_not_depend_on_batch_composition(variant: str) -> None:
    model = tiny_model(variant, mask_aware=True)
    poses, controls, mask = random_inputs(4, HISTORY + 5)
    together, _ = model.log_prob(poses, controls, mask)
    for index in range(4):
        alone, _ = model.log_prob(
            poses[index : index + 1], controls[index : index + 1], mask[index : index + 1]
        )
        torch.testing.assert_close(alone[0], together[index], atol=1e-4, rtol=1e-5)


@pytest.mark.parametrize("variant, flags", CASES)
def test_encoding_frame_by_frame_equals_teacher_forced_log_prob(variant: str, flags: dict) -> None:
    model = tiny_model(variant, **flags)
    frames = HISTORY + 5
    poses, controls, mask = random_inputs(2, frames)
    current_mask = torch.rand(mask.shape, generator=torch.Generator().manual_seed(3)) > 0.5
    logp, final = model.log_prob(poses, controls, mask, current_mask=current_mask)
    for fast in (False, True):
        state = model.initial_state(2)
        for t in range(HISTORY, frames):
            z, logdet, state = model.encode_step(
                poses[:, t],
                poses[:, t - HISTORY : t],
                mask[:, t - HISTORY : t],
                controls[:, t - HISTORY : t + 1],
                state,
                current=poses[:, t],
                current_mask=current_mask[:, t],
                fast=fast,
            )
            torch.testing.assert_close(
                standard_normal_log_prob(z) + logdet, logp[:, t - HISTORY], atol=1e-3, rtol=1e-5
            )
        torch.testing.assert_close(state.h, final.h, atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(state.c, final.c, atol=1e-5, rtol=1e-5)


def test_log_prob_continues_from_a_given_state() -> None:
    model = tiny_model("stmg")
    poses, controls, mask = random_inputs(2, HISTORY + 8)
    whole, _ = model.log_prob(poses, controls, mask)
    first, state = model.log_prob(
        poses[:, : HISTORY + 4], controls[:, : HISTORY + 4], mask[:, : HISTORY + 4]
    )
    second, _ = model.log_prob(poses[:, 4:], controls[:, 4:], mask[:, 4:], state=state)
    torch.testing.assert_close(torch.cat([first, second], 1), whole, atol=1e-4, rtol=1e-5)


# ---------------------------------------------------------------------------- sampling paths
@pytest.mark.parametrize("variant, flags", CASES)
def test_fast_path_equals_eager_path(variant: str, flags: dict) -> None:
    model = tiny_model(variant, **flags)
    poses, controls, mask = random_inputs(3, HISTORY + 1)
    state = model.initial_state(3)
    with torch.no_grad():
        state.h.normal_()
        state.c.normal_()
    z = torch.randn(3, 21, 3)
    args = (poses[:, :HISTORY], mask[:, :HISTORY], controls, state)
    kwargs = dict(current=poses[:, HISTORY], current_mask=mask[:, HISTORY], z=z)
    fast_pose, fast_state = model.sample_step(*args, fast=True, **kwargs)
    with torch.no_grad():
        eager_pose, eager_state = model.sample_step(*args, fast=False, **kwargs)
    torch.testing.assert_close(fast_pose, eager_pose, atol=1e-4, rtol=0)
    torch.testing.assert_close(fast_state.h, eager_state.h, atol=1e-5, rtol=0)
    torch.testing.assert_close(fast_state.c, eager_state.c, atol=1e-5, rtol=0)


def test_fast_sampler_is_rebuilt_when_parameters_change() -> None:
    model = tiny_model("stmg")
    poses, controls, mask = random_inputs(2, HISTORY)
    z = torch.randn(2, 21, 3)
    args = (poses, mask, controls[:, :HISTORY], None)
    model.sample_step(
        poses, mask, torch.randn(2, HISTORY + 1, 3), z=z
    )  # build and cache a sampler
    sampler = model.fast_sampler()
    assert model.fast_sampler() is sampler
    with torch.no_grad():
        model.steps[0].coupling.network.output.bias.add_(0.5)
        model.steps[1].invconv.log_abs_diag.add_(0.1)
    assert model.fast_sampler() is not sampler
    controls = torch.randn(2, HISTORY + 1, 3)
    fast, _ = model.sample_step(args[0], args[1], controls, z=z, fast=True)
    with torch.no_grad():
        eager, _ = model.sample_step(args[0], args[1], controls, z=z, fast=False)
    torch.testing.assert_close(fast, eager, atol=1e-4, rtol=0)


@pytest.mark.parametrize("variant", VARIANTS)
def test_generation_is_reproducible_with_a_seeded_generator(variant: str) -> None:
    model = tiny_model(variant)
    poses, controls, mask = random_inputs(2, HISTORY + 6)

    def run(seed: int, fast: bool = True) -> torch.Tensor:
        return generate(
            model,
            poses[:, :HISTORY],
            mask[:, :HISTORY],
            controls,
            generator=torch.Generator().manual_seed(seed),
            fast=fast,
        )

    first = run(7)
    assert first.shape == (2, 6, 21, 3) and torch.isfinite(first).all()
    torch.testing.assert_close(run(7), first, atol=0, rtol=0)
    torch.testing.assert_close(run(7, fast=False), first, atol=1e-4, rtol=0)
    assert not torch.allclose(run(8), first)


def test_temperature_scales_the_latent() -> None:
    model = tiny_model(
        "stmg", perturb=False
    )  # ActNorm identity, zero couplings: pose = W^-1 z / s
    poses, controls, mask = random_inputs(1, HISTORY + 1)
    args = (poses[:, :HISTORY], mask[:, :HISTORY], controls)
    cold, _ = model.sample_step(*args, temperature=0.0, generator=torch.Generator().manual_seed(0))
    assert cold.abs().max().item() == 0.0
    one, _ = model.sample_step(*args, temperature=1.0, generator=torch.Generator().manual_seed(0))
    half, _ = model.sample_step(*args, temperature=0.5, generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(half, 0.5 * one, atol=1e-5, rtol=1e-5)


def test_missing_history_markers_are_ignored_even_when_not_finite() -> None:
    model = tiny_model("stmg")
    poses, controls, mask = random_inputs(2, HISTORY + 1)
    history, history_mask = poses[:, :HISTORY], mask[:, :HISTORY]
    z = torch.randn(2, 21, 3)
    zeroed, _ = model.sample_step(
        history.masked_fill(~history_mask[..., None], 0.0), history_mask, controls, z=z
    )
    garbage, _ = model.sample_step(
        history.masked_fill(~history_mask[..., None], math.nan), history_mask, controls, z=z
    )
    torch.testing.assert_close(garbage, zeroed)
    full, _ = model.sample_step(history, None, controls, z=z)
    assert not torch.allclose(full, zeroed)


def test_mask_aware_model_sees_the_mask() -> None:
    model = tiny_model("stmg", mask_aware=True)
    poses, controls, _ = random_inputs(1, HISTORY + 1)
    zeros = torch.zeros_like(poses[:, :HISTORY])
    observed_zero = torch.ones(1, HISTORY, 21, dtype=torch.bool)
    a = model.condition(zeros, observed_zero, controls)
    b = model.condition(zeros, ~observed_zero, controls)
    assert not torch.allclose(a, b)


@pytest.mark.parametrize("variant", VARIANTS)
def test_condition_on_current_uses_the_observed_markers(variant: str) -> None:
    model = tiny_model(variant, condition_on_current=True)
    poses, controls, mask = random_inputs(2, HISTORY + 1)
    args = (poses[:, :HISTORY], mask[:, :HISTORY], controls)
    visible = torch.zeros(2, 21, dtype=torch.bool)
    visible[:, :10] = True
    z = torch.randn(2, 21, 3)
    base, _ = model.sample_step(*args, current=poses[:, HISTORY], current_mask=visible, z=z)
    hidden_changed = poses[:, HISTORY].clone()
    hidden_changed[:, 10:] += 5.0  # only unobserved joints change: no effect
    same, _ = model.sample_step(*args, current=hidden_changed, current_mask=visible, z=z)
    torch.testing.assert_close(same, base)
    seen_changed = poses[:, HISTORY].clone()
    seen_changed[:, :10] += 1.0
    moved, _ = model.sample_step(*args, current=seen_changed, current_mask=visible, z=z)
    assert not torch.allclose(moved, base)
    nothing, _ = model.sample_step(*args, z=z)  # no current frame = nothing observed
    none_visible, _ = model.sample_step(
        *args, current=poses[:, HISTORY], current_mask=torch.zeros_like(visible), z=z
    )
    torch.testing.assert_close(nothing, none_visible)


def test_batched_futures_from_a_repeated_state() -> None:
    model = tiny_model("stmg")
    poses, controls, mask = random_inputs(2, HISTORY + 3)
    _, state = model.log_prob(poses[:, : HISTORY + 1], controls[:, : HISTORY + 1])
    k = 3
    repeated = state.repeat_interleave(k)
    assert repeated.batch_size == 2 * k
    torch.testing.assert_close(repeated.select(k).h, state.select(1).h)
    futures = generate(
        model,
        poses[:, 1 : HISTORY + 1].repeat_interleave(k, 0),
        None,
        controls[:, 1:].repeat_interleave(k, 0),
        generator=torch.Generator().manual_seed(0),
        state=repeated,
    )
    assert futures.shape == (2 * k, 2, 21, 3)
    assert not torch.allclose(futures[0], futures[1])  # independent samples per copy
    assert isinstance(state.detach(), FlowState)


@pytest.mark.parametrize("variant", ["stmg", "mg"])
def test_reconstruction_fills_only_the_missing_markers(variant: str) -> None:
    model = tiny_model(variant, condition_on_current=True)
    poses, controls, _ = random_inputs(2, 3 * HISTORY)
    mask = torch.ones(2, HISTORY, 21, dtype=torch.bool)
    mask[:, :, [18, 19, 20]] = False  # right arm missing
    history = poses[:, :HISTORY].masked_fill(~mask[..., None], math.nan)
    reconstructed, generated = reconstruct_history(
        model,
        history,
        mask,
        controls,
        controls.flip(1),
        generator=torch.Generator().manual_seed(0),
    )
    assert generated.shape == (2, 2 * HISTORY, 21, 3)
    assert torch.isfinite(reconstructed).all()
    torch.testing.assert_close(reconstructed[mask], poses[:, :HISTORY][mask], atol=0, rtol=0)
    eager, _ = reconstruct_history(
        model,
        history,
        mask,
        controls,
        controls.flip(1),
        generator=torch.Generator().manual_seed(0),
        fast=False,
    )
    torch.testing.assert_close(eager, reconstructed, atol=1e-4, rtol=0)
    with pytest.raises(ValueError, match="N >= history_len"):
        reconstruct_history(
            model, history, mask, controls[:, : HISTORY + 2], controls[:, : HISTORY + 2].flip(1)
        )


# ---------------------------------------------------------------------------- training signal
def test_actnorm_initialises_on_the_first_training_log_prob() -> None:
    model = tiny_model("stmg", perturb=False).train()
    poses, controls = smooth_clip(HISTORY + 20)
    assert not any(bool(step.actnorm.initialised) for step in model.steps)
    with torch.no_grad():
        model.log_prob(poses[None], controls[None])
    assert all(bool(step.actnorm.initialised) for step in model.steps)


@pytest.mark.parametrize("variant", VARIANTS)
def test_a_few_adam_steps_raise_the_likelihood_of_a_deterministic_clip(variant: str) -> None:
    torch.manual_seed(0)
    model = MotionFlow(tiny_config(variant), SKELETON.parents, SKELETON.centre).train()
    poses, controls = smooth_clip(HISTORY + 24)
    batch = (poses[None], controls[None])
    with torch.no_grad():
        model.log_prob(*batch)  # ActNorm initialisation
    optimiser = torch.optim.Adam(model.parameters(), lr=3e-3)
    initial = -model.log_prob(*batch)[0].mean().item()
    for _ in range(25):
        loss = -model.log_prob(*batch)[0].mean()
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    final = -model.log_prob(*batch)[0].mean().item()
    assert final < initial - 15.0  # nats per frame
