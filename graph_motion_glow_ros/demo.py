"""The one-command demo: live completion of a bundled clip with an occlusion, recorded and checked.

1. start the installed ``completer`` (bundled model) and ``record`` as separate ROS 2 processes;
2. ``replay`` a bundled sample clip at 200 Hz with an occlusion scenario (default RA), writing its
   ground truth;
3. stop the recorder and the node, run ``evaluate bag`` on the recording against the ground truth;
4. print a short table (filled-joint error beside the hold-last and linear baselines, bone-length
   RMSE, end-to-end latency of every marker frame's completion: the node completes each frame on
   arrival, docs/ros.md) and write a picture of observed vs filled joints.

Every process runs in its own process group on a private ROS domain and is stopped at the end,
whatever happens.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from contextlib import ExitStack
from pathlib import Path
from typing import NamedTuple

from graph_motion_glow_ros.core.completion import BUNDLED_MODEL

PACKAGE = "graph_motion_glow_ros"
SAMPLES_DIR = Path(__file__).resolve().parent / "samples"
DEFAULT_CLIP = SAMPLES_DIR / "bandai_samples.npz"
TOPICS = [
    "/completer/completed_pose:geometry_msgs/msg/PoseArray",
    "/completer/completed_cloud:sensor_msgs/msg/PointCloud2",
    "/markers:geometry_msgs/msg/PoseArray",
    "/cmd_vel:geometry_msgs/msg/Twist",
    "/diagnostics:diagnostic_msgs/msg/DiagnosticArray",
]


def build_parser() -> argparse.ArgumentParser:
    """The demo's command line; its defaults are those of ``./run.sh demo``."""
    parser = argparse.ArgumentParser(
        prog="demo",
        description=(
            "demo: run the live completer on a bundled clip with occluded markers, record the "
            "outputs to a rosbag2, evaluate the recording against the clip's ground truth and "
            "print the figures."
        ),
    )
    parser.add_argument(
        "--clip", default=str(DEFAULT_CLIP), help="prepared .npz or .bvh clip to replay"
    )
    parser.add_argument(
        "--clip-name",
        default="dataset-2_walk-turn-left_active_022",
        help="clip inside a prepared .npz",
    )
    parser.add_argument(
        "--occlusion", default="RA", help="occlusion scenario, e.g. RA, LL, RA+LL, R4M, RA/bursts"
    )
    parser.add_argument(
        "--model", default="", help="checkpoint (default: the bundled realtime STMG)"
    )
    parser.add_argument(
        "--out", default="out/demo", help="output folder (bag, ground truth, JSON, picture)"
    )
    parser.add_argument("--rate", type=float, default=200.0, help="marker rate of the replay, Hz")
    return parser


def _executable(tool: str) -> list[str]:
    """The installed entry point, resolved like ``ros2 run``; falls back to ``python -m``."""
    try:
        from ament_index_python.packages import get_package_prefix

        path = Path(get_package_prefix(PACKAGE)) / "lib" / PACKAGE / tool
        if path.is_file() and os.access(path, os.X_OK):
            return [str(path)]
    except Exception:  # noqa: BLE001 - not installed through colcon: run the module
        pass
    return [sys.executable, "-m", f"{PACKAGE}.{tool}"]


