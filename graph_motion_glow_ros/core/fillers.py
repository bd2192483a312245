"""What fills the missing joints of a frame: the ring buffer the fillers read and the flow filler.

A *filler* takes the ring buffer of completed root-local frames, the current frame's observed
joints and the control, and returns the completed frame with a per-joint uncertainty; it also
samples futures. :class:`FlowFiller` does both with a trained flow and keeps the flow's recurrent
state; the baselines of ``evaluate stream`` are fillers too.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np
import torch

from graph_motion_glow_ros.core.body import BodyMap
from graph_motion_glow_ros.core.checkpoint import LoadedModel
from graph_motion_glow_ros.core.completion_config import checked_factors, expert_outliers
from graph_motion_glow_ros.core.expert_correction import FrameExpert
from graph_motion_glow_ros.core.graph import hop_distances
from graph_motion_glow_ros.core.model import FlowState
from graph_motion_glow_ros.core.performer_expert import LearnsPerformer, is_adapted, linear_expert
from graph_motion_glow_ros.core.traced import TracedSampleStep, eager_rollout

if TYPE_CHECKING:
    from graph_motion_glow_ros.core.completion import CompletionConfig


@dataclass
class History:
    """The ring buffer: the last ``length`` completed frames in their own root frames."""

    length: int
    poses: deque = field(default_factory=deque)  # (V, 3) local metres
    masks: deque = field(default_factory=deque)  # (V,) bool, True = observed (not filled)
    controls: deque = field(default_factory=deque)  # (3,)

    def push(self, pose: np.ndarray, mask: np.ndarray, control: np.ndarray) -> None:
        for buffer, value in ((self.poses, pose), (self.masks, mask), (self.controls, control)):
            buffer.append(value)
            while len(buffer) > self.length:
                buffer.popleft()

    def clear(self) -> None:
        self.poses.clear()
        self.masks.clear()
        self.controls.clear()

    def arrays(self, num_joints: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Padded (length, V, 3) poses, (length, V) masks (False where padded),
        (length, 3) controls."""
        pad = self.length - len(self.poses)
        poses = np.zeros((self.length, num_joints, 3))
        masks = np.zeros((self.length, num_joints), dtype=bool)
        controls = np.zeros((self.length, 3))
        if self.poses:
            poses[pad:] = np.stack(self.poses)
            masks[pad:] = np.stack(self.masks)
            controls[pad:] = np.stack(self.controls)
            controls[:pad] = controls[pad]
        return poses, masks, controls


