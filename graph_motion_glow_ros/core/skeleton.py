"""Model skeleton definition, loaded from ``config/skeletons/*.yaml``.

A skeleton names the model joints in model order, their parents, the BVH joint
each one is read from, the left/right pairs used for mirroring, the heels used
for footstep analysis, the graph centre and the named missing-marker sets.
It serialises to a plain dict so that checkpoints carry their own skeleton.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from graph_motion_glow_ros.core.config_files import resolve_config

DEFAULT_SKELETON = "bandai21"


@dataclass(frozen=True)
class Skeleton:
    """A kinematic tree of ``num_joints`` joints in model order."""

    name: str
    joints: tuple[str, ...]
    parents: tuple[int, ...]
    bvh_names: tuple[str, ...]
    mirror_pairs: tuple[tuple[int, int], ...]
    centre: int
    hips: int
    facing_hips: tuple[int, int]
    facing_shoulders: tuple[int, int]
    heels: tuple[int, ...]
    missing_sets: dict[str, tuple[int, ...]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(self.joints)
        if len(self.parents) != n or len(self.bvh_names) != n:
            raise ValueError(
                f"skeleton {self.name!r}: joints, parents and bvh names differ in length"
            )
        if len(set(self.joints)) != n:
            raise ValueError(f"skeleton {self.name!r}: duplicate joint names")
        roots = [j for j, p in enumerate(self.parents) if p < 0]
        if roots != [0]:
            raise ValueError(
                f"skeleton {self.name!r}: joint 0 must be the only root, got roots {roots}"
            )
        for j, p in enumerate(self.parents):
            if p >= j and j > 0:
                raise ValueError(
                    f"skeleton {self.name!r}: parent of joint {j} must come before it"
                )
        used = [j for pair in self.mirror_pairs for j in pair]
        if len(set(used)) != len(used):
            raise ValueError(f"skeleton {self.name!r}: a joint appears in two mirror pairs")
        indices = [
            self.centre,
            self.hips,
            *self.facing_hips,
            *self.facing_shoulders,
            *self.heels,
            *used,
        ]
        indices += [j for s in self.missing_sets.values() for j in s]
        if any(not 0 <= j < n for j in indices):
            raise ValueError(f"skeleton {self.name!r}: joint index out of range")

    @property
    def num_joints(self) -> int:
        return len(self.joints)

    @property
    def bones(self) -> list[tuple[int, int]]:
        """(child, parent) for every non-root joint."""
        return [(j, p) for j, p in enumerate(self.parents) if p >= 0]

    @property
    def mirror_permutation(self) -> np.ndarray:
        """Index array ``perm`` with ``mirrored[j] = original[perm[j]]``."""
        perm = np.arange(self.num_joints)
        for a, b in self.mirror_pairs:
            perm[a], perm[b] = b, a
        return perm

    def index(self, name: str) -> int:
        return self.joints.index(name)

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (the YAML layout), stored in checkpoints and npz files."""
        return {
            "name": self.name,
            "joints": [
                {"name": n, "parent": p, "bvh": b}
                for n, p, b in zip(self.joints, self.parents, self.bvh_names)
            ],
            "mirror_pairs": [list(p) for p in self.mirror_pairs],
            "centre": self.centre,
            "hips": self.hips,
            "facing_hips": list(self.facing_hips),
            "facing_shoulders": list(self.facing_shoulders),
            "heels": list(self.heels),
            "missing_sets": {k: list(v) for k, v in self.missing_sets.items()},
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "Skeleton":
        try:
            joints = data["joints"]
            return cls(
                name=str(data["name"]),
                joints=tuple(str(j["name"]) for j in joints),
                parents=tuple(int(j["parent"]) for j in joints),
                bvh_names=tuple(str(j.get("bvh", j["name"])) for j in joints),
                mirror_pairs=tuple((int(a), int(b)) for a, b in data.get("mirror_pairs", [])),
                centre=int(data["centre"]),
                hips=int(data.get("hips", 0)),
                facing_hips=tuple(int(i) for i in data["facing_hips"]),  # type: ignore[arg-type]
                facing_shoulders=tuple(int(i) for i in data["facing_shoulders"]),  # type: ignore[arg-type]
                heels=tuple(int(i) for i in data.get("heels", [])),
                missing_sets={
                    str(k): tuple(int(i) for i in v)
                    for k, v in data.get("missing_sets", {}).items()
                },
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"invalid skeleton definition: {exc}") from exc

    @classmethod
    def load(cls, name_or_path: str | Path = DEFAULT_SKELETON) -> "Skeleton":
        """Load a skeleton by name (``config/skeletons/<name>.yaml``) or from a YAML path."""
        path = resolve_config("skeletons", name_or_path, "skeleton")
        with open(path, encoding="utf-8") as handle:
            data = yaml.safe_load(handle)
        if not isinstance(data, dict):
            raise ValueError(f"{path}: not a skeleton mapping")
        try:
            return cls.from_dict(data)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from exc
