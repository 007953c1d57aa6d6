"""The buses and ports of a replay: each one a driver opens serves its recorded stream.

``recv()`` / ``read()`` return, in order, what the recorded call returned in the same segment (the
start-up, tick k, after tick k): frames, nothing, exceptions; and nothing once the segment's recorded
inputs are used up. ``send()`` / ``write()`` go nowhere: they are kept for the comparison
(runtime/record/compare.py); a recorded send error is raised again at the same send.

The drivers' own clock (``monotonic()``) returns the recorded values likewise, in order per segment,
and ``sleep()`` returns at once: a deadline that ran out in the recording runs out at the same call.
Past the recorded values (a replay that diverged, or a file without ``/clock/drivers``) it reads the
real clock, continuing from the last value it gave, and ``sleep()`` sleeps (as the drivers' own
deadlines on the real clock need).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import can
from wmr.drivers.transport import SerialLike, TransportFactory
from wmr.runtime.record import format as rf
from wmr.runtime.record.recording import NOTHING_WAITING, ErrorItem, Mismatch, Recording, Stream, make_error


class Segments:
    """The replay's position: the segment (start-up, tick k, after tick k) the loop is in."""

    __slots__ = ("ended", "seg")

    def __init__(self) -> None:
        self.seg = rf.SEG_STARTUP
        self.ended = False  # past a recording that has no shutdown (cut short): blocking waits fail


class StreamCursor:
    """Position of a replay transport in its recorded stream, per direction."""

    def __init__(self, stream: Stream, where: Segments, rec: Recording, mism: list[Mismatch]) -> None:
        self.s = stream
        self.where = where
        self.rec = rec
        self.mism = mism
        self.rx_seg = -1
        self.rx_items: list[Any] = []
        self.rx_pos = 0
        self.consumed: dict[int, int] = {}
        self.sent: dict[int, list[Any]] = {}
        self.sent_log: list[tuple[int, Any]] = []  # (segment, what was sent): fast path
        self.tx_errors = any(isinstance(e, ErrorItem) for items in stream.tx.values() for e in items)

    def _rx_switch(self, seg: int) -> None:
        if self.rx_seg >= 0:
            self.consumed[self.rx_seg] = self.rx_pos
        self.rx_seg = seg
        self.rx_items = self.s.rx.get(seg, [])
        self.rx_pos = self.consumed.get(seg, 0)

    def next_rx(self) -> Any:
        seg = self.where.seg
        if seg != self.rx_seg:
            self._rx_switch(seg)
        pos = self.rx_pos
        if pos < len(self.rx_items):
            self.rx_pos = pos + 1
            return self.rx_items[pos]
        return None

    def peek_rx(self) -> Any:
        seg = self.where.seg
        if seg != self.rx_seg:
            self._rx_switch(seg)
        if self.rx_pos < len(self.rx_items):
            return self.rx_items[self.rx_pos]
        return None

    def sent_item(self, item: Any) -> Any:
        """Record what the driver sent; returns the recorded item at that position (or None).

        Only used when the stream has recorded send errors (to raise them at the same send)."""
        seg = self.where.seg
        self.sent_log.append((seg, item))
        lst = self.sent.get(seg)
        if lst is None:
            lst = self.sent[seg] = []
        lst.append(item)
        rec_items = self.s.tx.get(seg)
        i = len(lst) - 1
        if rec_items is not None and i < len(rec_items):
            return rec_items[i]
        return None

    def finish(self) -> None:
        if self.rx_seg >= 0:
            self.consumed[self.rx_seg] = self.rx_pos
        sent: dict[int, list[Any]] = {}
        for seg, item in self.sent_log:
            lst = sent.get(seg)
            if lst is None:
                lst = sent[seg] = []
            lst.append(item)
        self.sent = sent


class ReplayCanBus(can.BusABC):
    def __init__(self, cursor: StreamCursor) -> None:
        super().__init__(channel="replay")
        self._c = cursor
        self.channel_info = f"replay of {cursor.s.key}"

    def recv(self, timeout: float | None = None) -> can.Message | None:
        c = self._c  # the cursor's next_rx, inlined: this is the replay's hottest call
        seg = c.where.seg
        if seg != c.rx_seg:
            c._rx_switch(seg)
        pos = c.rx_pos
        items = c.rx_items
        if pos >= len(items):
            if timeout != 0.0 and c.where.ended:
                # Nothing more will come: fail the shutdown's waits instead of spinning on the drivers'
                # own (real-time) deadlines.
                raise can.CanOperationError("end of the recording (it has no shutdown)")
            return None
        c.rx_pos = pos + 1
        item = items[pos]
        if item is None or type(item) is can.Message:
            return item
        if isinstance(item, ErrorItem):
            raise item.make()
        raise TypeError(f"unexpected recorded item {item!r}")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        c = self._c
        if not c.tx_errors:
            c.sent_log.append((c.where.seg, msg))
            return
        recorded = c.sent_item(msg)
        if isinstance(recorded, ErrorItem):
            raise recorded.make()

    def _apply_filters(self, filters: Any) -> None:
        return None

    def shutdown(self) -> None:
        super().shutdown()


