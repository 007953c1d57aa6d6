"""The buses and ports of a recorded run: wrappers that hand every call's result to the recorder
(runtime/record/recorder.py), then return it unchanged.

Each call costs the loop one tuple appended (runtime/record/items.py); an exception the library
raised is recorded and raised on, so that a replay raises it again at the same call. So does each
value of the drivers' own clock (``monotonic()``, the deadlines of their blocking phases): a replay
gives them back in order (``/clock/drivers``), so a deadline that ran out in the recording runs out
at the same call in the replay.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import can
from wmr.drivers.transport import REAL_DEVICES, SerialLike, TransportFactory
from wmr.runtime.record.format import error_spec, jsonable
from wmr.runtime.record.items import CAN_RX, CAN_TX, DCLOCK, ERR, EVENT, SER_IDLE, SER_RX, SER_TX, ItemSink

_mono = time.monotonic_ns
_T = TypeVar("_T")


class RecordingCanBus(can.BusABC):
    """A python-can bus that records what passes (recv, send), then hands it on unchanged."""

    def __init__(self, inner: can.BusABC, rec: ItemSink, sid: int) -> None:
        self._inner: can.BusABC | None = None
        super().__init__(channel="recording")
        self._inner = inner
        self._rec = rec
        self._sid = sid
        self.channel_info = f"recording {inner.channel_info}"

    @property
    def inner(self) -> can.BusABC:
        assert self._inner is not None
        return self._inner

    @property
    def _is_filtered(self) -> bool:
        return bool(getattr(self._inner, "_is_filtered", False))

    @property
    def state(self) -> can.BusState:
        return self.inner.state

    @state.setter
    def state(self, new_state: can.BusState) -> None:
        self.inner.state = new_state

    def recv(self, timeout: float | None = None) -> can.Message | None:
        rec = self._rec
        try:
            msg = self.inner.recv(timeout)
        except can.CanError as exc:
            rec.put((ERR, self._sid, rec.seg, _mono(), exc, "recv", None))
            raise
        rec.put((CAN_RX, self._sid, rec.seg, _mono(), msg, timeout))
        return msg

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        rec = self._rec
        try:
            self.inner.send(msg, timeout)
        except can.CanError as exc:
            rec.put((ERR, self._sid, rec.seg, _mono(), exc, "send", msg))
            raise
        rec.put((CAN_TX, self._sid, rec.seg, _mono(), msg, timeout))

    def _apply_filters(self, filters: Any) -> None:
        if self._inner is not None:
            self._inner.set_filters(filters)
            self._rec.put((EVENT, self._sid, self._rec.seg, _mono(), "set_filters", jsonable(filters)))

    def shutdown(self) -> None:
        try:
            if self._inner is not None:
                self._inner.shutdown()
        finally:
            self._rec.put((EVENT, self._sid, self._rec.seg, _mono(), "close", None))
            super().shutdown()


class RecordingSerial:
    """A serial port that records what passes (read, write, in_waiting errors and zeros), then hands it on.

    An ``in_waiting`` of 0 that no ``read()`` follows is recorded (SER_IDLE, at the next ``in_waiting``
    in the same segment): a driver that reads only when something is waiting (WitMotion) leaves no
    other trace of a poll that found nothing, and a segment of many polls (the start-up) would
    replay its reads at its first polls instead of at the polls that took them."""

    def __init__(self, inner: SerialLike, rec: ItemSink, sid: int) -> None:
        self._inner = inner
        self._rec = rec
        self._sid = sid
        # The last in_waiting's 0 (its segment and time) until a read follows; -1: none. Two ints, not
        # a tuple: an idle poll of a tick (the usual one) allocates nothing the GC tracks.
        self._idle_seg = -1
        self._idle_ns = 0

    @property
    def in_waiting(self) -> int:
        rec = self._rec
        if self._idle_seg >= 0:  # the last poll found nothing and did not read
            if self._idle_seg == rec.seg:  # (in an earlier segment it was its last call there: implied)
                rec.put((SER_IDLE, self._sid, self._idle_seg, self._idle_ns))
            self._idle_seg = -1
        try:
            n = self._inner.in_waiting
        except OSError as exc:
            rec.put((ERR, self._sid, rec.seg, _mono(), exc, "in_waiting", None))
            raise
        if not n:
            self._idle_seg = rec.seg
            self._idle_ns = _mono()
        return n

    def read(self, size: int = 1) -> bytes:
        rec = self._rec
        self._idle_seg = -1  # a read after the in_waiting: the read tells what the poll found
        try:
            data = self._inner.read(size)
        except OSError as exc:
            rec.put((ERR, self._sid, rec.seg, _mono(), exc, "read", None))
            raise
        rec.put((SER_RX, self._sid, rec.seg, _mono(), data, size))
        return data

    def write(self, data: bytes) -> int | None:
        rec = self._rec
        try:
            n = self._inner.write(data)
        except OSError as exc:
            rec.put((ERR, self._sid, rec.seg, _mono(), exc, "write", bytes(data)))
            raise
        rec.put((SER_TX, self._sid, rec.seg, _mono(), bytes(data), None))
        return n

    def flush(self) -> None:
        self._inner.flush()

    def reset_input_buffer(self) -> None:
        self._inner.reset_input_buffer()
        self._rec.put((EVENT, self._sid, self._rec.seg, _mono(), "reset_input_buffer", None))

    def close(self) -> None:
        try:
            self._inner.close()
        finally:
            self._rec.put((EVENT, self._sid, self._rec.seg, _mono(), "close", None))

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


class RecordingTransportFactory(TransportFactory):
    """Opens through ``inner`` (the real devices by default) and wraps what it opened; its clock is
    ``inner``'s, every value recorded (its sleeps are ``inner``'s, not recorded: the values that
    follow them are)."""

    def __init__(self, rec: ItemSink, inner: TransportFactory | None = None) -> None:
        self._rec = rec
        self._inner = inner if inner is not None else REAL_DEVICES

    def open_can_bus(self, interface: str, channel: str, *, owner: str = "", **kwargs: Any) -> can.BusABC:
        params = {"interface": interface, "channel": channel, **jsonable(kwargs)}
        sid = self._rec.new_stream("can", owner or f"{interface}-{channel}", params)
        bus = self._opened(
            sid, params, lambda: self._inner.open_can_bus(interface, channel, owner=owner, **kwargs)
        )
        return RecordingCanBus(bus, self._rec, sid)

    def open_serial(self, port: str, baudrate: int, *, owner: str = "", **kwargs: Any) -> SerialLike:
        params = {"port": port, "baudrate": baudrate, **jsonable(kwargs)}
        sid = self._rec.new_stream("serial", owner or Path(port).name, params)
        ser = self._opened(
            sid, params, lambda: self._inner.open_serial(port, baudrate, owner=owner, **kwargs)
        )
        return RecordingSerial(ser, self._rec, sid)

    def monotonic(self) -> float:
        t = self._inner.monotonic()
        rec = self._rec
        rec.put((DCLOCK, 0, rec.seg, _mono(), t))
        return t

    def sleep(self, seconds: float) -> None:
        self._inner.sleep(seconds)

    def _opened(self, sid: int, params: dict[str, Any], open_it: Callable[[], _T]) -> _T:
        """``open_it()``, its success (with ``params``) or its failure recorded on stream ``sid``."""
        rec = self._rec
        try:
            opened = open_it()
        except BaseException as exc:
            rec.put((EVENT, sid, rec.seg, _mono(), "open_failed", error_spec(exc)))
            raise
        rec.put((EVENT, sid, rec.seg, _mono(), "open", params))
        return opened
