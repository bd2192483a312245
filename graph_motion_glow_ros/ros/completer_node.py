"""The ``completer`` node: live motion completion (DESIGN §5, §6, §8).

Subscriptions keep the newest observation of every joint with its stamp; a timer at
the model rate (node clock, so ``use_sim_time`` works) snapshots the current frame
(joints older than ``staleness_s`` are missing) and hands it to one worker thread
that runs ``StreamingCompleter.tick`` and publishes, so the executor never blocks
on inference.  Every output of a tick carries the stamp and frame of the newest
input frame it completes (extrapolated on the node clock when no new frame came).

Futures are sampled only while someone subscribes to ``~/future/samples``,
``~/future/mean`` or ``~/visualization``. A tick that overruns its budget halves the number of futures (down to
``min_futures``); a tick that fires while the previous one still runs waits for it (up to
``tick_queue`` ticks wait, stamped with their own frames) and only beyond that is skipped; stamps that
jump (bag loop, clock jump) resynchronise the completer.  Bad input is dropped and counted, never
published as NaN; counters go to ``/diagnostics`` at 1 Hz.
"""

from __future__ import annotations

import argparse
import gc
import sys
import threading
import time
from collections import Counter
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
import rclpy
import torch
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseArray, Twist, TwistStamped
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.time import Time
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Header
from trajectory_msgs.msg import MultiDOFJointTrajectory
from visualization_msgs.msg import MarkerArray

from graph_motion_glow_ros.core.completion import CompletionConfig, ModelLoadError, StreamingCompleter
from graph_motion_glow_ros.ros import conversions

NODE_NAME = "completer"
UNKNOWN_UNCERTAINTY_M = 1.0  # reported for a joint whose completion had to be replaced
NEVER = np.iinfo(np.int64).min // 2  # stamp of a joint never observed
LOG_THROTTLE_S = 5.0  # each kind of problem is logged at most this often (and always counted)

# name: (default, description, read_only)
NODE_PARAMETERS: dict[str, tuple[Any, str, bool]] = {
    "model_path": ("", "checkpoint file; empty = the bundled realtime model", True),
    "device": ("auto", "torch device: auto, cpu or cuda[:N]", True),
    "torch_threads": (1, "torch CPU threads for inference (1 is fastest for the small per-tick batches)", True),
    "switch_interval_ms": (
        1.0, "Python thread switch interval: the longest the inference thread waits for the executor's lock", True
    ),
    "marker_type": ("posearray", "input message type on 'markers': posearray or markerarray", True),
    "marker_mapping": ("joints21", "marker slots -> joints: a name in config/markers/ or a YAML path", True),
    "cmd_vel_type": ("twist", "input message type on 'cmd_vel': twist or twist_stamped", True),
    "input_qos": ("sensor_data", "input QoS: sensor_data (best effort) or reliable", True),
    "input_depth": (10, "input queue depth", True),
    "output_depth": (10, "output queue depth (reliable)", True),
    "default_frame_id": ("world", "frame of the outputs when the input header has none", True),
    "zero_is_missing": (False, "treat a marker at exactly (0, 0, 0) as missing", False),
    "max_abs_position_m": (conversions.MAX_ABS_POSITION_M, "coordinates beyond this (metres) are corrupt", False),
    "staleness_s": (0.05, "a joint not observed for this long (input stamps) is missing", False),
    "stamp_jump_s": (1.0, "input stamps drifting from the node clock by more than this resynchronise", False),
    "cmd_vel_timeout_s": (0.5, "a cmd_vel older than this is ignored (estimated control is used)", False),
    "tick_budget": (0.8, "fraction of the tick period after which the number of futures is reduced", False),
    "min_futures": (0, "fewest futures a degraded tick computes before ticks are skipped", False),
    "tick_queue": (1, "ticks that may wait for a running one (then run late) before further ticks are skipped", True),
}
# CompletionConfig fields exposed as parameters (defaults come from the dataclass).
COMPLETION_PARAMETERS: dict[str, str] = {
    "num_candidates": "flow draws per tick for the completion estimate",
    "num_futures": "K sampled futures per tick",
    "horizon": "H future frames",
    "temperature": "sampling temperature of the futures",
    "candidate_temperature": "sampling temperature of the completion candidates",
    "agreement_sigma_m": "distance scale weighting candidates by agreement with the observed markers",
    "lost_after_s": "all markers missing longer than this: pure prediction, then resynchronise",
    "seed": "random seed of the completer",
    "traced": "run the flow's sampling step as one TorchScript call (false: eager PyTorch, same numbers)",
}
CHOICES = {
    "marker_type": ("posearray", "markerarray"),
    "cmd_vel_type": ("twist", "twist_stamped"),
    "input_qos": ("sensor_data", "reliable"),
}


