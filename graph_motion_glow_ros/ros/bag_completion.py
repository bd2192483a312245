"""Offline completion of an input bag with the completer node's own code, as fast as the CPU goes.

The messages of a ``core.bag_source.InputBag`` are taken in receive-time order, deserialised into
the node's message classes and parsed by the node's converters (``ros.conversions``); the node's
ROS-free bookkeeping (``core.live_session.LiveSession``) and model (``StreamingCompleter``) do the
rest. The bag's receive time is the node clock, exactly what a completer with ``use_sim_time`` sees
under ``replay --bag --clock``: a tick fires at every multiple of the model period after the first
message (where a ROS timer created before the first ``/clock`` fires), before the first message at
or after its time, and takes the newest frame. The outputs of a tick are serialized with the node's
builders and written with the tick's time as receive time.

Nothing depends on the wall clock: ticks never wait, are never skipped or degraded (the futures
budget sees zero elapsed time), so a given bag, parameters and seed give the same output bag.

``two_pass`` adds the whole-recording reconstruction (the paper's forward / time-reversed / fill,
over the recording instead of a history window): the ticks' observations are completed a second
time in reverse order by a fresh completer, and every filled joint becomes the blend of the two
estimates weighted by the distance to the last observation before and the next one after its gap
(the forward estimate alone when the gap reaches the end, the backward one alone when it starts the
recording).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseArray
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.time import Time
from std_msgs.msg import Header

from graph_motion_glow_ros.core.bag_source import MARKERS, InputBag
from graph_motion_glow_ros.core.completion import StreamingCompleter, TickResult
from graph_motion_glow_ros.core.live_lanes import complete_frame_jobs, frame_batch
from graph_motion_glow_ros.core.live_session import (
    FrameJob,
    LiveSession,
    Outputs,
    SessionConfig,
    TickJob,
)
from graph_motion_glow_ros.core.marker_mapping import MarkerMapping
from graph_motion_glow_ros.core.pending_frames import complete_frames_then_tick
from graph_motion_glow_ros.core.problems import InputProblem
from graph_motion_glow_ros.ros import conversions
from graph_motion_glow_ros.ros.recorder import message_class

# output -> (topic below the node's namespace, message type); the completer's topic names
OUTPUT_TOPICS = {
    "pose": ("completed_pose", "geometry_msgs/msg/PoseArray"),
    "cloud": ("completed_cloud", "sensor_msgs/msg/PointCloud2"),
    "samples": ("future/samples", "sensor_msgs/msg/PointCloud2"),
    "mean": ("future/mean", "trajectory_msgs/msg/MultiDOFJointTrajectory"),
}
Write = Callable[[str, int, bytes], None]  # (output name, receive time ns, serialized message)


@dataclass
class CompletedTick:
    """What one tick completed (kept for the second pass and the summary)."""

    now_ns: int  # node clock (bag receive time) of the tick
    job: TickJob
    outputs: Outputs


@dataclass
class CompletedFrame:
    """One input frame completed at the input rate (``completion_rate: input``)."""

    job: FrameJob
    outputs: Outputs


@dataclass
class Summary:
    """Counts of one offline completion."""

    markers: int = 0
    commands: int = 0
    ticks: int = 0
    frames: int = 0  # input frames completed on their own (completion_rate: input)
    counters: dict[str, int] = field(default_factory=dict)


class BagCompletion:
    """Runs the node's completion over the messages of an input bag."""

    def __init__(
        self,
        completer: StreamingCompleter,
        mapping: MarkerMapping,
        parameters: dict[str, Any],
        futures: bool = False,
    ) -> None:
        self.completer, self.mapping = completer, mapping
        self.parameters = parameters
        self.futures = futures
        self.session = LiveSession(
            completer.skeleton.num_joints,
            float(completer.fps),
            int(parameters["num_futures"]) if futures else 0,
            SessionConfig.from_parameters(parameters),
            str(completer.model_id),
        )
        self.period_ns = int(round(1e9 / float(completer.fps)))
        self.ticks: list[CompletedTick] = []
        self.frames: list[CompletedFrame] = []
        self._pending: list[FrameJob] = []  # frames since the latest tick
        self._tick_generation = self.session.generation
        self._tick_stamp_ns: int | None = None  # of the frame the latest tick completed

    def _observe(self, data: bytes, msg_class: type, receipt_ns: int) -> None:
        """One marker message, as the node's ``markers`` callback handles it: read from its bytes
        by the node's parsers (a wrong length counted, its common prefix used; a message that
        cannot be decoded counted as malformed and dropped)."""
        zero_is_missing = bool(self.parameters["zero_is_missing"])
        max_abs_m = float(self.parameters["max_abs_position_m"])
        parse = (
            conversions.serialized_pose_array_to_joints
            if msg_class is PoseArray
            else conversions.serialized_marker_array_to_joints
        )
        stamp, frame_id, observation = parse(data, self.mapping, zero_is_missing, max_abs_m)
        if InputProblem.MALFORMED in observation.problems:
            self.session.count(observation.problems)
            return
        accepted = self.session.observe(
            stamp,
            receipt_ns,
            observation.positions,
            observation.mask,
            frame_id,
            observation.problems,
        )
        if accepted:
            job = self.session.frame_job(receipt_ns, observation.positions, observation.mask)
            if job is not None:
                self._pending.append(job)

    def _complete_pending(self) -> None:
        """The frames since the latest tick, completed together against it (as the node's frame
        lane completes the frames that wait for it)."""
        jobs, self._pending = self._pending, []
        if jobs:
            results = complete_frame_jobs(
                self.completer, self._tick_generation, jobs, tick_stamp_ns=self._tick_stamp_ns
            )
            self._frames_done(jobs, results)

    def _frames_done(self, jobs: list[FrameJob], results: list[TickResult]) -> None:
        for job, result in zip(jobs, results, strict=True):
            self.frames.append(CompletedFrame(job, self.session.sanitise(job.positions, result)))
            self.session.frame_done(job, 0.0, 0.0)

    def _tick(self, now_ns: int) -> None:
        """A tick, after the frames since the previous one: both in one flow call when those all
        follow the previous tick (``complete_frames_then_tick``)."""
        jobs = self._pending
        job = self.session.tick(now_ns, 0, self.futures, str(self.parameters["default_frame_id"]))
        same = all(j.generation == self._tick_generation for j in jobs)
        if job is None or job.reset or not jobs or not same:
            self._complete_pending()
            if job is None:
                return
            if job.reset:
                self.completer.reset()
            result = self.completer.tick(job.positions, job.mask, job.control, job.num_futures)
        else:
            self._pending = []
            frames = frame_batch(jobs, self._tick_stamp_ns, self.period_ns)
            results, result = complete_frames_then_tick(
                self.completer, frames, job.positions, job.mask, job.control, job.num_futures
            )
            self._frames_done(jobs, results)
        self._tick_generation, self._tick_stamp_ns = job.generation, job.stamp_ns
        self.ticks.append(CompletedTick(now_ns, job, self.session.finish(job, result, 0.0)))

    def run(self, bag: InputBag, progress: Callable[[Iterable], Iterable] = iter) -> Summary:
        """Complete every tick of ``bag`` (results in ``self.ticks``)."""
        classes = {role: message_class(topic.msgtype) for role, topic in bag.topics.items()}
        summary = Summary()
        next_tick = (bag.start_ns // self.period_ns + 1) * self.period_ns
        for message in progress(bag.messages):
            while next_tick <= message.log_ns:
                self._tick(next_tick)
                next_tick += self.period_ns
            if message.role == MARKERS:
                self._observe(message.data, classes[MARKERS], message.log_ns)
                summary.markers += 1
            else:
                twist = deserialize_message(message.data, classes[message.role])
                self.session.command(conversions.twist_to_control(twist), message.log_ns)
                summary.commands += 1
        self._complete_pending()
        summary.ticks, summary.frames = len(self.ticks), len(self.frames)
        summary.counters = {str(k): int(v) for k, v in self.session.counters.items()}
        return summary

    def write(self, write: Write) -> None:
        """Serialize the outputs in receive-time order, on the topics the node publishes: every
        completed frame's pose and cloud at its own stamp (a tick's only when no frame came since
        the previous tick, or per tick with ``completion_rate: tick``), a tick's futures."""
        messages: list[tuple[int, str, bytes]] = []
        for frame in self.frames:
            messages += self._completion(frame.job.receipt_ns, frame.job, frame.outputs)
        per_frame = self.session.config.per_frame
        for tick in self.ticks:
            if not per_frame or tick.job.extrapolated:
                messages += self._completion(tick.now_ns, tick.job, tick.outputs)
            if self.futures:
                messages += self._futures(tick)
        for time_ns, name, data in sorted(messages, key=lambda m: m[0]):
            write(name, time_ns, data)

    def _completion(
        self, time_ns: int, job: TickJob | FrameJob, outputs: Outputs
    ) -> list[tuple[int, str, bytes]]:
        pose = conversions.serialized_pose_array(job.stamp_ns, job.frame_id, outputs.completed)
        cloud = conversions.serialized_completed_cloud(
            job.stamp_ns, job.frame_id, outputs.completed, outputs.observed, outputs.uncertainty
        )
        return [(time_ns, "pose", pose), (time_ns, "cloud", cloud)]

    def _futures(self, tick: CompletedTick) -> list[tuple[int, str, bytes]]:
        header = Header(
            frame_id=tick.job.frame_id, stamp=Time(nanoseconds=tick.job.stamp_ns).to_msg()
        )
        out, fps = tick.outputs, 1e9 / self.period_ns
        samples = conversions.future_samples_cloud(header, out.futures)
        job, joints = tick.job, self.completer.skeleton.joints
        mean = conversions.serialized_future_mean(
            job.stamp_ns, job.frame_id, out.future_mean, fps, joints
        )
        return [
            (tick.now_ns, "samples", serialize_message(samples)),
            (tick.now_ns, "mean", mean),
        ]


def segment_bounds(stamps_ns: np.ndarray, gap_ns: int) -> list[slice]:
    """Runs of ticks without a jump back or a gap over ``gap_ns`` (one resynchronised stretch)."""
    steps = np.diff(stamps_ns)
    breaks = np.nonzero((steps <= 0) | (steps > gap_ns))[0] + 1
    bounds = [0, *breaks.tolist(), len(stamps_ns)]
    return [slice(a, b) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]


def blend_weights(mask: np.ndarray) -> np.ndarray:
    """Weight (T, V) of the forward estimate of each missing joint: frames to the next observation
    over the frames between the observations around its gap (1 for observed joints and for gaps
    that
    reach the end, 0 for gaps at the start, 0.5 for a joint never observed)."""
    frames, joints = mask.shape
    index = np.arange(frames)[:, None]
    last_seen = np.where(mask, index, -1)
    last_seen = np.maximum.accumulate(last_seen, axis=0)
    next_seen = np.where(mask, index, frames)
    next_seen = np.minimum.accumulate(next_seen[::-1], axis=0)[::-1]
    since, until = index - last_seen, next_seen - index
    weights = until / np.maximum(since + until, 1)
    weights = np.where(last_seen < 0, 0.0, weights)  # no observation before: backward only
    weights = np.where(next_seen >= frames, 1.0, weights)  # none after: forward only
    weights = np.where((last_seen < 0) & (next_seen >= frames), 0.5, weights)
    return np.where(mask, 1.0, weights).astype(np.float64)


def reverse_pass(completer: StreamingCompleter, ticks: list[CompletedTick], gap_ns: int) -> None:
    """Complete the ticks' observations again in reverse time order and blend the two estimates of
    every filled joint into ``ticks`` (in place); each resynchronised stretch separately."""
    stamps = np.array([t.job.stamp_ns for t in ticks], dtype=np.int64)
    for segment in segment_bounds(stamps, gap_ns):
        stretch = ticks[segment]
        completer.reset()
        backward = [
            completer.tick(t.job.positions, t.job.mask, None, 0).completed
            for t in reversed(stretch)
        ]
        backward = np.stack(backward[::-1])  # (T, V, 3) in forward order
        mask = np.stack([t.outputs.observed for t in stretch])
        weights = blend_weights(mask)[..., None]
        for i, tick in enumerate(stretch):
            forward = tick.outputs.completed
            blended = weights[i] * forward + (1.0 - weights[i]) * backward[i]
            tick.outputs.completed = np.where(np.isfinite(blended), blended, forward)
