"""The two lanes of the live completer without ROS (core/live_lanes.py, core/live_session.py):
``complete_frame`` completes a frame without advancing the completer, a fork keeps the lanes'
draws apart; the frame lane, its worker and frame jobs; the futures lane.
"""

from __future__ import annotations

import os
import threading
from pathlib import Path

import numpy as np
import pytest
import torch
from model_fixtures import count_frame_batches
from test_live_session import result_of

from graph_motion_glow_ros.core.completion import CompletionConfig, StreamingCompleter
from graph_motion_glow_ros.core.live_lanes import (
    BatchWorker,
    CompletionOrder,
    FrameLane,
    FuturesLane,
    fork,
    lane_generator,
    with_futures,
)
from graph_motion_glow_ros.core.live_session import LiveSession, SessionConfig
from graph_motion_glow_ros.core.pending_frames import attached_fill, complete_frames_then_tick
from graph_motion_glow_ros.core.problems import WorkProblem
from graph_motion_glow_ros.core.representation import Clip, to_world

MS = 1_000_000
ONES = np.ones(21, dtype=bool)


@pytest.fixture(scope="module")
def walk(fixture_clips: list[Clip]) -> np.ndarray:
    return to_world(fixture_clips[0])


def completer_after(tiny_checkpoint: Path, walk: np.ndarray, frames: int) -> StreamingCompleter:
    # the tiny model's draws stray far at temperature 1: half of it keeps the fills near the body
    config = CompletionConfig(
        num_candidates=4, num_futures=2, horizon=3, frame_fill="flow", candidate_temperature=0.5
    )
    completer = StreamingCompleter.from_checkpoint(tiny_checkpoint, config, device="cpu")
    mask = np.ones(21, dtype=bool)
    mask[[18, 19, 20]] = False
    for t in range(frames):
        completer.tick(walk[t], mask, None, 0)
    return completer


def test_complete_frame_leaves_the_completer_as_the_latest_tick_left_it(
    tiny_checkpoint: Path, walk: np.ndarray
) -> None:
    completer = completer_after(tiny_checkpoint, walk, 12)
    history = [p.copy() for p in completer.history.poses]
    state, root, control = completer.filler.state, completer.root.copy(), completer.control.copy()
    body, heading = completer.body_diagnostics(), completer.estimator._heading.copy()
    mask = np.ones(21, dtype=bool)
    mask[[18, 19, 20]] = False
    for t in (12, 13, 14):  # frames between ticks, none of them advancing the completer
        result = completer.complete_frame(np.where(mask[:, None], walk[t], np.nan), mask)
        assert np.allclose(result.completed[mask], walk[t][mask]) and not result.futures.size
        assert np.isfinite(result.completed).all()
    assert all(np.array_equal(a, b) for a, b in zip(completer.history.poses, history, strict=True))
    assert completer.filler.state is state and np.array_equal(completer.root, root)
    assert np.array_equal(completer.control, control) and completer.lost_frames == 0
    assert completer.body_diagnostics() == body
    assert np.array_equal(completer.estimator._heading, heading)


def test_a_fork_completes_a_frame_and_leaves_the_completer_as_it_was(
    tiny_checkpoint: Path, walk: np.ndarray
) -> None:
    torch.set_num_threads(1)
    completer = completer_after(tiny_checkpoint, walk, 12)
    history = [p.copy() for p in completer.history.poses]
    state, root = completer.filler.state, completer.root.copy()
    generator_state = completer.filler.generator.get_state()
    trial = fork(completer, lane_generator(completer))
    result = trial.complete_frame(walk[12], np.ones(21, dtype=bool))
    assert np.allclose(result.completed, walk[12])  # everything observed: passed through
    assert all(np.array_equal(a, b) for a, b in zip(completer.history.poses, history))
    assert completer.filler.state is state and np.array_equal(completer.root, root)
    assert torch.equal(completer.filler.generator.get_state(), generator_state)  # its own draws
    assert trial.filler.model is completer.filler.model  # the model is shared, not copied
    # the completer goes on exactly as if the fork had never run
    twin = completer_after(tiny_checkpoint, walk, 12)
    assert np.allclose(
        completer.tick(walk[12], np.ones(21, dtype=bool)).completed,
        twin.tick(walk[12], np.ones(21, dtype=bool)).completed,
    )


