"""The linear expert adapted to the performer (core/performer_expert.py, RidgeCompletion.adapted)
on a synthetic linear world, and in the bundled model's completer."""

from __future__ import annotations

import numpy as np
import pytest

from graph_motion_glow_ros.core.baseline_fillers import AdaptedLinearFiller, LinearFiller
from graph_motion_glow_ros.core.baselines import RidgeCompletion
from graph_motion_glow_ros.core.completion import CompletionConfig, StreamingCompleter
from graph_motion_glow_ros.core.dataset import load_prepared
from graph_motion_glow_ros.core.fillers import History, with_linear_expert
from graph_motion_glow_ros.core.performer_expert import PerformerExpert
from graph_motion_glow_ros.core.representation import to_world
from graph_motion_glow_ros.demo import DEFAULT_CLIP as DEMO_CLIP

SETS = {"RA": (18, 19, 20), "LL": (2, 3, 4)}
RA = [18, 19, 20]


def linear_world(num_frames: int, seed: int, basis_seed: int, noise: float = 0.01) -> np.ndarray:
    """Poses (N, 21, 3), a fixed linear function (``basis_seed``) of 5 latent variables."""
    rng = np.random.default_rng(seed)
    basis = np.random.default_rng(basis_seed).normal(size=(5, 63))
    poses = (rng.normal(size=(num_frames, 5)) @ basis).reshape(num_frames, 21, 3)
    return poses + noise * rng.normal(size=poses.shape)


def ra_error(expert: RidgeCompletion | PerformerExpert, poses: np.ndarray) -> float:
    """Mean error of the right arm completed frame by frame from the rest."""
    mask = np.ones(21, dtype=bool)
    mask[RA] = False
    return float(
        np.mean(
            [np.linalg.norm(expert.conditional(p, mask)[0][RA] - p[RA], axis=-1) for p in poses]
        )
    )


@pytest.fixture(scope="module")
def prior() -> RidgeCompletion:
    """A ridge of one world (the training data)."""
    return RidgeCompletion.fit(linear_world(2000, 0, basis_seed=1), SETS, alpha=1e-3)


def test_adapted_statistics_of_no_frames_are_the_stored_ones(prior: RidgeCompletion) -> None:
    same = prior.adapted(np.zeros(63), np.zeros((63, 63)), 0, prior_frames=5.0)
    np.testing.assert_allclose(same.mean, prior.mean, atol=1e-12)
    np.testing.assert_allclose(same.scale, prior.scale, rtol=1e-9)
    np.testing.assert_allclose(same.correlation, prior.correlation, atol=1e-9)
    assert same.alphas == prior.alphas and same.missing_sets == prior.missing_sets


def test_the_expert_learns_a_performer_of_another_world(prior: RidgeCompletion) -> None:
    """A performer whose joints follow another linear law: the stored ridge is far off, the
    adapted one learns the law from the performer's complete frames, refitted every 10."""
    performer = linear_world(300, 2, basis_seed=3)
    expert = PerformerExpert(prior, prior_frames=3.0, update=10)
    seen = np.ones(21, dtype=bool)
    for pose in performer[:9]:
        expert.observe(pose, seen)
    assert expert.adapted is None  # fewer than 10 complete frames: the stored expert
    assert ra_error(expert, performer[200:]) == ra_error(prior, performer[200:])
    partly = seen.copy()
    partly[RA] = False
    expert.observe(performer[9], partly)  # a frame with a joint missing teaches nothing
    expert.observe(np.full((21, 3), np.nan), seen)  # nor a non-finite one
    assert expert.frames == 9 and expert.adapted is None
    for pose in performer[9:200]:
        expert.observe(pose, seen)
    assert expert.frames == 200 and expert.adapted is not None
    before, after = ra_error(prior, performer[200:]), ra_error(expert, performer[200:])
    assert after < 0.1 * before, (before, after)
    expert.forget()
    assert expert.adapted is None and expert.frames == 0


