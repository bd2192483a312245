"""The two lanes of the live completer, ROS-free: frames completed on arrival, futures at the tick.

The **tick lane** owns the completer: at the model rate it advances the ring buffer and the
recurrent state (``StreamingCompleter.tick``, a few ms) and then leaves a :func:`fork` of itself —
the completer as that tick left it — for each of the other two lanes. The **frame lane** completes
every input frame on arrival against the newest fork: ``base.complete_frame(frame)`` conditions the
frame's observed markers on the model-rate history, state and body estimate of the latest tick and
leaves the fork as it was, so the completer itself advances at 20 fps only. The **futures lane**
samples the K futures of each tick from its fork (``sample_futures``: the rollout of K x H flow
frames, the bulk of a tick's work); a tick whose futures still wait when the next tick's come is
shed. The lanes share no mutable state (the model and its TorchScript graphs are read-only), so a
rollout never holds up a tick or a completion beyond Python's lock.

:class:`BatchWorker` runs one lane's jobs on its own thread: the frames that arrive while a batch
runs are completed together in the next one (one flow call for all of them), so that a burst costs
little more than one frame; beyond a bound the oldest waiting frame is dropped and counted.
"""

from __future__ import annotations

import contextlib
import copy
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import partial
from typing import Any, Generic, TypeVar

import numpy as np
import torch

from graph_motion_glow_ros.core.completion import TickResult
from graph_motion_glow_ros.core.live_session import (
    NEVER,
    FrameJob,
    LiveSession,
    Outputs,
    TickJob,
    finite,
)
from graph_motion_glow_ros.core.problems import WorkProblem

# read-only or replaced (the filler is copied shallowly, and the futures lane replaces the
# control spread with its own, see fork)
SHARED_ATTRIBUTES = (
    "skeleton",
    "config",
    "filler",
    "fps",
    "model_id",
    "future_control",
    "control_spread",
)
Job = TypeVar("Job")


def fork(completer: Any, generator: Any = None, control_spread: Any = None) -> Any:
    """An independent copy of a streaming completer's state that shares its model.

    Every attribute is deep-copied except the read-only ones (:data:`SHARED_ATTRIBUTES`, and what
    they reference); the filler is copied shallowly (model, TorchScript graphs and standardiser
    shared, its recurrent ``state`` rebound by each completion) and draws from ``generator`` when
    given, so that the lanes never share a random stream; the futures' deviations from the held
    control come from ``control_spread`` when given (the futures lane's own, which goes on from
    fork to fork).
    """
    shared = {
        name: getattr(completer, name) for name in SHARED_ATTRIBUTES if hasattr(completer, name)
    }
    memo: dict[int, Any] = {id(value): value for value in shared.values()}
    if "filler" in shared:
        memo.update({id(value): value for value in vars(shared["filler"]).values()})
    clone = copy.copy(completer)
    for name, value in vars(completer).items():
        if name not in shared:
            setattr(clone, name, copy.deepcopy(value, memo))
    if "filler" in shared:
        clone.filler = copy.copy(shared["filler"])
        if generator is not None and hasattr(clone.filler, "generator"):
            clone.filler.generator = generator
    if control_spread is not None:
        clone.control_spread = control_spread
    return clone