def test_a_fork_fills_what_the_frame_lacks_from_the_latest_tick(
    tiny_checkpoint: Path, walk: np.ndarray
) -> None:
    completer = completer_after(tiny_checkpoint, walk, 12)
    mask = np.ones(21, dtype=bool)
    mask[[18, 19, 20]] = False
    frame = np.where(mask[:, None], walk[12], np.nan)
    result = fork(completer, lane_generator(completer)).complete_frame(frame, mask)
    assert np.isfinite(result.completed).all() and np.allclose(
        result.completed[mask], walk[12][mask]
    )
    hips = result.completed[0]
    assert (np.linalg.norm(result.completed[~mask] - hips, axis=1) < 1.5).all()  # on the body
    assert (result.uncertainty[~mask] > 0).all() and (result.uncertainty[mask] == 0).all()


def test_the_worker_batches_what_arrives_while_it_runs_and_drops_the_oldest_beyond_its_bound() -> (
    None
):
    gate, ran = threading.Event(), []
    started = threading.Event()

    def run(jobs: list[int]) -> None:
        started.set()
        gate.wait(5.0)
        ran.append(jobs)

    worker: BatchWorker[int] = BatchWorker(run, "test-lane", max_waiting=3)
    assert worker.submit(1)
    assert started.wait(5.0)
    assert worker.submit(2) and worker.submit(3) and worker.submit(4)  # wait behind the first
    assert not worker.submit(5)  # a fourth waiting job: the oldest (2) is dropped
    assert not worker.idle()
    gate.set()
    worker.close()
    assert ran == [[1], [3, 4, 5]] and worker.idle()
    with pytest.raises(ValueError, match="at least 1"):
        BatchWorker(run, "test-lane", max_waiting=0)


def test_frames_waiting_together_are_completed_in_one_call_like_one_at_a_time(
    tiny_checkpoint: Path, walk: np.ndarray
) -> None:
    """``complete_frames`` of N frames: one flow call, each frame as ``complete_frame`` treats it
    (the same history and state; at temperature 0 the draws are the same)."""
    completer = completer_after(tiny_checkpoint, walk, 12)
    completer.config.candidate_temperature = 0.0  # the filler's config: deterministic draws
    mask = np.ones(21, dtype=bool)
    mask[[18, 19, 20]] = False
    frames = np.where(mask[None, :, None], walk[12:16], np.nan)
    calls = count_frame_batches(completer.filler)
    together = completer.complete_frames(frames, np.repeat(mask[None], 4, 0), [None] * 4)
    assert calls == [4]
    one_by_one = [completer.complete_frame(frame, mask) for frame in frames]
    for a, b, truth in zip(together, one_by_one, walk[12:16], strict=True):
        assert np.allclose(a.completed[mask], truth[mask], atol=1e-9)
        assert np.isfinite(a.completed).all()
        assert np.allclose(a.completed, b.completed, atol=1e-5)
        assert np.array_equal(a.root, b.root) and not a.futures.size
    assert len(completer.history.poses) == 10  # nothing advanced


