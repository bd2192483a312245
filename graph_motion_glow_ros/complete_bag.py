"""``complete_bag``: complete a recorded bag of markers and cmd_vel offline, into a new bag.

    complete_bag --bag IN --out OUT [--params-file FILE] [--model MODEL.pt] [--seed N] [--two-pass]

Runs the completer node's own code (``ros.bag_completion``) over the bag's messages in receive-time
order, with the node's tick schedule on the bag's clock, as fast as the CPU allows, and writes the
node's output topics (``/completer/completed_pose``, ``/completer/completed_cloud``; with
``--futures`` also ``future/samples`` and ``future/mean``) to OUT, which ``evaluate bag`` reads
like a live recording. With ``completion_rate: input`` (the default) every marker frame is
completed, with its own stamp; with ``tick``, one frame per model period. The same bag, parameters
and seed give the same output. ``--two-pass`` blends a second, time-reversed completion into the
filled joints of the ticks (it implies ``completion_rate: tick``; docs/ros.md).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import torch
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from tqdm import tqdm

from graph_motion_glow_ros import cli_arguments as cli
from graph_motion_glow_ros.cli_arguments import option
from graph_motion_glow_ros.core.bag_source import (
    CMD_VEL,
    DEFAULT_TOPICS,
    MARKERS,
    InputBag,
    read_input_bag,
)
from graph_motion_glow_ros.core.completer_parameters import (
    COMPLETER_FILE,
    NODE_NAME,
    completion_config,
    parameter_defaults,
    read_completer_file,
)
from graph_motion_glow_ros.core.completion import ModelLoadError, StreamingCompleter
from graph_motion_glow_ros.core.marker_mapping import MarkerMapping
from graph_motion_glow_ros.ros.bag_completion import OUTPUT_TOPICS, BagCompletion, reverse_pass
from graph_motion_glow_ros.ros.recorder import BAG_VERSION

STORAGE = ("mcap", "sqlite3")
GAP_PERIODS = 1.5  # the second pass restarts after a gap longer than this many model periods


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``complete_bag``."""
    parser = argparse.ArgumentParser(
        prog="complete_bag",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n\n".join(__doc__.split("\n\n")[1:]),
    )
    cli.add_options(parser, OPTIONS)
    return parser


# the options of build_parser, in the order of --help
OPTIONS = (
    option("--bag", "input rosbag2 (mcap or sqlite3)", required=True, type=Path),
    option("--out", "output bag folder to create (must not exist)", required=True, type=Path),
    option(
        "--params-file",
        "completer parameter file (default: config/completer.yaml)",
        default=COMPLETER_FILE,
    ),
    option("--model", "checkpoint (overrides model_path; default: the bundled model)"),
    option("--seed", "random seed of the completer (overrides seed)", type=int),
    option("--markers-topic", "bag topic of the markers", default=DEFAULT_TOPICS[MARKERS]),
    option("--cmd-vel-topic", "bag topic of cmd_vel; '' = none", default=DEFAULT_TOPICS[CMD_VEL]),
    option("--namespace", "namespace of the output topics (like the node's)", default=""),
    option("--futures", "also sample and write the futures (slower)", action="store_true"),
    option(
        "--two-pass",
        "blend a time-reversed second completion into the filled joints (of the ticks: implies "
        "completion_rate tick)",
        action="store_true",
    ),
    option("--storage", "output storage (default mcap)", choices=STORAGE, default="mcap"),
    option("--threads", "torch CPU threads (default 1)", type=int, default=1),
    cli.json_file("write the summary (counts, speed, load) to this file"),
    cli.QUIET,
)


def output_topic(namespace: str, name: str) -> str:
    """``/<namespace>/completer/<name>``, as the node's private topics resolve."""
    return "/" + "/".join(part for part in (namespace.strip("/"), NODE_NAME, name) if part)