class StartupError(RuntimeError):
    """A parameter or configuration file that prevents the node from starting."""


@dataclass
class TickJob:
    """The observation of one tick, handed to the worker thread."""

    header: Header
    positions: np.ndarray  # (V, 3) world metres, NaN = missing
    mask: np.ndarray  # (V,) bool
    control: np.ndarray | None  # (3,) or None = estimate
    num_futures: int
    reset: bool


def parameter_table() -> list[tuple[str, Any, str, bool]]:
    """(name, default, description, read_only) of every declared parameter."""
    completion = CompletionConfig()
    table = [(name, default, description, read_only) for name, (default, description, read_only) in
             NODE_PARAMETERS.items()]
    table += [(name, getattr(completion, name), description, True) for name, description in
              COMPLETION_PARAMETERS.items()]
    return table


def parameter_defaults() -> dict[str, Any]:
    """Every declared parameter with its default (what config/completer.yaml lists)."""
    return {name: default for name, default, _, _ in parameter_table()}


class CompleterNode(Node):
    """Streams completed poses and sampled futures of one tracked person."""

    def __init__(self, completer: StreamingCompleter | None = None, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        self._declare_parameters()
        self._read_tunables()
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(lambda _: self._read_tunables())
        self.completer = completer if completer is not None else self._load_completer()
        self.skeleton = self.completer.skeleton
        self.period_s = 1.0 / float(self.completer.fps)
        self.mapping = self._load_mapping()
        self._max_futures = int(self.get_parameter("num_futures").value)
        self._num_futures = self._max_futures
        self.model_id = str(getattr(self.completer, "model_id", "") or self.get_parameter("model_path").value)

        self._lock = threading.Lock()  # guards counters and statistics shared with the worker
        self._last_warned: dict[str, float] = {}
        self.counters: Counter = Counter()
        self._window: Counter = Counter()
        self._window_inference_ms: list[float] = []
        self._window_observed: list[float] = []
        self._window_started = time.monotonic()
        self._predicted_only = False
        self._reported_errors = 0  # tick_errors at the previous diagnostics
        self._reset_buffers()
        self._reset_pending = False
        self._control: np.ndarray | None = None
        self._control_receipt_ns: int | None = None
        self._last_completed = np.zeros((self.skeleton.num_joints, 3))

        self._create_interfaces()
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="completer-tick")
        self._queued: list[Future] = []  # submitted ticks not finished yet (running or waiting)
        self._tick_timer = self.create_timer(self.period_s, self._on_tick)
        self._diagnostics_timer = self.create_timer(
            1.0, self._on_diagnostics, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )
        self.get_logger().info(
            f"completing {self.skeleton.num_joints} joints at {1.0 / self.period_s:g} Hz with model "
            f"{self.model_id or '(injected)'}; markers: {self._marker_type} via mapping {self.mapping.name!r}"
        )

    # ------------------------------------------------------------------ set-up

    def _declare_parameters(self) -> None:
        for name, default, description, read_only in parameter_table():
            try:
                self.declare_parameter(name, default, ParameterDescriptor(description=description, read_only=read_only))
            except ParameterException as exc:
                raise StartupError(f"parameter {name}: {exc}") from exc
        for name, choices in CHOICES.items():
            value = self.get_parameter(name).value
            if value not in choices:
                raise StartupError(f"parameter {name}={value!r}: expected one of {choices}")

    def _validate_parameters(self, parameters: list) -> SetParametersResult:
        for parameter in parameters:
            value = parameter.value
            if isinstance(value, (int, float)) and not isinstance(value, bool) and not (0 <= value < float("inf")):
                return SetParametersResult(successful=False, reason=f"{parameter.name} must be finite and >= 0")
        return SetParametersResult(successful=True)

    def _read_tunables(self) -> None:
        value = lambda name: self.get_parameter(name).value  # noqa: E731
        self._marker_type = value("marker_type")
        self._default_frame_id = str(value("default_frame_id"))
        self._zero_is_missing = bool(value("zero_is_missing"))
        self._max_abs_m = float(value("max_abs_position_m"))
        self._staleness_ns = int(float(value("staleness_s")) * 1e9)
        self._stamp_jump_ns = int(float(value("stamp_jump_s")) * 1e9)
        self._cmd_vel_timeout_ns = int(float(value("cmd_vel_timeout_s")) * 1e9)
        self._tick_budget = float(value("tick_budget"))
        self._min_futures = int(value("min_futures"))
        self._tick_queue = max(0, int(value("tick_queue")))

    def _load_completer(self) -> StreamingCompleter:
        values = {name: self.get_parameter(name).value for name in COMPLETION_PARAMETERS}
        path = str(self.get_parameter("model_path").value) or None
        device = str(self.get_parameter("device").value)
        threads = int(self.get_parameter("torch_threads").value)
        if threads > 0:
            torch.set_num_threads(threads)
        switch_ms = float(self.get_parameter("switch_interval_ms").value)
        if switch_ms > 0:
            sys.setswitchinterval(switch_ms / 1000.0)
        return StreamingCompleter.from_checkpoint(path, CompletionConfig.from_mapping(values), device)

    def _load_mapping(self) -> conversions.MarkerMapping:
        name = str(self.get_parameter("marker_mapping").value)
        try:
            mapping = conversions.MarkerMapping.load(name, self.skeleton)
        except (OSError, ValueError) as exc:
            raise StartupError(f"marker_mapping {name!r}: {exc}") from exc
        if mapping.num_joints != self.skeleton.num_joints:
            raise StartupError(f"marker mapping {mapping.name!r} does not fit skeleton {self.skeleton.name!r}")
        return mapping

    def _create_interfaces(self) -> None:
        depth = int(self.get_parameter("input_depth").value)
        if self.get_parameter("input_qos").value == "sensor_data":
            input_qos = QoSProfile(depth=depth, reliability=qos_profile_sensor_data.reliability,
                                   durability=qos_profile_sensor_data.durability)
        else:
            input_qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)
        marker_msg = PoseArray if self._marker_type == "posearray" else MarkerArray
        self._parse_markers = (
            conversions.pose_array_to_joints if marker_msg is PoseArray else conversions.marker_array_to_joints
        )
        self.create_subscription(marker_msg, "markers", self._on_markers, input_qos)
        twist_msg = Twist if self.get_parameter("cmd_vel_type").value == "twist" else TwistStamped
        self.create_subscription(twist_msg, "cmd_vel", self._on_cmd_vel, input_qos)

        output_qos = QoSProfile(depth=int(self.get_parameter("output_depth").value),
                                reliability=ReliabilityPolicy.RELIABLE)
        self._pose_pub = self.create_publisher(PoseArray, "~/completed_pose", output_qos)
        self._cloud_pub = self.create_publisher(PointCloud2, "~/completed_cloud", output_qos)
        self._samples_pub = self.create_publisher(PointCloud2, "~/future/samples", output_qos)
        self._mean_pub = self.create_publisher(MultiDOFJointTrajectory, "~/future/mean", output_qos)
        self._vis_pub = self.create_publisher(MarkerArray, "~/visualization", output_qos)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", output_qos)

    def _reset_buffers(self) -> None:
        """Forget every observation (start-up and resynchronisation)."""
        v = self.skeleton.num_joints
        self._positions = np.full((v, 3), np.nan)
        self._joint_stamps = np.full(v, NEVER, dtype=np.int64)
        self._frame_stamp_ns: int | None = None
        self._frame_receipt_ns = 0
        self._frame_id = ""
        self._frame_completed = False
        self._output_stamp_ns = NEVER  # stamp of the last tick's outputs
        self._last_tick_ns: int | None = None  # forgotten too, so that one clock jump is one reset

    # --------------------------------------------------------------- callbacks

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _count(self, problems: Counter) -> None:
        with self._lock:
            self.counters.update(problems)

    def _warn(self, kind: str, message: str, error: bool = False) -> None:
        """Log at most once per LOG_THROTTLE_S for each kind of problem."""
        now = time.monotonic()
        if now - self._last_warned.get(kind, -LOG_THROTTLE_S) >= LOG_THROTTLE_S:
            self._last_warned[kind] = now
            (self.get_logger().error if error else self.get_logger().warning)(message)

    def _resynchronise(self, reason: str) -> None:
        self._reset_buffers()
        self._reset_pending = True
        self._count(Counter(resets=1))
        self._warn("resets", f"resynchronising: {reason}")

    def _on_markers(self, msg: PoseArray | MarkerArray) -> None:
        receipt = self._now_ns()
        header = msg.header if isinstance(msg, PoseArray) else (msg.markers[0].header if msg.markers else None)
        stamp = Time.from_msg(header.stamp).nanoseconds if header is not None else 0
        if stamp == 0:  # unstamped source: its receipt time is the best stamp there is
            stamp = receipt
            self._count(Counter(unstamped=1))
            self._warn("unstamped", "markers without a stamp: using their receipt time")
        observation = self._parse_markers(msg, self.mapping, self._zero_is_missing, self._max_abs_m)
        if observation.problems:
            self._count(observation.problems)
            self._warn("bad_input", f"bad marker input (made missing): {dict(observation.problems)}")
        if self._frame_stamp_ns is not None and receipt < self._frame_receipt_ns:
            self._resynchronise("node clock jumped back")  # e.g. a bag played in a loop with /clock
        if self._frame_stamp_ns is not None:
            advance = stamp - self._frame_stamp_ns
            drift = advance - (receipt - self._frame_receipt_ns)
            if abs(drift) > self._stamp_jump_ns:
                self._resynchronise(f"input stamps jumped by {advance / 1e9:+.3f} s")
            elif advance < 0:
                self._count(Counter(out_of_order=1))
                self._warn("out_of_order", f"dropped a marker frame {-advance / 1e9:.3f} s older than the newest")
                return
        self._positions[observation.mask] = observation.positions[observation.mask]
        self._joint_stamps[observation.mask] = stamp
        if self._frame_stamp_ns is None or stamp > self._frame_stamp_ns:
            self._frame_stamp_ns, self._frame_receipt_ns, self._frame_completed = stamp, receipt, False
        self._frame_id = (header.frame_id if header is not None else "") or self._frame_id
        with self._lock:
            self._window["frames"] += 1

    def _on_cmd_vel(self, msg: Twist | TwistStamped) -> None:
        control = conversions.twist_to_control(msg)
        if control is None:
            self._count(Counter(cmd_vel_invalid=1))
            self._warn("cmd_vel_invalid", "ignored a non-finite or absurd cmd_vel")
            return
        self._control, self._control_receipt_ns = control, self._now_ns()

    def _on_tick(self) -> None:
        now = self._now_ns()
        if self._last_tick_ns is not None and now < self._last_tick_ns:
            self._resynchronise("node clock jumped back")
        self._last_tick_ns = now
        if self._frame_stamp_ns is None:
            return  # nothing observed yet: nothing to complete
        self._queued = [job for job in self._queued if not job.done()]
        if len(self._queued) > self._tick_queue:
            with self._lock:
                self.counters["skipped_ticks"] += 1
            self._warn("skipped_ticks", f"tick skipped: {len(self._queued)} earlier ones still running or waiting")
            return
        self._queued.append(self._pool.submit(self._run_tick, self._snapshot(now)))

    def _snapshot(self, now: int) -> TickJob:
        stamp = self._frame_stamp_ns
        if self._frame_completed:  # no new frame since the last tick: extrapolate on the node clock
            stamp += max(0, now - self._frame_receipt_ns)
        stamp = max(stamp, self._output_stamp_ns + 1)  # output stamps strictly increase
        self._frame_completed, self._output_stamp_ns = True, stamp
        mask = stamp - self._joint_stamps <= self._staleness_ns
        positions = np.where(mask[:, None], self._positions, np.nan)
        fresh = self._control_receipt_ns is not None and now - self._control_receipt_ns <= self._cmd_vel_timeout_ns
        header = Header(frame_id=self._frame_id or self._default_frame_id)
        header.stamp = Time(nanoseconds=stamp).to_msg()
        reset, self._reset_pending = self._reset_pending, False
        return TickJob(header, positions, mask, self._control if fresh else None, self._futures_wanted(), reset)

    def _futures_wanted(self) -> int:
        """The current number of futures, or 0 while no one subscribes to an output that shows them."""
        publishers = (self._samples_pub, self._mean_pub, self._vis_pub)
        return self._num_futures if any(p.get_subscription_count() > 0 for p in publishers) else 0

    # ----------------------------------------------------------- worker thread

    def _run_tick(self, job: TickJob) -> None:
        started = time.perf_counter()
        try:
            if job.reset:
                self.completer.reset()
            result = self.completer.tick(job.positions, job.mask, job.control, job.num_futures)
            self._publish(job, result)
        except Exception as exc:  # noqa: BLE001 - a failing tick must not take the node down
            self._count(Counter(tick_errors=1))
            self._warn("tick_errors", f"tick failed: {type(exc).__name__}: {exc}", error=True)
            return
        self._adapt_futures(time.perf_counter() - started)
        with self._lock:
            self._window["ticks"] += 1
            self._window_inference_ms.append(float(result.inference_ms))
            self._window_observed.append(float(np.mean(job.mask)))
            self._predicted_only = bool(result.predicted_only)

    def _adapt_futures(self, elapsed_s: float) -> None:
        """Halve the futures after an overrun, grow them back one by one when there is slack."""
        budget = self._tick_budget * self.period_s
        if elapsed_s > budget and self._num_futures > self._min_futures:
            self._num_futures = max(self._min_futures, self._num_futures // 2)
            with self._lock:
                self.counters["degraded_ticks"] += 1
            self._warn("degraded_ticks", f"tick took {1000 * elapsed_s:.1f} ms: now {self._num_futures} futures")
        elif elapsed_s < 0.5 * budget and self._num_futures < self._max_futures:
            self._num_futures += 1

    def _sanitised(self, job: TickJob, result: Any) -> tuple[np.ndarray, ...]:
        """(completed, uncertainty, futures, future_mean) with every non-finite value replaced."""
        completed = np.asarray(result.completed, dtype=np.float64)
        bad = ~np.isfinite(completed).all(axis=1)
        fallback = np.where(np.isfinite(job.positions), job.positions, self._last_completed)
        completed = np.where(bad[:, None], fallback, completed)
        uncertainty = np.where(bad, UNKNOWN_UNCERTAINTY_M, conversions.finite(result.uncertainty))
        futures = np.asarray(result.futures, dtype=np.float64)
        future_mean = np.asarray(result.future_mean, dtype=np.float64)
        bad_values = int(bad.sum()) + int((~np.isfinite(futures)).sum()) + int((~np.isfinite(future_mean)).sum())
        futures = np.where(np.isfinite(futures), futures, completed)
        future_mean = np.where(np.isfinite(future_mean), future_mean, completed)
        if bad_values:
            self._count(Counter(non_finite_output=bad_values))
            self._warn("non_finite_output", f"replaced {bad_values} non-finite output values of the completer")
        self._last_completed = completed
        return completed, uncertainty, futures, future_mean

    def _publish(self, job: TickJob, result: Any) -> None:
        completed, uncertainty, futures, future_mean = self._sanitised(job, result)
        observed = np.asarray(result.observed, dtype=bool)
        header = job.header
        self._pose_pub.publish(conversions.joints_to_pose_array(header, completed))
        self._cloud_pub.publish(conversions.completed_cloud(header, completed, observed, uncertainty))
        # Futures and RViz markers are built only for subscribers: the mean trajectory alone is 420
        # message objects (a few ms of the tick).
        if self._samples_pub.get_subscription_count() > 0:
            self._samples_pub.publish(conversions.future_samples_cloud(header, futures))
        if self._mean_pub.get_subscription_count() > 0:
            self._mean_pub.publish(
                conversions.future_mean_trajectory(header, future_mean, 1.0 / self.period_s, self.skeleton.joints)
            )
        if self._vis_pub.get_subscription_count() > 0:
            self._vis_pub.publish(
                conversions.visualization_markers(header, completed, observed, self.skeleton.bones, future_mean)
            )

    # ------------------------------------------------------------- diagnostics

    def diagnostic_values(self) -> tuple[int, str, dict[str, object]]:
        """(level, message, values) over the window since the previous call; resets the window."""
        now = time.monotonic()
        with self._lock:
            elapsed = max(now - self._window_started, 1e-9)
            window, inference, observed = self._window, self._window_inference_ms, self._window_observed
            self._window, self._window_inference_ms, self._window_observed = Counter(), [], []
            self._window_started = now
            counters = dict(self.counters)
            predicted_only = self._predicted_only
            failed = counters.get("tick_errors", 0) - self._reported_errors
            self._reported_errors = counters.get("tick_errors", 0)
        cmd_age = (
            (self._now_ns() - self._control_receipt_ns) / 1e9 if self._control_receipt_ns is not None else float("inf")
        )
        values: dict[str, object] = {
            "input_rate_hz": window["frames"] / elapsed,
            "tick_rate_hz": window["ticks"] / elapsed,
            "inference_ms_mean": float(np.mean(inference)) if inference else 0.0,
            "inference_ms_max": float(np.max(inference)) if inference else 0.0,
            "observed_fraction": float(np.mean(observed)) if observed else 0.0,
            "num_futures": self._num_futures,
            "cmd_vel_age_s": cmd_age,
            "predicted_only": predicted_only,
            "model_id": self.model_id,
        }
        for name in ("skipped_ticks", "degraded_ticks", "resets", "out_of_order", "unstamped", "non_finite",
                     "out_of_range", "wrong_length", "unknown_id", "duplicate_id", "cmd_vel_invalid",
                     "non_finite_output", "tick_errors"):
            values[name] = counters.get(name, 0)
        if self._frame_stamp_ns is None:
            return DiagnosticStatus.STALE[0], "waiting for markers", values
        if failed:
            return DiagnosticStatus.ERROR[0], f"{failed} ticks failed", values
        if predicted_only:
            return DiagnosticStatus.WARN[0], "markers lost: publishing predictions", values
        return DiagnosticStatus.OK[0], "completing", values

    def _on_diagnostics(self) -> None:
        level, message, values = self.diagnostic_values()
        header = Header(stamp=self.get_clock().now().to_msg())
        name = f"{self.get_namespace().rstrip('/')}/{self.get_name()}".lstrip("/")
        self._diag_pub.publish(conversions.diagnostics(header, name, level, message, values, self.model_id))

    def close(self) -> None:
        """Stop the timers and wait for the tick in flight."""
        self.destroy_timer(self._tick_timer)
        self.destroy_timer(self._diagnostics_timer)
        self._pool.shutdown(wait=True)


def build_parser() -> argparse.ArgumentParser:
    """Command line: only ``--help``; everything else is a ROS argument."""
    lines = [
        f"  {name} = {default!r}{' (read-only)' if read_only else ''}: {description}"
        for name, default, description, read_only in parameter_table()
    ]
    return argparse.ArgumentParser(
        prog=NODE_NAME,
        usage=f"{NODE_NAME} [--ros-args -p NAME:=VALUE ... | --params-file config/completer.yaml]",
        description="Live motion completion: subscribes to 'markers' and 'cmd_vel', publishes ~/completed_pose, "
        "~/completed_cloud, ~/future/samples, ~/future/mean, ~/visualization and /diagnostics (docs/ros.md).",
        epilog="parameters:\n" + "\n".join(lines),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )


def main(argv: list[str] | None = None) -> int:
    """Run the node until Ctrl-C; a bad model file or parameter is one error line and exit code 1."""
    argv = sys.argv[1:] if argv is None else argv
    build_parser().parse_args(rclpy.utilities.remove_ros_args(argv))
    rclpy.init(args=argv)
    try:
        node = CompleterNode()
    except (ModelLoadError, StartupError) as exc:
        print(f"{NODE_NAME}: error: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        return 1
    # Everything built so far (model, messages, modules) lives as long as the node: out of the collector's
    # reach, a full collection scans only what the ticks allocate (about 0.1 ms instead of about 100 ms,
    # which held Python's lock and stalled the tick in flight).
    gc.collect()
    gc.freeze()
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.close()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