def test_frames_then_tick_in_one_flow_call_equal_the_two_calls(
    tiny_checkpoint: Path, walk: np.ndarray
) -> None:
    """Offline, the frames since a tick and the next tick share one flow call
    (``complete_frames_then_tick``); at temperature 0 the draws are the same, so it gives what
    ``complete_frames`` then ``tick`` give, and leaves the same ring buffer and root frame."""
    merged, separate = (completer_after(tiny_checkpoint, walk, 12) for _ in range(2))
    mask = np.ones(21, dtype=bool)
    mask[[18, 19, 20]] = False
    frames = np.where(mask[None, :, None], walk[12:15], np.nan)
    batch = (frames, np.repeat(mask[None], 3, 0), [None] * 3, [0.3, 0.6, 1.0])
    tick_frame = np.where(mask[:, None], walk[15], np.nan)
    for completer in (merged, separate):
        completer.config.candidate_temperature = 0.0
        completer.config.frame_candidates = 2  # the tick's 4 draws as 2 rows of 2
    calls = count_frame_batches(merged.filler)
    results, tick = complete_frames_then_tick(merged, batch, tick_frame, mask, None, 0)
    expected = separate.complete_frames(*batch)
    expected_tick = separate.tick(tick_frame, mask, None, 0)
    assert calls == []  # no separate frame call
    for a, b in zip(results, expected, strict=True):
        assert np.allclose(a.completed, b.completed, atol=1e-5)
    assert np.allclose(tick.completed, expected_tick.completed, atol=1e-5)
    assert np.allclose(merged.history.poses[-1], separate.history.poses[-1], atol=1e-5)
    assert np.array_equal(merged.root, separate.root)
    torch.testing.assert_close(merged.filler.state.h, separate.filler.state.h, atol=1e-5, rtol=0)


class EchoCompleter:
    """Echoes the observation and counts its resets and frames (forkable like the real one)."""

    def __init__(self) -> None:
        self.fps, self.resets, self.frames = 20.0, 0, 0

    def reset(self) -> None:
        self.resets += 1

    def tick(self, positions, mask, control, num_futures):
        raise AssertionError("the frame lane never ticks")

    def complete_frames(self, positions, masks, controls, since_tick=None):
        self.frames += 1
        return [result_of(np.where(m[:, None], p, 0.0), m, 0) for p, m in zip(positions, masks)]


def test_the_frame_lane_publishes_every_frame_from_forks_of_the_latest_tick() -> None:
    session = LiveSession(21, 20.0, 8, SessionConfig(completion_budget_ms=1000.0))
    completer, published = EchoCompleter(), []
    lane = FrameLane(session, completer, lambda job, outputs: published.append((job, outputs)))
    for i in range(5):
        positions = np.full((21, 3), float(i))
        assert session.observe(
            1_000 * MS + i * 5 * MS, 1_000 * MS + i * 5 * MS, positions, np.ones(21, dtype=bool)
        )
        job = session.frame_job(1_000 * MS + i * 5 * MS, positions, np.ones(21, dtype=bool))
        lane.submit(job)
        while not lane.worker.idle():  # one frame at a time: none replaced
            threading.Event().wait(0.001)
    lane.close()
    assert [job.stamp_ns for job, _ in published] == [1_000 * MS + i * 5 * MS for i in range(5)]
    assert [float(outputs.completed[0, 0]) for _, outputs in published] == [
        0.0,
        1.0,
        2.0,
        3.0,
        4.0,
    ]
    assert completer.frames == 0  # frames were completed on forks, not on the completer
    report = session.diagnostics(1.0, 0)
    assert report.values["completion_rate_hz"] == 5.0 and report.values["completion_ms_max"] > 0


def test_a_lane_without_a_thread_publishes_each_frame_before_submit_returns() -> None:
    session = LiveSession(21, 20.0, 8, SessionConfig(completion_budget_ms=1000.0))
    completer, published = EchoCompleter(), []
    lane = FrameLane(
        session,
        completer,
        lambda job, outputs: published.append((job.stamp_ns, threading.get_ident())),
        mode="callback",
    )
    assert lane.worker is None
    ones = np.ones(21, dtype=bool)
    for i in range(3):
        stamp = 1_000 * MS + i * 5 * MS
        session.observe(stamp, stamp, np.full((21, 3), float(i)), ones)
        lane.submit(session.frame_job(stamp, np.full((21, 3), float(i)), ones))
        assert published[-1] == (stamp, threading.get_ident())  # done here, in this thread
    lane.close()
    assert completer.frames == 0  # completed on forks, as on the lane's thread
    assert session.diagnostics(1.0, 0).values["completion_rate_hz"] == 3.0


