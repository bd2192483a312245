"""Train STMG, SMG or MG on prepared motion-capture data.

Examples::

    train --data data/bandai.npz --variant stmg --out runs/stmg --max-minutes 60 --mask-aware
    torchrun --nproc-per-node 4 -m graph_motion_glow_ros.train --data data/bandai.npz --out ddp
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import torch
import yaml

from graph_motion_glow_ros.core import distributed
from graph_motion_glow_ros.core.checkpoint import CheckpointError, file_sha256
from graph_motion_glow_ros.core.train_config import TrainConfig
from graph_motion_glow_ros.core.training import Trainer

if TYPE_CHECKING:
    from graph_motion_glow_ros.core.baselines import RidgeCompletion
    from graph_motion_glow_ros.core.dataset import PreparedData


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``train``."""
    parser = argparse.ArgumentParser(
        prog="train",
        description=(
            "train: fit an STMG / SMG / MG normalizing flow by maximum likelihood on a file made "
            "by prepare_data. Writes self-contained checkpoints (latest.pt, best.pt) to --out. "
            "Launch with torchrun for multi-GPU or multi-node training."
        ),
    )
    for add_arguments in (
        _add_data_arguments,
        _add_model_arguments,
        _add_run_arguments,
        _add_conditioning_arguments,
        _add_config_arguments,
        _add_hardware_arguments,
    ):
        add_arguments(parser)
    return parser


def _add_data_arguments(parser: argparse.ArgumentParser) -> None:
    """The prepared data, and export instead of training."""
    parser.add_argument(
        "--data", required=True, help="prepared data file (.npz from prepare_data)"
    )
    parser.add_argument(
        "--export-from",
        nargs="+",
        default=None,
        metavar="CKPT",
        help="do not train: export CKPT (e.g. OUT/best.pt) for inference to --export-to, with the "
        "linear regression fitted on the train split of --data stored beside the weights (the "
        "completer's linear expert and evaluate bag's baseline); several CKPTs (snapshots of one "
        "run, --snapshot-every) are exported with their weights averaged",
    )
    parser.add_argument(
        "--export-to", default=None, metavar="FILE", help="target of --export-from"
    )
    parser.add_argument(
        "--ridge-alphas",
        default=None,
        metavar="FILE",
        help="ridge strengths of the exported regression (evaluate stream's --ridge-alphas "
        "format), e.g. config/ridge_alphas.yaml, swept over the scored bodies (what the bundled "
        "model carries); default: a quick sweep on the val split of --data at its own body, whose "
        "strengths can be too weak for other bodies (docs/evaluation.md §2)",
    )
    parser.add_argument(
        "--expert-correction",
        default=None,
        metavar="FILE",
        help="with --export-from: also fit the linear expert's learned correction on the train "
        "split (settings in FILE, e.g. config/expert_correction.yaml; a few minutes on 2 cores) "
        "and store it in the exported file (docs/model.md §14)",
    )
    parser.add_argument(
        "--future-control",
        default=None,
        metavar="FILE",
        help="with --export-from: also fit the control that futures without cmd_vel hold, "
        "learned from the pose on the train split (settings in FILE, e.g. "
        "config/future_control.yaml; seconds), and store it in the exported file",
    )


def _add_model_arguments(parser: argparse.ArgumentParser) -> None:
    """The model variant and size preset."""
    parser.add_argument(
        "--variant", choices=["stmg", "smg", "mg"], default="stmg", help="model variant"
    )
    parser.add_argument(
        "--preset",
        default="realtime",
        help="model size preset in config/models/ (realtime, paper)",
    )


