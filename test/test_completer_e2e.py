"""End to end with real ROS: the installed ``completer`` with a real (tiny, untrained) STMG
checkpoint, fed by the installed ``replay`` of a real clip or by a test publisher, recorded by
``record``.

Every process runs in a private ROS domain on localhost. The completer gets ``OMP_NUM_THREADS=1``:
its ticks are a few small matrix products per flow step, and on a busy 2-core machine torch's
default two spinning intra-op threads make them several times slower (bench ``tick`` measures
both).
"""

from __future__ import annotations

import bisect
import contextlib
import os
import threading
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseArray, Twist
from model_fixtures import bandai_clip_path
from rclpy.node import Node
from rclpy.time import Time
from ros_helpers import (
    COMPLETER_OUTPUTS,
    RELIABLE,
    Collector,
    RosTool,
    in_process_ros,
    stamp_ns,
    wait_for,
)
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Header
from test_record import read_bag
from test_ros_tools import FakeCompleter, completer_setup, frame, walking_pose

from graph_motion_glow_ros.core.clips import interpolate
from graph_motion_glow_ros.core.completion import TickResult
from graph_motion_glow_ros.core.problems import COUNTED
from graph_motion_glow_ros.core.representation import Clip, to_world
from graph_motion_glow_ros.core.skeleton import Skeleton
from graph_motion_glow_ros.ros import conversions

CLIP = bandai_clip_path("dataset-2_walk_active_001")
REPLAY_S = 4.0
TICK_NS = 50_000_000  # the tiny model's 20 fps
COMPLETER_ENV = {"OMP_NUM_THREADS": "1"}
# no RViz subscriber
OUTPUTS = {name: spec for name, spec in COMPLETER_OUTPUTS.items() if name != "vis"}
DIAGNOSTIC_KEYS = {
    "input_rate_hz",
    "tick_rate_hz",
    "inference_ms_mean",
    "inference_ms_max",
    "observed_fraction",
    "num_futures",
    "completion_rate_hz",
    "completion_ms_mean",
    "completion_ms_max",
    "futures_ms_mean",
    "futures_ms_max",
    "cmd_vel_age_s",
    "predicted_only",
    "model_id",
    *(str(problem) for problem in COUNTED),
}
# An untrained flow (ActNorm-initialised, zero-initialised couplings) samples roughly the training
# spread around the mean root-local pose, so a filled hand lands somewhere near where hands are,
# not on the right joint. No joint of a walking person is more than ~1 m from the hips (arm +
# torso): 1.5 m leaves room for that spread and still fails a wrong root frame (the walker covers
# metres in world).
FILLED_BOUND_FROM_HIPS_M = 1.5


def completer_args(model: Path, **parameters: object) -> list[str]:
    args = ["--ros-args", "-p", f"model_path:={model}"]
    for name, value in parameters.items():
        args += ["-p", f"{name}:={value}"]
    return args


def status_values(msg: DiagnosticArray) -> dict[str, str]:
    return {kv.key: kv.value for kv in msg.status[0].values}


def positions(msg: PoseArray) -> np.ndarray:
    return np.array([(p.position.x, p.position.y, p.position.z) for p in msg.poses])


def assert_finite_outputs(outputs: dict[str, list]) -> None:
    for pose in outputs["pose"]:
        assert len(pose.poses) == 21 and np.isfinite(positions(pose)).all()
    for name in ("cloud", "samples"):
        for cloud in outputs[name]:
            assert np.isfinite(
                conversions.cloud_to_numpy(cloud)[["x", "y", "z"]].tolist()
            ).all(), name
    for mean in outputs["mean"]:
        points = [
            (t.translation.x, t.translation.y, t.translation.z)
            for p in mean.points
            for t in p.transforms
        ]
        assert np.isfinite(points).all()


# --------------------------------------------------------------------- replayed clip, recorded


@dataclass
class ReplayedRun:
    """Everything one replay of a real clip through the completer produced."""

    truth: dict[str, np.ndarray]  # replay --ground-truth
    outputs: dict[str, list]  # OUTPUTS name -> messages in arrival order
    bag: list[tuple[int, PoseArray]]  # record's ~/completed_pose (receive time, message)
    log: str  # the completer's output

    def during_replay(self) -> list[PoseArray]:
        """Completed poses of ticks while markers were arriving."""
        last = int(self.truth["sample_stamps_ns"][-1])
        return [p for p in self.outputs["pose"] if stamp_ns(p.header) <= last]