def test_a_frame_after_a_resynchronisation_is_completed_by_a_reset_fork() -> None:
    session = LiveSession(21, 20.0, 8)
    completer, published = EchoCompleter(), []
    lane = FrameLane(session, completer, lambda job, outputs: published.append(job))
    ones = np.ones(21, dtype=bool)
    session.observe(1_000 * MS, 1_000 * MS, np.zeros((21, 3)), ones)
    session.observe(-5_000 * MS, 1_010 * MS, np.zeros((21, 3)), ones)  # stamps jumped back: resync
    job = session.frame_job(1_010 * MS, np.zeros((21, 3)), ones)
    assert job.generation == 1
    lane.submit(job)
    lane.close()
    assert published and completer.resets == 0  # the fork was reset, not the completer


def test_frame_jobs_only_in_input_mode_and_at_most_at_the_rate_limit() -> None:
    ones, zeros = np.ones(21, dtype=bool), np.zeros((21, 3))
    tick_mode = LiveSession(21, 20.0, 8, SessionConfig(completion_rate="tick"))
    tick_mode.observe(MS, MS, zeros, ones)
    assert tick_mode.frame_job(MS, zeros, ones) is None
    limited = LiveSession(21, 20.0, 8, SessionConfig(max_completion_rate_hz=100.0))
    admitted = 0
    for i in range(40):  # 200 Hz for 0.2 s
        stamp = 1_000 * MS + i * 5 * MS
        limited.observe(stamp, stamp, zeros, ones)
        admitted += limited.frame_job(stamp, zeros, ones) is not None
    assert admitted == 20 and limited.counters[WorkProblem.SKIPPED_FRAMES] == 20  # every 2nd frame


def test_late_completions_halve_the_futures_once_per_tick_period() -> None:
    session = LiveSession(21, 20.0, 8, SessionConfig(completion_budget_ms=10.0, min_futures=1))
    ones, zeros = np.ones(21, dtype=bool), np.zeros((21, 3))
    session.observe(MS, MS, zeros, ones)
    job = session.frame_job(MS, zeros, ones)
    session.frame_done(job, 0.005, now_s=1.0)
    assert session.num_futures == 8
    session.frame_done(job, 0.030, now_s=1.0)
    session.frame_done(job, 0.030, now_s=1.01)  # the same tick period: no second halving
    assert session.num_futures == 4 and session.counters[WorkProblem.DEGRADED_TICKS] == 1
    session.frame_done(job, 0.030, now_s=1.06)
    assert session.num_futures == 2


def test_frames_just_after_a_tick_stay_near_its_pose_and_move_on_in_time(
    tiny_checkpoint: Path, walk: np.ndarray
) -> None:
    """``since_tick``: a frame right after the tick's frame gets the tick's pose for its missing
    joints, one a full period later the next-model-frame completion, linear in between."""
    completer = completer_after(tiny_checkpoint, walk, 12)
    completer.config.candidate_temperature = 0.0  # deterministic draws
    mask = np.ones(21, dtype=bool)
    mask[[18, 19, 20]] = False
    frames = np.repeat(np.where(mask[:, None], walk[12], np.nan)[None], 3, axis=0)
    masks = np.repeat(mask[None], 3, axis=0)
    at = completer.complete_frames(frames, masks, [None] * 3, [0.0, 0.5, 1.0])
    latest = completer.history.poses[-1]  # the tick's completed pose, root-local
    np.testing.assert_allclose(at[0].local[~mask], latest[~mask], atol=1e-6)
    np.testing.assert_allclose(
        at[1].local[~mask], 0.5 * (at[0].local[~mask] + at[2].local[~mask]), atol=1e-6
    )
    assert np.allclose(at[1].local[mask], at[0].local[mask])  # observed joints pass through


