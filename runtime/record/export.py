"""A recording's CAN traffic as a ``candump -L`` log (``wmr export-can``), for can-utils' ``canplayer``.

Each frame on the wire is written once, at the bus's timestamp of the frame (the kernel's on
SocketCAN, as candump writes it; the receive time where the bus gave none), in microseconds, with
the recorded interface name (``--channel`` to rename: ``canplayer`` maps names with ``vcan0=can0``).

The rule, per channel (streams whose ``channel`` is the same interface) and per frame content (id,
payload, flags):

- Two drivers on one bus (the drives and the sensor board on one channel) each receive the frames
  the other's filters let through, and on a bus without kernel filters (python-can ``virtual``, an
  emulated robot) every frame. A stream's copies and another stream's copies of one frame carry the
  same bus timestamp, recorded to within a microsecond or two (the receive time and the frame's age
  are each rounded to 1 us): copies within ``RX_MATCH_US`` of each other, at most one per stream,
  are one frame.
- A frame a stream sent (its ``tx`` record) is received by the other streams on the channel: it is
  that frame, not another one. Each tx record is paired, in order, with the nearest such received
  frame within ``TX_MATCH_US`` of it (the send is recorded on the loop's clock, the copy carries the
  bus's: they differ by tens of microseconds, a drift between the two clocks is followed).
- Without ``--tx`` the log holds every frame a driver received; with ``--tx`` also the frames the
  runtime sent that no driver received (a real bus's own frames, which ``candump`` sees too): a sent
  frame is written once, at its received copy's timestamp where it has one.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import TextIO

from wmr.drivers.candump import LoggedFrame, format_line
from wmr.runtime.record import format as rf
from wmr.runtime.record.recording import Recording, Stream, bus_time_s, item_wall_ns

#: Copies of one frame in two streams: their recorded bus times differ by rounding only (<= 2 us).
RX_MATCH_US = 20
#: A sent frame and its received copy: the loop's clock at the send vs the bus's timestamp.
TX_MATCH_US = 2000

_Key = tuple[int, bytes, int]  # id, data, flags (without F_TX_ECHO: an echo is the frame itself)


@dataclass(slots=True)
class _Frame:
    us: int
    item: rf.CanItem
    streams: set[str] = field(default_factory=set)
    sent: bool = False  # a tx record of a stream is paired with it


def _channel_of(s: Stream) -> str:
    return str(s.params.get("channel", s.key))


def _key(it: rf.CanItem) -> _Key:
    return it.id, it.data, it.flags & ~rf.F_TX_ECHO


def _rx(rec: Recording, s: Stream) -> list[tuple[int, rf.CanItem]]:
    """(bus time in us, item) of every frame the stream received: the bus's time where known."""
    out: list[tuple[int, rf.CanItem]] = []
    for _, it in s.rx_times:
        wall = item_wall_ns(rec, it)
        bus = bus_time_s(it, wall)
        out.append((round(bus * 1e6) if bus else wall // 1000, it))
    return out


def _tx(rec: Recording, s: Stream) -> list[tuple[int, rf.CanItem]]:
    """(time of the send in us, item) of every frame the stream sent."""
    return [
        (item_wall_ns(rec, e) // 1000, e)
        for items in s.tx.values()
        for e in items
        if isinstance(e, rf.CanItem) and e.kind == rf.KIND_FRAME
    ]


def _received_frames(rec: Recording, members: list[Stream]) -> dict[_Key, list[_Frame]]:
    """Every frame the streams received, once: a stream's copy joins the earliest frame of the same
    content within RX_MATCH_US that has no copy of that stream yet. Per key, sorted by time."""
    copies = sorted(
        ((us, s.key, it) for s in members for us, it in _rx(rec, s)),
        key=lambda c: c[0],
    )
    frames: dict[_Key, list[_Frame]] = {}
    for us, stream, it in copies:
        same = frames.setdefault(_key(it), [])
        joined = None
        for f in reversed(same):  # the open frames are the last few; the earliest of them wins
            if us - f.us > RX_MATCH_US:
                break
            if stream not in f.streams:
                joined = f
        if joined is None:
            same.append(_Frame(us, it, {stream}))
        else:
            joined.streams.add(stream)
    return frames


def _pair_sent(received: list[_Frame], sent: list[tuple[int, rf.CanItem]]) -> list[tuple[int, rf.CanItem]]:
    """Mark the received frames the sends are (in order, nearest within TX_MATCH_US, following the
    clocks' offset); return the sends no stream received."""
    alone: list[tuple[int, rf.CanItem]] = []
    offset = 0.0  # bus time - send time, as the pairs so far say
    j = 0
    for t, it in sorted(sent, key=lambda x: x[0]):
        target = t + offset
        while j < len(received) and received[j].us < target - TX_MATCH_US:
            j += 1
        best = None
        k = j
        while k < len(received) and received[k].us <= target + TX_MATCH_US:
            if not received[k].sent and (
                best is None or abs(received[k].us - target) < abs(received[best].us - target)
            ):
                best = k
            k += 1
        if best is None:
            alone.append((t, it))
            continue
        received[best].sent = True
        offset += 0.1 * ((received[best].us - t) - offset)
        j = best + 1
    return alone


def _channel_frames(rec: Recording, members: list[Stream], tx: bool) -> Iterable[tuple[int, rf.CanItem]]:
    received = _received_frames(rec, members)
    for f in (f for same in received.values() for f in same):
        yield f.us, f.item
    if not tx:
        return
    sent: dict[_Key, list[tuple[int, rf.CanItem]]] = {}
    for s in members:
        for t, it in _tx(rec, s):
            sent.setdefault(_key(it), []).append((t, it))
    for key, sends in sent.items():
        yield from _pair_sent(received.get(key, []), sends)


def export_can(
    rec: Recording,
    out: TextIO,
    *,
    streams: list[str] | None = None,
    tx: bool = False,
    channel: str | None = None,
) -> tuple[int, list[str]]:
    """Write the log; returns (frames written, streams used). ValueError for an unknown stream, or a
    recording at the driver interface (fake drivers: no bus traffic)."""
    if rec.driver_calls:
        raise ValueError(
            f"{rec.path} is a recording at the driver interface (fake drivers): it holds no bus traffic "
            "(the emulated robot's has: wmr run --config configs/sim-emulated.yaml --record FILE)"
        )
    can_streams = {k: s for k, s in rec.streams.items() if s.kind == "can"}
    if streams:
        unknown = [k for k in streams if k not in can_streams]
        if unknown:
            have = ", ".join(sorted(can_streams)) or "none"
            raise ValueError(f"no CAN stream {', '.join(unknown)} in {rec.path} (it has: {have})")
        can_streams = {k: can_streams[k] for k in streams}
    groups: dict[str, list[Stream]] = {}
    for s in can_streams.values():
        groups.setdefault(_channel_of(s), []).append(s)
    lines: list[tuple[int, str]] = []
    for chan, members in groups.items():
        name = channel or chan
        for us, it in _channel_frames(rec, members, tx):
            frame = LoggedFrame(
                us / 1e6,
                name,
                it.id,
                it.data,
                is_extended=bool(it.flags & rf.F_EXT),
                is_remote=bool(it.flags & rf.F_RTR),
                is_error=bool(it.flags & rf.F_ERR),
                is_fd=bool(it.flags & rf.F_FD),
            )
            lines.append((us, format_line(frame)))
    lines.sort(key=lambda x: x[0])
    for _, line in lines:
        out.write(line + "\n")
    return len(lines), sorted(can_streams)
