"""``complete_bag``: offline completion of a real input bag with the node's code, read by evaluate.

The input bags are written with rosbags from a real Bandai clip
(``test_bag_replay.write_input_bag``); the model is the tiny real checkpoint of the other
end-to-end tests.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import Pose, PoseArray
from rclpy.serialization import serialize_message
from rosbags.rosbag2 import Reader
from test_bag_replay import RECEIPT_DELAY_NS, write_input_bag

from graph_motion_glow_ros import complete_bag
from graph_motion_glow_ros.core.bag_eval import evaluate_track
from graph_motion_glow_ros.core.bag_reading import load_ground_truth, read_completion_bag
from graph_motion_glow_ros.core.bag_source import decode_pose_array
from graph_motion_glow_ros.core.representation import Clip
from graph_motion_glow_ros.core.skeleton import Skeleton
from graph_motion_glow_ros.ros.bag_completion import blend_weights

REPO = Path(__file__).resolve().parents[1]
SECONDS = 3.0
TICK_NS = 50_000_000


@pytest.fixture()
def input_bag(tmp_path: Path, fixture_clips: list[Clip]) -> tuple[Path, Path, dict]:
    """3 s of a real walk as 200 Hz PoseArray markers, right arm occluded, and its ground truth."""
    bag = tmp_path / "in"
    written = write_input_bag(bag, fixture_clips[0], SECONDS, occlusion="RA")
    truth = tmp_path / "truth.npz"
    np.savez(truth, **{k: v for k, v in written.items() if k != "marker_stamps_ns"})
    return bag, truth, written


def run(bag: Path, out: Path, model: Path, *extra: str) -> dict:
    summary = out.with_suffix(".json")
    code = complete_bag.main(
        [
            "--bag",
            str(bag),
            "--out",
            str(out),
            "--model",
            str(model),
            "--quiet",
            "--json",
            str(summary),
            *extra,
        ]
    )
    assert code == 0
    return json.loads(summary.read_text())


def bag_messages(path: Path) -> list[tuple[str, int, bytes]]:
    with Reader(path) as reader:
        return [(c.topic, t, bytes(d)) for c, t, d in reader.messages()]


def test_decode_pose_array_matches_rclpy() -> None:
    rng = np.random.default_rng(3)
    for frame_id in ("", "w", "world", "mocap_frame7"):
        for count in (0, 1, 21, 39):
            msg = PoseArray()
            msg.header.frame_id = frame_id
            msg.header.stamp.sec, msg.header.stamp.nanosec = 1_700_000_000, 987_654_321
            points = rng.normal(size=(count, 3))
            for point in points:
                pose = Pose()
                pose.position.x, pose.position.y, pose.position.z = (float(v) for v in point)
                pose.orientation.w = 0.3
                msg.poses.append(pose)
            stamp, decoded_frame, positions = decode_pose_array(serialize_message(msg))
            assert (stamp, decoded_frame) == (1_700_000_000_987_654_321, frame_id)
            np.testing.assert_array_equal(positions, points.reshape(count, 3))


def test_complete_bag_is_read_like_a_live_recording(
    tmp_path: Path,
    input_bag,
    tiny_checkpoint: Path,
) -> None:
    bag, truth_path, written = input_bag
    out = tmp_path / "out"
    summary = run(bag, out, tiny_checkpoint)
    assert (
        summary["markers"] == len(written["marker_stamps_ns"])
        and summary["counters"].get("resets", 0) == 0
    )
    skeleton = Skeleton.load()
    track = read_completion_bag(out, skeleton.num_joints)
    assert track.counts["unmatched_poses"] == 0 and track.counts["malformed"] == 0
    # every input frame completed once, at its own stamp, received when its markers were
    assert summary["frames"] == summary["markers"] == len(track.stamps_ns)
    np.testing.assert_array_equal(track.stamps_ns, written["marker_stamps_ns"])
    assert np.all(track.received_ns - track.stamps_ns == RECEIPT_DELAY_NS)
    assert summary["ticks"] == pytest.approx(SECONDS * 20, abs=1)  # the model still ticks at 20 Hz
    truth = load_ground_truth(truth_path)
    result = evaluate_track(track, skeleton, truth)
    comparison = result["ground_truth"]
    assert comparison["mask_agreement"] > 0.99  # the cloud's observed flags are the occlusion
    assert set(np.nonzero(~track.observed[5:].any(axis=0))[0]) == {18, 19, 20}  # RA filled
    assert comparison["model"]["passthrough_cm_max"] < 1e-3  # observed markers unchanged (float32)
    assert np.isfinite(comparison["model"]["filled_error_cm_mean"])
    assert result["timing"]["gaps"] == 0


def test_completion_rate_tick_completes_one_frame_per_tick(
    tmp_path: Path, input_bag, tiny_checkpoint: Path
) -> None:
    bag, _, written = input_bag
    params = tmp_path / "tick.yaml"
    params.write_text("completer:\n  ros__parameters:\n    completion_rate: tick\n")
    summary = run(bag, tmp_path / "out", tiny_checkpoint, "--params-file", str(params))
    track = read_completion_bag(tmp_path / "out", 21)
    # one tick per model period on the bag's clock, each completing the newest input frame
    assert summary["frames"] == 0 and len(track.stamps_ns) == summary["ticks"]
    assert summary["ticks"] == pytest.approx(SECONDS * 20, abs=1)
    assert set(track.stamps_ns.tolist()) <= set(written["marker_stamps_ns"].tolist())
    assert np.all(np.diff(track.received_ns) == TICK_NS) and np.all(
        track.received_ns % TICK_NS == 0
    )
    assert np.all(track.received_ns - track.stamps_ns < TICK_NS)  # the newest frame before it


def test_complete_bag_is_deterministic(tmp_path: Path, input_bag, tiny_checkpoint: Path) -> None:
    bag, _, _ = input_bag
    run(bag, tmp_path / "a", tiny_checkpoint, "--seed", "5")
    run(bag, tmp_path / "b", tiny_checkpoint, "--seed", "5", "--storage", "sqlite3")
    run(bag, tmp_path / "c", tiny_checkpoint, "--seed", "6")
    a, b, c = (bag_messages(tmp_path / name) for name in "abc")
    assert [m[:2] for m in a] == [m[:2] for m in b] == [m[:2] for m in c]  # topics and times
    # (the serializer leaves its alignment padding uninitialised: compare the decoded values)
    track_a, track_b, track_c = (read_completion_bag(tmp_path / name, 21) for name in "abc")
    for field in ("stamps_ns", "joints", "observed", "uncertainty"):
        np.testing.assert_array_equal(
            getattr(track_a, field), getattr(track_b, field)
        )  # same seed
    observed = track_a.observed
    np.testing.assert_array_equal(track_a.joints[observed], track_c.joints[observed])
    assert not np.allclose(track_a.joints[~observed], track_c.joints[~observed])  # another seed


def test_two_pass_changes_only_filled_joints(
    tmp_path: Path,
    input_bag,
    tiny_checkpoint: Path,
) -> None:
    bag, _, _ = input_bag
    params = tmp_path / "tick.yaml"
    params.write_text("completer:\n  ros__parameters:\n    completion_rate: tick\n")
    run(bag, tmp_path / "one", tiny_checkpoint, "--params-file", str(params))
    summary = run(bag, tmp_path / "two", tiny_checkpoint, "--two-pass")
    assert summary["two_pass"] and summary["completion_rate"] == "tick"  # two-pass: per tick
    one, two = read_completion_bag(tmp_path / "one", 21), read_completion_bag(tmp_path / "two", 21)
    np.testing.assert_array_equal(one.stamps_ns, two.stamps_ns)
    np.testing.assert_array_equal(one.joints[one.observed], two.joints[two.observed])
    assert not np.allclose(one.joints[~one.observed], two.joints[~two.observed])


def test_blend_weights() -> None:
    observed, missing = True, False
    mask = np.array(
        [
            [observed, missing, missing],
            [missing, missing, missing],
            [missing, missing, missing],
            [observed, missing, observed],
        ]
    )
    weights = blend_weights(mask)
    # joint 0: a two-frame gap between observations at 0 and 3 -> 2/3 then 1/3 forward
    np.testing.assert_allclose(weights[:, 0], [1.0, 2 / 3, 1 / 3, 1.0])
    np.testing.assert_allclose(weights[:, 1], 0.5)  # never observed: the mean of both passes
    np.testing.assert_allclose(
        weights[:, 2], [0.0, 0.0, 0.0, 1.0]
    )  # gap at the start: backward only
    tail = blend_weights(np.array([[True], [False], [False]]))
    np.testing.assert_allclose(tail[:, 0], [1.0, 1.0, 1.0])  # gap at the end: forward only


def test_complete_bag_errors(tmp_path: Path, input_bag) -> None:
    bag, _, _ = input_bag
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"not a checkpoint")
    command = [
        sys.executable,
        "-m",
        "graph_motion_glow_ros.complete_bag",
        "--bag",
        str(bag),
        "--quiet",
    ]
    failed = subprocess.run(
        [*command, "--out", str(tmp_path / "x"), "--model", str(corrupt)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert failed.returncode == 1 and str(corrupt) in failed.stderr
    assert not (tmp_path / "x").exists()
    exists = subprocess.run(
        [*command, "--out", str(bag)], cwd=REPO, capture_output=True, text=True, timeout=120
    )
    assert exists.returncode == 1 and "already exists" in exists.stderr
