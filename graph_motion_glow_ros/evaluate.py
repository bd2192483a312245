"""Offline evaluation: the paper's tables, the live completion protocol, recorded bags.

Examples (one command each)::

    evaluate paper --data data/bandai_all.npz --checkpoints mg.pt smg.pt stmg.pt
        --json out/paper.json --plots out/
    evaluate stream --data data/bandai_all.npz --checkpoint stmg.pt --performer-scale 0.85 1 1.15
        --json out/stream.json
    evaluate bag --bag run1 --ground-truth run1_truth.npz --baseline-data data/bandai_all.npz
        --json out/bag.json
    evaluate training --runs runs/mg runs/smg runs/stmg --json out/nll.json --markdown out/nll.md
    evaluate futures-plot --data data/bandai_all.npz --json out/futures.json
        --out docs/img/futures.png

Definitions of every number: docs/evaluation.md.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path
from typing import Any

import torch
from tqdm import tqdm

from graph_motion_glow_ros import cli_arguments as cli
from graph_motion_glow_ros.cli_arguments import option
from graph_motion_glow_ros.core import (
    bag_eval,
    bag_reading,
    completer_parameters,
    future_plot,
    paper_eval,
)
from graph_motion_glow_ros.core.checkpoint import load_model
from graph_motion_glow_ros.core.completion import CompletionConfig, StreamingCompleter
from graph_motion_glow_ros.core.dataset import PreparedData, load_prepared
from graph_motion_glow_ros.core.evaluation_inputs import (
    attribution_note,
    commanded,
    future_clips,
    labelled_models,
    load_checked_models,
    read_scored_bag,
    read_stored_alphas,
    sample_clips,
)
from graph_motion_glow_ros.core.json_results import write_json
from graph_motion_glow_ros.core.masking import SCENARIOS, parse_scenario
from graph_motion_glow_ros.core.performer import performers
from graph_motion_glow_ros.core.representation import Clip
from graph_motion_glow_ros.core.skeleton import Skeleton
from graph_motion_glow_ros.core.stream_protocol import StreamProtocol, stream_defaults
from graph_motion_glow_ros.core.stream_report import stream_report
from graph_motion_glow_ros.core.stream_setup import build_stream_methods
from graph_motion_glow_ros.core.training import compare_runs
from graph_motion_glow_ros.core.training_report import training_run, training_table

LOG = logging.getLogger("evaluate")


class EvaluationError(ValueError):
    """A user-facing problem (bad file, bad argument); printed without a traceback."""


# --------------------------------------------------------------------------- shared helpers


def _load_data(path: Path) -> PreparedData:
    try:
        return load_prepared(path)
    except (OSError, ValueError) as exc:
        raise EvaluationError(str(exc)) from exc


def _clips(args: argparse.Namespace, data: PreparedData) -> list[Clip]:
    clips = data.clips_of(args.split)
    if not clips:
        raise EvaluationError(f"{args.data}: no clips in the {args.split} split")
    return clips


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
    clips = _clips(args, data)
    models = labelled_models(args.checkpoints, data, args.device, args.labels or ())
    started = time.perf_counter()
    with tqdm(total=len(models) * len(args.settings), desc="paper", disable=args.quiet) as bar:
        result = paper_eval.paper_evaluation(
            models,
            clips,
            data.skeleton,
            **cli.values(args, "sequences", "settings", "seed", "temperature", "batch_size"),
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
    checkpoints = {"model": args.checkpoint, "mg": args.mg_checkpoint}
    models = load_checked_models(checkpoints, data, args.device)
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
    try:
        return None if path is None else read_stored_alphas(path)
    except ValueError as exc:
        raise EvaluationError(str(exc)) from exc


def stream_settings(args: argparse.Namespace) -> None:
    """``--quick``: a small fixed setting for smoke tests (explicit options still win)."""
    for key, value in stream_defaults(args.quick).items():
        if getattr(args, key) is None:
            setattr(args, key, value)
    for scenario in args.scenarios:
        try:
            parse_scenario(scenario)
        except ValueError as exc:
            raise EvaluationError(str(exc)) from exc


def stream_config(args: argparse.Namespace) -> CompletionConfig:
    """The completer config of ``--completer-config`` with ``--seed``, ``--temperature`` and
    ``--num-futures`` where given."""
    config = completion_config(args.completer_config)
    config.seed = args.seed
    for key in ("temperature", "num_futures"):
        if getattr(args, key) is not None:
            setattr(config, key, getattr(args, key))
    return config


def run_stream(args: argparse.Namespace) -> int:
    """``evaluate stream``: the streaming completion figures; the exit status."""
    stream_settings(args)
    data = _load_data(args.data)
    clips = sample_clips(_clips(args, data), args.clips, args.seed, args.max_frames)
    clips = [commanded(c, args.cmd_vel_window, args.cmd_vel_ahead) for c in clips]
    config = stream_config(args)
    methods, described = stream_methods(args, data, config)
    flows = [m for m in ("model", "mg") if m in methods]
    protocol = StreamProtocol(
        args.scenarios,
        performers(args.performer_scale, args.proportion_jitter),
        **cli.values(args, "seed", "futures_every", "warmup"),
        use_controls=not args.no_controls,
        input_rate_hz=args.input_rate,
        turn_rates=args.turn_rates,
    )
    started = time.perf_counter()
    with tqdm(total=protocol.runs(clips), desc="stream", disable=args.quiet) as bar:
        result = protocol.run(
            methods,
            clips,
            data.skeleton,
            calibrate=flows,
            futures_without_cmd_vel=flows if args.futures_without_cmd_vel else (),
            progress=bar.update,
        )
    result["settings"] = {
        "data": str(args.data),
        "data_hash": data.content_hash,
        "split": args.split,
        "clips": [c.name for c in clips],
        "frames": int(sum(c.num_frames for c in clips)),
        "max_frames": args.max_frames,
        "cmd_vel_window_s": args.cmd_vel_window,
        "cmd_vel_ahead": args.cmd_vel_ahead,
        **protocol.description(),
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
    loaded = load_model(args.checkpoint, "cpu") if args.checkpoint is not None else None
    skeleton = loaded.skeleton if loaded is not None else Skeleton.load(args.skeleton)
    topics = (args.pose_topic, args.cloud_topic, args.future_topic)
    bag = read_scored_bag(
        args.bag, skeleton, topics, args.ground_truth, args.baseline_data, loaded
    )
    result = bag_eval.evaluate_track(
        bag.track, skeleton, bag.truth, args.fps, bag.mean_pose, bag.ridge, bag.futures
    )
    result["settings"] = {
        "bag": str(args.bag),
        **cli.values(args, "pose_topic", "cloud_topic", "future_topic"),
        "ground_truth": None if bag.truth is None else str(args.ground_truth),
        "nominal_fps": args.fps,
        "skeleton": skeleton.name,
    }
    if bag.truth is not None:
        result["settings"]["baselines"] = bag.baselines
    write_json(result, args.json)
    if args.plot is not None:
        bag_eval.plot_strip(bag.track, skeleton, args.plot, bag.truth)
    print(bag_eval.summary(result))
    return 0


# --------------------------------------------------------------------------- training


def run_training(args: argparse.Namespace) -> int:
    """``evaluate training``: the comparison of training runs; the exit status."""
    labels = args.labels or [None] * len(args.runs)
    if len(labels) != len(args.runs):
        raise EvaluationError("give one --labels entry per run")
    runs = {}
    for folder, label in zip(args.runs, labels):
        default_label, run = training_run(folder)
        runs[label or default_label] = run
    result = compare_runs(runs)
    write_json(result, args.json)
    table = training_table(result)
    if args.markdown is not None:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(table + "\n", encoding="utf-8")
    print(table)
    return 0


# --------------------------------------------------------------------------- futures plot


def run_futures_plot(args: argparse.Namespace) -> int:
    """``evaluate futures-plot``: K sampled futures beside the ground truth for test clips (by
    default the first turn and the first run); the exit status."""
    if not args.data.is_file():
        raise EvaluationError(
            f"{args.data} not found; make it with: prepare_data --bvh-dir "
            "../shared/data/bandai-namco-locomotion ../shared/data/bandai-namco-gestures "
            f"--out {args.data}"
        )
    data = _load_data(args.data)
    config = stream_config(args)
    completer = StreamingCompleter.from_checkpoint(args.checkpoint, config, device="cpu")
    clips = future_clips(data, args.clips, config.horizon, args.tick)
    note, with_cmd_vel = attribution_note(data), not args.without_cmd_vel
    scores = future_plot.plot_futures(completer, clips, args.out, note, with_cmd_vel)
    settings = {"data": str(args.data), "data_hash": data.content_hash, "split": "test"}
    settings.update(checkpoint=str(args.checkpoint or "bundled"), out=str(args.out))
    settings.update(cmd_vel=with_cmd_vel)
    write_json({"clips": scores, "settings": {**settings, "completion": vars(config)}}, args.json)
    for name, entry in scores.items():
        print(
            f"{name} (tick {entry['tick']}): ADE at {config.horizon / completer.fps:g} s, "
            f"min of K={config.num_futures} {entry['ade_min_cm']:.1f} cm, "
            f"mean of K {entry['ade_mean_cm']:.1f} cm, "
            f"zero velocity {entry['zero_velocity_ade_cm']:.1f} cm"
        )
    print(f"wrote {args.out}")
    return 0


# --------------------------------------------------------------------------- CLI


# the options of each subcommand, in the order of --help; OUTPUT ends every subcommand
TEMPERATURE = option(
    "--temperature", "futures temperature (default: the completer config's)", type=float
)
NUM_FUTURES = option(
    "--num-futures", "K sampled futures (default: the completer config's)", type=int
)
COMPLETER_CONFIG = option(
    "--completer-config",
    "completion parameters (default: the installed or source config/completer.yaml)",
    type=Path,
)
OUTPUT = (
    cli.json_file("write the results here", required=True),
    option(
        "--threads",
        "torch CPU threads (default: torch's; 1 is best for the small batches of 'stream' on a "
        "busy machine)",
        type=int,
    ),
    cli.QUIET,
)
PAPER = (
    cli.PREPARED_DATA,
    option("--checkpoints", "checkpoints, e.g. MG SMG STMG", required=True, nargs="+", type=Path),
    option("--labels", "one label per checkpoint (default: the variant)", nargs="+"),
    option("--plots", "folder for the footstep-curve PNGs", type=Path),
    option("--sequences", "sequences per condition", type=int, default=paper_eval.PAPER_SEQUENCES),
    option("--settings", "missing settings", nargs="+", default=list(paper_eval.PAPER_SETTINGS)),
    cli.split(),
    cli.SEED,
    option("--temperature", "sampling temperature", type=float, default=1.0),
    option("--batch-size", "sequences generated at once", type=int, default=150),
    cli.DEVICE,
)
STREAM_INPUTS = (
    cli.PREPARED_DATA,
    option("--checkpoint", "the completer's checkpoint (omit: baselines only)", type=Path),
    option("--mg-checkpoint", "an MG checkpoint run through the same completer", type=Path),
    cli.split("clips scored (choose settings on val, report on test)"),
    option(
        "--scenarios",
        f"occlusion scenarios (core.masking; e.g. {', '.join(SCENARIOS[1:6])}; default: RA LL "
        "RA+LL R4M, plain, /bursts and /long)",
        nargs="+",
    ),
    option("--clips", "clips drawn from the split (0 = all; default 20)", type=int),
    option("--futures-every", "sample futures every n-th tick (0 = never; default 5)", type=int),
    option(
        "--performer-scale",
        "performer body scales, each scored with every other setting equal (e.g. 0.85 1 1.15)",
        nargs="+",
        type=float,
        default=[1.0],
    ),
    option(
        "--proportion-jitter",
        "also score each scale with per-segment bone factors in 1 ± this (seeded per clip)",
        type=float,
        default=0.0,
    ),
    option(
        "--turn-rates",
        "turn test: per clip, every 20th tick, futures under cmd_vel yaw rates of ± each of these "
        "(rad/s) against a zero rate; the mean future's heading change at the horizon is "
        "reported against the commanded one (docs/evaluation.md)",
        nargs="+",
        type=float,
        default=[],
    ),
    option(
        "--futures-without-cmd-vel",
        "also stream the flow models without cmd_vel to score their futures on the estimated "
        "control",
        action="store_true",
    ),
)
STREAM_PROTOCOL = (
    TEMPERATURE,
    NUM_FUTURES,
    option(
        "--sweep-clips",
        "val clips on which the linear baseline's alphas are swept (0 = all; default 12)",
        type=int,
    ),
    option(
        "--no-baselines",
        "score only the flow model(s): no ridge sweep (e.g. to choose futures settings)",
        action="store_true",
    ),
    option("--max-frames", "score only the first n frames of each clip (0 = all)", type=int),
    option(
        "--ridge-alphas",
        "the linear baseline's alphas from this file (e.g. config/ridge_alphas.yaml or an earlier "
        "result) instead of a sweep on the val split",
        type=Path,
    ),
    option(
        "--quick",
        "a small smoke-test setting: 2 clips of at most 100 frames, RA and R4M/bursts, 3 sweep "
        "clips, futures every 10th tick (explicit options win)",
        action="store_true",
    ),
    option("--warmup", "frames skipped at the start of each clip", type=int, default=10),
    option(
        "--input-rate",
        "also complete every frame of the clips resampled to this marker rate (Hz), as the node's "
        "frame lane does, and score them against the resampled ground truth (0 = off)",
        type=float,
        default=0.0,
    ),
    option("--no-controls", "do not pass the clip's controls as cmd_vel", action="store_true"),
    option(
        "--cmd-vel-window",
        "cmd_vel of each frame = the clip's controls averaged over the latest this many seconds, "
        "a command without the stride's sway (0 = each frame's own control)",
        type=float,
        default=0.0,
    ),
    option(
        "--cmd-vel-ahead",
        "with --cmd-vel-window: average the controls of the next window instead, the command "
        "the clip's motion follows (a steered character's cmd_vel; it knows the root's path)",
        action="store_true",
    ),
    COMPLETER_CONFIG,
    cli.SEED,
    cli.DEVICE,
)
BAG = (
    option("--bag", "rosbag2 folder (mcap or sqlite3)", required=True, type=Path),
    option("--ground-truth", "npz written by replay --ground-truth", type=Path),
    option("--plot", "PNG strip of observed vs filled skeletons", type=Path),
    option("--pose-topic", default=bag_reading.POSE_TOPIC),
    option("--cloud-topic", default=bag_reading.CLOUD_TOPIC),
    option(
        "--future-topic",
        "sampled futures scored against the ground truth (skipped when the bag has none)",
        default=bag_reading.FUTURE_TOPIC,
    ),
    option(
        "--baseline-data", "prepared data: fit the linear baseline on its train split", type=Path
    ),
    option(
        "--checkpoint",
        "checkpoint: its skeleton, and its stored ridge ('ridge') for the linear baseline",
        type=Path,
    ),
    option("--skeleton", "skeleton name or YAML when no checkpoint is given", default="bandai21"),
    option("--fps", "nominal tick rate (gaps: intervals > 1.5 periods)", type=float, default=20.0),
)
TRAINING = (
    option("--runs", "train --out folders (latest.pt)", required=True, nargs="+", type=Path),
    option("--labels", "one label per run (default: variant and folder)", nargs="+"),
    option("--markdown", "also write the table here", type=Path),
)
FUTURES_PLOT = (
    option("--data", "prepared data file (.npz)", type=Path, default=Path("data/bandai_all.npz")),
    option("--checkpoint", "the completer's checkpoint (default: the bundled model)", type=Path),
    option(
        "--clips",
        "test clips by name (default: the first test turn and the first test run)",
        nargs="+",
    ),
    option(
        "--tick",
        "the frame t at which the futures are sampled, in every clip (default: each clip's "
        "middle, moved back so that the horizon fits)",
        type=int,
    ),
    TEMPERATURE,
    NUM_FUTURES,
    COMPLETER_CONFIG,
    cli.SEED,
    option(
        "--without-cmd-vel",
        "stream without cmd_vel: the futures hold the control the completer estimates (the "
        "model file's learned control), as a live user without one gets",
        action="store_true",
    ),
    option("--out", "the PNG", type=Path, default=Path("docs/img/futures.png")),
)
SUBCOMMANDS = {  # name: help, options, what runs it
    "paper": ("the paper's Tables I (footsteps) and II (bone lengths)", PAPER, run_paper),
    "stream": (
        "the live completion protocol offline, with baselines",
        STREAM_INPUTS + STREAM_PROTOCOL,
        run_stream,
    ),
    "bag": (
        "a rosbag2 of completed poses and clouds, optionally against ground truth",
        BAG,
        run_bag,
    ),
    "training": (
        "validation NLL of training runs at equal steps and wall time",
        TRAINING,
        run_training,
    ),
    "futures-plot": (
        "a picture of K sampled futures beside the ground truth (a test turn and run)",
        FUTURES_PLOT,
        run_futures_plot,
    ),
}


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``evaluate`` and its subcommands."""
    parser = argparse.ArgumentParser(
        prog="evaluate",
        description="evaluate: offline checks of trained models and "
        "recorded completions (docs/evaluation.md).",
    )
    commands = parser.add_subparsers(dest="command", required=True)
    for name, (help_text, options, run) in SUBCOMMANDS.items():
        sub = commands.add_parser(name, help=help_text)
        cli.add_options(sub, options + OUTPUT)
        sub.set_defaults(run=run)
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
