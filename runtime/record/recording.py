"""A recording read into memory (the ``Recording`` value) and what its items mean when replayed.

Kept apart from reading the file (runtime/record/reader.py) so that the replay, export-can and the
tests share one definition of what a recording holds: streams of recorded calls per segment (the
start-up, tick k, after tick k), the ticks, the commands, the gaps, the drivers' clock.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import can
from wmr.runtime.loop.commands import Command
from wmr.runtime.record import format as rf
from wmr.runtime.record.driver_calls import DeviceCalls


class RecordingError(Exception):
    """The file is not a readable wmr recording; the message says what is wrong and where."""


@dataclass(slots=True)
class Stream:
    key: str
    kind: str  # "can" | "serial"
    owner: str
    topic_rx: str
    params: dict[str, Any] = field(default_factory=dict)
    open_error: dict[str, Any] | None = None
    rx: dict[int, list[Any]] = field(default_factory=dict)  # segment -> items
    tx: dict[int, list[Any]] = field(default_factory=dict)
    rx_times: list[tuple[int, Any]] = field(default_factory=list)  # (segment, item) received: export


@dataclass(slots=True)
class Recording:
    path: str
    size: int
    meta: dict[str, str]
    config: dict[str, Any]
    clock_startup: list[int]
    ticks: list[rf.TickMsg]
    tick_log_ns: list[int]
    streams: dict[str, Stream]
    commands: dict[int, tuple[list[Command], bool]]
    gaps: list[dict[str, Any]]
    summary: dict[str, Any] | None
    messages: int
    created_ns: int
    partial: str = ""  # why the file ends early (with --partial), else ""
    # The drivers' own clock (TransportFactory.monotonic), per segment in call order (s); empty for a
    # file without /clock/drivers (older recordings): their replay reads the real clock.
    driver_clock: dict[int, list[float]] = field(default_factory=dict)
    # A recording at the driver interface (fake drivers; runtime/record/driver_calls.py): the calls
    # by device kind. Empty for a recording of the buses and ports.
    driver_calls: dict[str, DeviceCalls] = field(default_factory=dict)

    @property
    def complete_ticks(self) -> int:
        n = 0
        for t in self.ticks:
            if not t.complete:
                break
            n += 1
        return n

    @property
    def duration_s(self) -> float:
        if len(self.ticks) < 2:
            return 0.0
        return (self.ticks[-1].t_ns - self.ticks[0].t_ns) / 1e9

    def first_gap_tick(self) -> int | None:
        """The first tick whose outputs cannot be compared (inputs lost in or before it), or None."""
        if not self.gaps:
            return None
        firsts = []
        for g in self.gaps:
            tick = max(int(g.get("first_tick", -1)), -1)
            firsts.append(tick + 1 if g.get("first_phase") == "after" else max(tick, 0))
        return min(firsts)


def make_error(spec: dict[str, Any], kind: str) -> BaseException:
    """An exception like the recorded one (same class where it is known, same args): the inverse of
    runtime/record/format.py ``error_spec``."""
    name = str(spec.get("type", ""))
    args = list(spec.get("args", []))
    if kind == "can":
        cls = getattr(can, name, None)
        if not (isinstance(cls, type) and issubclass(cls, can.CanError)):
            cls = can.CanOperationError
        exc = cls.__new__(cls)
        Exception.__init__(exc, *args)  # the recorded text as it was (python-can appends the error code)
        exc.error_code = spec.get("error_code")
        return exc
    import serial

    scls = getattr(serial, name, None) or getattr(serial.serialutil, name, None)
    if isinstance(scls, type) and issubclass(scls, OSError):
        try:
            return scls(*args)
        except TypeError:
            return scls(str(spec.get("text", "")))
    if isinstance(spec.get("errno"), int):
        return OSError(spec["errno"], str(spec.get("text", "")))
    return OSError(str(spec.get("text", "")))


class NothingWaiting:
    """A recorded serial ``in_waiting`` that returned 0 with no read after it (the poll found nothing)."""

    __slots__ = ()

    def __repr__(self) -> str:
        return "NOTHING_WAITING"


NOTHING_WAITING = NothingWaiting()


@dataclass(slots=True)
class ErrorItem:
    exc_spec: dict[str, Any]
    kind: str
    where: str
    frame: Any = None

    def make(self) -> BaseException:
        return make_error(self.exc_spec, self.kind)


def bus_time_s(it: rf.CanItem, wall_ns: int) -> float:
    """The bus's timestamp of a received frame (s): its receive time less its age (0.0: none)."""
    if it.age_us == rf.NO_AGE:
        return 0.0
    return (wall_ns // 1000 - it.age_us) / 1e6


def to_message(it: rf.CanItem, wall_ns: int) -> can.Message:
    f = it.flags
    return can.Message(
        timestamp=bus_time_s(it, wall_ns),
        arbitration_id=it.id,
        is_extended_id=bool(f & rf.F_EXT),
        is_remote_frame=bool(f & rf.F_RTR),
        is_error_frame=bool(f & rf.F_ERR),
        dlc=it.dlc,
        data=it.data,
        is_fd=bool(f & rf.F_FD),
        bitrate_switch=bool(f & rf.F_BRS),
        error_state_indicator=bool(f & rf.F_ESI),
        is_rx=not f & rf.F_TX_ECHO,
        check=False,
    )


def item_wall_ns(rec: Recording, it: rf.CanItem | rf.SerialItem) -> int:
    """An item's receive time (wall clock, ns): its tick's start, or the recording's, plus ``us``."""
    if it.phase == 0 or not rec.tick_log_ns:
        return rec.created_ns + it.us * 1000
    k = min(max(it.tick, 0), len(rec.tick_log_ns) - 1)
    return rec.tick_log_ns[k] + it.us * 1000


@dataclass(slots=True)
class Mismatch:
    """Where a replay differed from its recording: the segment, the channel, what each said."""

    seg: int
    channel: str
    expected: str
    actual: str

    @property
    def tick(self) -> int:
        return rf.seg_phase(self.seg)[1]
