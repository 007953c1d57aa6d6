"""What the loop side of the recorder hands to its writer thread: tuples, tag first.

The loop only appends a tuple (ints and the objects as they came: no encoding, no I/O, no lock); the
writer thread (runtime/record/writer.py) encodes them. Every tuple starts ``(tag, sid, seg, mono_ns)``:
the stream (0 when none), the segment it happened in (runtime/record/format.py ``seg_*``) and the
monotonic clock; then, by tag:

- CAN_RX ``msg or None, timeout``; CAN_TX ``msg, timeout``; SER_RX ``data, size``; SER_TX ``data, None``;
  SER_IDLE nothing more: a serial ``in_waiting`` that returned 0 (a poll that found nothing)
- ERR ``exception, where ("recv", "send", "read", "write", "in_waiting"), the frame or bytes sent``
- EVENT ``name ("open", "open_failed", "close", "set_filters", "reset_input_buffer"), params or error``
- TICK ``tick, clock_ns, slept_until_ns, now_s, overrun_streak, missed_ticks``; END ``tick, tau_r, tau_l, state``
- CMD ``[(name, args, source)], estop``; CLOCK ``values_ns``; CONFIG ``body``
- DCLOCK ``value``: one value the drivers' clock returned (``TransportFactory.monotonic()``, s)
- GAP ``first_seg, last_seg, dropped``
"""

from __future__ import annotations

import dataclasses
from collections import deque
from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    from wmr.runtime.config.runtime_config import RuntimeConfig

CAN_RX, CAN_TX, SER_RX, SER_TX, ERR, EVENT, TICK, END, CMD, CLOCK, GAP, CONFIG, SER_IDLE, DCLOCK = range(14)
#: A driver call at the interface (fake drivers; runtime/record/driver_calls.py):
#: ``kind, code, ordinal, value or arguments, exception or None``.
DCALL = 14


@dataclasses.dataclass(slots=True)
class StreamInfo:
    """One opened bus or port, as the recorder named it (docs/replay.md: streams)."""

    sid: int
    kind: str  # "can" | "serial"
    key: str
    owner: str
    params: dict[str, Any]


class ItemSink(Protocol):
    """The recorder as the transport wrappers see it (runtime/record/record_transport.py)."""

    seg: int

    def put(self, item: tuple[Any, ...]) -> None: ...

    def new_stream(self, kind: str, owner: str, params: dict[str, Any]) -> int: ...


class WriterSource(Protocol):
    """The recorder as its writer thread sees it (runtime/record/writer.py): what it reads, no more."""

    q: deque[tuple[Any, ...]]
    streams: list[StreamInfo]
    cfg: RuntimeConfig
    version: str
    config_text: str
    end: dict[str, Any]
    dropped: int
    gaps: int

    @property
    def in_startup(self) -> bool: ...
