"""Message <-> numpy conversion for the ROS layer (pure functions, no node).

Inputs are parsed defensively: bad data (non-finite or absurd coordinates, wrong
array length, unknown or duplicate ids) never raises; it becomes *missing* and is
counted in ``JointObservation.problems`` (``core.problems.InputProblem``).  Output
builders never emit NaN.

Conventions: joints ``(V, 3)`` in model order, metres, REP 103 (x forward, y left,
z up); masks ``(V,)`` bool, True = observed.  Marker slots become joints through a
``core.marker_mapping.MarkerMapping``.
"""

from __future__ import annotations

import functools
import struct
from collections import Counter
from collections.abc import Mapping, Sequence

import numpy as np
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, Pose, PoseArray, Transform, Twist, TwistStamped
from rclpy.serialization import serialize_message
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import ColorRGBA, Header
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

from graph_motion_glow_ros.core.bag_source import decode_pose_array
from graph_motion_glow_ros.core.cdr_markers import decode_marker_array
from graph_motion_glow_ros.core.live_session import finite
from graph_motion_glow_ros.core.marker_mapping import (
    MAX_ABS_POSITION_M,
    JointObservation,
    MarkerMapping,
)
from graph_motion_glow_ros.core.problems import InputProblem

MAX_ABS_CONTROL = 50.0  # m/s or rad/s beyond which a velocity command is corrupt

# ----------------------------------------------------------------------------- inputs


def pose_array_to_joints(
    msg: PoseArray,
    mapping: MarkerMapping,
    zero_is_missing: bool = False,
    max_abs_m: float = MAX_ABS_POSITION_M,
) -> JointObservation:
    """PoseArray with one pose per slot -> joints.

    A pose whose position is all NaN is missing (the input convention, not a
    problem); other non-finite or absurd positions are missing and counted.  A
    wrong array length is counted and the common prefix is used (surplus poses
    ignored, absent slots missing).
    """
    points = np.array([(p.position.x, p.position.y, p.position.z) for p in msg.poses], dtype=float)
    return points_to_joints(points.reshape(-1, 3), mapping, zero_is_missing, max_abs_m)


def points_to_joints(
    points: np.ndarray, mapping: MarkerMapping, zero_is_missing: bool, max_abs_m: float
) -> JointObservation:
    """points (N, 3), one per slot in source units -> joints; a wrong N is counted and the common
    prefix used (surplus points ignored, absent slots missing)."""
    problems: Counter = Counter()
    count = min(len(points), mapping.num_slots)
    if len(points) != mapping.num_slots:
        problems[InputProblem.WRONG_LENGTH] += 1
    raw = np.full((mapping.num_slots, 3), np.nan)
    raw[:count] = points[:count]
    return mapping.observe(raw, zero_is_missing, max_abs_m, problems)


def serialized_pose_array_to_joints(
    data: bytes, mapping: MarkerMapping, zero_is_missing: bool, max_abs_m: float
) -> tuple[int, str, JointObservation]:
    """(stamp ns, frame_id, joints) of a CDR-serialized PoseArray, read as numpy views (no Python
    object per pose); a message that cannot be decoded is one ``malformed`` problem, all missing.
    """
    try:
        stamp_ns, frame_id, points = decode_pose_array(data)
    except (ValueError, IndexError, struct.error):
        observation = points_to_joints(np.zeros((0, 3)), mapping, zero_is_missing, max_abs_m)
        observation.problems = Counter({InputProblem.MALFORMED: 1})
        return 0, "", observation
    return stamp_ns, frame_id, points_to_joints(points, mapping, zero_is_missing, max_abs_m)


def marker_array_to_joints(
    msg: MarkerArray,
    mapping: MarkerMapping,
    zero_is_missing: bool = False,
    max_abs_m: float = MAX_ABS_POSITION_M,
) -> JointObservation:
    """MarkerArray (marker id -> slot, ``pose.position``) -> joints (:func:`markers_to_joints`)."""
    markers = msg.markers
    return markers_to_joints(
        [m.id for m in markers],
        [m.action for m in markers],
        [(m.pose.position.x, m.pose.position.y, m.pose.position.z) for m in markers],
        mapping,
        zero_is_missing,
        max_abs_m,
    )


