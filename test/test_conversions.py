"""Message conversion: marker mappings, defensive input parsing (fuzzed), output builders."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import Point, Pose, PoseArray, Twist, TwistStamped
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.time import Time
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Header
from trajectory_msgs.msg import MultiDOFJointTrajectory
from visualization_msgs.msg import Marker, MarkerArray

from graph_motion_glow_ros.core.marker_mapping import MarkerMapping
from graph_motion_glow_ros.core.skeleton import Skeleton
from graph_motion_glow_ros.ros import conversions

SKELETON = Skeleton.load()
JOINTS21 = MarkerMapping.load("joints21", SKELETON)
MARKERS39 = MarkerMapping.load("markers39_mm_yup", SKELETON)
V = SKELETON.num_joints
FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

bad_floats = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, 1e12, -1e12, float("nan"), float("inf"), 1e308]),
    st.floats(-3.0, 3.0),
)
joints = st.builds(
    lambda seed: np.random.default_rng(seed).uniform(-5.0, 5.0, (V, 3)), st.integers(0, 2**32 - 1)
)
masks = st.lists(st.booleans(), min_size=V, max_size=V).map(np.array)
mappings = st.sampled_from([JOINTS21, MARKERS39])


def header() -> Header:
    h = Header(frame_id="world")
    h.stamp.sec = 12
    return h


def pose_array(points: list[tuple[float, float, float]]) -> PoseArray:
    poses = []
    for x, y, z in points:
        pose = Pose()
        pose.position.x, pose.position.y, pose.position.z = x, y, z
        poses.append(pose)
    return PoseArray(header=header(), poses=poses)


def marker(
    marker_id: int, position: tuple[float, float, float], action: int = Marker.ADD
) -> Marker:
    m = Marker(header=header(), id=marker_id, action=action)
    m.pose.position.x, m.pose.position.y, m.pose.position.z = position
    return m


def assert_well_formed(observation: conversions.JointObservation) -> None:
    assert observation.positions.shape == (V, 3) and observation.mask.shape == (V,)
    assert np.isfinite(observation.positions[observation.mask]).all()
    assert np.isnan(observation.positions[~observation.mask]).all()
    assert (
        np.abs(observation.positions[observation.mask]).max(initial=0.0)
        <= conversions.MAX_ABS_POSITION_M
    )
    assert all(count > 0 for count in observation.problems.values())


# ------------------------------------------------------------------------ mappings


def test_bundled_mappings_cover_every_joint() -> None:
    assert JOINTS21.slot_joints == tuple(range(V)) and JOINTS21.marker_ids == tuple(range(V))
    assert JOINTS21.marker_names == SKELETON.joints
    assert MARKERS39.num_slots == 39 and set(MARKERS39.slot_joints) == set(range(V))
    assert MARKERS39.position_scale == 0.001 and MARKERS39.up_axis == "y"


def test_y_up_is_the_proper_rotation_z_x_y() -> None:
    assert np.allclose(MARKERS39.to_model_frame([1000.0, 2000.0, 3000.0]), [3.0, 1.0, 2.0])
    assert np.isclose(np.linalg.det(MARKERS39.rotation), 1.0)
    points = np.random.default_rng(0).normal(size=(7, 3))
    assert np.allclose(MARKERS39.to_model_frame(MARKERS39.to_source_frame(points)), points)


@pytest.mark.parametrize(
    ("slots", "problem"),
    [
        ([{"joint": "Tail"}], "Tail"),
        ([{"joint": "Hips", "id": 3}, {"joint": "Head", "id": 3}], "duplicate marker ids"),
        ([], "no slots"),
    ],
)
def test_invalid_mapping_names_file_and_problem(tmp_path: Path, slots: list, problem: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(__import__("yaml").safe_dump({"name": "bad", "slots": slots}))
    with pytest.raises(ValueError, match=problem) as error:
        MarkerMapping.load(path)
    assert str(path) in str(error.value)


def test_unknown_mapping_name_is_a_clear_error() -> None:
    with pytest.raises(FileNotFoundError, match="no_such_mapping"):
        MarkerMapping.load("no_such_mapping")


# ------------------------------------------------------------------ inputs: known answers


def test_markers_of_one_joint_are_averaged_and_any_one_observes_it() -> None:
    knee = SKELETON.index("LowerLeg_L")
    lateral, medial = [i for i, j in enumerate(MARKERS39.slot_joints) if j == knee]
    points = np.full((39, 3), np.nan)
    points[lateral] = (100.0, 500.0, 50.0)  # mm, Y up
    points[medial] = (0.0, 500.0, 150.0)
    observation = conversions.pose_array_to_joints(
        pose_array([tuple(p) for p in points]), MARKERS39
    )
    assert np.flatnonzero(observation.mask).tolist() == [knee]
    assert np.allclose(observation.positions[knee], [0.1, 0.05, 0.5])
    points[medial] = np.nan
    observation = conversions.pose_array_to_joints(
        pose_array([tuple(p) for p in points]), MARKERS39
    )
    assert np.allclose(observation.positions[knee], [0.05, 0.1, 0.5])
    assert not observation.problems  # all-NaN is the missing-marker convention, not a problem


def test_pose_array_bad_values_become_missing_and_are_counted() -> None:
    points = [(0.1 * i, 0.0, 1.0) for i in range(V)]
    points[1] = (float("inf"), 0.0, 0.0)
    points[2] = (float("nan"), 0.0, 1.0)  # partly NaN: corrupt, not the convention
    points[3] = (1e12, 0.0, 0.0)
    points[4] = (0.0, 0.0, 0.0)
    points[5] = (float("nan"),) * 3
    observation = conversions.pose_array_to_joints(
        pose_array(points), JOINTS21, zero_is_missing=True
    )
    assert np.flatnonzero(~observation.mask).tolist() == [1, 2, 3, 4, 5]
    assert observation.problems == {"non_finite": 2, "out_of_range": 1}
    assert np.allclose(observation.positions[6], [0.6, 0.0, 1.0])
    kept = conversions.pose_array_to_joints(pose_array(points), JOINTS21)
    assert kept.mask[4] and np.allclose(kept.positions[4], 0.0)


@pytest.mark.parametrize("length", [0, 5, V - 1, V + 3])
def test_pose_array_of_wrong_length_uses_the_common_prefix(length: int) -> None:
    observation = conversions.pose_array_to_joints(
        pose_array([(1.0, float(i), 0.5) for i in range(length)]), JOINTS21
    )
    assert observation.problems == {"wrong_length": 1}
    assert observation.mask.tolist() == [i < length for i in range(V)]
    assert np.allclose(observation.positions[: min(length, V), 1], np.arange(min(length, V)))


def test_marker_array_ids_deletes_duplicates_and_unknowns() -> None:
    msg = MarkerArray(
        markers=[
            marker(0, (1.0, 0.0, 0.0)),
            marker(1, (2.0, 0.0, 0.0)),
            marker(1, (3.0, 0.0, 0.0)),  # duplicate: the last one wins
            marker(2, (4.0, 0.0, 0.0)),
            marker(2, (0.0, 0.0, 0.0), Marker.DELETE),
            marker(99, (5.0, 0.0, 0.0)),  # unknown id
            marker(4, (float("inf"), 0.0, 0.0)),
        ]
    )
    observation = conversions.marker_array_to_joints(msg, JOINTS21)
    assert np.flatnonzero(observation.mask).tolist() == [0, 1]
    assert observation.positions[1, 0] == 3.0
    assert observation.problems == {"duplicate_id": 2, "unknown_id": 1, "non_finite": 1}
    after_clear = MarkerArray(
        markers=[
            marker(0, (1.0, 0.0, 0.0)),
            Marker(action=Marker.DELETEALL),
            marker(7, (0.5, 0.5, 0.5)),
        ]
    )
    observation = conversions.marker_array_to_joints(after_clear, JOINTS21)
    assert np.flatnonzero(observation.mask).tolist() == [7] and not observation.problems


def test_twist_to_control() -> None:
    twist = Twist()
    twist.linear.x, twist.linear.y, twist.angular.z = 1.2, -0.3, 0.7
    twist.linear.z = 9.0  # not a control
    assert np.array_equal(conversions.twist_to_control(twist), [1.2, -0.3, 0.7])
    assert np.array_equal(
        conversions.twist_to_control(TwistStamped(twist=twist)), [1.2, -0.3, 0.7]
    )
    for value in (float("nan"), float("inf"), 1e12):
        bad = Twist()
        bad.angular.z = value
        assert conversions.twist_to_control(bad) is None


# --------------------------------------------------------------------- inputs: fuzzing


@FUZZ
@given(
    points=st.lists(st.tuples(bad_floats, bad_floats, bad_floats), max_size=50),
    mapping=mappings,
    zero_is_missing=st.booleans(),
)
def test_fuzzed_pose_arrays_never_raise_and_never_leak_nan(
    points: list, mapping: MarkerMapping, zero_is_missing: bool
) -> None:
    observation = conversions.pose_array_to_joints(pose_array(points), mapping, zero_is_missing)
    assert_well_formed(observation)
    assert observation.problems["wrong_length"] == int(len(points) != mapping.num_slots)


@FUZZ
@given(
    markers=st.lists(
        st.tuples(
            st.integers(-3, 45),
            st.sampled_from([Marker.ADD, Marker.DELETE, Marker.DELETEALL]),
            st.tuples(bad_floats, bad_floats, bad_floats),
        ),
        max_size=60,
    ),
    mapping=mappings,
)
def test_fuzzed_marker_arrays_never_raise_and_never_leak_nan(
    markers: list, mapping: MarkerMapping
) -> None:
    msg = MarkerArray(markers=[marker(i, p, action) for i, action, p in markers])
    observation = conversions.marker_array_to_joints(msg, mapping)
    assert_well_formed(observation)
    _, _, serialized = conversions.serialized_marker_array_to_joints(
        serialize_message(msg), mapping, False, conversions.MAX_ABS_POSITION_M
    )  # what the node reads: the same observation without message objects
    assert np.array_equal(serialized.mask, observation.mask)
    assert np.array_equal(serialized.positions, observation.positions, equal_nan=True)
    assert serialized.problems == observation.problems
    known = [
        i for i, action, _ in markers if action != Marker.DELETEALL and i not in mapping.id_to_slot
    ]
    assert observation.problems["unknown_id"] == len(known)


@FUZZ
@given(positions=joints, mask=masks, mapping=mappings)
def test_source_messages_round_trip(
    positions: np.ndarray, mask: np.ndarray, mapping: MarkerMapping
) -> None:
    for build, parse in (
        (conversions.observation_to_pose_array, conversions.pose_array_to_joints),
        (conversions.observation_to_marker_array, conversions.marker_array_to_joints),
    ):
        observation = parse(build(header(), positions, mask, mapping), mapping)
        assert np.array_equal(observation.mask, mask) and not observation.problems
        assert np.allclose(observation.positions[mask], positions[mask], atol=1e-9)


# -------------------------------------------------------------------- output builders


@FUZZ
@given(
    values=st.lists(bad_floats, min_size=V * 3, max_size=V * 3).map(
        lambda v: np.array(v).reshape(V, 3)
    )
)
def test_completed_pose_is_never_nan(values: np.ndarray) -> None:
    msg = conversions.joints_to_pose_array(header(), values)
    assert len(msg.poses) == V
    out = np.array([(p.position.x, p.position.y, p.position.z) for p in msg.poses])
    assert np.isfinite(out).all()
    finite = np.isfinite(values)
    assert np.array_equal(out[finite], values[finite])
    assert all(p.orientation.w == 1.0 and p.orientation.x == 0.0 for p in msg.poses)


def test_completed_cloud_round_trip_and_layout() -> None:
    rng = np.random.default_rng(3)
    points = rng.normal(size=(V, 3))
    observed = rng.random(V) > 0.3
    uncertainty = np.where(observed, 0.0, rng.random(V))
    uncertainty[0] = np.nan
    msg = conversions.completed_cloud(header(), points, observed, uncertainty)
    assert (msg.height, msg.width) == (1, V) and [f.name for f in msg.fields] == [
        "x",
        "y",
        "z",
        "observed",
        "uncertainty",
    ]
    assert (
        msg.row_step == msg.point_step * V
        and len(msg.data) == msg.row_step
        and not msg.is_bigendian
    )
    cloud = conversions.cloud_to_numpy(deserialize_message(serialize_message(msg), PointCloud2))
    assert np.allclose(
        np.stack([cloud["x"][0], cloud["y"][0], cloud["z"][0]], axis=1), points, atol=1e-6
    )
    assert np.array_equal(cloud["observed"][0].astype(bool), observed)
    assert cloud["uncertainty"][0, 0] == 0.0 and np.allclose(
        cloud["uncertainty"][0, 1:], uncertainty[1:]
    )


def test_future_samples_cloud_is_organised_by_sample() -> None:
    k, h = 3, 5
    samples = np.random.default_rng(4).normal(size=(k, h, V, 3))
    msg = conversions.future_samples_cloud(header(), samples)
    assert (msg.height, msg.width) == (k, h * V)
    cloud = conversions.cloud_to_numpy(msg)
    assert np.array_equal(cloud["sample"], np.repeat(np.arange(k)[:, None], h * V, axis=1))
    column = 2 * V + 7  # step 2, joint 7
    assert np.all(cloud["step"][:, column] == 2) and np.all(cloud["joint"][:, column] == 7)
    assert np.allclose(cloud["y"][1, column], samples[1, 2, 7, 1])
    empty = conversions.future_samples_cloud(header(), np.zeros((0, h, V, 3)))
    assert (empty.height, empty.width, len(empty.data)) == (0, h * V, 0)


def test_future_mean_trajectory_times_and_positions() -> None:
    mean = np.random.default_rng(5).normal(size=(4, V, 3))
    mean[0, 0, 0] = np.nan
    msg = conversions.future_mean_trajectory(header(), mean, 20.0, SKELETON.joints)
    assert msg.joint_names == list(SKELETON.joints) and len(msg.points) == 4
    assert [(p.time_from_start.sec, p.time_from_start.nanosec) for p in msg.points] == [
        (0, 50_000_000),
        (0, 100_000_000),
        (0, 150_000_000),
        (0, 200_000_000),
    ]
    assert msg.points[3].transforms[9].translation.z == mean[3, 9, 2]
    assert msg.points[0].transforms[0].translation.x == 0.0
    assert all(t.rotation.w == 1.0 for p in msg.points for t in p.transforms)


def test_visualization_markers_colour_observed_and_filled() -> None:
    points = np.random.default_rng(6).normal(size=(V, 3))
    observed = np.arange(V) % 2 == 0
    msg = conversions.visualization_markers(
        header(), points, observed, SKELETON.bones, np.zeros((3, V, 3))
    )
    spheres, bones, *strips = msg.markers
    assert spheres.type == Marker.SPHERE_LIST and len(spheres.points) == V
    assert (
        spheres.colors[0] == conversions.OBSERVED_COLOUR
        and spheres.colors[1] == conversions.FILLED_COLOUR
    )
    assert bones.type == Marker.LINE_LIST and len(bones.points) == 2 * len(SKELETON.bones)
    assert len(strips) == V and all(
        s.type == Marker.LINE_STRIP and len(s.points) == 4 for s in strips
    )
    assert len({m.id for m in msg.markers}) == len(msg.markers)
    assert (
        len(
            conversions.visualization_markers(
                header(), points, observed, SKELETON.bones, None
            ).markers
        )
        == 2
    )


def test_diagnostics_message() -> None:
    msg = conversions.diagnostics(
        header(), "completer", 1, "markers lost", {"inference_ms": 12.34567, "resets": 2}
    )
    status = msg.status[0]
    assert (
        status.level == b"\x01" and status.name == "completer" and status.message == "markers lost"
    )
    assert {kv.key: kv.value for kv in status.values} == {"inference_ms": "12.35", "resets": "2"}


# ------------------------------------------------------------ serialized PoseArray (no objects)


def test_serialized_pose_array_is_byte_identical_to_rclpy_serialization() -> None:
    joints = np.random.default_rng(3).normal(size=(21, 3))
    joints[4] = np.nan  # written as 0, as joints_to_pose_array does
    header = Header(frame_id="mocap")
    header.stamp = Time(nanoseconds=1_234_567_890_123).to_msg()
    expected = serialize_message(conversions.joints_to_pose_array(header, joints))
    assert conversions.serialized_pose_array(1_234_567_890_123, "mocap", joints) == expected


@pytest.mark.parametrize("frame_id", ["world", "", "a_longer_frame"])
def test_serialized_completed_cloud_equals_rclpy_serialization(frame_id: str) -> None:
    rng = np.random.default_rng(4)
    for stamp_ns in (0, 5, 1_700_000_000_123_456_789):
        joints, observed = rng.normal(size=(21, 3)), rng.random(21) > 0.5
        joints[2] = np.nan
        uncertainty = rng.random(21)
        header = Header(frame_id=frame_id, stamp=Time(nanoseconds=stamp_ns).to_msg())
        expected = conversions.completed_cloud(header, joints, observed, uncertainty)
        serialized = conversions.serialized_completed_cloud(
            stamp_ns, frame_id, joints, observed, uncertainty
        )
        # the same message; bytes equal but for CDR padding, which rclpy leaves uninitialised
        assert deserialize_message(serialized, PointCloud2) == expected
        assert len(serialized) == len(serialize_message(expected))


@pytest.mark.parametrize("frame_id", ["world", "", "a_longer_frame"])
def test_serialized_future_mean_is_the_trajectory_message(frame_id: str) -> None:
    names = [f"joint_{i}" for i in range(21)]
    rng = np.random.default_rng(5)
    for stamp_ns in (0, 1_700_000_000_987_654_321):
        mean = rng.normal(size=(20, 21, 3))
        mean[3, 4] = np.nan  # written as 0, as future_mean_trajectory does
        header = Header(frame_id=frame_id, stamp=Time(nanoseconds=stamp_ns).to_msg())
        expected = conversions.future_mean_trajectory(header, mean, 20.0, names)
        serialized = conversions.serialized_future_mean(stamp_ns, frame_id, mean, 20.0, names)
        assert deserialize_message(serialized, MultiDOFJointTrajectory) == expected


@pytest.mark.parametrize("count", [21, 15, 30, 0])
def test_serialized_input_parses_like_the_message(count: int) -> None:
    rng = np.random.default_rng(count)
    slots = rng.uniform(-2, 2, (count, 3))
    slots[rng.random(count) < 0.3] = np.nan
    header = Header(frame_id="lab")
    header.stamp = Time(nanoseconds=42_000_000_007).to_msg()
    message = PoseArray(
        header=header, poses=[Pose(position=Point(x=x, y=y, z=z)) for x, y, z in slots]
    )
    data = serialize_message(message)
    stamp, frame_id, fast = conversions.serialized_pose_array_to_joints(
        data, JOINTS21, False, 100.0
    )
    slow = conversions.pose_array_to_joints(message, JOINTS21)
    assert (stamp, frame_id) == (42_000_000_007, "lab")
    assert np.array_equal(fast.mask, slow.mask) and fast.problems == slow.problems
    assert np.allclose(fast.positions[fast.mask], slow.positions[slow.mask])
    ours = deserialize_message(
        conversions.serialized_poses(42_000_000_007, "lab", slots), PoseArray
    )
    assert ours.header == message.header and len(ours.poses) == count  # (padding bytes may differ)
    points = np.array([(p.position.x, p.position.y, p.position.z) for p in ours.poses]).reshape(
        -1, 3
    )
    assert np.array_equal(points, slots, equal_nan=True)  # NaN kept: the source side's convention
    assert all(p.orientation.w == 1.0 for p in ours.poses)


def test_a_truncated_serialized_message_is_malformed_not_an_exception() -> None:
    data = conversions.serialized_pose_array(1, "x", np.zeros((21, 3)))
    stamp, _, observation = conversions.serialized_pose_array_to_joints(
        data[:40], JOINTS21, False, 1.0
    )
    assert observation.problems == {"malformed": 1} and not observation.mask.any() and stamp == 0


@pytest.mark.parametrize("marker_type", ["posearray", "markerarray"])
@pytest.mark.parametrize("name", ["joints21", "markers39_mm_yup"])
def test_serialized_source_frames_are_the_source_messages(marker_type: str, name: str) -> None:
    """replay and bench publish frames serialized without message objects (a template for
    MarkerArray): the same messages as the builders give, read back by the completer's parsers."""
    from graph_motion_glow_ros.ros.marker_template import frame_serializer

    mapping = MarkerMapping.load(name, SKELETON)
    serialize = frame_serializer(marker_type, "mocap", mapping)
    build, message_type, parse = {
        "posearray": (
            conversions.observation_to_pose_array,
            PoseArray,
            conversions.serialized_pose_array_to_joints,
        ),
        "markerarray": (
            conversions.observation_to_marker_array,
            MarkerArray,
            conversions.serialized_marker_array_to_joints,
        ),
    }[marker_type]
    rng = np.random.default_rng(6)
    for stamp_ns in (0, 7, 1_700_000_000_123_456_789):
        joints, mask = rng.normal(size=(21, 3)), rng.random(21) > 0.3
        header = Header(frame_id="mocap", stamp=Time(nanoseconds=stamp_ns).to_msg())
        expected = build(header, joints, mask, mapping)
        serialized = serialize(stamp_ns, joints, mask)
        received = deserialize_message(serialized, message_type)
        if marker_type == "posearray":  # NaN != NaN: compare the arrays
            assert received.header == expected.header
            np.testing.assert_array_equal(
                [[p.position.x, p.position.y, p.position.z] for p in received.poses],
                [[p.position.x, p.position.y, p.position.z] for p in expected.poses],
            )
        else:
            assert received == expected
        stamp, frame, observation = parse(serialized, mapping, False, 100.0)
        assert (stamp, frame) == (stamp_ns, "mocap")
        np.testing.assert_array_equal(observation.mask, mask)
        np.testing.assert_allclose(observation.positions[mask], joints[mask], atol=1e-9)
