"""The installed layout: every tool resolves the way `ros2 run` resolves it and answers --help."""

from __future__ import annotations

import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_prefix, get_package_share_directory
from conftest import INSTALL_PREFIX, REPO

PACKAGE = "graph_motion_glow_ros"
TOOLS = ["completer", "train", "prepare_data", "evaluate", "replay", "record", "bench"]


def _prepend(variable: str, path: Path) -> None:
    paths = os.environ.get(variable, "").split(os.pathsep)
    if str(path) not in paths:
        os.environ[variable] = os.pathsep.join([str(path), *filter(None, paths)])


@pytest.fixture(scope="module", autouse=True)
def sourced_install() -> None:
    """What `source install/setup.bash` does for this package:
    the ament prefix and its site-packages."""
    _prepend("AMENT_PREFIX_PATH", INSTALL_PREFIX)
    for site in (INSTALL_PREFIX / "lib").glob("python3*/site-packages"):
        _prepend("PYTHONPATH", site)


def ros2_run_path(executable: str) -> Path:
    """Resolve `ros2 run graph_motion_glow_ros <executable>` like ros2run does."""
    return Path(get_package_prefix(PACKAGE)) / "lib" / PACKAGE / executable


@pytest.mark.parametrize("tool", TOOLS)
def test_tool_resolves_and_prints_help(tool: str) -> None:
    path = ros2_run_path(tool)
    assert path.is_file() and os.access(path, os.X_OK), (
        f"{path} missing: run `colcon build` (./run.sh setup)"
    )
    result = subprocess.run([str(path), "--help"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "usage:" in result.stdout.lower()
    assert tool in result.stdout


@pytest.mark.parametrize("tool", TOOLS)
def test_tool_runs_as_python_module(tool: str) -> None:
    result = subprocess.run(
        [sys.executable, "-m", f"{PACKAGE}.{tool}", "--help"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=REPO,
    )
    assert result.returncode == 0, result.stderr
    assert "usage:" in result.stdout.lower()


def test_share_directory_has_manifest_and_config() -> None:
    share = Path(get_package_share_directory(PACKAGE))
    manifest = ET.parse(share / "package.xml").getroot()
    assert manifest.findtext("name") == PACKAGE
    assert manifest.find("export/build_type").text == "ament_python"
    depends = {e.text for e in manifest.findall("exec_depend")}
    assert {"rclpy", "geometry_msgs", "sensor_msgs", "python3-torch"} <= depends
    assert (share / "config" / "skeletons" / "bandai21.yaml").is_file()
    assert (share / "config" / "completer.yaml").is_file()


def test_source_and_installed_configs_match() -> None:
    share = Path(get_package_share_directory(PACKAGE))
    for source in (REPO / "config").rglob("*.yaml"):
        installed = share / "config" / source.relative_to(REPO / "config")
        assert installed.is_file(), f"{installed} not installed (setup.py data_files)"
        assert installed.read_bytes() == source.read_bytes(), f"{installed} is stale: rebuild"