class ReplaySerial:
    """A port serving its recorded reads: ``read()`` returns the next recorded chunk (split if the
    driver asks for less), ``in_waiting`` its size; a recorded exception is raised again. A recorded
    ``in_waiting`` of 0 (NOTHING_WAITING: a poll that found nothing and did not read) is served as
    such by the ``in_waiting`` (or a ``read()``, as nothing) at its place, so that a segment of many
    polls (the start-up) hands each recorded read to the poll that took it."""

    def __init__(self, cursor: StreamCursor) -> None:
        self._c = cursor
        self._off = 0  # bytes of the current chunk already returned (a read smaller than the chunk)
        self._off_seg = -1
        self.is_open = True

    def _peek(self) -> Any:
        seg = self._c.where.seg
        if seg != self._off_seg:  # a new tick: what was left of a chunk belonged to the last one
            self._off_seg, self._off = seg, 0
        return self._c.peek_rx()

    @property
    def in_waiting(self) -> int:
        item = self._peek()
        if item is NOTHING_WAITING:
            self._c.next_rx()
            return 0
        if isinstance(item, ErrorItem):
            if item.where == "in_waiting":
                self._c.next_rx()
                raise item.make()
            return 0
        return len(item) - self._off if item is not None else 0

    def read(self, size: int = 1) -> bytes:
        item = self._peek()
        if isinstance(item, ErrorItem):
            if item.where == "read":
                self._c.next_rx()
                raise item.make()
            return b""
        if item is None:
            return b""
        if item is NOTHING_WAITING:
            self._c.next_rx()
            return b""
        off = self._off
        if size < len(item) - off:
            self._off = off + size
            return bytes(item[off : off + size])
        self._off = 0
        self._c.next_rx()
        return bytes(item[off:])

    def write(self, data: bytes) -> int | None:
        c = self._c
        if not c.tx_errors:
            c.sent_log.append((c.where.seg, bytes(data)))
            return len(data)
        recorded = c.sent_item(bytes(data))
        if isinstance(recorded, ErrorItem):
            raise recorded.make()
        return len(data)

    def flush(self) -> None:
        return None

    def reset_input_buffer(self) -> None:
        return None

    def close(self) -> None:
        self.is_open = False


class ReplayTransportFactory(TransportFactory):
    """Each open returns the recorded stream of the same driver, in the same order of opens."""

    def __init__(self, rec: Recording, where: Segments, mism: list[Mismatch]) -> None:
        self.rec = rec
        self.where = where
        self.mism = mism
        self.cursors: list[StreamCursor] = []
        self._counts: dict[str, int] = {}
        self._clock_seg = -1
        self._clock_values: list[float] = []
        self._clock_pos: dict[int, int] = {}
        self._clock_offset = 0.0  # past the recorded values: real clock + offset (the last given value)
        self.clock_fallbacks = 0  # driver-clock reads past the recorded values (real clock)
        self._real_clock = not rec.driver_clock  # the last read was the real clock: sleeps are real

    def monotonic(self) -> float:
        seg = self.where.seg
        if seg != self._clock_seg:
            self._clock_seg = seg
            self._clock_values = self.rec.driver_clock.get(seg, [])
        pos = self._clock_pos.get(seg, 0)
        values = self._clock_values
        if pos < len(values):
            self._clock_pos[seg] = pos + 1
            v = values[pos]
            self._clock_offset = v - time.monotonic()
            self._real_clock = False
            return v
        self.clock_fallbacks += 1
        self._real_clock = True
        return time.monotonic() + self._clock_offset

    def sleep(self, seconds: float) -> None:
        if self._real_clock:
            time.sleep(seconds)

    def _stream(self, kind: str, owner: str, fallback: str) -> StreamCursor:
        owner = owner or fallback
        n = self._counts.get(owner, 0) + 1
        self._counts[owner] = n
        key = owner if n == 1 else f"{owner}-{n}"
        key = "".join(c if c.isalnum() or c in "_-." else "_" for c in key)
        s = self.rec.streams.get(key)
        if s is None or s.kind != kind:
            have = ", ".join(sorted(self.rec.streams)) or "none"
            raise _missing(kind, f"the recording has no {kind} stream {key!r} (it has: {have})")
        if s.open_error is not None:
            raise make_error(s.open_error, kind)
        c = StreamCursor(s, self.where, self.rec, self.mism)
        self.cursors.append(c)
        return c

    def open_can_bus(self, interface: str, channel: str, *, owner: str = "", **kwargs: Any) -> can.BusABC:
        return ReplayCanBus(self._stream("can", owner, f"{interface}-{channel}"))

    def open_serial(self, port: str, baudrate: int, *, owner: str = "", **kwargs: Any) -> SerialLike:
        return ReplaySerial(self._stream("serial", owner, Path(port).name))


def _missing(kind: str, text: str) -> BaseException:
    if kind == "can":
        return can.CanInitializationError(text)
    return OSError(text)