@pytest.fixture(scope="module")
def replayed(tmp_path_factory: pytest.TempPathFactory, tiny_checkpoint: Path) -> ReplayedRun:
    """``replay`` (200 Hz, right arm occluded) -> ``completer`` (defaults: 16 candidates, 8 x 20
    futures)
    -> the test's subscribers and ``record``."""
    if not CLIP.is_file():
        pytest.skip(f"shared mocap clip {CLIP} not found")
    tmp = tmp_path_factory.mktemp("e2e")
    env = dict(
        os.environ,
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        ROS_LOG_DIR=str(tmp / "ros_log"),
        RMW_IMPLEMENTATION=os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp"),
        ROS_DOMAIN_ID=str(1 + (os.getpid() + hash(str(tmp))) % 100),
    )
    truth_file, bag_dir = tmp / "truth.npz", tmp / "bag"
    replay_args = [
        "--clip",
        str(CLIP),
        "--rate",
        "200",
        "--occlusion",
        "RA",
        "--duration",
        str(REPLAY_S),
        "--ground-truth",
        str(truth_file),
        "--wait-for-subscribers",
        "1",
    ]
    record_args = ["--output", str(bag_dir), "--topics", OUTPUTS["pose"][1]]
    completer = RosTool(
        "completer",
        completer_args(tiny_checkpoint, completion_rate="tick"),
        {**env, **COMPLETER_ENV},
        installed=True,
    )
    with (
        pytest.MonkeyPatch.context() as monkeypatch,
        in_process_ros(env, monkeypatch) as node,
        completer as node_tool,
        RosTool("record", record_args, env, installed=True) as record_tool,
    ):
        collectors = {name: Collector(node, *spec) for name, spec in OUTPUTS.items()}
        wait_for(
            lambda: len(node.get_subscriptions_info_by_topic(OUTPUTS["pose"][1])) >= 2,
            30.0,
            "the test's and record's subscriptions to the completed pose",
        )
        with RosTool("replay", replay_args, env, installed=True) as replay_tool:
            assert replay_tool.wait(30.0) == 0, replay_tool.stderr()
        count = len(collectors["diagnostics"].snapshot())
        wait_for(
            lambda: len(collectors["diagnostics"].snapshot()) > count,
            3.0,
            "diagnostics after the replay",
        )
        assert node_tool.process.poll() is None, node_tool.stderr()
        assert node_tool.stop() == 0, node_tool.stderr()
        time.sleep(0.3)  # the last messages in flight reach the test and record
        assert record_tool.stop() == 0, record_tool.stderr()
        bag = read_bag(bag_dir)[OUTPUTS["pose"][1]]
        # on a busy machine the test's own subscriber may still be catching up with the last
        # ones: up to 5 s for it (test_record_bag_holds_every_completed_pose compares the two)
        with contextlib.suppress(AssertionError):
            wait_for(lambda: len(collectors["pose"].snapshot()) >= len(bag), 5.0, "the poses")
        outputs = {name: collector.snapshot() for name, collector in collectors.items()}
    truth = dict(np.load(truth_file))
    return ReplayedRun(truth, outputs, bag, node_tool.stderr())


