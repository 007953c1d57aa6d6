"""The fixed-rate scheduler: absolute deadlines, no drift, skipped ticks on overrun (no catch-up)."""

from __future__ import annotations

import time

from wmr.runtime.loop.clock import HAVE_ABSOLUTE_SLEEP, monotonic_ns, sleep_until_ns
from wmr.runtime.loop.scheduler import FixedRateScheduler
from wmr.runtime.loop.timing import Histogram, LoopStats


class FakeClock:
    """A clock that sleeping advances exactly; work advances it by what the test says."""

    def __init__(self) -> None:
        self.now = 1_000_000_000

    def __call__(self) -> int:
        return self.now

    def sleep_until(self, deadline: int) -> None:
        self.now = max(self.now, deadline)


def test_deadlines_are_absolute_and_do_not_drift() -> None:
    clock = FakeClock()
    s = FixedRateScheduler(2_000_000, clock=clock, sleep_until=clock.sleep_until)
    start = s.start()
    for k in range(1, 100_001):
        clock.now += 1_234_567 if k % 7 else 17  # uneven work, always inside the period
        deadline, late, skipped = s.wait()
        assert deadline == start + k * 2_000_000
        assert late == 0 and skipped == 0
    # 100 000 ticks at 500 Hz = 200 s exactly: the deadline is not shifted by the work done.
    assert clock.now - start == 200_000_000_000


def test_small_overrun_runs_late_without_skipping() -> None:
    clock = FakeClock()
    s = FixedRateScheduler(1_000_000, clock=clock, sleep_until=clock.sleep_until)
    start = s.start()
    clock.now += 1_500_000  # 0.5 ms into the next period
    deadline, late, skipped = s.wait()
    assert (deadline, late, skipped) == (start + 1_000_000, 500_000, 0)
    deadline, late, skipped = s.wait()  # back on the grid
    assert (deadline, late, skipped) == (start + 2_000_000, 0, 0)


def test_long_stall_skips_missed_ticks_no_catch_up_burst() -> None:
    clock = FakeClock()
    s = FixedRateScheduler(1_000_000, clock=clock, sleep_until=clock.sleep_until)
    start = s.start()
    clock.now += 10_300_000  # a 10.3 ms stall
    deadline, late, skipped = s.wait()
    assert skipped == 9  # deadlines 1..9 skipped; we run for deadline 10 (passed 0.3 ms ago)
    assert deadline == start + 10_000_000
    assert late == 300_000
    d2, late2, skipped2 = s.wait()
    assert (d2, late2, skipped2) == (start + 11_000_000, 0, 0)  # the next one sleeps: no burst


def test_real_clock_tick_count_within_one() -> None:
    """Over 1 s of real time at 500 Hz the scheduler runs 500 ticks (+-1), whatever the load."""
    s = FixedRateScheduler(2_000_000)
    start = s.start()
    ticks = 0
    skipped_total = 0
    period = 2_000_000
    while True:
        deadline, _, skipped = s.wait()
        if deadline - start >= 1_000_000_000:
            # A stall in the last wait skipped deadlines on both sides of the 1 s mark: count only
            # those before it (deadline - j * period for j = 1..skipped).
            skipped_total += max(0, skipped - (deadline - start - 1_000_000_000) // period)
            break
        skipped_total += skipped
        ticks += 1
    assert abs(ticks + skipped_total - 500) <= 1
    assert abs((monotonic_ns() - start) / 1e9 - 1.0) < 0.05


def test_absolute_sleep_wakes_after_deadline() -> None:
    assert HAVE_ABSOLUTE_SLEEP
    deadline = monotonic_ns() + 3_000_000
    sleep_until_ns(deadline)
    assert monotonic_ns() >= deadline
    t0 = time.monotonic_ns()
    sleep_until_ns(t0 - 1_000_000)  # in the past: returns at once
    assert time.monotonic_ns() - t0 < 5_000_000


def test_histogram_percentiles() -> None:
    h = Histogram("x")
    for us in range(1, 1001):
        h.record(us * 1000)
    assert h.count == 1000
    # Percentiles are the upper edge of their 1 us bin: conservative by at most 1 us.
    assert h.percentile_us(50) == 501.0
    assert h.percentile_us(99) == 991.0
    assert h.percentile_us(100) == 1000.0  # capped by the true maximum
    h.record(50_000_000)  # beyond the last bin
    assert h.max_ns == 50_000_000
    assert h.percentile_us(100) == 50_000.0
    s = LoopStats().summary()
    assert s["ticks"] == 0
