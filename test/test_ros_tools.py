"""The ROS tools with real ROS: ``replay`` and ``completer`` as processes, the completer node
in-process.

The node's plumbing is tested in-process with a fake completer injected through the
constructor (outputs on every tick carry the input stamp, no NaN out for NaN in, stamp
jumps resynchronise, overruns degrade the futures first); failing start-up is tested
with the real executable.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray, Twist
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.time import Time
from ros_helpers import (
    COMPLETER_OUTPUTS,
    RELIABLE,
    REPO,
    Collector,
    RosTool,
    in_process_ros,
    stamp_ns,
    wait_for,
)
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Header
from visualization_msgs.msg import MarkerArray

from graph_motion_glow_ros.core.clips import load_clip
from graph_motion_glow_ros.core.completer_parameters import parameter_defaults
from graph_motion_glow_ros.core.completion import TickResult
from graph_motion_glow_ros.core.marker_mapping import MarkerMapping
from graph_motion_glow_ros.core.problems import WorkProblem
from graph_motion_glow_ros.core.representation import mean_controls
from graph_motion_glow_ros.core.skeleton import Skeleton
from graph_motion_glow_ros.ros import conversions
from graph_motion_glow_ros.ros.completer_node import CompleterNode, StartupError, ThrottledLog

JOINTS21 = MarkerMapping.load()
CLIP = (
    REPO.parent
    / "shared"
    / "data"
    / "bandai-namco-locomotion"
    / "dataset-2"
    / "dataset-2_run_active_031.bvh"
)


# -------------------------------------------------------------------------- replay tool


@pytest.mark.skipif(not CLIP.is_file(), reason=f"shared mocap clip {CLIP} not found")
@pytest.mark.parametrize("marker_type", ["posearray", "markerarray"])
def test_replay_publishes_every_sample_and_matching_ground_truth(
    tmp_path: Path, ros_env: dict[str, str], monkeypatch: pytest.MonkeyPatch, marker_type: str
) -> None:
    truth_file = tmp_path / "truth.npz"
    args = [
        "--clip",
        str(CLIP),
        "--rate",
        "80",
        "--speed",
        "2",
        "--jitter-ms",
        "2",
        "--occlusion",
        "RA",
        "--marker-type",
        marker_type,
        "--ground-truth",
        str(truth_file),
        "--wait-for-subscribers",
        "1",
    ]
    if marker_type == "markerarray":  # and cmd_vel the command ahead, 0.25 s = 5 model frames
        args += ["--cmd-vel-window", "0.25", "--cmd-vel-ahead"]
    with in_process_ros(ros_env, monkeypatch) as node, RosTool("replay", args, ros_env) as tool:
        markers = Collector(
            node, PoseArray if marker_type == "posearray" else MarkerArray, "/markers"
        )
        commands = Collector(node, Twist, "/cmd_vel")
        assert tool.wait(30.0) == 0, tool.stderr()
        truth = np.load(truth_file)
        wait_for(
            lambda: len(markers.snapshot()) >= len(truth["sample_stamps_ns"]),
            5.0,
            "all marker frames",
        )
    skeleton = Skeleton.load()
    mapping = MarkerMapping.load("joints21", skeleton)
    parse = (
        conversions.pose_array_to_joints
        if marker_type == "posearray"
        else conversions.marker_array_to_joints
    )
    received = markers.snapshot()

    num_frames = len(truth["frames"])
    # 2x speed: 4 samples/frame
    expected_samples = int(np.floor((num_frames - 1) / 20.0 * 80 / 2 + 1e-9)) + 1
    assert len(received) == len(truth["sample_stamps_ns"]) == expected_samples
    header = (
        (lambda m: m.header) if marker_type == "posearray" else (lambda m: m.markers[0].header)
    )
    assert [stamp_ns(header(m)) for m in received] == truth["sample_stamps_ns"].tolist()
    assert np.allclose(np.diff(truth["sample_stamps_ns"]), 1e9 / 80, atol=1)
    # when each sample actually went out: after its stamp (timer
    published = truth["sample_published_ns"]
    # waits may end ~1 ms early)
    assert len(published) == expected_samples and (np.diff(published) >= 0).all()
    assert (published >= truth["sample_stamps_ns"] - 2_000_000).all()

    ra = list(skeleton.missing_sets["RA"])
    assert not truth["masks"][:, ra].any() and truth["masks"].sum() == num_frames * (21 - len(ra))
    on_frame = np.flatnonzero(np.isclose(truth["sample_frames"] % 1.0, 0.0))
    assert len(on_frame) == num_frames  # 0.25 frames per sample: every model frame is published
    for sample in on_frame:
        observation = parse(received[sample], mapping)
        frame = int(round(truth["sample_frames"][sample]))
        assert truth["stamps_ns"][frame] == truth["sample_stamps_ns"][sample]
        assert np.array_equal(observation.mask, truth["masks"][frame])
        assert np.allclose(
            observation.positions[observation.mask], truth["joints"][frame][truth["masks"][frame]]
        )
        assert not observation.problems
    controls = np.array([(c.linear.x, c.linear.y, c.angular.z) for c in commands.snapshot()])
    assert len(controls) == num_frames  # one cmd_vel per model frame
    assert np.allclose(controls, truth["controls"] * 2.0)  # scaled with the playback speed
    clip_controls = load_clip(CLIP).controls
    ahead = marker_type == "markerarray"
    expected = mean_controls(clip_controls, 5, ahead=True) if ahead else clip_controls
    np.testing.assert_allclose(truth["controls"], expected[:num_frames], rtol=1e-6, atol=1e-9)
    assert bool(truth["cmd_vel_ahead"]) == ahead


def test_replay_reports_a_bad_clip_cleanly(tmp_path: Path, ros_env: dict[str, str]) -> None:
    broken = tmp_path / "broken.bvh"
    broken.write_text("HIERARCHY\nROOT Hips\n{\n")
    with RosTool("replay", ["--clip", str(broken)], ros_env) as tool:
        assert tool.wait(30.0) == 1
    output = tool.stderr()
    assert str(broken) in output and "Traceback" not in output


# -------------------------------------------------------------------- completer start-up


def test_parameter_file_lists_every_declared_default() -> None:
    with open(REPO / "config" / "completer.yaml", encoding="utf-8") as handle:
        listed = yaml.safe_load(handle)["completer"]["ros__parameters"]
    assert listed == parameter_defaults()


@pytest.mark.parametrize("problem", ["missing", "corrupt"])
def test_completer_exits_with_one_line_naming_a_bad_model_file(
    tmp_path: Path, ros_env: dict[str, str], problem: str
) -> None:
    model = tmp_path / "model.pt"
    if problem == "corrupt":
        model.write_bytes(b"this is not a checkpoint")
    with RosTool("completer", ["--ros-args", "-p", f"model_path:={model}"], ros_env) as tool:
        code = tool.wait(60.0)
    lines = [line for line in tool.stderr().splitlines() if line.strip()]
    assert code != 0
    assert len(lines) == 1 and str(model) in lines[0] and "Traceback" not in lines[0], lines


# ------------------------------------------------------------- completer node, in-process


class SharedList(list):
    """A list that the futures lane's forks of a completer share instead of copying."""

    def __deepcopy__(self, memo: dict) -> "SharedList":
        return self