def test_once_adapted_the_variance_takes_its_factors_and_the_fusion_its_outliers(
    prior: RidgeCompletion,
) -> None:
    """Until the first refit the stored expert's variance and the fusion's given outlier
    hypotheses; after it the adapted ridge's variance times the per-joint factors and the
    adapted expert's own outlier hypotheses (None: none), whatever the fusion is given."""
    factors = np.linspace(0.5, 2.5, 21)
    expert = PerformerExpert(prior, 3.0, 10, factors, outliers=None)
    mask = np.ones(21, dtype=bool)
    mask[RA] = False
    pose = linear_world(1, 5, basis_seed=3)[0]
    flow = (pose + np.where(mask[:, None], 0.0, 0.3), np.where(mask, 0.0, 0.01))  # far off

    def fused(outliers: tuple[float, float] | None) -> np.ndarray:
        return with_linear_expert(flow, mask, expert, 1.0, outliers=outliers)[0]

    np.testing.assert_array_equal(
        expert.conditional(pose, mask)[1], prior.conditional(pose, mask)[1]
    )
    assert not np.allclose(fused((0.02, 0.2)), fused(None))  # the hypotheses given count
    for frame in linear_world(10, 2, basis_seed=3):
        expert.observe(frame, np.ones(21, dtype=bool))
    assert expert.adapted is not None
    mean, variance = expert.conditional(pose, mask)
    adapted_mean, adapted_variance = expert.adapted.conditional(pose, mask)
    np.testing.assert_array_equal(mean, adapted_mean)
    np.testing.assert_allclose(variance, adapted_variance * factors)
    assert (variance[RA] > 0).all()
    without = fused(None)
    np.testing.assert_array_equal(fused((0.02, 0.2)), without)  # the adapted's own: none
    expert.outliers = (0.02, 0.2)
    assert not np.allclose(fused(None), without)  # the adapted's own: these


def test_bad_adaptation_settings_are_refused(prior: RidgeCompletion) -> None:
    with pytest.raises(ValueError, match="expert_adaptation_prior_frames"):
        PerformerExpert(prior, prior_frames=0.0, update=10)
    with pytest.raises(ValueError, match="expert_adaptation_update_frames"):
        PerformerExpert(prior, prior_frames=3.0, update=-1)
    for factors in (np.ones(20), -np.ones(21), np.full(21, np.nan)):
        with pytest.raises(ValueError, match="expert_adaptation_variance_factors"):
            PerformerExpert(prior, 3.0, 10, factors)
    bad = CompletionConfig(num_futures=0, expert_adaptation_outlier_probability=0.5)
    with pytest.raises(ValueError, match="expert_adaptation_outlier_probability"):
        StreamingCompleter.from_checkpoint(None, bad, device="cpu")


def test_the_completer_forgets_the_performer_on_reset_not_on_resynchronising() -> None:
    """The bundled model's completer: whole ticks adapt its expert; a resynchronisation (the same
    performer back after a loss) keeps it, a reset (a new performer) forgets it; with 0 update
    frames the stored expert stays. The diagnostics say which expert completes."""
    config = CompletionConfig(num_futures=0, expert_adaptation_update_frames=5)
    completer = StreamingCompleter.from_checkpoint(None, config, device="cpu")
    expert = completer.filler.linear
    assert isinstance(expert, PerformerExpert)
    pose = expert.ridge.mean.reshape(21, 3)  # the training data's mean pose, root at the origin
    for ticks in range(1, 6):
        completer.tick(pose, np.ones(21, dtype=bool))
        diagnostics = completer.body_diagnostics()
        assert diagnostics["performer_expert_ticks"] == ticks
        assert diagnostics["performer_expert"].startswith("adapted" if ticks == 5 else "stored")
    assert expert.frames == 5 and expert.adapted is not None
    assert "body_scale" in diagnostics  # the body estimate's beside it
    completer.resynchronise()
    assert expert.adapted is not None
    completer.reset()
    assert expert.frames == 0 and expert.adapted is None
    assert completer.body_diagnostics()["performer_expert"] == "stored (until 5 whole ticks)"
    off = CompletionConfig(num_futures=0, expert_adaptation_update_frames=0)
    stored = StreamingCompleter.from_checkpoint(None, off, device="cpu")
    assert not isinstance(stored.filler.linear, PerformerExpert)
    assert stored.body_diagnostics()["performer_expert"] == "off"


