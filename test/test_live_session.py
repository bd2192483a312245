"""The live completer's ROS-free bookkeeping (core/live_session.py): synthetic stamps, no DDS."""

from __future__ import annotations

import numpy as np
import pytest

from graph_motion_glow_ros.core.completer_parameters import parameter_defaults
from graph_motion_glow_ros.core.completion import TickResult
from graph_motion_glow_ros.core.live_session import Level, LiveSession, SessionConfig
from graph_motion_glow_ros.core.problems import COUNTED, InputProblem, WorkProblem

V = 21
MS = 1_000_000  # ns
START = 1_000_000_000_000  # an arbitrary node time (ns)


def pose(offset: float = 0.0) -> np.ndarray:
    return np.random.default_rng(0).uniform(-0.5, 0.5, (V, 3)) + [offset, 0.0, 1.0]


def all_observed() -> np.ndarray:
    return np.ones(V, dtype=bool)


def session(**config: float) -> tuple[LiveSession, list[tuple[str, str]]]:
    warnings: list[tuple[str, str]] = []
    return (
        LiveSession(
            V,
            20.0,
            8,
            SessionConfig(**config),
            "test-model",
            lambda kind, message: warnings.append((kind, message)),
        ),
        warnings,
    )


def result_of(positions: np.ndarray, mask: np.ndarray, futures: int = 2) -> TickResult:
    return TickResult(
        completed=positions.copy(),
        observed=mask.copy(),
        uncertainty=np.zeros(V),
        futures=np.broadcast_to(positions, (futures, 4, V, 3)).copy(),
        future_mean=np.broadcast_to(positions, (4, V, 3)).copy(),
        predicted_only=False,
        inference_ms=3.0,
        estimated_control=np.zeros(3),
    )


def test_no_job_before_the_first_frame() -> None:
    live, _ = session()
    assert live.tick(START, 0, True) is None
    assert live.diagnostics(1.0, START).level == Level.STALE


def test_a_tick_completes_the_newest_frame_with_its_stamp_and_frame() -> None:
    live, _ = session()
    assert live.observe(START - 7 * MS, START, pose(), all_observed(), "mocap")
    job = live.tick(START + 3 * MS, 0, True)
    assert job.stamp_ns == START - 7 * MS and job.frame_id == "mocap"
    assert job.mask.all() and np.allclose(job.positions, pose())
    assert job.num_futures == 8 and not job.reset and job.control is None
    assert live.tick(START + 50 * MS, 0, False).num_futures == 0  # nobody watches the futures


def test_joints_older_than_the_staleness_limit_are_missing() -> None:
    live, _ = session(staleness_s=0.05)
    live.observe(START, START, pose(), all_observed())
    right_arm = np.ones(V, dtype=bool)
    right_arm[[18, 19, 20]] = False
    live.observe(START + 40 * MS, START + 40 * MS, pose(0.1), right_arm)
    assert live.tick(
        START + 41 * MS, 0, True
    ).mask.all()  # the arm seen 40 ms before the newest frame
    live.observe(START + 60 * MS, START + 60 * MS, pose(0.2), right_arm)
    job = live.tick(START + 61 * MS, 0, True)
    assert not job.mask[[18, 19, 20]].any() and job.mask.sum() == V - 3
    assert np.isnan(job.positions[[18, 19, 20]]).all()
    assert np.allclose(job.positions[job.mask], pose(0.2)[job.mask])


def test_a_tick_without_a_new_frame_extrapolates_its_stamp_on_the_node_clock() -> None:
    live, _ = session()
    live.observe(START, START, pose(), all_observed())
    first = live.tick(START + 10 * MS, 0, True)
    second = live.tick(START + 60 * MS, 0, True)
    assert first.stamp_ns == START and second.stamp_ns == START + 60 * MS
    live.observe(
        START + 20 * MS, START + 61 * MS, pose(), all_observed()
    )  # a late frame, stamped earlier
    assert (
        live.tick(START + 110 * MS, 0, True).stamp_ns == START + 60 * MS + 1
    )  # stamps strictly increase


def test_an_older_frame_is_dropped_and_counted() -> None:
    live, warnings = session()
    live.observe(START, START, pose(), all_observed())
    assert not live.observe(START - 5 * MS, START + 1 * MS, pose(3.0), all_observed())
    assert live.counters[InputProblem.OUT_OF_ORDER] == 1 and warnings[-1][0] == "out_of_order"
    assert np.allclose(live.tick(START + 2 * MS, 0, True).positions, pose())


