"""Lint as a test, like ament's flake8 and pep257 tests: `ruff check` with pyproject.toml's rules.

pyproject.toml holds the configuration (line length 99, pycodestyle, pyflakes, isort, pep257
docstrings, annotations, bugbear); this test fails with ruff's findings, one per line.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CHECKED = ("graph_motion_glow_ros", "test", "launch", "setup.py")


def ruff_executable() -> str | None:
    """The ruff of this interpreter's environment, else the one on PATH, else None."""
    beside_python = Path(sys.executable).with_name("ruff")
    return str(beside_python) if beside_python.is_file() else shutil.which("ruff")


def test_ruff_check_finds_nothing() -> None:
    ruff = ruff_executable()
    if ruff is None:
        pytest.skip("ruff is not installed (it is pinned in requirements.txt)")
    paths = [name for name in CHECKED if (REPO / name).exists()]
    result = subprocess.run(
        [ruff, "check", "--no-cache", "--output-format", "concise", *paths],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, f"ruff check found problems:\n{result.stdout}{result.stderr}"