class FakeCompleter:
    """Stands in for StreamingCompleter: echoes the observation (NaN included) as the
    completion; its futures (the futures lane, on forks) repeat the latest tick's pose and cost
    ``seconds_per_future`` each. ``calls`` records the ticks, ``futures`` each rollout's K."""

    def __init__(
        self, seconds_per_future: float = 0.0, slow_call: int = -1, slow_s: float = 0.0
    ) -> None:
        self.skeleton = Skeleton.load()
        self.fps = 20.0
        self.model_id = "fake-model"
        self.seconds_per_future = seconds_per_future
        self.slow_call, self.slow_s = slow_call, slow_s  # one tick (by call index) that overruns
        self.calls: list[tuple[np.ndarray, np.ndarray, np.ndarray | None, int]] = SharedList()
        self.futures: list[int] = SharedList()
        self.latest = np.zeros((self.skeleton.num_joints, 3))
        self.resets = 0

    def reset(self) -> None:
        self.resets += 1

    def tick(
        self, positions: np.ndarray, mask: np.ndarray, control: np.ndarray | None, num_futures: int
    ) -> TickResult:
        self.calls.append((positions.copy(), mask.copy(), control, num_futures))
        time.sleep(self.slow_s if len(self.calls) - 1 == self.slow_call else 0)
        self.latest = positions.copy()
        return TickResult(
            completed=positions.copy(),
            observed=mask.copy(),
            uncertainty=np.where(mask, 0.0, np.nan),
            futures=self.sample_futures(num_futures) if num_futures else np.zeros((0, 4, 21, 3)),
            future_mean=np.broadcast_to(positions, (4, *positions.shape)).copy(),
            predicted_only=not mask.any(),
            inference_ms=1000.0 * self.seconds_per_future * num_futures,
            estimated_control=np.zeros(3),
        )

    def sample_futures(self, count: int) -> np.ndarray:
        self.futures.append(count)
        time.sleep(self.seconds_per_future * count)
        return np.broadcast_to(self.latest, (count, 4, *self.latest.shape)).copy()

    def complete_frames(
        self,
        positions: np.ndarray,
        masks: np.ndarray,
        controls: list[np.ndarray | None],
        since_tick: list[float] | None = None,
    ) -> list[TickResult]:
        """The frame lane's call: each frame echoed, no futures, nothing recorded as a tick."""
        return [
            TickResult(
                completed=p.copy(),
                observed=m.copy(),
                uncertainty=np.where(m, 0.0, np.nan),
                futures=np.zeros((0, 4, *p.shape)),
                future_mean=np.broadcast_to(p, (4, *p.shape)).copy(),
                predicted_only=not m.any(),
                inference_ms=0.0,
                estimated_control=np.zeros(3),
            )
            for p, m in zip(positions, masks, strict=True)
        ]