def test_stamps_jumping_against_the_receipt_clock_resynchronise() -> None:
    live, warnings = session(stamp_jump_s=1.0)
    live.observe(START, START, pose(), all_observed())
    live.tick(START + 1 * MS, 0, True)
    # a bag loop: the stamps go back 30 s while the node clock goes on
    assert live.observe(START - 30_000 * MS, START + 20 * MS, pose(1.0), all_observed())
    job = live.tick(START + 50 * MS, 0, True)
    assert (
        job.reset and job.stamp_ns == START - 30_000 * MS and np.allclose(job.positions, pose(1.0))
    )
    assert live.counters[WorkProblem.RESETS] == 1 and warnings[-1][0] == "resets"
    assert not live.tick(START + 100 * MS, 0, True).reset  # one reset per jump


def test_the_node_clock_going_back_resynchronises_once() -> None:
    live, _ = session()
    live.observe(START, START, pose(), all_observed())
    live.tick(START + 10 * MS, 0, True)
    live.observe(
        START - 5_000 * MS, START - 5_000 * MS, pose(), all_observed()
    )  # /clock of a looped bag
    assert live.counters[WorkProblem.RESETS] == 1
    assert live.tick(
        START - 4_990 * MS, 0, True
    ).reset  # the tick clock went back too: already resynchronised
    assert live.counters[WorkProblem.RESETS] == 1


def test_unstamped_frames_take_their_receipt_time() -> None:
    live, _ = session()
    live.observe(0, START + 5 * MS, pose(), all_observed())
    assert live.tick(START + 6 * MS, 0, True).stamp_ns == START + 5 * MS
    assert live.counters[InputProblem.UNSTAMPED] == 1


def test_parser_problems_are_counted() -> None:
    live, warnings = session()
    live.observe(START, START, pose(), all_observed(), problems={InputProblem.NON_FINITE: 2})
    assert live.counters[InputProblem.NON_FINITE] == 2 and warnings[0][0] == "bad_input"


def test_a_tick_beyond_the_queue_is_skipped() -> None:
    live, _ = session(tick_queue=1)
    live.observe(START, START, pose(), all_observed())
    assert live.tick(START, 1, True) is not None  # one running: this one may wait
    assert live.tick(START + 50 * MS, 2, True) is None
    assert live.counters[WorkProblem.SKIPPED_TICKS] == 1


def test_cmd_vel_is_used_while_fresh_and_invalid_ones_are_counted() -> None:
    live, _ = session(cmd_vel_timeout_s=0.5)
    live.observe(START, START, pose(), all_observed())
    live.command(np.array([1.0, 0.0, 0.2]), START)
    assert np.allclose(live.tick(START + 400 * MS, 0, True).control, [1.0, 0.0, 0.2])
    assert live.tick(START + 600 * MS, 0, True).control is None
    live.command(None, START + 600 * MS)
    assert live.counters[InputProblem.CMD_VEL_INVALID] == 1


def test_overruns_halve_the_futures_and_slack_grows_them_back_one_by_one() -> None:
    live, warnings = session(tick_budget=0.8, min_futures=1)
    live.observe(START, START, pose(), all_observed())
    job = live.tick(START, 0, True)
    result = result_of(job.positions, job.mask)
    live.finish(job, result, 0.045)  # > 0.8 x 50 ms
    assert live.num_futures == 4 and live.counters[WorkProblem.DEGRADED_TICKS] == 1
    live.finish(job, result, 0.045)
    live.finish(job, result, 0.045)
    live.finish(job, result, 0.045)
    assert live.num_futures == 1  # never below min_futures
    live.finish(job, result, 0.030)  # within budget, no slack: unchanged
    assert live.num_futures == 1
    live.finish(job, result, 0.010)  # < half the budget
    assert live.num_futures == 2 and live.tick(START + 50 * MS, 0, True).num_futures == 2
    assert any(kind == "degraded_ticks" for kind, _ in warnings)


def test_futures_on_their_own_lane_adapt_k_and_k_grows_back_from_zero() -> None:
    live, _ = session(tick_budget=0.8, min_futures=0)
    live.observe(START, START, pose(), all_observed())
    job = live.tick(START, 0, True)
    live.finish(job, result_of(job.positions, job.mask, 0), 0.002)  # futures left to the lane
    assert live.num_futures == 8
    for _ in range(4):
        live.futures_done(0.045)  # the lane's rollouts overran: 8 -> 4 -> 2 -> 1 -> 0
    assert live.num_futures == 0 and live.counters[WorkProblem.DEGRADED_TICKS] == 4
    job = live.tick(START + 50 * MS, 0, True)
    assert job.num_futures == 0
    live.finish(job, result_of(job.positions, job.mask, 0), 0.003)  # a tick without: slack
    assert live.num_futures == 1
    values = live.diagnostics(1.0, START).values
    assert values["futures_ms_max"] == pytest.approx(45.0)  # rollouts only, not the tick
    assert values["futures_ms_mean"] == pytest.approx(45.0)


