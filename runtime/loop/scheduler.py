"""The fixed-rate scheduler: absolute deadlines start + k * period on CLOCK_MONOTONIC.

Overruns are handled as ros2_control's controller_manager does: the missed deadlines are skipped
(no catch-up burst of back-to-back ticks), counted, and reported at a throttled rate by the caller.
"""

from __future__ import annotations

from collections.abc import Callable

from wmr.runtime.loop.clock import monotonic_ns, sleep_until_ns


class FixedRateScheduler:
    """``wait()`` sleeps to the next deadline and returns how late it woke (ns) and how many it skipped."""

    def __init__(
        self,
        period_ns: int,
        *,
        clock: Callable[[], int] = monotonic_ns,
        sleep_until: Callable[[int], None] = sleep_until_ns,
    ) -> None:
        if period_ns <= 0:
            raise ValueError(f"period_ns must be > 0, got {period_ns}")
        self.period_ns = period_ns
        self._clock = clock
        self._sleep_until = sleep_until
        self.start_ns = 0
        self.index = 0  # index of the deadline we are working towards
        self.deadline_ns = 0

    def start(self, now_ns: int | None = None) -> int:
        """Tick 0's deadline is now; returns it."""
        self.start_ns = self._clock() if now_ns is None else now_ns
        self.index = 0
        self.deadline_ns = self.start_ns
        return self.start_ns

    def wait(self) -> tuple[int, int, int]:
        """Advance to the next deadline and sleep until it.

        Returns (deadline_ns, wake_latency_ns, skipped). Less than a period late, the tick runs at once
        (its wake latency says how late). A period or more late, the deadlines in between are skipped
        and counted, and the tick runs at once for the latest deadline that has passed.
        """
        self.index += 1
        deadline = self.start_ns + self.index * self.period_ns
        now = self._clock()
        skipped = 0
        if now >= deadline + self.period_ns:
            # More than a whole period late: jump to the latest deadline not in the future.
            behind = (now - deadline) // self.period_ns
            skipped = behind
            self.index += behind
            deadline = self.start_ns + self.index * self.period_ns
        if now < deadline:
            self._sleep_until(deadline)
            now = self._clock()
        self.deadline_ns = deadline
        return deadline, now - deadline, skipped