@contextlib.contextmanager
def completer_setup(
    ros_env: dict[str, str],
    monkeypatch: pytest.MonkeyPatch,
    fake: FakeCompleter,
    **parameters: object,
) -> Iterator[tuple[Node, CompleterNode]]:
    """A CompleterNode around ``fake`` and the harness node, spun together; one completion per tick
    unless ``completion_rate="input"`` is passed."""
    parameters = {"completion_rate": "tick", **parameters}
    with in_process_ros(ros_env, monkeypatch) as harness_node:
        overrides = [Parameter(name, value=value) for name, value in parameters.items()]
        completer = CompleterNode(
            fake, context=harness_node.context, parameter_overrides=overrides
        )
        harness_node.executor.add_node(completer)
        try:
            yield harness_node, completer
        finally:
            completer.close()  # its lanes finish while the context is valid


def frame(node: Node, positions: np.ndarray, stamp: int) -> PoseArray:
    header = Header(frame_id="mocap")
    header.stamp = Time(nanoseconds=stamp).to_msg()
    return conversions.observation_to_pose_array(
        header, positions, np.isfinite(positions).all(axis=1), JOINTS21
    )


def walking_pose(t: float) -> np.ndarray:
    rng = np.random.default_rng(1)
    base = rng.uniform(-0.3, 0.3, (21, 3)) + [0.0, 0.0, 1.0]
    return base + [1.2 * t, 0.0, 0.0]


def diagnostic(msg: DiagnosticArray, key: str) -> str:
    return {kv.key: kv.value for kv in msg.status[0].values}[key]


@pytest.mark.parametrize(
    ("frame_fill", "frame_lane", "threaded"),
    [("attached", "thread", True), ("attached", "callback", False), ("flow", "callback", True)],
)
def test_the_frame_lane_runs_in_the_callback_only_for_attached_frames_when_asked(
    ros_env: dict[str, str],
    monkeypatch: pytest.MonkeyPatch,
    frame_fill: str,
    frame_lane: str,
    threaded: bool,
) -> None:
    with completer_setup(
        ros_env,
        monkeypatch,
        FakeCompleter(),
        completion_rate="input",
        frame_fill=frame_fill,
        frame_lane=frame_lane,
    ) as (_, completer):
        assert (completer._frames.worker is not None) == threaded


