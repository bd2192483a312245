"""Self-contained, atomically written model checkpoints.

A checkpoint carries everything needed to run the model without the training
data: the model config, the skeleton, the standardiser, the variant and preset,
a hash of the training data and the code version. Writing goes to a temporary
file in the same folder followed by ``os.replace``, so a killed run never leaves
a truncated ``latest.pt`` behind.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from graph_motion_glow_ros import __version__
from graph_motion_glow_ros.core.body import BodyReference
from graph_motion_glow_ros.core.dataset import Standardiser, WindowDataset, augment
from graph_motion_glow_ros.core.model import ModelConfig, MotionFlow
from graph_motion_glow_ros.core.representation import Clip
from graph_motion_glow_ros.core.skeleton import Skeleton

FORMAT = "graph_motion_glow_ros.checkpoint"
FORMAT_VERSION = 1
REQUIRED_KEYS = (
    "format",
    "format_version",
    "model_config",
    "skeleton",
    "standardiser",
    "model_state",
)


class CheckpointError(ValueError):
    """A checkpoint file is missing, corrupt or incompatible; the message names the file."""


def code_version() -> str:
    """Package version plus the git commit of the source tree when it is a checkout."""
    root = Path(__file__).resolve().parents[2]
    try:
        commit = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        commit = ""
    return f"{__version__}+{commit}" if commit else __version__


def file_sha256(path: str | Path) -> str:
    """SHA-256 of a file's bytes, as hex."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def save_atomic(payload: dict[str, Any], path: str | Path) -> None:
    """``torch.save`` to a temporary sibling, fsync, then rename over ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            torch.save(payload, handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(tmp_name, 0o644)
        os.replace(tmp_name, path)
    except BaseException:
        Path(tmp_name).unlink(missing_ok=True)
        raise


def make_payload(
    model: MotionFlow,
    skeleton: Skeleton,
    standardiser: Standardiser,
    *,
    preset: str,
    data_hash: str,
    fps: float,
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The dict written by :func:`save_atomic`; ``extra`` holds trainer state (optimiser, step,
    RNG)."""
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "code_version": code_version(),
        "variant": model.config.variant,
        "preset": preset,
        "data_hash": data_hash,
        "fps": fps,
        "model_config": model.config.to_dict(),
        "skeleton": skeleton.to_dict(),
        "standardiser": standardiser.to_dict(),
        "model_state": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        **(extra or {}),
    }