class Filler(Protocol):
    """Fills the missing joints of a root-local frame."""

    def complete(
        self, history: History, observed: np.ndarray, mask: np.ndarray, control: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """observed (V, 3) local (ignored where ~mask) → completed (V, 3), uncertainty (V,)."""

    def futures(
        self, history: History, control: np.ndarray, count: int, horizon: int
    ) -> np.ndarray:
        """(count, horizon, V, 3) local poses, frame h in its own root frame; control (3,) held by
        every future or (count, 3) one per future."""

    def reset(self) -> None:
        """Forget any recurrent state."""

    def observe_performer(self, observed: np.ndarray, mask: np.ndarray) -> None:
        """Learn the performer from a tick's observed (V, 3) local frame (a no-op for most)."""

    def forget_performer(self) -> None:
        """Forget what ``observe_performer`` learned (a new performer)."""

    def performer_diagnostics(self) -> dict[str, object]:
        """What it learned of the performer, for /diagnostics (empty for most)."""


Estimate = tuple[np.ndarray, np.ndarray]  # a frame's completed (V, 3) and spread (V,)


def fuse_estimates(
    flow_mean: np.ndarray,
    flow_sigma: np.ndarray,
    linear_mean: np.ndarray,
    linear_variance: np.ndarray,
    factors: np.ndarray | float = 1.0,
    sigma_parts: np.ndarray | None = None,
    outliers: tuple[float, float] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Two Gaussian estimates of every joint, weighted by precision: the flow's ``flow_mean (V,
    3)`` with per-axis σ ``flow_sigma (V,)`` (m) and the linear regression's ``linear_mean (V, 3)``
    with per-axis variance ``linear_variance (V,)`` (m²), the flow's weight ``v_lin / (v_lin +
    factor v_flow)`` with ``factors`` (V,) or one (1: the independent experts' optimum; 0: the
    flow alone) -> mean (V, 3) and σ (V,) (m). σ² = (k_f w σ_flow)² + (k_l (1 - w) σ_lin)² +
    k_d² d², d² the experts' squared distance per axis, with ``sigma_parts`` (V, 3) = (k_f, k_l,
    k_d) per joint; without it (1, 1, 0): the σ of the weighted sum of independent errors. With
    ``outliers`` (p, S) the mean is :func:`robust_mean`'s. A joint with no variance on either side
    (an observed one) keeps the flow's value and σ 0."""
    flow_variance = flow_sigma**2
    total = factors * flow_variance + linear_variance
    weight = np.divide(linear_variance, total, out=np.ones_like(total), where=total > 0)
    mean = weight[:, None] * flow_mean + (1.0 - weight[:, None]) * linear_mean
    squared = ((flow_mean - linear_mean) ** 2).sum(axis=-1)  # the experts' distance²
    if outliers is not None:
        mean = robust_mean(flow_mean, linear_mean, mean, total, squared, *outliers)
    parts = np.array([[1.0, 1.0, 0.0]]) if sigma_parts is None else sigma_parts
    disagreement = np.where(total > 0, squared / 3.0, 0.0)
    variance = (parts[:, 0] * weight) ** 2 * flow_variance
    variance = variance + (parts[:, 1] * (1.0 - weight)) ** 2 * linear_variance
    return mean, np.sqrt(variance + parts[:, 2] ** 2 * disagreement)


def robust_mean(
    flow_mean: np.ndarray,
    linear_mean: np.ndarray,
    weighted: np.ndarray,
    variance: np.ndarray,
    squared: np.ndarray,
    probability: float,
    outlier_sigma: float,
) -> np.ndarray:
    """The posterior mean (V, 3) of a joint estimated by two experts each of which is, with
    ``probability`` p, wrong by an error ~ N(0, S² I) (S = ``outlier_sigma``, m) instead of its
    own: over the hypotheses both right (the precision-``weighted`` mean (V, 3)), the flow wrong
    (``linear_mean``) and the expert wrong (``flow_mean``), priors (1 - p)², p, p (both wrong is
    left out), their posterior from the experts' distance d, ``squared`` = |d|² (V,), under
    N(0, ``variance`` I) (V,) (per axis, the two variances summed) or N(0, S² I). Joints with
    ``variance`` 0 keep ``weighted``."""
    filled = variance > 0
    both = np.where(filled, variance, 1.0)
    log_right = 2.0 * np.log1p(-probability) - 1.5 * np.log(both) - squared / (2.0 * both)
    log_wrong = (
        np.log(probability) - 3.0 * np.log(outlier_sigma) - squared / (2 * outlier_sigma**2)
    )
    # the posterior of each "one expert wrong" hypothesis (the two are equally likely)
    wrong = 1.0 / (np.exp(np.minimum(log_right - log_wrong, 700.0)) + 2.0)
    wrong = np.where(filled, wrong, 0.0)[:, None]
    return (1.0 - 2.0 * wrong) * weighted + wrong * (flow_mean + linear_mean)


def linear_expert_factors(config: CompletionConfig, num_joints: int) -> np.ndarray:
    """``linear_expert_factors`` as a (V,) array; CompletionSettingError unless V numbers >= 0."""
    meaning = "one per joint of the model"
    return checked_factors(
        config.linear_expert_factors, num_joints, "linear_expert_factors", meaning
    )