def test_node_completes_every_input_frame_on_arrival_with_its_own_stamp(
    ros_env: dict[str, str], monkeypatch: pytest.MonkeyPatch
) -> None:
    fake = FakeCompleter()
    with completer_setup(ros_env, monkeypatch, fake, completion_rate="input") as (node, completer):
        outputs = {name: Collector(node, *spec) for name, spec in COMPLETER_OUTPUTS.items()}
        markers = node.create_publisher(PoseArray, "/markers", RELIABLE)
        wait_for(
            lambda: markers.get_subscription_count() > 0, 10.0, "the completer's subscription"
        )
        published, started = [], time.monotonic()
        for i in range(100):  # 1 s at 100 Hz, right arm missing
            positions = walking_pose(i / 100)
            positions[list(fake.skeleton.missing_sets["RA"])] = np.nan
            stamp = node.get_clock().now().nanoseconds
            markers.publish(frame(node, positions, stamp))
            published.append(stamp)
            time.sleep(0.01)
        wait_for(lambda: len(outputs["diagnostics"].snapshot()) > 1, 3.0, "diagnostics")
        time.sleep(0.2)
        # the futures before the tick count: a tick's futures follow its call, so none is counted
        # whose tick is not (the node keeps ticking until it stops)
        tick_stamps = [stamp_ns(m.header) for m in outputs["samples"].snapshot()]
        ticks, elapsed = len(fake.calls), time.monotonic() - started
    poses = outputs["pose"].snapshot()
    stamps = [stamp_ns(p.header) for p in poses]
    skipped = int(diagnostic(outputs["diagnostics"].snapshot()[-1], "skipped_frames"))
    # the frames' own stamps only
    frames = [stamp for stamp in stamps if stamp in set(published)]  # the frames' own stamps
    predictions = [stamp for stamp in stamps if stamp not in set(published)]
    assert stamps == sorted(stamps) and all(stamp > published[0] for stamp in predictions)
    assert len(predictions) <= ticks  # a tick with no frame since the previous one: a prediction
    assert len(frames) + skipped == len(published) and len(frames) >= 0.9 * len(published)
    # every completed pose has its cloud with the same stamp; only the pose published last may have
    # lost its cloud to the node's stop, which can land between the two publications
    cloud_stamps = [stamp_ns(c.header) for c in outputs["cloud"].snapshot()]
    assert cloud_stamps == stamps[: len(cloud_stamps)] and len(cloud_stamps) >= len(stamps) - 1
    assert 0.5 * 20 * elapsed <= ticks <= 1.2 * 20 * elapsed + 2  # the completer: model rate
    assert 0.5 * ticks <= len(tick_stamps) <= ticks  # futures per tick
    for pose in poses:
        assert np.isfinite([(q.position.x, q.position.y, q.position.z) for q in pose.poses]).all()
    windows = outputs["diagnostics"].snapshot()
    completed = max(float(diagnostic(m, "completion_rate_hz")) for m in windows)
    assert completed >= 0.8 * max(float(diagnostic(m, "input_rate_hz")) for m in windows) > 0