def read_payload(path: str | Path) -> dict[str, Any]:
    """Load and validate a checkpoint dict; raises :class:`CheckpointError` naming the file."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: model file not found")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # any unpickling failure means a corrupt file
        raise CheckpointError(
            f"{path}: not a readable checkpoint ({type(exc).__name__}: {exc})"
        ) from exc
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not a graph_motion_glow_ros checkpoint")
    if payload.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(
            f"{path}: checkpoint format version {payload.get('format_version')} is not supported "
            f"(this code reads version {FORMAT_VERSION})"
        )
    missing = [k for k in REQUIRED_KEYS if k not in payload]
    if missing:
        raise CheckpointError(f"{path}: checkpoint lacks {', '.join(missing)}")
    return payload


@dataclass
class LoadedModel:
    """A model ready for inference with everything needed to feed it."""

    model: MotionFlow
    skeleton: Skeleton
    standardiser: Standardiser
    payload: dict[str, Any]
    path: Path

    @property
    def model_id(self) -> str:
        """Short identifier for logs and diagnostics: variant, preset and the code version it was
        trained with."""
        payload = self.payload
        return (
            f"{payload.get('variant')}-{payload.get('preset')}@{payload.get('code_version', '?')}"
        )

    @property
    def body_reference(self) -> BodyReference | None:
        """The training body stored in the checkpoint (None for checkpoints written before it
        was stored)."""
        data = self.payload.get("body_reference")
        return BodyReference.from_dict(data) if data is not None else None


def load_model(path: str | Path, device: str | torch.device = "cpu") -> LoadedModel:
    """Rebuild the model of a checkpoint in eval mode; raises :class:`CheckpointError` naming the
    file."""
    payload = read_payload(path)
    try:
        config = ModelConfig.from_dict(payload["model_config"])
        skeleton = Skeleton.from_dict(payload["skeleton"])
        standardiser = Standardiser.from_dict(payload["standardiser"])
        model = MotionFlow(config, skeleton.parents, skeleton.centre)
        model.load_state_dict(payload["model_state"])
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"{path}: incompatible checkpoint ({exc})") from exc
    if config.num_joints != skeleton.num_joints:
        raise CheckpointError(
            f"{path}: model has {config.num_joints} joints but its skeleton has "
            f"{skeleton.num_joints}"
        )
    model.to(device).eval()
    return LoadedModel(
        model=model, skeleton=skeleton, standardiser=standardiser, payload=payload, path=Path(path)
    )


def untrained_checkpoint(
    path: str | Path,
    config: ModelConfig,
    clips: Sequence[Clip],
    skeleton: Skeleton,
    preset: str,
    seed: int = 0,
    window_frames: int = 20,
    max_windows: int = 64,
) -> Path:
    """Write an untrained but well-scaled checkpoint: the standardiser fitted on ``clips``
    (augmented) and ActNorm initialised by one teacher-forced ``log_prob`` pass in train mode over
    up to ``max_windows`` of their windows, evenly spread.

    ``bench``'s stand-in when no trained model is at hand and the tests' fixture models.
    ``preset`` is the label stored in the checkpoint.
    """
    torch.manual_seed(seed)
    augmented = augment(list(clips), skeleton)
    standardiser = Standardiser.fit(augmented)
    windows = WindowDataset(
        augmented, standardiser, max(window_frames, config.history_len + 1), stride=5
    )
    if len(windows) == 0:
        raise ValueError(f"untrained_checkpoint: no clip has {windows.window} frames")
    chosen = np.unique(
        np.linspace(0, len(windows) - 1, min(max_windows, len(windows))).round().astype(int)
    )
    poses = torch.stack([windows[i].poses for i in chosen])
    controls = torch.stack([windows[i].controls for i in chosen])
    model = MotionFlow(config, skeleton.parents, skeleton.centre).train()
    with torch.no_grad():
        current = (
            torch.ones(poses.shape[:3], dtype=torch.bool) if config.condition_on_current else None
        )
        model.log_prob(poses, controls, current_mask=current)
    model.eval()
    names = ",".join(sorted(c.name for c in clips))
    payload = make_payload(
        model,
        skeleton,
        standardiser,
        preset=preset,
        fps=float(clips[0].fps),
        data_hash=f"untrained:{names}",
        extra={"untrained": True},
    )
    save_atomic(payload, path)
    return Path(path)


TRAINER_KEYS = ("optimiser", "history")


AVERAGED_MUST_MATCH = ("model_config", "skeleton", "standardiser", "data_hash", "variant")


def averaged_weights(payloads: Sequence[dict[str, Any]]) -> dict[str, torch.Tensor]:
    """The uniform average of the floating-point weights of checkpoints of one model (the same
    config, skeleton, standardiser and training data; other tensors from the last)."""
    for key in AVERAGED_MUST_MATCH:
        if any(p.get(key) != payloads[0].get(key) for p in payloads[1:]):
            raise ValueError(f"checkpoints to average differ in {key!r}")
    last = payloads[-1]["model_state"]
    return {
        name: torch.stack([p["model_state"][name] for p in payloads]).mean(dim=0)
        if value.is_floating_point()
        else value
        for name, value in last.items()
    }


def export_inference_checkpoint(
    sources: str | Path | Sequence[str | Path], target: str | Path, extra: dict[str, Any]
) -> dict[str, Any]:
    """Copy a checkpoint without trainer state (optimiser, history) plus ``extra`` (e.g. a fitted
    baseline); with several ``sources`` (snapshots of one run), the last one with the weights of
    all of them averaged (``averaged_from`` names them).

    The result is what ships as the node's default model: small, self-contained, atomically
    written.
    """
    paths = [sources] if isinstance(sources, (str, Path)) else list(sources)
    payloads = [read_payload(path) for path in paths]
    payload = payloads[-1]
    exported = {k: v for k, v in payload.items() if k not in TRAINER_KEYS}
    if len(payloads) > 1:
        exported["model_state"] = averaged_weights(payloads)
        exported["averaged_from"] = [
            {"file": Path(path).name, "step": p.get("step")} for path, p in zip(paths, payloads)
        ]
    if "history" in payload or "val_nll_history" not in payload:  # kept when re-exported
        exported["val_nll_history"] = [
            {"step": e["step"], "val_nll": e["val_nll"], "minutes": e["minutes"]}
            for e in payload.get("history", [])
        ]
    exported.update(extra)
    save_atomic(exported, target)
    return exported
