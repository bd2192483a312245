"""Benchmarks of DESIGN §7 on this machine (2 threads).

    python -m graph_motion_glow_ros.bench [--only sampling] [--json OUT.json] [--repeats 20]

Each part is a function ``(args) -> list of result rows`` registered in :data:`PARTS`; ``main`` runs
the selected parts with ``--threads`` torch threads (default 2, the target machine), prints one
table per part and writes ``{part: rows}`` as JSON.

- ``sampling``: per-frame cost of autoregressive sampling (``MotionFlow.sample_step`` plus the
  history update, as in ``generate``) for every variant x preset at batch 1 and 8: the fast
  inference plan and the straightforward eager path of the same modules, median of ``--repeats``
  frames after warm-up, and the parameter count.
- ``tick``: the installed ``completer`` node as a separate process (``--threads`` torch threads) with
  ``--checkpoint`` (default: the bundled model, else an untrained realtime STMG), fed a real clip as
  200 Hz markers by this process for ``--duration`` s after ``--warmup``: latency from a marker
  frame's publication (its stamp) to the receipt of its completed pose (p50/p99/max), ticks, skipped
  and degraded ticks and inference times from the node's diagnostics, CPU % and RSS of the node
  (``/proc``). ``bench --only tick --json OUT.json [--duration 60] [--checkpoint PATH]``.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import numpy as np
import rclpy
import torch
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray, Twist
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Header
from trajectory_msgs.msg import MultiDOFJointTrajectory

from graph_motion_glow_ros.core.checkpoint import make_payload, save_atomic
from graph_motion_glow_ros.core.completion import BUNDLED_MODEL
from graph_motion_glow_ros.core.dataset import Standardiser, WindowDataset, augment, load_prepared
from graph_motion_glow_ros.core.masking import scenario_mask
from graph_motion_glow_ros.core.model import VARIANTS, FlowState, ModelConfig, MotionFlow
from graph_motion_glow_ros.core.representation import Clip, clip_from_world, content_label
from graph_motion_glow_ros.core.skeleton import Skeleton
from graph_motion_glow_ros.ros import conversions
from graph_motion_glow_ros.ros.completer_node import NODE_NAME
from graph_motion_glow_ros.ros.replay_node import ReplayClip, interpolate, load_clip, nearest_frame, sample_frames

BENCH_THREADS = 2
PACKAGE_PARENT = Path(__file__).resolve().parents[1]
SAMPLES_DIR = PACKAGE_PARENT / "graph_motion_glow_ros" / "samples"
SHARED_TICK_CLIP = (PACKAGE_PARENT.parent / "shared" / "data" / "bandai-namco-locomotion" / "dataset-2"
                    / "dataset-2_walk_active_001.bvh")
WARMUP_FRAMES = 5
# outputs the tick probe subscribes to besides the completed pose (DESIGN §6; RViz markers excluded)
LOADED_OUTPUTS = (
    (PointCloud2, "completed_cloud"), (PointCloud2, "future/samples"), (MultiDOFJointTrajectory, "future/mean"),
)
Row = dict[str, Any]


@dataclass(frozen=True)
class Part:
    """One benchmark: ``run(args) -> rows`` and the columns its table prints."""

    run: Callable[[argparse.Namespace], list[Row]]
    columns: tuple[str, ...]
    description: str
    single: bool = False  # one row, written to the JSON as an object rather than a list


def median_ms(run_once: Callable[[], None], repeats: int, warmup: int = WARMUP_FRAMES) -> float:
    """Median wall time of ``run_once`` in milliseconds over ``repeats`` calls after ``warmup`` calls."""
    for _ in range(warmup):
        run_once()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run_once()
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times)


def frame_sampler(model: MotionFlow, batch: int, fast: bool, seed: int = 0) -> Callable[[], None]:
    """A closure that samples one frame per call and carries history and state, like ``generate``."""
    config = model.config
    generator = torch.Generator().manual_seed(seed)
    history = torch.randn((batch, config.history_len, config.num_joints, 3), generator=generator)
    controls = torch.randn((batch, config.history_len + 1, 3), generator=generator)
    mask = torch.ones(history.shape[:3], dtype=torch.bool)
    carry: dict[str, Any] = {"history": history, "state": model.initial_state(batch)}

    def run_once() -> None:
        state: FlowState = carry["state"]
        pose, carry["state"] = model.sample_step(
            carry["history"], mask, controls, state, generator=generator, fast=fast
        )
        carry["history"] = torch.cat([carry["history"][:, 1:], pose[:, None]], dim=1)

    if fast:
        return run_once

    def run_eager() -> None:
        with torch.no_grad():
            run_once()

    return run_eager


def bench_sampling(args: argparse.Namespace) -> list[Row]:
    skeleton = Skeleton.load(args.skeleton)
    rows: list[Row] = []
    for preset in args.presets:
        for variant in args.variants:
            torch.manual_seed(0)
            config = ModelConfig.from_preset(preset, variant, num_joints=skeleton.num_joints)
            model = MotionFlow(config, skeleton.parents, skeleton.centre).eval()
            for batch in args.batches:
                rows.append(
                    {
                        "variant": variant,
                        "preset": Path(preset).stem,
                        "batch": batch,
                        "ms_per_frame": median_ms(frame_sampler(model, batch, fast=True), args.repeats),
                        "eager_ms_per_frame": median_ms(frame_sampler(model, batch, fast=False), args.repeats),
                        "params": model.num_parameters(),
                    }
                )
                row = rows[-1]
                row["speedup"] = row["eager_ms_per_frame"] / row["ms_per_frame"]
    return rows


def bench_training(args: argparse.Namespace) -> list[Row]:
    """Training throughput: median optimisation-step time (forward, backward, Adam) on random standardised
    windows with mask-aware random occlusion, as frames predicted per second."""
    from graph_motion_glow_ros.core.masking import MaskConfig, random_training_mask

    skeleton = Skeleton.load(args.skeleton)
    rows: list[Row] = []
    for preset in args.presets:
        for variant in args.variants:
            torch.manual_seed(0)
            config = ModelConfig.from_preset(preset, variant, num_joints=skeleton.num_joints, mask_aware=True)
            model = MotionFlow(config, skeleton.parents, skeleton.centre).train()
            optimiser = torch.optim.Adam(model.parameters(), lr=1e-4)
            generator = torch.Generator().manual_seed(0)
            batch, window = args.train_batch, args.train_window
            poses = torch.randn((batch, window, skeleton.num_joints, 3), generator=generator)
            controls = torch.randn((batch, window, 3), generator=generator)
            mask = random_training_mask(batch, window, skeleton, generator, MaskConfig())

            def step() -> None:
                logp, _ = model.log_prob(poses, controls, mask)
                optimiser.zero_grad(set_to_none=True)
                (-logp.mean()).backward()
                optimiser.step()

            seconds = median_ms(step, args.train_repeats, warmup=1) / 1e3
            frames = batch * (window - config.history_len)
            rows.append({"variant": variant, "preset": Path(preset).stem, "batch": batch, "window": window,
                         "step_s": seconds, "frames_per_s": frames / seconds, "params": model.num_parameters()})
    return rows


# ------------------------------------------------------------------------------------ untrained model


def untrained_checkpoint(
    path: str | Path, config: ModelConfig, clips: Sequence[Clip], skeleton: Skeleton, preset: str,
    seed: int = 0, window_frames: int = 20, max_windows: int = 64,
) -> Path:
    """Write an untrained but well-scaled checkpoint: the standardiser fitted on ``clips`` (augmented)
    and ActNorm initialised by one teacher-forced ``log_prob`` pass in train mode over up to
    ``max_windows`` of their windows, evenly spread.

    The tick part's stand-in when no trained model is at hand; the tests build their fixture models
    with it too. ``preset`` is the label stored in the checkpoint.
    """
    torch.manual_seed(seed)
    augmented = augment(list(clips), skeleton)
    standardiser = Standardiser.fit(augmented)
    windows = WindowDataset(augmented, standardiser, max(window_frames, config.history_len + 1), stride=5)
    if len(windows) == 0:
        raise ValueError(f"untrained_checkpoint: no clip has {windows.window} frames")
    chosen = np.unique(np.linspace(0, len(windows) - 1, min(max_windows, len(windows))).round().astype(int))
    poses = torch.stack([windows[i].poses for i in chosen])
    controls = torch.stack([windows[i].controls for i in chosen])
    model = MotionFlow(config, skeleton.parents, skeleton.centre).train()
    with torch.no_grad():
        current = torch.ones(poses.shape[:3], dtype=torch.bool) if config.condition_on_current else None
        model.log_prob(poses, controls, current_mask=current)
    model.eval()
    names = ",".join(sorted(c.name for c in clips))
    payload = make_payload(model, skeleton, standardiser, preset=preset, fps=float(clips[0].fps),
                           data_hash=f"untrained:{names}", extra={"untrained": True})
    save_atomic(payload, path)
    return Path(path)


# --------------------------------------------------------------------------------------- node tick


def default_tick_clip() -> Path | None:
    """The bundled sample clips (``samples/``), else the Bandai walk next to a source checkout."""
    samples = sorted(SAMPLES_DIR.glob("*.bvh")) + sorted(SAMPLES_DIR.glob("*.npz"))
    if samples:
        return samples[0]
    return SHARED_TICK_CLIP if SHARED_TICK_CLIP.is_file() else None


def tick_model(checkpoint: Path | None, clip: ReplayClip, directory: Path) -> tuple[Path, str, str]:
    """(checkpoint path, source, description): ``--checkpoint``, else the bundled model, else an untrained
    realtime STMG completion model (standardiser fitted on the bench clip) written to ``directory``."""
    if checkpoint is not None:
        return checkpoint, "checkpoint", str(checkpoint)
    if BUNDLED_MODEL.is_file():
        return BUNDLED_MODEL, "bundled", f"bundled {BUNDLED_MODEL}"
    skeleton = clip.skeleton
    config = ModelConfig.from_preset("realtime", "stmg", num_joints=skeleton.num_joints, mask_aware=True,
                                     condition_on_current=True)
    local = clip_from_world(clip.world, skeleton, clip.fps, clip.name, content_label(clip.name))
    path = untrained_checkpoint(directory / "stmg_realtime_untrained.pt", config, [local], skeleton, "realtime")
    return path, "untrained", f"untrained realtime STMG (freshly initialised, no {BUNDLED_MODEL.name} bundled)"


def completer_command() -> tuple[list[str], dict[str, str]]:
    """The installed ``completer`` executable (what ``ros2 run`` starts), else this package's module;
    with the environment it needs."""
    try:
        from ament_index_python.packages import get_package_prefix

        installed = Path(get_package_prefix("graph_motion_glow_ros")) / "lib" / "graph_motion_glow_ros" / "completer"
        if installed.is_file():
            return [str(installed)], dict(os.environ)
    except Exception:  # noqa: BLE001 - ament index absent or package not installed
        pass
    path = os.pathsep.join(filter(None, [str(PACKAGE_PARENT), os.environ.get("PYTHONPATH")]))
    return [sys.executable, "-m", "graph_motion_glow_ros.completer"], {**os.environ, "PYTHONPATH": path}


class ProcessStats:
    """CPU time and resident memory of a process from ``/proc/<pid>/stat`` and ``/proc/<pid>/status``."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self.ticks_per_s = os.sysconf("SC_CLK_TCK")

    def cpu_s(self) -> float:
        """User + system CPU seconds so far (all threads)."""
        with open(f"/proc/{self.pid}/stat", encoding="ascii") as handle:
            fields_after_name = handle.read().rsplit(")", 1)[1].split()
        return (int(fields_after_name[11]) + int(fields_after_name[12])) / self.ticks_per_s  # utime, stime

    def rss_mb(self) -> float:
        with open(f"/proc/{self.pid}/status", encoding="ascii") as handle:
            for line in handle:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
        return float("nan")


