"""``evaluate bag``: a rosbag2 written here with rosbags (Jazzy typestore) against a replay ground
truth.

The recorded completion is the ground truth interpolated at the tick stamps, with every filled
joint moved by a known offset, so the filled-joint error, calibration and footsteps have known
answers.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from graph_motion_glow_ros import evaluate
from graph_motion_glow_ros.core import bag_reading
from graph_motion_glow_ros.core.clips import convert_bvh_file
from graph_motion_glow_ros.core.dataset import save_prepared
from graph_motion_glow_ros.core.masking import joint_set_indices
from graph_motion_glow_ros.core.representation import to_world
from graph_motion_glow_ros.core.skeleton import Skeleton

BANDAI = Path(__file__).resolve().parents[2] / "shared" / "data" / "bandai-namco-locomotion"
CLIP = "dataset-2/dataset-2_walk_elderly_004.bvh"
TRAIN = (
    "dataset-1/dataset-1_walk_not-confident_001.bvh",
    "dataset-2/dataset-2_walk-turn-right_masculine_006.bvh",
    "dataset-2/dataset-2_wave-both-hands_feminine_012.bvh",
)
OFFSET_M = np.array([0.05, 0.0, 0.0])  # added to every filled joint
SIGMA_M = 0.04  # published uncertainty of filled joints: |x error| = 1.25 σ, y and z errors 0
TICK_DELAY_NS = 20_000_000  # ticks 20 ms after the model frames: 0.4 of the way to the next one
DROPPED_TICKS = (70, 71, 72)  # one gap of four periods
STAMP0_NS = 1_700_000_000_000_000_000
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
POINT_FIELDS = (("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("observed", 12, 2), ("uncertainty", 16, 7))


@pytest.fixture(scope="module")
def skeleton() -> Skeleton:
    return Skeleton.load("bandai21")


@pytest.fixture(scope="module")
def clip(skeleton: Skeleton):
    if not BANDAI.is_dir():
        pytest.skip(f"shared mocap data not found at {BANDAI}")
    return convert_bvh_file(BANDAI / CLIP, skeleton)


@pytest.fixture(scope="module")
def baseline_data(tmp_path_factory: pytest.TempPathFactory, clip, skeleton: Skeleton) -> Path:
    clips = [convert_bvh_file(BANDAI / name, skeleton) for name in TRAIN]
    path = tmp_path_factory.mktemp("data") / "train.npz"
    save_prepared(path, clips, skeleton, {"test": True}, splits=["train"] * len(clips))
    return path


def header(stamp_ns: int):
    types = TYPESTORE.types
    stamp = types["builtin_interfaces/msg/Time"](
        sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000
    )
    return types["std_msgs/msg/Header"](stamp=stamp, frame_id="world")


def pose_array(stamp_ns: int, joints: np.ndarray):
    types = TYPESTORE.types
    quaternion = types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)
    poses = [
        types["geometry_msgs/msg/Pose"](
            position=types["geometry_msgs/msg/Point"](x=x, y=y, z=z), orientation=quaternion
        )
        for x, y, z in joints.tolist()
    ]
    return types["geometry_msgs/msg/PoseArray"](header=header(stamp_ns), poses=poses)


def completed_cloud(
    stamp_ns: int, joints: np.ndarray, observed: np.ndarray, uncertainty: np.ndarray
):
    types = TYPESTORE.types
    points = np.zeros(
        len(joints),
        dtype=np.dtype(
            {
                "names": [n for n, _, _ in POINT_FIELDS],
                "formats": ["<f4", "<f4", "<f4", "u1", "<f4"],
                "offsets": [o for _, o, _ in POINT_FIELDS],
                "itemsize": 20,
            }
        ),
    )
    points["x"], points["y"], points["z"] = joints.T
    points["observed"], points["uncertainty"] = observed, uncertainty
    fields = [
        types["sensor_msgs/msg/PointField"](name=n, offset=o, datatype=d, count=1)
        for n, o, d in POINT_FIELDS
    ]
    return types["sensor_msgs/msg/PointCloud2"](
        header=header(stamp_ns),
        height=1,
        width=len(joints),
        fields=fields,
        is_bigendian=False,
        point_step=20,
        row_step=20 * len(joints),
        data=np.frombuffer(points.tobytes(), dtype=np.uint8),
        is_dense=True,
    )


def future_cloud(stamp_ns: int, samples: np.ndarray):
    """samples (K, H, V, 3) -> the node's ``~/future/samples`` layout: K rows of H * V points."""
    types = TYPESTORE.types
    count, horizon, joints, _ = samples.shape
    dtype = np.dtype(
        {
            "names": ["x", "y", "z", "sample", "step", "joint"],
            "formats": ["<f4", "<f4", "<f4", "<u2", "<u2", "<u2"],
            "offsets": [0, 4, 8, 12, 14, 16],
            "itemsize": 18,
        }
    )
    points = np.zeros((count, horizon * joints), dtype=dtype)
    flat = samples.reshape(count, horizon * joints, 3)
    points["x"], points["y"], points["z"] = flat[..., 0], flat[..., 1], flat[..., 2]
    points["sample"] = np.arange(count)[:, None]
    points["step"] = np.repeat(np.arange(horizon), joints)[None]
    points["joint"] = np.tile(np.arange(joints), horizon)[None]
    fields = [
        types["sensor_msgs/msg/PointField"](name=n, offset=o, datatype=d, count=1)
        for n, o, d in (
            ("x", 0, 7),
            ("y", 4, 7),
            ("z", 8, 7),
            ("sample", 12, 4),
            ("step", 14, 4),
            ("joint", 16, 4),
        )
    ]
    return types["sensor_msgs/msg/PointCloud2"](
        header=header(stamp_ns),
        height=count,
        width=horizon * joints,
        fields=fields,
        is_bigendian=False,
        point_step=18,
        row_step=18 * horizon * joints,
        data=np.frombuffer(points.tobytes(), dtype=np.uint8),
        is_dense=True,
    )


