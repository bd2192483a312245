"""The paper's offline protocol (Yin et al. 2021, §IV): Table I footsteps, Table II bone lengths.

Sequences are crops of ``SEED_FRAMES + GENERATED_FRAMES`` = 110 frames of the test clips: the first
10 frames seed the model, which then generates 100 frames driven by the clip's own controls. The
missing settings (none, RA, LL, RA+LL, R4M) hide markers of the seed only; hidden markers are
zeroed in standardised space (the training mean, the paper's "set to zero") and the mask is passed
as well, so mask-aware checkpoints also see it as an input channel. With missing markers the seed
is also reconstructed by the paper's time-reversal procedure (``generation.reconstruct_history``),
whose forward pass is the generated sequence.

- Table I, footsteps: heels in world coordinates — the generated root-local frames placed on the
  root path integrated from the clip's controls (the ground truth uses the same path), then
  ``metrics.footstep_statistics`` over all sequences of a condition.
- Table II, bone lengths: RMSE and σ (cm) of the 100 generated frames and of the reconstructed
  seed, against the median bone lengths of the ground-truth crops.

Definitions and what cannot be compared with the paper's numbers: docs/evaluation.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import torch

from graph_motion_glow_ros.core.checkpoint import LoadedModel
from graph_motion_glow_ros.core.generation import generate, reconstruct_history
from graph_motion_glow_ros.core.masking import scenario_mask
from graph_motion_glow_ros.core.metrics import (
    DEFAULT_TOLERANCES_CM_S,
    bone_length_errors,
    error_summary,
    filled_joint_errors,
    footstep_statistics,
    horizontal_speeds,
    reference_bone_lengths,
)
from graph_motion_glow_ros.core.representation import (
    Clip,
    controls_from_root,
    integrate_controls,
    local_to_world,
)
from graph_motion_glow_ros.core.skeleton import Skeleton

PAPER_SETTINGS = ("none", "RA", "LL", "RA+LL", "R4M")
SEED_FRAMES = 10
GENERATED_FRAMES = 100
PAPER_SEQUENCES = 150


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
    history_len = model.config.history_len
    if history_len != SEED_FRAMES:
        raise ValueError(
            f"{loaded.path}: the paper protocol seeds {SEED_FRAMES} frames, the model has "
            f"{history_len}"
        )
    generator = torch.Generator(device=device).manual_seed(seed)

    def tensor(values: np.ndarray, dtype: torch.dtype = torch.float32) -> torch.Tensor:
        return torch.as_tensor(np.ascontiguousarray(values), dtype=dtype, device=device)

    poses = standardiser.normalise_poses(sequences.joints)
    controls = standardiser.normalise_controls(sequences.controls)
    reversed_controls = standardiser.normalise_controls(
        np.stack([controls_from_root(r[::-1], sequences.fps) for r in sequences.root])
    )
    # missing markers zeroed in standardised space
    seeds = poses[:, :SEED_FRAMES] * masks[..., None]
    generated, reconstructed = [], []
    with torch.inference_mode():
        for start in range(0, sequences.count, batch_size):
            part = slice(start, start + batch_size)
            seed_t, mask_t, controls_t = (
                tensor(seeds[part]),
                tensor(masks[part], torch.bool),
                tensor(controls[part]),
            )
            if reconstruct:
                history, future = reconstruct_history(
                    model,
                    seed_t,
                    mask_t,
                    controls_t,
                    tensor(reversed_controls[part]),
                    temperature,
                    generator,
                )
                reconstructed.append(history.double().cpu().numpy())
            else:
                future = generate(model, seed_t, mask_t, controls_t, temperature, generator)
            generated.append(future.double().cpu().numpy())
    return ModelOutput(
        standardiser.denormalise_poses(np.concatenate(generated)),
        standardiser.denormalise_poses(np.concatenate(reconstructed)) if reconstruct else None,
    )


# --------------------------------------------------------------------------- metrics


def footsteps(
    world: np.ndarray, heels: Sequence[int], fps: float, tolerances: np.ndarray
) -> dict[str, Any]:
    """Table I statistics of world sequences ``(N, T, V, 3)``;
    NaN when no heel ever stands still."""
    speeds = [horizontal_speeds(sequence[:, list(heels)], fps) for sequence in world]
    try:
        stats = footstep_statistics(speeds, fps, tolerances)
    except ValueError:
        nan = math.nan
        return {
            "f_est": nan,
            "v_tol95": nan,
            "step_duration_mean_s": nan,
            "step_duration_std_s": nan,
            "curve": np.zeros(len(tolerances)),
        }
    stats["curve"] = stats["curve"][1]
    return stats


def _model_description(loaded: LoadedModel) -> dict[str, Any]:
    config = loaded.model.config
    return {
        "checkpoint": str(loaded.path),
        "variant": loaded.payload.get("variant", config.variant),
        "preset": loaded.payload.get("preset"),
        "mask_aware": bool(config.mask_aware),
        "condition_on_current": bool(config.condition_on_current),
        "parameters": int(sum(p.numel() for p in loaded.model.parameters())),
        "mask_input": "zeroed + mask channel" if config.mask_aware else "zeroed (paper-faithful)",
    }


def paper_evaluation(
    models: Mapping[str, LoadedModel],
    clips: Sequence[Clip],
    skeleton: Skeleton,
    sequences: int = PAPER_SEQUENCES,
    settings: Sequence[str] = PAPER_SETTINGS,
    seed: int = 0,
    temperature: float = 1.0,
    batch_size: int = 150,
    tolerances: np.ndarray = DEFAULT_TOLERANCES_CM_S,
    progress: Callable[[str, str], None] | None = None,
) -> dict[str, Any]:
    """Tables I and II for every model of ``models`` (label -> model) on crops of ``clips``.

    ``progress``: an optional callable ``progress(label, setting)`` called after each condition.
    Returns plain data (JSON-ready except the footstep curves, which are numpy arrays).
    """
    if not clips:
        raise ValueError("no clips to evaluate")
    fps = clips[0].fps
    length = SEED_FRAMES + GENERATED_FRAMES
    rng = np.random.default_rng(seed)
    plan = plan_crops([c.num_frames for c in clips], sequences, length, rng)
    data = crop_sequences(clips, plan, length)
    masks = {
        setting: seed_masks(
            setting, data.count, skeleton, fps, np.random.default_rng([seed, index])
        )
        for index, setting in enumerate(settings)
    }
    bones, heels = skeleton.bones, skeleton.heels
    reference = reference_bone_lengths(data.joints, bones)
    future_controls, future_root0 = data.controls[:, SEED_FRAMES:], data.root[:, SEED_FRAMES]
    truth_future = data.joints[:, SEED_FRAMES:]
    truth_world = world_path(truth_future, future_controls, future_root0, fps)
    truth_steps = footsteps(truth_world, heels, fps, tolerances)
    result: dict[str, Any] = {
        "protocol": {
            "seed_frames": SEED_FRAMES,
            "generated_frames": GENERATED_FRAMES,
            "sequences": data.count,
            "settings": list(settings),
            "seed": seed,
            "temperature": temperature,
            "fps": fps,
            "masking": (
                "missing markers of the seed zeroed in standardised space; the mask is passed too"
            ),
            "r4m": "4 joints drawn per sequence, missing in all 10 seed frames",
            "world_heels": "root-local frames on the root path integrated from the clip's "
            "controls",
        },
        "crops": {
            "eligible_clips": plan.eligible_clips,
            "max_crops_per_clip": plan.max_crops_per_clip,
            "note": plan.note,
            "names": data.names,
        },
        "reference_bone_lengths_cm": (100.0 * reference).tolist(),
        "ground_truth": {
            "footsteps": {k: v for k, v in truth_steps.items() if k != "curve"},
            "bone_lengths": bone_length_errors(truth_future, bones, reference),
        },
        "models": {},
        "footstep_curves": {
            "tolerances_cm_s": np.asarray(tolerances),
            "ground_truth": truth_steps["curve"],
        },
    }
    for label, loaded in models.items():
        entry = {**_model_description(loaded), "conditions": {}}
        curves = {}
        for index, setting in enumerate(settings):
            mask = masks[setting]
            missing = not mask.all()
            output = run_model(
                loaded,
                data,
                mask,
                missing,
                seed=seed * 1000 + index,
                temperature=temperature,
                batch_size=batch_size,
            )
            steps = footsteps(
                world_path(output.generated, future_controls, future_root0, fps),
                heels,
                fps,
                tolerances,
            )
            curves[setting] = steps.pop("curve")
            condition: dict[str, Any] = {
                "footsteps": steps,
                "generation_bone_lengths": bone_length_errors(output.generated, bones, reference),
                "reconstruction_bone_lengths": None,
                "reconstruction_filled_error_cm": None,
            }
            if output.reconstructed is not None:
                condition["reconstruction_bone_lengths"] = bone_length_errors(
                    output.reconstructed, bones, reference
                )
                errors = filled_joint_errors(
                    output.reconstructed, data.joints[:, :SEED_FRAMES], mask
                )
                condition["reconstruction_filled_error_cm"] = error_summary(errors)
            entry["conditions"][setting] = condition
            if progress is not None:
                progress(label, setting)
        result["models"][label] = entry
        result["footstep_curves"][label] = curves
    return result


# --------------------------------------------------------------------------- reports


def _number(value: Any, digits: int = 2) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "—"
    return f"{value:.{digits}f}"


def markdown_report(result: Mapping[str, Any]) -> str:
    """Tables I and II as Markdown."""
    protocol, truth = result["protocol"], result["ground_truth"]
    truth_bones = truth["bone_lengths"]
    lines = [
        "# Paper protocol: footsteps and bone lengths",
        "",
        f"{protocol['sequences']} sequences of {protocol['seed_frames']} seed + "
        f"{protocol['generated_frames']} generated frames at {protocol['fps']:g} fps, temperature "
        f"{protocol['temperature']:g}, seed {protocol['seed']}. Crops: {result['crops']['note']}. "
        f"Missing markers hide seed joints only ({protocol['masking']}). Units: cm, cm/s, s. "
        "Definitions: docs/evaluation.md.",
        "",
        "## Table I — footsteps",
        "",
        "| model | missing | f_est | v_tol^95 (cm/s) | step μ (s) | step σ (s) |",
        "|---|---|---|---|---|---|",
    ]

    def footstep_row(label: str, setting: str, stats: Mapping[str, Any]) -> str:
        return (
            f"| {label} | {setting} | {_number(stats['f_est'], 1)} | "
            f"{_number(stats['v_tol95'], 1)} | {_number(stats['step_duration_mean_s'], 3)} | "
            f"{_number(stats['step_duration_std_s'], 3)} |"
        )

    lines.append(footstep_row("GT", "—", truth["footsteps"]))
    for label, entry in result["models"].items():
        for setting, condition in entry["conditions"].items():
            lines.append(footstep_row(label, setting, condition["footsteps"]))
    lines += [
        "",
        "## Table II — bone lengths (cm)",
        "",
        "Generation: the 100 generated frames. Reconstruction: the seed with its missing markers "
        "filled by the time-reversal pass (none: nothing to fill).",
        "",
        "| model | missing | generation RMSE | generation σ | reconstruction RMSE | "
        "reconstruction σ | reconstruction filled error |",
        "|---|---|---|---|---|---|---|",
        f"| GT | — | {_number(truth_bones['rmse_cm'], 3)} | {_number(truth_bones['sigma_cm'], 3)} "
        "| — | — | — |",
    ]
    for label, entry in result["models"].items():
        for setting, condition in entry["conditions"].items():
            gen = condition["generation_bone_lengths"]
            rec = condition["reconstruction_bone_lengths"] or {}
            filled = condition["reconstruction_filled_error_cm"] or {}
            lines.append(
                f"| {label} | {setting} | {_number(gen['rmse_cm'])} | {_number(gen['sigma_cm'])} "
                f"| {_number(rec.get('rmse_cm'))} | {_number(rec.get('sigma_cm'))} | "
                f"{_number(filled.get('mean_cm'))} |"
            )
    lines += ["", "## Models", ""]
    for label, entry in result["models"].items():
        lines.append(
            f"- {label}: `{entry['checkpoint']}` ({entry['variant']}, preset {entry['preset']}, "
            f"{entry['parameters']} parameters, seed input: {entry['mask_input']})"
        )
    return "\n".join(lines) + "\n"


def plot_footstep_curves(result: Mapping[str, Any], directory: str | Path) -> list[Path]:
    """One PNG per missing setting: footstep count vs tolerance for GT and every model,
    v_tol^95 marked."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    curves = result["footstep_curves"]
    tolerances = np.asarray(curves["tolerances_cm_s"])
    written = []
    for setting in result["protocol"]["settings"]:
        figure, axes = plt.subplots(figsize=(7, 4.2))
        series = [
            ("GT", curves["ground_truth"], result["ground_truth"]["footsteps"]["v_tol95"], "black")
        ]
        colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
        for index, (label, entry) in enumerate(result["models"].items()):
            v95 = entry["conditions"][setting]["footsteps"]["v_tol95"]
            series.append((label, curves[label][setting], v95, colours[index % len(colours)]))
        for label, counts, v95, colour in series:
            axes.plot(
                tolerances, counts, color=colour, label=f"{label} (v_tol^95 {_number(v95, 1)})"
            )
            if v95 is not None and math.isfinite(v95):
                axes.axvline(v95, color=colour, linestyle="--", linewidth=0.8)
        axes.set_xlabel("tolerance v_tol (cm/s)")
        axes.set_ylabel("footsteps per sequence (both heels)")
        axes.set_title(f"footstep count vs tolerance — missing: {setting}")
        axes.legend(fontsize=8)
        axes.grid(alpha=0.3)
        figure.tight_layout()
        path = directory / f"footsteps_{setting.replace('+', '_').replace('/', '_')}.png"
        figure.savefig(path, dpi=110)
        plt.close(figure)
        written.append(path)
    return written
