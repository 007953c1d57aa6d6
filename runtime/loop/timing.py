"""Per-tick timing statistics without allocation on the hot path.

A fixed histogram of 1 us bins (to 20 ms, then an overflow bin) per measured quantity: recording is
one index and one increment; percentiles come from the cumulative counts at the end (exact to 1 us).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

BIN_NS = 1_000
N_BINS = 20_000


class Histogram:
    """Counts of durations in 1 us bins; the last bin collects everything >= 20 ms."""

    __slots__ = ("bins", "count", "max_ns", "min_ns", "name", "sum_ns")

    def __init__(self, name: str) -> None:
        self.name = name
        self.bins = [0] * (N_BINS + 1)
        self.count = 0
        self.sum_ns = 0
        self.max_ns = 0
        self.min_ns = 1 << 62

    def record(self, ns: int) -> None:
        if ns < 0:
            ns = 0
        i = ns // BIN_NS
        self.bins[i if i < N_BINS else N_BINS] += 1
        self.count += 1
        self.sum_ns += ns
        if ns > self.max_ns:
            self.max_ns = ns
        if ns < self.min_ns:
            self.min_ns = ns

    def percentile_us(self, q: float) -> float:
        """Upper edge of the bin holding the q-th percentile (0 < q <= 100), in us; nan when empty."""
        if self.count == 0:
            return math.nan
        target = math.ceil(self.count * q / 100.0)
        seen = 0
        for i, c in enumerate(self.bins):
            seen += c
            if seen >= target:
                return min((i + 1) * BIN_NS, self.max_ns) / 1000.0 if i < N_BINS else self.max_ns / 1000.0
        return self.max_ns / 1000.0

    def summary(self) -> dict[str, float]:
        if self.count == 0:
            return {"count": 0}
        return {
            "count": self.count,
            "mean_us": round(self.sum_ns / self.count / 1000.0, 2),
            "p50_us": self.percentile_us(50),
            "p99_us": self.percentile_us(99),
            "p99_9_us": self.percentile_us(99.9),
            "max_us": round(self.max_ns / 1000.0, 1),
        }

    def merge(self, other: Histogram) -> None:
        for i, c in enumerate(other.bins):
            self.bins[i] += c
        self.count += other.count
        self.sum_ns += other.sum_ns
        self.max_ns = max(self.max_ns, other.max_ns)
        self.min_ns = min(self.min_ns, other.min_ns)


STAGES = ("read", "estimate", "reference", "control", "safety", "write", "publish")


@dataclass(slots=True)
class LoopStats:
    """Everything the loop measures about itself."""

    ticks: int = 0
    overruns: int = 0  # ticks whose work ended after the next deadline
    missed_ticks: int = 0  # deadlines skipped (no catch-up burst)
    dt_clamped: int = 0
    max_overrun_streak: int = 0
    overrun_streak: int = 0
    wake: Histogram = field(default_factory=lambda: Histogram("wake_latency"))
    tick: Histogram = field(default_factory=lambda: Histogram("tick_compute"))
    stages: dict[str, Histogram] = field(default_factory=lambda: {name: Histogram(name) for name in STAGES})
    sim: Histogram = field(
        default_factory=lambda: Histogram("sim_plant")
    )  # simulated physics, not a tick cost

    def summary(self) -> dict[str, object]:
        return {
            "ticks": self.ticks,
            "overruns": self.overruns,
            "missed_ticks": self.missed_ticks,
            "dt_clamped": self.dt_clamped,
            "max_overrun_streak": self.max_overrun_streak,
            "wake_latency": self.wake.summary(),
            "tick_compute": self.tick.summary(),
            "stages": {k: v.summary() for k, v in self.stages.items()},
            "sim_plant": self.sim.summary(),
        }


class OverrunLog:
    """The loop's ``event=overrun`` warnings: at most one line per ``interval_s`` of loop time.

    A line carries the loop time ``t_s``, ``count`` (overruns since the previous line), ``total`` (since
    start), ``worst_late_us`` (how far past the next deadline the latest-ending of those ticks ended),
    ``worst_compute_us``, and the deadlines skipped since the previous line (``missed``) and in all
    (``missed_total``). The first overrun is reported at once; later ones when the interval has passed,
    on the next tick (an overrun or not) or at the end of the run (``flush``): none goes unreported.
    Per tick: a comparison or two, nothing allocated unless a line is written.
    """

    __slots__ = (
        "count",
        "interval_s",
        "missed_at_line",
        "next_s",
        "say",
        "worst_compute_ns",
        "worst_late_ns",
    )

    def __init__(self, interval_s: float, say: Callable[..., None]) -> None:
        self.interval_s = interval_s
        self.say = say
        self.next_s = -math.inf
        self.count = 0
        self.worst_late_ns = 0
        self.worst_compute_ns = 0
        self.missed_at_line = 0

    def overrun(self, stats: LoopStats, now_s: float, late_ns: int, compute_ns: int) -> None:
        self.count += 1
        if late_ns > self.worst_late_ns:
            self.worst_late_ns = late_ns
        if compute_ns > self.worst_compute_ns:
            self.worst_compute_ns = compute_ns
        if now_s >= self.next_s:
            self.flush(stats, now_s)

    def due(self, now_s: float) -> bool:
        """Overruns are waiting to be reported and their interval has passed."""
        return self.count > 0 and now_s >= self.next_s

    def flush(self, stats: LoopStats, now_s: float) -> None:
        """Report the overruns counted since the last line (none: no line) and start a new interval."""
        if not self.count:
            return
        self.say(
            "warn",
            "overrun",
            t_s=round(now_s, 3),
            count=self.count,
            total=stats.overruns,
            worst_late_us=self.worst_late_ns // 1000,
            worst_compute_us=self.worst_compute_ns // 1000,
            missed=stats.missed_ticks - self.missed_at_line,
            missed_total=stats.missed_ticks,
            streak=stats.overrun_streak,
        )
        self.next_s = now_s + self.interval_s
        self.count = 0
        self.worst_late_ns = self.worst_compute_ns = 0
        self.missed_at_line = stats.missed_ticks


@dataclass(frozen=True, slots=True)
class BudgetVerdict:
    """A run's timing against the loop's period (``budget_verdict``)."""

    period_us: float
    rate_hz: float
    within: bool
    failures: tuple[str, ...]  # each broken condition, with its numbers
    overruns: int
    missed_ticks: int

    def text(self) -> str:
        head = f"loop budget {self.period_us:.0f} us at {self.rate_hz:g} Hz:"
        counts = f"({self.overruns} overruns, {self.missed_ticks} missed ticks)"
        if self.within:
            return f"{head} within budget {counts}"
        return f"{head} EXCEEDED: {'; '.join(self.failures)} {counts}"

    def as_dict(self) -> dict[str, object]:
        return {
            "period_us": self.period_us,
            "within": self.within,
            "failures": list(self.failures),
            "overruns": self.overruns,
            "missed_ticks": self.missed_ticks,
        }


def budget_verdict(stats: LoopStats, rate_hz: float) -> BudgetVerdict:
    """The loop budget rule (docs/architecture.md): a run is within budget when

    1. p99 wake latency + p99 tick compute <= the period (the usual tick fits in it),
    2. p99.9 wake latency <= the period (the rare late wake still leaves the tick its deadline),
    3. no deadline was skipped (zero missed ticks).

    Overruns (a tick that ended after the next deadline) are counted beside the verdict; one that makes
    the loop skip a deadline breaks rule 3. A run with no ticks has nothing to judge: within budget.
    """
    period_us = 1e6 / rate_hz
    fails: list[str] = []
    if stats.wake.count and stats.tick.count:
        wake99, tick99 = stats.wake.percentile_us(99), stats.tick.percentile_us(99)
        if wake99 + tick99 > period_us:
            fails.append(f"wake p99 {_us(wake99)} + compute p99 {_us(tick99)} > {_us(period_us)}")
        wake999 = stats.wake.percentile_us(99.9)
        if wake999 > period_us:
            fails.append(f"wake p99.9 {_us(wake999)} > {_us(period_us)}")
    if stats.missed_ticks:
        n = stats.missed_ticks
        fails.append(f"{n} deadline{'' if n == 1 else 's'} skipped")
    return BudgetVerdict(period_us, rate_hz, not fails, tuple(fails), stats.overruns, stats.missed_ticks)


def _us(value_us: float) -> str:
    return f"{value_us / 1000:.1f} ms" if value_us >= 1000 else f"{value_us:.0f} us"