def write_bag(
    path: Path,
    storage: StoragePlugin,
    stamps: np.ndarray,
    joints: np.ndarray,
    observed: np.ndarray,
    uncertainty: np.ndarray,
    pose_topic: str = bag_reading.POSE_TOPIC,
    futures: dict | None = None,
) -> None:
    """A completion bag; ``futures``: {stamp: samples (K, H, V, 3)} on the future-samples topic."""
    with Writer(path, version=9, storage_plugin=storage) as writer:
        poses = writer.add_connection(pose_topic, bag_reading.POSE_TYPE, typestore=TYPESTORE)
        clouds = writer.add_connection(
            bag_reading.CLOUD_TOPIC, bag_reading.CLOUD_TYPE, typestore=TYPESTORE
        )
        future = writer.add_connection(
            bag_reading.FUTURE_TOPIC, bag_reading.CLOUD_TYPE, typestore=TYPESTORE
        )
        for stamp, pose, seen, sigma in zip(stamps.tolist(), joints, observed, uncertainty):
            receive = stamp + 3_000_000
            writer.write(
                poses,
                receive,
                TYPESTORE.serialize_cdr(pose_array(stamp, pose), bag_reading.POSE_TYPE),
            )
            message = completed_cloud(stamp, pose, seen, sigma)
            writer.write(
                clouds, receive + 1000, TYPESTORE.serialize_cdr(message, bag_reading.CLOUD_TYPE)
            )
            if futures is not None and stamp in futures:
                message = future_cloud(stamp, futures[stamp])
                writer.write(
                    future,
                    receive + 2000,
                    TYPESTORE.serialize_cdr(message, bag_reading.CLOUD_TYPE),
                )


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory, clip, skeleton: Skeleton) -> dict:
    """A replay ground truth of the clip (RA hidden in frames 20-59) and the matching
    completion."""
    folder = tmp_path_factory.mktemp("recording")
    world = to_world(clip)
    frames = len(world)
    mask = np.ones((frames, skeleton.num_joints), dtype=bool)
    mask[20:60, joint_set_indices("RA", skeleton)] = False
    frame_stamps = STAMP0_NS + np.arange(frames, dtype=np.int64) * 50_000_000
    truth_path = folder / "truth.npz"
    np.savez(
        truth_path,
        joints=world,
        masks=mask,
        stamps_ns=frame_stamps,
        passes=np.zeros(frames, dtype=np.int64),
        frames=np.arange(frames),
        controls=clip.controls,
        fps=np.float64(20.0),
    )
    ticks = np.array([k for k in range(frames - 1) if k not in DROPPED_TICKS])
    truth_at_ticks = 0.6 * world[ticks] + 0.4 * world[ticks + 1]
    observed = mask[ticks]
    completed = truth_at_ticks + np.where(observed[..., None], 0.0, OFFSET_M)
    uncertainty = np.where(observed, 0.0, SIGMA_M)
    stamps = frame_stamps[ticks] + TICK_DELAY_NS
    bags = {}
    for name, storage in (("mcap", StoragePlugin.MCAP), ("sqlite3", StoragePlugin.SQLITE3)):
        bags[name] = folder / f"bag_{name}"
        write_bag(bags[name], storage, stamps, completed, observed, uncertainty)
    return {
        "truth": truth_path,
        "bags": bags,
        "ticks": ticks,
        "observed": observed,
        "completed": completed,
        "truth_at_ticks": truth_at_ticks,
        "stamps": stamps,
    }


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_read_completion_bag(recording: dict, storage: str) -> None:
    track = bag_reading.read_completion_bag(recording["bags"][storage], 21)
    np.testing.assert_array_equal(track.stamps_ns, recording["stamps"])
    np.testing.assert_allclose(track.joints, recording["completed"])
    np.testing.assert_array_equal(track.observed, recording["observed"])
    assert track.counts["ticks"] == len(recording["ticks"]) and track.counts["malformed"] == 0
    assert track.frame_id == "world"