def test_node_outputs_every_tick_with_the_input_stamp_and_never_nan(
    ros_env: dict[str, str], monkeypatch: pytest.MonkeyPatch
) -> None:
    fake = FakeCompleter()
    # no futures halved for a late completion on a busy machine: the layout of all 8 is checked
    with completer_setup(ros_env, monkeypatch, fake, completion_budget_ms=10_000.0) as (
        node,
        completer,
    ):
        outputs = {name: Collector(node, *spec) for name, spec in COMPLETER_OUTPUTS.items()}
        markers = node.create_publisher(PoseArray, "/markers", RELIABLE)
        wait_for(
            lambda: markers.get_subscription_count() > 0, 10.0, "the completer's subscription"
        )
        occluded = list(fake.skeleton.missing_sets["RA"])
        published = []
        for i in range(100):  # 1 s at 100 Hz, right arm missing (NaN)
            positions = walking_pose(i / 100)
            positions[occluded] = np.nan
            # a source whose clock agrees with the node's
            stamp = node.get_clock().now().nanoseconds
            markers.publish(frame(node, positions, stamp))
            published.append(stamp)
            time.sleep(0.01)
        wait_for(lambda: len(outputs["diagnostics"].snapshot()) > 0, 3.0, "diagnostics")
        time.sleep(0.2)
        ticks = len(fake.calls)
    poses = outputs["pose"].snapshot()
    assert ticks >= 10 and abs(len(poses) - ticks) <= 1  # one completed pose per tick
    # on a busy machine a tick's futures can be shed (counted as degraded): its futures are not
    # published once a later tick's are out (docs/ros.md, Stamps)
    shed = int(diagnostic(outputs["diagnostics"].snapshot()[-1], "degraded_ticks"))
    for name in ("cloud", "samples", "mean", "vis"):
        # the futures lane runs behind the ticks: when the node stops, the latest two ticks'
        # futures can still be in flight on a slow machine
        allowed = 1 if name == "cloud" else 2 + shed
        assert len(outputs[name].snapshot()) >= len(poses) - allowed, name
    stamps = [stamp_ns(p.header) for p in poses]
    during = [s for s in stamps if s <= published[-1]]
    on_input = [s for s in during if s in set(published)]  # the newest input frame's stamp
    # the others: no new frame since the tick before
    assert len(on_input) >= max(15, 0.8 * len(during))
    # after the input stopped: extrapolated, increasing
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    for name in ("cloud", "samples", "mean", "vis"):
        first = outputs[name].snapshot()[0]
        header = first.markers[0].header if name == "vis" else first.header
        assert stamp_ns(header) == stamps[0] and header.frame_id == "mocap"
    # the fake echoes NaN for the occluded arm: the node must publish finite values only
    for pose in poses:
        assert len(pose.poses) == 21
        assert np.isfinite([(q.position.x, q.position.y, q.position.z) for q in pose.poses]).all()
    cloud = conversions.cloud_to_numpy(outputs["cloud"].snapshot()[5])
    assert np.isfinite(cloud[["x", "y", "z", "uncertainty"]].tolist()).all()
    assert cloud["observed"][0, occluded].sum() == 0 and cloud["observed"][0].sum() == 21 - len(
        occluded
    )
    samples = conversions.cloud_to_numpy(outputs["samples"].snapshot()[5])
    assert samples.shape == (8, 4 * 21) and np.isfinite(samples[["x", "y", "z"]].tolist()).all()
    mean = outputs["mean"].snapshot()[5]
    assert [p.time_from_start.nanosec for p in mean.points] == [
        50_000_000,
        100_000_000,
        150_000_000,
        200_000_000,
    ]
    last = outputs["diagnostics"].snapshot()[-1]
    assert diagnostic(last, "model_id") == "fake-model"
    assert int(diagnostic(last, "non_finite_output")) > 0  # replaced, and counted
    # ~100 Hz, less on a busy machine
    sent_rate = len(published) / ((published[-1] - published[0]) / 1e9)
    reported = [float(diagnostic(m, "input_rate_hz")) for m in outputs["diagnostics"].snapshot()]
    # the best 1 s window holds
    assert 0.4 * sent_rate < max(reported) < 1.5 * sent_rate, (sent_rate, reported)
    # at least half of the ~1 s of publishing