class BatchWorker(Generic[Job]):
    """A thread that runs ``run(jobs)`` on everything submitted since its previous call.

    Jobs that arrive while a batch runs wait and form the next batch together; beyond
    ``max_waiting`` the oldest waiting job is dropped (``submit`` reports it). ``nice`` is added to
    the thread's scheduling niceness where the system allows it (Linux threads).
    """

    def __init__(
        self, run: Callable[[list[Job]], None], name: str, max_waiting: int, nice: int = 0
    ) -> None:
        if max_waiting < 1:
            raise ValueError("max_waiting must be at least 1")
        self._run = run
        self._max_waiting = max_waiting
        self._nice = nice
        self._condition = threading.Condition()
        self._waiting: list[Job] = []
        self._busy = False
        self._closed = False
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    def submit(self, job: Job) -> bool:
        """Queue ``job``; False when the oldest waiting job was dropped to make room."""
        with self._condition:
            self._waiting.append(job)
            dropped = len(self._waiting) > self._max_waiting
            if dropped:
                del self._waiting[0]
            self._condition.notify()
        return not dropped

    def idle(self) -> bool:
        """Nothing running and nothing waiting."""
        with self._condition:
            return not (self._busy or self._waiting)

    def _loop(self) -> None:
        if self._nice:
            with contextlib.suppress(AttributeError, OSError):  # not Linux, or not allowed
                thread = threading.get_native_id()
                niceness = os.getpriority(os.PRIO_PROCESS, thread) + self._nice
                os.setpriority(os.PRIO_PROCESS, thread, niceness)
        while True:
            with self._condition:
                while not (self._waiting or self._closed):
                    self._condition.wait()
                if not self._waiting:
                    return  # closed and drained
                jobs, self._waiting = self._waiting, []
                self._busy = True
            try:
                self._run(jobs)
            finally:
                with self._condition:
                    self._busy = False
                    self._condition.notify_all()

    def close(self, timeout_s: float = 10.0) -> None:
        """Run what is waiting, then stop the thread."""
        with self._condition:
            self._closed = True
            self._condition.notify_all()
        self._thread.join(timeout_s)


def lane_generator(completer: Any, lane: int = 1) -> torch.Generator | None:
    """A random stream of its own for lane number ``lane`` (1 frames, 2 futures), seeded from the
    completer's (None when the completer draws from no torch generator)."""
    generator = getattr(getattr(completer, "filler", None), "generator", None)
    if not isinstance(generator, torch.Generator):
        return None
    return torch.Generator(device=generator.device).manual_seed(generator.initial_seed() + lane)


def frame_batch(
    jobs: list[FrameJob], tick_stamp_ns: int | None, period_ns: float
) -> tuple[np.ndarray, np.ndarray, list[np.ndarray | None], list[float] | None]:
    """``complete_frames``' arguments for ``jobs``: positions (N, V, 3), masks (N, V), controls
    and each frame's time after the tick's frame stamped ``tick_stamp_ns`` in periods of
    ``period_ns`` (None when that stamp is unknown)."""
    since = None
    if tick_stamp_ns is not None:
        since = [(job.stamp_ns - tick_stamp_ns) / period_ns for job in jobs]
    return (
        np.stack([job.positions for job in jobs]),
        np.stack([job.mask for job in jobs]),
        [job.control for job in jobs],
        since,
    )


def complete_frame_jobs(
    completer: Any,
    generation: int,
    jobs: list[FrameJob],
    generator: Any = None,
    tick_stamp_ns: int | None = None,
) -> list[TickResult]:
    """Complete ``jobs`` (in order) against ``completer`` as the tick of ``generation`` (of the
    frame stamped ``tick_stamp_ns``, when known) left it, in one ``complete_frames`` call; jobs
    of a later generation (resynchronised since that tick) against a reset :func:`fork` of it.
    Nothing of ``completer`` advances."""
    results: dict[int, TickResult] = {}
    current = [i for i, job in enumerate(jobs) if job.generation == generation]
    later = [i for i, job in enumerate(jobs) if job.generation != generation]
    period_ns = 1e9 / float(completer.fps)
    for indices, target in ((current, completer), (later, None)):
        if not indices:
            continue
        stamp_ns = tick_stamp_ns
        if target is None:
            target, stamp_ns = fork(completer, generator), None
            target.reset()
        batch = frame_batch([jobs[i] for i in indices], stamp_ns, period_ns)
        completed = target.complete_frames(*batch)
        results.update(zip(indices, completed, strict=True))
    return [results[i] for i in range(len(jobs))]


FRAME_LANES = ("thread", "callback")


