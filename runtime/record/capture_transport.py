"""The inputs of a capture replay (runtime/record/capture.py) and the buses and ports that serve them.

A ``Capture`` holds the frames of a candump log and the bytes of the serial captures, each with when
it arrives; a ``VirtualTime`` is the replay's clock. ``CaptureCanBus`` and ``CaptureSerial`` return an
input once the clock has passed its time (a blocking ``recv(timeout)`` moves the clock on to the next
frame, or by the timeout); ``CaptureTransportFactory`` opens them for the drivers, and is the drivers'
own clock too (their blocking phases' deadlines and sleeps run on the virtual clock).

On a virtual clock only waiting moves time: a blocking phase that reads the clock again and again
without receiving, reading or sleeping would never see its deadline pass. The drivers' clock counts
such reads and, past ``STALL_READS`` of them with nothing moved, raises ``DriverClockStalled`` (a
DriverTimeout), so a replay ends in bounded time and says why instead of spinning.
"""

from __future__ import annotations

import bisect
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

import can
from wmr.drivers.candump import LoggedFrame
from wmr.drivers.errors import DriverTimeout
from wmr.drivers.lifecycle import DeviceDriver
from wmr.drivers.transport import SerialLike, TransportFactory
from wmr.runtime.config.runtime_config import RuntimeConfig

# ---------------------------------------------------------------------------------------- inputs


@dataclass(slots=True)
class SerialCapture:
    """Bytes and when each arrives: raw by byte rate, or timestamped chunks."""

    data: bytes
    start_ns: int = 0
    ns_per_byte: float = 0.0  # raw: byte i at start_ns + i * ns_per_byte
    chunks: list[tuple[int, int]] = field(default_factory=list)  # timestamped: (arrival ns, end offset)

    def available(self, now_ns: int) -> int:
        """How many bytes have arrived by now_ns."""
        if self.chunks:
            n = 0
            for t, end in self.chunks:
                if t > now_ns:
                    break
                n = end
            return n
        if now_ns < self.start_ns or not self.data:
            return 0
        # A millionth of a byte period of slack: byte i is due at a time rounded to whole ns.
        return min(len(self.data), math.floor((now_ns - self.start_ns) / self.ns_per_byte + 1e-6) + 1)

    @property
    def timestamped(self) -> bool:
        return self.ns_per_byte == 0.0

    def first_ns(self) -> int | None:
        """When the first byte arrives (None: a timestamped capture with no bytes at all)."""
        if self.timestamped:
            return self.chunks[0][0] if self.chunks else None
        return self.start_ns

    def last_ns(self) -> int | None:
        """When the last byte has arrived (rounded up to a whole ns), None as for first_ns."""
        if self.timestamped:
            return self.chunks[-1][0] if self.chunks else None
        return self.start_ns + math.ceil(max(0, len(self.data) - 1) * self.ns_per_byte)


@dataclass(slots=True)
class Capture:
    directory: Path
    config_path: Path
    frames: list[LoggedFrame]
    frame_ns: list[int]
    serial: dict[str, SerialCapture]
    start_ns: int
    end_ns: int


# ---------------------------------------------------------------------------------------- transports


class VirtualTime:
    """The capture's clock (ns since the epoch of its timestamps), shared by the loop and the devices."""

    def __init__(self, start_ns: int) -> None:
        self.now_ns = start_ns
        self.ended = False  # the replay reached the end of the capture: blocking waits fail at once

    def __call__(self) -> int:
        return self.now_ns

    def sleep_until(self, deadline_ns: int) -> None:
        if deadline_ns > self.now_ns:
            self.now_ns = deadline_ns


def _matches(filters: list[dict[str, Any]] | None, f: LoggedFrame) -> bool:
    if not filters:
        return True
    for flt in filters:
        mask = int(flt.get("can_mask", 0))
        if (f.arbitration_id & mask) == (int(flt.get("can_id", 0)) & mask):
            ext = flt.get("extended")
            if ext is None or bool(ext) == f.is_extended:
                return True
    return False


class CaptureCanBus(can.BusABC):
    """The capture's frames, each once the clock has passed its time; sends go nowhere."""

    def __init__(self, cap: Capture, clock: VirtualTime, filters: list[dict[str, Any]] | None) -> None:
        self._filters_: list[dict[str, Any]] | None = None
        super().__init__(channel="capture")
        self._cap = cap
        self._t = clock
        self._pos = bisect.bisect_left(cap.frame_ns, clock.now_ns)  # frames before the open: not received
        self._filters_ = filters
        self._is_filtered = True  # filters apply here, like the kernel's on SocketCAN
        self.sent = 0
        self.received = 0

    def _apply_filters(self, filters: Any) -> None:
        self._filters_ = filters

    def recv(self, timeout: float | None = None) -> can.Message | None:
        cap, t = self._cap, self._t
        while self._pos < len(cap.frames):
            ns = cap.frame_ns[self._pos]
            if ns > t.now_ns:
                wait = math.inf if timeout is None else timeout * 1e9
                if timeout and ns <= t.now_ns + wait:
                    t.now_ns = ns  # a blocking recv waits for it
                else:
                    if timeout:
                        t.now_ns += math.ceil(wait)  # (at least 1 ns: a deadline loop on it ends)
                    return None
            f = cap.frames[self._pos]
            self._pos += 1
            if not _matches(self._filters_, f):
                continue
            self.received += 1
            # python-can's Message by keyword (alike in shape to other keyword calls, not shared logic).
            return can.Message(
                timestamp=f.t_s,
                arbitration_id=f.arbitration_id,
                is_extended_id=f.is_extended,
                is_remote_frame=f.is_remote,
                is_error_frame=f.is_error,
                is_fd=f.is_fd,
                data=f.data,
                dlc=len(f.data),
                check=False,
            )
        if timeout and t.ended:
            # Nothing more will come: the shutdown's waits fail now instead of spinning on the drivers'
            # own (real-time) deadlines.
            raise can.CanOperationError("end of the capture")
        if timeout:
            t.now_ns += math.ceil(timeout * 1e9)
        return None

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent += 1


