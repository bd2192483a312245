"""Model fixtures: a tiny untrained STMG completion checkpoint built from a few real clips.

The checkpoint is a real one (``core.checkpoint`` format, loadable by the ``completer`` node): an
STMG with ``condition_on_current`` and ``mask_aware``, its standardiser fitted on the clips below
(augmented), ActNorm initialised by one teacher-forced pass in train mode
(``core.checkpoint.untrained_checkpoint``). Untrained, so its samples are roughly the training
distribution's per-coordinate spread around the mean pose — fast and well-scaled, not accurate.

``conftest.py`` registers this module as a pytest plugin: its fixtures need no import.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from graph_motion_glow_ros.core.checkpoint import untrained_checkpoint
from graph_motion_glow_ros.core.clips import convert_bvh_file
from graph_motion_glow_ros.core.model import ModelConfig
from graph_motion_glow_ros.core.representation import Clip
from graph_motion_glow_ros.core.skeleton import Skeleton

BANDAI_DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "bandai-namco-locomotion"
FIXTURE_CLIPS = (
    "dataset-2_walk_active_001",
    "dataset-2_run_normal_001",
    "dataset-2_walk-turn-left_active_001",
)
# About 34 k parameters: a tick (16 candidates + 8 x 20 futures) costs ~15 ms of one core, mostly
# per-step overhead (the realtime preset: ~55 ms).
TINY_STMG = {
    "num_steps": 2,
    "lstm_hidden": 16,
    "lstm_layers": 1,
    "graph_scales": [1, 2],
    "gcn_hidden": 2,
    "history_hidden": 4,
    "history_layers": 1,
    "history_features": 8,
    "temporal_kernel": 3,
    "mask_aware": True,
    "condition_on_current": True,
}


def bandai_clip_path(name: str) -> Path:
    """A Bandai BVH file by stem (``dataset-2_walk_active_001``)."""
    return BANDAI_DATA / name.split("_")[0] / f"{name}.bvh"


def tiny_config(skeleton: Skeleton, **overrides: object) -> ModelConfig:
    """The tiny STMG completion model (realtime preset keys, tiny sizes)."""
    return ModelConfig.from_preset(
        "realtime", "stmg", num_joints=skeleton.num_joints, **{**TINY_STMG, **overrides}
    )


def write_tiny_checkpoint(
    path: Path, clips: list[Clip], skeleton: Skeleton, seed: int = 0, **overrides: object
) -> Path:
    return untrained_checkpoint(
        path, tiny_config(skeleton, **overrides), clips, skeleton, preset="tiny", seed=seed
    )


@pytest.fixture(scope="session")
def fixture_clips() -> list[Clip]:
    """Three real Bandai clips (walk, run, turn) at 20 fps."""
    paths = [bandai_clip_path(name) for name in FIXTURE_CLIPS]
    missing = [p for p in paths if not p.is_file()]
    if missing:
        pytest.skip(f"shared mocap clips not found: {missing}")
    skeleton = Skeleton.load()
    return [convert_bvh_file(p, skeleton) for p in paths]


@pytest.fixture(scope="session")
def tiny_checkpoint(tmp_path_factory: pytest.TempPathFactory, fixture_clips: list[Clip]) -> Path:
    """Path of the tiny STMG completion checkpoint (written once per session)."""
    path = tmp_path_factory.mktemp("models") / "stmg_tiny.pt"
    return write_tiny_checkpoint(path, fixture_clips, Skeleton.load())


def count_frame_batches(filler: Any) -> list[int]:
    """Wrap ``filler.complete_frames`` so that the number of frames of every call is appended to
    the returned list."""
    batches: list[int] = []
    original = filler.complete_frames

    def counted(*args: Any) -> tuple[np.ndarray, np.ndarray]:
        batches.append(len(args[1]))
        return original(*args)

    filler.complete_frames = counted
    return batches
