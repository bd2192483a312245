"""Streaming completion (core/completion.py) and its offline runs (core/stream_eval.py), ROS-free,
with the tiny untrained STMG checkpoint of ``model_fixtures`` and real clips."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from graph_motion_glow_ros.core import completion, representation
from graph_motion_glow_ros.core.baseline_fillers import (
    ConstantVelocityFiller,
    HoldLastFiller,
    LinearFiller,
)
from graph_motion_glow_ros.core.baselines import RidgeCompletion
from graph_motion_glow_ros.core.checkpoint import read_payload, save_atomic
from graph_motion_glow_ros.core.completion import (
    CompletionConfig,
    ModelLoadError,
    StreamingCompleter,
    TickResult,
    align_ground_plane,
)
from graph_motion_glow_ros.core.future_control import LearnedControl
from graph_motion_glow_ros.core.representation import (
    Clip,
    RootFrameEstimator,
    local_to_world,
    to_world,
)
from graph_motion_glow_ros.core.skeleton import Skeleton
from graph_motion_glow_ros.core.stream_eval import (
    evaluate_streams,
    pooled_metrics,
    stream_clip,
)
from graph_motion_glow_ros.core.traced import eager_rollout

SKELETON = Skeleton.load()
RA = list(SKELETON.missing_sets["RA"])
HIPS = SKELETON.hips


@pytest.fixture()
def completer(tiny_checkpoint: Path) -> StreamingCompleter:
    config = CompletionConfig(num_candidates=8, num_futures=3, horizon=4, lost_after_s=0.25)
    return StreamingCompleter.from_checkpoint(tiny_checkpoint, config, device="cpu")


@pytest.fixture(scope="module")
def walk(fixture_clips: list[Clip]) -> tuple[Clip, np.ndarray]:
    """The walking clip and its world joints (T, V, 3)."""
    return fixture_clips[0], to_world(fixture_clips[0])


def observe(world: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """World joints with the unobserved ones NaN."""
    return np.where(mask[:, None], world, np.nan)


def assert_finite(result: TickResult) -> None:
    for name in (
        "completed",
        "uncertainty",
        "futures",
        "future_mean",
        "estimated_control",
        "root",
    ):
        assert np.isfinite(getattr(result, name)).all(), name


def in_root_frame(world: np.ndarray, root: np.ndarray) -> np.ndarray:
    """World joints (V, 3) in the frame of ``root`` = (x, y, yaw), written out by hand: the
    horizontal offset from the root rotated by -yaw, heights unchanged."""
    c, s = math.cos(root[2]), math.sin(root[2])
    dx, dy = world[:, 0] - root[0], world[:, 1] - root[1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy, world[:, 2]], axis=1)


# ----------------------------------------------------------------------------- one tick


def test_observed_joints_pass_through_exactly_and_nothing_is_nan(
    completer: StreamingCompleter, walk: tuple[Clip, np.ndarray]
) -> None:
    _, world = walk
    rng = np.random.default_rng(0)
    for t in range(30):
        mask = rng.random(21) > 0.3
        mask[RA] = False
        mask[HIPS] = t % 2 == 0  # hips missing now and then: the aligned root frame
        result = completer.tick(observe(world[t], mask), mask)
        assert_finite(result)
        assert np.array_equal(result.observed, mask)
        assert np.abs(result.completed[mask] - world[t][mask]).max() < 1e-9
        assert (result.uncertainty[mask] == 0).all() and (result.uncertainty >= 0).all()
        assert np.abs(result.local - in_root_frame(result.completed, result.root)).max() < 1e-9


def test_observed_joints_pass_through_before_any_facing_is_seen(
    completer: StreamingCompleter, walk: tuple[Clip, np.ndarray]
) -> None:
    _, world = walk
    mask = np.zeros(21, dtype=bool)
    mask[[HIPS, 9, 10, 12]] = True  # spine and head: no left/right pair, so no facing direction
    first = completer.tick(observe(world[0], mask), mask)
    assert_finite(first)
    assert (
        np.array_equal(first.observed, mask)
        and np.abs(first.completed[mask] - world[0][mask]).max() < 1e-9
    )
    # near the body
    assert np.linalg.norm(first.completed[~mask, :2] - world[0][HIPS, :2], axis=1).max() < 1.5
    assert not first.predicted_only
    # the facing appears: a proper root frame
    second = completer.tick(world[1], np.ones(21, dtype=bool))
    assert np.allclose(second.root, RootFrameEstimator(SKELETON, completer.fps).update(world[1]))


def test_garbage_in_gives_finite_output(
    completer: StreamingCompleter, walk: tuple[Clip, np.ndarray]
) -> None:
    _, world = walk
    for t in range(5):
        completer.tick(world[t], np.ones(21, dtype=bool))
    positions = world[5].copy()
    positions[[2, 7]] = np.nan  # claimed observed, but NaN: treated as missing
    positions[4] = np.inf
    mask = np.ones(21, dtype=bool)
    result = completer.tick(positions, mask, control=np.array([np.nan, 0.0, 0.0]))
    assert_finite(result)
    assert not result.observed[[2, 4, 7]].any() and result.observed.sum() == 18


def test_state_and_ring_buffer_advance(
    completer: StreamingCompleter, walk: tuple[Clip, np.ndarray]
) -> None:
    _, world = walk
    filler = completer.filler
    assert not filler.state.h.any()
    mask = np.ones(21, dtype=bool)
    mask[RA] = False
    states = []
    for t in range(12):
        result = completer.tick(observe(world[t], mask), mask)
        states.append(filler.state.h.clone())
        assert len(completer.history.poses) == min(t + 1, completer.history.length)
        # the completed frame enters the buffer in its root frame: the observation and the fills
        expected = np.where(mask[:, None], world[t], result.completed)
        buffered = completer.history.poses[-1]
        assert np.abs(buffered - in_root_frame(expected, result.root)).max() < 1e-9
        # with what was observed, not what was filled
        assert np.array_equal(completer.history.masks[-1], mask)
    assert all(not torch.equal(a, b) for a, b in zip(states, states[1:]))


def test_every_candidate_goes_on_from_its_own_recurrent_state(
    completer: StreamingCompleter, walk: tuple[Clip, np.ndarray], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Particles: a tick draws candidate i from particle i's state and keeps every draw's state
    (none is chosen), and the futures go on from distinct particles."""
    _, world = walk
    filler, particles = completer.filler, completer.config.num_candidates
    assert filler.state.batch_size == particles and not filler.state.h.any()
    calls = []
    draw = filler._sample

    def recorded(inputs, state, temperature, draws):
        samples, states = draw(inputs, state, temperature, draws)
        calls.append((state, states))
        return samples, states

    monkeypatch.setattr(filler, "_sample", recorded)
    mask = np.ones(21, dtype=bool)
    mask[RA] = False
    for t in range(6):
        before = filler.state
        completer.tick(observe(world[t], mask), mask, num_futures=0)
        drawn_from, drawn = calls[-1]
        assert torch.equal(drawn_from.h, before.h) and torch.equal(drawn_from.c, before.c)
        assert torch.equal(filler.state.h, drawn.h) and filler.state.batch_size == particles
    flat = filler.state.h.permute(2, 0, 1, 3).reshape(particles, -1)
    assert (torch.cdist(flat, flat) + torch.eye(particles)).min() > 0  # no two alike

    rollouts = []
    monkeypatch.setattr(filler, "traced", None)
    monkeypatch.setattr(
        "graph_motion_glow_ros.core.fillers.eager_rollout",
        lambda model, *inputs: rollouts.append(inputs[3]) or eager_rollout(model, *inputs),
    )
    filler.futures(completer.history, np.zeros(3), particles + 2, 2)
    expected = filler.state.select(torch.arange(particles + 2) % particles)
    assert torch.equal(rollouts[0].h, expected.h)