def markers_to_joints(
    ids: Sequence[int],
    actions: Sequence[int],
    positions: Sequence[Sequence[float]] | np.ndarray,
    mapping: MarkerMapping,
    zero_is_missing: bool = False,
    max_abs_m: float = MAX_ABS_POSITION_M,
) -> JointObservation:
    """Markers in message order (id, action, position each) -> joints.

    DELETE marks its slot missing, DELETEALL all slots seen so far; unknown ids are
    counted and ignored; a repeated id is counted and the last one wins.
    Slots absent from the message are missing.
    """
    problems: Counter = Counter()
    raw = np.full((mapping.num_slots, 3), np.nan)
    seen: set[int] = set()
    for marker_id, action, position in zip(ids, actions, positions, strict=True):
        if action == Marker.DELETEALL:
            raw[:] = np.nan
            seen.clear()
            continue
        slot = mapping.id_to_slot.get(int(marker_id))
        if slot is None:
            problems[InputProblem.UNKNOWN_ID] += 1
            continue
        if slot in seen:
            problems[InputProblem.DUPLICATE_ID] += 1
        seen.add(slot)
        raw[slot] = np.nan if action == Marker.DELETE else position
    return mapping.observe(raw, zero_is_missing, max_abs_m, problems)


def serialized_marker_array_to_joints(
    data: bytes, mapping: MarkerMapping, zero_is_missing: bool, max_abs_m: float
) -> tuple[int, str, JointObservation]:
    """(stamp ns, frame_id, joints) of a CDR-serialized MarkerArray, read without message objects
    (``core.cdr_markers``); a message that cannot be decoded is one ``malformed`` problem."""
    try:
        markers = decode_marker_array(data)
    except (ValueError, IndexError, struct.error):
        observation = markers_to_joints([], [], [], mapping, zero_is_missing, max_abs_m)
        observation.problems = Counter({InputProblem.MALFORMED: 1})
        return 0, "", observation
    observation = markers_to_joints(
        markers.ids.tolist(),
        markers.actions.tolist(),
        markers.positions,
        mapping,
        zero_is_missing,
        max_abs_m,
    )
    return markers.stamp_ns, markers.frame_id, observation


def twist_to_control(
    msg: Twist | TwistStamped, max_abs: float = MAX_ABS_CONTROL
) -> np.ndarray | None:
    """(forward m/s, left m/s, yaw rate rad/s) = (linear.x, linear.y, angular.z), or
    None when any of them is non-finite or beyond ``max_abs``."""
    twist = msg.twist if isinstance(msg, TwistStamped) else msg
    control = np.array([twist.linear.x, twist.linear.y, twist.angular.z])
    if not np.isfinite(control).all() or np.abs(control).max() > max_abs:
        return None
    return control


# ---------------------------------------------------------------- input builders


def observation_to_pose_array(
    header: Header, joints: np.ndarray, mask: np.ndarray, mapping: MarkerMapping
) -> PoseArray:
    """Source-side PoseArray (replay, tests): one pose per slot in source units,
    NaN position for slots of unobserved joints.  joints (V, 3), mask (V,)."""
    slots = mapping.joints_to_slots(joints)
    slots[~np.asarray(mask)[np.asarray(mapping.slot_joints)]] = np.nan
    return PoseArray(header=header, poses=_poses(slots))


def observation_to_marker_array(
    header: Header, joints: np.ndarray, mask: np.ndarray, mapping: MarkerMapping
) -> MarkerArray:
    """Source-side MarkerArray: one SPHERE per slot (id from the mapping), DELETE for
    slots of unobserved joints.  joints (V, 3), mask (V,)."""
    poses = _poses(mapping.joints_to_slots(joints))
    observed = np.asarray(mask)[np.asarray(mapping.slot_joints)]
    markers = []
    for slot, (marker_id, name) in enumerate(zip(mapping.marker_ids, mapping.marker_names)):
        marker = Marker(header=header, ns=name, id=marker_id, type=Marker.SPHERE)
        if observed[slot]:
            marker.action = Marker.ADD
            marker.pose = poses[slot]
            marker.scale.x = marker.scale.y = marker.scale.z = 0.02 / mapping.position_scale
            marker.color = ColorRGBA(r=1.0, g=1.0, b=1.0, a=1.0)
        else:
            marker.action = Marker.DELETE
        markers.append(marker)
    return MarkerArray(markers=markers)


# --------------------------------------------------------------- output builders


def _points(positions: np.ndarray) -> list[Point]:
    """(N, 3) -> N Points."""
    return [
        Point(x=x, y=y, z=z)
        for x, y, z in np.asarray(positions, dtype=np.float64).reshape(-1, 3).tolist()
    ]


def _poses(positions: np.ndarray) -> list[Pose]:
    """(N, 3) -> N Poses with identity orientation."""
    return [Pose(position=point) for point in _points(positions)]


