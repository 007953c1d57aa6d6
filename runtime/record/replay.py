"""``wmr replay``: a recording's inputs through the real decoders and the whole control stack, compared.

Reading (``read_recording``): the MCAP file record by record, with every length checked against the
file and every chunk's CRC; a truncated or corrupted file is a RecordingError that says what is wrong
and at which byte (and how much before it was readable), never a traceback.

Replaying (``Replayer``): the runtime is built from the recorded configuration (or another one, for
``--config``) with the recorded driver settings and no simulated world (the recording is the world),
and run with

- a ReplayTransportFactory: each bus or port a driver opens is the recorded stream of the same
  driver (in the same order); ``recv()`` / ``read()`` return, in order, what the recorded call
  returned in the same phase or tick (frames, nothing, exceptions), and nothing once the tick's
  recorded inputs are used up; ``send()`` / ``write()`` go nowhere and are compared with the
  recorded ones; a recorded send error is raised again;
- a ReplayClock: the loop clock's recorded values before the first tick, then each tick's recorded
  start (set at the end of the previous tick), so ``now_s``, ``dt`` and the missed ticks are the
  recorded ones;
- at the start of each tick, the recorded overrun streak (a replay has no overruns of its own) and
  the operator commands the loop took in that tick.

Each tick's outputs (tau_r, tau_l as IEEE doubles, bit for bit; the safety state) are compared with
the recorded ones; so are the frames and bytes the drivers sent, and how many recorded inputs each
driver consumed in each tick. The first divergence (tick, channel, expected, actual) is reported.
With another configuration the replay is open loop (the recorded sensor data do not answer the new
torques): it reports the first divergence, the largest and RMS torque difference, and the ticks
whose safety state changed.
"""

from __future__ import annotations

import contextlib
import dataclasses
import gc
import io
import json
import math
import struct
import time
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import can
from wmr.drivers.errors import DriverError
from wmr.drivers.transport import SerialLike, TransportFactory, transport_factory
from wmr.runtime.boundedio import InputFileError, read_bytes
from wmr.runtime.config.runtime_config import DriverConfig, RuntimeConfig
from wmr.runtime.loop.clock import sleep_until_ns
from wmr.runtime.loop.commands import Command, CommandBox
from wmr.runtime.record import format as rf

if TYPE_CHECKING:
    from wmr.runtime.loop.runtime import Runtime

# ---------------------------------------------------------------------------------------- reading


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


_MAGIC = b"\x89MCAP0\r\n"
_OP_NAMES = {
    0x01: "Header",
    0x02: "Footer",
    0x03: "Schema",
    0x04: "Channel",
    0x05: "Message",
    0x06: "Chunk",
    0x07: "MessageIndex",
    0x08: "ChunkIndex",
    0x09: "Attachment",
    0x0A: "AttachmentIndex",
    0x0B: "Statistics",
    0x0C: "Metadata",
    0x0D: "MetadataIndex",
    0x0E: "SummaryOffset",
    0x0F: "DataEnd",
}


def _iter_records(data: bytes, start: int, end: int, where: str) -> Iterator[tuple[int, int, bytes]]:
    """(offset, opcode, body) of each record in data[start:end]; RecordingError on a cut record."""
    pos = start
    while pos < end:
        if end - pos < 9:
            raise _Cut(pos, f"{where}: {end - pos} byte(s) at byte {pos}, too few for a record header")
        op = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        if length > end - pos - 9:
            name = _OP_NAMES.get(op, f"unknown record (opcode 0x{op:02X})")
            raise _Cut(
                pos,
                f"{where}: {name} record at byte {pos} is {length} bytes long, but only {end - pos - 9} follow",
            )
        yield pos, op, data[pos + 9 : pos + 9 + length]
        pos += 9 + length


class _Cut(Exception):
    def __init__(self, offset: int, text: str) -> None:
        super().__init__(text)
        self.offset = offset


class _Body:
    """Field reader over one record body (MCAP primitives); IndexError-free: FormatError on overrun."""

    __slots__ = ("b", "p")

    def __init__(self, b: bytes) -> None:
        self.b = b
        self.p = 0

    def _need(self, n: int) -> None:
        if self.p + n > len(self.b):
            raise rf.FormatError(f"record body ends at {len(self.b)} bytes, field needs {self.p + n}")

    def u16(self) -> int:
        self._need(2)
        (v,) = struct.unpack_from("<H", self.b, self.p)
        self.p += 2
        return int(v)

    def u32(self) -> int:
        self._need(4)
        (v,) = struct.unpack_from("<I", self.b, self.p)
        self.p += 4
        return int(v)

    def u64(self) -> int:
        self._need(8)
        (v,) = struct.unpack_from("<Q", self.b, self.p)
        self.p += 8
        return int(v)

    def raw(self, n: int) -> bytes:
        self._need(n)
        v = self.b[self.p : self.p + n]
        self.p += n
        return v

    def text(self) -> str:
        try:
            return self.raw(self.u32()).decode()
        except UnicodeDecodeError as exc:
            raise rf.FormatError(f"a string is not UTF-8 ({exc})") from None

    def bytes32(self) -> bytes:
        return self.raw(self.u32())

    def bytes64(self) -> bytes:
        return self.raw(self.u64())

    def strmap(self) -> dict[str, str]:
        n = self.u32()
        end = self.p + n
        out: dict[str, str] = {}
        while self.p < end:
            k = self.text()
            out[k] = self.text()
        return out


