"""The published per-joint uncertainty is a 1σ spread: checked against exact Gaussian posteriors.

``LinearGaussianFlow`` stands in for the flow through the interface ``FlowFiller`` drives
(``config``, ``initial_state``, ``sample_step`` with explicit latents ``z``): a linear flow
``x = μ + L z`` in standardised coordinates, whose density is exactly ``N(μ, L Lᵀ)``. Its
posteriors are known in closed form, so the completer's estimate and uncertainty have exact
expected values:

- conditioned on the current frame (the node's model, ``condition_on_current``): the stand-in
  draws the missing coordinates from their exact Gaussian conditional; the completer's mean must
  be the conditional mean and its uncertainty, per joint, the root mean square over the three axes
  of the conditional standard deviation — at candidate temperature 1 and 0.5 (draws at
  temperature T spread T times narrower; the completer divides their spread by T);
- history only (paper-faithful): the stand-in draws the prior and the completer weights the
  candidates by agreement with the observed markers, ``exp(-|x_O - y_O|² / 2σ²)``: the weighted
  candidates are the posterior of the prior under observation noise σ (a Kalman update).

The expectations use the precision matrix and the Kalman gain, not the stand-in's sampling
formula, in metres (the completer's output), not in standardised units.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from graph_motion_glow_ros.core.baselines import RidgeCompletion
from graph_motion_glow_ros.core.checkpoint import LoadedModel
from graph_motion_glow_ros.core.completion import (
    CompletionConfig,
    FlowFiller,
    History,
    StreamingCompleter,
)
from graph_motion_glow_ros.core.dataset import Standardiser
from graph_motion_glow_ros.core.representation import local_to_world
from graph_motion_glow_ros.core.skeleton import Skeleton

SKELETON = Skeleton.load()
V = SKELETON.num_joints
RA = list(SKELETON.missing_sets["RA"])
CONDITIONED_CANDIDATES = 4000  # Monte Carlo error of the spread ~1 / sqrt(2 x 4000 x 3) ≈ 0.6 %
WEIGHTED_CANDIDATES = 40000  # importance weighting leaves ~3700 effective draws (measured)
UNCERTAINTY_TOLERANCE = 0.05  # relative; a spread off by x2 or x0.5 (no 1/T) is far outside


@dataclass
class StandInConfig:
    num_joints: int
    condition_on_current: bool
    history_len: int = 10


class NoState:
    """The stand-in keeps no recurrent state; the completer still repeats and selects it."""

    def repeat_interleave(self, repeats: int) -> "NoState":
        return self

    def select(self, index: int) -> "NoState":
        return self


class LinearGaussianFlow(nn.Module):
    """x = μ + L z over the V·3 standardised coordinates: N(μ, Σ = L Lᵀ). With
    ``condition_on_current`` the observed coordinates are kept and the missing ones drawn from
    the Gaussian conditional (Schur complement)."""

    def __init__(self, mean: np.ndarray, covariance: np.ndarray, conditioned: bool) -> None:
        super().__init__()
        self.config = StandInConfig(len(mean) // 3, conditioned)
        self.mean = nn.Parameter(torch.as_tensor(mean, dtype=torch.float64), requires_grad=False)
        self.covariance = torch.as_tensor(covariance, dtype=torch.float64)

    def initial_state(self, batch_size: int, device: torch.device | str | None = None) -> NoState:
        return NoState()

    def sample_step(
        self,
        history: torch.Tensor,
        history_mask: torch.Tensor,
        controls: torch.Tensor,
        state: NoState,
        current: torch.Tensor | None = None,
        current_mask: torch.Tensor | None = None,
        z: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, NoState]:
        """z (N, V, 3) at the completer's temperature -> samples (N, V, 3) standardised."""
        batch = z.shape[0]
        z = z.reshape(batch, -1).double()
        if current is None:
            samples = self.mean + z @ torch.linalg.cholesky(self.covariance).T
            return samples.reshape(batch, -1, 3).float(), state
        assert (current_mask == current_mask[0]).all()
        observed = current_mask[0].repeat_interleave(3)
        o, m = observed.nonzero().flatten(), (~observed).nonzero().flatten()

        def block(rows: torch.Tensor, cols: torch.Tensor) -> torch.Tensor:
            return self.covariance[rows][:, cols]

        gain = torch.linalg.solve(block(o, o), block(m, o).T).T
        x_o = current.reshape(batch, -1).double()[:, o]
        spread = torch.linalg.cholesky(block(m, m) - gain @ block(o, m))
        samples = x_o.new_zeros(batch, len(observed))
        samples[:, o] = x_o
        samples[:, m] = self.mean[m] + (x_o - self.mean[o]) @ gain.T + z[:, m] @ spread.T
        return samples.reshape(batch, -1, 3).float(), state


