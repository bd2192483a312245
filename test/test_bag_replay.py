"""Bags in: ``core.bag_source`` reads real rosbag2 files, ``replay --bag`` publishes them in time.

The input bags are written here with rosbags from a real Bandai clip (200 Hz markers interpolated
from the 20 fps clip, right arm occluded), serialized by rclpy as a driver's messages would be.
"""

from __future__ import annotations

import re
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray, Twist
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.time import Time
from ros_helpers import RELIABLE, Collector, RosTool, in_process_ros, stamp_ns, wait_for
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Header
from visualization_msgs.msg import MarkerArray

from graph_motion_glow_ros.core.bag_source import CMD_VEL, MARKERS, read_input_bag
from graph_motion_glow_ros.core.marker_mapping import DEFAULT_MAPPING, MarkerMapping
from graph_motion_glow_ros.core.masking import scenario_mask
from graph_motion_glow_ros.core.representation import Clip, to_world
from graph_motion_glow_ros.core.skeleton import Skeleton
from graph_motion_glow_ros.ros import conversions

START_NS = 1_700_000_000_000_000_000  # the recording's clock (a real epoch time)
RECEIPT_DELAY_NS = 1_000_000  # receive time = header stamp + 1 ms
COMPLETER_ENV = {"OMP_NUM_THREADS": "1"}


def last_value(diagnostics: list[DiagnosticArray], key: str) -> int:
    """The largest value of a counter ``key`` over diagnostics messages (counters only grow)."""
    return max(
        int(kv.value) for d in diagnostics for s in d.status for kv in s.values if kv.key == key
    )


def write_input_bag(
    path: Path,
    clip: Clip,
    seconds: float,
    rate: float = 200.0,
    storage: str = "mcap",
    marker_type: str = "posearray",
    markers_topic: str = "/markers",
    cmd_vel_topic: str = "/cmd_vel",
    occlusion: str = "RA",
    seed: int = 0,
) -> dict[str, np.ndarray]:
    """Write ``seconds`` of ``clip`` as ``rate`` Hz markers (+ cmd_vel per model frame) to a bag.

    Returns the ground truth (``replay --ground-truth`` keys) and ``marker_stamps_ns``.
    """
    skeleton = Skeleton.load()
    mapping = MarkerMapping.load(DEFAULT_MAPPING, skeleton)
    frames = min(clip.num_frames, int(seconds * clip.fps) + 1)
    world = to_world(clip)[:frames]
    mask = scenario_mask(occlusion, frames, clip.fps, skeleton, np.random.default_rng(seed))
    frame_stamps = START_NS + np.round(np.arange(frames) / clip.fps * 1e9).astype(np.int64)
    samples = (
        np.arange(int((frames - 1) / clip.fps * rate) + 1) * clip.fps / rate
    )  # fractional frames
    lower = np.floor(samples).astype(int)
    upper = np.minimum(lower + 1, frames - 1)
    weight = (samples - lower)[:, None, None]
    positions = world[lower] * (1 - weight) + world[upper] * weight
    nearest = np.floor(samples + 0.5).astype(int)
    stamps = START_NS + np.round(samples / clip.fps * 1e9).astype(np.int64)
    build = (
        conversions.observation_to_pose_array
        if marker_type == "posearray"
        else conversions.observation_to_marker_array
    )
    marker_msgtype = (
        "geometry_msgs/msg/PoseArray"
        if marker_type == "posearray"
        else "visualization_msgs/msg/MarkerArray"
    )
    typestore = get_typestore(Stores.ROS2_JAZZY)
    storage_plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=storage_plugin) as writer:
        markers = writer.add_connection(markers_topic, marker_msgtype, typestore=typestore)
        commands = writer.add_connection(
            cmd_vel_topic, "geometry_msgs/msg/Twist", typestore=typestore
        )
        previous = -1
        for i, stamp in enumerate(stamps):
            if nearest[i] != previous:
                twist = Twist()
                twist.linear.x, twist.linear.y, twist.angular.z = (
                    float(v) for v in clip.controls[nearest[i]]
                )
                writer.write(commands, int(stamp), serialize_message(twist))
                previous = nearest[i]
            header = Header(frame_id="world", stamp=Time(nanoseconds=int(stamp)).to_msg())
            msg = build(header, positions[i], mask[nearest[i]], mapping)
            writer.write(markers, int(stamp) + RECEIPT_DELAY_NS, serialize_message(msg))
    return {
        "joints": world,
        "masks": mask,
        "stamps_ns": frame_stamps,
        "fps": np.float64(clip.fps),
        "marker_stamps_ns": stamps,
    }