def test_bag_against_ground_truth_known_errors(
    tmp_path: Path, recording: dict, baseline_data: Path
) -> None:
    out, plot = tmp_path / "bag.json", tmp_path / "strip.png"
    code = evaluate.main(
        [
            "bag",
            "--bag",
            str(recording["bags"]["mcap"]),
            "--ground-truth",
            str(recording["truth"]),
            "--baseline-data",
            str(baseline_data),
            "--json",
            str(out),
            "--plot",
            str(plot),
        ]
    )
    assert code == 0
    result = json.loads(out.read_text())
    timing = result["timing"]
    assert timing["ticks"] == len(recording["ticks"]) and timing["gaps"] == 1
    assert timing["first_gaps"][0]["interval_s"] == pytest.approx(0.2) and timing[
        "rate_hz"
    ] == pytest.approx(20.0)
    assert result["observed_fraction"] == pytest.approx(recording["observed"].mean())
    comparison = result["ground_truth"]
    assert (
        comparison["joined_ticks"] == len(recording["ticks"])
        and comparison["mask_agreement"] == 1.0
    )
    model = comparison["model"]
    assert model["filled_error_cm_mean"] == pytest.approx(5.0, abs=1e-6)
    assert model["filled_error_cm_p95"] == pytest.approx(5.0, abs=1e-6)
    assert (
        model["filled_joints"] == int((~recording["observed"]).sum())
        and model["passthrough_cm_max"] < 1e-6
    )
    assert comparison["calibration"]["within_1sigma"] == pytest.approx(
        2 / 3
    )  # x outside 1 σ, y and z inside
    assert comparison["calibration"]["within_2sigma"] == pytest.approx(1.0)
    assert (
        comparison["ground_truth_bone_lengths"]["rmse_cm"]
        < 0.5 * result["bone_lengths"]["rmse_cm"]
    )
    assert result["bone_length_reference"] == "median bone lengths of the ground truth"
    # the offset arm does not move the heels: footsteps equal the ground truth's on the same stamps
    for key in ("f_est", "v_tol95", "step_duration_mean_s", "step_duration_std_s"):
        assert result["footsteps"][key] == pytest.approx(comparison["ground_truth_footsteps"][key])
    hold, linear = comparison["hold_last"], comparison["linear"]
    assert hold["filled_joints"] == linear["filled_joints"] == model["filled_joints"]
    assert linear["filled_error_cm_mean"] < hold["filled_error_cm_mean"]
    assert "train split" in result["settings"]["baselines"]
    assert plot.stat().st_size > 10_000


def test_bag_without_ground_truth(tmp_path: Path, recording: dict) -> None:
    out = tmp_path / "bag.json"
    assert (
        evaluate.main(["bag", "--bag", str(recording["bags"]["sqlite3"]), "--json", str(out)]) == 0
    )
    result = json.loads(out.read_text())
    assert "ground_truth" not in result and result["bone_length_reference"].endswith(
        "the bag's completed poses"
    )
    assert result["footsteps"]["f_est"] > 0


def test_bag_missing_topic_is_a_clear_error(
    tmp_path: Path, recording: dict, capsys: pytest.CaptureFixture
) -> None:
    bag = recording["bags"]["mcap"]
    code = evaluate.main(
        [
            "bag",
            "--bag",
            str(bag),
            "--pose-topic",
            "/elsewhere/poses",
            "--json",
            str(tmp_path / "x.json"),
        ]
    )
    assert code == 2
    message = capsys.readouterr().err
    assert (
        str(bag) in message and "/elsewhere/poses" in message and bag_reading.POSE_TOPIC in message
    )


def test_namespaced_topic_is_found_by_its_name(tmp_path: Path, recording: dict) -> None:
    bag = tmp_path / "namespaced"
    data = [recording[k][:5] for k in ("stamps", "completed", "observed")]
    write_bag(
        bag,
        StoragePlugin.MCAP,
        *data,
        np.zeros((5, 21)),
        pose_topic="/robot1/completer/completed_pose",
    )
    assert bag_reading.read_completion_bag(bag, 21).counts["ticks"] == 5