@dataclass(slots=True)
class _RawMessage:
    channel_id: int
    log_time: int
    data: bytes
    offset: int


class _Loader:
    """Collects a recording's messages from the raw MCAP records."""

    def __init__(self, path: str, data: bytes) -> None:
        self.path = path
        self.data = data
        self.schemas: dict[int, tuple[str, str]] = {}
        self.channels: dict[int, tuple[str, str, int, dict[str, str]]] = {}
        self.messages: list[_RawMessage] = []
        self.meta: dict[str, str] = {}
        self.footer = False
        self.data_end = False

    def load(self) -> None:
        data = self.data
        if not data:
            raise RecordingError(f"{self.path}: empty file (0 bytes): the recording never started writing")
        if len(data) < 8 or data[:8] != _MAGIC:
            raise RecordingError(
                f"{self.path}: not an MCAP file (the first 8 bytes are {data[:8].hex() or 'missing'}, "
                f"expected {_MAGIC.hex()})"
            )
        summary_start = 0
        for off, op, body in _iter_records(data, 8, len(data), "file"):
            if op == 0x02:  # Footer
                self.footer = True
                tail = data[off + 9 + len(body) :]
                if tail != _MAGIC:
                    raise _Cut(off + 9 + len(body), "the footer is not followed by the closing MCAP magic")
                self._check_summary(off, body, summary_start)
                return
            if self.data_end:
                continue  # summary section: indexes, statistics (rebuilt from the data here)
            if op == 0x0F:
                self._check_data_crc(off, body)
                summary_start = off + 9 + len(body)
            self._record(off, op, body)
        raise _Cut(len(data), "the file ends without an MCAP footer: the recording was not closed")

    def _check_data_crc(self, off: int, body: bytes) -> None:
        if len(body) < 4:
            raise RecordingError(f"{self.path}: corrupt DataEnd record at byte {off}")
        (crc,) = struct.unpack_from("<I", body, 0)
        if crc and zlib.crc32(self.data[:off]) != crc:
            raise RecordingError(
                f"{self.path}: corrupted: the data section (bytes 0 to {off}) fails its CRC check while every "
                "chunk passes its own: bytes were changed in a record between the chunks (message index, "
                "schema, channel, metadata or attachment)"
            )

    def _check_summary(self, off: int, body: bytes, summary_start: int) -> None:
        if len(body) < 20:
            raise RecordingError(f"{self.path}: corrupt Footer record at byte {off}")
        (crc,) = struct.unpack_from("<I", body, 16)
        start = summary_start if summary_start else off
        if crc and zlib.crc32(self.data[start : off + 9 + 16]) != crc:
            raise RecordingError(
                f"{self.path}: corrupted: the summary section (bytes {start} to {off}) fails its CRC check "
                "(the recorded data before it is intact)"
            )

    def _record(self, off: int, op: int, body: bytes) -> None:
        try:
            if op == 0x03:
                self._schema(body)
            elif op == 0x04:
                self._channel(body)
            elif op == 0x05:
                self._message(body, off)
            elif op == 0x06:
                self._chunk(off, body)
            elif op == 0x0C:
                b = _Body(body)
                name = b.text()
                if name == "wmr":
                    self.meta = b.strmap()
            elif op == 0x0F:
                self.data_end = True
        except rf.FormatError as exc:
            name = _OP_NAMES.get(op, f"opcode 0x{op:02X}")
            raise RecordingError(f"{self.path}: corrupt {name} record at byte {off}: {exc}") from None

    def _schema(self, body: bytes) -> None:
        b = _Body(body)
        sid = b.u16()
        name = b.text()
        encoding = b.text()
        self.schemas[sid] = (name, encoding)

    def _channel(self, body: bytes) -> None:
        b = _Body(body)
        cid = b.u16()
        schema = b.u16()
        topic = b.text()
        enc = b.text()
        meta = b.strmap()
        self.channels[cid] = (topic, enc, schema, meta)

    def _message(self, body: bytes, off: int) -> None:
        b = _Body(body)
        cid = b.u16()
        b.u32()  # sequence
        log_time = b.u64()
        b.u64()  # publish time
        self.messages.append(_RawMessage(cid, log_time, body[b.p :], off))

    def _chunk(self, off: int, body: bytes) -> None:
        b = _Body(body)
        b.u64()
        b.u64()
        usize = b.u64()
        crc = b.u32()
        compression = b.text()
        payload = b.bytes64()
        try:
            if compression == "zstd":
                import zstandard

                inner = zstandard.ZstdDecompressor().decompress(payload, max_output_size=usize)
            elif compression == "lz4":
                import lz4.frame  # type: ignore[import-untyped]

                inner = lz4.frame.decompress(payload)
            elif compression == "":
                inner = payload
            else:
                raise rf.FormatError(f"unknown compression {compression!r}")
        except rf.FormatError:
            raise
        except Exception as exc:
            raise RecordingError(
                f"{self.path}: the chunk at byte {off} does not decompress ({compression}: {exc}): "
                "the file is corrupted there"
            ) from None
        if len(inner) != usize:
            raise RecordingError(
                f"{self.path}: the chunk at byte {off} decompresses to {len(inner)} bytes, its header says "
                f"{usize}: the file is corrupted there"
            )
        if crc and zlib.crc32(inner) != crc:
            raise RecordingError(
                f"{self.path}: the chunk at byte {off} fails its CRC check (expected 0x{crc:08X}, got "
                f"0x{zlib.crc32(inner):08X}): the file is corrupted there"
            )
        try:
            for _, op, rec in _iter_records(inner, 0, len(inner), f"chunk at byte {off}"):
                if op == 0x03:
                    self._schema(rec)
                elif op == 0x04:
                    self._channel(rec)
                elif op == 0x05:
                    self._message(rec, off)
        except _Cut as cut:
            raise RecordingError(f"{self.path}: {cut}: the file is corrupted there") from None


