"""Marker mappings (``config/markers/*.yaml``): marker slots of a mocap source -> model joints.

A mapping assigns every marker slot of the source (PoseArray index, MarkerArray id) to one
model joint, with the source's units (``position_scale``) and up axis; several slots of one
joint are averaged. :meth:`MarkerMapping.observe` turns the raw slot coordinates of one frame
``(S, 3)`` into joints ``(V, 3)`` (metres, REP 103) and a mask ``(V,)``, True = observed: bad
data never raises, it becomes missing and is counted by :class:`~.problems.InputProblem`.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from graph_motion_glow_ros.core.config_files import resolve_config
from graph_motion_glow_ros.core.problems import InputProblem
from graph_motion_glow_ros.core.skeleton import Skeleton

DEFAULT_MAPPING = "joints21"
MAX_ABS_POSITION_M = 100.0  # farther than any capture volume: treated as corrupt

# Y-up sources: (x, y, z)_rep103 = (z, x, y)_source, a proper rotation (det +1).
_UP_AXIS_ROTATION = {
    "z": np.eye(3),
    "y": np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
}


@dataclass
class JointObservation:
    """One input frame: positions (V, 3) metres with NaN = missing, mask (V,) True = observed."""

    positions: np.ndarray
    mask: np.ndarray
    problems: Counter = field(default_factory=Counter)


@dataclass(frozen=True)
class MarkerMapping:
    """Marker slots of a source -> model joints, plus the source's units and up axis.

    ``slot_joints[s]`` is the model joint of slot ``s``; ``marker_ids[s]`` the
    MarkerArray id of slot ``s`` (PoseArray uses the slot index itself).
    """

    name: str
    slot_joints: tuple[int, ...]
    marker_names: tuple[str, ...]
    marker_ids: tuple[int, ...]
    num_joints: int
    position_scale: float = 1.0
    up_axis: str = "z"
    id_to_slot: dict[int, int] = field(init=False, repr=False, compare=False)
    slot_matrix: np.ndarray = field(
        init=False, repr=False, compare=False
    )  # (V, S) 1 = slot of joint

    def __post_init__(self) -> None:
        n = len(self.slot_joints)
        if n == 0:
            raise ValueError(f"marker mapping {self.name!r}: no slots")
        if len(self.marker_names) != n or len(self.marker_ids) != n:
            raise ValueError(
                f"marker mapping {self.name!r}: slots, names and ids differ in length"
            )
        if len(set(self.marker_ids)) != n:
            raise ValueError(f"marker mapping {self.name!r}: duplicate marker ids")
        if any(not 0 <= j < self.num_joints for j in self.slot_joints):
            raise ValueError(f"marker mapping {self.name!r}: joint index out of range")
        if not (np.isfinite(self.position_scale) and self.position_scale > 0):
            raise ValueError(f"marker mapping {self.name!r}: position_scale must be positive")
        if self.up_axis not in _UP_AXIS_ROTATION:
            raise ValueError(
                f"marker mapping {self.name!r}: up_axis must be 'z' or 'y', got {self.up_axis!r}"
            )
        object.__setattr__(self, "id_to_slot", {i: s for s, i in enumerate(self.marker_ids)})
        matrix = np.zeros((self.num_joints, n))
        matrix[np.asarray(self.slot_joints), np.arange(n)] = 1.0
        object.__setattr__(self, "slot_matrix", matrix)

    @property
    def num_slots(self) -> int:
        return len(self.slot_joints)

    @property
    def rotation(self) -> np.ndarray:
        """(3, 3) source axes -> REP 103 axes."""
        return _UP_AXIS_ROTATION[self.up_axis]

    def to_model_frame(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) source units and axes -> metres, REP 103."""
        return (np.asarray(points, dtype=np.float64) * self.position_scale) @ self.rotation.T

    def to_source_frame(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) metres, REP 103 -> source units and axes (inverse of ``to_model_frame``)."""
        return (np.asarray(points, dtype=np.float64) @ self.rotation) / self.position_scale

    def slots_to_joints(
        self, points: np.ndarray, valid: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Average the valid slots of each joint.

        points (S, 3) metres, valid (S,) bool -> positions (V, 3) with NaN where no
        slot is valid, mask (V,) bool.
        """
        counts = self.slot_matrix @ valid
        sums = self.slot_matrix @ np.where(valid[:, None], points, 0.0)
        mask = counts > 0
        positions = np.full((self.num_joints, 3), np.nan)
        positions[mask] = sums[mask] / counts[mask, None]
        return positions, mask

    def observe(
        self,
        raw: np.ndarray,
        zero_is_missing: bool = False,
        max_abs_m: float = MAX_ABS_POSITION_M,
        problems: Counter | None = None,
    ) -> JointObservation:
        """raw (S, 3) source slots (all-NaN = missing) -> validated, converted, averaged joints.

        Partly non-finite and out-of-range slots are missing and counted in ``problems``
        (which the result carries, zero counts dropped).
        """
        problems = Counter() if problems is None else problems
        all_nan = np.isnan(raw).all(axis=1)
        valid = np.isfinite(raw).all(axis=1)
        problems[InputProblem.NON_FINITE] += int((~valid & ~all_nan).sum())
        if zero_is_missing:
            valid &= ~(raw == 0.0).all(axis=1)
        with np.errstate(over="ignore", invalid="ignore"):
            points = self.to_model_frame(np.where(valid[:, None], raw, 0.0))
        in_range = (np.abs(points) <= max_abs_m).all(axis=1)
        problems[InputProblem.OUT_OF_RANGE] += int((valid & ~in_range).sum())
        valid &= in_range
        positions, mask = self.slots_to_joints(points, valid)
        return JointObservation(positions, mask, +problems)

    def joints_to_slots(self, joints: np.ndarray) -> np.ndarray:
        """(V, 3) metres, REP 103 -> (S, 3) source units: every marker at its joint."""
        return self.to_source_frame(np.asarray(joints)[np.asarray(self.slot_joints)])

    @classmethod
    def from_dict(
        cls, data: Mapping[str, Any], skeleton: Skeleton | None = None
    ) -> "MarkerMapping":
        """Build from the YAML layout; joint names are resolved against ``skeleton``."""
        try:
            skeleton = skeleton or Skeleton.load(data.get("skeleton", "bandai21"))
            slots = data["slots"]
            if not isinstance(slots, list):
                raise TypeError("'slots' must be a list")
            unknown = sorted({str(s["joint"]) for s in slots} - set(skeleton.joints))
            if unknown:
                raise ValueError(f"joints {unknown} are not in skeleton {skeleton.name!r}")
            return cls(
                name=str(data["name"]),
                slot_joints=tuple(skeleton.index(str(s["joint"])) for s in slots),
                marker_names=tuple(str(s.get("marker", s["joint"])) for s in slots),
                marker_ids=tuple(int(s.get("id", i)) for i, s in enumerate(slots)),
                num_joints=skeleton.num_joints,
                position_scale=float(data.get("position_scale", 1.0)),
                up_axis=str(data.get("up_axis", "z")),
            )
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise ValueError(f"invalid marker mapping: {exc}") from exc

    @classmethod
    def load(
        cls, name_or_path: str | Path = DEFAULT_MAPPING, skeleton: Skeleton | None = None
    ) -> "MarkerMapping":
        """Load by name (``config/markers/<name>.yaml``) or from a YAML path."""
        path = resolve_config("markers", name_or_path, "marker mapping")
        try:
            with open(path, encoding="utf-8") as handle:
                data = yaml.safe_load(handle)
        except (OSError, yaml.YAMLError) as exc:
            raise ValueError(f"{path}: cannot read marker mapping: {exc}") from exc
        if not isinstance(data, dict):
            raise ValueError(f"{path}: not a marker mapping")
        try:
            return cls.from_dict(data, skeleton)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from exc
