"""Streaming completion: what the live node does on every tick (docs/ros.md), ROS-free.

One ``StreamingCompleter.tick`` takes the current world-frame observation (NaN =
missing, plus a validity mask) and an optional control, and returns the completed
pose (observed joints passed through unchanged), a per-joint uncertainty and K
sampled futures of H frames. The same object is used by the ``completer`` node
and by ``evaluate stream``, so offline figures measure the code that runs live.

Per tick:
1. root frame: the causal estimator when the hips are seen; otherwise the ground-plane
   rigid transform (yaw + translation) aligning the observed joints with the previous
   completed pose; otherwise dead-reckoning with the control (before any facing is seen: a
   provisional yaw-0 frame under the observed joints, so that they still pass through);
2. the observation is expressed in that root frame and handed to a *filler*: the flow
   (N candidates from p(x_t | observed part, history, controls), weighted by agreement
   with the observed markers; estimate = weighted mean, uncertainty = weighted spread)
   or a baseline (ridge regression, hold-last);
3. the completed frame enters the 10-frame ring buffer with its validity mask;
4. futures: K samples x H frames with the control held constant, integrated into world.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

from graph_motion_glow_ros.core.body import BodyEstimator, BodyMap, BodyReference
from graph_motion_glow_ros.core.checkpoint import CheckpointError, LoadedModel, load_model
from graph_motion_glow_ros.core.config_files import reject_unknown_keys, resolve_device
from graph_motion_glow_ros.core.model import FlowState
from graph_motion_glow_ros.core.representation import (
    RootFrameEstimator,
    controls_from_root,
    integrate_controls,
    local_to_world,
    world_to_local,
)
from graph_motion_glow_ros.core.skeleton import Skeleton
from graph_motion_glow_ros.core.traced import TracedSampleStep, eager_rollout

BUNDLED_MODEL = Path(__file__).resolve().parents[1] / "models" / "stmg_realtime.pt"


class ModelLoadError(ValueError):
    """The model file is missing, corrupt or incompatible; the message names the file."""


@dataclass
class CompletionConfig:
    """Streaming completion settings (the node's parameters of the same names)."""

    num_candidates: int = 16  # flow draws per tick for the completion estimate
    num_futures: int = 8  # K
    horizon: int = 20  # H frames (1 s at 20 fps)
    temperature: float = 1.0  # futures
    candidate_temperature: float = 0.5  # completion candidates (their spread is rescaled by 1/T)
    agreement_sigma_m: float = 0.05  # weighting of candidates by distance to the observed markers
    lost_after_s: float = 0.5  # all markers missing longer than this: pure prediction, then resync
    seed: int = 0
    # run the flow's sampling step as one TorchScript call (core.traced); False: eager
    traced: bool = True
    # published spread = candidate spread x this (for the bundled model, chosen on val streams)
    uncertainty_scale: float = 3.8
    # estimate the performer's bones online and map them to the model's
    body_estimation: bool = True
    body_window: int = 200  # length samples per bone in the running median (10 s at 20 fps)
    # samples before a bone counts as calibrated and outliers are rejected
    body_min_samples: int = 5
    # a sample this far (relative) from a calibrated estimate is rejected
    body_outlier_ratio: float = 0.25

    @classmethod
    def from_mapping(cls, values: dict[str, Any]) -> "CompletionConfig":
        reject_unknown_keys(cls, values, "completion config")
        return cls(**values)


@dataclass
class TickResult:
    """Outputs of one tick; world frame, metres."""

    completed: np.ndarray  # (V, 3)
    observed: np.ndarray  # (V,) bool
    uncertainty: np.ndarray  # (V,) metres, 0 for observed joints
    futures: np.ndarray  # (K, H, V, 3)
    future_mean: np.ndarray  # (H, V, 3)
    predicted_only: bool
    inference_ms: float
    estimated_control: np.ndarray  # (3,) forward m/s, left m/s, yaw rad/s
    root: np.ndarray = field(default_factory=lambda: np.zeros(3))  # (x, y, yaw)
    local: np.ndarray | None = None  # (V, 3) completed pose in the root frame
    body_scale: float = 1.0  # estimated performer / canonical body scale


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
        """(count, horizon, V, 3) local poses, frame h in its own root frame."""

    def reset(self) -> None:
        """Forget any recurrent state."""


class FlowFiller:
    """Completion and futures from a trained flow, with explicit recurrent state."""

    def __init__(self, loaded: LoadedModel, config: CompletionConfig) -> None:
        self.model = loaded.model
        self.standardiser = loaded.standardiser
        self.config = config
        self.device = next(self.model.parameters()).device
        self.generator = torch.Generator(device=self.device).manual_seed(config.seed)
        self.conditioned = bool(getattr(self.model.config, "condition_on_current", False))
        self.traced = TracedSampleStep(self.model) if config.traced else None
        self.reset()

    def reset(self) -> None:
        self.state = self.model.initial_state(1, self.device)

    def _tensors(
        self, history: History, control: np.ndarray, batch: int
    ) -> tuple[torch.Tensor, ...]:
        num_joints = self.model.config.num_joints
        poses, masks, controls = history.arrays(num_joints)
        poses = self.standardiser.normalise_poses(poses) * masks[..., None]
        controls = self.standardiser.normalise_controls(
            np.concatenate([controls, control[None]], axis=0)
        )

        def as_tensor(a: np.ndarray, dtype: torch.dtype = torch.float32) -> torch.Tensor:
            tensor = torch.as_tensor(np.ascontiguousarray(a), dtype=dtype, device=self.device)
            return tensor[None].expand(batch, *a.shape)

        return as_tensor(poses), as_tensor(masks, torch.bool), as_tensor(controls)

    def _sample(
        self,
        hist: torch.Tensor,
        hist_mask: torch.Tensor,
        controls: torch.Tensor,
        state: FlowState,
        temperature: float,
        current: torch.Tensor | None = None,
        current_mask: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, FlowState]:
        """One flow draw per batch entry at ``temperature`` (traced or eager: the same latents)."""
        shape = (hist.shape[0], self.model.config.num_joints, 3)
        z = torch.randn(shape, generator=self.generator, device=self.device) * temperature
        if self.traced is not None:
            return self.traced(hist, hist_mask, controls, state, z, current, current_mask)
        return self.model.sample_step(
            hist, hist_mask, controls, state, current=current, current_mask=current_mask, z=z
        )

    def _current(
        self, observed: np.ndarray, mask: np.ndarray, batch: int
    ) -> tuple[torch.Tensor, torch.Tensor]:
        standard = np.where(
            mask[:, None], self.standardiser.normalise_poses(np.nan_to_num(observed)), 0.0
        )
        current = torch.as_tensor(standard, dtype=torch.float32, device=self.device)[None].expand(
            batch, -1, -1
        )
        current_mask = torch.as_tensor(mask, device=self.device)[None].expand(batch, -1)
        return current, current_mask

    @torch.inference_mode()
    def complete(
        self, history: History, observed: np.ndarray, mask: np.ndarray, control: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        count = max(1, self.config.num_candidates)
        hist, hist_mask, controls = self._tensors(history, control, count)
        current, current_mask = self._current(observed, mask, count)
        if not self.conditioned:
            current, current_mask = None, None
        samples, states = self._sample(
            hist,
            hist_mask,
            controls,
            self.state.repeat_interleave(count),
            self.config.candidate_temperature,
            current,
            current_mask,
        )
        # (N, V, 3)
        candidates = self.standardiser.denormalise_poses(samples.double().cpu().numpy())
        weights = self._agreement_weights(candidates, observed, mask)
        mean = np.einsum("n,nvc->vc", weights, candidates)
        # Draws at temperature T < 1 concentrate around the posterior's centre, which lowers the
        # Monte Carlo error of the mean; their spread scaled by 1/T estimates the spread at T = 1
        # (exact for a linear flow).
        spread = np.sqrt(np.einsum("n,nv->v", weights, ((candidates - mean) ** 2).mean(axis=-1)))
        spread = spread / max(self.config.candidate_temperature, 1e-6)
        completed = np.where(mask[:, None], observed, mean)
        uncertainty = np.where(mask, 0.0, spread)
        # The recurrent state goes on from the candidate nearest the estimate: sampling a frame
        # leaves the same state as encoding it, so this saves a second pass through the flow on
        # every tick.
        nearest = int(((candidates - completed) ** 2).sum(axis=(1, 2)).argmin())
        self.state = states.select(nearest)
        return completed, uncertainty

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
        hist, hist_mask, controls = (
            t.contiguous() for t in self._tensors(history, control, count)
        )
        state = self.state.repeat_interleave(count)
        z = torch.randn(
            (horizon, count, num_joints, 3), generator=self.generator, device=self.device
        )
        z = z * self.config.temperature
        if self.traced is not None:  # one TorchScript call for the whole rollout
            samples, _ = self.traced.rollout(hist, hist_mask, controls, state, z)
        else:
            samples, _ = eager_rollout(self.model, hist, hist_mask, controls, state, z)
        return self.standardiser.denormalise_poses(samples.double().cpu().numpy())


class StreamingCompleter:
    """Root frame, ring buffer, completion and futures for one tracked person."""

    def __init__(
        self,
        skeleton: Skeleton,
        fps: float,
        filler: Filler,
        config: CompletionConfig | None = None,
        history_length: int = 10,
        model_id: str = "",
        body_reference: BodyReference | None = None,
    ) -> None:
        self.skeleton = skeleton
        self.fps = fps
        self.filler = filler
        self.config = config or CompletionConfig()
        self.model_id = model_id
        self.history = History(history_length)
        self.estimator = RootFrameEstimator(skeleton, fps)
        self.body: BodyEstimator | None = None
        self.body_map: BodyMap | None = None
        if body_reference is not None and self.config.body_estimation:
            self.body = BodyEstimator(
                body_reference,
                skeleton,
                self.config.body_window,
                self.config.body_min_samples,
                self.config.body_outlier_ratio,
            )
            self.body_map = BodyMap(body_reference, skeleton)
        self.reset()

    @classmethod
    def from_checkpoint(
        cls, path: str | Path | None, config: CompletionConfig | None = None, device: str = "auto"
    ) -> "StreamingCompleter":
        """Load a checkpoint (None = the bundled model); raises ModelLoadError naming the file."""
        path = Path(path) if path else BUNDLED_MODEL
        device = str(resolve_device(device))
        try:
            loaded = load_model(path, device)
        except CheckpointError as exc:
            raise ModelLoadError(str(exc)) from exc
        except (RuntimeError, OSError) as exc:
            raise ModelLoadError(f"{path}: cannot load model on {device} ({exc})") from exc
        config = config or CompletionConfig()
        return cls(
            loaded.skeleton,
            float(loaded.payload.get("fps", 20.0)),
            FlowFiller(loaded, config),
            config,
            history_length=loaded.model.config.history_len,
            model_id=loaded.model_id,
            body_reference=body_reference_of(loaded),
        )

    def reset(self) -> None:
        """Forget everything, the performer's body included (a new performer or clip)."""
        if self.body is not None:
            self.body.reset()
        if self.body_map is not None:
            self.body_map.set_bone_factors(np.ones(self.skeleton.num_joints))
        self.resynchronise()

    def resynchronise(self) -> None:
        """Forget the motion: root frame, ring buffer, recurrent state; keep the body estimate."""
        self.history.clear()
        self.estimator.reset()
        self.filler.reset()
        self.root: np.ndarray | None = None
        self.last_local: np.ndarray | None = None
        self.control = np.zeros(3)
        self.lost_frames = 0
        self._was_lost = False

    def _root_frame(
        self, positions: np.ndarray, mask: np.ndarray, control: np.ndarray
    ) -> np.ndarray | None:
        estimate = self.estimator.update(positions, mask)
        if estimate is not None:
            return np.asarray(estimate)
        if self.root is None:
            return None
        predicted = integrate_controls(np.stack([control, control]), self.fps, self.root)[1]
        if self.last_local is not None and mask.sum() >= 2:
            return align_ground_plane(self.last_local[mask], positions[mask], predicted)
        return predicted

    def tick(
        self,
        positions: np.ndarray,
        mask: np.ndarray,
        control: np.ndarray | None = None,
        num_futures: int | None = None,
    ) -> TickResult:
        """positions (V, 3) world metres (NaN = missing), mask (V,) True = observed,
        control (3,) or None."""
        started = time.perf_counter()
        positions = np.asarray(positions, dtype=np.float64)
        mask = np.asarray(mask, dtype=bool) & np.isfinite(positions).all(axis=1)
        held = (
            self.control
            if control is None or not np.all(np.isfinite(control))
            else np.asarray(control, float)
        )
        self.lost_frames = 0 if mask.any() else self.lost_frames + 1
        lost = self.lost_frames > self.config.lost_after_s * self.fps
        if mask.any() and self.root is not None and self.lost_frames == 0 and self._was_lost:
            self.resynchronise()  # markers came back after a total loss: resynchronise on them
        self._was_lost = lost
        root = self._root_frame(positions, mask, held)
        # no facing seen since start: a provisional frame (yaw 0) under the observed joints
        if root is None:
            centre = positions[mask, :2].mean(axis=0) if mask.any() else np.zeros(2)
            root = np.array([centre[0], centre[1], 0.0])
        observed_local = world_to_local(np.where(mask[:, None], positions, 0.0), root)
        estimated = self._estimated_control(root)
        body = self._body_map(observed_local, mask)
        canonical_control = body.control_to_canonical(estimated)
        canonical, uncertainty = self.filler.complete(
            self.history, body.to_canonical(observed_local), mask, canonical_control
        )
        completed = np.where(mask[:, None], observed_local, body.to_performer(canonical))
        uncertainty = uncertainty * body.joint_factors * self.config.uncertainty_scale
        self.history.push(canonical, mask, canonical_control)
        self.root, self.last_local, self.control = (
            root,
            completed,
            estimated if control is None else held,
        )
        count = self.config.num_futures if num_futures is None else num_futures
        future_control = (
            held if control is not None and np.all(np.isfinite(control)) else estimated
        )
        local_futures = body.to_performer(
            self.filler.futures(
                self.history, body.control_to_canonical(future_control), count, self.config.horizon
            )
        )
        futures = self._futures_to_world(local_futures, root, future_control)
        return TickResult(
            completed=local_to_world(completed, root),
            observed=mask,
            uncertainty=uncertainty,
            futures=futures,
            future_mean=futures.mean(axis=0)
            if len(futures)
            else np.repeat(local_to_world(completed, root)[None], self.config.horizon, axis=0),
            predicted_only=bool(lost or not mask.any()),
            inference_ms=1000.0 * (time.perf_counter() - started),
            estimated_control=estimated,
            root=root,
            local=completed,
            body_scale=self.body.scale if self.body is not None else 1.0,
        )

    def body_diagnostics(self) -> dict[str, object]:
        """The body estimate for diagnostics: scale, calibrated and uncalibrated bones,
        rejected samples."""
        if self.body is None:
            reason = (
                "the model has no body reference" if self.config.body_estimation else "disabled"
            )
            return {"body_estimation": f"off ({reason})", "body_scale": 1.0}
        summary = self.body.summary()
        return {
            "body_estimation": "on",
            "body_scale": summary["scale"],
            "body_calibrated_bones": len(summary["calibrated_bones"]),
            "body_uncalibrated": " ".join(summary["uncalibrated_bones"]),
            "body_rejected_samples": summary["rejected_samples"],
        }

    def _body_map(self, observed_local: np.ndarray, mask: np.ndarray) -> BodyMap | IdentityBodyMap:
        """The performer ↔ canonical map after adding this frame's bones to the body estimate."""
        if self.body is None or self.body_map is None:
            return IDENTITY_BODY
        self.body_map.set_bone_factors(self.body.update(observed_local, mask))
        return self.body_map

    def _estimated_control(self, root: np.ndarray) -> np.ndarray:
        if self.root is None:
            return self.control
        return controls_from_root(np.stack([self.root, root]), self.fps)[1]

    def _futures_to_world(
        self, local: np.ndarray, root: np.ndarray, control: np.ndarray
    ) -> np.ndarray:
        horizon = local.shape[1] if local.ndim == 4 else 0
        roots = integrate_controls(np.repeat(control[None], horizon + 1, axis=0), self.fps, root)[
            1:
        ]
        return local_to_world(local, np.broadcast_to(roots, (*local.shape[:2], 3)))


class IdentityBodyMap:
    """The map of a model without a body reference: the performer is taken as the canonical
    body."""

    joint_factors = 1.0

    @staticmethod
    def to_canonical(local: np.ndarray) -> np.ndarray:
        return local

    to_performer = to_canonical
    control_to_canonical = to_canonical
    control_to_performer = to_canonical


IDENTITY_BODY = IdentityBodyMap()


def body_reference_of(loaded: LoadedModel) -> BodyReference | None:
    """The training body stored in a checkpoint (None for checkpoints written before it was
    stored)."""
    data = loaded.payload.get("body_reference")
    return BodyReference.from_dict(data) if data is not None else None


def align_ground_plane(
    template: np.ndarray, target: np.ndarray, fallback: np.ndarray
) -> np.ndarray:
    """Root (x, y, yaw) whose frame maps the root-local ``template`` (N, 3) best onto world
    ``target`` (N, 3).

    Least squares over yaw and horizontal translation (2-D Procrustes); ``fallback`` when
    degenerate.
    """
    a, b = template[:, :2], target[:, :2]
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    a0, b0 = a - ca, b - cb
    cross = float((a0[:, 0] * b0[:, 1] - a0[:, 1] * b0[:, 0]).sum())
    dot = float((a0 * b0).sum())
    if math.hypot(cross, dot) < 1e-6:
        yaw = float(fallback[2])
    else:
        yaw = math.atan2(cross, dot)
        yaw = float(fallback[2]) + (yaw - float(fallback[2]) + math.pi) % (2 * math.pi) - math.pi
    c, s = math.cos(yaw), math.sin(yaw)
    translation = cb - np.array([c * ca[0] - s * ca[1], s * ca[0] + c * ca[1]])
    return np.array([translation[0], translation[1], yaw])
