"""Offline evaluation: the paper's tables, the live completion protocol, recorded bags.

Examples::

    evaluate paper --data data/bandai_all.npz --checkpoints mg.pt smg.pt stmg.pt --json
    out/paper.json --plots out/ evaluate stream --data data/bandai_all.npz --checkpoint stmg.pt
    --performer-scale 0.85 1 1.15 --json out/stream.json evaluate bag --bag run1 --ground-truth
    run1_truth.npz --baseline-data data/bandai_all.npz --json out/bag.json evaluate training --runs
    runs/mg runs/smg runs/stmg --json out/nll.json --markdown out/nll.md

Definitions of every number: docs/evaluation.md.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from tqdm import tqdm

from graph_motion_glow_ros.core import (
    bag_eval,
    bag_reading,
    completer_parameters,
    paper_eval,
)
from graph_motion_glow_ros.core.checkpoint import (
    CheckpointError,
    LoadedModel,
    load_model,
)
from graph_motion_glow_ros.core.completion import (
    CompletionConfig,
    StreamingCompleter,
)
from graph_motion_glow_ros.core.config_files import resolve_device
from graph_motion_glow_ros.core.dataset import PreparedData, load_prepared
from graph_motion_glow_ros.core.masking import SCENARIOS, parse_scenario
from graph_motion_glow_ros.core.performer import performers
from graph_motion_glow_ros.core.skeleton import Skeleton
from graph_motion_glow_ros.core.stream_eval import evaluate_performers, first_frames
from graph_motion_glow_ros.core.stream_report import cell as _cell
from graph_motion_glow_ros.core.stream_report import stream_report
from graph_motion_glow_ros.core.stream_setup import build_stream_methods
from graph_motion_glow_ros.core.training import compare_runs

LOG = logging.getLogger("evaluate")
STREAM_SCENARIOS = tuple(
    f"{s}{p}" for p in ("", "/bursts", "/long") for s in ("RA", "LL", "RA+LL", "R4M")
)
# evaluate stream options that --quick may change (None on the command line = take these)
STREAM_DEFAULTS = {
    "clips": 20,
    "scenarios": list(STREAM_SCENARIOS),
    "sweep_clips": 12,
    "futures_every": 5,
    "max_frames": 0,
}
BASELINES = ("hold_last", "const_velocity", "linear")


class EvaluationError(ValueError):
    """A user-facing problem (bad file, bad argument); printed without a traceback."""


# --------------------------------------------------------------------------- shared helpers


def _device(name: str) -> str:
    return str(resolve_device(name))


def _load_model(path: Path, device: str) -> LoadedModel:
    try:
        return load_model(path, device)
    except CheckpointError as exc:
        raise EvaluationError(str(exc)) from exc


def _load_data(path: Path) -> PreparedData:
    try:
        return load_prepared(path)
    except (OSError, ValueError) as exc:
        raise EvaluationError(str(exc)) from exc


def _check_compatible(loaded: LoadedModel, data: PreparedData) -> None:
    if loaded.skeleton.joints != data.skeleton.joints:
        raise EvaluationError(
            f"{loaded.path}: skeleton {loaded.skeleton.name!r} differs from the data's "
            f"{data.skeleton.name!r}"
        )
    fps = float(loaded.payload.get("fps", data.fps))
    if abs(fps - data.fps) > 1e-6:
        raise EvaluationError(
            f"{loaded.path}: trained at {fps:g} fps, the data is at {data.fps:g} fps"
        )


def json_ready(value: Any) -> Any:
    """Numpy arrays and scalars -> lists and Python numbers; NaN and infinities -> null."""
    if isinstance(value, dict):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_ready(value.tolist())
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, (np.integer, np.bool_)):
        return value.item()
    return value


def write_json(result: dict[str, Any], path: Path) -> None:
    """Write ``result`` as indented JSON (NaN refused), creating the folder."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(json_ready(result), indent=2, allow_nan=False) + "\n")


def completion_config(path: Path | None) -> CompletionConfig:
    """CompletionConfig from the completer's parameter file (its ``ros__parameters``)."""
    try:
        return completer_parameters.completion_config(
            completer_parameters.read_completer_file(path or "completer")
        )
    except (OSError, ValueError) as exc:
        raise EvaluationError(str(exc)) from exc


# --------------------------------------------------------------------------- paper


