"""The drivers of a recorded run on fakes: each one the same interface as the driver it wraps
(drivers/interfaces.py), handing the recorder what it returned and what it was asked.

Fake drivers read the simulated plant, so there is no bus or port to record; what the loop receives
from them is what their interface methods return (runtime/record/driver_calls.py has what is written
and how). Each wrapper forwards every call unchanged and appends one tuple to the recorder's queue
(runtime/record/items.py ``DCALL``) for a call that matters for the outputs (``command``, ``write``,
``quick_stop``, ``reset_fault``, ``activate``, ``open`` ...) and for a read whose value is not the
object the same read returned before (a new sample); an unchanged read costs the loop a counter and
an identity test. A fake's fault injection (``inject_fault``, ``inject_silence``,
``inject_garbage``: scenario events) is forwarded; anything else of the driver is ``inner``'s.
"""

from __future__ import annotations

import time
import types
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from wmr.drivers.interfaces import (
    Driver,
    DriverSet,
    RangeSensorGeometry,
)
from wmr.runtime.record.driver_calls import (
    ACTIVATE,
    CALL_NAMES,
    CLOSE,
    COMMAND,
    COUNT,
    DEACTIVATE,
    ENABLED,
    FAULT,
    GEOMETRY,
    IN_DEAD_ZONE,
    LATEST,
    N_CALLS,
    OPEN,
    QUICK_STOP,
    RESET_ANSWER,
    RESET_FAULT,
    TAKE_FIX,
    WRITE,
)
from wmr.runtime.record.items import DCALL, ItemSink

_mono = time.monotonic_ns
_UNSET: Any = object()  # no read yet: the first one is always written


def _own_copy(fn: Any) -> Any:
    """``fn`` with a code object of its own. CPython specialises a function's attribute reads and
    calls in its code object, for the types it meets: one body shared by six wrapper classes (and six
    drivers) meets six, and runs unspecialised."""
    return types.FunctionType(
        fn.__code__.replace(), fn.__globals__, fn.__name__, fn.__defaults__, fn.__closure__
    )


def _reader(code: int, name: str, *, prop: bool = False) -> Any:
    """The wrapper's read ``name`` (a method, or with ``prop`` a property) of the driver: its value,
    written when it is another object than the one this read returned before. One frame, no helper
    call (in the loop, between the stack's own work, each extra Python call costs a microsecond)."""

    def read(self: _Recorded) -> Any:
        try:
            value = getattr(self._inner, name) if prop else getattr(self._inner, name)()
        except Exception as exc:
            self._raised(code, None, exc)
            raise
        count = self._count
        c = count[code]
        count[code] = c + 1
        sink = self._sink
        seg = sink.seg
        if seg != self._seg[code]:
            self._seg[code] = seg
            self._base[code] = c
        if value is not self._last[code]:
            self._last[code] = value
            sink.put((DCALL, 0, seg, _mono(), self._kind, code, c - self._base[code], value, None))
        return value

    read.__name__ = read.__qualname__ = name
    fn = _own_copy(read)
    return property(fn) if prop else fn


class _Recorded:
    """Forwarding and recording shared by the wrappers: the lifecycle, reads and calls. ``poll`` is
    the driver's own, unwrapped: nothing it returns reaches the loop, and one that raises ends the
    run (or its start-up) inside a tick that is then not compared."""

    def __init__(self, inner: Any, sink: ItemSink, kind: str) -> None:
        self._inner = inner
        self._sink = sink
        self._kind = kind
        self.name: str = inner.name
        self.health = inner.health  # the driver's own counters (telemetry reads them)
        self.poll: Callable[[float], None] = inner.poll
        self._count = [0] * N_CALLS  # calls of each name so far (the summary)
        self._seg = [-1] * N_CALLS  # the segment of each name's last call
        self._base = [0] * N_CALLS  # the count when that segment began (ordinal = count - base)
        self._last: list[Any] = [_UNSET] * N_CALLS

    # Not the interface: the fake's fault injection (scenario events, tests) reaches the driver itself.
    # (Forwarded one by one: a __getattr__ would slow every attribute read of the wrapper.)
    @property
    def inner(self) -> Any:
        """The wrapped driver."""
        return self._inner

    def inject_silence(self, now_s: float, duration_s: float) -> None:
        self._inner.inject_silence(now_s, duration_s)

    def inject_garbage(self, n_frames: int) -> None:
        self._inner.inject_garbage(n_frames)

    def _ordinal(self, code: int, seg: int) -> int:
        """Count the call; its ordinal in ``seg`` (the calls of that name since the segment began)."""
        c = self._count[code]
        self._count[code] = c + 1
        if seg != self._seg[code]:
            self._seg[code] = seg
            self._base[code] = c
        return c - self._base[code]

    def _read_value(self, code: int, value: Any) -> Any:
        """A read's bookkeeping for ``value`` (the rare reads: what ``_reader`` does in one frame)."""
        sink = self._sink
        seg = sink.seg
        k = self._ordinal(code, seg)
        if value is not self._last[code]:
            self._last[code] = value
            sink.put((DCALL, 0, seg, _mono(), self._kind, code, k, value, None))
        return value

    def _called(self, code: int, args: tuple[float, ...]) -> None:
        sink = self._sink
        seg = sink.seg
        sink.put((DCALL, 0, seg, _mono(), self._kind, code, self._ordinal(code, seg), args, None))

    def _raised(self, code: int, args: tuple[float, ...] | None, exc: Exception) -> None:
        sink = self._sink
        seg = sink.seg
        sink.put((DCALL, 0, seg, _mono(), self._kind, code, self._ordinal(code, seg), args, exc))
        if code < 16:
            self._last[code] = _UNSET  # the read after it is written, whatever it returns

    def _call(self, code: int, fn: Callable[[], object]) -> None:
        try:
            fn()
        except Exception as exc:
            self._raised(code, (), exc)
            raise
        self._called(code, ())

    def open(self) -> None:
        self._call(OPEN, self._inner.open)

    def activate(self) -> None:
        self._call(ACTIVATE, self._inner.activate)

    def deactivate(self) -> None:
        self._call(DEACTIVATE, self._inner.deactivate)

    def close(self) -> None:
        self._call(CLOSE, self._inner.close)

    def counts(self) -> dict[str, int]:
        """How many calls of each name the loop made (the recording's summary)."""
        return {CALL_NAMES[c]: n for c, n in enumerate(self._count) if n}