def read_recording(path: str | Path, *, partial: bool = False) -> Recording:
    """The recording in ``path``; RecordingError (what, where) when it cannot be read.

    ``partial``: a file that ends early (not closed: power loss, kill -9) is read up to its last
    complete record instead of being refused (``Recording.partial`` says where it ends)."""
    p = str(path)
    try:
        data = read_bytes(Path(p), rf.RECORDING_MAX_BYTES, "recording", magic=_MAGIC)
    except InputFileError as exc:
        raise RecordingError(str(exc)) from None
    loader = _Loader(p, data)
    cut_text = ""
    try:
        loader.load()
    except _Cut as cut:
        done = sum(
            1 for m in loader.messages if loader.channels.get(m.channel_id, ("",))[0] == rf.TOPIC_TICKS
        )
        cut_text = (
            f"{p}: truncated: {cut} (file size {len(data)} bytes; {done} ticks readable before byte "
            f"{cut.offset})"
        )
        if not partial:
            raise RecordingError(cut_text + "; `wmr replay --partial` replays what is there") from None
    return _assemble(loader, p, len(data), cut_text)


def _json(m: _RawMessage, topic: str, path: str) -> Any:
    try:
        return json.loads(m.data)
    except (ValueError, UnicodeDecodeError) as exc:
        raise RecordingError(
            f"{path}: the {topic} message in the chunk at byte {m.offset} is not valid JSON ({exc})"
        ) from None


def _make_error(spec: dict[str, Any], kind: str) -> BaseException:
    """An exception like the recorded one (same class where it is known, same args)."""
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


@dataclass(slots=True)
class ErrorItem:
    exc_spec: dict[str, Any]
    kind: str
    where: str
    frame: Any = None

    def make(self) -> BaseException:
        return _make_error(self.exc_spec, self.kind)


def _assemble(ld: _Loader, path: str, size: int, cut: str) -> Recording:
    config: dict[str, Any] | None = None
    clock: list[int] = []
    ticks: dict[int, rf.TickMsg] = {}
    tick_log: dict[int, int] = {}
    streams: dict[str, Stream] = {}
    commands: dict[int, tuple[list[Command], bool]] = {}
    gaps: list[dict[str, Any]] = []
    summary: dict[str, Any] | None = None
    created = int(ld.meta.get("created_unix_ns", "0") or 0)
    topic_stream: dict[str, tuple[Stream, str]] = {}
    for cid, (topic, _enc, _schema, meta) in ld.channels.items():
        if topic.startswith(("/can/", "/serial/")):
            parts = topic.split("/")
            if len(parts) != 4 or parts[3] not in ("rx", "tx"):
                continue
            kind, key, direction = parts[1], parts[2], parts[3]
            s = streams.get(key)
            if s is None:
                params = {}
                for k, v in meta.items():
                    if k not in ("owner", "stream", "kind", "direction"):
                        with contextlib.suppress(ValueError):
                            params[k] = json.loads(v)
                s = Stream(key, kind, meta.get("owner", key), rf.stream_topic(kind, key, "rx"), params)
                streams[key] = s
            topic_stream[topic] = (s, direction)
        del cid
    chan_topic = {cid: c[0] for cid, c in ld.channels.items()}
    for m in ld.messages:
        mtopic = chan_topic.get(m.channel_id)
        if mtopic is None:
            raise RecordingError(
                f"{path}: a message in the chunk at byte {m.offset} names unknown channel {m.channel_id}"
            )
        topic = mtopic
        try:
            if topic == rf.TOPIC_TICKS:
                t = rf.decode_tick(m.data)
                prev = ticks.get(t.tick)
                if prev is None or (t.complete and not prev.complete):
                    ticks[t.tick] = t
                    tick_log[t.tick] = m.log_time
            elif topic in topic_stream:
                s, direction = topic_stream[topic]
                _add_items(s, direction, m, path)
            elif topic == rf.TOPIC_CONFIG:
                config = _json(m, topic, path)
            elif topic == rf.TOPIC_CLOCK:
                clock = [int(v) for v in _json(m, topic, path).get("values_ns", [])]
            elif topic == rf.TOPIC_TRANSPORT:
                ev = _json(m, topic, path)
                s2 = streams.get(str(ev.get("stream", "")))
                if s2 is None:
                    kind = str(ev.get("kind", "can"))
                    key = str(ev.get("stream", ""))
                    s2 = Stream(key, kind, str(ev.get("owner", key)), rf.stream_topic(kind, key, "rx"))
                    streams[key] = s2
                if ev.get("event") == "open_failed":
                    s2.open_error = ev.get("error") or {"type": "OSError", "args": [], "text": "open failed"}
                elif ev.get("event") == "open" and isinstance(ev.get("params"), dict):
                    s2.params = ev["params"]
            elif topic == rf.TOPIC_COMMANDS:
                c = _json(m, topic, path)
                seg = rf.phase_seg(rf.PHASES.index(str(c.get("phase", "tick"))), int(c.get("tick", -1)))
                items = [
                    Command(
                        str(i["name"]),
                        tuple((str(a[0]), str(a[1])) for a in i.get("args", [])),
                        str(i.get("source", "")),
                    )
                    for i in c.get("items", [])
                ]
                prev_items, prev_estop = commands.get(seg, ([], False))
                commands[seg] = (prev_items + items, prev_estop or bool(c.get("estop")))
            elif topic == rf.TOPIC_GAP:
                gaps.append(_json(m, topic, path))
            elif topic == rf.TOPIC_SUMMARY:
                summary = _json(m, topic, path)
        except rf.FormatError as exc:
            raise RecordingError(
                f"{path}: the {topic} message in the chunk at byte {m.offset} does not decode ({exc}): "
                "corrupted, or written by another format version"
            ) from None
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise RecordingError(
                f"{path}: the {topic} message in the chunk at byte {m.offset} is malformed ({exc!r})"
            ) from None
    if config is None:
        if cut:
            raise RecordingError(cut + "; and no configuration was written before that point")
        raise RecordingError(f"{path}: not a wmr recording (no {rf.TOPIC_CONFIG} message)")
    if config.get("format") != rf.FORMAT:
        raise RecordingError(f"{path}: not a wmr recording (format {config.get('format')!r})")
    if int(config.get("format_version", 0)) > rf.FORMAT_VERSION:
        raise RecordingError(
            f"{path}: recording format version {config.get('format_version')} is newer than this "
            f"software reads ({rf.FORMAT_VERSION}); update wmr-runtime"
        )
    order = sorted(ticks)
    contiguous = 0
    while contiguous in ticks:
        contiguous += 1
    if contiguous != len(order):
        if not gaps:
            raise RecordingError(
                f"{path}: ticks missing from {rf.TOPIC_TICKS} without a gap marker (first missing: "
                f"{contiguous}): the file is inconsistent"
            )
        order = order[:contiguous]  # a gap lost them: the ticks before it are what can be replayed
    tick_list = [ticks[k] for k in order]
    rec = Recording(
        path,
        size,
        ld.meta,
        config,
        clock,
        tick_list,
        [tick_log[k] for k in order],
        streams,
        commands,
        gaps,
        summary,
        len(ld.messages),
        created,
        cut,
    )
    _build_messages(rec)
    return rec