def joint_std(covariance: np.ndarray, joints: list[int]) -> np.ndarray:
    """(V,) per joint of ``joints``: the root mean square over its three axes of the std."""
    variances = np.zeros(V)
    variances[joints] = np.diag(covariance).reshape(V, 3).mean(axis=1)[joints]
    return np.sqrt(variances)


@dataclass
class Posterior:
    """An exact Gaussian posterior in metres: mean (V, 3), per-joint RMS-over-axes std (V,)."""

    mean: np.ndarray
    joint_std: np.ndarray


@dataclass
class GaussianPoses:
    """A Gaussian prior over poses (standardised μ (V·3,), Σ (V·3, V·3) and the standardiser to
    metres), a true pose (V, 3) local metres and its observed joints (V,)."""

    standardiser: Standardiser
    standard_mean: np.ndarray
    standard_covariance: np.ndarray
    truth: np.ndarray
    mask: np.ndarray

    @property
    def missing(self) -> list[int]:
        return np.flatnonzero(~self.mask).tolist()

    @property
    def mean(self) -> np.ndarray:
        """(V·3,) metres."""
        scale = self.standardiser.pose_std.reshape(-1)
        return self.standardiser.pose_mean.reshape(-1) + scale * self.standard_mean

    @property
    def covariance(self) -> np.ndarray:
        """(V·3, V·3) metres²."""
        scale = self.standardiser.pose_std.reshape(-1)
        return self.standard_covariance * np.outer(scale, scale)

    def _posterior(self, gain: np.ndarray, covariance: np.ndarray) -> Posterior:
        """Mean μ + gain (x_O - μ_O) at the missing coordinates, the truth at the observed ones."""
        observed = np.repeat(self.mask, 3)
        truth = self.truth.reshape(-1)
        mean = np.where(observed, truth, self.mean)
        mean[~observed] += gain @ (truth[observed] - self.mean[observed])
        full = np.zeros_like(self.covariance)
        full[np.ix_(~observed, ~observed)] = covariance
        return Posterior(mean.reshape(V, 3), joint_std(full, self.missing))

    def conditional(self) -> Posterior:
        """x_M | x_O: with the precision Λ = Σ⁻¹, covariance Λ_MM⁻¹, gain -Λ_MM⁻¹ Λ_MO."""
        observed = np.repeat(self.mask, 3)
        precision = np.linalg.inv(self.covariance)
        covariance = np.linalg.inv(precision[np.ix_(~observed, ~observed)])
        return self._posterior(-covariance @ precision[np.ix_(~observed, observed)], covariance)

    def noisy_observation(self, sigma: float) -> Posterior:
        """x_M | y_O with y_O = x_O + N(0, σ² I): the Kalman update of the prior."""
        o, m = np.repeat(self.mask, 3), np.repeat(~self.mask, 3)
        s = self.covariance
        gain = s[np.ix_(m, o)] @ np.linalg.inv(s[np.ix_(o, o)] + sigma**2 * np.eye(int(o.sum())))
        return self._posterior(gain, s[np.ix_(m, m)] - gain @ s[np.ix_(o, m)])

    def ridge(self) -> RidgeCompletion:
        """The exact linear regression of this Gaussian (no ridge), in metres."""
        scale = np.sqrt(np.diag(self.covariance))
        correlation = self.covariance / np.outer(scale, scale)
        return RidgeCompletion(self.mean, scale, correlation, {}, {}, 0.0)

    def filler(
        self, conditioned: bool, config: CompletionConfig, linear: bool = False
    ) -> FlowFiller:
        model = LinearGaussianFlow(self.standard_mean, self.standard_covariance, conditioned)
        payload = {"ridge": self.ridge().to_dict()} if linear else {}
        loaded = LoadedModel(model, SKELETON, self.standardiser, payload, Path("linear-gaussian"))
        return FlowFiller(loaded, config)