def test_a_tick_that_waited_behind_an_overrun_samples_no_futures() -> None:
    live, warnings = session()
    futures = live.futures
    assert futures.after_wait(8, 0.020, live.period_s) == 8  # less than half a period: as asked
    assert live.counters[WorkProblem.DEGRADED_TICKS] == 0
    assert futures.after_wait(8, 0.030, live.period_s) == 0  # catches up instead of waiting on
    assert live.counters[WorkProblem.DEGRADED_TICKS] == 1
    assert futures.after_wait(0, 0.200, live.period_s) == 0  # nothing asked: nothing counted
    assert live.counters[WorkProblem.DEGRADED_TICKS] == 1
    assert any("waited" in message for _, message in warnings)


def test_non_finite_output_is_replaced_and_counted() -> None:
    live, _ = session()
    live.observe(START, START, pose(), all_observed())
    job = live.tick(START, 0, True)
    result = result_of(job.positions, job.mask)
    result.completed[3] = np.nan
    result.futures[0, 1, 5, 2] = np.inf
    outputs = live.finish(job, result, 0.001)
    assert np.isfinite(outputs.completed).all() and np.isfinite(outputs.futures).all()
    assert np.allclose(
        outputs.completed[3], job.positions[3]
    )  # the observation replaces a bad joint
    assert outputs.uncertainty[3] == 1.0
    assert live.counters[WorkProblem.NON_FINITE_OUTPUT] == 1 + 1  # one joint, one future value


def test_diagnostics_report_the_window_and_every_counter() -> None:
    live, _ = session()
    for i in range(10):
        live.observe(START + i * 5 * MS, START + i * 5 * MS, pose(), all_observed())
    job = live.tick(START + 50 * MS, 0, True)
    live.finish(job, result_of(job.positions, job.mask), 0.002)
    report = live.diagnostics(0.5, START + 50 * MS)
    assert report.level == Level.OK and report.message == "completing"
    assert (
        report.values["input_rate_hz"] == pytest.approx(20.0)
        and report.values["tick_rate_hz"] == 2.0
    )
    assert report.values["inference_ms_mean"] == 3.0 and report.values["observed_fraction"] == 1.0
    assert report.values["model_id"] == "test-model" and report.values["cmd_vel_age_s"] == float(
        "inf"
    )
    assert {str(name) for name in COUNTED} <= set(report.values)
    assert live.diagnostics(1.5, START).values["input_rate_hz"] == 0.0  # a new window
    live.failed(RuntimeError("boom"))
    assert live.diagnostics(2.5, START).level == Level.ERROR
    assert live.diagnostics(3.5, START).level == Level.OK  # the failure was reported once


def test_frames_missing_from_the_stream_are_counted_by_their_stamps() -> None:
    """A 100 Hz stream losing one frame, then three in a row, then one more, reports five
    missed frames in the window's diagnostics (and warns once); stamps late by most of a
    period (stamped when sent), frames without a stamp (their receipt time), an older frame
    and a resynchronisation's jump count none."""
    live, warnings = session()
    lost = {20, 40, 41, 42, 70}
    for i in (i for i in range(100) if i not in lost):
        stamp = START + i * 10 * MS + (8 * MS if i % 9 == 4 else 0)
        live.observe(stamp, stamp + 2 * MS, pose(), all_observed())
    live.observe(START + 500 * MS, START + 1002 * MS, pose(), all_observed())  # older: dropped
    report = live.diagnostics(1.0, START + 1000 * MS)
    assert report.values[InputProblem.MISSED_FRAMES] == 5
    assert report.level == Level.WARN and report.message == "5 % of the input frames missed"
    assert [kind for kind, _ in warnings] == [
        InputProblem.OUT_OF_ORDER,
        InputProblem.MISSED_FRAMES,
    ]
    for i in range(0, 100, 2):  # unstamped at 50 Hz with gaps: their receipt time is not a stamp
        live.observe(0, START + 2000 * MS + i * i * MS, pose(), all_observed())
    jump = START + 3000 * MS
    for i in range(20):  # the stamps jump ahead by 10 s: a resynchronisation, not missed frames
        live.observe(jump + (10_000 + i * 10) * MS, jump + i * 10 * MS, pose(), all_observed())
    report = live.diagnostics(2.0, jump + 200 * MS)
    assert report.values[InputProblem.MISSED_FRAMES] == 5  # the count so far, nothing added
    assert report.level == Level.OK
    assert report.values[WorkProblem.RESETS] == 1


def test_session_config_takes_its_fields_from_the_node_parameters() -> None:
    config = SessionConfig.from_parameters(
        {**parameter_defaults(), "tick_queue": 2.0, "staleness_s": 1}
    )
    assert config.tick_queue == 2 and isinstance(config.tick_queue, int)
    assert config.staleness_s == 1.0 and isinstance(config.staleness_s, float)
    assert (
        SessionConfig.from_parameters(parameter_defaults()) == SessionConfig()
    )  # one set of defaults
