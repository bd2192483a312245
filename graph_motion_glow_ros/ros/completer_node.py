"""The ``completer`` node: live motion completion (docs/ros.md).

An adapter around two ROS-free objects: ``core.live_session.LiveSession`` (observation buffer,
staleness, resynchronisation, futures budget, diagnostics window) and
``core.completion.StreamingCompleter`` (the model). The node converts messages to arrays and
back, owns the timers and one worker thread, and publishes:

- ``markers`` / ``cmd_vel`` callbacks hand stamps (integer ns) and arrays to the session;
- a timer at the model rate (node clock, so ``use_sim_time`` works) asks the session for a
  ``TickJob`` and submits it to the worker, which runs ``StreamingCompleter.tick`` and
  publishes, so the executor never blocks on inference;
- a 1 Hz steady timer publishes the session's diagnostics on ``/diagnostics``.

Futures are sampled only while someone subscribes to ``~/future/samples``, ``~/future/mean`` or
``~/visualization``. Construction is split into small steps (parameters, model, mapping,
session, publishers, subscriptions, timers) that a managed node can call from its transitions.
"""

from __future__ import annotations

import argparse
import gc
import sys
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from functools import partial
from typing import Any

import rclpy
import torch
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray, Twist, TwistStamped
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.time import Time
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Header
from trajectory_msgs.msg import MultiDOFJointTrajectory
from visualization_msgs.msg import MarkerArray

from graph_motion_glow_ros.core.completer_parameters import (
    COMPLETION_PARAMETERS,
    NODE_NAME,
    check_choices,
    completion_config,
    parameter_defaults,
    parameter_table,
)
from graph_motion_glow_ros.core.completion import ModelLoadError, StreamingCompleter
from graph_motion_glow_ros.core.completion_config import CompletionSettingError
from graph_motion_glow_ros.core.config_files import resolve_device
from graph_motion_glow_ros.core.live_lanes import CompletionOrder, FrameLane, FuturesLane
from graph_motion_glow_ros.core.live_session import (
    FrameJob,
    LiveSession,
    Outputs,
    SessionConfig,
    TickJob,
)
from graph_motion_glow_ros.core.marker_mapping import JointObservation, MarkerMapping
from graph_motion_glow_ros.core.problems import InputProblem, WorkProblem
from graph_motion_glow_ros.ros import conversions
from graph_motion_glow_ros.ros.spinning import serve

LOG_THROTTLE_S = 5.0  # each kind of problem is logged at most this often (and always counted)
ROS_PARAMETERS = {"use_sim_time"}  # declared by rclpy itself


class StartupError(RuntimeError):
    """A parameter or configuration file that prevents the node from starting."""


def validate_parameters(parameters: list[Parameter]) -> SetParametersResult:
    """Numbers set while running must be finite and non-negative."""
    for parameter in parameters:
        value = parameter.value
        number = isinstance(value, (int, float)) and not isinstance(value, bool)
        if number and not 0 <= value < float("inf"):
            reason = f"{parameter.name} must be finite and >= 0"
            return SetParametersResult(successful=False, reason=reason)
    return SetParametersResult(successful=True)


def input_qos(kind: str, depth: int) -> QoSProfile:
    """``sensor_data`` (best effort) or ``reliable`` input QoS of ``depth``."""
    if kind == "sensor_data":
        sensor = qos_profile_sensor_data
        return QoSProfile(
            depth=depth, reliability=sensor.reliability, durability=sensor.durability
        )
    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)