def test_futures_are_drawn_in_antithetic_pairs(
    tiny_checkpoint: Path, walk: tuple[Clip, np.ndarray], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Sample k + K/2 rolls out the negated noise of sample k (K = 5: pairs 0-2 and 1-3, the last
    one alone); with ``antithetic_futures`` off the halves are independent draws."""
    from graph_motion_glow_ros.core import fillers

    noises = []

    def recording_rollout(*args: torch.Tensor) -> tuple[torch.Tensor, object]:
        noises.append(args[-1].clone())  # z (H, K, V, 3)
        return eager_rollout(*args)

    monkeypatch.setattr(fillers, "eager_rollout", recording_rollout)
    _, world = walk
    for antithetic in (True, False):
        config = CompletionConfig(
            num_candidates=4, num_futures=5, horizon=3, traced=False, antithetic_futures=antithetic
        )
        completer = StreamingCompleter.from_checkpoint(tiny_checkpoint, config, device="cpu")
        completer.tick(world[0], np.ones(21, dtype=bool))
    paired, independent = noises
    assert paired.shape == (3, 5, 21, 3)
    assert torch.equal(paired[:, 2:4], -paired[:, :2])
    assert not torch.equal(paired[:, 4], -paired[:, 0]) and not torch.equal(
        paired[:, 4], paired[:, 0]
    )
    assert (independent[:, 2:4] + independent[:, :2]).abs().min() > 0


@pytest.mark.parametrize("count", [0, 1, 5])
def test_futures_have_shape_k_h_v_3(
    tiny_checkpoint: Path, walk: tuple[Clip, np.ndarray], count: int
) -> None:
    completer = StreamingCompleter.from_checkpoint(
        tiny_checkpoint,
        CompletionConfig(num_candidates=4, num_futures=count, horizon=6),
        device="cpu",
    )
    _, world = walk
    for t in range(3):
        result = completer.tick(world[t], np.ones(21, dtype=bool))
    assert result.futures.shape == (count, 6, 21, 3)
    assert result.future_mean.shape == (6, 21, 3)
    if count == 0:  # nothing sampled: the mean future holds the completed pose
        assert np.array_equal(result.future_mean, np.repeat(result.completed[None], 6, axis=0))
    else:
        assert np.allclose(result.future_mean, result.futures.mean(axis=0))
    assert completer.tick(world[3], np.ones(21, dtype=bool), num_futures=2).futures.shape == (
        2,
        6,
        21,
        3,
    )


@pytest.mark.parametrize("forward, left", [(1.0, 0.0), (0.0, 1.0)])
def test_futures_follow_the_commanded_control(
    completer: StreamingCompleter, walk: tuple[Clip, np.ndarray], forward: float, left: float
) -> None:
    """The futures' root frames follow the held control: the hips (root-local x, y ~ 0 in the
    training data, so the flow's samples keep them there) move on a straight line along the root's
    facing (forward) or its left, 1 m/s x 0.05 s per future frame."""
    _, world = walk
    control = np.array([forward, left, 0.0])
    for t in range(5):
        result = completer.tick(world[t], np.ones(21, dtype=bool), control=control)
    x, y, yaw = result.root
    heading = np.array([math.cos(yaw), math.sin(yaw)])
    leftward = np.array([-math.sin(yaw), math.cos(yaw)])
    steps = 0.05 * np.arange(1, completer.config.horizon + 1)[:, None]  # metres after h + 1 frames
    expected = np.array([x, y]) + steps * (forward * heading + left * leftward)
    assert np.abs(result.futures[:, :, HIPS, :2] - expected[None]).max() < 0.02


def test_each_future_holds_its_own_deviation_from_the_command_in_antithetic_pairs(
    tiny_checkpoint: Path, walk: tuple[Clip, np.ndarray], monkeypatch: pytest.MonkeyPatch
) -> None:
    """With ``future_control_spread`` every future's root goes along its own control, drawn
    about the command: the flow is conditioned on it, the hips follow its dead-reckoned path,
    and future k + K/2 holds the command minus future k's deviation, so the controls average
    to the command."""
    from graph_motion_glow_ros.core import fillers

    conditioned = []

    def recording_rollout(*args: torch.Tensor) -> tuple[torch.Tensor, object]:
        conditioned.append(args[3][:, -1].clone())  # each future's control (K, 3), standardised
        return eager_rollout(*args)

    monkeypatch.setattr(fillers, "eager_rollout", recording_rollout)
    spread = (0.2, 0.1, 0.3)
    config = CompletionConfig(
        num_candidates=4, num_futures=4, horizon=5, traced=False, future_control_spread=spread
    )
    completer = StreamingCompleter.from_checkpoint(tiny_checkpoint, config, device="cpu")
    _, world = walk
    command = np.array([1.0, 0.0, 0.5])
    for t in range(5):
        result = completer.tick(world[t], np.ones(21, dtype=bool), control=command)
    # each future's control in the training body, then the performer's (its estimated body)
    canonical = completer.filler.standardiser.denormalise_controls(conditioned[-1].numpy())
    controls = completer.tick_frame.body.control_to_performer(canonical)
    deviations = controls - command
    assert np.allclose(deviations[2:], -deviations[:2], atol=1e-5)
    assert np.allclose(controls.mean(axis=0), command, atol=1e-5)
    assert (np.abs(deviations[:2]).max(axis=0) > 1e-3).all()  # every component deviates
    for k, control in enumerate(controls):
        path = representation.integrate_controls(
            np.repeat(control[None], 6, axis=0), 20.0, result.root
        )
        assert np.abs(result.futures[k, :, HIPS, :2] - path[1:, :2]).max() < 0.02
    with pytest.raises(ValueError, match="future_control_spread"):
        CompletionConfig(future_control_spread=(0.1, -0.1, 0.0)).control_spread()


def test_futures_without_a_control_hold_the_roots_mean_motion(
    tiny_checkpoint: Path, walk: tuple[Clip, np.ndarray]
) -> None:
    """Without a given control the futures hold the root's mean motion over the latest
    ``estimated_control_window_s`` (here 5 ticks), its yaw rate scaled: their hips follow the
    root path dead-reckoned from that control."""
    config = CompletionConfig(
        num_candidates=4,
        num_futures=3,
        horizon=4,
        estimated_control_window_s=0.25,
        estimated_yaw_rate_factor=0.5,
    )
    completer = StreamingCompleter.from_checkpoint(tiny_checkpoint, config, device="cpu")
    _, world = walk
    results = [completer.tick(world[t], np.ones(21, dtype=bool)) for t in range(12)]
    motion = np.mean([r.estimated_control for r in results[-5:]], axis=0)
    assert not np.allclose(motion, results[-1].estimated_control)  # the window is not one tick
    expected = motion * np.array([1.0, 1.0, 0.5])
    assert np.allclose(completer.recent_motion.control(), expected)
    path = representation.integrate_controls(
        np.repeat(expected[None], 5, axis=0), 20.0, results[-1].root
    )
    hips = results[-1].futures[:, :, HIPS, :2]
    assert np.abs(hips - path[None, 1:, :2]).max() < 0.02
    completer.resynchronise()
    assert not completer.recent_motion.motions  # a resynchronised completer forgets the motion


def _picking(rows: slice, past_frames: int) -> LearnedControl:
    """A learned control whose prediction is its features ``rows`` (3 of them) as they are."""
    count = 6 * SKELETON.num_joints + 6
    weights = np.zeros((count, 3))
    weights[rows] = np.eye(3)
    zeros, ones, wide = np.zeros(count), np.ones(count), np.full(count, 1e3)
    return LearnedControl(
        zeros, ones, weights, np.zeros(3), -wide, wide, wide[:3], past_frames, 20
    )


def _with_future_control(
    checkpoint: Path, learned: LearnedControl, config: CompletionConfig, folder: Path
) -> StreamingCompleter:
    """A completer of ``checkpoint`` with ``learned`` stored in its model file."""
    path = folder / "with_future_control.pt"
    save_atomic(read_payload(checkpoint) | {"future_control": learned.to_dict()}, path)
    return StreamingCompleter.from_checkpoint(path, config, device="cpu")


def test_a_model_file_with_a_broken_future_control_is_refused_naming_the_file(
    tiny_checkpoint: Path, tmp_path: Path
) -> None:
    stored = _picking(slice(0, 3), past_frames=7).to_dict()
    del stored["limit"]
    broken = tmp_path / "broken_future_control.pt"
    save_atomic(read_payload(tiny_checkpoint) | {"future_control": stored}, broken)
    with pytest.raises(ModelLoadError, match="broken_future_control.pt: future_control: missing"):
        StreamingCompleter.from_checkpoint(broken, CompletionConfig(), device="cpu")


def test_futures_without_a_control_hold_the_model_files_learned_control(
    tiny_checkpoint: Path, walk: tuple[Clip, np.ndarray], tmp_path: Path
) -> None:
    """With a learned control in the model file, a future without ``cmd_vel`` holds its
    prediction from the latest pose, that pose's change over two ticks and the latest mean
    motion (``past_frames`` ticks); a given ``cmd_vel`` is held as given, and with
    ``learned_future_control`` off (or before three ticks) the recent motion is held."""
    config = CompletionConfig(num_candidates=4, num_futures=3, horizon=4)
    _, world = walk
    everything = np.ones(21, dtype=bool)
    past = _picking(slice(-3, None), past_frames=7)
    completer = _with_future_control(tiny_checkpoint, past, config, tmp_path)
    first = completer.tick(world[0], everything)
    fallback = completer.recent_motion.control(completer.history.poses, completer.tick_frame.body)
    assert np.allclose(fallback, first.estimated_control * [1.0, 1.0, 0.25])  # one pose: not yet
    results = [first] + [completer.tick(world[t], everything) for t in range(1, 12)]
    body = completer.tick_frame.body
    expected = np.mean([r.estimated_control for r in results[-7:]], axis=0)
    held = completer.recent_motion.control(completer.history.poses, body)
    assert np.allclose(held, expected)  # the past mean, to the training body and back
    path = representation.integrate_controls(
        np.repeat(held[None], 5, axis=0), 20.0, results[-1].root
    )
    assert np.abs(results[-1].futures[:, :, HIPS, :2] - path[None, 1:, :2]).max() < 0.02
    command = np.array([0.6, 0.0, 0.4])
    steered = completer.tick(world[12], everything, command)
    path = representation.integrate_controls(
        np.repeat(command[None], 5, axis=0), 20.0, steered.root
    )
    assert np.abs(steered.futures[:, :, HIPS, :2] - path[None, 1:, :2]).max() < 0.02
    change = 3 * SKELETON.num_joints + 3 * HIPS  # the hips' change over two ticks
    moved = _with_future_control(
        tiny_checkpoint, _picking(slice(change, change + 3), 7), config, tmp_path
    )
    for t in range(6):
        moved.tick(world[t], everything)
    poses, body = moved.history.poses, moved.tick_frame.body
    expected = body.control_to_performer(poses[-1][HIPS] - poses[-3][HIPS])
    assert np.allclose(moved.recent_motion.control(poses, body), expected)
    off = replace(config, learned_future_control=False)
    assert _with_future_control(tiny_checkpoint, past, off, tmp_path).future_control is None


# ------------------------------------------------------------------- marker loss and return


def test_pure_prediction_after_lost_after_s_then_resync(
    completer: StreamingCompleter, walk: tuple[Clip, np.ndarray]
) -> None:
    _, world = walk
    everything, nothing = np.ones(21, dtype=bool), np.zeros(21, dtype=bool)
    for t in range(8):
        assert not completer.tick(world[t], everything).predicted_only
    limit = completer.config.lost_after_s * completer.fps  # 5 ticks
    lost = [completer.tick(np.full((21, 3), np.nan), nothing) for _ in range(int(limit) + 3)]
    # nothing observed: pure predictions, finite, moving on
    assert all(r.predicted_only for r in lost)
    for result in lost:
        assert_finite(result)
    assert len(completer.history.poses) == completer.history.length  # still the old history

    back = completer.tick(world[20], everything)
    assert not back.predicted_only
    assert len(completer.history.poses) == 1  # resynchronised: a fresh history from this frame on
    fresh = RootFrameEstimator(SKELETON, completer.fps).update(world[20])
    assert np.allclose(back.root, fresh)  # the root frame restarts from this frame alone
    assert np.abs(back.completed - world[20]).max() < 1e-9


def test_a_short_dropout_keeps_the_history(
    completer: StreamingCompleter, walk: tuple[Clip, np.ndarray]
) -> None:
    _, world = walk
    for t in range(8):
        completer.tick(world[t], np.ones(21, dtype=bool))
    completer.tick(np.full((21, 3), np.nan), np.zeros(21, dtype=bool))  # one tick without markers
    completer.tick(world[9], np.ones(21, dtype=bool))
    assert len(completer.history.poses) == completer.history.length


# -------------------------------------------------------------------------- root frame


def test_missing_hips_align_the_ground_plane_with_the_previous_pose(
    completer: StreamingCompleter, walk: tuple[Clip, np.ndarray], monkeypatch: pytest.MonkeyPatch
) -> None:
    clip, world = walk
    calls = []

    def spy(template: np.ndarray, target: np.ndarray, fallback: np.ndarray) -> np.ndarray:
        calls.append(len(template))
        return align_ground_plane(template, target, fallback)

    monkeypatch.setattr(completion, "align_ground_plane", spy)
    for t in range(10):
        completer.tick(world[t], np.ones(21, dtype=bool))
    assert not calls
    mask = np.ones(21, dtype=bool)
    mask[[HIPS, *SKELETON.facing_hips]] = False
    result = completer.tick(observe(world[10], mask), mask)
    assert calls == [18]  # aligned on the 18 observed joints
    # the walker moves ~7 cm per frame
    assert np.linalg.norm(result.root[:2] - clip.root[10, :2]) < 0.05
    assert abs(result.root[2] - clip.root[10, 2]) < 0.1
    assert np.linalg.norm(result.completed[HIPS] - world[10][HIPS]) < 0.1


def test_missing_hips_and_too_few_joints_dead_reckon(
    completer: StreamingCompleter, walk: tuple[Clip, np.ndarray]
) -> None:
    _, world = walk
    control = np.array([1.2, 0.1, 0.3])
    for t in range(5):
        previous = completer.tick(world[t], np.ones(21, dtype=bool), control=control)
    mask = np.zeros(21, dtype=bool)
    mask[12] = True  # only the head: no ground-plane fit from one joint
    result = completer.tick(observe(world[5], mask), mask, control=control)
    # one frame (0.05 s) of the control: 1.2 m/s forward, 0.1 m/s left in the previous root frame
    x0, y0, yaw0 = previous.root
    c, s = math.cos(yaw0), math.sin(yaw0)
    expected = [x0 + 0.05 * (1.2 * c - 0.1 * s), y0 + 0.05 * (1.2 * s + 0.1 * c), yaw0 + 0.015]
    assert np.allclose(result.root, expected, atol=1e-12)


@pytest.mark.parametrize("seed", range(5))
def test_align_ground_plane_recovers_a_known_yaw_and_translation(seed: int) -> None:
    rng = np.random.default_rng(seed)
    template = rng.normal(0.0, 0.4, (12, 3))
    truth = np.array([rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-math.pi, math.pi)])
    target = local_to_world(template, truth) + rng.normal(0.0, 0.002, template.shape)
    # a far-off guess on another turn of the circle
    fallback = truth + [0.3, -0.2, 0.4 + 4 * math.pi]
    root = align_ground_plane(template, target, fallback)
    assert np.abs(root[:2] - truth[:2]).max() < 0.005
    assert abs(root[2] - (truth[2] + 4 * math.pi)) < 0.005  # continuous with the fallback's yaw
    exact = align_ground_plane(template, local_to_world(template, truth), truth)
    assert np.allclose(exact, truth, atol=1e-9)


def test_align_ground_plane_falls_back_on_degenerate_input() -> None:
    point = np.array([[0.1, 0.2, 1.0]])
    fallback = np.array([1.0, 2.0, 0.7])
    root = align_ground_plane(point, local_to_world(point, np.array([3.0, 4.0, 0.7])), fallback)
    assert root[2] == pytest.approx(0.7)  # one point: no direction, the fallback's yaw
    assert np.allclose(
        local_to_world(point, root), local_to_world(point, np.array([3.0, 4.0, 0.7]))
    )


# ----------------------------------------------------------------------------- stream_eval


def performance(clip: Clip) -> str:
    """``dataset-2_walk_active_001`` → ``dataset-2_walk_active`` (takes of one performance)."""
    return clip.name.rsplit("_", 1)[0]


@pytest.fixture(scope="module")
def ridge_clips(bandai_sample_clips: list[Clip], fixture_clips: list[Clip]) -> list[Clip]:
    """Real clips of other performances than the scored ``fixture_clips``: the ridge never sees a
    take of what it is scored on."""
    scored = {performance(c) for c in fixture_clips}
    return [c for c in bandai_sample_clips if performance(c) not in scored]


def baseline_completers(training_clips: list[Clip]) -> dict[str, StreamingCompleter]:
    joints = np.concatenate([c.joints for c in training_clips]).astype(np.float64)
    mean_pose = joints.mean(axis=0)
    ridge = RidgeCompletion.fit(joints, SKELETON.missing_sets, alpha=1e-2)
    config = CompletionConfig(num_futures=2, horizon=5)
    fillers = {
        "hold_last": HoldLastFiller(mean_pose),
        "constant_velocity": ConstantVelocityFiller(mean_pose),
        "linear": LinearFiller(ridge, mean_pose),
    }
    return {
        name: StreamingCompleter(SKELETON, 20.0, filler, config)
        for name, filler in fillers.items()
    }


def test_stream_clip_shapes_and_passthrough(
    fixture_clips: list[Clip], ridge_clips: list[Clip], tiny_checkpoint: Path
) -> None:
    clip = fixture_clips[2]
    world = to_world(clip)
    mask = np.ones(world.shape[:2], dtype=bool)
    mask[:, RA] = False
    flow = StreamingCompleter.from_checkpoint(
        tiny_checkpoint, CompletionConfig(num_candidates=4, num_futures=2, horizon=5), device="cpu"
    )
    methods = {"flow": flow, **baseline_completers(ridge_clips)}
    for name, method in methods.items():
        run = stream_clip(method, world, mask, clip.controls.astype(np.float64), futures_every=10)
        assert run.completed.shape == world.shape and run.uncertainty.shape == world.shape[:2], (
            name
        )
        assert run.futures.shape == (len(world), 2, 5, 21, 3) and run.inference_ms.shape == (
            len(world),
        )
        assert np.isfinite(run.completed).all() and np.isfinite(run.futures[::10]).all()
        assert np.isnan(run.futures[1::10]).all()  # futures only every 10th tick
        assert np.abs(run.completed[mask] - world[mask]).max() < 1e-9, name
        metrics = pooled_metrics(
            [run], [world], [mask], SKELETON.bones, np.ones(len(SKELETON.bones)), warmup=10
        )
        assert metrics["passthrough_cm_max"] < 1e-6 and metrics["filled_joints"] == 3 * (
            len(world) - 10
        )
        assert metrics["filled_error_cm_mean"] > 0 and "ade_cm" in metrics


def test_linear_filler_beats_hold_last_on_the_right_arm(
    fixture_clips: list[Clip], ridge_clips: list[Clip]
) -> None:
    """The ridge baseline uses the same frame's body, hold-last ignores it; fitted on other
    performances than the scored ones."""
    fitted, scored = {performance(c) for c in ridge_clips}, {performance(c) for c in fixture_clips}
    assert ridge_clips and not fitted & scored
    methods = baseline_completers(ridge_clips)
    result = evaluate_streams(
        methods, fixture_clips[:2], ["RA"], SKELETON, futures_every=0, warmup=10
    )
    scores = result["scenarios"]["RA"]
    assert set(scores) == {"hold_last", "constant_velocity", "linear"}
    assert scores["linear"]["filled_error_cm_mean"] < scores["hold_last"]["filled_error_cm_mean"]
    assert all(s["passthrough_cm_max"] < 1e-6 for s in scores.values())
