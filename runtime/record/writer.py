"""The recorder's writer thread: the loop's items (runtime/record/items.py) encoded into the MCAP file.

It works while the loop sleeps: the loop's ``sleep_until`` tells it the next deadline
(``sleep_deadline``, then ``kick``), and it stops ``margin_us`` before it, so it does not hold the
GIL when the loop wakes; before the first tick and when the loop has not slept for a while
(``open()``, ``activate()``), it runs in short bursts. Inputs are batched per stream and direction
(at most ``batch_ms``, 128 items) and written as ROS 1 messages, the rest as JSON
(runtime/record/format.py), in zstd chunks of about ``chunk_bytes``.

*Empty reads.* A ``recv()`` that returned None (or a ``read()`` that returned no bytes) is written
unless it was the last call on its stream in its segment: a replay returns nothing once a segment's
recorded inputs are used up, so the trailing one is implied.

*The drivers' clock.* Its values (DCLOCK) are written per segment, in call order, up to 256 values a
message (``/clock/drivers``), once the segment ends (at the next tick start, or the end).
"""

from __future__ import annotations

import contextlib
import json
import math
import threading
import time
from typing import IO, Any

import can
from wmr.runtime.record import format as rf
from wmr.runtime.record.driver_calls import CallBatches
from wmr.runtime.record.foxglove_channels import FOX, FoxgloveWriter
from wmr.runtime.record.items import (
    CAN_RX,
    CAN_TX,
    CLOCK,
    CMD,
    CONFIG,
    DCALL,
    DCLOCK,
    END,
    ERR,
    EVENT,
    GAP,
    SER_IDLE,
    SER_RX,
    SER_TX,
    TICK,
    WriterSource,
)

_mono = time.monotonic_ns