class Process:
    """A child in its own process group, stopped (SIGINT, then SIGKILL) when the demo ends."""

    def __init__(self, name: str, argv: list[str], env: dict[str, str], log_dir: Path) -> None:
        self.name = name
        self.log_path = log_dir / f"{name}.log"
        self.log = open(self.log_path, "w", encoding="utf-8")
        self.popen = subprocess.Popen(
            argv, env=env, stdout=self.log, stderr=subprocess.STDOUT, start_new_session=True
        )

    def wait(self, timeout: float) -> int | None:
        try:
            return self.popen.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            return None

    def stop(self, timeout: float = 10.0) -> int:
        if self.popen.poll() is None:
            os.killpg(self.popen.pid, signal.SIGINT)
            if self.wait(timeout) is None:
                os.killpg(self.popen.pid, signal.SIGKILL)
                self.popen.wait()
        self.log.close()
        return self.popen.returncode

    def tail(self, lines: int = 15) -> str:
        self.log.flush()
        return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-lines:])

    def __enter__(self) -> "Process":
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["ROS_DOMAIN_ID"] = str(100 + os.getpid() % 100)
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _wait_for_line(process: Process, text: str, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if process.popen.poll() is not None:
            return False
        if text in process.log_path.read_text(errors="replace"):
            return True
        time.sleep(0.2)
    return False


class Outputs(NamedTuple):
    """The files a demo run writes below ``--out``."""

    logs: Path
    bag: Path
    truth: Path
    report: Path
    picture: Path


def _outputs(out: Path) -> Outputs:
    """A fresh ``out`` folder (an old one is removed) with its logs folder."""
    if out.exists():
        shutil.rmtree(out)
    (out / "logs").mkdir(parents=True)
    return Outputs(
        out / "logs",
        out / "bag",
        out / "ground_truth.npz",
        out / "evaluation.json",
        out / "completion.png",
    )


def _replay_arguments(args: argparse.Namespace, truth: Path) -> list[str]:
    """The ``replay`` command line: the clip with its occlusion, writing the ground truth."""
    replay_args = [
        "--clip",
        args.clip,
        "--occlusion",
        args.occlusion,
        "--rate",
        str(args.rate),
        "--ground-truth",
        str(truth),
        "--wait-for-subscribers",
        "2",
    ]
    return replay_args + (["--clip-name", args.clip_name] if args.clip_name else [])


def _complete_and_record(args: argparse.Namespace, outputs: Outputs, env: dict[str, str]) -> int:
    """The completer and the recorder while the clip is replayed; they are stopped whatever
    happens. The exit status (1: the completer did not start or the replay failed)."""
    node_args = ["--ros-args", "-p", f"model_path:={args.model}"] if args.model else []
    record_args = ["--output", str(outputs.bag), "--topics", *TOPICS]
    with ExitStack() as stack:
        completer = stack.enter_context(
            Process("completer", _executable("completer") + node_args, env, outputs.logs)
        )
        recorder = stack.enter_context(
            Process("record", _executable("record") + record_args, env, outputs.logs)
        )
        if not _wait_for_line(completer, "completing ", 60.0):
            print(f"[demo] the completer did not start:\n{completer.tail()}", file=sys.stderr)
            return 1
        replay = stack.enter_context(
            Process(
                "replay",
                _executable("replay") + _replay_arguments(args, outputs.truth),
                env,
                outputs.logs,
            )
        )
        code = replay.wait(timeout=600.0)
        if code != 0:
            print(f"[demo] replay failed ({code}):\n{replay.tail()}", file=sys.stderr)
            return 1
        time.sleep(1.0)  # the last ticks reach the recorder
        recorder.stop()
        completer.stop()
    return 0


def _evaluate_recording(args: argparse.Namespace, outputs: Outputs, env: dict[str, str]) -> int:
    """``evaluate bag`` on the recording against the ground truth; the exit status (0 or 1)."""
    evaluate = subprocess.run(
        _executable("evaluate")
        + [
            "bag",
            "--bag",
            str(outputs.bag),
            "--ground-truth",
            str(outputs.truth),
            "--json",
            str(outputs.report),
            "--plot",
            str(outputs.picture),
            "--checkpoint",
            args.model or str(BUNDLED_MODEL),
            "--quiet",
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    if evaluate.returncode != 0:
        print(
            f"[demo] evaluate bag failed:\n{evaluate.stdout}\n{evaluate.stderr}", file=sys.stderr
        )
        return 1
    return 0


def run(args: argparse.Namespace) -> int:
    """Replay, complete, record and evaluate as ``args`` say; the exit status."""
    outputs = _outputs(Path(args.out))
    env = _env()
    print(
        f"[demo] completer + record on ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}, replaying "
        f"{args.clip} with occlusion {args.occlusion}"
    )
    if _complete_and_record(args, outputs, env) or _evaluate_recording(args, outputs, env):
        return 1
    print_summary(json.loads(outputs.report.read_text()), args.occlusion)
    print(
        f"[demo] bag: {outputs.bag}\n[demo] picture: {outputs.picture}\n"
        f"[demo] figures: {outputs.report}"
    )
    return 0


def print_summary(result: dict, occlusion: str) -> None:
    """The demo's short table from the ``evaluate bag`` JSON."""
    truth = result.get("ground_truth", {})
    rows = [
        (
            f"filled-joint error, {occlusion} (cm, mean)",
            truth.get("model", {}).get("filled_error_cm_mean"),
        ),
        (
            "  hold-last-observed baseline (cm)",
            truth.get("hold_last", {}).get("filled_error_cm_mean"),
        ),
        ("  linear (ridge) baseline (cm)", truth.get("linear", {}).get("filled_error_cm_mean")),
        (
            "observed joints passed through, max error (cm)",
            truth.get("model", {}).get("passthrough_cm_max"),
        ),
        (
            "bone-length RMSE of completed poses (cm)",
            result.get("bone_lengths", {}).get("rmse_cm"),
        ),
        (
            "latency p99, marker frame -> its recorded completion (ms)",
            (result.get("latency_ms") or {}).get("p99"),
        ),
        ("completed poses recorded (one per marker frame)", result.get("timing", {}).get("ticks")),
        ("gaps between completions (> 1.5 model periods)", result.get("timing", {}).get("gaps")),
    ]
    width = max(len(name) for name, _ in rows)
    print()
    for name, value in rows:
        text = (
            "n/a"
            if value is None
            else (f"{value:.2f}" if isinstance(value, float) else str(value))
        )
        print(f"  {name:<{width}}  {text:>8}")
    print()


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` and run the demo; the exit status."""
    return run(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
