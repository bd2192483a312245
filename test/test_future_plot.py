"""``core.future_plot`` and ``evaluate futures-plot``: K sampled futures beside the ground truth,
drawn from the tiny real checkpoint on a real turn and run (the figure's size, the scores'
consistency, tick checks, the command's outputs and its message when the data is missing)."""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from graph_motion_glow_ros import evaluate
from graph_motion_glow_ros.core import future_plot
from graph_motion_glow_ros.core.completion import CompletionConfig, StreamingCompleter
from graph_motion_glow_ros.core.dataset import PreparedData, save_prepared
from graph_motion_glow_ros.core.representation import Clip, to_world
from graph_motion_glow_ros.core.skeleton import Skeleton

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def png_size(path: Path) -> tuple[int, int]:
    """(width, height) of a PNG from its IHDR chunk."""
    head = path.read_bytes()[:24]
    assert head[:8] == PNG_SIGNATURE and head[12:16] == b"IHDR"
    return struct.unpack(">II", head[16:24])


@pytest.fixture(scope="module")
def completer(tiny_checkpoint: Path) -> StreamingCompleter:
    config = CompletionConfig(num_futures=4, num_candidates=4, traced=False)
    return StreamingCompleter.from_checkpoint(tiny_checkpoint, config, device="cpu")


def future_clip(clip: Clip, horizon: int) -> future_plot.FutureClip:
    tick = future_plot.default_tick(clip.num_frames, horizon)
    return future_plot.FutureClip(clip.name, to_world(clip), clip.controls, tick)


def test_plot_of_a_turn_and_a_run(
    completer: StreamingCompleter, fixture_clips: list[Clip], tmp_path: Path
) -> None:
    chosen = [c for c in fixture_clips if "turn" in c.name or "run" in c.name]
    clips = [future_clip(c, completer.config.horizon) for c in chosen]
    path = tmp_path / "figures" / "futures.png"
    summary = future_plot.plot_futures(completer, clips, path, note="test data")
    assert png_size(path) == (
        round(future_plot.COLUMN_INCHES * len(clips) * future_plot.DPI),
        round(future_plot.FIGURE_INCHES_HIGH * future_plot.DPI),
    )
    assert list(summary) == [c.name for c in clips]
    for clip, scores in zip(clips, summary.values()):
        assert scores["tick"] == clip.tick
        assert all(math.isfinite(scores[k]) for k in scores)
        assert 0 < scores["ade_min_cm"] <= scores["ade_mean_cm"]
        assert scores["zero_velocity_ade_cm"] > 0


def test_futures_at_the_tick(completer: StreamingCompleter, fixture_clips: list[Clip]) -> None:
    clip = future_clip(fixture_clips[0], completer.config.horizon)
    futures = future_plot.sample_at_tick(completer, clip.world, clip.controls, clip.tick)
    config = completer.config
    assert futures.shape == (config.num_futures, config.horizon, clip.world.shape[1], 3)
    assert np.isfinite(futures).all()
    estimated = future_plot.sample_at_tick(completer, clip.world, None, clip.tick)  # no cmd_vel
    assert estimated.shape == futures.shape and np.isfinite(estimated).all()
    assert not np.allclose(estimated, futures)  # another control held
    with pytest.raises(ValueError, match="horizon"):
        future_plot.sample_at_tick(
            completer, clip.world, clip.controls, len(clip.world) - config.horizon
        )


def test_errors_of_known_futures() -> None:
    truth = np.zeros((3, 2, 3))
    futures = np.stack([truth + [0.1, 0.0, 0.0], truth + [0.0, 0.3, 0.0]])
    scores = future_plot.future_errors(futures, truth, truth[0] + [0.0, 0.0, 0.5])
    assert scores == pytest.approx(
        {"ade_min_cm": 10.0, "ade_mean_cm": 20.0, "zero_velocity_ade_cm": 50.0}
    )


def test_default_tick_keeps_the_horizon_inside() -> None:
    assert future_plot.default_tick(86, 20) == 43
    assert future_plot.default_tick(30, 20) == 9
    with pytest.raises(ValueError, match="too short"):
        future_plot.default_tick(21, 20)


def test_clips_chosen_from_the_split(fixture_clips: list[Clip]) -> None:
    walk, run, turn = fixture_clips
    data = PreparedData([walk, run, turn], ["test", "test", "test"], Skeleton.load(), 20.0, "")
    assert [c.name for c in future_plot.choose_clips(data)] == [turn.name, run.name]
    assert future_plot.choose_clips(data, [walk.name]) == [walk]
    with pytest.raises(ValueError, match="not in the val split"):
        future_plot.choose_clips(data, [walk.name], split="val")
    only_walks = PreparedData([walk], ["test"], Skeleton.load(), 20.0, "")
    with pytest.raises(ValueError, match="no clip labelled walk-turn-left"):
        future_plot.choose_clips(only_walks)


def test_evaluate_futures_plot(
    tiny_checkpoint: Path, fixture_clips: list[Clip], tmp_path: Path, capsys: Any
) -> None:
    data = tmp_path / "clips.npz"
    source = {"attribution": "Bandai Namco Research Motion Dataset (CC BY-NC 4.0)"}
    save_prepared(data, fixture_clips, Skeleton.load(), source, ["test"] * len(fixture_clips))
    out, result = tmp_path / "futures.png", tmp_path / "futures.json"
    arguments = ["futures-plot", "--data", str(data), "--checkpoint", str(tiny_checkpoint)]
    arguments += ["--num-futures", "3", "--tick", "15", "--out", str(out), "--json", str(result)]
    assert evaluate.main(arguments) == 0
    written = json.loads(result.read_text())
    turn, run = fixture_clips[2].name, fixture_clips[1].name
    assert list(written["clips"]) == [turn, run] and written["clips"][turn]["tick"] == 15
    assert written["settings"]["completion"]["num_futures"] == 3 and out.is_file()
    assert f"{turn} (tick 15)" in capsys.readouterr().out
    assert written["settings"]["cmd_vel"] is True
    assert evaluate.main([*arguments, "--without-cmd-vel"]) == 0
    assert json.loads(result.read_text())["settings"]["cmd_vel"] is False


def test_evaluate_futures_plot_without_data(tmp_path: Path, capsys: Any) -> None:
    missing = tmp_path / "bandai_all.npz"
    arguments = ["futures-plot", "--data", str(missing), "--json", str(tmp_path / "f.json")]
    assert evaluate.main(arguments) == 2
    assert "prepare_data --bvh-dir" in capsys.readouterr().err