@pytest.mark.parametrize(
    ("storage", "marker_type"), [("mcap", "posearray"), ("sqlite3", "markerarray")]
)
def test_read_input_bag(
    tmp_path: Path,
    fixture_clips: list[Clip],
    storage: str,
    marker_type: str,
) -> None:
    bag = tmp_path / "in"
    written = write_input_bag(
        bag,
        fixture_clips[0],
        1.0,
        storage=storage,
        marker_type=marker_type,
        markers_topic="/mocap/markers",
        cmd_vel_topic="/robot/cmd_vel",
    )
    read = read_input_bag(
        bag, "mocap/markers", "/robot/cmd_vel"
    )  # with or without the leading slash
    assert read.topics[MARKERS].name == "/mocap/markers"
    assert read.topics[MARKERS].msgtype.endswith(
        "PoseArray" if marker_type == "posearray" else "MarkerArray"
    )
    assert read.count(MARKERS) == len(written["marker_stamps_ns"]) == 201
    assert read.count(CMD_VEL) == 21  # one per model frame
    log_times = [m.log_ns for m in read.messages]
    assert log_times == sorted(log_times)
    markers = [m for m in read.messages if m.role == MARKERS]
    assert markers[0].log_ns == START_NS + RECEIPT_DELAY_NS
    assert read.duration_s == pytest.approx(1.0 + RECEIPT_DELAY_NS / 1e9)
    assert read_input_bag(bag, "/mocap/markers", None).topics.keys() == {MARKERS}
    with pytest.raises(ValueError, match="no marker topic '/markers'"):
        read_input_bag(bag)
    with pytest.raises(ValueError, match="has type geometry_msgs/msg/Twist"):
        read_input_bag(bag, "/robot/cmd_vel")
    with pytest.raises(ValueError, match="not a readable rosbag2"):
        read_input_bag(tmp_path / "nothing")


def test_replay_bag_timing_speed_and_bytes(
    tmp_path: Path,
    ros_env: dict[str, str],
    monkeypatch,
    fixture_clips: list[Clip],
) -> None:
    """Every message arrives unchanged (header stamps of the recording), spaced by the recorded
    receive times divided by --speed; a MarkerArray bag from sqlite3 with chosen topic names."""
    bag = tmp_path / "in"
    written = write_input_bag(
        bag,
        fixture_clips[1],
        2.0,
        storage="sqlite3",
        marker_type="markerarray",
        markers_topic="/vicon/markers",
        cmd_vel_topic="/teleop/cmd_vel",
    )
    args = [
        "--bag",
        str(bag),
        "--markers-topic",
        "/vicon/markers",
        "--cmd-vel-topic",
        "/teleop/cmd_vel",
        "--speed",
        "2",
        "--wait-for-subscribers",
        "1",
    ]
    raw: list[
        tuple[float, bytes]
    ] = []  # serialized, so that the subscriber keeps up at 400 messages/s
    with in_process_ros(ros_env, monkeypatch) as node:
        node.create_subscription(
            MarkerArray,
            "/markers",
            lambda data: raw.append((time.monotonic(), data)),
            RELIABLE,
            raw=True,
        )
        commands = Collector(node, Twist, "/cmd_vel")
        with RosTool("replay", args, ros_env) as replay:
            assert replay.wait(60.0) == 0, replay.stderr()
        wait_for(lambda: len(raw) == len(written["marker_stamps_ns"]), 30.0, "every marker")
    received = [deserialize_message(data, MarkerArray) for _, data in raw]
    assert [stamp_ns(m.markers[0].header) for m in received] == written[
        "marker_stamps_ns"
    ].tolist()
    assert len(commands.snapshot()) == 41
    arrivals = [t for t, _ in raw]
    span = arrivals[-1] - arrivals[0]
    assert 0.7 < span < 3.0, f"2 s of bag at --speed 2 took {span:.2f} s"