def _add_items(s: Stream, direction: str, m: _RawMessage, path: str) -> None:
    target = s.rx if direction == "rx" else s.tx
    if s.kind == "can":
        for it in rf.decode_can_batch(m.data):
            seg = rf.phase_seg(it.phase, it.tick)
            entry: Any
            if it.kind == rf.KIND_FRAME:
                entry = it if direction == "tx" else _Frame(it)
            elif it.kind == rf.KIND_NONE:
                entry = None
            else:
                entry = ErrorItem(_spec(it.error, path), "can", "recv" if direction == "rx" else "send", it)
            target.setdefault(seg, []).append(entry)
            if direction == "rx" and it.kind == rf.KIND_FRAME:
                s.rx_times.append((seg, it))
    else:
        for si in rf.decode_serial_batch(m.data):
            seg = rf.phase_seg(si.phase, si.tick)
            if si.kind == rf.KIND_ERROR:
                target.setdefault(seg, []).append(
                    ErrorItem(_spec(si.error, path), "serial", si.where, si.data)
                )
            else:
                target.setdefault(seg, []).append(si.data)
                if direction == "rx" and si.kind == rf.KIND_DATA:
                    s.rx_times.append((seg, si))


def _spec(text: str, path: str) -> dict[str, Any]:
    try:
        spec = json.loads(text) if text else {}
    except ValueError:
        spec = {"type": "OSError", "args": [text], "text": text}
    return spec if isinstance(spec, dict) else {"type": "OSError", "args": [], "text": str(spec)}


class _Frame:
    """A recorded frame awaiting its can.Message (built when the recording's tick times are known)."""

    __slots__ = ("it",)

    def __init__(self, it: rf.CanItem) -> None:
        self.it = it


def _build_messages(rec: Recording) -> None:
    for s in rec.streams.values():
        for items in s.rx.values():
            for i, e in enumerate(items):
                if isinstance(e, _Frame):
                    items[i] = to_message(e.it, item_wall_ns(rec, e.it))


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


# ---------------------------------------------------------------------------------------- configuration


class ReplayConfigError(Exception):
    """The configuration to replay with cannot be built (exit 2)."""


def settings_from_json(kind: str, backend: str, settings: dict[str, Any]) -> Any:
    from wmr.drivers import registry
    from wmr.runtime.config.driver_settings import build_settings
    from wmr.runtime.config.tools import ConfigError, Section

    try:
        cls = registry.settings_type(kind, backend)
        return build_settings(cls, Section(settings, f"drivers.{kind}.settings"))
    except (ConfigError, Exception) as exc:
        raise ReplayConfigError(
            f"recorded settings of drivers.{kind} ({backend}) do not load: {exc}"
        ) from None