def gaussian_poses(seed: int, factors: int, noise: float, mask: np.ndarray) -> GaussianPoses:
    """Σ = F Fᵀ / factors + noise² I: a few shared factors, so that observed joints say much
    about missing ones; 5-15 cm per coordinate around a 1.7 m tall mean pose; a truth drawn from
    the prior."""
    rng = np.random.default_rng(seed)
    loadings = rng.normal(0.0, 1.0, (V * 3, factors))
    covariance = loadings @ loadings.T / factors + noise**2 * np.eye(V * 3)
    heights = np.linspace(0.1, 1.7, V)
    pose_mean = np.column_stack([rng.normal(0, 0.1, V), rng.normal(0, 0.2, V), heights])
    pose_std = rng.uniform(0.05, 0.15, (V, 3))
    standardiser = Standardiser(pose_mean, pose_std, np.zeros(3), np.ones(3))
    standard_mean = rng.normal(0.0, 0.3, V * 3)
    standard_truth = standard_mean + np.linalg.cholesky(covariance) @ rng.normal(size=V * 3)
    truth = standardiser.denormalise_poses(standard_truth.reshape(V, 3))
    return GaussianPoses(standardiser, standard_mean, covariance, truth, mask)


def right_arm_missing() -> np.ndarray:
    mask = np.ones(V, dtype=bool)
    mask[RA] = False
    return mask


def complete(filler: FlowFiller, poses: GaussianPoses) -> tuple[np.ndarray, np.ndarray]:
    observed = np.where(poses.mask[:, None], poses.truth, 0.0)
    return filler.complete(History(10), observed, poses.mask, np.zeros(3))


@pytest.mark.parametrize("temperature", [1.0, 0.5])
def test_uncertainty_is_the_exact_conditional_spread_of_a_conditioned_flow(
    temperature: float,
) -> None:
    poses = gaussian_poses(seed=1, factors=4, noise=0.3, mask=right_arm_missing())
    exact = poses.conditional()
    prior = joint_std(poses.covariance, RA)
    assert (exact.joint_std[RA] < 0.5 * prior[RA]).all()  # the observed joints say much
    config = CompletionConfig(
        num_candidates=CONDITIONED_CANDIDATES, candidate_temperature=temperature, traced=False
    )
    completed, uncertainty = complete(poses.filler(True, config), poses)
    assert np.array_equal(completed[poses.mask], poses.truth[poses.mask])
    assert (uncertainty[poses.mask] == 0).all()
    np.testing.assert_allclose(uncertainty[RA], exact.joint_std[RA], rtol=UNCERTAINTY_TOLERANCE)
    error = np.abs(completed[RA] - exact.mean[RA]) / exact.joint_std[RA, None]
    assert error.max() < 0.1  # the mean of 4000 draws: ~0.02 σ


def test_uncertainty_of_agreement_weighted_prior_draws_is_the_kalman_spread() -> None:
    """History-only model: prior draws weighted by agreement with 3 observed joints (σ = 10 cm;
    the node's 5 cm leaves too few effective draws of this prior for a 5 % check)."""
    mask = np.zeros(V, dtype=bool)
    mask[[0, 10, 12]] = True  # hips, chest, head observed
    poses = gaussian_poses(seed=2, factors=2, noise=0.5, mask=mask)
    sigma = 0.1
    exact = poses.noisy_observation(sigma)
    missing = poses.missing
    prior = joint_std(poses.covariance, missing)
    assert np.median(exact.joint_std[missing] / prior[missing]) < 0.7  # the weights matter
    config = CompletionConfig(
        num_candidates=WEIGHTED_CANDIDATES,
        candidate_temperature=1.0,
        agreement_sigma_m=sigma,
        traced=False,
    )
    completed, uncertainty = complete(poses.filler(False, config), poses)
    np.testing.assert_allclose(
        uncertainty[missing], exact.joint_std[missing], rtol=UNCERTAINTY_TOLERANCE
    )
    error = np.abs(completed[missing] - exact.mean[missing]) / exact.joint_std[missing, None]
    assert error.max() < 0.2


