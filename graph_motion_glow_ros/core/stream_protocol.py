"""The ``evaluate stream`` protocol as data: its default sample, its settings, the run of a set of
methods through :func:`~graph_motion_glow_ros.core.stream_eval.evaluate_performers`, and the
description its result carries (docs/evaluation.md)."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from graph_motion_glow_ros.core.completion import StreamingCompleter
from graph_motion_glow_ros.core.performer import Performer
from graph_motion_glow_ros.core.representation import Clip
from graph_motion_glow_ros.core.skeleton import Skeleton
from graph_motion_glow_ros.core.stream_eval import evaluate_performers

STREAM_SCENARIOS = tuple(
    f"{s}{p}" for p in ("", "/bursts", "/long") for s in ("RA", "LL", "RA+LL", "R4M")
)
# the sample of a stream evaluation, and the small one of a smoke test
STREAM_DEFAULTS = {
    "clips": 20,
    "scenarios": list(STREAM_SCENARIOS),
    "sweep_clips": 12,
    "futures_every": 5,
    "max_frames": 0,
}
QUICK_DEFAULTS = {
    "clips": 2,
    "scenarios": ["RA", "R4M/bursts"],
    "sweep_clips": 3,
    "futures_every": 10,
    "max_frames": 100,
}


def stream_defaults(quick: bool = False) -> dict[str, Any]:
    """Clips, scenarios, sweep clips, futures interval and frames per clip of a stream evaluation;
    ``quick``: the small setting of a smoke test (2 clips of at most 100 frames, RA and
    R4M/bursts, 3 sweep clips, futures every 10th tick)."""
    return {**STREAM_DEFAULTS, **(QUICK_DEFAULTS if quick else {})}


@dataclass(frozen=True)
class StreamProtocol:
    """How clips are streamed and scored: occlusion scenarios, performer bodies, seed, futures
    every n-th tick, warm-up frames, the clips' controls as cmd_vel or none, the input rate of the
    frame lane (0 = off), the yaw-rate steps of the turn test (core.turn_eval; none = off)."""

    scenarios: Sequence[str]
    bodies: Sequence[Performer]
    seed: int = 0
    futures_every: int = 5
    warmup: int = 10
    use_controls: bool = True
    input_rate_hz: float = 0.0
    turn_rates: Sequence[float] = ()

    def runs(self, clips: Sequence[Clip]) -> int:
        """The clip runs of one method: every body, scenario and clip."""
        return len(self.bodies) * len(self.scenarios) * len(clips)

    def run(
        self,
        methods: Mapping[str, StreamingCompleter],
        clips: Sequence[Clip],
        skeleton: Skeleton,
        calibrate: Sequence[str] = (),
        futures_without_cmd_vel: Sequence[str] = (),
        progress: Callable[[], Any] | None = None,
    ) -> dict[str, Any]:
        """``evaluate_performers`` of ``methods`` on ``clips`` under this protocol."""
        return evaluate_performers(
            methods,
            clips,
            self.scenarios,
            skeleton,
            self.bodies,
            seed=self.seed,
            futures_every=self.futures_every,
            warmup=self.warmup,
            use_controls=self.use_controls,
            calibrate=calibrate,
            progress=progress,
            futures_without_cmd_vel=futures_without_cmd_vel,
            input_rate_hz=self.input_rate_hz,
            turn_rates=self.turn_rates,
        )

    def description(self) -> dict[str, Any]:
        """The protocol as plain data, as a result's settings give it."""
        return {
            "scenarios": list(self.scenarios),
            "seed": self.seed,
            "futures_every": self.futures_every,
            "warmup_frames": self.warmup,
            "input_rate_hz": self.input_rate_hz,
            "turn_rates_rad_s": list(self.turn_rates),
            "controls": "clip controls as cmd_vel" if self.use_controls else "none",
            "performers": [
                {"name": b.name, "scale": b.scale, "jitter": b.jitter} for b in self.bodies
            ],
        }
