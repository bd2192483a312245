"""K, the futures of a tick, adapted to how long ticks and rollouts take (ROS-free)."""

from __future__ import annotations

from collections.abc import Callable, Mapping

from graph_motion_glow_ros.core.problems import WorkProblem

Warn = Callable[[str, str], None]  # (problem kind, message): the node logs it, throttled per kind


class FuturesBudget:
    """K, the futures of a tick: halved after an overrun or a late completion (not below the
    minimum, counted as a degraded tick), grown back one by one while ticks leave slack."""

    def __init__(
        self, maximum: int, count: Callable[[Mapping[str, int]], None], warn: Warn
    ) -> None:
        self.maximum = self.current = maximum
        self._count, self._warn = count, warn
        self._last_reduced_s = -float("inf")

    def after_tick(self, elapsed_s: float, budget_s: float, minimum: int) -> None:
        if elapsed_s > budget_s:
            self.reduce(f"tick took {1000 * elapsed_s:.1f} ms", minimum)
        elif elapsed_s < 0.5 * budget_s and self.current < self.maximum:
            self.current += 1

    def after_wait(self, wanted: int, waited_s: float, period_s: float) -> int:
        """The futures of a tick that waited ``waited_s`` for an earlier one: none once it waited
        more than half a period ``period_s`` (counted as a degraded tick), so that the ticks
        behind an overrun catch up instead of being skipped; else ``wanted``."""
        if not wanted or waited_s <= 0.5 * period_s:
            return wanted
        self._count({WorkProblem.DEGRADED_TICKS: 1})
        self._warn(
            WorkProblem.DEGRADED_TICKS,
            f"a tick waited {1000 * waited_s:.1f} ms for the one before: no futures",
        )
        return 0

    def reduce(
        self, reason: str, minimum: int, now_s: float | None = None, interval_s: float = 0.0
    ) -> None:
        """Halve K; with ``now_s``, at most once per ``interval_s``."""
        if self.current <= minimum:
            return
        if now_s is not None:
            if now_s - self._last_reduced_s < interval_s:
                return
            self._last_reduced_s = now_s
        self.current = max(minimum, self.current // 2)
        self._count({WorkProblem.DEGRADED_TICKS: 1})
        self._warn(WorkProblem.DEGRADED_TICKS, f"{reason}: now {self.current} futures")
