"""The sequences of the paper's offline protocol (core.paper_eval): crops of ``SEED_FRAMES +
GENERATED_FRAMES`` frames of the test clips (root-local, with their controls and world root path),
the seed masks of a missing setting, the frames a model generates from the masked seeds (and the
seeds it reconstructs by time reversal), and root-local frames placed in the world.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import torch

from graph_motion_glow_ros.core.checkpoint import LoadedModel
from graph_motion_glow_ros.core.dataset import Standardiser
from graph_motion_glow_ros.core.generation import generate, reconstruct_history
from graph_motion_glow_ros.core.masking import scenario_mask
from graph_motion_glow_ros.core.model import MotionFlow
from graph_motion_glow_ros.core.representation import (
    Clip,
    controls_from_root,
    integrate_controls,
    local_to_world,
)
from graph_motion_glow_ros.core.skeleton import Skeleton

SEED_FRAMES = 10
GENERATED_FRAMES = 100


# --------------------------------------------------------------------------- sequences


@dataclass(frozen=True)
class CropPlan:
    """Which crops of which clips make the evaluation sequences."""

    clip_indices: np.ndarray  # (N,) index into the clip list
    starts: np.ndarray  # (N,) first frame of each crop
    eligible_clips: int  # clips long enough for one crop
    max_crops_per_clip: int
    note: str


def plan_crops(
    lengths: Sequence[int], count: int, length: int, rng: np.random.Generator
) -> CropPlan:
    """``count`` crops of ``length`` frames from clips of ``lengths`` frames.

    With enough long clips every crop comes from another clip, at a random start. Otherwise each
    eligible clip gets one crop and the rest go, one at a time, to the clip with the most frames
    per crop (ties: the random clip order), so that crops are spread over the data about in
    proportion to clip length; a clip's crops are evenly spaced from its first to its last possible
    start.
    """
    if count < 1 or length < 1:
        raise ValueError(f"need count >= 1 and length >= 1, got {count} and {length}")
    eligible = [i for i, n in enumerate(lengths) if n >= length]
    if not eligible:
        raise ValueError(
            f"no clip has the {length} frames one sequence needs (longest: "
            f"{max(lengths, default=0)})"
        )
    order = rng.permutation(eligible)
    if len(order) >= count:
        chosen = order[:count]
        starts = np.array([rng.integers(0, lengths[c] - length + 1) for c in chosen])
        note = (
            f"{count} crops of {length} frames, one per clip, from {len(eligible)} eligible clips"
        )
        return CropPlan(chosen.astype(np.int64), starts.astype(np.int64), len(eligible), 1, note)
    crops = {int(c): 1 for c in order}
    for _ in range(count - len(order)):
        roomiest = max(order, key=lambda c: lengths[c] / crops[int(c)])  # ties: first in order
        crops[int(roomiest)] += 1
    clip_indices, starts = [], []
    for clip in order:
        k = crops[int(clip)]
        clip_indices += [int(clip)] * k
        starts += np.round(np.linspace(0, lengths[clip] - length, k)).astype(int).tolist()
    overlapping = sum(k * length > lengths[c] for c, k in crops.items())
    note = (
        f"only {len(eligible)} clips have {length} frames: {count} crops with up to "
        f"{max(crops.values())} per clip, evenly spaced (overlapping within {overlapping} clips)"
    )
    return CropPlan(
        np.array(clip_indices), np.array(starts), len(eligible), max(crops.values()), note
    )


@dataclass(frozen=True)
class Sequences:
    """The evaluation crops, root-local, with their controls and world root path."""

    joints: np.ndarray  # (N, L, V, 3) metres, root-local
    controls: np.ndarray  # (N, L, 3)
    root: np.ndarray  # (N, L, 3) world (x, y, yaw)
    names: list[str]
    fps: float

    @property
    def count(self) -> int:
        return int(self.joints.shape[0])


def crop_sequences(clips: Sequence[Clip], plan: CropPlan, length: int) -> Sequences:
    """The ``length``-frame crops of ``clips`` that ``plan`` places, as float64 sequences."""

    def stack(attribute: str) -> np.ndarray:
        return np.stack(
            [
                getattr(clips[c], attribute)[s : s + length]
                for c, s in zip(plan.clip_indices, plan.starts)
            ]
        ).astype(np.float64)

    names = [f"{clips[c].name}@{s}" for c, s in zip(plan.clip_indices, plan.starts)]
    return Sequences(stack("joints"), stack("controls"), stack("root"), names, clips[0].fps)


def seed_masks(
    setting: str, count: int, skeleton: Skeleton, fps: float, rng: np.random.Generator
) -> np.ndarray:
    """Observation masks ``(N, SEED_FRAMES, V)`` of a missing setting (R4M: one draw per
    sequence)."""
    return np.stack(
        [scenario_mask(setting, SEED_FRAMES, fps, skeleton, rng) for _ in range(count)]
    )


def world_path(
    joints: np.ndarray, controls: np.ndarray, root0: np.ndarray, fps: float
) -> np.ndarray:
    """World joints ``(N, T, V, 3)`` of root-local frames placed on the root path integrated from
    ``controls (N, T, 3)`` starting at ``root0 (N, 3)`` (``controls[:, 0]`` is not used)."""
    roots = np.stack([integrate_controls(c, fps, r) for c, r in zip(controls, root0)])
    return local_to_world(joints, roots)


# --------------------------------------------------------------------------- generation


@dataclass
class ModelOutput:
    """Generated frames and, with missing markers, the reconstructed seed (root-local metres)."""

    generated: np.ndarray  # (N, GENERATED_FRAMES, V, 3)
    reconstructed: np.ndarray | None  # (N, SEED_FRAMES, V, 3)


def _check_seed_frames(loaded: LoadedModel) -> None:
    """ValueError unless the model's history is the protocol's ``SEED_FRAMES`` frames."""
    history_len = loaded.model.config.history_len
    if history_len != SEED_FRAMES:
        raise ValueError(
            f"{loaded.path}: the paper protocol seeds {SEED_FRAMES} frames, the model has "
            f"{history_len}"
        )


def _model_inputs(
    standardiser: Standardiser, sequences: Sequences, masks: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Standardised seeds ``(N, SEED_FRAMES, V, 3)`` with the missing markers of ``masks``
    ``(N, SEED_FRAMES, V)`` zeroed, controls ``(N, L, 3)`` and the controls of the reversed root
    paths ``(N, L, 3)``."""
    poses = standardiser.normalise_poses(sequences.joints)
    controls = standardiser.normalise_controls(sequences.controls)
    reversed_controls = standardiser.normalise_controls(
        np.stack([controls_from_root(r[::-1], sequences.fps) for r in sequences.root])
    )
    # missing markers zeroed in standardised space
    seeds = poses[:, :SEED_FRAMES] * masks[..., None]
    return seeds, controls, reversed_controls


