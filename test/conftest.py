"""Shared pytest configuration: paths to the repository,
the installed package and the shared data."""

from __future__ import annotations

import contextlib
import itertools
import os
import signal
import sys
import time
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


_DOMAIN_IDS = itertools.count(os.getpid() % 100)


def processes_with_env(key: str, value: str) -> list[int]:
    """Pids of this user's processes (other than this one) whose start environment has
    ``key=value``."""
    wanted = f"{key}={value}".encode()
    pids = []
    for environ in Path("/proc").glob("[0-9]*/environ"):
        try:
            found = wanted in environ.read_bytes().split(b"\0")
        except OSError:  # gone, or not ours
            continue
        if found and int(environ.parent.name) != os.getpid():
            pids.append(int(environ.parent.name))
    return pids


def command_line(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()[:200]
    except OSError:
        return "?"


@pytest.fixture()
def ros_env(tmp_path: Path) -> Iterator[dict[str, str]]:
    """Environment for ROS processes: localhost discovery and a domain id no other test of this
    session had (one after the other, so that no two tests share a domain). Afterwards, a process
    still running with this environment (a node a tool or launch file left behind) fails the test
    and is killed."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(1 + next(_DOMAIN_IDS) % 100)
    env["RMW_IMPLEMENTATION"] = env.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    env["ROS_LOG_DIR"] = str(tmp_path / "ros_log")
    yield env
    deadline = time.monotonic() + 10.0
    while (left := processes_with_env("ROS_LOG_DIR", env["ROS_LOG_DIR"])) and (
        time.monotonic() < deadline
    ):
        time.sleep(0.2)
    commands = {pid: command_line(pid) for pid in left}
    for pid in left:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    assert not left, f"processes left running after the test (killed): {commands}"
