"""Data fixtures: the model skeleton, the hand-made BVH files and a small sample of real clips.

``conftest.py`` registers this module as a pytest plugin: its fixtures need no import.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from graph_motion_glow_ros.core.clips import convert_bvh_file, find_bvh_files
from graph_motion_glow_ros.core.representation import Clip, content_label
from graph_motion_glow_ros.core.skeleton import Skeleton

BVH_FIXTURES = Path(__file__).resolve().parent / "data"
BANDAI_DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "bandai-namco-locomotion"
SAMPLE_PER_LABEL = 2


@pytest.fixture(scope="session")
def bandai21() -> Skeleton:
    return Skeleton.load("bandai21")


@pytest.fixture(scope="session")
def bvh_fixture_dir() -> Path:
    """Folder of the tiny hand-made BVH files with known forward-kinematics answers."""
    return BVH_FIXTURES


@pytest.fixture(scope="session")
def bandai_sample_clips(bandai21: Skeleton) -> list[Clip]:
    """The first two Bandai files of every content label, as 20 fps clips (about 18 clips)."""
    if not BANDAI_DATA.is_dir():
        pytest.skip(f"shared mocap data not found at {BANDAI_DATA}")
    chosen: dict[str, list[Path]] = {}
    for path in find_bvh_files(BANDAI_DATA):
        group = chosen.setdefault(content_label(path.name), [])
        if len(group) < SAMPLE_PER_LABEL:
            group.append(path)
    return [convert_bvh_file(p, bandai21) for group in chosen.values() for p in group]