def joints_to_pose_array(header: Header, joints: np.ndarray) -> PoseArray:
    """joints (V, 3) -> PoseArray of V poses, identity orientation; non-finite -> 0."""
    return PoseArray(header=header, poses=_poses(finite(joints)))


_IDENTITY_POSE = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])


def serialized_pose_array(stamp_ns: int, frame_id: str, joints: np.ndarray) -> bytes:
    """joints (V, 3) -> a CDR-serialized PoseArray of V poses, identity orientation, non-finite ->
    0: what ``joints_to_pose_array`` gives, without a Python object per pose."""
    return serialized_poses(stamp_ns, frame_id, finite(joints))


def serialized_observation_poses(
    stamp_ns: int, frame_id: str, joints: np.ndarray, mask: np.ndarray, mapping: MarkerMapping
) -> bytes:
    """:func:`observation_to_pose_array` serialized without message objects (replay, bench)."""
    slots = mapping.joints_to_slots(joints)
    slots[~np.asarray(mask)[np.asarray(mapping.slot_joints)]] = np.nan
    return serialized_poses(stamp_ns, frame_id, slots)


def serialized_poses(stamp_ns: int, frame_id: str, points: np.ndarray) -> bytes:
    """points (N, 3) as they are (NaN too) -> a CDR-serialized PoseArray (little endian), identity
    orientation. Layout as in ``core.bag_source.decode_pose_array``."""
    name = frame_id.encode("utf-8") + b"\0"
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    header = struct.pack("<iII", sec, nanosec, len(name)) + name
    header += b"\0" * (-len(header) % 4)
    header += struct.pack("<I", len(points))
    header += b"\0" * (-len(header) % 8)
    poses = np.tile(_IDENTITY_POSE, (len(points), 1))
    poses[:, :3] = points
    return b"\x00\x01\x00\x00" + header + poses.astype("<f8").tobytes()


_POINT_FIELD_TYPES = {
    np.dtype(np.int8): PointField.INT8,
    np.dtype(np.uint8): PointField.UINT8,
    np.dtype(np.int16): PointField.INT16,
    np.dtype(np.uint16): PointField.UINT16,
    np.dtype(np.int32): PointField.INT32,
    np.dtype(np.uint32): PointField.UINT32,
    np.dtype(np.float32): PointField.FLOAT32,
    np.dtype(np.float64): PointField.FLOAT64,
}
_NUMPY_TYPES = {code: dtype for dtype, code in _POINT_FIELD_TYPES.items()}


def numpy_to_cloud(header: Header, points: np.ndarray) -> PointCloud2:
    """Structured array (height, width) of scalar fields -> little-endian PointCloud2."""
    if points.ndim != 2 or points.dtype.names is None:
        raise ValueError("points must be a 2-D structured array")
    points = np.ascontiguousarray(points, dtype=points.dtype.newbyteorder("<"))
    fields = []
    for name in points.dtype.names:
        dtype, offset = points.dtype.fields[name][:2]
        datatype = _POINT_FIELD_TYPES[dtype.newbyteorder("=")]
        fields.append(PointField(name=name, offset=offset, datatype=datatype, count=1))
    height, width = points.shape
    return PointCloud2(
        header=header,
        height=height,
        width=width,
        fields=fields,
        is_bigendian=False,
        point_step=points.dtype.itemsize,
        row_step=points.dtype.itemsize * width,
        data=points.tobytes(),
        is_dense=True,
    )


def cloud_to_numpy(msg: PointCloud2) -> np.ndarray:
    """PointCloud2 -> structured array (height, width) with one entry per field."""
    order = ">" if msg.is_bigendian else "<"
    dtype = np.dtype(
        {
            "names": [f.name for f in msg.fields],
            "formats": [_NUMPY_TYPES[f.datatype].newbyteorder(order) for f in msg.fields],
            "offsets": [f.offset for f in msg.fields],
            "itemsize": msg.point_step,
        }
    )
    rows = np.frombuffer(bytes(msg.data), dtype=np.uint8).reshape(msg.height, msg.row_step)
    return np.ndarray(
        (msg.height, msg.width), dtype=dtype, buffer=rows[:, : msg.width * msg.point_step].copy()
    )


_COMPLETED_DTYPE = np.dtype(
    [
        ("x", np.float32),
        ("y", np.float32),
        ("z", np.float32),
        ("observed", np.uint8),
        ("uncertainty", np.float32),
    ],
    align=True,
)
_SAMPLES_DTYPE = np.dtype(
    [
        ("x", np.float32),
        ("y", np.float32),
        ("z", np.float32),
        ("sample", np.uint16),
        ("step", np.uint16),
        ("joint", np.uint16),
    ],
    align=True,
)


