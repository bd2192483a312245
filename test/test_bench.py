"""The benchmark CLI (graph_motion_glow_ros/bench.py): the sampling part on a tiny preset, the tick
part for a few seconds against the installed completer node."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from ros_helpers import RosTool

from graph_motion_glow_ros import bench

TINY_PRESET = {
    "common": {
        "num_steps": 2,
        "lstm_hidden": 8,
        "graph_scales": [1, 2],
        "gcn_hidden": 2,
        "history_len": 3,
        "history_hidden": 4,
        "history_layers": 1,
        "history_features": 4,
        "temporal_kernel": 3,
    },
    "variants": {"stmg": {}, "smg": {}, "mg": {}},
}


def test_sampling_part_writes_one_row_per_variant_and_batch(tmp_path: Path, capsys) -> None:
    preset = tmp_path / "tiny.yaml"
    preset.write_text(yaml.safe_dump(TINY_PRESET))
    out = tmp_path / "results" / "bench.json"
    code = bench.main(
        [
            "--only",
            "sampling",
            "--json",
            str(out),
            "--repeats",
            "3",
            "--presets",
            str(preset),
            "--batches",
            "1",
            "2",
            "--threads",
            "1",
        ]
    )
    assert code == 0
    results = json.loads(out.read_text())
    assert set(results) == {"sampling"}
    rows = results["sampling"]
    assert [(r["variant"], r["batch"]) for r in rows] == [
        (v, b) for v in ("stmg", "smg", "mg") for b in (1, 2)
    ]
    for row in rows:
        assert row["preset"] == "tiny"
        assert row["ms_per_frame"] > 0 and row["eager_ms_per_frame"] > 0
        assert isinstance(row["params"], int) and row["params"] > 0
    assert rows[0]["params"] == rows[1]["params"]  # same model at both batch sizes
    assert_printed_table(capsys.readouterr().out, "sampling", rows)


def test_training_part_reports_frames_per_second_per_variant(tmp_path: Path, capsys) -> None:
    preset = tmp_path / "tiny.yaml"
    preset.write_text(yaml.safe_dump(TINY_PRESET))
    out = tmp_path / "bench.json"
    code = bench.main(
        [
            "--only",
            "training",
            "--json",
            str(out),
            "--presets",
            str(preset),
            "--threads",
            "1",
            "--train-batch",
            "4",
            "--train-window",
            "8",
            "--train-repeats",
            "2",
        ]
    )
    assert code == 0
    rows = json.loads(out.read_text())["training"]
    assert [r["variant"] for r in rows] == ["stmg", "smg", "mg"]
    for row in rows:
        assert row["frames_per_s"] > 0 and row["step_s"] > 0
        # frames predicted per step: every window frame after the 3-frame history of the tiny
        # preset
        assert abs(row["frames_per_s"] * row["step_s"] - 4 * (8 - 3)) < 1e-6
    assert_printed_table(capsys.readouterr().out, "training", rows)


def assert_printed_table(output: str, part: str, rows: list[dict]) -> None:
    """Under ``== part:`` the printed table has the part's columns as its header and one line per
    JSON row holding that row's values (floats to the 3 printed decimals)."""
    lines = output.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(f"== {part}:"))
    columns = list(bench.PARTS[part].columns)
    assert lines[start + 1].split() == columns
    body = lines[start + 2 : start + 2 + len(rows)]
    assert len(body) == len(rows)
    for line, row in zip(body, rows):
        cells = line.split()
        assert len(cells) == len(columns), line
        for column, cell in zip(columns, cells):
            value = row[column]
            if isinstance(value, float):
                assert float(cell) == pytest.approx(value, abs=5e-4), column
            else:
                assert cell == str(value), column


def test_bad_repeats_is_an_error(capsys) -> None:
    assert bench.main(["--repeats", "0"]) == 2
    assert "--repeats" in capsys.readouterr().err


TICK_KEYS = {
    "p50_ms",
    "p99_ms",
    "max_ms",
    "skipped",
    "ticks",
    "rss_mb",
    "cpu_percent",
    "inference_p99_ms",
    "model",
}


def test_tick_part_times_the_installed_completer_node(
    tmp_path: Path, ros_env: dict[str, str]
) -> None:
    out = tmp_path / "tick.json"
    args = [
        "--only",
        "tick",
        "--json",
        str(out),
        "--duration",
        "4",
        "--warmup",
        "1",
        "--threads",
        "1",
        "--domain-id",
        ros_env["ROS_DOMAIN_ID"],
        "--node-param",
        "seed:=3",
    ]
    with RosTool("bench", args, ros_env, installed=True) as tool:
        assert tool.wait(120.0) == 0, tool.stderr()
    tick = json.loads(out.read_text())["tick"]  # one object, not a list of rows
    assert TICK_KEYS <= set(tick)
    assert tick["model_source"] in ("bundled", "untrained")  # no --checkpoint
    if tick["model_source"] == "untrained":
        assert tick["model_id"].startswith("stmg-realtime") and "untrained" in tick["model"]
    # what ros2 run starts
    assert tick["node_command"].split()[0].endswith("lib/graph_motion_glow_ros/completer")
    assert tick["node_parameters"] == ["seed:=3"] and tick["node_command"].endswith("-p seed:=3")
    assert 0 < tick["p50_ms"] <= tick["p99_ms"] <= tick["max_ms"] < 1000
    # the middleware's reception comes before this process's callback, on the same clock
    assert 0 < tick["received_p50_ms"] <= tick["p50_ms"]
    assert tick["received_p99_ms"] <= tick["p99_ms"]
    assert tick["ticks"] + tick["skipped"] >= 0.7 * 4 * 20
    # at 200 Hz most ticks have a new frame (a broken input path extrapolates every one; a slow,
    # busy machine that delays the publisher's frames past a tick extrapolates a few: 9 of 68 seen)
    assert tick["extrapolated"] <= 0.3 * tick["ticks"]
    assert 0 < tick["cpu_percent"] < 250 and 50 < tick["rss_mb"] < 4000
    assert 0 < tick["inference_mean_ms"] <= tick["inference_p99_ms"] <= tick["inference_max_ms"]
    assert tick["input_rate_hz"] > 100
    assert "p99_ms" in tool.stderr()  # the printed table


def test_bad_tick_duration_is_an_error(capsys) -> None:
    assert bench.main(["--only", "tick", "--duration", "0"]) == 2
    assert "--duration" in capsys.readouterr().err
