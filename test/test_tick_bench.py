"""``bench --only tick`` pieces without a node: the summary of what the probe saw, the busy-loop
load, the stamp of a serialized message."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from rclpy.serialization import serialize_message
from std_msgs.msg import Header

from graph_motion_glow_ros.core.processes import ProcessStats, busy_processes
from graph_motion_glow_ros.ros import conversions
from graph_motion_glow_ros.ros.tick_bench import Timings, cloud_height_of, stamp_of, tick_summary

MS = 1_000_000


def diagnostics(
    skipped_ticks: int, skipped_frames: int, degraded: int, missed: int = 0
) -> dict[str, str]:
    return {
        "skipped_ticks": str(skipped_ticks),
        "skipped_frames": str(skipped_frames),
        "missed_frames": str(missed),
        "degraded_ticks": str(degraded),
        "num_futures": "8",
        "inference_ms_mean": "20.0",
        "inference_ms_max": "30.0",
        "input_rate_hz": "200.0",
        "completion_rate_hz": "198.0",
        "completion_ms_mean": str(2.0 + degraded),
        "completion_ms_max": str(5.0 * (1 + degraded)),
        "futures_ms_mean": "18.0",
        "futures_ms_max": str(30.0 + degraded),
        "model_id": "m",
    }


def test_the_summary_counts_frames_completed_and_work_skipped_during_the_run() -> None:
    seen = Timings()
    seen.sent = {i * 5 * MS for i in range(200)}
    # one completion of an earlier frame
    seen.completed = {i * 5 * MS for i in range(198)} | {10**12}
    seen.completion_ms = list(np.linspace(1.0, 9.0, 199))
    seen.received_ms = list(np.linspace(0.5, 4.5, 199))
    seen.futures_ms = [20.0 + i % 5 for i in range(20)]
    seen.futures_at = [i * 0.05 for i in range(20)]
    seen.futures_k = [8 if i % 4 else 4 for i in range(20)]  # every 4th tick degraded to K = 4
    seen.diagnostics = [
        (0.5, diagnostics(3, 10, 1, 5)),
        (2.5, diagnostics(3, 12, 2, 9)),
        (3.5, diagnostics(4, 12, 2, 9)),
    ]
    row = tick_summary(seen, started=1.0, ended=3.0)
    assert row["completed_fraction"] == pytest.approx(198 / 200) and row["frames_sent"] == 200
    assert row["p50_ms"] == pytest.approx(5.0) and row["max_ms"] == pytest.approx(9.0)
    # the same completions, to their reception in the middleware
    assert row["received_p50_ms"] == pytest.approx(2.5) and row["received_max_ms"] == 4.5
    assert row["futures_p50_ms"] == pytest.approx(22.0) and row["futures_max_ms"] == 24.0
    assert row["futures_interval_p99_ms"] == pytest.approx(50.0) and row["ticks"] == 20
    # during, not before
    assert (row["skipped"], row["skipped_frames"], row["degraded"]) == (1, 2, 1)
    assert row["missed_frames"] == 4
    assert row["completion_rate_hz"] == 198.0 and row["min_num_futures"] == 8
    # the node's own arrival -> publication times, over the windows inside the run
    assert row["node_completion_ms_mean"] == 4.0 and row["node_completion_ms_max"] == 15.0
    # the futures that came with all K samples, and the futures lane's own times
    assert row["futures_full_k"] == 8 and row["futures_full_fraction"] == 0.75
    assert row["futures_full_max_ms"] == 24.0 and row["futures_full_p50_ms"] == pytest.approx(22.0)
    assert row["futures_lane_ms_mean"] == 18.0 and row["futures_lane_ms_max"] == 32.0


def test_no_diagnostics_during_the_run_is_an_error() -> None:
    with pytest.raises(RuntimeError, match="no diagnostics"):
        tick_summary(Timings(), started=1.0, ended=3.0)


def test_busy_processes_burn_cpu_for_the_block_only() -> None:
    with busy_processes(1) as processes:
        stats = ProcessStats(processes[0].pid)
        deadline = time.monotonic() + 10.0
        while stats.cpu_s() < 0.1 and time.monotonic() < deadline:  # a share of a busy machine
            time.sleep(0.05)
        assert stats.cpu_s() >= 0.1 and processes[0].poll() is None
        pid = processes[0].pid
    assert processes[0].poll() is not None
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)


def test_the_stamp_of_a_serialized_message_is_read_from_its_header() -> None:
    data = conversions.serialized_pose_array(1_700_000_000_123_456_789, "world", np.zeros((21, 3)))
    assert stamp_of(data) == 1_700_000_000_123_456_789


@pytest.mark.parametrize("frame_id", ["", "w", "world", "mocap_frame"])
def test_the_number_of_futures_is_read_from_a_serialized_samples_cloud(frame_id: str) -> None:
    header = Header(frame_id=frame_id, stamp=Time(sec=3, nanosec=7))
    for count in (0, 3, 8):
        cloud = conversions.future_samples_cloud(header, np.zeros((count, 4, 21, 3)))
        assert cloud_height_of(serialize_message(cloud)) == count