# ------------------------------------------------------------ frame_fill: attached


def test_attached_fill_carries_missing_joints_with_their_observed_ancestor() -> None:
    """A frame that is the latest tick's pose moved rigidly: its missing joints come back moved
    the same way; observed joints are unchanged; extrapolation follows the offsets' change."""
    parents = (-1, 0, 1, 2)  # a chain: 0 -> 1 -> 2 -> 3
    latest = np.array([[0.0, 0, 1], [0.0, 0, 1.2], [0.3, 0, 1.2], [0.6, 0, 1.2]])
    moved = latest + np.array([0.1, -0.2, 0.0])
    mask = np.array([[True, True, False, False]])
    frame = np.where(mask[..., None], moved[None], np.nan)
    filled = attached_fill(parents, latest, None, np.array([0.5]), frame, mask)
    assert np.allclose(filled[0], moved) and np.array_equal(filled[0, :2], moved[:2])
    previous = latest.copy()
    previous[3, 0] = 0.5  # the last offset grew by 0.1 m per period
    filled = attached_fill(parents, latest, previous, np.array([0.5]), frame, mask)
    assert np.allclose(filled[0, 3], moved[3] + [0.05, 0, 0])
    assert np.allclose(filled[0, 2], moved[2])


def test_attached_fill_without_an_observed_ancestor_follows_the_observed_joints() -> None:
    parents = (-1, 0, 0)
    latest = np.array([[0.0, 0, 1], [0.2, 0, 1], [-0.2, 0, 1]])
    mask = np.array([[False, True, False], [False, False, False]])
    frame = np.where(mask[..., None], (latest + [0.0, 0.3, 0.0])[None], np.nan)
    filled = attached_fill(parents, latest, None, np.ones(2), frame, mask)
    assert np.allclose(filled[0], latest + [0.0, 0.3, 0.0])  # the mean shift of what is seen
    assert np.allclose(filled[1], latest) and np.isfinite(filled).all()  # nothing seen: held


def test_attached_frames_call_no_flow_and_pass_observed_joints_through(
    tiny_checkpoint: Path, walk: np.ndarray
) -> None:
    completer = completer_after(tiny_checkpoint, walk, 12)
    completer.config.frame_fill = "attached"
    mask = np.ones(21, dtype=bool)
    mask[[18, 19, 20]] = False
    frames = np.where(mask[None, :, None], walk[12:14], np.nan)
    calls = count_frame_batches(completer.filler)
    masks = np.repeat(mask[None], 2, 0)
    results = completer.complete_frames(frames, masks, [None] * 2, [0.4, 0.8])
    assert calls == [] and len(completer.history.poses) == 10  # no flow call, nothing advanced
    for result, truth in zip(results, walk[12:14], strict=True):
        assert np.array_equal(result.completed[mask], truth[mask])
        assert np.isfinite(result.completed).all() and (result.uncertainty[~mask] >= 0).all()
        assert np.abs(result.completed[~mask] - truth[~mask]).max() < 0.5