def _completed_points(
    joints: np.ndarray, observed: np.ndarray, uncertainty: np.ndarray
) -> np.ndarray:
    """The (1, V) structured points of :func:`completed_cloud`."""
    joints = finite(joints)
    points = np.zeros((1, len(joints)), dtype=_COMPLETED_DTYPE)
    points["x"][0], points["y"][0], points["z"][0] = joints.T
    points["observed"][0] = np.asarray(observed, dtype=bool)
    points["uncertainty"][0] = finite(uncertainty)
    return points


def completed_cloud(
    header: Header, joints: np.ndarray, observed: np.ndarray, uncertainty: np.ndarray
) -> PointCloud2:
    """joints (V, 3), observed (V,) bool, uncertainty (V,) m -> 1 x V cloud
    with fields x y z observed uncertainty."""
    return numpy_to_cloud(header, _completed_points(joints, observed, uncertainty))


@functools.lru_cache(maxsize=16)
def _completed_cloud_template(frame_id: str, num_joints: int) -> tuple[bytes, int]:
    """A serialized completed cloud of ``num_joints`` zero points in ``frame_id`` and the offset of
    its point data (the last field but ``is_dense``, one byte)."""
    points = np.zeros((1, num_joints), dtype=_COMPLETED_DTYPE)
    data = serialize_message(numpy_to_cloud(Header(frame_id=frame_id), points))
    return data, len(data) - 1 - points.nbytes


def serialized_completed_cloud(
    stamp_ns: int,
    frame_id: str,
    joints: np.ndarray,
    observed: np.ndarray,
    uncertainty: np.ndarray,
) -> bytes:
    """:func:`completed_cloud`, CDR-serialized (the same bytes as ``serialize_message`` of it),
    from a template of the frame: only the stamp and the points change."""
    points = _completed_points(joints, observed, uncertainty)
    template, offset = _completed_cloud_template(frame_id, points.shape[1])
    data = bytearray(template)
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    struct.pack_into("<iI", data, 4, sec, nanosec)
    data[offset : offset + points.nbytes] = points.tobytes()
    return bytes(data)


def future_samples_cloud(header: Header, samples: np.ndarray) -> PointCloud2:
    """samples (K, H, V, 3) -> organised cloud height K, width H*V (step-major),
    fields x y z sample step joint."""
    samples = finite(samples)
    k, h, v, _ = samples.shape
    points = np.zeros((k, h * v), dtype=_SAMPLES_DTYPE)
    flat = samples.reshape(k, h * v, 3)
    points["x"], points["y"], points["z"] = flat[..., 0], flat[..., 1], flat[..., 2]
    points["sample"] = np.arange(k)[:, None]
    points["step"] = np.repeat(np.arange(h), v)[None, :]
    points["joint"] = np.tile(np.arange(v), h)[None, :]
    return numpy_to_cloud(header, points)


def _duration(seconds: float) -> Duration:
    nanoseconds = int(round(seconds * 1e9))
    return Duration(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)


def future_mean_trajectory(
    header: Header, mean: np.ndarray, fps: float, joint_names: Sequence[str]
) -> MultiDOFJointTrajectory:
    """mean (H, V, 3) -> one point per future frame h with time_from_start (h+1)/fps,
    one translation-only transform per joint."""
    points = []
    for h, frame in enumerate(finite(mean).tolist()):
        transforms = []
        for (
            x,
            y,
            z,
        ) in frame:  # filling the default members: a third of the cost of constructing new ones
            transform = Transform()  # identity rotation
            translation = transform.translation
            translation.x, translation.y, translation.z = x, y, z
            transforms.append(transform)
        points.append(
            MultiDOFJointTrajectoryPoint(
                transforms=transforms, time_from_start=_duration((h + 1) / fps)
            )
        )
    return MultiDOFJointTrajectory(header=header, joint_names=list(joint_names), points=points)