def test_node_resynchronises_when_stamps_jump_back(
    ros_env: dict[str, str], monkeypatch: pytest.MonkeyPatch
) -> None:
    fake = FakeCompleter()
    with completer_setup(ros_env, monkeypatch, fake) as (node, completer):
        diagnostics = Collector(node, DiagnosticArray, "/diagnostics")
        markers = node.create_publisher(PoseArray, "/markers", RELIABLE)
        wait_for(
            lambda: markers.get_subscription_count() > 0, 10.0, "the completer's subscription"
        )
        start = node.get_clock().now().nanoseconds
        for i in range(40):  # 0.4 s, then the "bag" loops back 30 s, then a slightly late frame
            stamp = start + i * 10_000_000 - (30_000_000_000 if i >= 20 else 0)
            markers.publish(frame(node, walking_pose(i / 100), stamp))
            time.sleep(0.01)
        markers.publish(frame(node, walking_pose(0.0), start - 30_000_000_000 + 380_000_000))
        time.sleep(0.1)
        count = len(diagnostics.snapshot())
        wait_for(lambda: len(diagnostics.snapshot()) > count, 3.0, "diagnostics")
    assert fake.resets == 1
    last = diagnostics.snapshot()[-1]
    assert int(diagnostic(last, "resets")) == 1 and int(diagnostic(last, "out_of_order")) == 1


def markers_publisher(node: Node, output: Publisher, subscriber: str) -> Publisher:
    """A ``/markers`` publisher of ``node``, once the completer subscribes to it and ``subscriber``
    to the completer's ``output`` publisher."""
    markers = node.create_publisher(PoseArray, "/markers", RELIABLE)
    wait_for(
        lambda: markers.get_subscription_count() > 0 and output.get_subscription_count() > 0,
        10.0,
        f"the completer's subscription and {subscriber}",
    )
    return markers


def play_watching_futures(node: Node, completer: CompleterNode, frames: int) -> Collector:
    """``frames`` marker frames at 100 Hz to ``completer`` while a subscriber (returned) takes its
    futures (they are sampled for subscribers only)."""
    samples = Collector(node, *COMPLETER_OUTPUTS["samples"])
    markers = markers_publisher(node, completer._samples_pub, "the futures subscriber")
    start = node.get_clock().now().nanoseconds
    for i in range(frames):
        markers.publish(frame(node, walking_pose(i / 100), start + i * 10_000_000))
        time.sleep(0.01)
    return samples


def test_node_degrades_futures_before_skipping_ticks(
    ros_env: dict[str, str], monkeypatch: pytest.MonkeyPatch
) -> None:
    fake = FakeCompleter(seconds_per_future=0.008)  # 8 futures: 64 ms > 0.8 x 50 ms
    with completer_setup(ros_env, monkeypatch, fake, min_futures=1) as (node, completer):
        play_watching_futures(node, completer, 80)
    futures = list(fake.futures)  # K of each rollout of the futures lane
    assert futures[0] == 8 and min(futures) < 8
    assert max(futures[-5:]) <= 5  # settled where a tick fits the budget (5 x 8 ms = 40 ms)
    assert completer.session.counters["degraded_ticks"] >= 1


