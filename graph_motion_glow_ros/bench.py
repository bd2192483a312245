"""Benchmarks of the targets in docs/results.md on this machine (2 threads by default).

    python -m graph_motion_glow_ros.bench [--only sampling] [--json OUT.json] [--repeats 20]

Each part is a function ``(args) -> list of result rows`` registered in :data:`PARTS`; ``main``
runs the selected parts with ``--threads`` torch threads (default 2, the target machine), prints
one table per part and writes ``{part: rows}`` as JSON.

- ``sampling``: per-frame cost of autoregressive sampling (``MotionFlow.sample_step`` plus the
  history update, as in ``generate``) for every variant x preset at batch 1 and 8: the fast
  inference plan and the straightforward eager path of the same modules, median of ``--repeats``
  frames after warm-up, and the parameter count (``core.benchmarks``).
- ``training``: frames per second of forward + backward + Adam (``core.benchmarks``).
- ``tick``: the installed ``completer`` node as a separate process (``--threads`` torch threads)
  with ``--checkpoint`` (default: the bundled model, else an untrained realtime STMG), fed a real
  clip by this process as ``--marker-type`` markers (PoseArray or MarkerArray of
  ``--marker-mapping``) at ``--marker-rate`` for ``--duration`` s after ``--warmup``, with
  ``--load`` busy-loop processes beside it: per-frame completion latency (a frame's publication,
  its stamp, to the receipt of its completed pose: p50/p99/max) and the fraction of the frames
  completed, futures latency and interval, skipped ticks and frames, degraded ticks and inference
  times from the node's diagnostics, CPU % and RSS of the node (``/proc``) (``ros.tick_bench``).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch

from graph_motion_glow_ros import cli_arguments as cli
from graph_motion_glow_ros.cli_arguments import option
from graph_motion_glow_ros.core.benchmarks import Row, format_table, sampling_rows, training_rows
from graph_motion_glow_ros.core.model import VARIANTS
from graph_motion_glow_ros.ros import tick_bench

BENCH_THREADS = 2


@dataclass(frozen=True)
class Part:
    """One benchmark: ``run(args) -> rows`` and the columns its table prints."""

    run: Callable[[argparse.Namespace], list[Row]]
    columns: tuple[str, ...]
    description: str
    single: bool = False  # one row, written to the JSON as an object rather than a list


PARTS: dict[str, Part] = {
    "sampling": Part(
        lambda args: sampling_rows(
            args.skeleton, args.presets, args.variants, args.batches, args.repeats
        ),
        ("variant", "preset", "batch", "ms_per_frame", "eager_ms_per_frame", "speedup", "params"),
        "per-frame sampling cost, fast plan vs eager, every variant x preset at batch 1 and 8",
    ),
    "training": Part(
        lambda args: training_rows(
            args.skeleton,
            args.presets,
            args.variants,
            args.train_batch,
            args.train_window,
            args.train_repeats,
        ),
        ("variant", "preset", "batch", "window", "step_s", "frames_per_s", "params"),
        "training throughput: frames per second of forward + backward + Adam, "
        "every variant x preset",
    ),
    "tick": Part(
        tick_bench.bench_tick,
        (
            "model_source",
            "marker_type",
            "marker_rate_hz",
            "load_processes",
            "completed_fraction",
            "p50_ms",
            "p99_ms",
            "max_ms",
            "received_p99_ms",
            "futures_p99_ms",
            "futures_full_fraction",
            "futures_full_p99_ms",
            "ticks",
            "skipped",
            "skipped_frames",
            "missed_frames",
            "degraded",
            "min_num_futures",
            "cpu_percent",
            "rss_mb",
        ),
        "completer node end to end: every marker frame's publication -> its completed pose, "
        "K=8 x H=20 futures at 20 Hz",
        single=True,
    ),
}


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``bench``."""
    parser = argparse.ArgumentParser(prog="bench", description=__doc__.split("\n\n")[0])
    cli.add_options(parser, OPTIONS)
    training = parser.add_argument_group("training", "optimisation-step throughput")
    cli.add_options(training, TRAINING_OPTIONS)
    tick_bench.add_arguments(parser)
    return parser


# the options of build_parser, in the order of --help (the tick part's: ros.tick_bench)
OPTIONS = (
    option(
        "--only",
        "run only this part (repeatable); default: every part",
        choices=sorted(PARTS),
        action="append",
    ),
    cli.json_file("write the results to this JSON file"),
    option("--repeats", "timed runs per measurement (median)", type=int, default=20),
    option(
        "--presets",
        "model presets (names in config/models/ or YAML paths)",
        nargs="+",
        default=["realtime", "paper"],
    ),
    option("--variants", nargs="+", choices=VARIANTS, default=list(VARIANTS)),
    option("--batches", nargs="+", type=int, default=[1, 8]),
    option("--skeleton", "skeleton name or YAML path", default="bandai21"),
    option(
        "--threads",
        "torch threads (default 2: the target machine)",
        type=int,
        default=BENCH_THREADS,
    ),
)
TRAINING_OPTIONS = (
    option("--train-batch", "windows per step (default 16)", type=int, default=16),
    option("--train-window", "frames per window (default 40)", type=int, default=40),
    option("--train-repeats", "timed steps (median, default 3)", type=int, default=3),
)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmarks that ``argv`` selects and print or write their table; the exit status."""
    args = build_parser().parse_args(argv)
    if args.repeats < 1 or args.threads < 1:
        print("bench: --repeats and --threads must be >= 1", file=sys.stderr)
        return 2
    if args.duration <= 0 or args.warmup < 0 or args.marker_rate <= 0:
        print("bench: --duration and --marker-rate must be > 0, --warmup >= 0", file=sys.stderr)
        return 2
    previous_threads = torch.get_num_threads()
    torch.set_num_threads(args.threads)
    results: dict[str, list[Row] | Row] = {}
    try:
        for name in args.only or list(PARTS):
            part = PARTS[name]
            print(f"== {name}: {part.description} ({args.threads} threads)", flush=True)
            rows = part.run(args)
            print(format_table(rows, part.columns), flush=True)
            results[name] = rows[0] if part.single else rows
    finally:
        torch.set_num_threads(previous_threads)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
