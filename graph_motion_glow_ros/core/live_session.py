"""The live completer's bookkeeping, ROS-free: what the ``completer`` node decides.

A :class:`LiveSession` is fed integer-nanosecond stamps and numpy arrays and hands back jobs:

- :meth:`LiveSession.observe` keeps the newest observation of every joint with its stamp, detects
  stamps that run backwards (dropped) or jump against the receipt clock (bag loop, clock jump:
  resynchronise);
- :meth:`LiveSession.tick` (model rate, node clock) snapshots the current frame — joints older than
  ``staleness_s`` are missing, output stamps strictly increase — into a :class:`TickJob`, or skips
  the tick when ``tick_queue`` earlier ones are still running or waiting;
- :meth:`LiveSession.finish` replaces non-finite model output; it and
  :meth:`LiveSession.futures_done` (futures sampled on their own lane) adapt the futures budget
  (halve K after an overrun, grow it back one by one when there is slack);
- :meth:`LiveSession.diagnostics` reports the window since its previous call and the problem
  counters (:mod:`~.problems`).

The node converts messages, owns the timers and the worker thread and publishes; every decision
is here, unit-tested with synthetic stamps (test/test_live_session.py).
"""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from enum import IntEnum
from typing import Any

import numpy as np

from graph_motion_glow_ros.core.completion import TickResult
from graph_motion_glow_ros.core.futures_budget import FuturesBudget, Warn
from graph_motion_glow_ros.core.problems import COUNTED, InputProblem, WorkProblem

NEVER = np.iinfo(np.int64).min // 2  # stamp of a joint never observed
UNKNOWN_UNCERTAINTY_M = 1.0  # reported for a joint whose completion had to be replaced
MISSED_FRAMES_WARN = 0.01  # share of a second's input frames missed over which diagnostics warn
MISSED_FRAMES_MESSAGE = (
    "input frames missing by their stamps: dropped before the node (by the source, or by the "
    "middleware beyond input_depth while the node was busy)"
)


class Level(IntEnum):
    """Diagnostic levels (the values of diagnostic_msgs/DiagnosticStatus)."""

    OK = 0
    WARN = 1
    ERROR = 2
    STALE = 3


@dataclass
class SessionConfig:
    """The node's timing and budget parameters of the same names."""

    staleness_s: float = 0.05
    stamp_jump_s: float = 1.0
    cmd_vel_timeout_s: float = 0.5
    tick_budget: float = 0.8
    min_futures: int = 0
    tick_queue: int = 1
    completion_rate: str = "input"  # input: every frame on arrival; tick: one per model frame
    max_completion_rate_hz: float = 0.0  # above it every n-th frame is completed (0: no limit)
    completion_budget_ms: float = 10.0  # a later completion reduces the futures
    frame_batch: int = 16  # frames completed together at most; beyond, the oldest waiting drops

    @property
    def per_frame(self) -> bool:
        return self.completion_rate == "input"

    @classmethod
    def from_parameters(cls, values: Mapping[str, Any]) -> "SessionConfig":
        """The fields of ``values`` that are session settings (the node passes all its
        parameters)."""
        casts = {"int": int, "float": float, "str": str}
        return cls(
            **{f.name: casts[f.type](values[f.name]) for f in fields(cls) if f.name in values}
        )


@dataclass
class TickJob:
    """The observation of one tick, handed to the worker thread."""

    stamp_ns: int  # of the input frame it completes (extrapolated when no new frame came)
    frame_id: str
    positions: np.ndarray  # (V, 3) world metres, NaN = missing
    mask: np.ndarray  # (V,) bool, True = observed
    control: np.ndarray | None  # (3,) fresh cmd_vel, or None = estimate
    num_futures: int
    reset: bool  # resynchronise the completer before this tick
    generation: int = 0  # resynchronisations before it
    extrapolated: bool = False  # no new frame since the previous tick: its stamp extrapolated


@dataclass
class FrameJob:
    """One input frame to complete on arrival (the frame lane)."""

    stamp_ns: int  # the frame's own stamp
    frame_id: str
    positions: np.ndarray  # (V, 3) world metres, NaN = missing: this frame's markers only
    mask: np.ndarray  # (V,) bool, True = observed
    control: np.ndarray | None  # (3,) fresh cmd_vel, or None = estimate
    receipt_ns: int  # node clock at its arrival
    generation: int  # resynchronisations before it: a completer of another generation is stale
    arrival_s: float = 0.0  # monotonic seconds at its arrival (the latency's start)


