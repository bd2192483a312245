"""Generic BVH reader, forward kinematics and rotation-space resampling.

The reader accepts any hierarchy (several ``ROOT``s, ``JOINT``s, ``End Site``s), any
number and order of channels per joint, and position channels on any joint. Local
transform of joint j: translation = its position channels where present (each axis
separately), else its ``OFFSET``; rotation = the product of its rotation channels in
the order listed (intrinsic, ``R = R_first @ R_second @ R_third``, angles in degrees).

``bvh_to_world_joints`` turns a file into the model skeleton's world positions:
resample by time (quaternion slerp of every local rotation, linear translations),
forward kinematics, pick the model joints by BVH name, convert units and axes to
metres and REP 103 (x forward, y left, z up).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .skeleton import Skeleton

_POSITION_CHANNELS = {"xposition": 0, "yposition": 1, "zposition": 2}
_ROTATION_CHANNELS = {"xrotation": 0, "yrotation": 1, "zrotation": 2}
END_SITE_SUFFIX = "_EndSite"

# Proper rotations (det +1) from a file's axes to REP 103 (x forward, y left, z up):
# rep = AXIS_TO_REP[up_axis] @ file.
AXIS_TO_REP = {
    # (x,y,z)_rep = (z,x,y)_bvh
    "y": np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
    "z": np.eye(3),
}


class BvhError(ValueError):
    """A BVH file that cannot be read; the message names the file and line."""


@dataclass(frozen=True, eq=False)
class BvhMotion:
    """A parsed BVH file.

    Joints are in file order (parents before children); End Sites are included as
    channel-less joints named ``<parent>_EndSite`` and flagged in ``end_site``.
    """

    path: str
    joint_names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: np.ndarray  # (J, 3) file units
    channels: tuple[tuple[str, ...], ...]  # channel names per joint, as written in the file
    end_site: tuple[bool, ...]
    frame_time: float  # seconds
    frames: np.ndarray  # (F, C) float64, C = total channel count

    @property
    def num_frames(self) -> int:
        return int(self.frames.shape[0])

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    @property
    def channel_starts(self) -> np.ndarray:
        """(J,) column of each joint's first channel in ``frames``."""
        counts = np.array([len(c) for c in self.channels], dtype=np.int64)
        return np.concatenate([[0], np.cumsum(counts)[:-1]])


# --------------------------------------------------------------------------- parsing


class _Tokens:
    """Whitespace tokens of the HIERARCHY part with their 1-based line numbers."""

    def __init__(self, path: str, lines: list[str]) -> None:
        self.path = path
        self.items = [(tok, n + 1) for n, line in enumerate(lines) for tok in line.split()]
        self.pos = 0
        self.last_line = len(lines)

    def error(self, message: str, line: int | None = None) -> BvhError:
        return BvhError(f"{self.path}:{line if line is not None else self.line}: {message}")

    @property
    def line(self) -> int:
        return self.items[self.pos][1] if self.pos < len(self.items) else self.last_line

    def next(self, what: str) -> tuple[str, int]:
        if self.pos >= len(self.items):
            raise self.error(f"unexpected end of file (truncated?) while reading {what}")
        item = self.items[self.pos]
        self.pos += 1
        return item

    def expect(self, word: str) -> int:
        tok, line = self.next(repr(word))
        if tok.lower() != word.lower():
            raise self.error(f"expected {word!r}, found {tok!r}", line)
        return line

    def number(self, what: str) -> float:
        tok, line = self.next(what)
        try:
            value = float(tok)
        except ValueError:
            raise self.error(f"malformed number {tok!r} in {what}", line) from None
        if not np.isfinite(value):
            raise self.error(f"non-finite number {tok!r} in {what}", line)
        return value

    def integer(self, what: str) -> int:
        tok, line = self.next(what)
        try:
            return int(tok)
        except ValueError:
            raise self.error(f"malformed integer {tok!r} in {what}", line) from None


class _Hierarchy:
    def __init__(self) -> None:
        self.names: list[str] = []
        self.parents: list[int] = []
        self.offsets: list[list[float]] = []
        self.channels: list[tuple[str, ...]] = []
        self.end_site: list[bool] = []

    def add(self, name: str, parent: int, end_site: bool) -> int:
        self.names.append(name)
        self.parents.append(parent)
        self.offsets.append([0.0, 0.0, 0.0])
        self.channels.append(())
        self.end_site.append(end_site)
        return len(self.names) - 1