class ThrottledLog:
    """Logs each kind of problem at most once per ``period_s`` (errors for failed ticks), and
    nothing once ``active()`` is false (the ROS context shut down: what fails then is the
    shutdown's, a publication cut off, not the node's)."""

    def __init__(
        self,
        logger: Any,
        period_s: float = LOG_THROTTLE_S,
        active: Callable[[], bool] = lambda: True,
    ) -> None:
        self.logger, self.period_s, self.active = logger, period_s, active
        self._last: dict[str, float] = {}

    def __call__(self, kind: str, message: str) -> None:
        if not self.active():
            return
        now = time.monotonic()
        if now - self._last.get(kind, -self.period_s) >= self.period_s:
            self._last[kind] = now
            # one call site per severity: rclpy refuses a call site whose severity changes
            if kind == WorkProblem.TICK_ERRORS:
                self.logger.error(message)
            else:
                self.logger.warning(message)


class CompleterPublishers:
    """The completer's outputs: its publishers and what one completion, one tick and the
    diagnostics publish (a part of :class:`CompleterNode`, which provides ``create_publisher``,
    ``session`` and ``skeleton``)."""

    def create_publishers(self) -> None:
        qos = QoSProfile(
            depth=int(self.parameter("output_depth")), reliability=ReliabilityPolicy.RELIABLE
        )
        self._pose_pub = self.create_publisher(PoseArray, "~/completed_pose", qos)
        self._cloud_pub = self.create_publisher(PointCloud2, "~/completed_cloud", qos)
        self._samples_pub = self.create_publisher(PointCloud2, "~/future/samples", qos)
        self._mean_pub = self.create_publisher(MultiDOFJointTrajectory, "~/future/mean", qos)
        self._vis_pub = self.create_publisher(MarkerArray, "~/visualization", qos)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", qos)

    def _futures_wanted(self) -> bool:
        """Whether anyone subscribes to an output that shows the futures."""
        return any(
            p.get_subscription_count() > 0
            for p in (self._samples_pub, self._mean_pub, self._vis_pub)
        )

    def _publish_completion(self, job: TickJob | FrameJob, outputs: Outputs) -> None:
        """~/completed_pose and ~/completed_cloud of one completed frame, serialized directly."""
        pose = conversions.serialized_pose_array(job.stamp_ns, job.frame_id, outputs.completed)
        self._pose_pub.publish(pose)
        cloud = conversions.serialized_completed_cloud(
            job.stamp_ns, job.frame_id, outputs.completed, outputs.observed, outputs.uncertainty
        )
        self._cloud_pub.publish(cloud)

    def _publish_tick(self, job: TickJob, outputs: Outputs) -> None:
        """A tick's completion: with the frame lane only when no frame came since the previous
        tick (a prediction); never stamped before a completion already published
        (:class:`CompletionOrder`)."""
        if self._frames is None or job.extrapolated:  # the frame lane had no frame to complete
            send = partial(self._publish_completion, job, outputs)
            self._order.publish(job.stamp_ns, job.generation, send)

    def _publish_futures(self, job: TickJob, outputs: Outputs) -> None:
        """A tick's futures and RViz markers, for their subscribers; not once a later tick's are
        out (a tick whose futures were shed publishes the pose held from the tick lane while the
        futures lane may still sample an earlier tick's)."""
        send = partial(self._send_futures, job, outputs)
        self._futures_order.publish(job.stamp_ns, job.generation, send)

    def _send_futures(self, job: TickJob, outputs: Outputs) -> None:
        header = Header(frame_id=job.frame_id, stamp=Time(nanoseconds=job.stamp_ns).to_msg())
        completed = outputs.completed
        # Futures and RViz markers are built only for subscribers (the mean trajectory is
        # serialized from a template: as message objects it was 420 of them, 2 ms of the tick).
        if self._samples_pub.get_subscription_count() > 0:
            self._samples_pub.publish(conversions.future_samples_cloud(header, outputs.futures))
        if self._mean_pub.get_subscription_count() > 0:
            self._mean_pub.publish(
                conversions.serialized_future_mean(
                    job.stamp_ns,
                    job.frame_id,
                    outputs.future_mean,
                    1.0 / self.session.period_s,
                    self.skeleton.joints,
                )
            )
        if self._vis_pub.get_subscription_count() > 0:
            self._vis_pub.publish(
                conversions.visualization_markers(
                    header, completed, outputs.observed, self.skeleton.bones, outputs.future_mean
                )
            )

    def _on_diagnostics(self) -> None:
        report = self.session.diagnostics(time.monotonic(), self._now_ns())
        body = getattr(
            self.completer, "body_diagnostics", None
        )  # a completer with a body estimate
        values = report.values | (body() if body is not None else {})
        header = Header(stamp=self.get_clock().now().to_msg())
        name = f"{self.get_namespace().rstrip('/')}/{self.get_name()}".lstrip("/")
        message = conversions.diagnostics(
            header, name, int(report.level), report.message, values, self.session.model_id
        )
        self._diag_pub.publish(message)