@dataclass
class Outputs:
    """What a tick publishes, every value finite."""

    completed: np.ndarray  # (V, 3) world metres
    observed: np.ndarray  # (V,) bool
    uncertainty: np.ndarray  # (V,) metres
    futures: np.ndarray  # (K, H, V, 3)
    future_mean: np.ndarray  # (H, V, 3)


@dataclass
class Report:
    """One diagnostics status."""

    level: Level
    message: str
    values: dict[str, object]


def finite(values: np.ndarray, fill: float | np.ndarray = 0.0) -> np.ndarray:
    """Float copy of ``values`` with every non-finite entry replaced by ``fill`` (broadcast)."""
    values = np.asarray(values, dtype=np.float64)
    return np.where(np.isfinite(values), values, fill)


def sanitised(
    positions: np.ndarray, result: TickResult, last_completed: np.ndarray
) -> tuple[Outputs, int]:
    """(outputs, number of replaced values): a non-finite joint of ``result`` replaced by its
    observation (``positions`` (V, 3), NaN = missing) or else ``last_completed`` (V, 3), with
    uncertainty UNKNOWN_UNCERTAINTY_M; a non-finite future value by the completed pose."""
    completed = np.asarray(result.completed, dtype=np.float64)
    bad = ~np.isfinite(completed).all(axis=1)
    fallback = np.where(np.isfinite(positions), positions, last_completed)
    completed = np.where(bad[:, None], fallback, completed)
    uncertainty = np.where(bad, UNKNOWN_UNCERTAINTY_M, finite(result.uncertainty))
    futures = np.asarray(result.futures, dtype=np.float64)
    future_mean = np.asarray(result.future_mean, dtype=np.float64)
    replaced = int(bad.sum()) + int((~np.isfinite(futures)).sum())
    replaced += int((~np.isfinite(future_mean)).sum())
    futures = np.where(np.isfinite(futures), futures, completed)
    future_mean = np.where(np.isfinite(future_mean), future_mean, completed)
    observed = np.asarray(result.observed, dtype=bool)
    return Outputs(completed, observed, uncertainty, futures, future_mean), replaced


class _Window:
    """Counts and statistics since the previous diagnostics."""

    def __init__(self, started_s: float) -> None:
        self.started_s = started_s
        self.counts: Counter = Counter()
        self.inference_ms: list[float] = []
        self.observed: list[float] = []
        self.completion_ms: list[float] = []
        self.futures_ms: list[float] = []
        self.advances_ns: list[int] = []  # stamp advance of each stamped frame over the newest

    def missed_frames(self) -> int:
        """Frames absent from the input stream by its stamps: the periods (the median advance)
        that the window's advances span, less the frames that came (a stamp that is late by a
        fraction of a period and the next one's early advance cancel); 0 with fewer than 8."""
        if len(self.advances_ns) < 8:
            return 0
        advances = np.asarray(self.advances_ns, dtype=np.float64)
        return max(0, int(np.rint(advances.sum() / np.median(advances))) - len(advances))

    def values(self, now_s: float) -> dict[str, object]:
        """Rates (Hz) and times (ms) of the window, ending at monotonic ``now_s``."""
        elapsed = max(now_s - self.started_s, 1e-9)

        def mean(values: Sequence[float]) -> float:
            return float(np.mean(values)) if values else 0.0

        return {
            "input_rate_hz": self.counts["frames"] / elapsed,
            "tick_rate_hz": self.counts["ticks"] / elapsed,
            "completion_rate_hz": self.counts["completions"] / elapsed,
            "inference_ms_mean": mean(self.inference_ms),
            "inference_ms_max": max(self.inference_ms, default=0.0),
            "completion_ms_mean": mean(self.completion_ms),
            "completion_ms_max": max(self.completion_ms, default=0.0),
            "futures_ms_mean": mean(self.futures_ms),
            "futures_ms_max": max(self.futures_ms, default=0.0),
            "observed_fraction": mean(self.observed),
        }