class RecordWriter:
    """Writes the items ``loop`` (the Recorder) queues into ``path``; reads of the loop side only its
    queue, streams, drop counts, end and whether the start-up is still on."""

    def __init__(
        self,
        loop: WriterSource,
        path: str,
        *,
        realtime: bool,
        margin_us: float,
        chunk_bytes: int,
        batch_ms: float,
    ) -> None:
        from mcap.writer import CompressionType, Writer

        self.loop = loop
        self.q = loop.q
        self._streams = loop.streams
        self._file: IO[bytes] = open(path, "wb")  # noqa: SIM115 (closed by the writer thread)
        # Data-section CRC on: a reader finds a changed byte anywhere, not only inside the chunks.
        self._writer = Writer(
            self._file, chunk_size=1 << 40, compression=CompressionType.ZSTD, enable_data_crcs=True
        )
        self.kick = threading.Event()
        self.closing = False
        self.paused = False  # benchmarks: the writer waits (the loop side timed alone)
        self.sleep_deadline = 0  # the loop's next deadline (monotonic ns)
        self._realtime = realtime
        self._margin_ns = int(margin_us * 1000)
        self._chunk_target = chunk_bytes
        self.batch_ns = int(batch_ms * 1e6)
        self.ticks = 0
        self.messages = 0
        self.error = ""
        self.failed = False
        self.late_steps = 0  # writer steps that ended more than 50 us past their window (diagnostics)
        self.late_max_ns = 0
        self._mono0 = _mono()
        self._wall0 = time.time_ns()
        self.thread = threading.Thread(target=self._run_writer, name="wmr-recorder", daemon=True)
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._pending: dict[int, tuple[Any, ...]] = {}
        self._tick_start: dict[int, tuple[Any, ...]] = {}
        self._batches: dict[tuple[int, str], tuple[int, list[Any]]] = {}
        self._tick_mono: dict[int, int] = {}
        self._chunk_pending = 0
        self._dclock: tuple[int, int, list[float]] | None = None  # (segment, mono, values) being batched
        self._fox: FoxgloveWriter | None = None
        self._dcalls = CallBatches(self)  # driver-interface recordings (fake drivers)

    def _run_writer(self) -> None:
        try:
            self._start_file()
            q = self.q
            while True:
                self.kick.wait(0.005)
                self.kick.clear()
                closing = self.closing
                end = self._window(closing)
                if end:
                    self._drain(end, closing)
                if closing and not q:
                    break
            self._finish_file()
        except Exception as exc:  # disk full, I/O error: the loop goes on, the recording says why
            self.error = f"{type(exc).__name__}: {exc}"
            self.failed = True
            with contextlib.suppress(Exception):
                self._file.close()

    def _window(self, closing: bool) -> int:
        """Until when the writer may work now (0: not now)."""
        now = _mono()
        if self.paused and not closing:
            return 0
        if closing or not self._realtime:
            return now + 1_000_000_000_000
        stop = self.sleep_deadline - self._margin_ns
        if stop > now:
            return stop  # the loop sleeps until its deadline
        if now - self.sleep_deadline > 100_000_000:
            # Not sleeping for 100 ms: before the first tick (open, the start-up wait) short bursts;
            # in the loop (a blocking activate(), or an overloaded loop) very short ones.
            return now + (2_000_000 if self.loop.in_startup else 200_000)
        return 0  # the loop is running: keep off the GIL

    def _drain(self, end: int, closing: bool) -> None:
        q = self.q
        handle = self._handle
        now = _mono()
        while q:
            if now >= end:
                return
            handle(q.popleft())
            if self._chunk_pending >= self._chunk_target:
                left = end - _mono()
                if closing or left > 700_000 or self._chunk_pending >= 8 * self._chunk_target:
                    self._writer.flush()  # type: ignore[no-untyped-call]
                    self._chunk_pending = 0
            now = _mono()
            if now > end + 50_000 and not closing:  # past the window: the loop may have waited for us
                self.late_steps += 1
                self.late_max_ns = max(self.late_max_ns, now - end)

    def _start_file(self) -> None:
        w = self._writer
        w.start(profile="", library=f"wmr-runtime {self.loop.version}")
        for name, text in rf.ROS1_SCHEMAS.items():
            self._schemas[name] = w.register_schema(name, "ros1msg", text.encode())
        for name, schema in rf.JSON_SCHEMAS.items():
            self._schemas[name] = w.register_schema(name, "jsonschema", json.dumps(schema).encode())
        cfg = self.loop.cfg
        w.add_metadata(
            "wmr",
            {
                "format": rf.FORMAT,
                "format_version": str(rf.FORMAT_VERSION),
                "version": self.loop.version,
                "robot_id": cfg.robot_id,
                "rate_hz": repr(cfg.loop.rate_hz),
                "config_source": cfg.source,
                "created_unix_ns": str(self._wall0),
            },
        )
        if self.loop.config_text:
            w.add_attachment(
                self._wall0, self._wall0, "config.yaml", "application/yaml", self.loop.config_text.encode()
            )

    def _finish_file(self) -> None:
        self._pending.clear()
        self._flush_batches()
        self._dcalls.flush_all()
        self._flush_dclock()
        for k in sorted(self._tick_start):
            self._emit_tick(self._tick_start.pop(k), None)
        end = dict(self.loop.end)
        end.update(
            {
                "messages": self.messages,
                "dropped": self.loop.dropped,
                "gaps": self.loop.gaps,
                "ticks": self.ticks,
                "error": self.error,
            }
        )
        self._emit_json(rf.TOPIC_SUMMARY, self._log_time(_mono()), end)
        self._writer.finish()  # type: ignore[no-untyped-call]
        self._file.close()

    def _log_time(self, mono_ns: int) -> int:
        return self._wall0 + (mono_ns - self._mono0)

    def _channel(self, topic: str, metadata: dict[str, str] | None = None) -> int:
        ch = self._channels.get(topic)
        if ch is None:
            schema = rf.schema_for_topic(topic)
            encoding = "ros1" if "/" in schema else "json"
            ch = self._writer.register_channel(topic, encoding, self._schemas[schema], metadata or {})
            self._channels[topic] = ch
        return ch

    def add_message(self, channel: int, log_time: int, data: bytes) -> None:
        self._writer.add_message(channel, log_time, data, log_time, 0)
        self.messages += 1
        self._chunk_pending += len(data) + 47  # record header and message index entry

    def _emit_json(self, topic: str, log_time: int, body: dict[str, Any]) -> None:
        data = json.dumps(body, separators=(",", ":"), allow_nan=False).encode()
        self.add_message(self._channel(topic), log_time, data)

    def _stream_channel(self, sid: int, direction: str) -> int:
        s = self._streams[sid]
        topic = rf.stream_topic(s.kind, s.key, direction)
        if topic not in self._channels:
            meta = {"owner": s.owner, "stream": s.key, "kind": s.kind, "direction": direction}
            meta.update({k: json.dumps(v) for k, v in s.params.items()})
            self._channel(topic, meta)
        return self._channels[topic]

    # batches: one message per stream and direction for up to batch_ms (at most 128 items)

    def _add(self, sid: int, direction: str, mono: int, item: Any) -> None:
        key = (sid, direction)
        b = self._batches.get(key)
        if b is not None and (len(b[1]) >= 128 or mono - b[0] > self.batch_ns):
            self._flush_batch(key)
            b = None
        if b is None:
            b = (mono, [])
            self._batches[key] = b
        # Receive time: after the start of the item's tick (the log time of its /ticks message), or in
        # the start-up phase after the start of the recording (metadata created_unix_ns).
        base = self._mono0 if item.phase == 0 else self._tick_mono.get(item.tick, b[0])
        item.us = (mono - base) // 1000
        b[1].append(item)

    def _flush_batch(self, key: tuple[int, str]) -> None:
        mono, items = self._batches.pop(key)
        sid, direction = key
        if self._streams[sid].kind == "can":
            data = rf.encode_can_batch(items)
        else:
            data = rf.encode_serial_batch(items)
        self.add_message(self._stream_channel(sid, direction), self._log_time(mono), data)

    def _flush_batches(self) -> None:
        for key in list(self._batches):
            self._flush_batch(key)

    def _driver_clock(self, seg: int, mono: int, value: float) -> None:
        dc = self._dclock
        if dc is not None and (dc[0] != seg or len(dc[2]) >= 256):
            self._flush_dclock()
            dc = None
        if dc is None:
            dc = self._dclock = (seg, mono, [])
        dc[2].append(value)

    def _flush_dclock(self) -> None:
        dc, self._dclock = self._dclock, None
        if dc is not None:
            phase, tick = rf.seg_phase(dc[0])
            body = {"phase": rf.PHASES[phase], "tick": tick, "values": [rf.enc_float(v) for v in dc[2]]}
            self._emit_json(rf.TOPIC_DRIVER_CLOCK, self._log_time(dc[1]), body)

    def _handle(self, item: tuple[Any, ...]) -> None:
        tag, sid, seg, mono = item[0], item[1], item[2], item[3]
        if tag == DCLOCK:
            self._driver_clock(seg, mono, float(item[4]))
            return
        if tag == DCALL:
            self._dcalls.add(item)
            return
        if tag == FOX:  # the Foxglove channels (runtime/record/foxglove_channels.py)
            if self._fox is None:
                self._fox = FoxgloveWriter(self._writer, self.loop.cfg.robot_id)
            n, size = self._fox.handle(item, self._log_time(mono))
            self.messages += n
            self._chunk_pending += size + 47 * n
            return
        if tag in (CAN_RX, SER_RX, SER_IDLE):
            empty = tag == SER_IDLE or (item[4] is None if tag == CAN_RX else not item[4])
            pending = self._pending.pop(sid, None)
            if pending is not None and pending[2] == seg:
                self._input(pending)
            if empty:
                self._pending[sid] = item  # kept only if something follows on this stream in this segment
            else:
                self._input(item)
            return
        if tag in (TICK, END):
            self._pending.clear()  # trailing empty reads of the segment that ends: implied
            if tag == TICK:
                self._flush_dclock()
                self._tick_start[item[4]] = item
                self._tick_mono[item[4]] = mono
                self._tick_mono.pop(item[4] - 64, None)
                # Batches are written when full, or here once older than batch_ms (all of them at the
                # first tick: the start-up is on file before the loop's first output), so a file cut
                # short (power loss) lacks at most the last batch_ms of inputs.
                first = item[4] == 0
                for key in [k for k, b in self._batches.items() if first or mono - b[0] > self.batch_ns]:
                    self._flush_batch(key)
                self._dcalls.at_tick(mono, first)
            else:
                self._emit_tick(self._tick_start.pop(item[4], None), item)
            return
        if tag == ERR and item[5] not in ("send", "write"):
            pending = self._pending.pop(sid, None)
            if pending is not None and pending[2] == seg:
                self._input(pending)
        lt = self._log_time(mono)
        phase, tick = rf.seg_phase(seg)
        phase_name = rf.PHASES[phase]
        if tag == CAN_TX:
            self._add(sid, "tx", mono, _can_item(item[4], phase, tick, 0, None))
        elif tag == SER_TX:
            self._add(
                sid, "tx", mono, rf.SerialItem(rf.KIND_DATA, phase, tick, 0, len(item[4]), "write", item[4])
            )
        elif tag == ERR:
            self._error(item, phase, tick)
        elif tag == EVENT:
            s = self._streams[sid]
            body = {"tick": tick, "phase": phase_name, "stream": s.key, "kind": s.kind, "owner": s.owner}
            body["event"] = item[4]
            if item[4] == "open_failed":
                body["error"] = item[5]
            elif item[5] is not None:
                body["params"] = item[5]
            self._emit_json(rf.TOPIC_TRANSPORT, lt, body)
        elif tag == CMD:
            cmds = [{"name": n, "args": [list(a) for a in args], "source": src} for n, args, src in item[4]]
            body = {"tick": tick, "phase": phase_name, "items": cmds, "estop": item[5]}
            self._emit_json(rf.TOPIC_COMMANDS, lt, body)
        elif tag == CLOCK:
            self._emit_json(rf.TOPIC_CLOCK, lt, {"values_ns": item[4]})
        elif tag == GAP:
            p0, t0 = rf.seg_phase(item[4])
            p1, t1 = rf.seg_phase(item[5])
            body = {
                "first_tick": t0,
                "first_phase": rf.PHASES[p0],
                "last_tick": t1,
                "last_phase": rf.PHASES[p1],
                "dropped": item[6],
                "dropped_total": self.loop.dropped,
            }
            self._emit_json(rf.TOPIC_GAP, lt, body)
        elif tag == CONFIG:
            self._emit_json(rf.TOPIC_CONFIG, lt, item[4])

    def _error(self, item: tuple[Any, ...], phase: int, tick: int) -> None:
        sid, mono, exc, where, extra = item[1], item[3], item[4], item[5], item[6]
        direction = "tx" if where in ("send", "write") else "rx"
        err = json.dumps(rf.error_spec(exc))
        if self._streams[sid].kind == "can":
            ci = (
                _can_item(extra, phase, tick, 0, None)
                if isinstance(extra, can.Message)
                else rf.CanItem(0, phase, tick)
            )
            ci.kind, ci.error = rf.KIND_ERROR, err
            self._add(sid, direction, mono, ci)
        else:
            data = extra if isinstance(extra, bytes) else b""
            self._add(sid, direction, mono, rf.SerialItem(rf.KIND_ERROR, phase, tick, 0, 0, where, data, err))

    def _input(self, item: tuple[Any, ...]) -> None:
        tag, sid, seg, mono = item[0], item[1], item[2], item[3]
        phase, tick = rf.seg_phase(seg)
        if tag == CAN_RX:
            msg, timeout = item[4], item[5]
            t_us = -1 if timeout is None else round(float(timeout) * 1e6)
            if msg is None:
                ci = rf.CanItem(rf.KIND_NONE, phase, tick, timeout_us=t_us)
            else:
                ci = _can_item(msg, phase, tick, t_us, self._log_time(mono))
            self._add(sid, "rx", mono, ci)
        elif tag == SER_IDLE:
            self._add(sid, "rx", mono, rf.SerialItem(rf.KIND_EMPTY, phase, tick, 0, 0, "in_waiting"))
        else:
            data = bytes(item[4])
            kind = rf.KIND_DATA if data else rf.KIND_EMPTY
            self._add(sid, "rx", mono, rf.SerialItem(kind, phase, tick, 0, item[5], "read", data))

    def _emit_tick(self, start: tuple[Any, ...] | None, end: tuple[Any, ...] | None) -> None:
        assert start is not None or end is not None
        k, t_ns, slept, now_s, streak, missed = -1, 0, 0, math.nan, 0, 0
        tau_r = tau_l = math.nan
        state = ""
        mono = 0
        if start is not None:
            _, _, _, mono, k, t_ns, slept, now_s, streak, missed = start
        if end is not None:
            _, _, _, mono_end, k, tau_r, tau_l, state = end
            mono = mono or mono_end
            self.ticks += 1
        msg = rf.TickMsg(k, t_ns, slept, now_s, streak, missed, tau_r, tau_l, state, end is not None)
        self.add_message(self._channel(rf.TOPIC_TICKS), self._log_time(mono), rf.encode_tick(msg))


def _can_item(msg: can.Message, phase: int, tick: int, timeout_us: int, rx_wall_ns: int | None) -> rf.CanItem:
    flags = (
        (rf.F_EXT if msg.is_extended_id else 0)
        | (rf.F_RTR if msg.is_remote_frame else 0)
        | (rf.F_ERR if msg.is_error_frame else 0)
        | (0 if msg.is_rx else rf.F_TX_ECHO)
    )
    if msg.is_fd:
        flags |= (
            rf.F_FD | (rf.F_BRS if msg.bitrate_switch else 0) | (rf.F_ESI if msg.error_state_indicator else 0)
        )
    data = bytes(msg.data)
    age = rf.NO_AGE
    ts = msg.timestamp
    if rx_wall_ns is not None and ts and math.isfinite(ts):
        age = max(-(2**31) + 1, min(2**31 - 1, round(rx_wall_ns / 1000 - ts * 1e6)))
    return rf.CanItem(
        rf.KIND_FRAME, phase, tick, 0, msg.arbitration_id, flags, msg.dlc, data, age, timeout_us
    )