class CompleterNode(CompleterPublishers, Node):
    """Streams completed poses and sampled futures of one tracked person."""

    def __init__(self, completer: StreamingCompleter | None = None, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        self.declare_node_parameters()
        self.completer = completer if completer is not None else self.load_completer()
        self.skeleton = self.completer.skeleton
        self.mapping = self.load_mapping()
        self.create_session()
        self.create_publishers()
        self.create_subscriptions()
        self.start()
        self.get_logger().info(
            f"completing {self.skeleton.num_joints} joints at {1.0 / self.session.period_s:g} Hz "
            f"with model {self.session.model_id or '(injected)'}; "
            f"markers: {self.parameter('marker_type')} via mapping "
            f"{self.mapping.name!r}"
        )

    # ------------------------------------------------------------------ set-up

    def parameter(self, name: str) -> Any:
        return self.get_parameter(name).value

    def declare_node_parameters(self) -> None:
        """Declare every parameter with its descriptor; unknown overrides and bad choices fail."""
        unknown = sorted(
            set(getattr(self, "_parameter_overrides", {}))
            - set(parameter_defaults())
            - ROS_PARAMETERS
        )
        if unknown:
            raise StartupError(f"unknown parameters {unknown} (docs/ros.md lists the parameters)")
        for name, default, description, read_only in parameter_table():
            try:
                self.declare_parameter(
                    name,
                    default,
                    ParameterDescriptor(description=description, read_only=read_only),
                )
            except ParameterException as exc:
                raise StartupError(f"parameter {name}: {exc}") from exc
        try:
            check_choices({name: self.parameter(name) for name in parameter_defaults()})
        except ValueError as exc:
            raise StartupError(str(exc)) from exc
        self.add_on_set_parameters_callback(validate_parameters)
        self.add_post_set_parameters_callback(lambda _: self._read_tunables())

    def _read_tunables(self) -> None:
        """The parameters that may change while running: the session's, the input rules."""
        self.session.config = SessionConfig.from_parameters(
            {name: self.parameter(name) for name in parameter_defaults()}
        )
        self._zero_is_missing = bool(self.parameter("zero_is_missing"))
        self._max_abs_m = float(self.parameter("max_abs_position_m"))

    def load_completer(self) -> StreamingCompleter:
        """The model of ``model_path`` on ``device`` with the completion parameters; sets the
        torch threads and Python's switch interval."""
        values = {name: self.parameter(name) for name in COMPLETION_PARAMETERS}
        try:
            device = str(resolve_device(str(self.parameter("device"))))
        except ValueError as exc:
            raise StartupError(str(exc)) from exc
        if int(self.parameter("torch_threads")) > 0:
            torch.set_num_threads(int(self.parameter("torch_threads")))
        if float(self.parameter("switch_interval_ms")) > 0:
            sys.setswitchinterval(float(self.parameter("switch_interval_ms")) / 1000.0)
        path = str(self.parameter("model_path")) or None
        try:
            return StreamingCompleter.from_checkpoint(path, completion_config(values), device)
        except CompletionSettingError as exc:
            raise StartupError(f"parameter {exc}") from exc

    def load_mapping(self) -> MarkerMapping:
        name = str(self.parameter("marker_mapping"))
        try:
            mapping = MarkerMapping.load(name, self.skeleton)
        except (OSError, ValueError) as exc:
            raise StartupError(f"marker_mapping {name!r}: {exc}") from exc
        if mapping.num_joints != self.skeleton.num_joints:
            raise StartupError(
                f"marker mapping {mapping.name!r} does not fit skeleton {self.skeleton.name!r}"
            )
        return mapping

    def create_session(self) -> None:
        """The session of this model (its rate, K, id) with the current parameters."""
        model_id = str(getattr(self.completer, "model_id", "") or self.parameter("model_path"))
        self.session = LiveSession(
            self.skeleton.num_joints,
            float(self.completer.fps),
            int(self.parameter("num_futures")),
            None,
            model_id,
            ThrottledLog(self.get_logger(), active=self.context.ok),
            time.monotonic(),
        )
        self._default_frame_id = str(self.parameter("default_frame_id"))
        self._read_tunables()

    def create_subscriptions(self) -> None:
        qos = input_qos(str(self.parameter("input_qos")), int(self.parameter("input_depth")))
        twist_msg = Twist if self.parameter("cmd_vel_type") == "twist" else TwistStamped
        # serialized, read without message objects (numpy views of the poses; the markers' ids,
        # actions and positions)
        if self.parameter("marker_type") == "posearray":
            markers = self.create_subscription(
                PoseArray, "markers", self._on_serialized_poses, qos, raw=True
            )
        else:
            markers = self.create_subscription(
                MarkerArray, "markers", self._on_serialized_markers, qos, raw=True
            )
        self._input_subscriptions = [
            markers,
            self.create_subscription(twist_msg, "cmd_vel", self._on_cmd_vel, qos),
        ]

    def start(self) -> None:
        """The lanes (the tick worker; the frame lane with ``completion_rate: input``; the futures
        lane), the order of their completions and the tick and diagnostics timers."""
        self._order = CompletionOrder(self.session)
        self._futures_order = CompletionOrder(self.session)  # the futures' own, across two lanes
        self._frames = None
        if self.session.config.per_frame:
            self._frames = FrameLane(
                self.session,
                self.completer,
                self._publish_completion,
                self._order,
                self.session.config.frame_batch,
                mode=self._frame_lane_mode(),
            )
        self._futures = FuturesLane(
            self.session,
            self.completer,
            self._publish_futures,
            int(self.parameter("futures_nice")),
        )
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="completer-tick")
        self._queued: list[Future] = []  # submitted ticks not finished yet (running or waiting)
        self._tick_timer = self.create_timer(self.session.period_s, self._on_tick)
        self._diagnostics_timer = self.create_timer(
            1.0, self._on_diagnostics, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )

    def _frame_lane_mode(self) -> str:
        """``frame_lane``, except that frames the flow fills are always completed on the thread."""
        attached = self.parameter("frame_fill") == "attached"
        return str(self.parameter("frame_lane")) if attached else "thread"

    def close(self) -> None:
        """Stop the timers and wait for the tick in flight."""
        self.destroy_timer(self._tick_timer)
        self.destroy_timer(self._diagnostics_timer)
        self._pool.shutdown(wait=True)
        self._futures.close()
        if self._frames is not None:
            self._frames.close()

    # --------------------------------------------------------------- callbacks

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _on_serialized_poses(self, data: bytes) -> None:
        self._on_serialized(data, conversions.serialized_pose_array_to_joints)

    def _on_serialized_markers(self, data: bytes) -> None:
        self._on_serialized(data, conversions.serialized_marker_array_to_joints)

    def _on_serialized(self, data: bytes, parse: Any) -> None:
        """A serialized marker message parsed by ``parse`` (a ``conversions`` reader)."""
        receipt, arrival = self._now_ns(), time.perf_counter()
        stamp, frame_id, observation = parse(
            data, self.mapping, self._zero_is_missing, self._max_abs_m
        )
        if InputProblem.MALFORMED in observation.problems:
            self.session.count(observation.problems)
            return
        self._accept(stamp, frame_id, observation, receipt, arrival)

    def _accept(
        self,
        stamp: int,
        frame_id: str,
        observation: JointObservation,
        receipt: int,
        arrival: float,
    ) -> None:
        """A parsed marker frame into the session; with the frame lane, its completion (queued for
        the lane's thread, or done right here: ``frame_lane``)."""
        positions, mask = observation.positions, observation.mask
        accepted = self.session.observe(
            stamp, receipt, positions, mask, frame_id, observation.problems
        )
        if accepted and self._frames is not None:
            job = self.session.frame_job(receipt, positions, mask, arrival)
            if job is not None:
                self._frames.submit(job)

    def _on_cmd_vel(self, msg: Twist | TwistStamped) -> None:
        self.session.command(conversions.twist_to_control(msg), self._now_ns())

    def _on_tick(self) -> None:
        self._queued = [job for job in self._queued if not job.done()]
        job = self.session.tick(
            self._now_ns(), len(self._queued), self._futures_wanted(), self._default_frame_id
        )
        if job is not None:
            self._queued.append(self._pool.submit(self._run_tick, job, time.perf_counter()))

    # ----------------------------------------------------------- worker thread

    def _run_tick(self, job: TickJob, submitted: float) -> None:
        started = time.perf_counter()
        try:
            if job.reset:
                self.completer.reset()
            waited, period = started - submitted, self.session.period_s
            futures = self.session.futures.after_wait(job.num_futures, waited, period)
            result = self.completer.tick(job.positions, job.mask, job.control, 0)
            if self._frames is not None:
                self._frames.refresh(self.completer, job.generation, job.stamp_ns)
            outputs = self.session.finish(job, result, time.perf_counter() - started)
            self._publish_tick(job, outputs)
            if futures > 0:  # sampled and published on the futures lane
                self._futures.submit(job, outputs, self.completer, futures)
            else:  # none wanted, or shed: the pose held
                self._publish_futures(job, outputs)
        except Exception as exc:  # noqa: BLE001 - a failing tick must not take the node down
            self.session.failed(exc)