def _add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """The output folder, the run's length, how it starts, its seed."""
    parser.add_argument(
        "--out", default=None, help="output folder for checkpoints and the summary JSON"
    )
    parser.add_argument(
        "--max-minutes", type=float, default=None, help="stop after this wall time (minutes)"
    )
    parser.add_argument(
        "--steps", type=int, default=None, help="stop after this many optimisation steps"
    )
    parser.add_argument(
        "--resume", action="store_true", help="continue from OUT/latest.pt if it exists"
    )
    parser.add_argument(
        "--init-from",
        metavar="CKPT",
        help="warm start: take every weight of CKPT whose name and shape fit this model "
        "(fresh optimiser and step count)",
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="seed for initialisation, batches and masks"
    )


def _add_conditioning_arguments(parser: argparse.ArgumentParser) -> None:
    """What the model conditions on, and model-config overrides."""
    parser.add_argument(
        "--mask-aware",
        action="store_true",
        help="random occlusion of history markers with the mask as an input channel",
    )
    parser.add_argument(
        "--condition-on-current",
        action="store_true",
        help="also condition on the observed markers of the current frame (completion model)",
    )
    parser.add_argument(
        "--model-set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override one model-config key of the preset, e.g. num_steps=6 (repeatable)",
    )


def _add_config_arguments(parser: argparse.ArgumentParser) -> None:
    """The training YAML and overrides of its keys."""
    parser.add_argument("--config", default=None, help="training YAML (default config/train.yaml)")
    parser.add_argument(
        "--batch-size", type=int, default=None, help="override the global batch size"
    )
    parser.add_argument("--lr", type=float, default=None, help="override the learning rate")
    parser.add_argument(
        "--snapshot-every",
        type=int,
        default=None,
        help="also keep OUT/step<N>.pt every this many steps (to average at export)",
    )
    parser.add_argument(
        "--observed-joint-weight",
        type=float,
        default=None,
        help="weight (0-1) of the likelihood terms of the joints the current-frame condition "
        "sees (with --condition-on-current; 1 = the exact likelihood)",
    )
    parser.add_argument(
        "--target-noise-m",
        type=float,
        default=None,
        help="override the dequantisation noise std on poses (metres)",
    )