def run_paper(args: argparse.Namespace) -> int:
    """``evaluate paper``: the paper's offline tables; the exit status."""
    data = _load_data(args.data)
    clips = data.clips_of(args.split)
    if not clips:
        raise EvaluationError(f"{args.data}: no clips in the {args.split} split")
    labels = args.labels or []
    if labels and len(labels) != len(args.checkpoints):
        raise EvaluationError(f"{len(labels)} labels for {len(args.checkpoints)} checkpoints")
    device = _device(args.device)
    models: dict[str, LoadedModel] = {}
    for index, path in enumerate(args.checkpoints):
        loaded = _load_model(path, device)
        _check_compatible(loaded, data)
        label = labels[index] if labels else str(loaded.payload.get("variant", path.stem)).upper()
        if label in models:
            label = f"{label}-{index}"
        models[label] = loaded
    started = time.perf_counter()
    with tqdm(total=len(models) * len(args.settings), desc="paper", disable=args.quiet) as bar:
        result = paper_eval.paper_evaluation(
            models,
            clips,
            data.skeleton,
            sequences=args.sequences,
            settings=args.settings,
            seed=args.seed,
            temperature=args.temperature,
            batch_size=args.batch_size,
            progress=lambda label, setting: (
                bar.set_postfix_str(f"{label} {setting}"),
                bar.update(),
            ),
        )
    result["protocol"].update(
        data=str(args.data),
        data_hash=data.content_hash,
        split=args.split,
        seconds=round(time.perf_counter() - started, 1),
    )
    if result["crops"]["max_crops_per_clip"] > 1:
        LOG.warning(result["crops"]["note"])
    write_json(result, args.json)
    report = paper_eval.markdown_report(result)
    args.json.with_suffix(".md").write_text(report)
    if args.plots is not None:
        paper_eval.plot_footstep_curves(result, args.plots)
    print(report)
    return 0


# --------------------------------------------------------------------------- stream


def stream_methods(
    args: argparse.Namespace, data: PreparedData, config: CompletionConfig
) -> tuple[dict[str, StreamingCompleter], dict[str, Any]]:
    """The models of ``--checkpoint`` / ``--mg-checkpoint`` and the baselines as completers."""
    device = _device(args.device)
    models = {}
    for name, path in (("model", args.checkpoint), ("mg", args.mg_checkpoint)):
        if path is not None:
            models[name] = _load_model(path, device)
            _check_compatible(models[name], data)
    if args.no_baselines and not models:
        raise EvaluationError("--no-baselines needs --checkpoint or --mg-checkpoint")
    if not args.no_baselines:
        LOG.info(
            "fitting the linear baseline on the train split of %s, alphas on its val split",
            args.data,
        )
    return build_stream_methods(
        data, config, models, baselines=not args.no_baselines, scenarios=args.scenarios,
        sweep_clips=args.sweep_clips, seed=args.seed,
        stored_alphas=stored_alphas(args.ridge_alphas),
    )  # fmt: skip


def stored_alphas(path: Path | None) -> dict[str, Any] | None:
    """``--ridge-alphas``: a YAML/JSON with ``alphas`` and ``default_alpha``
    (config/ridge_alphas.yaml), or an ``evaluate stream`` result (``settings.methods.linear``)."""
    if path is None:
        return None
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
        data = data.get("settings", {}).get("methods", {}).get("linear", data)
        return {
            "alphas": data["alphas"],
            "default_alpha": data["default_alpha"],
            "sweep": {**(data.get("sweep") or {}), "from": str(path)},
        }
    except (OSError, yaml.YAMLError, AttributeError, KeyError, TypeError) as exc:
        raise EvaluationError(f"{path}: not a file of ridge alphas ({exc})") from exc


def stream_settings(args: argparse.Namespace) -> None:
    """``--quick``: a small fixed setting for smoke tests (explicit options still win)."""
    if args.quick:
        defaults = {
            "clips": 2,
            "scenarios": ["RA", "R4M/bursts"],
            "sweep_clips": 3,
            "futures_every": 10,
            "max_frames": 100,
        }
        for key, value in defaults.items():
            if getattr(args, key) is None:
                setattr(args, key, value)
    for key, value in STREAM_DEFAULTS.items():
        if getattr(args, key) is None:
            setattr(args, key, value)
    for scenario in args.scenarios:
        try:
            parse_scenario(scenario)
        except ValueError as exc:
            raise EvaluationError(str(exc)) from exc