class FrameLane:
    """Completes :class:`~.live_session.FrameJob` s against the latest tick, on its own thread or
    in the thread that submits them (``mode``, one of :data:`FRAME_LANES`).

    ``refresh`` (the tick lane, after each tick) leaves a fork of the completer as that tick left
    it; on the lane's thread the frames that arrived while the previous batch ran are completed
    together against that fork (``complete_frames``: one flow call, nothing advanced), then handed
    to ``publish`` in order. Without a thread each frame is completed and published before
    ``submit`` returns: for frames that need no flow call (``frame_fill: attached``), whose
    hand-over to another thread would cost more than their completion. The fork takes each frame
    as the next model frame (its velocity estimate spans a tick period), and its filled joints
    move toward the tick's pose by the time since the tick's frame (``since_tick``, docs/ros.md).
    On the lane's thread at most ``max_batch`` frames wait; an older one is dropped and counted.
    With an ``order``, a frame stamped before a completion already published is neither published
    nor counted as completed (:class:`CompletionOrder` counts it as skipped).
    """

    def __init__(
        self,
        session: LiveSession,
        completer: Any,
        publish: Callable[[FrameJob, Outputs], None],
        order: CompletionOrder | None = None,
        max_batch: int = 16,
        mode: str = "thread",
    ) -> None:
        if mode not in FRAME_LANES:
            raise ValueError(f"frame lane mode {mode!r}: expected one of {FRAME_LANES}")
        self.session, self.publish, self.order = session, publish, order
        self.generator = lane_generator(completer)
        self.refresh(completer, session.generation)
        self.worker: BatchWorker[FrameJob] | None = None
        if mode != "callback":
            self.worker = BatchWorker(self._run, "completer-frames", max_batch)

    def refresh(self, completer: Any, generation: int, stamp_ns: int | None = None) -> None:
        """The completer after a tick of ``generation`` (resynchronisations before it) that
        completed the frame stamped ``stamp_ns``."""
        self._base = (generation, fork(completer, self.generator), stamp_ns)

    def submit(self, job: FrameJob) -> None:
        if self.worker is None:
            self._run([job])
        elif not self.worker.submit(job):
            self.session.frame_skipped()

    def _run(self, jobs: list[FrameJob]) -> None:
        generation, base, stamp_ns = self._base
        try:
            results = complete_frame_jobs(base, generation, jobs, self.generator, stamp_ns)
            for job, result in zip(jobs, results, strict=True):
                send = partial(self._send, job, result)
                if self.order is None:
                    send()
                elif not self.order.publish(job.stamp_ns, job.generation, send):
                    self._skip_late()
                    continue
                self.session.frame_done(job, time.perf_counter() - job.arrival_s, time.monotonic())
        except Exception as exc:  # noqa: BLE001 - a failing completion must not stop the lane
            self.session.failed(exc)

    def _send(self, job: FrameJob, result: TickResult) -> None:
        """Publish a frame's completion, sanitised (and counted) only when it is sent."""
        self.publish(job, self.session.sanitise(job.positions, result))

    def _skip_late(self) -> None:
        """Count a frame stamped before a completion already published."""
        self.session.count({WorkProblem.SKIPPED_FRAMES: 1})
        self.session.warn(
            WorkProblem.SKIPPED_FRAMES,
            "a frame came after the prediction for a later time: its completion is not published",
        )

    def close(self) -> None:
        if self.worker is not None:
            self.worker.close()