def load_inputs(
    args: argparse.Namespace,
) -> tuple[dict[str, Any], StreamingCompleter, MarkerMapping, InputBag]:
    """The completer's parameters (the file's, with ``--model`` and ``--seed`` over them), the
    completer, the marker mapping and the input bag; a bad file raises ModelLoadError, OSError or
    ValueError."""
    parameters = {**parameter_defaults(), **read_completer_file(args.params_file)}
    if args.model is not None:
        parameters["model_path"] = args.model
    if args.seed is not None:
        parameters["seed"] = args.seed
    if args.two_pass:  # the reconstruction is defined on model frames: one completion per tick
        parameters["completion_rate"] = "tick"
    completer = StreamingCompleter.from_checkpoint(
        parameters["model_path"] or None, completion_config(parameters), "cpu"
    )
    mapping = MarkerMapping.load(str(parameters["marker_mapping"]), completer.skeleton)
    bag = read_input_bag(args.bag, args.markers_topic, args.cmd_vel_topic or None)
    return parameters, completer, mapping, bag


def write_output_bag(args: argparse.Namespace, engine: BagCompletion) -> None:
    """The node's output topics of ``engine`` to ``--out`` (the futures with ``--futures``)."""
    typestore = get_typestore(Stores.ROS2_JAZZY)
    storage = StoragePlugin.MCAP if args.storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(args.out, version=BAG_VERSION, storage_plugin=storage) as writer:
        connections = {
            name: writer.add_connection(
                output_topic(args.namespace, topic), msgtype, typestore=typestore
            )
            for name, (topic, msgtype) in OUTPUT_TOPICS.items()
            if args.futures or name in ("pose", "cloud")
        }
        engine.write(lambda name, log_ns, data: writer.write(connections[name], log_ns, data))


def report(args: argparse.Namespace, result: dict[str, Any]) -> None:
    """One summary line on stderr; the summary as JSON to ``--json`` when given."""
    print(
        f"complete_bag: {result['markers']} marker frames ({result['frames']} completed on their "
        f"own), {result['ticks']} ticks of "
        f"{result['recording_s']:.1f} s completed and written in "
        f"{result['wall_s']:.2f} s ({result['real_time_factor']:.1f}x real time, CPU "
        f"{result['cpu_s']:.2f} s, load {result['load_average_1min']:.2f}) -> {args.out}",
        file=sys.stderr,
    )
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2))


def main(argv: list[str] | None = None) -> int:
    """Complete the bag and write the output bag; exit code 1 on a bad file, 0 when done."""
    args = build_parser().parse_args(argv)
    if args.out.exists():
        print(f"complete_bag: error: {args.out} already exists", file=sys.stderr)
        return 1
    torch.set_num_threads(max(1, args.threads))
    try:
        parameters, completer, mapping, bag = load_inputs(args)
    except (ModelLoadError, OSError, ValueError) as exc:
        print(f"complete_bag: error: {exc}", file=sys.stderr)
        return 1
    engine = BagCompletion(completer, mapping, parameters, futures=args.futures)
    started, cpu_started = time.perf_counter(), time.process_time()
    summary = engine.run(
        bag, lambda items: tqdm(items, desc="complete_bag", unit="msg", disable=args.quiet)
    )
    if args.two_pass:
        reverse_pass(completer, engine.ticks, int(GAP_PERIODS * engine.period_ns))
    completion_s = time.perf_counter() - started
    write_output_bag(args, engine)
    elapsed, cpu = time.perf_counter() - started, time.process_time() - cpu_started
    report(
        args,
        {
            "bag": str(args.bag),
            "out": str(args.out),
            "markers": summary.markers,
            "commands": summary.commands,
            "ticks": summary.ticks,
            "frames": summary.frames,
            "completion_rate": str(parameters["completion_rate"]),
            "counters": summary.counters,
            "recording_s": bag.duration_s,
            "completion_s": completion_s,
            "wall_s": elapsed,  # completion and writing (the bag read and the model load before)
            "cpu_s": cpu,
            "real_time_factor": bag.duration_s / max(elapsed, 1e-9),
            "load_average_1min": os.getloadavg()[0],
            "two_pass": args.two_pass,
            "futures": args.futures,
            "seed": int(parameters["seed"]),
            "model_id": completer.model_id,
        },
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