@functools.lru_cache(maxsize=8)
def _trajectory_template(
    frame_id: str, shape: tuple[int, int], fps: float, joint_names: tuple[str, ...]
) -> tuple[bytes, np.ndarray]:
    """A serialized :func:`future_mean_trajectory` of ``shape`` (H, V) in ``frame_id`` and the
    index (H, V, 3) of every translation among the float64s read from byte 4 on (the payload,
    to which CDR aligns them)."""
    horizon, joints = shape
    marks = 1000.0 + np.arange(horizon * joints * 3, dtype=np.float64).reshape(horizon, joints, 3)
    message = future_mean_trajectory(Header(frame_id=frame_id), marks, fps, joint_names)
    data = serialize_message(message)
    payload = np.frombuffer(data, dtype="<f8", offset=4, count=(len(data) - 4) // 8)
    lookup = {float(value): index for index, value in enumerate(payload)}
    index = np.array([lookup[float(value)] for value in marks.ravel()]).reshape(marks.shape)
    template = bytearray(data)
    np.frombuffer(template, dtype="<f8", offset=4, count=len(payload))[index.ravel()] = 0.0
    return bytes(template), index


def serialized_future_mean(
    stamp_ns: int, frame_id: str, mean: np.ndarray, fps: float, joint_names: Sequence[str]
) -> bytes:
    """:func:`future_mean_trajectory`, CDR-serialized (the same bytes as ``serialize_message`` of
    it) from a template: only the stamp and the translations change (no 420 message objects)."""
    mean = finite(mean)
    template, index = _trajectory_template(frame_id, mean.shape[:2], fps, tuple(joint_names))
    data = bytearray(template)
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    struct.pack_into("<iI", data, 4, sec, nanosec)
    payload = np.frombuffer(data, dtype="<f8", offset=4, count=(len(data) - 4) // 8)
    payload[index.ravel()] = mean.ravel()
    return bytes(data)


OBSERVED_COLOUR = ColorRGBA(r=0.1, g=0.8, b=0.2, a=1.0)
FILLED_COLOUR = ColorRGBA(r=1.0, g=0.5, b=0.0, a=1.0)
BONE_COLOUR = ColorRGBA(r=0.8, g=0.8, b=0.8, a=1.0)
FUTURE_COLOUR = ColorRGBA(r=0.2, g=0.5, b=1.0, a=0.6)


def visualization_markers(
    header: Header,
    joints: np.ndarray,
    observed: np.ndarray,
    bones: Sequence[tuple[int, int]],
    futures_mean: np.ndarray | None,
    namespace: str = "completion",
    lifetime_s: float = 1.0,
) -> MarkerArray:
    """RViz markers: joints as a SPHERE_LIST coloured observed/filled (id 0), bones as a
    LINE_LIST (id 1), and one LINE_STRIP per joint from the current position along
    the mean future (ids 2 + joint).  joints (V, 3), observed (V,), futures_mean (H, V, 3)."""
    joints = finite(joints)
    lifetime = _duration(lifetime_s)

    def marker(marker_id: int, kind: int, width: float, colour: ColorRGBA) -> Marker:
        m = Marker(
            header=header,
            ns=namespace,
            id=marker_id,
            type=kind,
            action=Marker.ADD,
            lifetime=lifetime,
        )
        m.pose.orientation.w = 1.0
        m.scale.x = m.scale.y = m.scale.z = width
        m.color = colour
        return m

    spheres = marker(0, Marker.SPHERE_LIST, 0.05, OBSERVED_COLOUR)
    spheres.points = _points(joints)
    spheres.colors = [
        OBSERVED_COLOUR if o else FILLED_COLOUR for o in np.asarray(observed, dtype=bool)
    ]
    skeleton = marker(1, Marker.LINE_LIST, 0.015, BONE_COLOUR)
    skeleton.points = _points(joints[[j for bone in bones for j in bone]])
    markers = [spheres, skeleton]
    if futures_mean is not None:
        paths = np.concatenate([joints[None], finite(futures_mean)], axis=0)  # (H+1, V, 3)
        for joint in range(paths.shape[1]):
            strip = marker(2 + joint, Marker.LINE_STRIP, 0.01, FUTURE_COLOUR)
            strip.points = _points(paths[:, joint])
            markers.append(strip)
    return MarkerArray(markers=markers)


def diagnostics(
    header: Header,
    name: str,
    level: int,
    message: str,
    values: Mapping[str, object],
    hardware_id: str = "",
) -> DiagnosticArray:
    """One DiagnosticStatus (level DiagnosticStatus.OK/WARN/ERROR/STALE as int) with
    ``values`` as key/value strings (floats with 4 significant digits)."""
    entries = [
        KeyValue(key=str(k), value=f"{v:.4g}" if isinstance(v, float) else str(v))
        for k, v in values.items()
    ]
    status = DiagnosticStatus(
        level=bytes([level]), name=name, message=message, hardware_id=hardware_id, values=entries
    )
    return DiagnosticArray(header=header, status=[status])
