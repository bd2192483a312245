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

from graph_motion_glow_ros.core.checkpoint import LoadedModel
from graph_motion_glow_ros.core.metrics import (
    DEFAULT_TOLERANCES_CM_S,
    bone_length_errors,
    error_summary,
    filled_joint_errors,
    footstep_statistics,
    horizontal_speeds,
    reference_bone_lengths,
)
from graph_motion_glow_ros.core.paper_sequences import (
    GENERATED_FRAMES,
    SEED_FRAMES,
    CropPlan,
    Sequences,
    crop_sequences,
    plan_crops,
    run_model,
    seed_masks,
    world_path,
)
from graph_motion_glow_ros.core.representation import Clip
from graph_motion_glow_ros.core.skeleton import Skeleton

PAPER_SETTINGS = ("none", "RA", "LL", "RA+LL", "R4M")
PAPER_SEQUENCES = 150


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


@dataclass(frozen=True)
class _Protocol:
    """What every condition of one paper evaluation shares."""

    data: Sequences
    plan: CropPlan
    settings: tuple[str, ...]
    masks: dict[str, np.ndarray]  # setting -> (N, SEED_FRAMES, V) bool
    skeleton: Skeleton
    reference: np.ndarray  # (n_bones,) median ground-truth bone lengths, metres
    tolerances: np.ndarray  # (n_tolerances,) cm/s
    seed: int
    temperature: float
    batch_size: int

    def footsteps(self, generated: np.ndarray) -> dict[str, Any]:
        """:func:`footsteps` of root-local frames ``(N, GENERATED_FRAMES, V, 3)`` placed on the
        root path of the crops' controls after the seed."""
        data = self.data
        world = world_path(
            generated, data.controls[:, SEED_FRAMES:], data.root[:, SEED_FRAMES], data.fps
        )
        return footsteps(world, self.skeleton.heels, data.fps, self.tolerances)


def _protocol_description(protocol: _Protocol) -> dict[str, Any]:
    """The protocol's settings as reported."""
    return {
        "seed_frames": SEED_FRAMES,
        "generated_frames": GENERATED_FRAMES,
        "sequences": protocol.data.count,
        "settings": list(protocol.settings),
        "seed": protocol.seed,
        "temperature": protocol.temperature,
        "fps": protocol.data.fps,
        "masking": (
            "missing markers of the seed zeroed in standardised space; the mask is passed too"
        ),
        "r4m": "4 joints drawn per sequence, missing in all 10 seed frames",
        "world_heels": "root-local frames on the root path integrated from the clip's controls",
    }


def _report_frame(protocol: _Protocol) -> dict[str, Any]:
    """The result without models: protocol, crops, reference bones and the ground truth's
    scores."""
    plan, data = protocol.plan, protocol.data
    truth_future = data.joints[:, SEED_FRAMES:]
    truth_steps = protocol.footsteps(truth_future)
    bones = bone_length_errors(truth_future, protocol.skeleton.bones, protocol.reference)
    return {
        "protocol": _protocol_description(protocol),
        "crops": {
            "eligible_clips": plan.eligible_clips,
            "max_crops_per_clip": plan.max_crops_per_clip,
            "note": plan.note,
            "names": data.names,
        },
        "reference_bone_lengths_cm": (100.0 * protocol.reference).tolist(),
        "ground_truth": {
            "footsteps": {k: v for k, v in truth_steps.items() if k != "curve"},
            "bone_lengths": bones,
        },
        "models": {},
        "footstep_curves": {
            "tolerances_cm_s": np.asarray(protocol.tolerances),
            "ground_truth": truth_steps["curve"],
        },
    }


def _score_condition(
    loaded: LoadedModel, protocol: _Protocol, index: int, setting: str
) -> tuple[dict[str, Any], np.ndarray]:
    """One model under missing setting number ``index``: its Table I and II entries and its
    footstep curve ``(n_tolerances,)``."""
    mask = protocol.masks[setting]
    output = run_model(
        loaded,
        protocol.data,
        mask,
        not mask.all(),
        seed=protocol.seed * 1000 + index,
        temperature=protocol.temperature,
        batch_size=protocol.batch_size,
    )
    bones, reference = protocol.skeleton.bones, protocol.reference
    steps = protocol.footsteps(output.generated)
    curve = steps.pop("curve")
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
        seed_truth = protocol.data.joints[:, :SEED_FRAMES]
        errors = filled_joint_errors(output.reconstructed, seed_truth, mask)
        condition["reconstruction_filled_error_cm"] = error_summary(errors)
    return condition, curve


def _prepare(
    clips: Sequence[Clip],
    skeleton: Skeleton,
    sequences: int,
    settings: Sequence[str],
    seed: int,
    temperature: float,
    batch_size: int,
    tolerances: np.ndarray,
) -> _Protocol:
    """The crops of ``clips`` (drawn with ``seed``), the seed masks of every setting and the
    reference bone lengths."""
    length = SEED_FRAMES + GENERATED_FRAMES
    plan = plan_crops(
        [c.num_frames for c in clips], sequences, length, np.random.default_rng(seed)
    )
    data = crop_sequences(clips, plan, length)
    masks = {
        setting: seed_masks(
            setting, data.count, skeleton, data.fps, np.random.default_rng([seed, index])
        )
        for index, setting in enumerate(settings)
    }
    reference = reference_bone_lengths(data.joints, skeleton.bones)
    return _Protocol(
        data,
        plan,
        tuple(settings),
        masks,
        skeleton,
        reference,
        tolerances,
        seed,
        temperature,
        batch_size,
    )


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
    protocol = _prepare(
        clips, skeleton, sequences, settings, seed, temperature, batch_size, tolerances
    )
    result = _report_frame(protocol)
    for label, loaded in models.items():
        entry = {**_model_description(loaded), "conditions": {}}
        curves = {}
        for index, setting in enumerate(protocol.settings):
            entry["conditions"][setting], curves[setting] = _score_condition(
                loaded, protocol, index, setting
            )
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