class TickProbe(Node):
    """Publishes a clip as markers (+ cmd_vel per model frame) and times the completer's answers."""

    def __init__(self, clip: ReplayClip, occlusion: str, **node_kwargs: Any) -> None:
        super().__init__("bench_tick", **node_kwargs)
        self.clip = clip
        self.mapping = conversions.MarkerMapping.load(conversions.DEFAULT_MAPPING, clip.skeleton)
        self.mask = scenario_mask(occlusion, clip.num_frames, clip.fps, clip.skeleton, np.random.default_rng(0))
        reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.markers = self.create_publisher(PoseArray, "markers", reliable)
        self.commands = self.create_publisher(Twist, "cmd_vel", reliable)
        self.create_subscription(PoseArray, f"/{NODE_NAME}/completed_pose", self._on_pose, reliable)
        for message_type, topic in LOADED_OUTPUTS:  # a user recording everything: the node builds every output
            self.create_subscription(message_type, f"/{NODE_NAME}/{topic}", lambda _: None, reliable)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, reliable)
        self._lock = threading.Lock()
        self._sent: set[int] = set()  # stamps of the published marker frames
        self.measuring = False
        self.latencies_ms: list[float] = []  # completions of a published frame, while measuring
        self.unmatched = 0  # completions stamped by extrapolation (no new frame since the tick before)
        self.diagnostics: list[tuple[float, dict[str, str]]] = []  # (monotonic receipt, values)

    def _on_pose(self, msg: PoseArray) -> None:
        receipt = self.get_clock().now().nanoseconds
        stamp = Time.from_msg(msg.header.stamp).nanoseconds
        with self._lock:
            if not self.measuring:
                return
            if stamp in self._sent:
                self.latencies_ms.append((receipt - stamp) / 1e6)
            else:
                self.unmatched += 1

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name.endswith(NODE_NAME):
                with self._lock:
                    self.diagnostics.append((time.monotonic(), {kv.key: kv.value for kv in status.values}))

    def set_measuring(self, on: bool) -> None:
        with self._lock:
            self.measuring = on

    def publish_until(self, stop: threading.Event, rate_hz: float) -> int:
        """Publish the clip in a loop at ``rate_hz`` (stamp = publication time) until ``stop``; frames sent."""
        clip, sent = self.clip, 0
        frames = sample_frames(clip.num_frames, clip.fps, rate_hz, 1.0)
        positions, nearest = interpolate(clip.world, frames), nearest_frame(frames)
        header, previous = Header(frame_id="world"), -1
        started = time.monotonic()
        while not stop.wait(max(0.0, started + sent / rate_hz - time.monotonic())):
            i = sent % len(frames)
            if nearest[i] != previous:
                forward, left, yaw = clip.controls[nearest[i]]
                twist = Twist()
                twist.linear.x, twist.linear.y, twist.angular.z = float(forward), float(left), float(yaw)
                self.commands.publish(twist)
                previous = nearest[i]
            stamp = self.get_clock().now().nanoseconds
            header.stamp = Time(nanoseconds=stamp).to_msg()
            with self._lock:
                self._sent.add(stamp)
            self.markers.publish(
                conversions.observation_to_pose_array(header, positions[i], self.mask[nearest[i]], self.mapping))
            sent += 1
        return sent


