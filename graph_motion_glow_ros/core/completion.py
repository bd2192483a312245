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

``StreamingCompleter.complete_frame`` does steps 1 and 2 for a frame between ticks (an input
frame at the capture rate) and leaves the completer as the latest tick left it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from graph_motion_glow_ros.core.body import (
    IDENTITY_BODY,
    BodyMap,
    BodyReference,
    IdentityBodyMap,
    PerformerBody,
)
from graph_motion_glow_ros.core.checkpoint import CheckpointError, LoadedModel, load_model
from graph_motion_glow_ros.core.completion_config import CompletionConfig
from graph_motion_glow_ros.core.config_files import resolve_device
from graph_motion_glow_ros.core.expert_correction import stored_linear_expert
from graph_motion_glow_ros.core.fillers import Filler, FlowFiller, History
from graph_motion_glow_ros.core.future_control import LearnedControl, stored_future_control
from graph_motion_glow_ros.core.future_paths import futures_to_world, held_feet
from graph_motion_glow_ros.core.pending_frames import PendingFrames, attached_results
from graph_motion_glow_ros.core.representation import (
    RootFrameEstimator,
    controls_from_root,
    integrate_controls,
    local_to_world,
    world_to_local,
)
from graph_motion_glow_ros.core.skeleton import Skeleton
from graph_motion_glow_ros.core.tick_result import TickResult

BUNDLED_MODEL = Path(__file__).resolve().parents[1] / "models" / "stmg_realtime.pt"


class ModelLoadError(ValueError):
    """The model file is missing, corrupt or incompatible; the message names the file."""