# Settings that only pace writes to a device (nothing is sent anywhere in a replay): zero them.
PACING_SETTINGS = {("position", "stargazer"): ("byte_pause_s",), ("imu", "witmotion"): ("config_gap_s",)}


def replay_drivers(rec: Recording) -> dict[str, DriverConfig]:
    out: dict[str, DriverConfig] = {}
    drivers = rec.config.get("drivers")
    if not isinstance(drivers, dict):
        raise ReplayConfigError("the recording has no driver settings")
    for kind, d in drivers.items():
        backend = str(d.get("backend", ""))
        if backend == "fake":
            raise ReplayConfigError(
                f"drivers.{kind} is a fake backend in the recording: nothing was recorded for it (fakes read "
                "the simulated plant); record with real drivers or sim.devices: emulated"
            )
        settings = settings_from_json(kind, backend, dict(d.get("settings", {})))
        pacing = PACING_SETTINGS.get((kind, backend), ())
        if pacing:
            settings = dataclasses.replace(settings, **{name: 0.0 for name in pacing})
        out[kind] = DriverConfig(kind, backend, settings, int(d.get("seed", 0)))
    return out


def replay_config(rec: Recording, other: Path | None = None) -> RuntimeConfig:
    """The runtime configuration of the replay: the recorded one (or ``other``), the recorded drivers,
    no simulated world, no real-time scheduling settings."""
    import yaml
    from wmr.runtime.config.runtime_config import load_config, parse_config
    from wmr.runtime.config.tools import ConfigError
    from wmr.runtime.loop.realtime import RealtimeConfig

    recorded_rate = float(rec.config.get("rate_hz", 0.0))
    try:
        if other is not None:
            cfg = load_config(other)
        else:
            text = rec.config.get("yaml", "")
            source = Path(str(rec.config.get("source", "recorded.yaml")))
            if not text:
                raise ReplayConfigError("the recording has no configuration text")
            data = yaml.safe_load(text)
            if isinstance(data, dict):
                data.pop("telemetry", None)  # certificates, listen ports: nothing of it reaches the outputs
            cfg = parse_config(data, source)
    except ConfigError as exc:
        where = str(other) if other is not None else "the recorded configuration"
        hint = "" if other is not None else " (files it names are looked up where they were on the robot)"
        raise ReplayConfigError(f"{where}: {exc}{hint}") from None
    except yaml.YAMLError as exc:
        raise ReplayConfigError(f"the recorded configuration is not valid YAML: {exc}") from None
    if cfg.loop.rate_hz != recorded_rate:
        raise ReplayConfigError(
            f"loop.rate_hz is {cfg.loop.rate_hz:g} Hz, the recording's ticks are at {recorded_rate:g} Hz: "
            "a replay runs at the recorded ticks"
        )
    rt = cfg.loop.realtime
    quiet_rt = RealtimeConfig(gc_freeze=rt.gc_freeze, gc_collect_interval_s=rt.gc_collect_interval_s)
    from wmr.runtime.telemetry.config import TelemetryConfig

    return dataclasses.replace(
        cfg,
        drivers=replay_drivers(rec),
        sim=None,
        loop=dataclasses.replace(cfg.loop, realtime=quiet_rt),
        telemetry=TelemetryConfig(),  # off: a replay publishes nothing; recorded commands are replayed
    )


# ---------------------------------------------------------------------------------------- transports


@dataclass(slots=True)
class Mismatch:
    seg: int
    channel: str
    expected: str
    actual: str

    @property
    def tick(self) -> int:
        return rf.seg_phase(self.seg)[1]


class _Segments:
    """The replay's position: the segment (start-up, tick k, after tick k) the loop is in."""

    __slots__ = ("ended", "seg")

    def __init__(self) -> None:
        self.seg = rf.SEG_STARTUP
        self.ended = False  # past a recording that has no shutdown (cut short): blocking waits fail


