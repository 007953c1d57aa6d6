"""Reading a recording file into the ``Recording`` value (runtime/record/recording.py).

The MCAP records come from runtime/record/mcapfile.py (the ``mcap`` library, with every length
checked against the file and every CRC): a truncated or corrupted file is a RecordingError that says
what is wrong and at which byte (and how much before it was readable), never a traceback. Here its
topics are decoded (runtime/record/format.py) into streams of recorded calls per segment, ticks,
commands and gaps, and the result checked for being a wmr recording this software reads.
"""

from __future__ import annotations

import contextlib
import json
from pathlib import Path
from typing import Any

from mcap.records import Message
from wmr.runtime.boundedio import InputFileError, read_bytes
from wmr.runtime.loop.commands import Command
from wmr.runtime.record import format as rf
from wmr.runtime.record.driver_calls import TOPIC_PREFIX, DeviceCalls, add_calls
from wmr.runtime.record.mcapfile import MAGIC, Cut, McapContents, load
from wmr.runtime.record.recording import (
    NOTHING_WAITING,
    ErrorItem,
    Recording,
    RecordingError,
    Stream,
    item_wall_ns,
    to_message,
)


def read_recording(path: str | Path, *, partial: bool = False) -> Recording:
    """The recording in ``path``; RecordingError (what, where) when it cannot be read.

    ``partial``: a file that ends early (not closed: power loss, kill -9) is read up to its last
    complete record instead of being refused (``Recording.partial`` says where it ends)."""
    p = str(path)
    try:
        data = read_bytes(Path(p), rf.RECORDING_MAX_BYTES, "recording", magic=MAGIC)
    except InputFileError as exc:
        raise RecordingError(str(exc)) from None
    contents = McapContents()
    cut_text = ""
    try:
        load(p, data, contents)
    except Cut as cut:
        ticks = {cid for cid, c in contents.channels.items() if c.topic == rf.TOPIC_TICKS}
        done = sum(1 for _, m in contents.messages if m.channel_id in ticks)
        cut_text = (
            f"{p}: truncated: {cut} (file size {len(data)} bytes; {done} ticks readable before byte "
            f"{cut.offset})"
        )
        if not partial:
            raise RecordingError(cut_text + "; `wmr replay --partial` replays what is there") from None
    return _assemble(contents, p, len(data), cut_text)


def _json(m: Message, off: int, topic: str, path: str) -> Any:
    try:
        return json.loads(m.data)
    except (ValueError, UnicodeDecodeError) as exc:
        raise RecordingError(
            f"{path}: the {topic} message in the chunk at byte {off} is not valid JSON ({exc})"
        ) from None


def _assemble(ld: McapContents, path: str, size: int, cut: str) -> Recording:
    config: dict[str, Any] | None = None
    clock: list[int] = []
    driver_clock: dict[int, list[float]] = {}
    driver_calls: dict[str, DeviceCalls] = {}
    ticks: dict[int, rf.TickMsg] = {}
    tick_log: dict[int, int] = {}
    streams: dict[str, Stream] = {}
    commands: dict[int, tuple[list[Command], bool]] = {}
    gaps: list[dict[str, Any]] = []
    summary: dict[str, Any] | None = None
    created = int(ld.meta.get("created_unix_ns", "0") or 0)
    topic_stream: dict[str, tuple[Stream, str]] = {}
    for ch in ld.channels.values():
        topic, meta = ch.topic, ch.metadata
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
    chan_topic = {cid: c.topic for cid, c in ld.channels.items()}
    for off, m in ld.messages:
        mtopic = chan_topic.get(m.channel_id)
        if mtopic is None:
            raise RecordingError(
                f"{path}: a message in the chunk at byte {off} names unknown channel {m.channel_id}"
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
            elif topic.startswith(TOPIC_PREFIX):
                add_calls(driver_calls, topic, m.data)
            elif topic == rf.TOPIC_CONFIG:
                config = _json(m, off, topic, path)
            elif topic == rf.TOPIC_CLOCK:
                clock = [int(v) for v in _json(m, off, topic, path).get("values_ns", [])]
            elif topic == rf.TOPIC_DRIVER_CLOCK:
                dc = _json(m, off, topic, path)
                seg = rf.phase_seg(rf.PHASES.index(str(dc["phase"])), int(dc["tick"]))
                values = dc["values"]
                if not isinstance(values, list):
                    raise TypeError(f"values is {type(values).__name__}, not a list")
                driver_clock.setdefault(seg, []).extend(float(v) for v in values)
            elif topic == rf.TOPIC_TRANSPORT:
                ev = _json(m, off, topic, path)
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
                c = _json(m, off, topic, path)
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
                gaps.append(_json(m, off, topic, path))
            elif topic == rf.TOPIC_SUMMARY:
                summary = _json(m, off, topic, path)
        except rf.FormatError as exc:
            raise RecordingError(
                f"{path}: the {topic} message in the chunk at byte {off} does not decode ({exc}): "
                "corrupted, or written by another format version"
            ) from None
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise RecordingError(
                f"{path}: the {topic} message in the chunk at byte {off} is malformed ({exc!r})"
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
        driver_clock,
        driver_calls,
    )
    _build_messages(rec)
    return rec


def _add_items(s: Stream, direction: str, m: Message, path: str) -> None:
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
            elif si.kind == rf.KIND_EMPTY and si.where == "in_waiting":
                target.setdefault(seg, []).append(NOTHING_WAITING)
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
