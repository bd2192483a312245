"""Named configuration files: ``config/<kind>/<name>.yaml`` of the source tree or of the installed package."""

from __future__ import annotations

import contextlib
from dataclasses import fields
from pathlib import Path
from typing import Any, Iterable

PACKAGE = "graph_motion_glow_ros"
SOURCE_CONFIG = Path(__file__).resolve().parents[2] / "config"


def config_candidates(kind: str, name: str) -> list[Path]:
    """Where ``name`` of ``kind`` (skeletons, markers, models) may live: the source tree, then the share dir."""
    candidates = [SOURCE_CONFIG / kind / f"{name}.yaml"]
    with contextlib.suppress(Exception):  # ament index absent or package not installed
        from ament_index_python.packages import get_package_share_directory

        candidates.append(Path(get_package_share_directory(PACKAGE)) / "config" / kind / f"{name}.yaml")
    return candidates


def resolve_config(kind: str, name_or_path: str | Path, label: str) -> Path:
    """A ``.yaml``/``.yml`` path as given, else the first existing named file; ``label`` names it in errors."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml"):
        return path
    candidates = config_candidates(kind, str(name_or_path))
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(f"unknown {label} {str(name_or_path)!r}: looked for {', '.join(map(str, candidates))}")


def reject_unknown_keys(config_type: type, keys: Iterable[Any], label: str) -> None:
    """Raise ValueError naming ``label`` when ``keys`` holds names that are not fields of ``config_type``."""
    known = {f.name for f in fields(config_type)}
    unknown = sorted(set(keys) - known)
    if unknown:
        raise ValueError(f"{label}: unknown keys {unknown}; known keys are {sorted(known)}")
