"""Monotonic time and sleeping until an absolute deadline (CLOCK_MONOTONIC, TIMER_ABSTIME).

Absolute deadlines do not drift: each tick's deadline is start + k * period, whatever the previous
tick cost. Python has no clock_nanosleep with TIMER_ABSTIME, so we call libc's through ctypes (the
GIL is released during the call); where that is unavailable, time.sleep on the remaining interval.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import time
from collections.abc import Callable

CLOCK_MONOTONIC = 1
TIMER_ABSTIME = 1
_EINTR = 4

monotonic_ns: Callable[[], int] = time.monotonic_ns


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def _load_clock_nanosleep() -> Callable[[int], None] | None:
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        fn = libc.clock_nanosleep
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec), ctypes.POINTER(_Timespec)]
    fn.restype = ctypes.c_int
    ts = _Timespec()
    ref = ctypes.byref(ts)

    def sleep_until_ns(deadline_ns: int) -> None:
        ts.tv_sec, ts.tv_nsec = divmod(deadline_ns, 1_000_000_000)
        while fn(CLOCK_MONOTONIC, TIMER_ABSTIME, ref, None) == _EINTR:
            pass  # a signal arrived: sleep on to the same absolute deadline

    return sleep_until_ns


def _fallback_sleep_until_ns(deadline_ns: int) -> None:
    remaining = deadline_ns - time.monotonic_ns()
    if remaining > 0:
        time.sleep(remaining / 1e9)


_native = _load_clock_nanosleep()
sleep_until_ns: Callable[[int], None] = _native if _native is not None else _fallback_sleep_until_ns
HAVE_ABSOLUTE_SLEEP = _native is not None


class VirtualClock:
    """Simulated time for running the real loop faster than real time (``wmr sim`` with events).

    Sleeping jumps the clock to the deadline; ``stall(s)`` models a loop that hangs for s seconds.
    """

    def __init__(self, start_ns: int = 1_000_000_000) -> None:
        self.now_ns = start_ns

    def __call__(self) -> int:
        return self.now_ns

    def sleep_until(self, deadline_ns: int) -> None:
        if deadline_ns > self.now_ns:
            self.now_ns = deadline_ns

    def stall(self, seconds: float) -> None:
        self.now_ns += round(seconds * 1e9)