def test_the_futures_lane_samples_a_tick_s_futures_from_its_fork(
    tiny_checkpoint: Path, walk: np.ndarray
) -> None:
    """The lane's futures are the ones ``tick`` itself would have drawn (same state, same random
    stream), published with the tick's job; the completer is not advanced by them."""
    torch.set_num_threads(1)
    completer, twin = (completer_after(tiny_checkpoint, walk, 12) for _ in range(2))
    session, published = LiveSession(21, 20.0, 2), []
    lane = FuturesLane(session, completer, lambda job, outputs: published.append((job, outputs)))
    lane.generator = completer.filler.generator  # the tick's own stream, as in ``twin``
    session.observe(1_000 * MS, 1_000 * MS, walk[12], np.ones(21, dtype=bool))
    job = session.tick(1_000 * MS, 0, True)
    outputs = session.finish(job, completer.tick(job.positions, job.mask, None, 0), 0.002)
    lane.submit(job, outputs, completer, 2)
    lane.close()
    expected = twin.tick(job.positions, job.mask, None, 2)
    ((published_job, futures),) = published
    assert published_job is job and futures.futures.shape == (2, 3, 21, 3)
    assert np.allclose(futures.futures, expected.futures)
    assert np.allclose(futures.future_mean, expected.future_mean)
    assert np.array_equal(futures.completed, outputs.completed)
    assert len(completer.history.poses) == len(twin.history.poses)  # nothing advanced twice


def test_the_futures_lane_draws_each_tick_s_control_deviations_afresh(
    tiny_checkpoint: Path, walk: np.ndarray
) -> None:
    """With ``future_control_spread`` the forks of consecutive ticks draw from the lane's own
    stream, which goes on from fork to fork: each tick's futures get new deviations, and the
    completer's own stream is left as it was."""
    config = CompletionConfig(num_candidates=4, future_control_spread=(0.2, 0.1, 0.3))
    completer = StreamingCompleter.from_checkpoint(tiny_checkpoint, config, device="cpu")
    lane = FuturesLane(LiveSession(21, 20.0, 2), completer, lambda job, outputs: None)
    state = completer.control_spread.generator.bit_generator.state
    first, second = (
        fork(completer, lane.generator, lane.control_spread).control_spread.deviations(4)
        for _ in range(2)
    )
    lane.close()
    assert not np.allclose(first, second)
    assert np.allclose(first, config.control_spread().deviations(4))  # the completer's stream
    assert completer.control_spread.generator.bit_generator.state == state


class GatedCompleter:
    """Futures that wait for the class's ``gate`` (class attributes: a fork shares them)."""

    gate, started = threading.Event(), threading.Event()

    def sample_futures(self, count: int) -> np.ndarray:
        type(self).started.set()
        type(self).gate.wait(5.0)
        return np.zeros((count, 4, 21, 3))


def test_futures_waiting_when_the_next_tick_comes_are_shed_and_counted() -> None:
    session, published = LiveSession(21, 20.0, 8), []
    lane = FuturesLane(session, None, lambda job, outputs: published.append(job))
    completer = GatedCompleter()
    jobs = []
    for i in range(3):
        session.observe((1_000 + 50 * i) * MS, (1_000 + 50 * i) * MS, np.zeros((21, 3)), ONES)
        jobs.append(session.tick((1_000 + 50 * i) * MS, 0, True))
        outputs = session.sanitise(jobs[-1].positions, result_of(np.zeros((21, 3)), ONES, 0))
        lane.submit(jobs[-1], outputs, completer, 8)
        GatedCompleter.started.wait(5.0)  # the first runs; the second waits, the third replaces it
    GatedCompleter.gate.set()
    lane.close()
    assert published == [jobs[0], jobs[2]]
    assert session.counters[WorkProblem.DEGRADED_TICKS] == 1


def test_slow_futures_halve_k_and_non_finite_futures_are_replaced() -> None:
    session = LiveSession(21, 20.0, 8, SessionConfig(tick_budget=0.8, min_futures=1))
    session.futures_done(0.045)  # > 0.8 x 50 ms
    assert session.num_futures == 4
    outputs = session.sanitise(np.zeros((21, 3)), result_of(np.ones((21, 3)), ONES, 0))
    futures = np.full((2, 4, 21, 3), 2.0)
    futures[1, 2, 3, 0] = np.nan
    with_outputs, replaced = with_futures(outputs, futures)
    assert replaced == 1 and with_outputs.futures[1, 2, 3, 0] == 1.0  # the completed pose
    assert np.isfinite(with_outputs.future_mean).all()
    held, _ = with_futures(outputs, np.zeros((0, 4, 21, 3)))
    assert np.array_equal(held.future_mean, np.ones((4, 21, 3)))