def _parse_joint_body(tokens: _Tokens, tree: _Hierarchy, index: int) -> None:
    """Parse ``{ OFFSET .. [CHANNELS ..] children }`` of joint ``index``."""
    name = tree.names[index]
    tokens.expect("{")
    while True:
        tok, line = tokens.next(f"joint {name!r}")
        key = tok.upper()
        if key == "OFFSET":
            tree.offsets[index] = [tokens.number(f"OFFSET of {name!r}") for _ in range(3)]
        elif key == "CHANNELS" and not tree.end_site[index]:
            count = tokens.integer(f"CHANNELS of {name!r}")
            if count < 0:
                raise tokens.error(f"negative channel count {count} for {name!r}", line)
            names = tuple(tokens.next(f"CHANNELS of {name!r}")[0] for _ in range(count))
            for channel in names:
                if (
                    channel.lower() not in _POSITION_CHANNELS
                    and channel.lower() not in _ROTATION_CHANNELS
                ):
                    raise tokens.error(f"unknown channel {channel!r} for joint {name!r}", line)
            tree.channels[index] = names
        elif key == "JOINT" and not tree.end_site[index]:
            child_name, _ = tokens.next("joint name")
            _parse_joint_body(tokens, tree, tree.add(child_name, index, end_site=False))
        elif key == "END" and not tree.end_site[index]:
            tokens.expect("Site")
            _parse_joint_body(tokens, tree, tree.add(name + END_SITE_SUFFIX, index, end_site=True))
        elif key == "}":
            return
        else:
            raise tokens.error(f"unexpected {tok!r} in joint {name!r}", line)


def _parse_hierarchy(path: str, lines: list[str]) -> _Hierarchy:
    tokens = _Tokens(path, lines)
    tokens.expect("HIERARCHY")
    tree = _Hierarchy()
    while tokens.pos < len(tokens.items):
        tok, line = tokens.next("ROOT")
        if tok.upper() != "ROOT":
            raise tokens.error(f"expected 'ROOT' or 'MOTION', found {tok!r}", line)
        name, _ = tokens.next("root name")
        _parse_joint_body(tokens, tree, tree.add(name, -1, end_site=False))
    if not tree.names:
        raise tokens.error("no ROOT joint in HIERARCHY")
    if len(set(tree.names)) != len(tree.names):
        duplicates = sorted({n for n in tree.names if tree.names.count(n) > 1})
        raise BvhError(f"{path}: duplicate joint names {duplicates}")
    return tree


def _header_value(path: str, line: str, line_no: int, key: str) -> str:
    if not line.strip().lower().startswith(key.lower()):
        raise BvhError(f"{path}:{line_no}: expected {key!r}, found {line.strip()[:40]!r}")
    return line.strip()[len(key) :].strip()


def _parse_frames(
    path: str, lines: list[str], first_line_no: int, count: int, width: int
) -> np.ndarray:
    """Motion lines → (count, width) array; ``first_line_no`` is the 1-based number of
    ``lines[0]``."""
    rows = [(n, line) for n, line in enumerate(lines, start=first_line_no) if line.strip()]
    for n, line in rows:
        found = len(line.split())
        if found != width:
            raise BvhError(
                f"{path}:{n}: motion line has {found} values, the hierarchy declares {width} "
                "channels"
            )
    if len(rows) != count:
        where = f"{path}:{rows[-1][0] if rows else first_line_no}"
        if len(rows) < count:
            raise BvhError(f"{where}: file ends after {len(rows)} of {count} frames (truncated?)")
        raise BvhError(f"{where}: {len(rows)} motion lines but 'Frames: {count}'")
    text = " ".join(line for _, line in rows)
    try:
        values = np.array(text.split(), dtype=np.float64).reshape(count, width)
    except ValueError:
        values = None
    if values is None or not np.isfinite(values).all():
        for n, line in rows:
            for tok in line.split():
                try:
                    ok = np.isfinite(float(tok))
                except ValueError:
                    ok = False
                if not ok:
                    raise BvhError(
                        f"{path}:{n}: malformed or non-finite number {tok!r} in motion data"
                    )
    return values