def uncertainty_factors(config: CompletionConfig, adapted: bool = False) -> np.ndarray:
    """``uncertainty_factors`` (``adapted``: ``expert_adaptation_uncertainty_factors``) as a
    (3, 3) table, rows: a filled joint with 0, 1, 2 or more observed skeleton neighbours;
    columns: (k_f, k_l, k_d) of :func:`fuse_estimates`; CompletionSettingError unless 9 numbers
    >= 0."""
    name = "expert_adaptation_uncertainty_factors" if adapted else "uncertainty_factors"
    meaning = (
        "flow, expert, disagreement for a filled joint with 0, 1, 2 or more observed neighbours"
    )
    return checked_factors(getattr(config, name), 9, name, meaning).reshape(3, 3)


class SigmaParts:
    """Each filled joint's (k_f, k_l, k_d) of :func:`fuse_estimates`, by how many of its skeleton
    neighbours (parent, children) the frame observes: ``table`` (3, 3) of
    :func:`uncertainty_factors`, ``adapted_table`` the same once the linear expert has learned
    the performer (None: ``table``)."""

    def __init__(
        self, table: np.ndarray, parents: tuple[int, ...], adapted_table: np.ndarray | None = None
    ) -> None:
        self.table = table
        self.adapted_table = table if adapted_table is None else adapted_table
        self.neighbours = (hop_distances(parents) == 1).astype(np.int64)  # (V, V)

    def __call__(self, mask: np.ndarray, adapted: bool = False) -> np.ndarray:
        """mask (V,) True = observed -> (V, 3); ``adapted``: from ``adapted_table``."""
        table = self.adapted_table if adapted else self.table
        return table[np.minimum(self.neighbours @ mask.astype(np.int64), 2)]


def with_linear_expert(
    estimate: Estimate,
    mask: np.ndarray,
    linear: FrameExpert | None,
    scale: float,
    factors: np.ndarray | float = 1.0,
    sigma_parts: SigmaParts | None = None,
    outliers: tuple[float, float] | None = None,
) -> Estimate:
    """A flow's estimate (V, 3) and spread (V,) of a frame with ``mask`` (V,) observed, fused with
    the ``linear`` expert (:func:`fuse_estimates` with ``factors``, the σ's parts and
    ``outliers``, σ = spread x ``scale``, the published σ; the fused σ is returned as a spread
    again); once ``linear`` has learned the performer (``core.performer_expert.is_adapted``) with
    the σ's adapted table and its own outlier hypotheses. Without ``linear``: ``estimate``."""
    if linear is None or mask.all() or not mask.any():
        return estimate
    mean, spread = estimate
    adapted = is_adapted(linear)  # the fusion of an expert that has learned the performer
    parts = None if sigma_parts is None else sigma_parts(mask, adapted)
    outliers = linear.outliers if adapted else outliers
    linear_mean, linear_variance = linear.conditional(mean, mask)
    fused, sigma = fuse_estimates(
        mean, spread * scale, linear_mean, linear_variance, factors, parts, outliers
    )
    return fused, sigma / scale


def future_noise(
    shape: tuple[int, int, int, int], generator: torch.Generator, config: CompletionConfig
) -> torch.Tensor:
    """The noise z (H, K, V, 3) ~ N(0, T² I) of K futures at the config's ``temperature`` T; with
    ``antithetic_futures`` sample k + K/2 takes -z of sample k (an odd K leaves the last alone)."""
    z = torch.randn(shape, generator=generator, device=generator.device)
    if config.antithetic_futures:
        half = shape[1] // 2
        z[:, half : 2 * half] = -z[:, :half]
    return z * config.temperature


