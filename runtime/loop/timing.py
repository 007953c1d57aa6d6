"""Per-tick timing statistics without allocation on the hot path.

A fixed histogram of 1 us bins (to 20 ms, then an overflow bin) per measured quantity: recording is
one index and one increment; percentiles come from the cumulative counts at the end (exact to 1 us).
"""

from __future__ import annotations

import math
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