def test_the_published_uncertainty_of_a_tick_is_the_exact_conditional_spread() -> None:
    """Through ``StreamingCompleter.tick`` (root frame, ring buffer) on a world-frame observation:
    a Gaussian's conditional covariance depends neither on the observed values nor, in its trace,
    on the root frame's yaw, so the published spread is the exact one wherever the body stands."""
    poses = gaussian_poses(seed=3, factors=4, noise=0.3, mask=right_arm_missing())
    exact = poses.conditional()
    config = CompletionConfig(num_candidates=CONDITIONED_CANDIDATES, num_futures=0, traced=False)
    completer = StreamingCompleter(SKELETON, 20.0, poses.filler(True, config), config)
    world = local_to_world(poses.truth, np.array([2.0, -1.0, 2.5]))
    result = completer.tick(np.where(poses.mask[:, None], world, np.nan), poses.mask)
    assert (result.uncertainty[poses.mask] == 0).all()
    # the published value is the spread times the factor chosen on val (docs/results.md)
    np.testing.assert_allclose(
        result.uncertainty[RA] / config.uncertainty_scale,
        exact.joint_std[RA],
        rtol=UNCERTAINTY_TOLERANCE,
    )
    unscaled = CompletionConfig(
        num_candidates=CONDITIONED_CANDIDATES, num_futures=0, traced=False, uncertainty_scale=1.0
    )
    completer = StreamingCompleter(SKELETON, 20.0, poses.filler(True, unscaled), unscaled)
    result = completer.tick(np.where(poses.mask[:, None], world, np.nan), poses.mask)
    np.testing.assert_allclose(
        result.uncertainty[RA], exact.joint_std[RA], rtol=UNCERTAINTY_TOLERANCE
    )


def test_the_linear_expert_is_the_exact_conditional_and_fuses_by_precision() -> None:
    """The stored regression of a Gaussian is its exact conditional (mean and per-axis variance);
    fused with a flow that samples the same conditional, the estimate stays the conditional mean
    and, with factor 1 at every joint and the σ's parts (1, 1, 0), the published spread is that of
    two independent estimates, 1/√2 of either (the fusion counts the experts' errors as
    independent)."""
    poses = gaussian_poses(seed=4, factors=4, noise=0.3, mask=right_arm_missing())
    exact = poses.conditional()
    linear_mean, linear_variance = poses.ridge().conditional(poses.truth, poses.mask)
    np.testing.assert_allclose(linear_mean, exact.mean, atol=1e-9)
    np.testing.assert_allclose(np.sqrt(linear_variance[RA]), exact.joint_std[RA], rtol=1e-9)
    assert (linear_variance[poses.mask] == 0).all()
    config = CompletionConfig(
        num_candidates=CONDITIONED_CANDIDATES, traced=False, uncertainty_scale=1.0,
        linear_expert_factors=(1.0,) * V, uncertainty_factors=(1.0, 1.0, 0.0) * 3,
    )  # fmt: skip
    completed, uncertainty = complete(poses.filler(True, config, linear=True), poses)
    assert np.array_equal(completed[poses.mask], poses.truth[poses.mask])
    assert (uncertainty[poses.mask] == 0).all()
    np.testing.assert_allclose(
        uncertainty[RA], exact.joint_std[RA] / np.sqrt(2.0), rtol=UNCERTAINTY_TOLERANCE
    )
    error = np.abs(completed[RA] - exact.mean[RA]) / exact.joint_std[RA, None]
    assert error.max() < 0.1
    off = CompletionConfig(
        num_candidates=CONDITIONED_CANDIDATES, traced=False, uncertainty_scale=1.0,
        linear_expert=False,
    )  # fmt: skip
    _, alone = complete(poses.filler(True, off, linear=True), poses)
    np.testing.assert_allclose(alone[RA], exact.joint_std[RA], rtol=UNCERTAINTY_TOLERANCE)


def test_uncertainty_factors_are_checked() -> None:
    poses = gaussian_poses(seed=5, factors=4, noise=0.3, mask=right_arm_missing())
    for bad in ((1.0,) * 3, (1.0,) * 8 + (-1.0,), (1.0,) * 8 + (np.inf,)):
        config = CompletionConfig(traced=False, uncertainty_factors=bad)
        with pytest.raises(ValueError, match="uncertainty_factors: expected 9 numbers >= 0"):
            poses.filler(True, config, linear=True)
        config = CompletionConfig(traced=False, expert_adaptation_uncertainty_factors=bad)
        with pytest.raises(ValueError, match="expert_adaptation_uncertainty_factors: expected 9"):
            poses.filler(True, config, linear=True)


def test_linear_expert_factors_are_checked() -> None:
    poses = gaussian_poses(seed=5, factors=4, noise=0.3, mask=right_arm_missing())
    for bad in ((1.0,) * 5, (1.0,) * (V - 1) + (-1.0,), (1.0,) * (V - 1) + (np.nan,)):
        config = CompletionConfig(traced=False, linear_expert_factors=bad)
        with pytest.raises(ValueError, match="21 numbers >= 0"):
            poses.filler(True, config, linear=True)
