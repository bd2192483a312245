"""Named configuration files and the compute device, resolved one way for every tool and node.

A *named* file is ``config/<kind>/<name>.yaml`` (kinds: ``models``, ``skeletons``, ``markers``;
the empty kind for ``config/train.yaml`` and ``config/completer.yaml``). It is looked up in the
configuration that ships with the running code first — the installed package's share folder
(``share/graph_motion_glow_ros/config``, found through the ament index) for installed code, the
checkout's ``config/`` for code run from a source checkout — then in the other. An explicit path
(a ``.yaml``/``.yml`` name or one with a folder) is used as given and must exist.
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import fields
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable

if TYPE_CHECKING:
    import torch

PACKAGE = "graph_motion_glow_ros"
SOURCE_CONFIG = Path(__file__).resolve().parents[2] / "config"
DEVICES = "auto, cpu, cuda or cuda:N"


def share_config() -> Path | None:
    """``share/graph_motion_glow_ros/config`` of the installed package, or None when not
    installed."""
    with contextlib.suppress(Exception):  # ament index absent or package not installed
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory(PACKAGE)) / "config"
    return None


def config_folders() -> list[Path]:
    """The configuration folders in lookup order: the running code's own first."""
    share = share_config()
    folders = [SOURCE_CONFIG, share] if SOURCE_CONFIG.is_dir() else [share, SOURCE_CONFIG]
    return [folder for folder in folders if folder is not None]


def is_explicit_path(name_or_path: str | Path) -> bool:
    """A YAML file name or a name with a folder: a path, not a name to look up."""
    text = str(name_or_path)
    return Path(text).suffix in (".yaml", ".yml") or os.sep in text or "/" in text


def resolve_config(kind: str, name_or_path: str | Path, label: str) -> Path:
    """The file of ``name_or_path``: an explicit path that exists, else the first named file found.

    ``label`` names the file in errors; a missing explicit path or an unknown name raises
    FileNotFoundError naming every place looked at.
    """
    if is_explicit_path(name_or_path):
        path = Path(name_or_path)
        if not path.is_file():
            raise FileNotFoundError(f"{label} {str(path)!r}: no such file")
        return path
    candidates = [folder / kind / f"{name_or_path}.yaml" for folder in config_folders()]
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(
        f"unknown {label} {str(name_or_path)!r}: looked for {', '.join(map(str, candidates))}"
    )


def reject_unknown_keys(config_type: type, keys: Iterable[Any], label: str) -> None:
    """Raise ValueError naming ``label`` when ``keys`` holds names that are not fields of
    ``config_type``."""
    reject_unknown_names(keys, {f.name for f in fields(config_type)}, label)


def reject_unknown_names(keys: Iterable[Any], known: Iterable[str], label: str) -> None:
    """Raise ValueError naming ``label`` when ``keys`` holds names outside ``known``."""
    known = set(known)
    unknown = sorted(set(keys) - known, key=str)
    if unknown:
        raise ValueError(f"{label}: unknown keys {unknown}; known keys are {sorted(known)}")


def resolve_device(name: str, local_rank: int = 0) -> "torch.device":
    """``auto`` -> CUDA when available, else CPU; bare ``cuda`` -> the GPU of ``local_rank``."""
    import torch

    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    try:
        device = torch.device(name)
    except RuntimeError as exc:
        raise ValueError(f"device {name!r}: expected {DEVICES}") from exc
    if device.type == "cuda" and device.index is None:
        return torch.device("cuda", local_rank % max(1, torch.cuda.device_count()))
    return device