def _add_hardware_arguments(parser: argparse.ArgumentParser) -> None:
    """CPU threads, the device, the progress bar."""
    parser.add_argument(
        "--threads", type=int, default=None, help="torch CPU threads (default: all cores)"
    )
    parser.add_argument(
        "--device", default="auto", choices=["auto", "cpu", "cuda"], help="compute device"
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def parse_overrides(items: list[str]) -> dict[str, object]:
    """``["num_steps=6", "graph_scales=1x4,2x2"]`` →
    ``{"num_steps": 6, "graph_scales": "1x4,2x2"}`` (YAML values)."""
    overrides = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--model-set expects KEY=VALUE, got {item!r}")
        overrides[key.strip()] = yaml.safe_load(value)
    return overrides


def export(
    sources: list[str] | None,
    target: str | None,
    data_path: str,
    alphas_path: str | None = None,
    correction_path: str | None = None,
    future_control_path: str | None = None,
) -> int:
    """Inference-only copy of a checkpoint (or the average of several) with the ridge regression
    of the training split (alphas from ``alphas_path``, else swept at the data's own body), with
    ``correction_path`` (its settings) the ridge's learned correction and with
    ``future_control_path`` (its settings) the futures' learned control; what the source has
    of either is kept otherwise."""
    from graph_motion_glow_ros.core.checkpoint import export_inference_checkpoint, read_payload
    from graph_motion_glow_ros.core.dataset import load_prepared
    from graph_motion_glow_ros.core.evaluation_inputs import read_stored_alphas
    from graph_motion_glow_ros.core.stream_setup import fit_ridge

    if not sources or not target:
        print("train: error: --export-from and --export-to go together", file=sys.stderr)
        return 2
    try:
        for source in sources:
            if read_payload(source).get("data_hash") != file_sha256(data_path):
                raise ValueError(f"{source}: was not trained on {data_path} (data hash mismatch)")
        stored = None if alphas_path is None else read_stored_alphas(Path(alphas_path))
        data = load_prepared(data_path)
        ridge = fit_ridge(data, stored=stored)
        extra: dict = {"ridge": ridge.to_dict()}
        if correction_path is not None:
            extra["expert_correction"] = _fitted_correction(ridge, data, Path(correction_path))
        if future_control_path is not None:
            extra["future_control"] = _fitted_future_control(data, Path(future_control_path))
        exported = export_inference_checkpoint(sources, target, extra)
    except (CheckpointError, ValueError, FileNotFoundError) as exc:
        print(f"train: error: {exc}", file=sys.stderr)
        return 2
    logging.info(
        "exported %s (%s/%s, step %s) to %s",
        " + ".join(sources),
        exported["variant"],
        exported["preset"],
        exported.get("step"),
        target,
    )
    return 0


def _fitted_correction(ridge: RidgeCompletion, data: PreparedData, settings: Path) -> dict:
    """The linear expert's correction fitted on the train split of ``data`` with the settings
    of the YAML file ``settings``, as the model file stores it."""
    from tqdm import tqdm

    from graph_motion_glow_ros.core.expert_correction import (
        CorrectionConfig,
        correction_to_dict,
        fit_correction,
    )

    config = CorrectionConfig.from_mapping(yaml.safe_load(settings.read_text()) or {})
    with tqdm(total=config.steps, desc="expert correction", unit="step") as bar:

        def progress(step: int, loss: float) -> None:
            bar.update(1)
            if step % 100 == 0:
                bar.set_postfix(loss=f"{loss:.4f}")

        correction = fit_correction(ridge, data.clips_of("train"), data.skeleton, config, progress)
    return correction_to_dict(correction, config)


def _fitted_future_control(data: PreparedData, settings: Path) -> dict:
    """The futures' learned control fitted on the train split of ``data`` with the settings of
    the YAML file ``settings``, as the model file stores it."""
    from graph_motion_glow_ros.core.future_control import FutureControlConfig, fit_future_control

    config = FutureControlConfig.from_mapping(yaml.safe_load(settings.read_text()) or {})
    fitted = fit_future_control(data.clips_of("train"), data.skeleton, config)
    return fitted.to_dict()


def main(argv: list[str] | None = None) -> int:
    """Train, resume or export as ``argv`` says; the exit status."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="[train] %(message)s")
    if args.export_from or args.export_to:
        fitted = (args.ridge_alphas, args.expert_correction, args.future_control)
        return export(args.export_from, args.export_to, args.data, *fitted)
    if not args.out:
        print("train: error: --out is required when training", file=sys.stderr)
        return 2
    if args.threads:
        torch.set_num_threads(args.threads)
    try:
        overrides = parse_overrides(args.model_set)
        config = TrainConfig.load(
            args.config,
            batch_size=args.batch_size,
            learning_rate=args.lr,
            target_noise_m=args.target_noise_m,
            observed_joint_weight=args.observed_joint_weight,
            snapshot_every=args.snapshot_every,
            mask_aware=args.mask_aware or args.condition_on_current or None,
            condition_on_current=args.condition_on_current or None,
        )
        trainer = Trainer(
            args.data,
            args.out,
            args.variant,
            args.preset,
            config,
            seed=args.seed,
            device=args.device,
            resume=args.resume,
            model_overrides=overrides,
            init_from=args.init_from,
        )
    except (CheckpointError, ValueError, FileNotFoundError) as exc:
        print(f"train: error: {exc}", file=sys.stderr)
        return 2
    summary = trainer.train(
        max_steps=args.steps, max_minutes=args.max_minutes, progress=not args.quiet
    )
    distributed.shutdown()  # every rank done; a failed rank's error ends the run through torchrun
    summary.update(
        variant=args.variant,
        preset=args.preset,
        data_hash=trainer.data.sha256,
        seed=args.seed,
        mask_aware=config.mask_aware,
        condition_on_current=config.condition_on_current,
    )
    if trainer.is_main:
        (trainer.out_dir / "summary.json").write_text(json.dumps(summary, indent=2))
        logging.info("done: %s", json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