def test_a_whole_tick_with_a_swapped_marker_teaches_the_expert_nothing() -> None:
    """The bundled model's completer on a clip with every joint observed: once the body estimate
    has its bones, a tick whose bones it rejects (the hands swapped, a ghost marker far off) is
    not learned from, and the expert ends within millimetres of one that never saw those ticks
    (a learned glitch would move it by metres); the body estimate counts the rejected samples."""
    clip = load_prepared(DEMO_CLIP).clips[0]
    world = to_world(clip)[:40]
    config = CompletionConfig(num_futures=0)
    glitched, clean = (
        StreamingCompleter.from_checkpoint(None, config, device="cpu") for _ in "ab"
    )
    every = np.ones(21, dtype=bool)
    for t, pose in enumerate(world):
        if t in (10, 11):
            bad = pose.copy()
            bad[[16, 20]] = pose[[20, 16]] if t == 10 else pose[[16, 20]] + 3.0
            glitched.tick(bad, every)
            assert not glitched.body.latest_frame_agrees
            continue
        for completer in (glitched, clean):
            completer.tick(pose, every)
    assert glitched.body_diagnostics()["performer_expert_ticks"] == len(world) - 2
    assert glitched.body_diagnostics()["body_rejected_samples"] >= 4
    assert clean.body_diagnostics()["body_rejected_samples"] == 0
    learned, reference = glitched.filler.linear, clean.filler.linear
    # the root frame after the glitch differs a little: the same frames, slightly other coordinates
    assert np.abs(learned.total - reference.total).max() < 0.05
    assert np.abs(learned.outer - reference.outer).max() < 0.05


def test_the_adapted_ridge_baseline_learns_as_the_expert_does(prior: RidgeCompletion) -> None:
    """``evaluate``'s ``linear_adapted`` baseline: a ridge filler that learns the performer from
    whole ticks (and forgets them) as the completer's expert does."""
    performer = linear_world(120, 4, basis_seed=5)
    mean_pose = prior.mean.reshape(21, 3)
    plain, adapted = LinearFiller(prior, mean_pose), AdaptedLinearFiller(prior, mean_pose, 3.0, 10)
    seen = np.ones(21, dtype=bool)
    for pose in performer[:100]:
        plain.observe_performer(pose, seen)
        adapted.observe_performer(pose, seen)
    mask = seen.copy()
    mask[RA] = False

    def error(filler: LinearFiller) -> float:
        completed = [
            filler.complete(History(10), p, mask, np.zeros(3))[0] for p in performer[100:]
        ]
        return float(
            np.mean(np.linalg.norm(np.stack(completed)[:, RA] - performer[100:, RA], axis=-1))
        )

    assert error(adapted) < 0.1 * error(plain)
    adapted.forget_performer()
    assert error(adapted) == pytest.approx(error(plain))


def test_the_adapted_fusion_publishes_the_sigma_of_its_own_table() -> None:
    """Before the expert has learned anything the two tables' completers publish the same σ;
    once it has, the same completion with the σ of ``expert_adaptation_uncertainty_factors``."""
    tables = ((0.4, 0.4, 0.75, 0.6, 0.2, 0.5, 0.1, 0.1, 0.5), (2.0,) * 9)
    completers = [
        StreamingCompleter.from_checkpoint(
            None,
            CompletionConfig(
                num_futures=0,
                expert_adaptation_update_frames=1,
                expert_adaptation_uncertainty_factors=table,
            ),
            device="cpu",
        )
        for table in tables
    ]
    pose = completers[0].filler.linear.ridge.mean.reshape(21, 3)
    arm_missing = np.ones(21, dtype=bool)
    arm_missing[RA] = False
    hidden = np.where(arm_missing[:, None], pose, np.nan)
    first = [c.tick(hidden, arm_missing) for c in completers]
    np.testing.assert_array_equal(first[0].uncertainty, first[1].uncertainty)
    for completer in completers:
        completer.tick(pose, np.ones(21, dtype=bool))  # one whole tick: the expert adapts
    second = [c.tick(hidden, arm_missing) for c in completers]
    np.testing.assert_allclose(second[0].completed, second[1].completed)
    assert (second[1].uncertainty[RA] > second[0].uncertainty[RA]).all()
    assert (second[0].uncertainty[arm_missing] == 0).all()