def run_stream(args: argparse.Namespace) -> int:
    """``evaluate stream``: the streaming completion figures; the exit status."""
    stream_settings(args)
    data = _load_data(args.data)
    clips = data.clips_of(args.split)
    if not clips:
        raise EvaluationError(f"{args.data}: no clips in the {args.split} split")
    order = np.random.default_rng(args.seed).permutation(len(clips))
    clips = [clips[i] for i in sorted(order[: args.clips])] if args.clips else clips
    clips = [first_frames(c, args.max_frames) for c in clips]
    config = completion_config(args.completer_config)
    config.seed = args.seed
    for key in ("temperature", "num_futures"):
        if getattr(args, key) is not None:
            setattr(config, key, getattr(args, key))
    methods, described = stream_methods(args, data, config)
    flows = [m for m in ("model", "mg") if m in methods]
    bodies = performers(args.performer_scale, args.proportion_jitter)
    started = time.perf_counter()
    with tqdm(
        total=len(bodies) * len(args.scenarios) * len(clips), desc="stream", disable=args.quiet
    ) as bar:
        result = evaluate_performers(
            methods,
            clips,
            args.scenarios,
            data.skeleton,
            bodies,
            seed=args.seed,
            futures_every=args.futures_every,
            warmup=args.warmup,
            use_controls=not args.no_controls,
            calibrate=flows,
            progress=bar.update,
            futures_without_cmd_vel=flows if args.futures_without_cmd_vel else (),
        )
    result["settings"] = {
        "data": str(args.data),
        "data_hash": data.content_hash,
        "split": args.split,
        "clips": [c.name for c in clips],
        "frames": int(sum(c.num_frames for c in clips)),
        "max_frames": args.max_frames,
        "scenarios": list(args.scenarios),
        "seed": args.seed,
        "futures_every": args.futures_every,
        "warmup_frames": args.warmup,
        "controls": "none" if args.no_controls else "clip controls as cmd_vel",
        "performers": [{"name": b.name, "scale": b.scale, "jitter": b.jitter} for b in bodies],
        "completion": vars(config),
        "methods": described,
        "threads": torch.get_num_threads(),
        "seconds": round(time.perf_counter() - started, 1),
    }
    write_json(result, args.json)
    report = stream_report(result)
    args.json.with_suffix(".md").write_text(report + "\n")
    print(report)
    return 0


# --------------------------------------------------------------------------- bag


def run_bag(args: argparse.Namespace) -> int:
    """``evaluate bag``: the figures of a recorded completion bag; the exit status."""
    loaded = _load_model(args.checkpoint, "cpu") if args.checkpoint is not None else None
    skeleton = loaded.skeleton if loaded is not None else Skeleton.load(args.skeleton)
    track = bag_reading.read_completion_bag(
        args.bag, skeleton.num_joints, args.pose_topic, args.cloud_topic
    )
    truth = (
        bag_reading.load_ground_truth(args.ground_truth) if args.ground_truth is not None else None
    )
    mean_pose, ridge, source = None, None, ""
    if truth is not None:
        baseline_data = _load_data(args.baseline_data) if args.baseline_data is not None else None
        mean_pose, ridge, source = bag_eval.bag_baselines(
            skeleton, baseline_data, args.baseline_data, loaded
        )
    futures = (
        bag_reading.read_future_bag(args.bag, skeleton.num_joints, args.future_topic)
        if truth is not None
        else None
    )
    result = bag_eval.evaluate_track(track, skeleton, truth, args.fps, mean_pose, ridge, futures)
    result["settings"] = {
        "bag": str(args.bag),
        "pose_topic": args.pose_topic,
        "cloud_topic": args.cloud_topic,
        "future_topic": args.future_topic,
        "ground_truth": None if truth is None else str(args.ground_truth),
        "nominal_fps": args.fps,
        "skeleton": skeleton.name,
    }
    if truth is not None:
        result["settings"]["baselines"] = source
    write_json(result, args.json)
    if args.plot is not None:
        bag_eval.plot_strip(track, skeleton, args.plot, truth)
    print(bag_eval.summary(result))
    return 0