def replay_pauses_ns(run: ReplayedRun) -> np.ndarray:
    """Intervals between two marker publications of ``replay`` longer than half a tick period."""
    gaps = np.diff(run.truth["sample_published_ns"])
    return gaps[gaps > TICK_NS // 2]


def sample_index(run: ReplayedRun, stamp: int) -> int:
    """The published sample a completion stamped ``stamp`` completes (the newest at or before
    it)."""
    return int(np.searchsorted(run.truth["sample_stamps_ns"], stamp, side="right")) - 1


def test_completed_poses_have_21_finite_joints_and_input_stamps(replayed: ReplayedRun) -> None:
    poses = replayed.during_replay()
    skipped = int(status_values(replayed.outputs["diagnostics"][-1])["skipped_ticks"])
    # every timer tick completes or is counted
    assert len(poses) + skipped >= 0.8 * REPLAY_S * 20, replayed.log
    assert_finite_outputs(replayed.outputs)
    for pose in replayed.outputs["pose"]:
        assert pose.header.frame_id == "world"
        assert all(
            (q.orientation.x, q.orientation.y, q.orientation.z, q.orientation.w) == (0, 0, 0, 1)
            for q in pose.poses
        )
    stamps = [stamp_ns(p.header) for p in replayed.outputs["pose"]]
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    inputs = set(replayed.truth["sample_stamps_ns"].tolist())
    # A tick with no new marker frame since the previous tick is stamped by extrapolation on the
    # node clock (docs/ros.md); all others carry the stamp of the frame they complete. Frames stop
    # coming when the replay process itself pauses on a busy machine (its publication times show
    # it): those ticks are allowed, and 5 % more for delivery jitter.
    extrapolated = [s for s in (stamp_ns(p.header) for p in poses) if s not in inputs]
    pauses = replay_pauses_ns(replayed)
    allowed = 0.05 * len(poses) + sum(int(np.ceil(pause / TICK_NS)) for pause in pauses)
    assert len(extrapolated) <= allowed, (
        len(extrapolated),
        len(poses),
        "replay pauses (ms):",
        pauses / 1e6,
    )
    for stamp in extrapolated:
        assert sample_index(replayed, stamp) >= 0  # later than a published frame, not garbage
    # every output of a tick carries the stamp of its pose; a tick whose futures were shed on a
    # busy machine (counted in degraded_ticks) publishes its pose and cloud without them
    degraded = int(status_values(replayed.outputs["diagnostics"][-1])["degraded_ticks"])
    for name in ("cloud", "samples", "mean"):
        topic_stamps = [stamp_ns(m.header) for m in replayed.outputs[name]]
        if name == "cloud":
            assert topic_stamps == stamps[: len(topic_stamps)], name
        assert set(topic_stamps) <= set(stamps) and topic_stamps == sorted(topic_stamps), name
        shed = 0 if name == "cloud" else degraded
        assert len(topic_stamps) >= len(stamps) - 1 - shed, (name, len(topic_stamps), shed)


def test_observed_joints_pass_through_and_filled_joints_stay_on_the_body(
    replayed: ReplayedRun,
) -> None:
    truth = replayed.truth
    clouds = {
        stamp_ns(c.header): conversions.cloud_to_numpy(c)[0] for c in replayed.outputs["cloud"]
    }
    occluded = list(Skeleton.load().missing_sets["RA"])
    checked = 0
    inputs = set(truth["sample_stamps_ns"].tolist())
    for pose in replayed.during_replay():
        stamp = stamp_ns(pose.header)
        if stamp not in inputs:
            continue  # an extrapolated tick (no new frame): it completes no frame of its own
        frame = truth["sample_frames"][sample_index(replayed, stamp)]
        if np.ceil(frame) >= len(truth["frames"]):
            # the ground truth ends at the last sample's frame: its successor is not stored
            continue
        # what replay sent at that stamp
        published = interpolate(truth["joints"], np.array([frame]))[0]
        mask = truth["masks"][int(np.floor(frame + 0.5))]
        cloud = clouds[stamp]
        completed = positions(pose)
        assert np.array_equal(cloud["observed"].astype(bool), mask)
        assert not mask[occluded].any() and mask.sum() == 21 - len(occluded)
        assert np.abs(completed[mask] - published[mask]).max() < 1e-3
        assert (cloud["uncertainty"][mask] == 0).all() and (cloud["uncertainty"][~mask] >= 0).all()
        distance_from_hips = np.linalg.norm(completed[~mask] - published[0], axis=1)
        assert distance_from_hips.max() < FILLED_BOUND_FROM_HIPS_M, (stamp, distance_from_hips)
        checked += 1
    assert checked >= 0.8 * REPLAY_S * 20


def test_futures_are_8_samples_of_20_frames_and_a_20_point_mean(replayed: ReplayedRun) -> None:
    joints = Skeleton.load().joints
    degraded = int(status_values(replayed.outputs["diagnostics"][-1])["degraded_ticks"])
    samples = replayed.outputs["samples"]
    # the first tick always computes all K
    assert (samples[0].height, samples[0].width) == (8, 20 * 21)
    for cloud in samples:
        assert cloud.width == 20 * 21 and (
            cloud.height == 8 if degraded == 0 else cloud.height <= 8
        )
        points = conversions.cloud_to_numpy(cloud)
        assert (points["sample"] == np.arange(cloud.height)[:, None]).all()
        assert (points["step"] == np.repeat(np.arange(20), 21)[None]).all()
        assert (points["joint"] == np.tile(np.arange(21), 20)[None]).all()
    for mean in replayed.outputs["mean"]:
        assert list(mean.joint_names) == list(joints) and len(mean.points) == 20
        assert all(len(p.transforms) == 21 for p in mean.points)
        assert [
            p.time_from_start.sec * 10**9 + p.time_from_start.nanosec for p in mean.points
        ] == [(h + 1) * 50_000_000 for h in range(20)]


def test_diagnostics_report_every_counter_and_no_problem(replayed: ReplayedRun) -> None:
    messages = replayed.outputs["diagnostics"]
    assert messages
    for msg in messages:
        keys = set(status_values(msg))
        assert len(msg.status) == 1 and DIAGNOSTIC_KEYS <= keys
        # the body estimate and the linear expert's adaptation to the performer
        assert {"body_scale", "performer_expert"} <= keys
        assert all(k.startswith(("body_", "performer_expert")) for k in keys - DIAGNOSTIC_KEYS)
        assert msg.status[0].name == "completer" and msg.status[0].hardware_id.startswith(
            "stmg-tiny"
        )
    last = status_values(messages[-1])
    assert last["model_id"].startswith("stmg-tiny")
    for counter in (
        "tick_errors",
        "non_finite_output",
        "resets",
        "out_of_order",
        "non_finite",
        "out_of_range",
        "wrong_length",
        "cmd_vel_invalid",
        "unstamped",
    ):
        assert int(last[counter]) == 0, (counter, last, replayed.log)
    during = [status_values(m) for m in messages if float(status_values(m)["input_rate_hz"]) > 0]
    assert max(float(v["input_rate_hz"]) for v in during) > 150  # 200 Hz markers
    assert max(float(v["tick_rate_hz"]) for v in during) > 10  # 20 Hz less skipped ticks
    assert any(float(v["cmd_vel_age_s"]) < 0.5 for v in during)  # replay's cmd_vel arrives
    assert any(float(v["futures_ms_mean"]) > 0 for v in during)  # the futures lane's rollouts
    # all but the right arm
    assert any(abs(float(v["observed_fraction"]) - 18 / 21) < 1e-3 for v in during)
    assert all(m.status[0].level != DiagnosticStatus.ERROR for m in messages)


def test_no_tick_skipped(replayed: ReplayedRun, record_property) -> None:
    """Smoke test of the real processes on this machine: it reports skipped and degraded ticks (in
    the junit properties and as a warning) instead of skipping itself; the guarantee is tested
    deterministically below. What holds under any load: a tick is skipped only when one is running
    and one waiting, i.e. after a tick overran the period, and every tick that overran 0.8 of it
    was counted as degraded."""
    messages = replayed.outputs["diagnostics"]
    last = status_values(messages[-1])
    skipped, degraded = int(last["skipped_ticks"]), int(last["degraded_ticks"])
    worst = max(float(status_values(m)["inference_ms_max"]) for m in messages)
    record_property("skipped_ticks", skipped)
    record_property("degraded_ticks", degraded)
    record_property("inference_ms_max", worst)
    if skipped or degraded:
        warnings.warn(
            f"completer on this machine: {skipped} skipped and {degraded} degraded "
            f"ticks, inference up to {worst:.0f} ms",
            stacklevel=1,
        )
    assert skipped == 0 or degraded > 0, replayed.log


class GatedCompleter(FakeCompleter):
    """A FakeCompleter whose ticks wait while ``gate`` is closed: an overrun of any length."""

    def __init__(self) -> None:
        super().__init__()
        self.gate = threading.Event()
        self.started = 0

    def tick(
        self, positions: np.ndarray, mask: np.ndarray, control: np.ndarray | None, num_futures: int
    ) -> TickResult:
        self.started += 1
        assert self.gate.wait(30.0), "the test never opened the gate"
        return super().tick(positions, mask, control, num_futures)


@pytest.mark.parametrize("frame_lane", ["thread", "callback"])
def test_every_replayed_frame_is_completed_on_arrival_with_its_own_stamp(
    frame_lane: str,
    tmp_path: Path,
    ros_env: dict[str, str],
    monkeypatch: pytest.MonkeyPatch,
    tiny_checkpoint: Path,
    record_property,
) -> None:
    """``completion_rate: input`` (the default): ``replay`` at 200 Hz with the right arm occluded
    -> one completed pose per marker frame, stamped with that frame's stamp, its observed joints
    passed through, its filled ones on the body; the futures keep coming at the model rate. The
    same with the frames completed in the markers callback (``frame_lane``)."""
    if not CLIP.is_file():
        pytest.skip(f"shared mocap clip {CLIP} not found")
    truth_file = tmp_path / "truth.npz"
    replay_args = [
        "--clip",
        str(CLIP),
        "--rate",
        "200",
        "--occlusion",
        "RA",
        "--duration",
        "3",
        "--ground-truth",
        str(truth_file),
        "--wait-for-subscribers",
        "1",
    ]
    args = completer_args(tiny_checkpoint, frame_lane=frame_lane)
    with (
        in_process_ros(ros_env, monkeypatch) as node,
        RosTool("completer", args, {**ros_env, **COMPLETER_ENV}, installed=True) as tool,
    ):
        collectors = {name: Collector(node, *spec) for name, spec in OUTPUTS.items()}
        wait_for(lambda: node.count_publishers(OUTPUTS["pose"][1]) > 0, 30.0, "the completer")
        with RosTool("replay", replay_args, ros_env, installed=True) as replay_tool:
            assert replay_tool.wait(90.0) == 0, replay_tool.stderr()
        time.sleep(0.5)
        assert tool.process.poll() is None, tool.stderr()
        outputs = {name: collector.snapshot() for name, collector in collectors.items()}
    truth = dict(np.load(truth_file))
    sent = truth["sample_stamps_ns"].tolist()
    poses = {stamp_ns(p.header): p for p in outputs["pose"] if stamp_ns(p.header) <= sent[-1]}
    completed = [s for s in sent if s in poses]
    record_property("completed_fraction", len(completed) / len(sent))
    # One completion per tick would be 10 % of a 200 Hz stream; the timing targets (99 %) are
    # benchmarks on a quiet machine (bench --only tick), so a busy test machine only has to show
    # frames completed between ticks (more than the 10 %), every frame not completed counted.
    assert len(completed) >= 0.15 * len(sent), tool.stderr()
    skipped = int(status_values(outputs["diagnostics"][-1])["skipped_frames"])
    assert len(completed) + skipped <= len(sent)  # (best-effort input may also lose a frame)
    # while frames came: only completions of frames; a prediction (a stamp of no frame) only where
    # no frame came in time: the replay itself published late (a busy machine), or, a few times
    # at most, the node took a tick's frames late (a tick right after a late one on a slow machine)
    lag_ms = (truth["sample_published_ns"] - truth["sample_stamps_ns"]) / 1e6
    unexplained = []
    for stamp in sorted(set(poses) - set(sent)):
        near = slice(max(0, bisect.bisect(sent, stamp) - 2), bisect.bisect(sent, stamp) + 2)
        if lag_ms[near].max() <= 25.0:
            unexplained.append((stamp, lag_ms[near].round(1).tolist()))
    assert len(unexplained) <= 3, (unexplained, np.median(lag_ms))
    occluded = list(Skeleton.load().missing_sets["RA"])
    for index, stamp in enumerate(sent):
        if stamp not in poses or np.ceil(truth["sample_frames"][index]) >= len(truth["frames"]):
            continue
        published = interpolate(truth["joints"], truth["sample_frames"][index : index + 1])[0]
        completed_pose = positions(poses[stamp])
        observed = np.ones(21, dtype=bool)
        observed[occluded] = False
        assert np.abs(completed_pose[observed] - published[observed]).max() < 1e-3
        assert np.linalg.norm(completed_pose[occluded] - published[0], axis=1).max() < 1.5
    futures = [stamp_ns(m.header) for m in outputs["samples"] if stamp_ns(m.header) <= sent[-1]]
    assert len(futures) >= 0.5 * 3.0 * 20  # the tick lane: futures at the model rate
    assert_finite_outputs(outputs)


@pytest.mark.parametrize("tick_queue", [1, 0])
def test_a_tick_that_fires_during_an_overrun_waits_on_sim_time(
    tick_queue: int, ros_env: dict[str, str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The no-skip guarantee without timing: the node ticks on a simulated clock that only this
    test advances, and a tick lasts until the test lets it finish. While one tick runs, the clock
    moves one period: with ``tick_queue: 1`` (the default) the tick that fires waits and runs when
    the first one finishes, none skipped; with 0 it is skipped and counted."""
    fake = GatedCompleter()
    with completer_setup(ros_env, monkeypatch, fake, use_sim_time=True, tick_queue=tick_queue) as (
        node,
        completer,
    ):
        poses = Collector(node, PoseArray, "/completer/completed_pose")
        diagnostics = Collector(node, DiagnosticArray, "/diagnostics")
        clock = node.create_publisher(Clock, "/clock", RELIABLE)
        markers = node.create_publisher(PoseArray, "/markers", RELIABLE)
        wait_for(
            lambda: (
                min(
                    clock.get_subscription_count(),
                    markers.get_subscription_count(),
                    completer.count_subscribers(COMPLETER_OUTPUTS["pose"][1]),
                )
                > 0
            ),
            10.0,
            "the completer's subscriptions and the pose subscriber",
        )
        frames = [1_000 * 20]  # sim time in periods, far from the wall clock

        def advance() -> None:
            """Move the node's clock by one period (the timer fires), then send a marker frame."""
            frames[0] += 1
            now = frames[0] * TICK_NS
            clock.publish(Clock(clock=Time(nanoseconds=now).to_msg()))
            wait_for(lambda: completer.get_clock().now().nanoseconds == now, 10.0, "the sim clock")
            markers.publish(frame(node, walking_pose((frames[0] % 20) / 20), now))
            time.sleep(0.3)  # the timer's callback runs before the next period

        def skipped() -> int:
            messages = diagnostics.snapshot()
            return int(status_values(messages[-1])["skipped_ticks"]) if messages else -1

        for _ in range(20):  # until a tick has a frame to complete: it starts, waits at the gate
            advance()
            if fake.started:
                break
        assert fake.started == 1
        advance()  # the timer fires while the first tick runs
        if tick_queue == 0:
            wait_for(lambda: skipped() == 1, 5.0, "the skipped tick in the diagnostics")
        fake.gate.set()
        expected = 2 if tick_queue else 1  # the waiting tick runs when the first one is done
        wait_for(lambda: len(poses.snapshot()) == expected, 10.0, "the completed poses")
        time.sleep(0.3)
        count = len(diagnostics.snapshot())
        wait_for(lambda: len(diagnostics.snapshot()) > count, 5.0, "diagnostics after the ticks")
    assert fake.started == len(fake.calls) == expected
    assert skipped() == (1 if tick_queue == 0 else 0)
    stamps = [stamp_ns(p.header) for p in poses.snapshot()]
    assert all(b > a for a, b in zip(stamps, stamps[1:]))


def test_record_bag_holds_every_completed_pose(replayed: ReplayedRun) -> None:
    received = replayed.outputs["pose"]
    in_bag = {m.header.stamp.sec * 10**9 + m.header.stamp.nanosec: m for _, m in replayed.bag}
    assert len(replayed.bag) == len(in_bag) == len(received)  # the node published each tick once
    for pose in received:
        stored = in_bag[stamp_ns(pose.header)]
        assert np.array_equal(
            [(p.position.x, p.position.y, p.position.z) for p in stored.poses], positions(pose)
        )


# ---------------------------------------------------------------------------------- bad input


def pose_array(header: Header, joints: np.ndarray) -> PoseArray:
    """A PoseArray of (N, 3) positions as given: any length, NaN or inf kept."""
    msg = PoseArray(header=header)
    msg.poses = conversions.joints_to_pose_array(header, np.zeros((len(joints), 3))).poses
    for pose, (x, y, z) in zip(msg.poses, np.asarray(joints, dtype=float).tolist()):
        pose.position.x, pose.position.y, pose.position.z = x, y, z
    return msg


class MarkerSource:
    """Publishes a walking clip's world frames as 100 Hz markers with controllable stamps."""

    def __init__(self, node: Node, world: np.ndarray) -> None:
        self.node, self.world = node, world
        self.markers = node.create_publisher(PoseArray, "/markers", RELIABLE)
        self.commands = node.create_publisher(Twist, "/cmd_vel", RELIABLE)
        self.offset_ns = 0  # added to the node clock: a source whose stamps jumped
        self.sent: list[tuple[int, np.ndarray]] = []  # (stamp, joints) of every valid frame
        self.frame = 0

    def stamp(self, delta_ns: int = 0) -> int:
        return self.node.get_clock().now().nanoseconds + self.offset_ns + delta_ns

    def send(self, joints: np.ndarray, stamp: int | None = None) -> None:
        header = Header(frame_id="mocap")
        header.stamp = Time(nanoseconds=self.stamp() if stamp is None else stamp).to_msg()
        self.markers.publish(pose_array(header, joints))

    def valid(self, seconds: float) -> None:
        for _ in range(int(seconds * 100)):
            joints = self.world[(self.frame // 5) % len(self.world)]  # 20 fps clip at 100 Hz
            stamp = self.stamp()
            self.send(joints, stamp)
            self.sent.append((stamp, joints))
            self.frame += 1
            time.sleep(0.01)

    def command(self, forward: float, left: float, yaw: float) -> None:
        twist = Twist()
        twist.linear.x, twist.linear.y, twist.angular.z = forward, left, yaw
        self.commands.publish(twist)


def assert_bad_input_counted(last: dict[str, str]) -> None:
    """The counters after the bad input the test sends: each problem counted, nothing failed."""
    assert (
        int(last["non_finite"]) == 2
        and int(last["out_of_range"]) == 1
        and int(last["wrong_length"]) == 2
    )
    assert (
        int(last["cmd_vel_invalid"]) == 2
        and int(last["out_of_order"]) == 1
        and int(last["resets"]) == 1
    )
    assert int(last["tick_errors"]) == 0 and int(last["non_finite_output"]) == 0


def test_bad_input_never_crashes_or_publishes_nan_and_markers_lost_then_back(
    ros_env: dict[str, str],
    monkeypatch: pytest.MonkeyPatch,
    tiny_checkpoint: Path,
    fixture_clips: list[Clip],
) -> None:
    parameters = {
        "input_qos": "reliable",
        "num_candidates": 8,
        "num_futures": 2,
        "horizon": 5,
        "lost_after_s": 0.5,
    }
    args = completer_args(tiny_checkpoint, **parameters)
    with (
        in_process_ros(ros_env, monkeypatch) as node,
        RosTool("completer", args, {**ros_env, **COMPLETER_ENV}, installed=True) as tool,
    ):
        collectors = {name: Collector(node, *spec) for name, spec in OUTPUTS.items()}
        source = MarkerSource(node, to_world(fixture_clips[0]))
        wait_for(
            lambda: (
                source.markers.get_subscription_count() > 0
                and source.commands.get_subscription_count() > 0
            ),
            30.0,
            "the completer's subscriptions",
        )
        source.valid(0.5)
        good = source.world[0]
        # partly NaN: non_finite
        source.send(np.where(np.arange(21)[:, None] == 3, [np.nan, 0.0, 1.0], good))
        source.send(np.where(np.arange(21)[:, None] == 4, np.inf, good))  # non_finite
        source.send(np.where(np.arange(21)[:, None] == 5, 1e12, good))  # out_of_range
        # every marker missing (the convention, not a problem)
        source.send(np.full((21, 3), np.nan))
        source.send(good[:15])  # wrong_length
        source.send(np.concatenate([good, good[:9]]))  # wrong_length
        source.command(float("nan"), 0.0, 0.0)  # cmd_vel_invalid
        source.command(0.0, 0.0, float("inf"))  # cmd_vel_invalid
        source.valid(0.3)
        source.send(good, source.stamp(-200_000_000))  # 0.2 s older than the newest: out_of_order
        source.valid(0.3)
        source.offset_ns = 30_000_000_000  # the source's stamps jump 30 s ahead: resets
        source.valid(0.5)
        lost_at = node.get_clock().now().nanoseconds
        time.sleep(2.5)  # no markers at all
        back_at = node.get_clock().now().nanoseconds
        source.valid(2.0)
        end_at = node.get_clock().now().nanoseconds
        count = len(collectors["diagnostics"].snapshot())
        wait_for(
            lambda: len(collectors["diagnostics"].snapshot()) > count + 1,
            4.0,
            "diagnostics after the return",
        )
        assert tool.process.poll() is None, tool.stderr()
        outputs = {name: collector.snapshot() for name, collector in collectors.items()}
        assert tool.stop() == 0, tool.stderr()
    assert "tick failed" not in tool.stderr()  # nor when Ctrl-C cuts a tick's publication off

    assert_finite_outputs(outputs)
    assert_bad_input_counted(status_values(outputs["diagnostics"][-1]))
    during = {
        phase: [
            status_values(m) for m in outputs["diagnostics"] if start < stamp_ns(m.header) < end
        ]
        for phase, (start, end) in {
            "lost": (lost_at, back_at),
            # from 0.5 s after the return: a slow, busy machine's worker can lag a few ticks
            "back": (back_at + 500_000_000, end_at),
        }.items()
    }
    assert any(v["predicted_only"] == "True" for v in during["lost"])
    # back: completions again; on a slow, loaded machine one window may still end on a tick whose
    # markers arrived later than staleness_s (a pure prediction), never the last one
    back = [v["predicted_only"] for v in during["back"]]
    assert back and back[-1] == "False" and back.count("True") <= 1, back
    assert any(m.status[0].level == DiagnosticStatus.WARN for m in outputs["diagnostics"])

    # while lost: pure predictions at 20 Hz, stamps extrapolated past the last frame, nothing
    # observed in the source's stamps
    lost_from, back_from = lost_at + source.offset_ns, back_at + source.offset_ns
    clouds = {stamp_ns(c.header): conversions.cloud_to_numpy(c)[0] for c in outputs["cloud"]}
    silent = [s for s in clouds if lost_from + 600_000_000 < s < back_from]
    assert len(silent) >= 25
    assert all(not clouds[s]["observed"].any() for s in silent)
    # back: completions of the new frames, observed joints passed through again
    sent = dict(source.sent)
    resumed = [
        p for p in outputs["pose"] if stamp_ns(p.header) > back_from and stamp_ns(p.header) in sent
    ]
    assert len(resumed) >= 10
    for pose in resumed:
        assert np.abs(positions(pose) - sent[stamp_ns(pose.header)]).max() < 1e-3
        assert clouds[stamp_ns(pose.header)]["observed"].all()


# ------------------------------------------------------------------------------ bad model files


def corrupt(path: Path, payload: dict) -> str:
    path.write_bytes(b"PK\x03\x04 truncated checkpoint")
    return "not a readable checkpoint"


def wrong_num_joints(path: Path, payload: dict) -> str:
    torch.save({**payload, "model_config": {**payload["model_config"], "num_joints": 20}}, path)
    return "incompatible checkpoint (model config has 20 joints"


def wrong_format(path: Path, payload: dict) -> str:
    torch.save({**payload, "format": "some.other.format"}, path)
    return "not a graph_motion_glow_ros checkpoint"


@pytest.mark.parametrize(
    "damage", [corrupt, wrong_num_joints, wrong_format], ids=lambda f: f.__name__
)
def test_completer_refuses_a_bad_model_file_with_one_line(
    tmp_path: Path, ros_env: dict[str, str], tiny_checkpoint: Path, damage
) -> None:
    model = tmp_path / "model.pt"
    problem = damage(model, torch.load(tiny_checkpoint, weights_only=False))
    with RosTool("completer", completer_args(model), ros_env, installed=True) as tool:
        code = tool.wait(60.0)
    lines = [line for line in tool.stderr().splitlines() if line.strip()]
    assert code == 1
    assert len(lines) == 1 and "Traceback" not in lines[0], lines
    assert lines[0].startswith(f"completer: error: {model}: ") and problem in lines[0], lines


@pytest.mark.parametrize(
    "name, value",
    [
        ("future_control_spread", "[0.1, -0.1, 0.0]"),
        ("uncertainty_factors", "[1.0]"),
        ("expert_outlier_probability", "0.7"),
    ],
)
def test_completer_refuses_a_bad_completion_setting_with_one_line(
    ros_env: dict[str, str], tiny_checkpoint: Path, name: str, value: str
) -> None:
    args = completer_args(tiny_checkpoint, **{name: value})
    with RosTool("completer", args, ros_env, installed=True) as tool:
        code = tool.wait(60.0)
    lines = [line for line in tool.stderr().splitlines() if line.strip()]
    assert code == 1
    assert len(lines) == 1 and "Traceback" not in lines[0], lines
    assert lines[0].startswith(f"completer: error: parameter {name}"), lines


# ------------------------------------------------------------------------ MarkerArray input


def test_marker_array_input_is_completed_and_a_malformed_message_counted(
    ros_env: dict[str, str],
    monkeypatch: pytest.MonkeyPatch,
    tiny_checkpoint: Path,
    fixture_clips: list[Clip],
) -> None:
    """``marker_type: markerarray``: the node reads MarkerArrays from their bytes; every frame is
    completed with its own stamp and its markers passed through; bytes that cannot be decoded are
    counted as ``malformed`` and change nothing."""
    from rclpy.serialization import serialize_message
    from visualization_msgs.msg import MarkerArray

    from graph_motion_glow_ros.core.marker_mapping import MarkerMapping

    # queues deeper than the 80 frames, so that a stall on a busy machine loses none in DDS:
    # every frame reaches the node, which completes it or counts it as replaced
    args = completer_args(
        tiny_checkpoint,
        marker_type="markerarray",
        input_qos="reliable",
        input_depth=100,
        output_depth=100,
        num_futures=2,
        horizon=4,
    )
    mapping = MarkerMapping.load("joints21", Skeleton.load())
    world = to_world(fixture_clips[0])
    mask = np.ones(21, dtype=bool)
    mask[[18, 19, 20]] = False  # RA: no marker for those joints
    with (
        in_process_ros(ros_env, monkeypatch) as node,
        RosTool("completer", args, {**ros_env, **COMPLETER_ENV}, installed=True) as tool,
    ):
        collectors = {name: Collector(node, *spec) for name, spec in OUTPUTS.items()}
        markers = node.create_publisher(MarkerArray, "/markers", RELIABLE)
        wait_for(lambda: markers.get_subscription_count() > 0, 30.0, "the completer")
        sent: dict[int, np.ndarray] = {}
        for i in range(80):  # 100 Hz for 0.8 s
            stamp = node.get_clock().now().nanoseconds
            header = Header(frame_id="mocap", stamp=Time(nanoseconds=stamp).to_msg())
            joints = world[(i // 5) % len(world)]
            markers.publish(conversions.observation_to_marker_array(header, joints, mask, mapping))
            sent[stamp] = joints
            if i == 40:  # the same frame claiming 2**31 - 1 markers: malformed
                message = conversions.observation_to_marker_array(header, joints, mask, mapping)
                data = serialize_message(message)
                markers.publish(data[:4] + b"\xff\xff\xff\x7f" + data[8:])
            time.sleep(0.01)
        reports = len(collectors["diagnostics"].snapshot())
        wait_for(
            lambda: (
                sum(stamp_ns(p.header) in sent for p in collectors["pose"].snapshot()) >= 40
                and len(collectors["diagnostics"].snapshot()) >= reports + 2
            ),
            10.0,
            "completions of the MarkerArrays and diagnostics after them",
        )
        time.sleep(0.5)  # the last completions
        outputs = {name: collector.snapshot() for name, collector in collectors.items()}
        assert tool.stop() == 0, tool.stderr()
    assert_finite_outputs(outputs)
    completed = [p for p in outputs["pose"] if stamp_ns(p.header) in sent]
    last = status_values(outputs["diagnostics"][-1])
    # every frame completed, or replaced while it waited behind a stall and counted (busy machine)
    assert len(completed) + int(last["skipped_frames"]) >= 78, (len(completed), last)
    for pose in completed:
        assert np.abs(positions(pose)[mask] - sent[stamp_ns(pose.header)][mask]).max() < 1e-6
    assert int(last["malformed"]) == 1 and int(last["tick_errors"]) == 0