@dataclass(frozen=True)
class Frame:
    """One observed frame as the completer sees it before filling (root-local, performer body)."""

    mask: np.ndarray  # (V,) observed and finite
    root: np.ndarray  # (x, y, yaw) of the frame
    observed_local: np.ndarray  # (V, 3) root-local, 0 where missing
    held: np.ndarray  # (3,) the given control, else the last one
    held_is_given: bool  # a finite control came with the frame
    estimated: np.ndarray  # (3,) control estimated from the root motion
    body: "BodyMap | IdentityBodyMap"
    canonical_control: np.ndarray  # (3,) the estimated control in the model's body
    lost: bool  # every marker missing for longer than ``lost_after_s``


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
        future_control: LearnedControl | None = None,
    ) -> None:
        self.skeleton, self.fps, self.filler, self.model_id = skeleton, fps, filler, model_id
        self.config, self.future_control = config or CompletionConfig(), future_control
        self.history = History(history_length)
        self.estimator = RootFrameEstimator(skeleton, fps)
        self.body = performer_body(body_reference, skeleton, self.config)
        self.reset()

    @classmethod
    def from_checkpoint(
        cls, path: str | Path | None, config: CompletionConfig | None = None, device: str = "auto"
    ) -> "StreamingCompleter":
        """Load a checkpoint (None = the bundled model); raises ModelLoadError naming the file."""
        loaded, config = load_checkpoint(path, device), config or CompletionConfig()
        fps = float(loaded.payload.get("fps", 20.0))
        return flow_completer(loaded, config, loaded.skeleton, fps, loaded.body_reference)

    def reset(self) -> None:
        """Forget everything, the performer's body and what the expert learned of them too."""
        if self.body is not None:
            self.body.reset()
        self.filler.forget_performer()
        self.resynchronise()

    def resynchronise(self) -> None:
        """Forget the motion: root frame, ring buffer, recurrent state; keep the body estimate."""
        self.history = History(self.history.length)  # rebound: a frame view shares the old one
        self.estimator.reset()
        self.filler.reset()
        self.root: np.ndarray | None = None
        self.last_local: np.ndarray | None = None
        # the latest two ticks' completions (V, 3) world and the latest's uncertainty (V,)
        self.latest_world: np.ndarray | None = None
        self.previous_world: np.ndarray | None = None
        self.latest_uncertainty = np.zeros(self.skeleton.num_joints)
        self.tick_frame: Frame | None = None  # the latest tick's frame: its futures start there
        self.control = np.zeros(3)
        self.recent_motion = self.config.recent_motion(self.fps, self.future_control)
        self.control_spread = self.config.control_spread()
        self.lost_frames, self._was_lost = 0, False

    def tick(
        self,
        positions: np.ndarray,
        mask: np.ndarray,
        control: np.ndarray | None = None,
        num_futures: int | None = None,
    ) -> TickResult:
        """Complete one model frame, advance the completer by it, sample the futures.

        positions (V, 3) world metres (NaN = missing), mask (V,) True = observed, control (3,) or
        None (then the control is estimated from the root motion); ``num_futures`` overrides K.
        """
        started = time.perf_counter()
        frame = self._observe(positions, mask, control, update_body=True)
        observed = frame.body.to_canonical(frame.observed_local)
        # a frame whose bones the body estimate rejects (a swapped or ghost marker) teaches nothing
        if self.body is None or self.body.latest_frame_agrees:
            self.filler.observe_performer(observed, frame.mask)
        canonical, uncertainty = self.filler.complete(
            self.history, observed, frame.mask, frame.canonical_control
        )
        return self._advance(frame, canonical, uncertainty, control, num_futures, started)

    def _advance(
        self,
        frame: "Frame",
        canonical: np.ndarray,
        uncertainty: np.ndarray,
        control: np.ndarray | None,
        num_futures: int | None,
        started: float,
    ) -> TickResult:
        """The end of a tick: its filled frame into the ring buffer, its outputs and futures."""
        self.history.push(canonical, frame.mask, frame.canonical_control)
        result = self._result(frame, canonical, uncertainty, started)
        self.root, self.last_local = frame.root, result.local
        self.control = frame.estimated if control is None else frame.held
        self.recent_motion.append(frame.estimated)
        self.previous_world, self.latest_world = self.latest_world, result.completed
        self.latest_uncertainty, self.tick_frame = result.uncertainty, frame
        count = self.config.num_futures if num_futures is None else num_futures
        if count <= 0:
            return result
        futures = self.sample_futures(count)
        elapsed_ms = 1000.0 * (time.perf_counter() - started)
        return replace(
            result, futures=futures, future_mean=futures.mean(axis=0), inference_ms=elapsed_ms
        )

    def complete_frame(
        self, positions: np.ndarray, mask: np.ndarray, control: np.ndarray | None = None
    ) -> TickResult:
        """The completion ``tick`` would give for this frame (taken as the next model frame after
        the latest tick), without futures, leaving the completer as it was (ring buffer, root
        frame, recurrent state, body estimate). The filler draws from its generator: a caller on
        another thread than the ticks completes on a fork (core.live_lanes)."""
        return self.complete_frames(positions[None], mask[None], [control])[0]

    def complete_frames(
        self,
        positions: np.ndarray,
        masks: np.ndarray,
        controls: Sequence[np.ndarray | None],
        since_tick: Sequence[float] | None = None,
    ) -> list[TickResult]:
        """:meth:`complete_frame` of N frames, each taken as the next model frame after the
        latest tick, in one flow call where the filler can (``complete_frames``).

        positions (N, V, 3), masks (N, V), one control (3,) or None per frame; ``since_tick``:
        each frame's time after the latest tick's frame in model periods (see
        :func:`~.pending_frames.toward_latest_tick`; None: one period).
        """
        started = time.perf_counter()
        if self.config.frame_fill == "attached" and self.latest_world is not None:
            return attached_results(self, positions, masks, since_tick, started)
        pending = PendingFrames.observe(self, positions, masks, controls)
        filled: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        if pending.together and hasattr(self.filler, "complete_frames"):
            filled = pending.filled(*self.filler.complete_frames(self.history, *pending.inputs()))
        return pending.results(self, filled, since_tick, started)

    def _result(
        self,
        frame: "Frame",
        canonical: np.ndarray,
        uncertainty: np.ndarray,
        started: float,
    ) -> TickResult:
        """The outputs, without futures, for a frame filled in the model's body (canonical
        (V, 3), uncertainty (V,))."""
        body, mask = frame.body, frame.mask
        completed = np.where(mask[:, None], frame.observed_local, body.to_performer(canonical))
        completed = body.fit_bones(completed, mask) if self.config.bone_fit else completed
        world = local_to_world(completed, frame.root)
        return TickResult(
            completed=world,
            observed=mask,
            uncertainty=uncertainty * body.joint_factors * self.config.uncertainty_scale,
            futures=np.zeros((0, self.config.horizon, self.skeleton.num_joints, 3)),
            future_mean=np.repeat(world[None], self.config.horizon, axis=0),
            predicted_only=bool(frame.lost or not mask.any()),
            inference_ms=1000.0 * (time.perf_counter() - started),
            estimated_control=frame.estimated,
            root=frame.root,
            local=completed,
        )

    def _observe(
        self,
        positions: np.ndarray,
        mask: np.ndarray,
        control: np.ndarray | None,
        update_body: bool,
    ) -> "Frame":
        """Validity, loss of track, root frame, estimated control and body map of one frame."""
        positions = np.asarray(positions, dtype=np.float64)
        mask = np.asarray(mask, dtype=bool) & np.isfinite(positions).all(axis=1)
        given = control is not None and bool(np.all(np.isfinite(control)))
        held = np.asarray(control, float) if given else self.control
        self.lost_frames = 0 if mask.any() else self.lost_frames + 1
        lost = self.lost_frames > self.config.lost_after_s * self.fps
        if self.returns_after_loss(mask):
            self.resynchronise()  # markers came back after a total loss: resynchronise on them
        self._was_lost = lost
        root = root_frame(
            self.estimator, positions, mask, held, self.fps, self.root, self.last_local
        )
        # no facing seen since start: a provisional frame (yaw 0) under the observed joints
        if root is None:
            centre = positions[mask, :2].mean(axis=0) if mask.any() else np.zeros(2)
            root = np.array([centre[0], centre[1], 0.0])
        observed_local = world_to_local(np.where(mask[:, None], positions, 0.0), root)
        estimated = (  # the control of the root's motion since the latest tick
            self.control
            if self.root is None
            else controls_from_root(np.stack([self.root, root]), self.fps)[1]
        )
        body = self._body_map(observed_local, mask, update_body)
        return Frame(
            mask=mask,
            root=root,
            observed_local=observed_local,
            held=held,
            held_is_given=given,
            estimated=estimated,
            body=body,
            canonical_control=body.control_to_canonical(estimated),
            lost=lost,
        )

    def returns_after_loss(self, seen: np.ndarray) -> bool:
        """Whether a frame with these joints seen (V,) bool, observed and finite, brings markers
        back after a total loss: the completer resynchronises on it."""
        return bool(seen.any() and self.root is not None and self._was_lost)

    def sample_futures(self, count: int) -> np.ndarray:
        """K = ``count`` futures (K, H, V, 3) in world coordinates after the latest tick's pose,
        from the ring buffer and recurrent state it left: its given control held, else the
        ``recent_motion``'s, each future about it by ``control_spread`` (core.future_paths); see
        :func:`held_feet`. Empty before a tick."""
        frame, current = self.tick_frame, self.latest_world
        if count <= 0 or frame is None or current is None:
            return np.zeros((0, self.config.horizon, self.skeleton.num_joints, 3))
        given, poses = frame.held_is_given, self.history.poses
        control = frame.held if given else self.recent_motion.control(poses, frame.body)
        deviations = self.control_spread.deviations(count)
        canonical = frame.body.control_to_canonical(control) + deviations
        futures = self.filler.futures(self.history, canonical, count, self.config.horizon)
        local = frame.body.to_performer(futures)
        controls = control + frame.body.control_to_performer(deviations)
        world = futures_to_world(local, frame.root, controls, self.fps)
        return held_feet(world, current, self.skeleton, self.fps, self.config.foot_lock_settings())

    def body_diagnostics(self) -> dict[str, object]:
        """The performer for diagnostics: the body estimate's scale, (un)calibrated bones and
        rejected samples, and what the filler's linear expert has learned."""
        learned = self.filler.performer_diagnostics()
        if self.body is not None:
            return self.body.diagnostics() | learned
        reason = "the model has no body reference" if self.config.body_estimation else "disabled"
        return {"body_estimation": f"off ({reason})", "body_scale": 1.0} | learned

    def _body_map(
        self, observed_local: np.ndarray, mask: np.ndarray, update: bool
    ) -> BodyMap | IdentityBodyMap:
        """The performer ↔ canonical map, with this frame's bones added when ``update``."""
        if self.body is None:
            return IDENTITY_BODY
        return self.body.update(observed_local, mask) if update else self.body.map