class CompletionOrder:
    """Keeps the stamps of the completed poses strictly increasing across the lanes.

    The tick lane publishes a prediction (an extrapolated stamp) when no frame came since the
    previous tick; a frame that was only late, stamped before that prediction, is then not
    published (the frame lane counts it in ``skipped_frames``), and a prediction stamped before a
    frame completion already published is superseded by it (not published, not a lost frame).
    The order counts nothing itself. A resynchronisation (a later ``generation``) starts
    the order afresh: a bag played in a loop goes back in time.
    """

    def __init__(self, session: LiveSession) -> None:
        self.session = session
        self._lock = threading.RLock()  # also held by publish across the check and the send
        self._last = (-1, NEVER)  # (generation, stamp) of the latest published completion

    def admit(self, stamp_ns: int, generation: int) -> bool:
        """Whether a completion stamped ``stamp_ns`` of ``generation`` may be published now."""
        with self._lock:
            last_generation, last_stamp = self._last
            if generation > last_generation or stamp_ns > last_stamp:
                self._last = (max(generation, last_generation), stamp_ns)
                return True
        return False

    def publish(self, stamp_ns: int, generation: int, send: Callable[[], None]) -> bool:
        """:meth:`admit`, and ``send`` it when admitted, under one lock: another lane cannot
        admit and send a later stamp between this one's check and its send."""
        with self._lock:
            admitted = self.admit(stamp_ns, generation)
            if admitted:
                send()
            return admitted


def with_futures(outputs: Outputs, futures: np.ndarray) -> tuple[Outputs, int]:
    """(``outputs`` with ``futures`` (K, H, V, 3) and their mean, number of replaced values): a
    non-finite future value is replaced by the completed pose; no futures: the pose held."""
    replaced = int((~np.isfinite(futures)).sum())
    futures = finite(futures, outputs.completed)
    held = np.repeat(outputs.completed[None], outputs.future_mean.shape[0], axis=0)
    mean = futures.mean(axis=0) if len(futures) else held
    return replace(outputs, futures=futures, future_mean=mean), replaced


@dataclass
class FuturesJob:
    """The futures of one tick: its job and outputs, the completer as it left it, K."""

    tick: TickJob
    outputs: Outputs
    base: Any  # a fork of the completer after the tick
    count: int


class FuturesLane:
    """Samples each tick's futures on its own thread and hands them to ``publish``.

    ``submit`` (the tick lane, after a tick) leaves a fork of the completer as the tick left it; a
    job still waiting when the next one comes is replaced by it (that tick's futures are shed,
    counted as a degraded tick), so the futures follow the latest tick and never queue up. K adapts
    to the rollouts' duration (:meth:`~.live_session.LiveSession.futures_done`); ``nice`` lowers
    the thread's scheduling priority (:class:`BatchWorker`).
    """

    def __init__(
        self,
        session: LiveSession,
        completer: Any,
        publish: Callable[[TickJob, Outputs], None],
        nice: int = 0,
    ) -> None:
        self.session, self.publish = session, publish
        self.generator = lane_generator(completer, lane=2)
        # the completer's spread and its stream, drawn from here on by the lane's forks
        self.control_spread = copy.deepcopy(getattr(completer, "control_spread", None))
        self.worker: BatchWorker[FuturesJob] = BatchWorker(self._run, "completer-futures", 1, nice)

    def submit(self, tick: TickJob, outputs: Outputs, completer: Any, count: int) -> None:
        """Sample ``count`` futures after ``tick`` (its sanitised ``outputs``) of ``completer``."""
        base = fork(completer, self.generator, self.control_spread)
        job = FuturesJob(tick, outputs, base, count)
        if not self.worker.submit(job):
            self.session.count({WorkProblem.DEGRADED_TICKS: 1})
            self.session.warn(
                WorkProblem.DEGRADED_TICKS, "futures shed: the next tick came before they ran"
            )

    def _run(self, jobs: list[FuturesJob]) -> None:
        job, started = jobs[-1], time.perf_counter()
        try:
            outputs, replaced = with_futures(job.outputs, job.base.sample_futures(job.count))
            if replaced:
                self.session.count({WorkProblem.NON_FINITE_OUTPUT: replaced})
                message = f"replaced {replaced} non-finite future values of the completer"
                self.session.warn(WorkProblem.NON_FINITE_OUTPUT, message)
            self.publish(job.tick, outputs)
            self.session.futures_done(time.perf_counter() - started)
        except Exception as exc:  # noqa: BLE001 - a failing rollout must not stop the lane
            self.session.failed(exc)

    def close(self) -> None:
        self.worker.close()