def _tensor(
    values: np.ndarray, device: torch.device, dtype: torch.dtype = torch.float32
) -> torch.Tensor:
    """``values`` as a contiguous tensor of ``dtype`` on ``device``."""
    return torch.as_tensor(np.ascontiguousarray(values), dtype=dtype, device=device)


def _generate_part(
    model: MotionFlow,
    seeds: np.ndarray,
    masks: np.ndarray,
    controls: np.ndarray,
    reversed_controls: np.ndarray | None,
    temperature: float,
    generator: torch.Generator,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Standardised generated frames ``(B, GENERATED_FRAMES, V, 3)`` of one batch and, with
    ``reversed_controls``, its seed ``(B, SEED_FRAMES, V, 3)`` reconstructed by time reversal."""
    device = generator.device
    seed_t, mask_t, controls_t = (
        _tensor(seeds, device),
        _tensor(masks, device, torch.bool),
        _tensor(controls, device),
    )
    if reversed_controls is None:
        future = generate(model, seed_t, mask_t, controls_t, temperature, generator)
        return future.double().cpu().numpy(), None
    reversed_t = _tensor(reversed_controls, device)
    history, future = reconstruct_history(
        model, seed_t, mask_t, controls_t, reversed_t, temperature, generator
    )
    return future.double().cpu().numpy(), history.double().cpu().numpy()


def run_model(
    loaded: LoadedModel,
    sequences: Sequences,
    masks: np.ndarray,
    reconstruct: bool,
    seed: int,
    temperature: float = 1.0,
    batch_size: int = 150,
) -> ModelOutput:
    """Generate from the masked seeds of ``sequences`` (and reconstruct them when ``reconstruct``).

    The latents come from a generator seeded with ``seed``, so models evaluated with the same seed
    draw the same noise stream.
    """
    model, standardiser = loaded.model, loaded.standardiser
    device = next(model.parameters()).device
    _check_seed_frames(loaded)
    generator = torch.Generator(device=device).manual_seed(seed)
    seeds, controls, reversed_controls = _model_inputs(standardiser, sequences, masks)
    generated, reconstructed = [], []
    with torch.inference_mode():
        for start in range(0, sequences.count, batch_size):
            part = slice(start, start + batch_size)
            future, history = _generate_part(
                model,
                seeds[part],
                masks[part],
                controls[part],
                reversed_controls[part] if reconstruct else None,
                temperature,
                generator,
            )
            generated.append(future)
            if history is not None:
                reconstructed.append(history)
    return ModelOutput(
        standardiser.denormalise_poses(np.concatenate(generated)),
        standardiser.denormalise_poses(np.concatenate(reconstructed)) if reconstruct else None,
    )