class FlowFiller(LearnsPerformer):
    """Completion and futures from a trained flow, with explicit recurrent state."""

    def __init__(self, loaded: LoadedModel, config: CompletionConfig) -> None:
        self.model = loaded.model
        self.standardiser = loaded.standardiser
        self.config = config
        self.device = next(self.model.parameters()).device
        self.generator = torch.Generator(device=self.device).manual_seed(config.seed)
        self.conditioned = bool(getattr(self.model.config, "condition_on_current", False))
        self.traced = TracedSampleStep(self.model) if config.traced else None
        reference = loaded.body_reference if config.bone_fit else None
        # the training body, whose bone lengths the candidates' filled joints are fitted to
        self.training_body = None if reference is None else BodyMap(reference, loaded.skeleton)
        self.linear = linear_expert(loaded.payload, config)
        self.linear_factors = linear_expert_factors(config, self.model.config.num_joints)
        tables = uncertainty_factors(config), uncertainty_factors(config, adapted=True)
        self.sigma_parts = SigmaParts(tables[0], loaded.skeleton.parents, tables[1])
        self.outliers = expert_outliers(config)
        # one recurrent state per completion candidate of a tick (a particle): each tick's
        # candidate of a particle is drawn from that particle's state, which goes on from it
        self.particles = max(1, config.num_candidates)
        self.reset()

    def reset(self) -> None:
        """Every particle back to the initial state."""
        self.state = self.model.initial_state(1, self.device).repeat_interleave(self.particles)

    def _particles(self, count: int) -> FlowState:
        """The states of ``count`` draws: particles 0, 1, … in turn (batch ``count``)."""
        return self.state.select(torch.arange(count, device=self.device) % self.particles)

    def _tensors(self, history: History, controls: np.ndarray) -> tuple[torch.Tensor, ...]:
        """Standardised model inputs for N frames after ``history``.

        controls (N, 3): each frame's control -> history (N, Th, V, 3), its mask (N, Th, V),
        controls (N, Th + 1, 3).
        """
        num_joints = self.model.config.num_joints
        poses, masks, past = history.arrays(num_joints)
        poses = self.standardiser.normalise_poses(poses) * masks[..., None]
        frames = len(controls)
        sequence = np.concatenate(
            [np.broadcast_to(past, (frames, *past.shape)), controls[:, None]], axis=1
        )
        sequence = self.standardiser.normalise_controls(sequence)

        def as_tensor(a: np.ndarray, dtype: torch.dtype = torch.float32) -> torch.Tensor:
            tensor = torch.as_tensor(np.ascontiguousarray(a), dtype=dtype, device=self.device)
            return tensor[None].expand(frames, *a.shape)

        return (
            as_tensor(poses),
            as_tensor(masks, torch.bool),
            torch.as_tensor(sequence, dtype=torch.float32, device=self.device),
        )

    def _sample(
        self,
        inputs: tuple[torch.Tensor, ...],
        state: FlowState,
        temperature: float,
        draws: int,
    ) -> tuple[torch.Tensor, FlowState]:
        """``draws`` flow draws per frame of ``inputs`` (history, its mask, controls and, for a
        model conditioned on the current frame, current and its mask; N rows each) at
        ``temperature``, the draws of a frame adjacent (traced or eager: the same latents; the
        traced step computes each frame's condition once for all its draws)."""
        shape = (inputs[0].shape[0] * draws, self.model.config.num_joints, 3)
        z = torch.randn(shape, generator=self.generator, device=self.device) * temperature
        if self.traced is not None:
            return self.traced(*inputs[:3], state, z, *inputs[3:])
        hist, hist_mask, controls, *current = (t.repeat_interleave(draws, 0) for t in inputs)
        observed = dict(zip(("current", "current_mask"), current))
        return self.model.sample_step(hist, hist_mask, controls, state, z=z, **observed)

    def _current(self, observed: np.ndarray, mask: np.ndarray) -> tuple[torch.Tensor, ...]:
        """observed (N, V, 3), mask (N, V) -> standardised (N, V, 3) and (N, V)."""
        standard = np.where(
            mask[..., None], self.standardiser.normalise_poses(np.nan_to_num(observed)), 0.0
        )
        current = torch.as_tensor(standard, dtype=torch.float32, device=self.device)
        return current, torch.as_tensor(mask, device=self.device)

    def _candidates(
        self,
        history: History,
        observed: np.ndarray,
        mask: np.ndarray,
        controls: np.ndarray,
        state: FlowState,
        count: int,
    ) -> tuple[np.ndarray, FlowState]:
        """``count`` draws of each of N frames after ``history``, draw c of frame n from entry
        n·C + c of ``state`` (batch N·C).

        observed (N, V, 3), mask (N, V), controls (N, 3) -> candidates (N, C, V, 3) metres and the
        state after each draw (batch N·C).
        """
        inputs = self._tensors(history, controls)
        if self.conditioned:
            inputs += self._current(observed, mask)
        samples, states = self._sample(inputs, state, self.config.candidate_temperature, count)
        candidates = self.standardiser.denormalise_poses(samples.double().cpu().numpy())
        return candidates.reshape(len(observed), count, *candidates.shape[1:]), states

    def _estimate(
        self, candidates: np.ndarray, observed: np.ndarray, mask: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """candidates (C, V, 3) of one frame -> completed (V, 3), uncertainty (V,). With
        ``bone_fit``, each candidate's filled joints between observed ones (an elbow, a knee, the
        hips) first take the training body's bone lengths (the input is in that body's
        proportions): their mean and spread are those of the poses the body allows. Free
        branches (a whole arm) are left as drawn: fitted one by one, their mean moved away."""
        weights = self._agreement_weights(candidates, observed, mask)
        if self.training_body is not None:
            candidates = np.where(mask[:, None], observed, candidates)
            candidates = self.training_body.fit_bones(candidates, mask, branches=False)
        mean = np.einsum("n,nvc->vc", weights, candidates)
        # Draws at temperature T < 1 concentrate around the posterior's centre, which lowers the
        # Monte Carlo error of the mean; their spread scaled by 1/T estimates the spread at T = 1
        # (exact for a linear flow).
        spread = np.sqrt(np.einsum("n,nv->v", weights, ((candidates - mean) ** 2).mean(axis=-1)))
        spread = spread / max(self.config.candidate_temperature, 1e-6)
        return np.where(mask[:, None], observed, mean), np.where(mask, 0.0, spread)

    def _with_linear_expert(self, estimate: Estimate, mask: np.ndarray) -> Estimate:
        scale = self.config.uncertainty_scale
        parts, outliers = self.sigma_parts, self.outliers
        return with_linear_expert(
            estimate, mask, self.linear, scale, self.linear_factors, parts, outliers=outliers
        )

    @torch.inference_mode()
    def complete(
        self, history: History, observed: np.ndarray, mask: np.ndarray, control: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The tick's frame: one candidate per particle, drawn from its state; every particle goes
        on from its own draw (sampling a frame leaves the state of encoding it), so the
        candidates of later ticks keep the modes of the past ones (an arm raised or not)."""
        candidates, self.state = self._candidates(
            history,
            observed[None],
            mask[None],
            np.asarray(control, float)[None],
            self.state,
            self.particles,
        )
        return self._with_linear_expert(self._estimate(candidates[0], observed, mask), mask)

    def _estimates(
        self, candidates: np.ndarray, observed: np.ndarray, mask: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`_estimate` of N frames: candidates (N, C, V, 3) -> (N, V, 3), (N, V)."""
        estimates = [
            self._with_linear_expert(self._estimate(c, o, m), m)
            for c, o, m in zip(candidates, observed, mask)
        ]
        return np.stack([e[0] for e in estimates]), np.stack([e[1] for e in estimates])

    @torch.inference_mode()
    def complete_frames(
        self, history: History, observed: np.ndarray, mask: np.ndarray, controls: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """N frames that each follow ``history`` directly, in one flow call of ``frame_candidates``
        draws each; the state is kept.

        observed (N, V, 3), mask (N, V), controls (N, 3) -> completed (N, V, 3),
        uncertainty (N, V).
        """
        count = max(1, self.config.frame_candidates)
        state = self._particles(len(observed) * count)
        candidates, _ = self._candidates(history, observed, mask, controls, state, count)
        return self._estimates(candidates, observed, mask)

    @torch.inference_mode()
    def complete_with_frames(
        self,
        history: History,
        observed: np.ndarray,
        mask: np.ndarray,
        control: np.ndarray,
        frames_observed: np.ndarray,
        frames_mask: np.ndarray,
        frames_controls: np.ndarray,
    ) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
        """:meth:`complete` of a frame (observed (V, 3), mask (V,), control (3,); the state goes
        on from it) and :meth:`complete_frames` of N frames (their arrays as there), all
        following ``history`` directly, in one flow call: the frame's ``num_candidates`` draws
        as rows of ``frame_candidates`` draws (when they divide it; else two calls).
        """
        per_row = max(1, self.config.frame_candidates)
        rows, left = divmod(self.particles, per_row)
        if left:
            return (
                self.complete(history, observed, mask, control),
                self.complete_frames(history, frames_observed, frames_mask, frames_controls),
            )
        repeat = np.concatenate
        candidates, states = self._candidates(
            history,
            repeat([np.repeat(observed[None], rows, axis=0), frames_observed]),
            repeat([np.repeat(mask[None], rows, axis=0), frames_mask]),
            repeat([np.repeat(np.asarray(control, float)[None], rows, axis=0), frames_controls]),
            # the tick's rows: particles 0 … P-1 in order; then each frame's from particle 0 on
            self._particles(self.particles + len(frames_observed) * per_row),
            per_row,
        )
        own = candidates[:rows].reshape(self.particles, *candidates.shape[2:])
        self.state = states.select(slice(0, self.particles))
        return (
            self._with_linear_expert(self._estimate(own, observed, mask), mask),
            self._estimates(candidates[rows:], frames_observed, frames_mask),
        )

    def _agreement_weights(
        self, candidates: np.ndarray, observed: np.ndarray, mask: np.ndarray
    ) -> np.ndarray:
        """Importance weights ∝ exp(-|candidate - observation|² / 2σ²) over the observed joints.

        A model conditioned on the current frame already samples p(missing | observed): its
        candidates are weighted equally. The weighting serves history-only (paper-faithful) models.
        """
        if self.conditioned or not mask.any():
            return np.full(len(candidates), 1.0 / len(candidates))
        squared = ((candidates[:, mask] - observed[mask]) ** 2).sum(axis=(1, 2))
        logits = -squared / (2.0 * self.config.agreement_sigma_m**2)
        weights = np.exp(logits - logits.max())
        return weights / weights.sum()

    @torch.inference_mode()
    def futures(
        self, history: History, control: np.ndarray, count: int, horizon: int
    ) -> np.ndarray:
        num_joints = self.model.config.num_joints
        if count <= 0 or horizon <= 0:
            return np.zeros((max(count, 0), max(horizon, 0), num_joints, 3))
        per_future = np.broadcast_to(np.asarray(control, float), (count, 3))
        hist, hist_mask, controls = (t.contiguous() for t in self._tensors(history, per_future))
        state = self._particles(count)  # each future goes on from a particle of its own
        shape = (horizon, count, num_joints, 3)
        z = future_noise(shape, self.generator, self.config)
        if self.traced is not None:  # one TorchScript call for the whole rollout
            samples, _ = self.traced.rollout(hist, hist_mask, controls, state, z)
        else:
            samples, _ = eager_rollout(self.model, hist, hist_mask, controls, state, z)
        return self.standardiser.denormalise_poses(samples.double().cpu().numpy())