class _StreamCursor:
    """Position of a replay transport in its recorded stream, per direction."""

    def __init__(self, stream: Stream, where: _Segments, rec: Recording, mism: list[Mismatch]) -> None:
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
    def __init__(self, cursor: _StreamCursor) -> None:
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
    driver asks for less), ``in_waiting`` its size; a recorded exception is raised again."""

    def __init__(self, cursor: _StreamCursor) -> None:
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

    def __init__(self, rec: Recording, where: _Segments, mism: list[Mismatch]) -> None:
        self.rec = rec
        self.where = where
        self.mism = mism
        self.cursors: list[_StreamCursor] = []
        self._counts: dict[str, int] = {}

    def _stream(self, kind: str, owner: str, fallback: str) -> _StreamCursor:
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
            raise _make_error(s.open_error, kind)
        c = _StreamCursor(s, self.where, self.rec, self.mism)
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


class ReplayClock:
    """The loop clock of a replay: the recorded values before tick 0, then the recorded tick starts.

    ``advance(tick)`` at the end of a tick: when the recorded loop slept before the next tick, the
    clock reads just before that sleep's deadline until the scheduler sleeps, then the next tick's
    start; when it did not (it was late), the next tick's start at once. So the scheduler skips
    exactly the deadlines it skipped in the recording, however late the recorded wake-up was."""

    def __init__(self, startup_ns: list[int], first_tick_ns: int) -> None:
        self._log = startup_ns
        self._i = 0
        self.now_ns = first_tick_ns
        self._after_sleep = 0

    def __call__(self) -> int:
        i = self._i
        if i < len(self._log):
            self._i = i + 1
            return self._log[i]
        return self.now_ns

    def advance(self, t: rf.TickMsg) -> None:
        if t.sleep_ns:
            self.now_ns = t.sleep_ns - 1
            self._after_sleep = t.t_ns
        else:
            self.now_ns = t.t_ns
            self._after_sleep = 0

    def sleep_until(self, deadline_ns: int) -> None:
        if self._after_sleep:
            self.now_ns = self._after_sleep
            self._after_sleep = 0


class ReplayCommandBox(CommandBox):
    """The operator commands the loop took in each recorded tick, taken at the same ticks."""

    def __init__(self, recorded: dict[int, tuple[list[Command], bool]], where: _Segments) -> None:
        super().__init__()
        self._recorded = recorded
        self._where = where

    def take(self) -> tuple[list[Command], bool]:
        got = self._recorded.get(self._where.seg)
        if got is None:
            return [], False
        items, estop = got
        return list(items), estop


# ---------------------------------------------------------------------------------------- the replay


def _bits(x: float) -> bytes:
    return struct.pack("<d", x)


def fmt_float(x: float) -> str:
    return f"{x!r} (0x{_bits(x).hex()})"


@dataclass(slots=True)
class ReplayResult:
    path: str
    ticks_recorded: int
    ticks_replayed: int
    compared_ticks: int
    identical: bool
    first: Mismatch | None
    mismatches: dict[str, int]
    wall_s: float
    loop_wall_s: float
    recorded_s: float
    max_dtau_nm: float
    rms_dtau_nm: float
    state_changes: list[tuple[int, str, str]]
    first_state_change: tuple[int, str, str] | None
    notes: list[str]
    ended: str
    logs: list[str]
    other_config: bool

    @property
    def speed(self) -> float:
        return self.recorded_s / self.loop_wall_s if self.loop_wall_s > 0 else math.inf

    def as_dict(self) -> dict[str, Any]:
        first = None
        if self.first is not None:
            first = {
                "tick": self.first.tick,
                "where": rf.seg_text(self.first.seg),
                "channel": self.first.channel,
                "expected": self.first.expected,
                "actual": self.first.actual,
            }
        return {
            "recording": self.path,
            "identical": self.identical,
            "ticks_recorded": self.ticks_recorded,
            "ticks_replayed": self.ticks_replayed,
            "compared_ticks": self.compared_ticks,
            "first_divergence": first,
            "mismatches": self.mismatches,
            "max_torque_difference_nm": self.max_dtau_nm,
            "rms_torque_difference_nm": self.rms_dtau_nm,
            "safety_state_changed_ticks": len(self.state_changes),
            "first_safety_change": list(self.first_state_change) if self.first_state_change else None,
            "wall_s": round(self.wall_s, 4),
            "loop_wall_s": round(self.loop_wall_s, 4),
            "recorded_s": round(self.recorded_s, 4),
            "speed": round(self.speed, 1) if math.isfinite(self.speed) else None,
            "ended": self.ended,
            "notes": self.notes,
            "other_config": self.other_config,
        }


class Replayer:
    """One replay of ``rec`` through a runtime built from ``cfg`` (see the module doc)."""

    def __init__(self, rec: Recording, cfg: RuntimeConfig, *, other_config: bool = False) -> None:
        if not rec.ticks and not rec.gaps:
            raise RecordingError(f"{rec.path}: no tick was recorded (the run did not reach its loop)")
        self.rec = rec
        self.cfg = cfg
        self.other_config = other_config
        self.where = _Segments()
        self.mism: list[Mismatch] = []
        self.realtime = False
        self._ticks = rec.ticks
        n = rec.complete_ticks
        if rec.partial:
            # A file cut short lacks the inputs still being batched (batch_ms) when it was cut.
            period_ms = 1000.0 / float(rec.config.get("rate_hz", 500.0))
            n = max(0, n - math.ceil(float(rec.config.get("batch_ms", 20.0)) / period_ms) - 2)
        gap = rec.first_gap_tick()
        self.compare_until = n if gap is None else max(0, min(n, gap))
        self._limit_seg = rf.seg_tick(self.compare_until)  # segments compared: those before it
        if rec.gaps and any(g.get("first_phase") == "startup" for g in rec.gaps):
            self._limit_seg = rf.SEG_STARTUP
        self._has_shutdown = bool(rec.ticks) and any(
            seg == rf.seg_after(len(rec.ticks) - 1) for s in rec.streams.values() for seg in s.rx
        )
        self._last = n - 1 if n == len(rec.ticks) else len(rec.ticks) - 1
        self._starts: list[tuple[float, int]] = []
        self._outputs: list[tuple[float, float, str]] = []
        self._dtau2 = 0.0
        self._dtau_n = 0
        self._dtau_max = 0.0
        self.state_changes: list[tuple[int, str, str]] = []
        self._t_loop0 = 0.0
        self._t_loop1 = 0.0
        self._wall0_ns = 0
        self._first_ns = rec.ticks[0].t_ns if rec.ticks else 0
        self._runtime: Any = None
        self.clock = ReplayClock(rec.clock_startup, self._first_ns)

    # hook and observer -----------------------------------------------------------------

    def _on_start(self, runtime: Any, now_s: float) -> None:
        st = runtime.stats
        k = st.ticks
        self.where.seg = 2 * k + 1
        if not k:
            self._t_loop0 = time.perf_counter()
        ticks = self._ticks
        if k >= len(ticks):
            runtime.request_stop("replay: past the end of the recording")
            self._note_mismatch(
                2 * k + 1, "/ticks", "no tick (the recording ends)", "the loop ran another tick"
            )
            return
        t = ticks[k]
        st.overrun_streak = (
            t.overrun_streak
        )  # what the safety stage saw (a replay has no overruns of its own)
        self._starts.append((now_s, st.missed_ticks))
        if self.realtime:
            sleep_until_ns(self._wall0_ns + (t.t_ns - self._first_ns))

    def _on_end(self, tick: int, now_s: float, tau_r: float, tau_l: float, state: str) -> None:
        self.where.seg = 2 * tick + 2
        self._outputs.append((tau_r, tau_l, state))
        nxt = tick + 1
        if nxt < len(self._ticks):
            self.clock.advance(self._ticks[nxt])
        if tick >= self._last:
            self._t_loop1 = time.perf_counter()
            self._runtime.request_stop("replay: end of the recording")
            self.where.ended = not self._has_shutdown

    def _compare_ticks(self) -> None:
        """Each replayed tick against the recorded one: doubles bit for bit, states as text."""
        ticks = self._ticks
        n = min(len(self._outputs), self.compare_until)
        for k in range(min(len(self._starts), self.compare_until)):
            now_s, missed = self._starts[k]
            t = ticks[k]
            if _bits(now_s) != _bits(t.now_s):
                self._note_mismatch(2 * k + 1, "/ticks now_s", fmt_float(t.now_s), fmt_float(now_s))
            if missed != t.missed_ticks:
                self._note_mismatch(2 * k + 1, "/ticks missed_ticks", str(t.missed_ticks), str(missed))
        for k in range(n):
            tau_r, tau_l, state = self._outputs[k]
            t = ticks[k]
            seg = 2 * k + 1
            if _bits(tau_r) != _bits(t.tau_r_nm):
                self._note_mismatch(seg, "/ticks tau_r_nm", fmt_float(t.tau_r_nm), fmt_float(tau_r))
            if _bits(tau_l) != _bits(t.tau_l_nm):
                self._note_mismatch(seg, "/ticks tau_l_nm", fmt_float(t.tau_l_nm), fmt_float(tau_l))
            if state != t.state:
                self._note_mismatch(seg, "/ticks state", t.state, state)
                self.state_changes.append((k, t.state, state))
            for a, b in ((tau_r, t.tau_r_nm), (tau_l, t.tau_l_nm)):
                d = abs(a - b)
                if d == d:
                    self._dtau2 += d * d
                    self._dtau_max = max(self._dtau_max, d)
                self._dtau_n += 1

    def _note_mismatch(self, seg: int, channel: str, expected: str, actual: str) -> None:
        self.mism.append(Mismatch(seg, channel, expected, actual))

    # running -----------------------------------------------------------------------------

    def run(
        self,
        *,
        realtime: bool = False,
        on_runtime: Callable[[Runtime], None] | None = None,
        wrap_factory: Callable[[TransportFactory], TransportFactory] | None = None,
    ) -> ReplayResult:
        """Replay once. ``on_runtime`` sees the runtime before it runs (to add hooks or observers);
        ``wrap_factory`` may wrap the replay's transports (to record the replay, say)."""
        from wmr.runtime.loop.runtime import Runtime, StartupError
        from wmr.runtime.loop.sdnotify import SdNotifier

        rec = self.rec
        self.realtime = realtime
        if not rec.ticks or self._limit_seg == rf.SEG_STARTUP:
            return self._nothing_comparable()
        self.clock = ReplayClock(rec.clock_startup, rec.ticks[0].t_ns)
        factory = ReplayTransportFactory(rec, self.where, self.mism)
        rt = Runtime(
            self.cfg,
            notifier=SdNotifier(None),
            status_stream=None,
            clock=self.clock,
            sleep_until=self.clock.sleep_until,
            record_metrics=False,
        )
        self._runtime = rt
        rt.commands = ReplayCommandBox(rec.commands, self.where)
        rt.hooks.append(self._on_start)
        rt.tick_observers.append(self._on_end)
        if on_runtime is not None:
            on_runtime(rt)
        installed = wrap_factory(factory) if wrap_factory is not None else factory
        logs = io.StringIO()
        ended = ""
        gc.freeze()  # the recording's objects: out of the collector's sight (the runtime collects at start)
        t0 = time.perf_counter()
        self._wall0_ns = time.monotonic_ns()
        try:
            with transport_factory(installed), contextlib.redirect_stderr(logs):
                summary = rt.run(None)
            ended = summary.reason
        except (StartupError, DriverError) as exc:
            ended = f"{type(exc).__name__}: {exc}"
        finally:
            gc.unfreeze()
        wall = time.perf_counter() - t0
        self._replayed = len(self._outputs)
        self._compare_ticks()
        if not self._t_loop1:
            self._t_loop1 = time.perf_counter()
        for c in factory.cursors:
            c.finish()
        self._compare_streams(factory)
        recorded_end = (rec.summary or {}).get("reason", "") if rec.summary else ""
        notes = self._notes(ended, recorded_end)
        first = min(self.mism, key=lambda m: (m.seg, _channel_rank(m.channel))) if self.mism else None
        counts: dict[str, int] = {}
        for m in self.mism:
            counts[m.channel] = counts.get(m.channel, 0) + 1
        compared = min(self.compare_until, self._replayed)
        rms = math.sqrt(self._dtau2 / self._dtau_n) if self._dtau_n else 0.0
        loop_wall = max(self._t_loop1 - self._t_loop0, 1e-9) if self._t_loop0 else wall
        recorded_s = (
            (rec.ticks[min(compared, len(rec.ticks)) - 1].t_ns - rec.ticks[0].t_ns) / 1e9
            + 1.0 / self.cfg.loop.rate_hz
            if compared
            else 0.0
        )
        return ReplayResult(
            rec.path,
            len(rec.ticks),
            self._replayed,
            compared,
            not self.mism and compared > 0,  # comparing nothing is not a pass
            first,
            counts,
            wall,
            loop_wall,
            recorded_s,
            self._dtau_max,
            rms,
            self.state_changes,
            self.state_changes[0] if self.state_changes else None,
            notes,
            ended,
            [line for line in logs.getvalue().splitlines() if line],
            self.other_config,
        )

    def _nothing_comparable(self) -> ReplayResult:
        rec = self.rec
        first = Mismatch(
            rf.SEG_STARTUP,
            "/recorder/gap",
            "recorded inputs",
            "lost before tick 0: no tick could be compared",
        )
        notes = [f"the recording has {len(rec.gaps)} gap(s); the first lost inputs of the start-up"]
        return ReplayResult(
            rec.path, len(rec.ticks), 0, 0, False, first, {"/recorder/gap": 1}, 0.0, 0.0, 0.0, 0.0, 0.0, [], None,
            notes, "not replayed", [], self.other_config,
        )  # fmt: skip

    def _notes(self, ended: str, recorded_end: str) -> list[str]:
        rec = self.rec
        notes: list[str] = []
        if rec.partial:
            notes.append(f"partial recording: {rec.partial}")
        if rec.gaps:
            g = rec.gaps[0]
            dropped = sum(int(x.get("dropped", 0)) for x in rec.gaps)
            notes.append(
                f"the recording has {len(rec.gaps)} gap(s) ({dropped} inputs lost, the first from "
                f"{g.get('first_phase')} {g.get('first_tick')}): compared up to tick {self.compare_until - 1} only"
            )
        if rec.complete_ticks < len(rec.ticks):
            notes.append(
                f"the recorded run ended inside tick {rec.ticks[-1].tick} ({recorded_end or 'no summary'})"
            )
        if self._replayed < rec.complete_ticks:
            self._note_mismatch(
                rf.seg_tick(self._replayed),
                "/ticks",
                f"{rec.complete_ticks} ticks",
                f"the replay stopped after {self._replayed} ticks ({ended})",
            )
        return notes

    def _compare_streams(self, factory: ReplayTransportFactory) -> None:
        limit = self._limit_seg  # segments before the first one that lost inputs
        for c in factory.cursors:
            s = c.s
            for seg, items in s.rx.items():
                if seg >= limit or (seg % 2 == 0 and seg != rf.SEG_STARTUP):
                    continue  # after-tick segments (the shutdown) are served, not compared
                used = c.consumed.get(seg, 0)
                if used != len(items):
                    self._note_mismatch(
                        seg,
                        f"{s.topic_rx} (inputs read)",
                        f"{len(items)} recorded",
                        f"{used} read by the driver",
                    )
            segs = set(s.tx) | set(c.sent)
            topic = rf.stream_topic(s.kind, s.key, "tx")
            for seg in sorted(segs):
                if seg >= limit or (seg % 2 == 0 and seg != rf.SEG_STARTUP):
                    continue
                exp = s.tx.get(seg, [])
                got = c.sent.get(seg, [])
                for i in range(max(len(exp), len(got))):
                    e = _tx_text(s.kind, exp[i]) if i < len(exp) else "nothing"
                    a = _tx_text(s.kind, got[i]) if i < len(got) else "nothing"
                    if e != a:
                        self._note_mismatch(seg, topic, f"#{i}: {e}", f"#{i}: {a}")
                        break