def run_training(args: argparse.Namespace) -> int:
    """``evaluate training``: the comparison of training runs; the exit status."""
    labels = args.labels or [None] * len(args.runs)
    if len(labels) != len(args.runs):
        raise EvaluationError("give one --labels entry per run")
    runs = {}
    for folder, label in zip(args.runs, labels):
        path = folder / "latest.pt"
        loaded = load_model(path)
        payload, config = loaded.payload, loaded.model.config
        if not payload.get("history"):
            raise EvaluationError(f"{path}: has no validation history (not a trainer checkpoint)")
        runs[label or f"{payload['variant'].upper()} ({folder.name})"] = {
            "history": payload["history"],
            "variant": payload["variant"],
            "preset": payload["preset"],
            "params": loaded.model.num_parameters(),
            "mask_aware": config.mask_aware,
            "condition_on_current": config.condition_on_current,
            "run": str(folder),
        }
    result = compare_runs(runs)
    write_json(result, args.json)
    table = training_table(result)
    if args.markdown is not None:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(table + "\n", encoding="utf-8")
    print(table)
    return 0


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
            f"{run['best_val_nll']:.2f} | {_cell(run['val_nll_at_common_step'], 2)} | "
            f"{_cell(run['val_nll_at_common_minutes'], 2)} |"
        )
    return "\n".join(lines)