def parse_bvh(path: str | Path) -> BvhMotion:
    """Read a BVH file. Raises ``BvhError`` naming the file and line on any problem."""
    path = str(path)
    try:
        with open(path, encoding="utf-8", errors="replace") as handle:
            lines = handle.read().splitlines()
    except OSError as exc:
        raise BvhError(f"{path}: cannot read: {exc.strerror or exc}") from exc
    motion_at = next((i for i, line in enumerate(lines) if line.strip().upper() == "MOTION"), None)
    if motion_at is None:
        _parse_hierarchy(path, lines)  # reports hierarchy errors first
        raise BvhError(f"{path}:{len(lines)}: no MOTION section (truncated?)")
    tree = _parse_hierarchy(path, lines[:motion_at])
    header = [(i, lines[i]) for i in range(motion_at + 1, len(lines)) if lines[i].strip()][:2]
    if len(header) < 2:
        raise BvhError(
            f"{path}:{len(lines)}: MOTION section ends before 'Frames:' and 'Frame Time:' "
            "(truncated?)"
        )
    (frames_at, frames_line), (time_at, time_line) = header
    frames_text = _header_value(path, frames_line, frames_at + 1, "Frames:")
    time_text = _header_value(path, time_line, time_at + 1, "Frame Time:")
    try:
        count = int(frames_text)
        if count < 0:
            raise ValueError
    except ValueError:
        raise BvhError(f"{path}:{frames_at + 1}: malformed frame count {frames_text!r}") from None
    try:
        frame_time = float(time_text)
        if not (np.isfinite(frame_time) and frame_time > 0):
            raise ValueError
    except ValueError:
        raise BvhError(f"{path}:{time_at + 1}: malformed frame time {time_text!r}") from None
    width = sum(len(c) for c in tree.channels)
    frames = _parse_frames(path, lines[time_at + 1 :], time_at + 2, count, width)
    return BvhMotion(
        path=path,
        joint_names=tuple(tree.names),
        parents=tuple(tree.parents),
        offsets=np.array(tree.offsets, dtype=np.float64).reshape(-1, 3),
        channels=tuple(tree.channels),
        end_site=tuple(tree.end_site),
        frame_time=frame_time,
        frames=frames,
    )


# ------------------------------------------------------------------------ quaternions (w, x, y, z)


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (..., 4) quaternions (w, x, y, z)."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions (w, x, y, z) → (..., 3, 3) rotation matrices."""
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
        ],
        axis=-2,
    )