def test_join_does_not_interpolate_across_replay_passes() -> None:
    world = np.zeros((4, 1, 3))
    world[:, 0, 0] = [0.0, 1.0, 10.0, 11.0]
    truth = bag_reading.GroundTruth(
        np.array([0, 50, 100, 150]) * 1_000_000,
        world,
        np.ones((4, 1), bool),
        np.array([0, 0, 1, 1]),
        20.0,
    )
    ticks, joined, _ = bag_reading.join_ground_truth(
        truth, np.array([25, 60, 90, 125, 400]) * 1_000_000
    )
    np.testing.assert_array_equal(ticks, [0, 1, 2, 3])  # 400 ms lies outside the recording
    np.testing.assert_allclose(joined[:, 0, 0], [0.5, 1.0, 10.0, 10.5])


def test_reads_the_replay_tools_ground_truth(tmp_path: Path, clip, skeleton: Skeleton) -> None:
    replay_node = pytest.importorskip("graph_motion_glow_ros.ros.replay_node")
    replay_clip = replay_node.ReplayClip(
        clip.name, to_world(clip), clip.controls.astype(np.float64), clip.fps, skeleton
    )
    recorded = replay_node.GroundTruth()
    mask = np.ones((clip.num_frames, skeleton.num_joints), dtype=bool)
    mask[5:9, 3] = False
    for passes in range(2):  # a looped replay: two passes, stamps continue
        recorded.joints.append(replay_clip.world)
        recorded.masks.append(mask)
        recorded.frame_stamps.append(
            STAMP0_NS + (passes * clip.num_frames + np.arange(clip.num_frames)) * 50_000_000
        )
    path = tmp_path / "truth.npz"
    recorded.save(path, replay_clip, {"scenario": "test"})
    truth = bag_reading.load_ground_truth(path)
    assert truth.world.shape == (2 * clip.num_frames, 21, 3) and truth.fps == 20.0
    np.testing.assert_array_equal(truth.passes[clip.num_frames - 1 : clip.num_frames + 1], [0, 1])
    np.testing.assert_array_equal(truth.mask[clip.num_frames + 5, 3], False)


def test_bag_futures_against_ground_truth(tmp_path: Path, recording: dict, clip) -> None:
    """Futures recorded at every tick: sample 0 is the ground truth of the next second
    (interpolated as the ticks are), sample 1 the same 3 cm to the left: best-of-2 error 0, mean
    1.5 cm, APD 3
    cm."""
    world, horizon = to_world(clip), 20
    futures = {}
    for tick, stamp in zip(recording["ticks"].tolist(), recording["stamps"].tolist()):
        if 1 <= tick and tick + horizon + 2 < len(world):  # the tick before and 1 s after inside
            steps = tick + 1 + np.arange(horizon)
            exact = 0.6 * world[steps] + 0.4 * world[steps + 1]
            futures[stamp] = np.stack([exact, exact + np.array([0.0, 0.03, 0.0])])
    bag = tmp_path / "futures"
    write_bag(
        bag,
        StoragePlugin.MCAP,
        recording["stamps"],
        recording["completed"],
        recording["observed"],
        np.zeros(recording["observed"].shape),
        futures=futures,
    )
    out = tmp_path / "bag.json"
    assert (
        evaluate.main(
            [
                "bag",
                "--bag",
                str(bag),
                "--ground-truth",
                str(recording["truth"]),
                "--json",
                str(out),
            ]
        )
        == 0
    )
    scores = json.loads(out.read_text())["ground_truth"]["futures"]
    assert scores["ticks"] == len(futures)
    samples = scores["world"]["samples"]
    assert samples["ade_min_1s"] == pytest.approx(0.0, abs=1e-4) and samples[
        "fde_min_0.5s"
    ] == pytest.approx(0.0, abs=1e-4)
    assert samples["ade_mean_1s"] == pytest.approx(1.5, abs=1e-4) and samples[
        "ade_traj_1s"
    ] == pytest.approx(1.5, abs=1e-4)
    assert scores["world"]["apd_cm"] == pytest.approx(3.0, abs=1e-4)
    assert scores["root_relative"]["samples"]["ade_mean_1s"] == pytest.approx(0.0, abs=1e-4)
    assert (
        scores["world"]["zero_velocity"]["ade_1s"] > 10.0
    )  # a walk: holding the pose falls behind
    feet = scores["feet"]
    assert feet["samples"]["skating_cm_s"] == pytest.approx(
        feet["ground_truth"]["skating_cm_s"], rel=1e-3
    )