# --------------------------------------------------------------------------- CLI


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``evaluate`` and its subcommands."""
    parser = argparse.ArgumentParser(
        prog="evaluate",
        description="evaluate: offline checks of trained models and "
        "recorded completions (docs/evaluation.md).",
    )
    commands = parser.add_subparsers(dest="command", required=True)

    def common(sub: argparse.ArgumentParser) -> None:
        sub.add_argument("--json", required=True, type=Path, help="write the results here")
        sub.add_argument(
            "--threads",
            type=int,
            help="torch CPU threads (default: torch's; 1 is best for "
            "the small batches of 'stream' on a busy machine)",
        )
        sub.add_argument("--quiet", action="store_true", help="no progress bar")

    paper = commands.add_parser(
        "paper", help="the paper's Tables I (footsteps) and II (bone lengths)"
    )
    paper.add_argument("--data", required=True, type=Path, help="prepared data file (.npz)")
    paper.add_argument(
        "--checkpoints", required=True, nargs="+", type=Path, help="checkpoints, e.g. MG SMG STMG"
    )
    paper.add_argument(
        "--labels", nargs="+", help="one label per checkpoint (default: the variant)"
    )
    paper.add_argument("--plots", type=Path, help="folder for the footstep-curve PNGs")
    paper.add_argument(
        "--sequences", type=int, default=paper_eval.PAPER_SEQUENCES, help="sequences per condition"
    )
    paper.add_argument(
        "--settings", nargs="+", default=list(paper_eval.PAPER_SETTINGS), help="missing settings"
    )
    paper.add_argument("--split", default="test", choices=("train", "val", "test"))
    paper.add_argument("--seed", type=int, default=0)
    paper.add_argument("--temperature", type=float, default=1.0, help="sampling temperature")
    paper.add_argument("--batch-size", type=int, default=150, help="sequences generated at once")
    paper.add_argument("--device", default="auto", help="auto, cpu or cuda")
    common(paper)
    paper.set_defaults(run=run_paper)

    stream = commands.add_parser(
        "stream", help="the live completion protocol offline, with baselines"
    )
    stream.add_argument("--data", required=True, type=Path, help="prepared data file (.npz)")
    stream.add_argument(
        "--checkpoint", type=Path, help="the completer's checkpoint (omit: baselines only)"
    )
    stream.add_argument(
        "--mg-checkpoint", type=Path, help="an MG checkpoint run through the same completer"
    )
    stream.add_argument(
        "--split",
        default="test",
        choices=("train", "val", "test"),
        help="clips scored (choose settings on val, report on test)",
    )
    stream.add_argument(
        "--scenarios",
        nargs="+",
        help=f"occlusion scenarios (core.masking; e.g. {', '.join(SCENARIOS[1:6])}; "
        "default: RA LL RA+LL R4M, plain, /bursts and /long)",
    )
    stream.add_argument(
        "--clips", type=int, help="clips drawn from the split (0 = all; default 20)"
    )
    stream.add_argument(
        "--futures-every", type=int, help="sample futures every n-th tick (0 = never; default 5)"
    )
    stream.add_argument(
        "--performer-scale",
        nargs="+",
        type=float,
        default=[1.0],
        help="performer body scales, each scored with every other setting equal "
        "(e.g. 0.85 1 1.15)",
    )
    stream.add_argument(
        "--proportion-jitter",
        type=float,
        default=0.0,
        help="also score each scale with per-segment bone factors in 1 ± this (seeded per clip)",
    )
    stream.add_argument(
        "--futures-without-cmd-vel",
        action="store_true",
        help="also stream the flow models without cmd_vel to score their futures on the "
        "estimated control",
    )
    stream.add_argument(
        "--temperature", type=float, help="futures temperature (default: the completer config's)"
    )
    stream.add_argument(
        "--num-futures", type=int, help="K sampled futures (default: the completer config's)"
    )
    stream.add_argument(
        "--sweep-clips",
        type=int,
        help="val clips on which the linear baseline's alphas are swept (0 = all; default 12)",
    )
    stream.add_argument(
        "--no-baselines",
        action="store_true",
        help="score only the flow model(s): no ridge sweep (e.g. to choose futures settings)",
    )
    stream.add_argument(
        "--max-frames", type=int, help="score only the first n frames of each clip (0 = all)"
    )
    stream.add_argument(
        "--ridge-alphas",
        type=Path,
        help="the linear baseline's alphas from this file (e.g. config/ridge_alphas.yaml or an "
        "earlier result) instead of a sweep on the val split",
    )
    stream.add_argument(
        "--quick",
        action="store_true",
        help="a small smoke-test setting: 2 clips of at most 100 frames, RA and R4M/bursts, 3 "
        "sweep clips, futures every 10th tick (explicit options win)",
    )
    stream.add_argument(
        "--warmup", type=int, default=10, help="frames skipped at the start of each clip"
    )
    stream.add_argument(
        "--no-controls", action="store_true", help="do not pass the clip's controls as cmd_vel"
    )
    stream.add_argument(
        "--completer-config",
        type=Path,
        help="completion parameters (default: the installed or source config/completer.yaml)",
    )
    stream.add_argument("--seed", type=int, default=0)
    stream.add_argument("--device", default="auto", help="auto, cpu or cuda")
    common(stream)
    stream.set_defaults(run=run_stream)

    bag = commands.add_parser(
        "bag", help="a rosbag2 of completed poses and clouds, optionally against ground truth"
    )
    bag.add_argument("--bag", required=True, type=Path, help="rosbag2 folder (mcap or sqlite3)")
    bag.add_argument("--ground-truth", type=Path, help="npz written by replay --ground-truth")
    bag.add_argument("--plot", type=Path, help="PNG strip of observed vs filled skeletons")
    bag.add_argument("--pose-topic", default=bag_reading.POSE_TOPIC)
    bag.add_argument("--cloud-topic", default=bag_reading.CLOUD_TOPIC)
    bag.add_argument(
        "--future-topic",
        default=bag_reading.FUTURE_TOPIC,
        help="sampled futures scored against the ground truth (skipped when the bag has none)",
    )
    bag.add_argument(
        "--baseline-data",
        type=Path,
        help="prepared data: fit the linear baseline on its train split",
    )
    bag.add_argument(
        "--checkpoint",
        type=Path,
        help="checkpoint: its skeleton, and its stored ridge ('ridge') for the linear baseline",
    )
    bag.add_argument(
        "--skeleton", default="bandai21", help="skeleton name or YAML when no checkpoint is given"
    )
    bag.add_argument(
        "--fps", type=float, default=20.0, help="nominal tick rate (gaps: intervals > 1.5 periods)"
    )
    common(bag)
    bag.set_defaults(run=run_bag)

    training = commands.add_parser(
        "training", help="validation NLL of training runs at equal steps and wall time"
    )
    training.add_argument(
        "--runs", required=True, nargs="+", type=Path, help="train --out folders (latest.pt)"
    )
    training.add_argument(
        "--labels", nargs="+", help="one label per run (default: variant and folder)"
    )
    training.add_argument("--markdown", type=Path, help="also write the table here")
    common(training)
    training.set_defaults(run=run_training)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the ``evaluate`` subcommand that ``argv`` names; the exit status."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="[evaluate] %(message)s")
    if args.threads:
        torch.set_num_threads(args.threads)
    try:
        return args.run(args)
    except (EvaluationError, ValueError, FileNotFoundError) as exc:
        print(f"evaluate: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