def quat_slerp(q0: np.ndarray, q1: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Shortest-path spherical interpolation of (..., 4) unit quaternions;
    ``weight`` broadcasts to (...)."""
    weight = np.asarray(weight, dtype=np.float64)[..., None]
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0.0, -q1, q1)
    dot = np.clip(np.abs(dot), 0.0, 1.0)
    angle = np.arccos(dot)
    sin_angle = np.sin(angle)
    near = sin_angle < 1e-8
    safe = np.where(near, 1.0, sin_angle)
    w0 = np.where(near, 1.0 - weight, np.sin((1.0 - weight) * angle) / safe)
    w1 = np.where(near, weight, np.sin(weight * angle) / safe)
    out = w0 * q0 + w1 * q1
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


# --------------------------------------------------------------------------- kinematics


def local_quaternions(motion: BvhMotion) -> np.ndarray:
    """(F, J, 4) local joint rotations (w, x, y, z) from the rotation channels."""
    frames = motion.frames
    quats = np.zeros((motion.num_frames, len(motion.joint_names), 4))
    quats[..., 0] = 1.0
    for j, (start, names) in enumerate(zip(motion.channel_starts, motion.channels)):
        for k, channel in enumerate(names):
            axis = _ROTATION_CHANNELS.get(channel.lower())
            if axis is None:
                continue
            half = np.radians(frames[:, start + k]) * 0.5
            elementary = np.zeros((motion.num_frames, 4))
            elementary[:, 0] = np.cos(half)
            elementary[:, 1 + axis] = np.sin(half)
            quats[:, j] = quat_multiply(quats[:, j], elementary)
    return quats


def local_rotations(motion: BvhMotion) -> np.ndarray:
    """(F, J, 3, 3) local joint rotation matrices."""
    return quat_to_matrix(local_quaternions(motion))


def local_translations(motion: BvhMotion) -> np.ndarray:
    """(F, J, 3) local joint translations: position channels where present, else the OFFSET."""
    translations = np.broadcast_to(
        motion.offsets, (motion.num_frames, *motion.offsets.shape)
    ).copy()
    for j, (start, names) in enumerate(zip(motion.channel_starts, motion.channels)):
        for k, channel in enumerate(names):
            axis = _POSITION_CHANNELS.get(channel.lower())
            if axis is not None:
                translations[:, j, axis] = motion.frames[:, start + k]
    return translations


def forward_kinematics(
    parents: tuple[int, ...], rotations: np.ndarray, translations: np.ndarray
) -> np.ndarray:
    """World joint positions (F, J, 3) from local rotations (F, J, 3, 3) and translations (F, J,
    3).

    ``parents[j] < j`` (or -1 for a root) is required.
    """
    positions = np.empty_like(translations)
    world_rotations = np.empty_like(rotations)
    for j, p in enumerate(parents):
        if p < 0:
            world_rotations[:, j] = rotations[:, j]
            positions[:, j] = translations[:, j]
        else:
            world_rotations[:, j] = world_rotations[:, p] @ rotations[:, j]
            positions[:, j] = positions[:, p] + np.einsum(
                "fab,fb->fa", world_rotations[:, p], translations[:, j]
            )
    return positions


def joint_positions(motion: BvhMotion, include_end_sites: bool = False) -> np.ndarray:
    """(F, J', 3) world positions in file units and axes at the file's frame rate.

    J' = all joints, or only the non-End-Site joints (in file order) when
    ``include_end_sites`` is False.
    """
    positions = forward_kinematics(
        motion.parents, local_rotations(motion), local_translations(motion)
    )
    if include_end_sites:
        return positions
    return positions[:, [j for j, e in enumerate(motion.end_site) if not e]]


def resample_local(
    quaternions: np.ndarray, translations: np.ndarray, source_fps: float, target_fps: float
) -> tuple[np.ndarray, np.ndarray]:
    """Resample a local pose sequence by time.

    quaternions (F, J, 4), translations (F, J, 3) at ``source_fps`` → (T, J, 4), (T, J, 3)
    at ``target_fps``, T = floor(duration · target_fps) + 1 with duration = (F-1)/source_fps.
    Rotations are slerped, translations interpolated linearly, so bone lengths stay exact.
    """
    frames = quaternions.shape[0]
    if frames == 0 or np.isclose(source_fps, target_fps, rtol=1e-6, atol=0.0):
        return quaternions, translations
    duration = (frames - 1) / source_fps
    count = int(np.floor(duration * target_fps + 1e-6)) + 1
    position = np.minimum(np.arange(count) * (source_fps / target_fps), frames - 1)
    lower = np.minimum(np.floor(position).astype(np.int64), max(frames - 2, 0))
    upper = np.minimum(lower + 1, frames - 1)
    weight = position - lower
    quats = quat_slerp(quaternions[lower], quaternions[upper], weight[:, None])
    trans = translations[lower] + weight[:, None, None] * (
        translations[upper] - translations[lower]
    )
    return quats, trans


def bvh_to_world_joints(
    motion: BvhMotion,
    skeleton: Skeleton,
    fps: float = 20.0,
    scale: float = 0.01,
    up_axis: str = "y",
) -> np.ndarray:
    """Model-skeleton world positions (T, V, 3) in metres, REP 103 axes, resampled to ``fps``.

    scale: metres per file unit (0.01 for centimetres). up_axis: the file's vertical axis
    ('y' or 'z'); a Y-up file maps by the proper rotation (x, y, z)_rep = (z, x, y)_file.
    The floor is the file's up = 0 plane (no per-clip shift).
    """
    if up_axis not in AXIS_TO_REP:
        raise ValueError(f"up_axis must be one of {sorted(AXIS_TO_REP)}, got {up_axis!r}")
    missing = [n for n in skeleton.bvh_names if n not in motion.joint_names]
    if missing:
        raise BvhError(
            f"{motion.path}: skeleton {skeleton.name!r} needs BVH joint(s) {missing}, not in the "
            f"file (it has {[n for n, e in zip(motion.joint_names, motion.end_site) if not e]})"
        )
    quats, trans = resample_local(
        local_quaternions(motion), local_translations(motion), motion.fps, fps
    )
    positions = forward_kinematics(motion.parents, quat_to_matrix(quats), trans)
    selected = positions[:, [motion.joint_names.index(n) for n in skeleton.bvh_names]]
    return (selected @ AXIS_TO_REP[up_axis].T) * scale