def test_replay_bag_clock_loop_resynchronises_completer(
    tmp_path: Path,
    ros_env: dict[str, str],
    monkeypatch,
    fixture_clips: list[Clip],
    tiny_checkpoint: Path,
) -> None:
    """``replay --bag --clock --loop`` drives a ``use_sim_time`` completer on the bag's time:
    /clock jumps back at the loop, the node resynchronises (counted), and every output stamp is a
    stamp of an input frame, in every pass. At half speed, so that a loaded machine keeps up with
    the ticks (they follow the bag's clock, not the wall clock)."""
    bag = tmp_path / "in"
    written = write_input_bag(bag, fixture_clips[0], 2.0)
    input_stamps = set(written["marker_stamps_ns"].tolist())
    completer_args = [
        "--ros-args",
        "-p",
        f"model_path:={tiny_checkpoint}",
        "-p",
        "use_sim_time:=true",
        "-p",
        "input_qos:=reliable",
    ]
    replay_args = [
        "--bag",
        str(bag),
        "--clock",
        "--loop",
        "--speed",
        "0.5",
        "--duration",
        "9.0",
        "--wait-for-subscribers",
        "1",
    ]
    env = {**ros_env, **COMPLETER_ENV}
    with in_process_ros(ros_env, monkeypatch) as node:
        poses = Collector(node, PoseArray, "/completer/completed_pose")
        diagnostics = Collector(node, DiagnosticArray, "/diagnostics")
        clock = Collector(node, Clock, "/clock")
        with RosTool("completer", completer_args, env) as completer:
            wait_for(
                lambda: node.count_publishers("/completer/completed_pose") > 0,
                60.0,
                "the completer",
            )
            with RosTool("replay", replay_args, ros_env) as replay:
                assert replay.wait(120.0) == 0, replay.stderr()
            time.sleep(1.5)  # the last ticks and one more diagnostics message
            assert completer.stop() == 0, completer.stderr()
    stamps = np.array([stamp_ns(p.header) for p in poses.snapshot()], dtype=np.int64)
    clock_ns = np.array(
        [Time.from_msg(c.clock).nanoseconds for c in clock.snapshot()], dtype=np.int64
    )
    bag_end = int(written["marker_stamps_ns"][-1]) + RECEIPT_DELAY_NS
    assert clock_ns.min() >= START_NS and clock_ns.max() <= bag_end
    assert (np.diff(clock_ns) < 0).sum() == 2, "9 s of a 2 s bag at half speed: three passes"
    assert len(stamps) > 0
    foreign = sorted(set(stamps.tolist()) - input_stamps)
    assert not foreign, (
        f"output stamps that are no input frame's: {[(s - START_NS) / 1e9 for s in foreign]}"
    )
    back = np.nonzero(np.diff(stamps) < 0)[0]
    assert len(back) == 2, (
        f"output stamps should go back once per loop, not at {(stamps[back] - START_NS) / 1e9}"
    )
    passes = np.split(stamps, back + 1)
    assert all(len(one_pass) > 0 for one_pass in passes)
    # every marker frame is completed or counted as skipped (the frame lane drops a frame only
    # when a newer one is waiting, which a loaded machine makes happen)
    published = int(re.search(r"published (\d+) marker messages", replay.stderr()).group(1))
    skipped = last_value(diagnostics.snapshot(), "skipped_frames")
    assert len(stamps) + skipped >= 0.95 * published, (len(stamps), skipped, published)
    assert passes[1][0] - START_NS < 200_000_000, (
        "the second pass should start again near the bag's start"
    )
    resets = last_value(diagnostics.snapshot(), "resets")
    assert resets >= 2, f"{resets} resynchronisations in three passes"