@contextlib.contextmanager
def environment(**values: str) -> Iterator[None]:
    """``os.environ`` with ``values`` set, restored afterwards."""
    saved = {key: os.environ.get(key) for key in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


def tick_summary(probe: TickProbe, started: float, ended: float) -> Row:
    """Latency percentiles of the measurement and the node's diagnostics over it."""
    latencies = np.asarray(probe.latencies_ms)
    before = [v for t, v in probe.diagnostics if t <= started]
    during = [v for t, v in probe.diagnostics if started + 1.0 < t <= ended + 1.0]  # windows inside the run
    if not during:
        raise RuntimeError("bench tick: no diagnostics from the completer during the measurement")
    counter = lambda values, key: int(values[-1][key]) if values else 0  # noqa: E731
    maxima = np.array([float(v["inference_ms_max"]) for v in during])
    return {
        "p50_ms": float(np.percentile(latencies, 50)) if latencies.size else float("nan"),
        "p99_ms": float(np.percentile(latencies, 99)) if latencies.size else float("nan"),
        "max_ms": float(latencies.max()) if latencies.size else float("nan"),
        "ticks": int(latencies.size + probe.unmatched),
        "extrapolated": probe.unmatched,
        "skipped": counter(during, "skipped_ticks") - counter(before, "skipped_ticks"),
        "degraded": counter(during, "degraded_ticks") - counter(before, "degraded_ticks"),
        "min_num_futures": min(int(v["num_futures"]) for v in during),
        "inference_mean_ms": float(np.mean([float(v["inference_ms_mean"]) for v in during])),
        # each 1 s window's maximum bounds its ticks, so this bounds the per-tick p99 from above
        "inference_p99_ms": float(np.percentile(maxima, 99)),
        "inference_max_ms": float(maxima.max()),
        "input_rate_hz": float(np.mean([float(v["input_rate_hz"]) for v in during])),
        "model_id": during[-1]["model_id"],
    }


@contextlib.contextmanager
def running(command: list[str], env: dict[str, str], log_path: Path) -> Iterator[subprocess.Popen]:
    """``command`` in its own process group, output to ``log_path``; SIGINT (then SIGKILL) on exit."""
    with open(log_path, "w", encoding="utf-8") as log:
        process = subprocess.Popen(command, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            yield process
        finally:
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGINT)
                try:
                    process.wait(10.0)
                except subprocess.TimeoutExpired:
                    os.killpg(process.pid, signal.SIGKILL)
                    process.wait()


@contextlib.contextmanager
def spinning(clip: ReplayClip, occlusion: str, ros_env: dict[str, str]) -> Iterator[TickProbe]:
    """A :class:`TickProbe` in its own rclpy context of ``ros_env``'s domain, spun in a thread."""
    context = rclpy.Context()
    with environment(**ros_env):
        rclpy.init(context=context)
    probe = TickProbe(clip, occlusion, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(probe)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        yield probe
    finally:
        executor.shutdown()
        probe.destroy_node()
        context.try_shutdown()
        spinner.join(5.0)


def measure_tick(probe: TickProbe, node: subprocess.Popen, log_path: Path, args: argparse.Namespace) -> Row:
    """Markers for ``--warmup`` + ``--duration`` s once the node is up; the summary of the measured part."""
    deadline = time.monotonic() + 60.0
    while probe.markers.get_subscription_count() == 0 or probe.count_publishers(f"/{NODE_NAME}/completed_pose") == 0:
        if node.poll() is not None or time.monotonic() > deadline:
            raise RuntimeError(f"bench tick: the completer did not come up: {log_path.read_text().strip()}")
        time.sleep(0.1)
    stats, stop = ProcessStats(node.pid), threading.Event()
    gc.collect()
    gc.freeze()  # the probe's own full collections (~100 ms with torch loaded) would delay markers and receipts
    publisher = threading.Thread(target=probe.publish_until, args=(stop, args.marker_rate), daemon=True)
    publisher.start()
    try:
        time.sleep(args.warmup)
        probe.set_measuring(True)
        started, cpu_started, rss = time.monotonic(), stats.cpu_s(), [stats.rss_mb()]
        while time.monotonic() < started + args.duration:
            time.sleep(min(1.0, max(0.0, started + args.duration - time.monotonic())))
            rss.append(stats.rss_mb())
        ended, cpu_ended = time.monotonic(), stats.cpu_s()
        probe.set_measuring(False)
    finally:
        stop.set()
        publisher.join()
    deadline = time.monotonic() + 2.0  # the diagnostics window that holds the last measured ticks
    while not any(t > ended for t, _ in probe.diagnostics) and time.monotonic() < deadline:
        time.sleep(0.05)
    row = tick_summary(probe, started, ended)
    row.update(rss_mb=max(rss), cpu_percent=100.0 * (cpu_ended - cpu_started) / (ended - started),
               duration_s=ended - started)
    return row


def bench_tick(args: argparse.Namespace) -> list[Row]:
    """The installed completer as a separate process at 20 Hz, fed markers at ``--marker-rate`` by this
    process; latency from a frame's publication (its stamp) to the receipt of its completed pose."""
    clip_path = args.clip or default_tick_clip()
    if clip_path is None:
        raise SystemExit("bench: error: no clip for the tick part: pass --clip FILE (.bvh or prepared .npz)")
    clip_name = args.clip_name
    if clip_name is None and clip_path.suffix.lower() == ".npz":
        clip_name = load_prepared(clip_path).clips[0].name
    clip = load_clip(clip_path, clip_name)
    domain = str(args.domain_id if args.domain_id is not None else 101 + os.getpid() % 100)
    ros_env = {"ROS_DOMAIN_ID": domain, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    with tempfile.TemporaryDirectory(prefix="bench_tick_") as tmp:
        model_path, source, description = tick_model(args.checkpoint, clip, Path(tmp))
        command, node_env = completer_command()
        command += ["--ros-args", "-p", f"model_path:={model_path}"]
        for assignment in args.node_param:
            command += ["-p", assignment]
        node_env.update(ros_env, OMP_NUM_THREADS=str(args.threads))
        log_path = Path(tmp) / "completer.log"
        with spinning(clip, args.occlusion, ros_env) as probe, running(command, node_env, log_path) as node:
            row = measure_tick(probe, node, log_path, args)
    row.update({
        "marker_rate_hz": args.marker_rate,
        "occlusion": args.occlusion,
        "node_threads": args.threads,
        "node_parameters": list(args.node_param),
        "model": description,
        "model_source": source,
        "clip": f"{clip_path}" + (f":{clip_name}" if clip_name else ""),
        "node_command": " ".join(command),
    })
    return [row]


PARTS: dict[str, Part] = {
    "sampling": Part(
        bench_sampling,
        ("variant", "preset", "batch", "ms_per_frame", "eager_ms_per_frame", "speedup", "params"),
        "per-frame sampling cost, fast plan vs eager, every variant x preset at batch 1 and 8",
    ),
    "training": Part(
        bench_training,
        ("variant", "preset", "batch", "window", "step_s", "frames_per_s", "params"),
        "training throughput: frames per second of forward + backward + Adam, every variant x preset",
    ),
    "tick": Part(
        bench_tick,
        ("model_source", "ticks", "skipped", "degraded", "p50_ms", "p99_ms", "max_ms", "inference_p99_ms",
         "cpu_percent", "rss_mb"),
        "completer node end to end: marker publication -> completed pose, K=8 x H=20 futures at 20 Hz",
        single=True,
    ),
}


def format_table(rows: Sequence[Row], columns: Sequence[str]) -> str:
    """Rows as a fixed-width text table (floats with 3 decimals)."""
    cells = [[f"{row[c]:.3f}" if isinstance(row[c], float) else str(row[c]) for c in columns] for row in rows]
    widths = [max(len(c), *(len(r[i]) for r in cells)) for i, c in enumerate(columns)]
    lines = ["  ".join(c.rjust(w) for c, w in zip(columns, widths))]
    lines += ["  ".join(v.rjust(w) for v, w in zip(r, widths)) for r in cells]
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="bench", description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", choices=sorted(PARTS), action="append",
                        help="run only this part (repeatable); default: every part")
    parser.add_argument("--json", type=Path, help="write the results to this JSON file")
    parser.add_argument("--repeats", type=int, default=20, help="timed runs per measurement (median)")
    parser.add_argument("--presets", nargs="+", default=["realtime", "paper"],
                        help="model presets (names in config/models/ or YAML paths)")
    parser.add_argument("--variants", nargs="+", choices=VARIANTS, default=list(VARIANTS))
    parser.add_argument("--batches", nargs="+", type=int, default=[1, 8])
    parser.add_argument("--skeleton", default="bandai21", help="skeleton name or YAML path")
    parser.add_argument("--threads", type=int, default=BENCH_THREADS, help="torch threads (DESIGN §7: 2)")
    training = parser.add_argument_group("training", "optimisation-step throughput")
    training.add_argument("--train-batch", type=int, default=16, help="windows per step (default 16)")
    training.add_argument("--train-window", type=int, default=40, help="frames per window (default 40)")
    training.add_argument("--train-repeats", type=int, default=3, help="timed steps (median, default 3)")
    tick = parser.add_argument_group("tick", "the completer node end to end (its torch threads: --threads)")
    tick.add_argument("--duration", type=float, default=60.0, help="measured seconds (default 60)")
    tick.add_argument("--warmup", type=float, default=5.0, help="seconds of markers before measuring (default 5)")
    tick.add_argument("--checkpoint", type=Path, help="model file (default: the bundled model if present, else "
                      "an untrained realtime STMG written to a temporary file)")
    tick.add_argument("--clip", type=Path, help="clip published as markers (.bvh or prepared .npz; default: the "
                      "bundled samples, else the Bandai walk of ../shared/data)")
    tick.add_argument("--clip-name", help="clip of a prepared .npz (default: its first)")
    tick.add_argument("--occlusion", default="RA", help="core.masking scenario of the markers (default RA)")
    tick.add_argument("--marker-rate", type=float, default=200.0, help="marker frames per second (default 200)")
    tick.add_argument("--node-param", action="append", default=[], metavar="NAME:=VALUE",
                      help="a completer parameter, e.g. traced:=false (repeatable)")
    tick.add_argument("--domain-id", type=int, help="ROS_DOMAIN_ID of the run (default: private, from the pid)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.repeats < 1 or args.threads < 1:
        print("bench: --repeats and --threads must be >= 1", file=sys.stderr)
        return 2
    if args.duration <= 0 or args.warmup < 0 or args.marker_rate <= 0:
        print("bench: --duration and --marker-rate must be > 0, --warmup >= 0", file=sys.stderr)
        return 2
    previous_threads = torch.get_num_threads()
    torch.set_num_threads(args.threads)
    results: dict[str, list[Row] | Row] = {}
    try:
        for name in args.only or list(PARTS):
            part = PARTS[name]
            print(f"== {name}: {part.description} ({args.threads} threads)", flush=True)
            rows = part.run(args)
            print(format_table(rows, part.columns), flush=True)
            results[name] = rows[0] if part.single else rows
    finally:
        torch.set_num_threads(previous_threads)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
