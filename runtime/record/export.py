"""A recording's CAN traffic as a ``candump -L`` log (``wmr export-can``), for can-utils' ``canplayer``.

Each frame a driver received is written once, at the bus's timestamp of the frame (the kernel's on
SocketCAN, as candump writes it; the receive time where the bus gave none), in microseconds, with
the recorded interface name (``--channel`` to rename: ``canplayer`` maps names with ``vcan0=can0``).
Two drivers on one bus (the drives and the sensor board on one channel) each receive the frames
the other's filters let through, and on a bus without kernel filters (python-can ``virtual``, an
emulated robot) every frame: a frame in both streams (same timestamp, id and payload) is written
once. ``--tx`` adds the frames the runtime sent (on a real bus, ``candump`` sees those too).
"""

from __future__ import annotations

from collections import Counter
from typing import TextIO

from wmr.drivers.candump import LoggedFrame, format_line
from wmr.runtime.record import format as rf
from wmr.runtime.record.recording import Recording, Stream, bus_time_s, item_wall_ns


def _channel_of(s: Stream) -> str:
    return str(s.params.get("channel", s.key))


def _frames(rec: Recording, s: Stream, direction: str) -> list[tuple[int, rf.CanItem]]:
    """(time in us, item) of every frame of one stream and direction: the bus's time where known."""
    out: list[tuple[int, rf.CanItem]] = []
    if direction == "rx":
        for _, it in s.rx_times:
            wall = item_wall_ns(rec, it)
            bus = bus_time_s(it, wall)
            out.append((round(bus * 1e6) if bus else wall // 1000, it))
    else:
        for _, items in s.tx.items():
            for e in items:
                if isinstance(e, rf.CanItem) and e.kind == rf.KIND_FRAME:
                    out.append((item_wall_ns(rec, e) // 1000, e))
    return out


def export_can(
    rec: Recording,
    out: TextIO,
    *,
    streams: list[str] | None = None,
    tx: bool = False,
    channel: str | None = None,
) -> tuple[int, list[str]]:
    """Write the log; returns (frames written, streams used). ValueError for an unknown stream."""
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
        for direction in ("rx", "tx") if tx else ("rx",):
            per_stream = [_frames(rec, s, direction) for s in members]
            # One copy of each frame the streams share: per (time, id, data), the largest count.
            wanted: Counter[tuple[int, int, bytes, int]] = Counter()
            for frames in per_stream:
                c = Counter((us, it.id, it.data, it.flags) for us, it in frames)
                for key, n in c.items():
                    if n > wanted[key]:
                        wanted[key] = n
            merged = sorted((f for frames in per_stream for f in frames), key=lambda f: f[0])
            for us, it in merged:
                key = (us, it.id, it.data, it.flags)
                if wanted[key] <= 0:
                    continue
                wanted[key] -= 1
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
