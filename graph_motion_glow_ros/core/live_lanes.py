"""The two lanes of the live completer, ROS-free: frames completed on arrival, futures at the tick.

The **tick lane** owns the completer: at the model rate it advances the ring buffer, the recurrent
state and the futures (``StreamingCompleter.tick``) and then leaves a :func:`fork` of itself — the
completer as that tick left it — for the other lane. The **frame lane** completes every input
frame on arrival against the newest fork: ``base.complete_frame(frame)`` conditions the frame's
observed markers on the model-rate history, state and body estimate of the latest tick and leaves
the fork as it was, so the completer itself advances at 20 fps only. The lanes share no mutable
state (the model and its TorchScript graphs are read-only), so a futures rollout in one never holds
up a completion in the other beyond Python's lock.

:class:`LatestJobWorker` runs one lane's jobs on its own thread: one job runs, one waits, and a job
that arrives while one is already waiting replaces it (the replaced one is reported as skipped).
"""

from __future__ import annotations

import copy
import threading
import time
from collections.abc import Callable
from typing import Any, Generic, TypeVar

import torch

from graph_motion_glow_ros.core.live_session import FrameJob, LiveSession, Outputs

SHARED_ATTRIBUTES = ("skeleton", "config", "filler", "fps", "model_id")  # read-only or replaced
Job = TypeVar("Job")


def fork(completer: Any, generator: Any = None) -> Any:
    """An independent copy of a streaming completer's state that shares its model.

    Every attribute is deep-copied except the read-only ones (:data:`SHARED_ATTRIBUTES`, and what
    they reference); the filler is copied shallowly (model, TorchScript graphs and standardiser
    shared, its recurrent ``state`` rebound by each completion) and draws from ``generator`` when
    given, so that the lanes never share a random stream.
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
    return clone


class LatestJobWorker(Generic[Job]):
    """A thread that runs ``run(job)`` for submitted jobs: one running, at most one waiting."""

    def __init__(self, run: Callable[[Job], None], name: str) -> None:
        self._run = run
        self._condition = threading.Condition()
        self._waiting: Job | None = None
        self._has_waiting = False
        self._busy = False
        self._closed = False
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    def submit(self, job: Job) -> bool:
        """Queue ``job``; False when it replaced a waiting job (that one is dropped)."""
        with self._condition:
            replaced = self._has_waiting
            self._waiting, self._has_waiting = job, True
            self._condition.notify()
        return not replaced

    def idle(self) -> bool:
        """Nothing running and nothing waiting."""
        with self._condition:
            return not (self._busy or self._has_waiting)

    def _loop(self) -> None:
        while True:
            with self._condition:
                while not (self._has_waiting or self._closed):
                    self._condition.wait()
                if not self._has_waiting:
                    return  # closed and drained
                job, self._waiting, self._has_waiting = self._waiting, None, False
                self._busy = True
            try:
                self._run(job)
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


def lane_generator(completer: Any) -> torch.Generator | None:
    """A random stream of its own for a second lane, seeded from the completer's (None when the
    completer draws from no torch generator)."""
    generator = getattr(getattr(completer, "filler", None), "generator", None)
    if not isinstance(generator, torch.Generator):
        return None
    return torch.Generator(device=generator.device).manual_seed(generator.initial_seed() + 1)


class FrameLane:
    """Completes :class:`~.live_session.FrameJob` s on its own thread against the latest tick.

    ``refresh`` (the tick lane, after each tick) leaves a fork of the completer as that tick left
    it; every frame is completed against that fork (``complete_frame``, which changes nothing),
    then handed to ``publish``. The fork takes the frame as the next model frame (its velocity
    estimate spans a tick period): on the bundled samples at 100 Hz this was as accurate as
    advancing the fork by the true time since the tick (docs/ros.md).
    """

    def __init__(
        self, session: LiveSession, completer: Any, publish: Callable[[FrameJob, Outputs], None]
    ) -> None:
        self.session, self.publish = session, publish
        self.generator = lane_generator(completer)
        self.refresh(completer, session.generation)
        self.worker: LatestJobWorker[FrameJob] = LatestJobWorker(self._run, "completer-frames")

    def refresh(self, completer: Any, generation: int) -> None:
        """The completer after a tick of ``generation`` (resynchronisations before it)."""
        self._base = (generation, fork(completer, self.generator))

    def submit(self, job: FrameJob) -> None:
        if not self.worker.submit(job):
            self.session.frame_skipped()

    def _run(self, job: FrameJob) -> None:
        generation, base = self._base
        try:
            if generation != job.generation:  # resynchronised since that tick
                base = fork(base, self.generator)
                base.reset()
            result = base.complete_frame(job.positions, job.mask, job.control)
            self.publish(job, self.session.sanitise(job.positions, result))
        except Exception as exc:  # noqa: BLE001 - a failing completion must not stop the lane
            self.session.failed(exc)
            return
        self.session.frame_done(job, time.perf_counter() - job.arrival_s, time.monotonic())

    def close(self) -> None:
        self.worker.close()
