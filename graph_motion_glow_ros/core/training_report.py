"""The comparison of training runs (``evaluate training``): each run read from its trainer
checkpoint, the comparison as a Markdown table (``core.training.compare_runs`` compares)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from graph_motion_glow_ros.core.checkpoint import load_model
from graph_motion_glow_ros.core.stream_report import cell


def training_run(folder: Path) -> tuple[str, dict[str, Any]]:
    """The default label and the ``compare_runs`` entry of one ``train --out`` folder
    (its latest.pt); ValueError when the checkpoint has no validation history."""
    path = folder / "latest.pt"
    loaded = load_model(path)
    payload, config = loaded.payload, loaded.model.config
    if not payload.get("history"):
        raise ValueError(f"{path}: has no validation history (not a trainer checkpoint)")
    return f"{payload['variant'].upper()} ({folder.name})", {
        "history": payload["history"],
        "variant": payload["variant"],
        "preset": payload["preset"],
        "params": loaded.model.num_parameters(),
        "mask_aware": config.mask_aware,
        "condition_on_current": config.condition_on_current,
        "run": str(folder),
    }


def training_table(result: dict[str, Any]) -> str:
    """The Markdown table of a training-run comparison."""
    step, minutes = result["common_step"], result["common_minutes"]
    lines = [
        f"| run | params | steps | minutes | best val NLL | val NLL at step {step} "
        f"| val NLL at {minutes:.1f} min |",
        "|---|---|---|---|---|---|---|",
    ]
    for label, run in result["runs"].items():
        lines.append(
            f"| {label} | {run['params']:,} | {run['steps']} | {run['minutes']:.1f} | "
            f"{run['best_val_nll']:.2f} | {cell(run['val_nll_at_common_step'], 2)} | "
            f"{cell(run['val_nll_at_common_minutes'], 2)} |"
        )
    return "\n".join(lines)
