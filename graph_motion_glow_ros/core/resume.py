"""A training run started from a checkpoint: the checks of an exact resume, and a warm start that
takes every weight that fits."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from graph_motion_glow_ros.core.checkpoint import CheckpointError, read_payload
from graph_motion_glow_ros.core.dataset import Standardiser
from graph_motion_glow_ros.core.model import MotionFlow

LOG = logging.getLogger("graph_motion_glow_ros.train")


def check_resumable(
    payload: dict[str, Any],
    path: Path,
    variant: str,
    preset: str,
    data_hash: str,
    data_path: Path,
) -> None:
    """Raise CheckpointError unless the checkpoint at ``path`` holds trainer state of the same
    variant and preset, trained on the data of hash ``data_hash``."""
    if "optimiser" not in payload or "step" not in payload:
        raise CheckpointError(f"{path}: has no trainer state, cannot resume")
    if payload.get("variant") != variant or payload.get("preset") != preset:
        raise CheckpointError(
            f"{path}: is {payload.get('variant')}/{payload.get('preset')}, asked to resume "
            f"{variant}/{preset}"
        )
    if payload.get("data_hash") != data_hash:
        raise CheckpointError(
            f"{path}: was trained on other data than {data_path} (hash mismatch)"
        )


def warm_start(flow: MotionFlow, path: Path, standardiser: Standardiser) -> None:
    """Start from the weights of another checkpoint wherever a tensor has the same name and
    shape (e.g. a model with one history-encoder layer fewer); the rest keeps its fresh
    initialisation."""
    payload = read_payload(path)
    source = payload["model_state"]
    own = flow.state_dict()
    taken = {
        name: value
        for name, value in source.items()
        if name in own and own[name].shape == value.shape
    }
    # An ActNorm counts as initialised only if its own parameters came along (else:
    # data-dependent init).
    for flag in [name for name in taken if name.endswith(".initialised")]:
        prefix = flag[: -len("initialised")]
        if not {prefix + "bias", prefix + "log_scale"} <= taken.keys():
            del taken[flag]
    if not taken:
        raise CheckpointError(f"{path}: no tensor of it fits this model")
    flow.load_state_dict(taken, strict=False)
    if payload.get("standardiser") != standardiser.to_dict():
        LOG.warning(
            "%s was trained with another standardiser (other data?): its weights may fit poorly",
            path,
        )
    LOG.info(
        "warm start from %s: %d of %d tensors (%d of %d values)",
        path,
        len(taken),
        len(own),
        sum(v.numel() for v in taken.values()),
        sum(v.numel() for v in own.values()),
    )
