"""Names of the problems the live completer counts (diagnostics keys), one set for every module."""

from __future__ import annotations

from enum import StrEnum


class InputProblem(StrEnum):
    """Bad input that is dropped or made missing, never published."""

    NON_FINITE = "non_finite"  # a marker coordinate that is inf or partly NaN
    OUT_OF_RANGE = "out_of_range"  # a marker farther than max_abs_position_m
    WRONG_LENGTH = "wrong_length"  # a PoseArray whose length is not the mapping's slot count
    UNKNOWN_ID = "unknown_id"  # a MarkerArray id the mapping does not know
    DUPLICATE_ID = "duplicate_id"  # a MarkerArray id seen twice in one message
    MALFORMED = "malformed"  # a serialized message that cannot be decoded (dropped)
    UNSTAMPED = "unstamped"  # a marker frame with a zero stamp (its receipt time is used)
    OUT_OF_ORDER = "out_of_order"  # a marker frame older than the newest (dropped)
    CMD_VEL_INVALID = "cmd_vel_invalid"  # a non-finite or absurd velocity command (ignored)
    MISSED_FRAMES = "missed_frames"  # frames absent from the input stream by its stamps


class WorkProblem(StrEnum):
    """What the completer itself had to skip, reduce, reset or repair."""

    SKIPPED_TICKS = (
        "skipped_ticks"  # a tick not run because earlier ones were still running or waiting
    )
    DEGRADED_TICKS = "degraded_ticks"  # a tick over budget: fewer futures from then on
    SKIPPED_FRAMES = "skipped_frames"  # input frames not completed (busy lane or rate limit)
    RESETS = "resets"  # resynchronisations (stamps or clock jumped)
    NON_FINITE_OUTPUT = (
        "non_finite_output"  # output values of the model replaced before publishing
    )
    TICK_ERRORS = "tick_errors"  # ticks or completions that raised


COUNTED = tuple(InputProblem) + tuple(WorkProblem)
