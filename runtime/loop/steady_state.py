"""The steady-state tracking error of a run: the position error over its last half, in O(1) memory.

Steady state is defined as the last half of the run's motion (from t = duration / 2 of motion on): the
start-up transient (the robot settling onto its reference) is left out, whatever the run's length,
which is only known when it ends. The error is e = |p_d - p| of the tracked point, as the tracking
metrics' (control/metrics.py). Samples go into time buckets (a fixed array, nothing allocated per
tick); when the run outgrows the array, neighbouring buckets are merged and the width doubles. The
window therefore starts at the first bucket boundary at or after half the run: its start is stated
with the numbers (``SteadyState.from_s``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

BUCKETS = 256
FIRST_WIDTH_S = 0.25


@dataclass(frozen=True, slots=True)
class SteadyState:
    """RMS and max of the position error from ``from_s`` to ``to_s`` of motion (``samples`` ticks)."""

    from_s: float
    to_s: float
    rms_m: float
    max_m: float
    samples: int

    def as_dict(self) -> dict[str, float | int]:
        return {
            "from_s": round(self.from_s, 3),
            "to_s": round(self.to_s, 3),
            "rms_m": self.rms_m,
            "max_m": self.max_m,
            "samples": self.samples,
        }


class SteadyError:
    """``add(t, e)`` each tick; ``result()`` the last half's RMS and max (None before any sample)."""

    __slots__ = ("_e2", "_max", "_n", "last_t", "t0", "width_s")

    def __init__(self, width_s: float = FIRST_WIDTH_S) -> None:
        self.width_s = width_s
        self.t0 = math.nan
        self.last_t = math.nan
        self._e2 = [0.0] * BUCKETS
        self._max = [0.0] * BUCKETS
        self._n = [0] * BUCKETS

    def add(self, t_s: float, error_m: float) -> None:
        if self.t0 != self.t0:  # the first sample: the run's motion starts here
            self.t0 = t_s
        self.last_t = t_s
        i = int((t_s - self.t0) / self.width_s)
        while i >= BUCKETS:
            self._merge()
            i = int((t_s - self.t0) / self.width_s)
        if i < 0:
            i = 0
        self._e2[i] += error_m * error_m
        if error_m > self._max[i]:
            self._max[i] = error_m
        self._n[i] += 1

    def _merge(self) -> None:
        """Pairs of buckets into one, the width doubled (rare: log2 of the run's length times)."""
        e2, mx, n = self._e2, self._max, self._n
        half = BUCKETS // 2
        for j in range(half):
            a, b = 2 * j, 2 * j + 1
            e2[j] = e2[a] + e2[b]
            mx[j] = mx[a] if mx[a] > mx[b] else mx[b]
            n[j] = n[a] + n[b]
        for j in range(half, BUCKETS):
            e2[j], mx[j], n[j] = 0.0, 0.0, 0
        self.width_s *= 2.0

    def result(self) -> SteadyState | None:
        if self.t0 != self.t0:
            return None
        duration = self.last_t - self.t0
        first = math.ceil(duration / 2.0 / self.width_s - 1e-9)
        # At least the last bucket: a run shorter than two buckets is judged on its last one.
        last = min(int(duration / self.width_s), BUCKETS - 1)
        first = min(first, last)
        n = sum(self._n[first : last + 1])
        if n == 0:
            return None
        e2 = sum(self._e2[first : last + 1])
        return SteadyState(
            first * self.width_s, duration, math.sqrt(e2 / n), max(self._max[first : last + 1]), n
        )