def build_parser() -> argparse.ArgumentParser:
    """Command line: only ``--help``; everything else is a ROS argument."""
    lines = [
        f"  {name} = {default!r}{' (read-only)' if read_only else ''}: {description}"
        for name, default, description, read_only in parameter_table()
    ]
    return argparse.ArgumentParser(
        prog=NODE_NAME,
        usage=f"{NODE_NAME} [--ros-args -p NAME:=VALUE ... | --params-file config/completer.yaml]",
        description="Live motion completion: subscribes to 'markers' and 'cmd_vel', publishes "
        "~/completed_pose, ~/completed_cloud, ~/future/samples, ~/future/mean, ~/visualization "
        "and /diagnostics (docs/ros.md).",
        epilog="parameters:\n" + "\n".join(lines),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )


def main(argv: list[str] | None = None) -> int:
    """Run the node until Ctrl-C; a bad model file or parameter is one error line and exit code
    1."""
    argv = sys.argv[1:] if argv is None else argv
    build_parser().parse_args(rclpy.utilities.remove_ros_args(argv))
    rclpy.init(args=argv)
    return serve(NODE_NAME, _frozen_node, (ModelLoadError, StartupError), CompleterNode.close)


def _frozen_node() -> CompleterNode:
    """A new node, with everything built so far out of the garbage collector's reach."""
    node = CompleterNode()
    # Everything built so far (model, messages, modules) lives as long as the node: out of the
    # collector's reach, a full collection scans only what the ticks allocate (about 0.1 ms
    # instead of about 100 ms, which held Python's lock and stalled the tick in flight).
    gc.collect()
    gc.freeze()
    return node