def _channel_rank(channel: str) -> int:
    if channel.startswith("/ticks tau") or channel == "/ticks state":
        return 0
    if channel.startswith("/ticks"):
        return 1
    if channel.endswith("/tx"):
        return 2
    return 3


def _tx_text(kind: str, item: Any) -> str:
    if isinstance(item, ErrorItem):
        item = item.frame
        if item is None:
            return "error"
    if kind == "can":
        if isinstance(item, can.Message):
            ident, data, ext = item.arbitration_id, bytes(item.data), item.is_extended_id
            rtr = item.is_remote_frame
        else:
            ident, data, ext, rtr = (
                item.id,
                item.data,
                bool(item.flags & rf.F_EXT),
                bool(item.flags & rf.F_RTR),
            )
        width = 8 if ext else 3
        return f"{ident:0{width}X}#{'R' if rtr else data.hex().upper()}"
    if isinstance(item, rf.SerialItem):
        return item.data.hex()
    return bytes(item).hex()


def replay_file(
    path: str | Path, *, other: Path | None = None, realtime: bool = False, partial: bool = False
) -> ReplayResult:
    rec = read_recording(path, partial=partial)
    cfg = replay_config(rec, other)
    return Replayer(rec, cfg, other_config=other is not None).run(realtime=realtime)