class RecordedWheelDrives(_Recorded):
    def inject_fault(self, text: str, *, wheel: int = 0, persistent: bool = False) -> None:
        self._inner.inject_fault(text, wheel=wheel, persistent=persistent)

    enabled = _reader(ENABLED, "enabled", prop=True)
    fault = _reader(FAULT, "fault", prop=True)
    latest = _reader(LATEST, "latest")

    def command(self, tau_r_nm: float, tau_l_nm: float) -> None:
        try:
            self._inner.command(tau_r_nm, tau_l_nm)
        except Exception as exc:
            self._raised(COMMAND, (tau_r_nm, tau_l_nm), exc)
            raise
        sink = self._sink
        seg = sink.seg
        k = self._ordinal(COMMAND, seg)
        sink.put((DCALL, 0, seg, _mono(), self._kind, COMMAND, k, (tau_r_nm, tau_l_nm), None))

    def write(self, now_s: float) -> None:
        try:
            self._inner.write(now_s)
        except Exception as exc:
            self._raised(WRITE, (now_s,), exc)
            raise
        sink = self._sink
        seg = sink.seg
        sink.put((DCALL, 0, seg, _mono(), self._kind, WRITE, self._ordinal(WRITE, seg), (now_s,), None))

    def quick_stop(self) -> None:
        self._call(QUICK_STOP, self._inner.quick_stop)

    def reset_fault(self, now_s: float) -> str:
        try:
            why = self._inner.reset_fault(now_s)
        except Exception as exc:
            self._raised(RESET_FAULT, (now_s,), exc)
            raise
        self._called(RESET_FAULT, (now_s,))
        return str(self._read_value(RESET_ANSWER, why))


class RecordedPositionSensor(_Recorded):
    take_fix = _reader(TAKE_FIX, "take_fix")
    in_dead_zone = _reader(IN_DEAD_ZONE, "in_dead_zone", prop=True)


class RecordedImu(_Recorded):
    latest = _reader(LATEST, "latest")


class RecordedRangeSensors(_Recorded):
    count = _reader(COUNT, "count", prop=True)
    latest = _reader(LATEST, "latest")

    def geometry(self) -> tuple[RangeSensorGeometry, ...]:
        inner = self._inner
        if not hasattr(inner, "geometry"):  # optional (the safety stage asks with hasattr): none is ()
            return tuple(self._read_value(GEOMETRY, ()))
        return tuple(self._geometry())

    _geometry = _reader(GEOMETRY, "geometry")


class RecordedObstacleDetector(_Recorded):
    latest = _reader(LATEST, "latest")

    def geometry(self) -> Any:
        if not hasattr(self._inner, "geometry"):  # optional: none is None (as its absence means)
            return self._read_value(GEOMETRY, None)
        return self._geometry()

    _geometry = _reader(GEOMETRY, "geometry")


class RecordedTouchSensor(_Recorded):
    latest = _reader(LATEST, "latest")


_WRAPPERS: dict[str, type[_Recorded]] = {
    "drives": RecordedWheelDrives,
    "position": RecordedPositionSensor,
    "imu": RecordedImu,
    "ranges": RecordedRangeSensors,
    "obstacle": RecordedObstacleDetector,
    "touch": RecordedTouchSensor,
}
KINDS = tuple(_WRAPPERS)


@dataclass(slots=True)
class RecordedDrivers:
    """The wrapped drivers (what the loop is given) and the wrappers by kind (their counts)."""

    drivers: DriverSet
    by_kind: dict[str, _Recorded]

    def names(self) -> dict[str, str]:
        return {kind: w.name for kind, w in self.by_kind.items()}

    def counts(self) -> dict[str, dict[str, int]]:
        return {kind: w.counts() for kind, w in self.by_kind.items()}


def record_drivers(ds: DriverSet, sink: ItemSink) -> RecordedDrivers:
    """``ds`` with every device wrapped (its interface calls recorded into ``sink``)."""
    by_kind: dict[str, _Recorded] = {}
    for kind, cls in _WRAPPERS.items():
        d: Driver | None = getattr(ds, kind)
        if d is not None:
            by_kind[kind] = cls(d, sink, kind)
    if ds.extra:
        raise ValueError("drivers beyond the six device kinds cannot be recorded at the interface")
    return RecordedDrivers(DriverSet.of_kinds(by_kind), by_kind)