@dataclass(frozen=True)
class HeldCommand:
    """The latest valid velocity command (3,) and its receipt time (node clock, ns)."""

    control: np.ndarray | None = None
    receipt_ns: int | None = None

    def fresh(self, now_ns: int, timeout_s: float) -> np.ndarray | None:
        """The command while younger than ``timeout_s``, else None (the estimate is used)."""
        if self.receipt_ns is None or now_ns - self.receipt_ns > timeout_s * 1e9:
            return None
        return self.control

    def age_s(self, now_ns: int) -> float:
        return float("inf") if self.receipt_ns is None else (now_ns - self.receipt_ns) / 1e9


class LiveSession:
    """Observation buffer, resynchronisation, tick snapshots, futures budget and diagnostics."""

    def __init__(
        self,
        num_joints: int,
        fps: float,
        max_futures: int,
        config: SessionConfig | None = None,
        model_id: str = "",
        warn: Warn | None = None,
        now_s: float = 0.0,
    ) -> None:
        self.num_joints = num_joints
        self.period_s = 1.0 / float(fps)
        self.config = config or SessionConfig()
        self.model_id = model_id
        self.warn: Warn = warn or (lambda kind, message: None)
        self.futures = FuturesBudget(max_futures, self.count, self.warn)
        self.counters: Counter = Counter()
        self._lock = threading.Lock()  # counters and window, shared with the worker thread
        self._window = _Window(now_s)
        self._predicted_only = False
        self._reported_errors = 0  # tick_errors at the previous diagnostics
        self._reset_pending = False
        self.generation = 0  # resynchronisations so far
        self._last_admitted_ns: int | None = None  # stamp of the last frame sent to the frame lane
        self.cmd_vel = HeldCommand()
        self._last_completed = np.zeros((num_joints, 3))
        self._forget()

    @property
    def num_futures(self) -> int:
        """The current K (:class:`FuturesBudget`)."""
        return self.futures.current

    # ------------------------------------------------------------ executor side

    def _forget(self) -> None:
        """Forget every observation (start-up and resynchronisation)."""
        self._positions = np.full((self.num_joints, 3), np.nan)
        self._joint_stamps = np.full(self.num_joints, NEVER, dtype=np.int64)
        self.frame_stamp_ns: int | None = None  # newest input frame
        self._frame_receipt_ns = 0
        self._frame_id = ""
        self._frame_completed = False
        self._output_stamp_ns = NEVER  # stamp of the last tick's outputs
        self._last_tick_ns: int | None = None  # forgotten too, so that one clock jump is one reset

    def count(self, problems: Mapping[str, int]) -> None:
        with self._lock:
            self.counters.update(problems)

    def _resynchronise(self, reason: str) -> None:
        self._forget()
        self._reset_pending = True
        self.generation += 1
        self._last_admitted_ns = None
        self.count({WorkProblem.RESETS: 1})
        self.warn(WorkProblem.RESETS, f"resynchronising: {reason}")

    def observe(
        self,
        stamp_ns: int,
        receipt_ns: int,
        positions: np.ndarray,
        mask: np.ndarray,
        frame_id: str = "",
        problems: Mapping[str, int] | None = None,
    ) -> bool:
        """One marker frame (positions (V, 3) metres, mask (V,)); False when dropped. A zero
        ``stamp_ns`` is replaced by the receipt time; ``problems`` are the parser's counts."""
        if problems:
            self.count(problems)
            self.warn("bad_input", f"bad marker input (made missing): {dict(problems)}")
        stamped = stamp_ns != 0
        if not stamped:
            stamp_ns = receipt_ns
            self.count({InputProblem.UNSTAMPED: 1})
            self.warn(InputProblem.UNSTAMPED, "markers without a stamp: using their receipt time")
        if self.frame_stamp_ns is not None and receipt_ns < self._frame_receipt_ns:
            # e.g. a bag played in a loop with /clock
            self._resynchronise("node clock jumped back")
        if self.frame_stamp_ns is not None:
            advance = stamp_ns - self.frame_stamp_ns
            drift = advance - (receipt_ns - self._frame_receipt_ns)
            if abs(drift) > self.config.stamp_jump_s * 1e9:
                self._resynchronise(f"input stamps jumped by {advance / 1e9:+.3f} s")
            elif advance < 0:
                self.count({InputProblem.OUT_OF_ORDER: 1})
                self.warn(
                    InputProblem.OUT_OF_ORDER,
                    f"dropped a marker frame {-advance / 1e9:.3f} s older than the newest",
                )
                return False
        advance = stamp_ns - (self.frame_stamp_ns or stamp_ns) if stamped else 0  # 0 when first
        self._positions[mask] = positions[mask]
        self._joint_stamps[mask] = stamp_ns
        if self.frame_stamp_ns is None or stamp_ns > self.frame_stamp_ns:
            self.frame_stamp_ns, self._frame_receipt_ns = stamp_ns, receipt_ns
            self._frame_completed = False
        self._frame_id = frame_id or self._frame_id
        with self._lock:
            self._window.counts["frames"] += 1
            if advance > 0:
                self._window.advances_ns.append(advance)
        return True

    def command(self, control: np.ndarray | None, receipt_ns: int) -> None:
        """A velocity command (3,) forward, left, yaw rate; None = invalid (counted, ignored)."""
        if control is None:
            self.count({InputProblem.CMD_VEL_INVALID: 1})
            self.warn(InputProblem.CMD_VEL_INVALID, "ignored a non-finite or absurd cmd_vel")
            return
        self.cmd_vel = HeldCommand(control, receipt_ns)

    def tick(
        self, now_ns: int, in_flight: int, futures_wanted: bool, default_frame_id: str = "world"
    ) -> TickJob | None:
        """The job of a tick at node time ``now_ns`` with ``in_flight`` earlier ticks unfinished;
        None before the first frame and when the tick is skipped."""
        if self._last_tick_ns is not None and now_ns < self._last_tick_ns:
            self._resynchronise("node clock jumped back")
        self._last_tick_ns = now_ns
        if self.frame_stamp_ns is None:
            return None  # nothing observed yet: nothing to complete
        if in_flight > self.config.tick_queue:
            self.count({WorkProblem.SKIPPED_TICKS: 1})
            self.warn(
                WorkProblem.SKIPPED_TICKS,
                f"tick skipped: {in_flight} earlier ones still running or waiting",
            )
            return None
        stamp, extrapolated = self.frame_stamp_ns, self._frame_completed
        if extrapolated:  # no new frame since the last tick: extrapolate on the node clock
            stamp += max(0, now_ns - self._frame_receipt_ns)
        stamp = max(stamp, self._output_stamp_ns + 1)  # output stamps strictly increase
        self._frame_completed, self._output_stamp_ns = True, stamp
        mask = stamp - self._joint_stamps <= self.config.staleness_s * 1e9
        positions = np.where(mask[:, None], self._positions, np.nan)
        reset, self._reset_pending = self._reset_pending, False
        return TickJob(
            stamp,
            self._frame_id or default_frame_id,
            positions,
            mask,
            self.cmd_vel.fresh(now_ns, self.config.cmd_vel_timeout_s),
            self.num_futures if futures_wanted else 0,
            reset,
            self.generation,
            extrapolated,
        )

    def frame_job(
        self, receipt_ns: int, positions: np.ndarray, mask: np.ndarray, arrival_s: float = 0.0
    ) -> FrameJob | None:
        """The frame lane's job for the frame just accepted by :meth:`observe` (its ``positions``
        (V, 3) and ``mask`` (V,)), or None: completions per tick only, or skipped by the rate limit
        (counted)."""
        if not self.config.per_frame or self.frame_stamp_ns is None:
            return None
        stamp, limit = self.frame_stamp_ns, self.config.max_completion_rate_hz
        if limit > 0 and self._last_admitted_ns is not None:
            if stamp - self._last_admitted_ns < 0.9e9 / limit:  # 10 % slack for jitter
                self.count({WorkProblem.SKIPPED_FRAMES: 1})
                return None
        self._last_admitted_ns = stamp
        control = self.cmd_vel.fresh(receipt_ns, self.config.cmd_vel_timeout_s)
        frame_id = self._frame_id
        return FrameJob(
            stamp, frame_id, positions, mask, control, receipt_ns, self.generation, arrival_s
        )

    def frame_skipped(self) -> None:
        """A frame replaced while it waited for the frame lane."""
        self.count({WorkProblem.SKIPPED_FRAMES: 1})
        self.warn(WorkProblem.SKIPPED_FRAMES, "a frame was replaced before its completion ran")

    def frame_done(self, job: FrameJob, latency_s: float, now_s: float) -> None:
        """A frame completed and published ``latency_s`` after its arrival (monotonic ``now_s``);
        later than ``completion_budget_ms`` halves the futures, at most once per tick period."""
        if latency_s > self.config.completion_budget_ms / 1000.0:
            reason = f"a completion took {1000 * latency_s:.1f} ms"
            self.futures.reduce(reason, self.config.min_futures, now_s, self.period_s)
        with self._lock:
            self._window.counts["completions"] += 1
            self._window.completion_ms.append(1000.0 * latency_s)

    # -------------------------------------------------------------- worker side

    def finish(self, job: TickJob, result: TickResult, elapsed_s: float) -> Outputs:
        """The publishable outputs of ``result``; records the tick and adapts the futures
        budget."""
        outputs = self.sanitise(job.positions, result)
        if len(result.futures) or not job.num_futures:  # else the futures lane: futures_done
            self.futures_done(elapsed_s, sampled=len(result.futures) > 0)
        with self._lock:
            self._window.counts["ticks"] += 1
            self._window.inference_ms.append(float(result.inference_ms))
            self._window.observed.append(float(np.mean(job.mask)))
            self._predicted_only = bool(result.predicted_only)
        return outputs

    def futures_done(self, elapsed_s: float, sampled: bool = True) -> None:
        """Futures (``sampled``, else a tick without) that took ``elapsed_s``: K adapted to
        ``tick_budget`` periods (a tick without futures leaves slack: K grows back)."""
        budget_s, minimum = self.config.tick_budget * self.period_s, self.config.min_futures
        self.futures.after_tick(elapsed_s, budget_s, minimum)
        with self._lock:
            self._window.futures_ms += [1000.0 * elapsed_s] if sampled else []

    def failed(self, exc: Exception) -> None:
        """A tick that raised: counted and reported as an error."""
        self.count({WorkProblem.TICK_ERRORS: 1})
        self.warn(WorkProblem.TICK_ERRORS, f"tick failed: {type(exc).__name__}: {exc}")

    def sanitise(self, positions: np.ndarray, result: TickResult) -> Outputs:
        """``result`` with every non-finite value replaced (:func:`sanitised`), counted."""
        outputs, replaced = sanitised(positions, result, self._last_completed)
        if replaced:
            self.count({WorkProblem.NON_FINITE_OUTPUT: replaced})
            message = f"replaced {replaced} non-finite output values of the completer"
            self.warn(WorkProblem.NON_FINITE_OUTPUT, message)
        self._last_completed = outputs.completed
        return outputs

    # ------------------------------------------------------------- diagnostics

    def diagnostics(self, now_s: float, now_ns: int) -> Report:
        """The window since the previous call (monotonic ``now_s``) and the counters; resets the
        window."""
        with self._lock:
            window, self._window = self._window, _Window(now_s)
            missed = window.missed_frames()
            self.counters[InputProblem.MISSED_FRAMES] += missed
            counters = dict(self.counters)
            predicted_only = self._predicted_only
            failed = counters.get(WorkProblem.TICK_ERRORS, 0) - self._reported_errors
            self._reported_errors = counters.get(WorkProblem.TICK_ERRORS, 0)
        if missed:
            self.warn(InputProblem.MISSED_FRAMES, f"{missed} {MISSED_FRAMES_MESSAGE}")
        values = window.values(now_s) | {
            "num_futures": self.num_futures,
            "cmd_vel_age_s": self.cmd_vel.age_s(now_ns),
            "predicted_only": predicted_only,
            "model_id": self.model_id,
        }
        values.update({str(name): counters.get(name, 0) for name in COUNTED})
        lost = missed / max(1, missed + window.counts["frames"])
        return report(values, self.frame_stamp_ns is None, failed, predicted_only, lost)


def report(
    values: dict[str, Any], waiting: bool, failed: int, predicted_only: bool, missed: float = 0.0
) -> Report:
    """The diagnostics' level and message: waiting for markers, ticks failed, predictions only,
    more than ``MISSED_FRAMES_WARN`` of the window's input frames ``missed`` (a fraction), or
    completing."""
    if waiting:
        return Report(Level.STALE, "waiting for markers", values)
    if failed:
        return Report(Level.ERROR, f"{failed} ticks failed", values)
    if predicted_only:
        return Report(Level.WARN, "markers lost: publishing predictions", values)
    if missed > MISSED_FRAMES_WARN:
        return Report(Level.WARN, f"{100 * missed:.0f} % of the input frames missed", values)
    return Report(Level.OK, "completing", values)