def performer_body(
    reference: BodyReference | None, skeleton: Skeleton, config: CompletionConfig
) -> PerformerBody | None:
    """The online estimate of the performer's bones that ``config`` asks for; None without the
    model's reference body or with ``body_estimation`` off."""
    if reference is None or not config.body_estimation:
        return None
    return PerformerBody(
        reference, skeleton, config.body_window, config.body_min_samples, config.body_outlier_ratio
    )


def flow_completer(
    loaded: LoadedModel,
    config: CompletionConfig,
    skeleton: Skeleton,
    fps: float,
    body_reference: BodyReference | None,
) -> StreamingCompleter:
    """The streaming completer of a loaded flow model: its filler, ring-buffer length, id and
    the futures' learned control (when ``config`` wants it), on ``skeleton`` at ``fps``."""
    return StreamingCompleter(
        skeleton,
        fps,
        FlowFiller(loaded, config),
        config,
        history_length=loaded.model.config.history_len,
        model_id=loaded.model_id,
        body_reference=body_reference,
        future_control=stored_future_control(loaded.payload, config.learned_future_control),
    )


def load_checkpoint(path: str | Path | None, device: str = "auto") -> LoadedModel:
    """A checkpoint (None = the bundled model) on ``device``; ModelLoadError names the file."""
    path = Path(path) if path else BUNDLED_MODEL
    device = str(resolve_device(device))
    try:
        loaded = load_model(path, device)
        stored_linear_expert(loaded.payload, linear=True, corrected=True)  # stored parts readable
        stored_future_control(loaded.payload, wanted=True)
    except CheckpointError as exc:
        raise ModelLoadError(str(exc)) from exc
    except (RuntimeError, OSError) as exc:
        raise ModelLoadError(f"{path}: cannot load model on {device} ({exc})") from exc
    except ValueError as exc:
        raise ModelLoadError(f"{path}: {exc}") from exc
    return loaded


def root_frame(
    estimator: RootFrameEstimator,
    positions: np.ndarray,
    mask: np.ndarray,
    control: np.ndarray,
    fps: float,
    previous: np.ndarray | None,
    last_local: np.ndarray | None,
) -> np.ndarray | None:
    """The frame's root (x, y, yaw): the causal estimate when the hips are seen; else the ground
    plane aligning the observed joints with the previous completed pose (``last_local``, root
    ``previous``); else dead-reckoning with ``control``; None before any root is known."""
    estimate = estimator.update(positions, mask)
    if estimate is not None:
        return np.asarray(estimate)
    if previous is None:
        return None
    predicted = integrate_controls(np.stack([control, control]), fps, previous)[1]
    if last_local is not None and mask.sum() >= 2:
        return align_ground_plane(last_local[mask], positions[mask], predicted)
    return predicted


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