def test_futures_slower_than_the_ticks_are_shed_and_no_tick_is_skipped(
    ros_env: dict[str, str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Rollouts of 96 ms (K held at 8, 12 ms each) against a 50 ms period: the futures lane
    publishes what it can and sheds the rest; the ticks keep the model rate, none skipped."""
    fake = FakeCompleter(seconds_per_future=0.012)
    with completer_setup(ros_env, monkeypatch, fake, min_futures=8) as (node, completer):
        samples = play_watching_futures(node, completer, 100)  # 1 s
        time.sleep(0.3)
        counters = dict(completer.session.counters)
    ticks, rollouts = len(fake.calls), len(fake.futures)
    assert ticks >= 15 and counters.get("skipped_ticks", 0) == 0
    assert set(fake.futures) == {8} and 3 <= rollouts <= 0.6 * ticks + 2  # about one in two
    assert counters["degraded_ticks"] >= ticks - rollouts - 2  # the others were shed
    assert len(samples.snapshot()) >= rollouts - 1


@pytest.mark.parametrize("tick_queue", [0, 1])
def test_a_tick_that_overruns_delays_the_next_instead_of_skipping_it(
    tick_queue: int, ros_env: dict[str, str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """One tick of 70 ms (period 50 ms): with ``tick_queue: 1`` the tick that fires meanwhile waits
    and runs late with its own stamp; with 0 it is skipped and counted."""
    fake = FakeCompleter(slow_call=5, slow_s=0.07)
    with completer_setup(ros_env, monkeypatch, fake, tick_queue=tick_queue) as (node, completer):
        poses = Collector(node, *COMPLETER_OUTPUTS["pose"])
        markers = markers_publisher(node, completer._pose_pub, "the pose subscriber")
        published = []
        for i in range(100):  # 1 s at 100 Hz
            stamp = node.get_clock().now().nanoseconds
            markers.publish(frame(node, walking_pose(i / 100), stamp))
            published.append(stamp)
            time.sleep(0.01)
        time.sleep(0.2)
        skipped = completer.session.counters["skipped_ticks"]
    assert len(fake.calls) > fake.slow_call + 3
    if tick_queue == 0:
        assert skipped >= 1
    else:
        assert skipped == 0
        stamps = [stamp_ns(p.header) for p in poses.snapshot()]
        assert all(b > a for a, b in zip(stamps, stamps[1:]))
        # the tick that waited completes the frame of its own time
        late = stamps[fake.slow_call + 1]
        assert late in set(published) and late > stamps[fake.slow_call]


def test_node_samples_futures_only_while_someone_subscribes_to_them(
    ros_env: dict[str, str], monkeypatch: pytest.MonkeyPatch
) -> None:
    fake = FakeCompleter()
    with completer_setup(ros_env, monkeypatch, fake) as (node, completer):
        poses = Collector(node, *COMPLETER_OUTPUTS["pose"])
        markers = node.create_publisher(PoseArray, "/markers", RELIABLE)
        wait_for(
            lambda: markers.get_subscription_count() > 0, 10.0, "the completer's subscription"
        )
        start = node.get_clock().now().nanoseconds

        def play(first: int, count: int) -> list[int]:
            """K of every rollout of the futures lane while ``count`` frames are played."""
            ticks, rollouts = len(fake.calls), len(fake.futures)
            for i in range(first, first + count):
                markers.publish(frame(node, walking_pose(i / 100), start + i * 10_000_000))
                time.sleep(0.01)
            assert len(fake.calls) - ticks >= 4  # the ticks ran either way
            return fake.futures[rollouts:]

        alone = play(0, 40)
        mean = Collector(node, *COMPLETER_OUTPUTS["mean"])
        wait_for(
            lambda: completer._mean_pub.get_subscription_count() > 0,
            10.0,
            "the future mean subscriber",
        )
        watched = play(40, 40)
    assert alone == [] and len(poses.snapshot()) >= 4  # completion only: no rollout
    # (a slow tick
    assert len(watched) >= 4 and min(watched[1:]) > 0 and max(watched) == 8 and mean.snapshot()
    # on a busy machine may halve them for a while)


def test_node_passes_fresh_cmd_vel_and_ignores_stale_or_invalid(
    ros_env: dict[str, str], monkeypatch: pytest.MonkeyPatch
) -> None:
    fake = FakeCompleter()
    with completer_setup(ros_env, monkeypatch, fake, cmd_vel_timeout_s=0.2) as (node, completer):
        markers = node.create_publisher(PoseArray, "/markers", RELIABLE)
        commands = node.create_publisher(Twist, "/cmd_vel", RELIABLE)
        wait_for(
            lambda: commands.get_subscription_count() > 0, 10.0, "the completer's subscriptions"
        )
        command = Twist()
        command.linear.x, command.angular.z = 1.5, 0.25
        bad = Twist()
        bad.linear.y = float("nan")
        start = node.get_clock().now().nanoseconds
        for i in range(60):
            if i < 20:
                commands.publish(command)
            elif i == 20:
                commands.publish(bad)
            markers.publish(frame(node, walking_pose(i / 100), start + i * 10_000_000))
            time.sleep(0.01)
    controls = [call[2] for call in fake.calls]
    assert any(c is not None and np.allclose(c, [1.5, 0.0, 0.25]) for c in controls[:3])
    assert controls[-1] is None  # stale after the timeout; the NaN command was never used
    assert completer.session.counters["cmd_vel_invalid"] == 1


def test_node_rejects_a_bad_parameter(
    ros_env: dict[str, str], monkeypatch: pytest.MonkeyPatch
) -> None:
    with in_process_ros(ros_env, monkeypatch) as node:
        with pytest.raises(StartupError, match="marker_type"):
            CompleterNode(
                FakeCompleter(),
                context=node.context,
                parameter_overrides=[Parameter("marker_type", value="pointcloud")],
            )
        with pytest.raises(StartupError, match="nonexistent"):
            CompleterNode(
                FakeCompleter(),
                context=node.context,
                parameter_overrides=[Parameter("marker_mapping", value="nonexistent")],
            )
        with pytest.raises(StartupError, match="stalenes_s"):  # a typo in a parameter file
            CompleterNode(
                FakeCompleter(),
                context=node.context,
                parameter_overrides=[Parameter("stalenes_s", value=0.1)],
            )


def test_node_ticks_on_sim_time(ros_env: dict[str, str], monkeypatch: pytest.MonkeyPatch) -> None:
    fake = FakeCompleter()
    with completer_setup(ros_env, monkeypatch, fake, use_sim_time=True) as (node, completer):
        poses = Collector(node, PoseArray, "/completer/completed_pose")
        clock = node.create_publisher(Clock, "/clock", RELIABLE)
        markers = node.create_publisher(PoseArray, "/markers", RELIABLE)
        wait_for(
            lambda: clock.get_subscription_count() > 0 and markers.get_subscription_count() > 0,
            10.0,
            "the completer's subscriptions",
        )
        sim_start = 1_000 * 1_000_000_000  # the bag's time, far from the wall clock
        published = []

        def play(steps: int) -> None:
            for i in range(steps):  # sim time at the wall rate
                now = Time(nanoseconds=sim_start + i * 10_000_000)
                clock.publish(Clock(clock=now.to_msg()))
                markers.publish(frame(node, walking_pose(i / 100), now.nanoseconds))
                published.append(now.nanoseconds)
                time.sleep(0.01)

        play(100)
        time.sleep(0.1)
        ticks_while_running = len(fake.calls)
        time.sleep(0.5)  # sim time paused: no ticks
        ticks_after_pause = len(fake.calls)
        resets_before_loop = completer.session.counters["resets"]
        play(30)  # the bag loops: /clock and the stamps start over
        time.sleep(0.1)
    stamps = [stamp_ns(p.header) for p in poses.snapshot()]
    assert 12 <= ticks_while_running <= 22  # 20 Hz of sim time
    assert ticks_after_pause == ticks_while_running
    assert stamps and set(stamps) <= set(published)
    assert (
        resets_before_loop == 0 and completer.session.counters["resets"] == 1 and fake.resets == 1
    )
    assert len(fake.calls) > ticks_after_pause and stamps[-1] < sim_start + 300_000_000


def test_the_throttled_log_says_nothing_once_the_context_is_shut_down() -> None:
    """A tick cut off by Ctrl-C fails to publish; that is the shutdown's, not an error to log."""

    class Recording:
        def __init__(self) -> None:
            self.lines: list[str] = []

        def error(self, message: str) -> None:
            self.lines.append(message)

        warning = error

    context_ok = [True]
    logger = Recording()
    log = ThrottledLog(logger, period_s=0.0, active=lambda: context_ok[0])
    log(WorkProblem.TICK_ERRORS, "tick failed: before")
    context_ok[0] = False
    log(WorkProblem.TICK_ERRORS, "tick failed: RCLError: publisher's context is invalid")
    log(WorkProblem.DEGRADED_TICKS, "degraded")
    assert logger.lines == ["tick failed: before"]


def test_the_throttled_log_warns_and_errs_through_rclpy_in_any_order() -> None:
    """rclpy refuses a call site whose severity changes; a failed tick after a warning (or the
    other way round) must still be logged, not raise inside the node's callback."""
    import rclpy.logging

    log = ThrottledLog(rclpy.logging.get_logger("throttled_log_test"), period_s=0.0)
    for kind in (WorkProblem.DEGRADED_TICKS, WorkProblem.TICK_ERRORS, WorkProblem.DEGRADED_TICKS):
        log(kind, f"{kind}: a message")
