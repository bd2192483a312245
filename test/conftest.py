"""Shared pytest configuration: paths to the repository,
the installed package and the shared data."""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
import torch

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data" / "bandai-namco-locomotion"
INSTALL_PREFIX = REPO / "install" / "graph_motion_glow_ros"

if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

# The real-data and tiny-model fixtures, available to every test module without an import.
pytest_plugins = ["conftest_data", "model_fixtures"]


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip(f"shared mocap data not found at {SHARED_DATA}")
    return SHARED_DATA


@pytest.fixture()
def single_torch_thread() -> Iterator[None]:
    """Tiny models gain nothing from threads, and OpenMP threads stall on a busy shared machine."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


@pytest.fixture()
def ros_env(tmp_path: Path) -> dict[str, str]:
    """Environment for ROS processes: localhost discovery and a test-unique domain id."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(1 + (os.getpid() + hash(str(tmp_path))) % 100)
    env["RMW_IMPLEMENTATION"] = env.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    env["ROS_LOG_DIR"] = str(tmp_path / "ros_log")
    return env