@pytest.mark.skipif(not hasattr(os, "setpriority"), reason="thread niceness is a POSIX call")
def test_a_worker_runs_at_the_niceness_it_was_given() -> None:
    seen: list[int] = []
    base = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    worker = BatchWorker(
        lambda jobs: seen.append(os.getpriority(os.PRIO_PROCESS, threading.get_native_id())),
        "nice-worker",
        1,
        nice=5,
    )
    worker.submit(1)
    worker.close()
    assert seen == [min(base + 5, 19)]
    assert os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) == base  # caller unchanged


def test_a_publication_holds_the_order_from_its_check_to_its_send() -> None:
    """Two lanes: one admitted an earlier stamp and is still sending it, the other admits a later
    one meanwhile; the later one's send waits, so the subscribers see the stamps in order."""
    order = CompletionOrder(LiveSession(21, 20.0, 8))
    sent: list[int] = []
    sending, release = threading.Event(), threading.Event()

    def slow_send() -> None:
        sending.set()
        release.wait(5.0)
        sent.append(100)

    early = threading.Thread(target=order.publish, args=(100 * MS, 0, slow_send))
    early.start()
    assert sending.wait(5.0)
    late = threading.Thread(target=order.publish, args=(200 * MS, 0, lambda: sent.append(200)))
    late.start()
    late.join(0.2)
    assert late.is_alive() and sent == []  # waits for the earlier send
    release.set()
    early.join(5.0)
    late.join(5.0)
    assert sent == [100, 200]
    assert not order.publish(150 * MS, 0, lambda: sent.append(150)) and sent == [100, 200]


def test_completions_stay_in_stamp_order_across_the_lanes_and_a_resync_starts_afresh() -> None:
    session = LiveSession(21, 20.0, 8)
    order = CompletionOrder(session)
    assert order.admit(100 * MS, 0) and order.admit(105 * MS, 0)
    assert order.admit(160 * MS, 0)  # a prediction: no frame came in time
    assert not order.admit(110 * MS, 0)  # the late frame stamped before it: not published
    assert session.counters[WorkProblem.SKIPPED_FRAMES] == 0  # the lane that asked counts it
    assert order.admit(165 * MS, 0)
    assert order.admit(-5_000 * MS, 1)  # a bag loop resynchronised: back in time, a new order
    assert not order.admit(-6_000 * MS, 1) and order.admit(-4_990 * MS, 1)


def test_the_frame_lane_does_not_publish_or_count_a_frame_stamped_before_a_prediction() -> None:
    """A frame that waited past the tick lane's prediction for a later time: not published, not
    in the completion rate, counted in skipped_frames."""
    session = LiveSession(21, 20.0, 8, SessionConfig(completion_budget_ms=1000.0))
    order, published, ones = CompletionOrder(session), [], np.ones(21, dtype=bool)
    warnings: list[str] = []
    session.warn = lambda kind, message: warnings.append(kind)
    lane = FrameLane(
        session, EchoCompleter(), lambda job, outputs: published.append(job.stamp_ns), order
    )
    assert order.admit(1_050 * MS, 0)  # the tick lane's prediction
    for stamp in (1_010 * MS, 1_060 * MS):  # a late frame, then one after the prediction
        session.observe(stamp, stamp, np.zeros((21, 3)), ones)
        lane.submit(session.frame_job(stamp, np.zeros((21, 3)), ones))
        while not lane.worker.idle():
            threading.Event().wait(0.001)
    lane.close()
    assert published == [1_060 * MS]
    assert session.counters[WorkProblem.SKIPPED_FRAMES] == 1 and warnings == ["skipped_frames"]
    assert session.diagnostics(1.0, 0).values["completion_rate_hz"] == 1.0
