"""Reading a recording file into the ``Recording`` value (runtime/record/recording.py).

The MCAP file record by record, with every length checked against the file and every chunk's CRC;
a truncated or corrupted file is a RecordingError that says what is wrong and at which byte (and how
much before it was readable), never a traceback. Then its topics decoded (runtime/record/format.py)
into streams of recorded calls per segment, ticks, commands and gaps.
"""

from __future__ import annotations

import contextlib
import json
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from wmr.runtime.boundedio import InputFileError, read_bytes
from wmr.runtime.loop.commands import Command
from wmr.runtime.record import format as rf
from wmr.runtime.record.recording import (
    ErrorItem,
    Recording,
    RecordingError,
    Stream,
    item_wall_ns,
    to_message,
)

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