class CaptureSerial:
    """The captured bytes of one port, each once the clock has passed its time; writes go nowhere.

    Before the loop starts (the drivers' open handshakes poll the port), a read that finds nothing
    moves the clock on by ``wait_ns``: the time such a poll would have waited."""

    def __init__(self, capture: SerialCapture, clock: VirtualTime, started: Callable[[], bool]) -> None:
        self._c = capture
        self._t = clock
        self._pos = capture.available(clock.now_ns)  # bytes before the open: nobody read them
        self._started = started
        self.wait_ns = 2_000_000
        self.written = 0

    @property
    def in_waiting(self) -> int:
        return max(0, self._c.available(self._t.now_ns) - self._pos)

    def read(self, size: int = 1) -> bytes:
        n = min(size, self.in_waiting)
        if n <= 0:
            if not self._started():
                self._t.now_ns += self.wait_ns
            return b""
        out = self._c.data[self._pos : self._pos + n]
        self._pos += n
        return out

    def write(self, data: bytes) -> int | None:
        self.written += len(data)
        return len(data)

    def flush(self) -> None:
        return None

    def reset_input_buffer(self) -> None:
        self._pos = max(self._pos, self._c.available(self._t.now_ns))

    def close(self) -> None:
        return None


#: Reads of the drivers' clock in a row with nothing moved (the clock, a frame, a serial byte): a wait
#: loop reads it a few times per step, so this many is a busy wait (well under a second of it).
STALL_READS = 100_000


class DriverClockStalled(DriverTimeout):
    """A driver kept reading the capture's clock while nothing moved it (a wait that neither receives
    nor sleeps): on a real clock its deadline would pass, on the capture's it never would."""


def _waiter() -> str:
    """Which driver's wait reads the clock, from the calling frames: "cia402's deactivate (_drive_to)"."""
    name, outer, inner = "", "", ""
    f: FrameType | None = sys._getframe(2)
    while f is not None:
        me = f.f_locals.get("self")
        if isinstance(me, DeviceDriver) and (not name or me.name == name):
            name, outer = me.name, f.f_code.co_name
            inner = inner or outer
        f = f.f_back
    if not name:
        return "a driver's wait"
    return f"{name}'s {outer}" + (f" ({inner})" if inner != outer else "")


class CaptureTransportFactory(TransportFactory):
    """The capture's buses and ports; the drivers' own clock is the capture's (``clock``, in s from
    when the factory was made) and their sleeps move it on, so their deadlines are deterministic."""

    def __init__(
        self, cap: Capture, cfg: RuntimeConfig, clock: VirtualTime, started: Callable[[], bool]
    ) -> None:
        self.cap = cap
        self.clock = clock
        self._origin_ns = clock.now_ns  # the drivers' clock near 0 s: floats exact to well under 1 ns
        self.started = started
        self.ports = {
            str(getattr(d.settings, "port", "")): kind
            for kind, d in cfg.drivers.items()
            if hasattr(d.settings, "port")
        }
        self.buses: list[CaptureCanBus] = []
        self.serials: dict[str, CaptureSerial] = {}
        self.stalls: list[str] = []  # each DriverClockStalled raised, in order
        self._seen: tuple[int, int, int] = (-1, 0, 0)
        self._still = 0

    def monotonic(self) -> float:
        moved = (
            self.clock.now_ns,
            sum(b._pos for b in self.buses),
            sum(s._pos for s in self.serials.values()),
        )
        if moved != self._seen:
            self._seen, self._still = moved, 0
        else:
            self._still += 1
            if self._still >= STALL_READS:
                self._still = 0
                t = (self.clock.now_ns - self._origin_ns) / 1e9
                when = (
                    "after the end of the capture"
                    if self.clock.ended
                    else ("in the run" if self.started() else "in the start-up")
                )
                why = (
                    f"{_waiter()} stalled {when}: the drivers' clock stood still at {t:.6f} s for "
                    f"{STALL_READS} reads with nothing received, read or slept (on a capture only waiting "
                    "moves it)"
                )
                self.stalls.append(why)
                raise DriverClockStalled(why)
        return (self.clock.now_ns - self._origin_ns) / 1e9

    def sleep(self, seconds: float) -> None:
        if seconds > 0.0:
            self.clock.now_ns += math.ceil(seconds * 1e9)

    def open_can_bus(self, interface: str, channel: str, *, owner: str = "", **kwargs: Any) -> can.BusABC:
        bus = CaptureCanBus(self.cap, self.clock, kwargs.get("can_filters"))
        self.buses.append(bus)
        return bus

    def open_serial(self, port: str, baudrate: int, *, owner: str = "", **kwargs: Any) -> SerialLike:
        kind = self.ports.get(port, "")
        sc = self.cap.serial.get(kind)
        if sc is None:
            raise OSError(f"the capture has no serial data for drivers.{kind or '?'} (port {port})")
        ser = CaptureSerial(sc, self.clock, self.started)
        self.serials[kind] = ser
        return ser
