"""``wmr run --record FILE``: every driver input as it arrived, and every tick's outputs, in one MCAP file.

What is recorded (docs/replay.md has the layout and how to read it in Foxglove):

- every frame a CAN bus returned from ``recv()`` and every frame ``send()`` passed (``/can/<stream>/rx``,
  ``/can/<stream>/tx``), every chunk of bytes a serial port returned from ``read()`` and every
  ``write()`` (``/serial/<stream>/rx``, ``/serial/<stream>/tx``), each with its receive time and the
  tick (or phase) it arrived in; a ``recv()`` that returned nothing and an empty ``read()`` are
  recorded too where they matter to the driver's control flow (see "Empty reads" below), and so are
  the exceptions the libraries raised (a replay raises them again at the same call);
- opens and closes of the buses and ports (``/transport``), operator commands as the loop took them
  (``/commands``), the loop clock's values before the first tick (``/clock/startup``);
- each tick's start (its clock value, ``now_s``, the overrun streak and missed ticks the safety
  stage sees) and outputs (torques, safety state): ``/ticks``;
- the configuration: the YAML text (attachment ``config.yaml`` and ``/config``), the software version,
  the robot id, and the effective settings of every driver as they were built (an emulated robot's
  virtual bus and pseudo-terminals included): ``/config`` and the ``wmr`` metadata record.

A *stream* is one opened bus or port, named after the driver that opened it (``cia402``,
``sensorboard``, ``stargazer``, ``witmotion_imu``; ``-2``, ``-3`` ... when the same driver opens
again): channel and port names change from run to run, the drivers and their order do not.

*Phases.* Inputs before the loop's first tick (driver ``open()``, the start-up wait, ``activate()``)
are the ``startup`` phase; inputs between the start and the end of tick k are ``tick`` k; inputs
after the end of tick k and before the start of tick k + 1 are ``after`` k (the shutdown
conversation is ``after`` the last tick).

*Empty reads.* A ``recv()`` that returned None (or a ``read()`` that returned no bytes) is recorded
unless it was the last call on its stream in its phase or tick: a replay returns nothing once a
tick's recorded inputs are used up, so the trailing one is implied; the ones in between (a blocking
wait that timed out in ``open()``, then a frame) are not.

*Never blocking the loop.* The loop side only appends a tuple to a bounded deque (no encoding, no
I/O, no lock). A writer thread encodes (runtime/record/format.py: ROS 1 messages and JSON, which
Foxglove decodes from the schemas in the file) and writes (zstd chunks). It works while the loop
sleeps: the loop's ``sleep_until`` is wrapped to tell it the next deadline, and it stops
``margin_us`` before it, so it does not hold the GIL when the loop wakes; before the first tick and
when the loop has not slept for a while (``open()``, ``activate()``), it runs in short bursts. When the deque is full, inputs are dropped and counted,
and a gap marker (``/recorder/gap``: first and last tick of the gap, how many) is written where
they were lost: a replay compares only what precedes the first gap.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import can
from wmr.drivers.transport import SerialLike, TransportFactory, get_transport_factory, transport_factory
from wmr.runtime.loop.clock import sleep_until_ns
from wmr.runtime.record import format as rf

if TYPE_CHECKING:
    from wmr.runtime.config.runtime_config import RuntimeConfig
    from wmr.runtime.loop.commands import Command
    from wmr.runtime.loop.runtime import Runtime


def enc_float(x: float) -> float | str:
    """JSON for a float: finite ones as numbers (Python's repr round-trips exactly), the rest as text."""
    if math.isfinite(x):
        return x
    return "nan" if x != x else ("inf" if x > 0 else "-inf")


def jsonable(value: Any) -> Any:
    """Settings and kwargs as JSON (tuples become lists, non-finite floats text, unknown objects repr)."""
    if isinstance(value, bool | int | str) or value is None:
        return value
    if isinstance(value, float):
        return enc_float(value)
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return jsonable(dataclasses.asdict(value))
    return repr(value)


# ---------------------------------------------------------------------------------------- items

# Loop-side items: tuples, tag first (ints: cheap), encoded by the writer thread only.
_CAN_RX, _CAN_TX, _SER_RX, _SER_TX, _ERR, _EVENT, _TICK, _END, _CMD, _CLOCK, _GAP, _CONFIG = range(12)

_mono = time.monotonic_ns


@dataclasses.dataclass(slots=True)
class _Stream:
    sid: int
    kind: str  # "can" | "serial"
    key: str
    owner: str
    params: dict[str, Any]


@dataclasses.dataclass(slots=True)
class RecordingSummary:
    path: str
    messages: int
    bytes: int
    dropped: int
    gaps: int
    ticks: int
    error: str = ""

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def text(self) -> str:
        s = (
            f"recording {self.path}: {self.messages} messages, {self.bytes} bytes, {self.ticks} ticks, "
            f"{self.dropped} inputs dropped in {self.gaps} gap(s)"
        )
        return s + (f"; FAILED: {self.error}" if self.error else "")


def error_spec(exc: BaseException) -> dict[str, Any]:
    """An exception as JSON, enough to raise an equivalent one in a replay."""
    args = [a if isinstance(a, str | int | float | bool) or a is None else repr(a) for a in exc.args]
    spec: dict[str, Any] = {"type": type(exc).__name__, "module": type(exc).__module__, "args": args}
    spec["text"] = str(exc)
    code = getattr(exc, "error_code", None)
    if isinstance(code, int):
        spec["error_code"] = code
    eno = getattr(exc, "errno", None)
    if isinstance(eno, int):
        spec["errno"] = eno
    return spec


def _config_text(cfg: RuntimeConfig) -> str:
    try:
        return Path(cfg.source).read_text(encoding="utf-8")
    except OSError:
        return ""


def driver_snapshot(rt: Runtime | None, cfg: RuntimeConfig) -> dict[str, Any]:
    """The drivers as built (kind -> backend, seed, settings): the runtime's objects when it has them."""
    from wmr.drivers import registry

    out: dict[str, Any] = {}
    ds = rt.drivers if rt is not None else None
    for kind, dcfg in cfg.drivers.items():
        backend, settings = dcfg.backend, dcfg.settings
        d = getattr(ds, kind, None) if ds is not None else None
        if d is not None:
            cls_path = f"{type(d).__module__}:{type(d).__qualname__}"
            for (k, b), (drv_path, _) in registry.BACKENDS.items():
                if k == kind and drv_path == cls_path:
                    backend = b
                    settings = getattr(d, "settings", settings)
                    break
        out[kind] = {"backend": backend, "seed": dcfg.seed, "settings": jsonable(settings)}
    return out


# ---------------------------------------------------------------------------------------- wrappers


class RecordingCanBus(can.BusABC):
    """A python-can bus that records what passes (recv, send), then hands it on unchanged."""

    def __init__(self, inner: can.BusABC, rec: Recorder, sid: int) -> None:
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
            rec.put((_ERR, self._sid, rec.seg, _mono(), exc, "recv", None))
            raise
        rec.put((_CAN_RX, self._sid, rec.seg, _mono(), msg, timeout))
        return msg

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        rec = self._rec
        try:
            self.inner.send(msg, timeout)
        except can.CanError as exc:
            rec.put((_ERR, self._sid, rec.seg, _mono(), exc, "send", msg))
            raise
        rec.put((_CAN_TX, self._sid, rec.seg, _mono(), msg, timeout))

    def _apply_filters(self, filters: Any) -> None:
        if self._inner is not None:
            self._inner.set_filters(filters)
            self._rec.put((_EVENT, self._sid, self._rec.seg, _mono(), "set_filters", jsonable(filters)))

    def shutdown(self) -> None:
        try:
            if self._inner is not None:
                self._inner.shutdown()
        finally:
            self._rec.put((_EVENT, self._sid, self._rec.seg, _mono(), "close", None))
            super().shutdown()


class RecordingSerial:
    """A serial port that records what passes (in_waiting errors, read, write), then hands it on."""

    def __init__(self, inner: SerialLike, rec: Recorder, sid: int) -> None:
        self._inner = inner
        self._rec = rec
        self._sid = sid

    @property
    def in_waiting(self) -> int:
        try:
            return self._inner.in_waiting
        except OSError as exc:
            rec = self._rec
            rec.put((_ERR, self._sid, rec.seg, _mono(), exc, "in_waiting", None))
            raise

    def read(self, size: int = 1) -> bytes:
        rec = self._rec
        try:
            data = self._inner.read(size)
        except OSError as exc:
            rec.put((_ERR, self._sid, rec.seg, _mono(), exc, "read", None))
            raise
        rec.put((_SER_RX, self._sid, rec.seg, _mono(), data, size))
        return data

    def write(self, data: bytes) -> int | None:
        rec = self._rec
        try:
            n = self._inner.write(data)
        except OSError as exc:
            rec.put((_ERR, self._sid, rec.seg, _mono(), exc, "write", bytes(data)))
            raise
        rec.put((_SER_TX, self._sid, rec.seg, _mono(), bytes(data), None))
        return n

    def flush(self) -> None:
        self._inner.flush()

    def reset_input_buffer(self) -> None:
        self._inner.reset_input_buffer()
        self._rec.put((_EVENT, self._sid, self._rec.seg, _mono(), "reset_input_buffer", None))

    def close(self) -> None:
        try:
            self._inner.close()
        finally:
            self._rec.put((_EVENT, self._sid, self._rec.seg, _mono(), "close", None))

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


class RecordingTransportFactory(TransportFactory):
    """Opens through ``inner`` (the real devices by default) and wraps what it opened."""

    def __init__(self, rec: Recorder, inner: TransportFactory | None = None) -> None:
        self._rec = rec
        self._inner = inner if inner is not None else get_transport_factory()

    def open_can_bus(self, interface: str, channel: str, *, owner: str = "", **kwargs: Any) -> can.BusABC:
        rec = self._rec
        params = {"interface": interface, "channel": channel, **jsonable(kwargs)}
        sid = rec.new_stream("can", owner or f"{interface}-{channel}", params)
        try:
            bus = self._inner.open_can_bus(interface, channel, owner=owner, **kwargs)
        except BaseException as exc:
            rec.put((_EVENT, sid, rec.seg, _mono(), "open_failed", error_spec(exc)))
            raise
        rec.put((_EVENT, sid, rec.seg, _mono(), "open", params))
        return RecordingCanBus(bus, rec, sid)

    def open_serial(self, port: str, baudrate: int, *, owner: str = "", **kwargs: Any) -> SerialLike:
        rec = self._rec
        params = {"port": port, "baudrate": baudrate, **jsonable(kwargs)}
        sid = rec.new_stream("serial", owner or Path(port).name, params)
        try:
            ser = self._inner.open_serial(port, baudrate, owner=owner, **kwargs)
        except BaseException as exc:
            rec.put((_EVENT, sid, rec.seg, _mono(), "open_failed", error_spec(exc)))
            raise
        rec.put((_EVENT, sid, rec.seg, _mono(), "open", params))
        return RecordingSerial(ser, rec, sid)


# ---------------------------------------------------------------------------------------- recorder


class Recorder:
    """Records one run into an MCAP file (see the module doc). Create it, ``attach(runtime)``, install
    ``factory`` (``wmr.drivers.transport.transport_factory``) around ``runtime.run()``, then ``close()``.

    ``buffer_items`` bounds the deque between the loop and the writer thread; ``margin_us`` is how long
    before the loop's next deadline the writer stops; ``chunk_bytes`` the uncompressed chunk size.
    ``realtime=False`` lets the writer run whenever it likes (replays, tests on a virtual clock).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        cfg: RuntimeConfig,
        *,
        buffer_items: int = 65536,
        margin_us: float = 300.0,
        chunk_bytes: int = 65536,
        batch_ms: float = 20.0,
        realtime: bool = True,
        config_text: str | None = None,
        inner_factory: TransportFactory | None = None,
    ) -> None:
        from mcap.writer import CompressionType, Writer
        from wmr.runtime import __version__

        if buffer_items < 1:
            raise ValueError("buffer_items must be >= 1")
        self.path = str(path)
        self.cfg = cfg
        self.version = __version__
        self.config_text = config_text if config_text is not None else _config_text(cfg)
        self._file: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 (closed by the writer thread)
        # Data-section CRC on: a reader finds a changed byte anywhere, not only inside the chunks.
        self._writer = Writer(
            self._file, chunk_size=1 << 40, compression=CompressionType.ZSTD, enable_data_crcs=True
        )
        self.q: deque[tuple[Any, ...]] = deque()
        self.cap = buffer_items
        self.seg = rf.SEG_STARTUP
        self.dropped = 0
        self.gaps = 0
        self._gap_n = 0
        self._gap_first_seg = 0
        self._gap_last_seg = 0
        self._clock_log: list[int] | None = []
        self._last_clock = 0
        self._inner_clock: Callable[[], int] = _mono
        self._inner_sleep: Callable[[int], None] = sleep_until_ns
        self._sleep_deadline = 0
        self._slept = 0  # deadline of the last sleep since the end of the previous tick (0: none)
        self._realtime = realtime
        self._margin_ns = int(margin_us * 1000)
        self._chunk_target = chunk_bytes
        self._kick = threading.Event()
        self._closing = False
        self._closed = False
        self._streams: list[_Stream] = []
        self._owner_counts: dict[str, int] = {}
        self._runtime: Runtime | None = None
        self._config_sent = False
        self._ticks = 0
        self.messages = 0
        self.error = ""
        self._end: dict[str, Any] = {}
        self.factory = RecordingTransportFactory(self, inner_factory)
        self._mono0 = _mono()
        self._wall0 = time.time_ns()
        self._thread = threading.Thread(target=self._run_writer, name="wmr-recorder", daemon=True)
        # writer-thread state
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._pending: dict[int, tuple[Any, ...]] = {}
        self._tick_start: dict[int, tuple[Any, ...]] = {}
        self._batches: dict[tuple[int, str], tuple[int, list[Any]]] = {}
        self._batch_ns = int(batch_ms * 1e6)
        self._tick_mono: dict[int, int] = {}
        self._chunk_pending = 0
        self.failed = False
        self.paused = False  # benchmarks: the writer waits (the loop side timed alone)
        self.late_steps = 0  # writer steps that ended more than 50 us past their window (diagnostics)
        self.late_max_ns = 0
        self._thread.start()

    # ------------------------------------------------------------------ wiring

    def transports(self) -> contextlib.AbstractContextManager[TransportFactory]:
        """``with recorder.transports(): runtime.run()``: every bus and port opened is recorded."""
        return transport_factory(self.factory)

    def attach(self, runtime: Runtime) -> None:
        """Tick hook (start) and observer (end), clock and sleep wrappers, commands as taken."""
        self._runtime = runtime
        self._inner_clock = runtime.clock
        self._inner_sleep = runtime.sleep_until
        runtime.clock = self.clock
        runtime.sleep_until = self.sleep_until
        runtime.hooks.append(self.on_tick_start)
        runtime.tick_observers.append(self.on_tick)
        box = runtime.commands
        inner_take = box.take

        def take() -> tuple[list[Command], bool]:
            items, estop = inner_take()
            if items or estop:
                self.put((_CMD, 0, self.seg, _mono(), [(c.name, c.args, c.source) for c in items], estop))
            return items, estop

        setattr(box, "take", take)  # noqa: B010 (the instance's method: whoever holds the box keeps it)

    def clock(self) -> int:
        t = self._inner_clock()
        self._last_clock = t
        log = self._clock_log
        if log is not None:
            log.append(t)
        return t

    def sleep_until(self, deadline_ns: int) -> None:
        self._sleep_deadline = self._slept = deadline_ns
        self._kick.set()
        self._inner_sleep(deadline_ns)

    def on_tick_start(self, runtime: Runtime, now_s: float) -> None:
        """Tick hook (start of every tick): the tick's clock, sleep, overrun streak, missed ticks."""
        st = runtime.stats
        k = st.ticks
        self.seg = 2 * k + 1
        slept, self._slept = self._slept, 0
        log = self._clock_log
        if log is not None:
            self._clock_log = None
            self.snapshot_config()
            self.put((_CLOCK, 0, rf.SEG_STARTUP, _mono(), log))
        tick = (
            _TICK,
            0,
            self.seg,
            _mono(),
            k,
            self._last_clock,
            slept,
            now_s,
            st.overrun_streak,
            st.missed_ticks,
        )
        self.put(tick)

    def on_tick(self, tick: int, now_s: float, tau_r: float, tau_l: float, state: str) -> None:
        """Tick observer (end of every tick): the outputs."""
        self.put((_END, 0, self.seg, _mono(), tick, tau_r, tau_l, state))
        self.seg = 2 * tick + 2

    def new_stream(self, kind: str, owner: str, params: dict[str, Any]) -> int:
        self.snapshot_config()
        n = self._owner_counts.get(owner, 0) + 1
        self._owner_counts[owner] = n
        key = owner if n == 1 else f"{owner}-{n}"
        key = "".join(c if c.isalnum() or c in "_-." else "_" for c in key)
        sid = len(self._streams)
        self._streams.append(_Stream(sid, kind, key, owner, params))
        return sid

    def snapshot_config(self, force: bool = False) -> None:
        """The configuration and the drivers as built, once (at the first open, tick or close)."""
        if self._config_sent:
            return
        rt = self._runtime
        if rt is not None and rt.drivers is None and not force:
            return  # not built yet: wait for the first open
        self._config_sent = True
        cfg = self.cfg
        body = {
            "format": rf.FORMAT,
            "format_version": rf.FORMAT_VERSION,
            "version": self.version,
            "robot_id": cfg.robot_id,
            "source": cfg.source,
            "rate_hz": cfg.loop.rate_hz,
            "simulated": cfg.sim is not None,
            "devices": cfg.sim.devices if cfg.sim is not None else "real",
            "yaml": self.config_text,
            "drivers": driver_snapshot(rt, cfg),
            "batch_ms": self._batch_ns / 1e6,
            "python": sys.version.split()[0],
        }
        self.put((_CONFIG, 0, self.seg, _mono(), body))

    # ------------------------------------------------------------------ the loop side

    def put(self, item: tuple[Any, ...]) -> None:
        """Append for the writer; never blocks. Full: count the drop, remember the gap."""
        q = self.q
        if len(q) < self.cap and not self._closed:
            if self._gap_n:
                q.append((_GAP, 0, self.seg, _mono(), self._gap_first_seg, self._gap_last_seg, self._gap_n))
                self._gap_n = 0
            q.append(item)
            return
        self.dropped += 1
        if not self._gap_n:
            self.gaps += 1
            self._gap_first_seg = self.seg
        self._gap_n += 1
        self._gap_last_seg = self.seg

    # ------------------------------------------------------------------ closing

    def close(self, reason: str = "", error: str = "", timeout_s: float = 30.0) -> RecordingSummary:
        """Write what is buffered, the summary and the MCAP footer; join the writer. Idempotent."""
        if not self._closed:
            self.snapshot_config(force=True)
            if self._clock_log is not None:  # no tick ran (start-up failed): keep the clock anyway
                log, self._clock_log = self._clock_log, None
                self.put((_CLOCK, 0, rf.SEG_STARTUP, _mono(), log))
            if self._gap_n:
                self.q.append(
                    (_GAP, 0, self.seg, _mono(), self._gap_first_seg, self._gap_last_seg, self._gap_n)
                )
                self._gap_n = 0
            self._end = {"reason": reason, "error": error}
            self._closed = True
            self._closing = True
            self._kick.set()
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                self.error = self.error or f"the writer did not finish within {timeout_s:g} s (disk stalled?)"
        try:
            size = os.path.getsize(self.path)
        except OSError:
            size = 0
        return RecordingSummary(
            self.path, self.messages, size, self.dropped, self.gaps, self._ticks, self.error
        )

    # ------------------------------------------------------------------ the writer thread

    def _run_writer(self) -> None:
        try:
            self._start_file()
            q = self.q
            while True:
                self._kick.wait(0.005)
                self._kick.clear()
                closing = self._closing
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
        stop = self._sleep_deadline - self._margin_ns
        if stop > now:
            return stop  # the loop sleeps until its deadline
        if now - self._sleep_deadline > 100_000_000:
            # Not sleeping for 100 ms: before the first tick (open, the start-up wait) short bursts;
            # in the loop (a blocking activate(), or an overloaded loop) very short ones.
            return now + (2_000_000 if self._clock_log is not None else 200_000)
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
        w.start(profile="", library=f"wmr-runtime {self.version}")
        for name, text in rf.ROS1_SCHEMAS.items():
            self._schemas[name] = w.register_schema(name, "ros1msg", text.encode())
        for name, schema in rf.JSON_SCHEMAS.items():
            self._schemas[name] = w.register_schema(name, "jsonschema", json.dumps(schema).encode())
        cfg = self.cfg
        w.add_metadata(
            "wmr",
            {
                "format": rf.FORMAT,
                "format_version": str(rf.FORMAT_VERSION),
                "version": self.version,
                "robot_id": cfg.robot_id,
                "rate_hz": repr(cfg.loop.rate_hz),
                "config_source": cfg.source,
                "created_unix_ns": str(self._wall0),
            },
        )
        if self.config_text:
            w.add_attachment(
                self._wall0, self._wall0, "config.yaml", "application/yaml", self.config_text.encode()
            )

    def _finish_file(self) -> None:
        self._pending.clear()
        self._flush_batches()
        for k in sorted(self._tick_start):
            self._emit_tick(self._tick_start.pop(k), None)
        end = dict(self._end)
        end.update(
            {
                "messages": self.messages,
                "dropped": self.dropped,
                "gaps": self.gaps,
                "ticks": self._ticks,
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

    def _add_message(self, channel: int, log_time: int, data: bytes) -> None:
        self._writer.add_message(channel, log_time, data, log_time, 0)
        self.messages += 1
        self._chunk_pending += len(data) + 47  # record header and message index entry

    def _emit_json(self, topic: str, log_time: int, body: dict[str, Any]) -> None:
        data = json.dumps(body, separators=(",", ":"), allow_nan=False).encode()
        self._add_message(self._channel(topic), log_time, data)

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
        if b is not None and (len(b[1]) >= 128 or mono - b[0] > self._batch_ns):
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
        self._add_message(self._stream_channel(sid, direction), self._log_time(mono), data)

    def _flush_batches(self) -> None:
        for key in list(self._batches):
            self._flush_batch(key)

    def _handle(self, item: tuple[Any, ...]) -> None:
        tag, sid, seg, mono = item[0], item[1], item[2], item[3]
        if tag in (_CAN_RX, _SER_RX):
            empty = item[4] is None if tag == _CAN_RX else not item[4]
            pending = self._pending.pop(sid, None)
            if pending is not None and pending[2] == seg:
                self._input(pending)
            if empty:
                self._pending[sid] = item  # kept only if something follows on this stream in this segment
            else:
                self._input(item)
            return
        if tag in (_TICK, _END):
            self._pending.clear()  # trailing empty reads of the segment that ends: implied
            if tag == _TICK:
                self._tick_start[item[4]] = item
                self._tick_mono[item[4]] = mono
                self._tick_mono.pop(item[4] - 64, None)
                # Batches are written when full, or here once older than batch_ms (all of them at the
                # first tick: the start-up is on file before the loop's first output), so a file cut
                # short (power loss) lacks at most the last batch_ms of inputs.
                first = item[4] == 0
                for key in [k for k, b in self._batches.items() if first or mono - b[0] > self._batch_ns]:
                    self._flush_batch(key)
            else:
                self._emit_tick(self._tick_start.pop(item[4], None), item)
            return
        if tag == _ERR and item[5] not in ("send", "write"):
            pending = self._pending.pop(sid, None)
            if pending is not None and pending[2] == seg:
                self._input(pending)
        lt = self._log_time(mono)
        phase, tick = rf.seg_phase(seg)
        phase_name = rf.PHASES[phase]
        if tag == _CAN_TX:
            self._add(sid, "tx", mono, _can_item(item[4], phase, tick, 0, None))
        elif tag == _SER_TX:
            self._add(
                sid, "tx", mono, rf.SerialItem(rf.KIND_DATA, phase, tick, 0, len(item[4]), "write", item[4])
            )
        elif tag == _ERR:
            self._error(item, phase, tick)
        elif tag == _EVENT:
            s = self._streams[sid]
            body = {"tick": tick, "phase": phase_name, "stream": s.key, "kind": s.kind, "owner": s.owner}
            body["event"] = item[4]
            if item[4] == "open_failed":
                body["error"] = item[5]
            elif item[5] is not None:
                body["params"] = item[5]
            self._emit_json(rf.TOPIC_TRANSPORT, lt, body)
        elif tag == _CMD:
            cmds = [{"name": n, "args": [list(a) for a in args], "source": src} for n, args, src in item[4]]
            body = {"tick": tick, "phase": phase_name, "items": cmds, "estop": item[5]}
            self._emit_json(rf.TOPIC_COMMANDS, lt, body)
        elif tag == _CLOCK:
            self._emit_json(rf.TOPIC_CLOCK, lt, {"values_ns": item[4]})
        elif tag == _GAP:
            p0, t0 = rf.seg_phase(item[4])
            p1, t1 = rf.seg_phase(item[5])
            body = {
                "first_tick": t0,
                "first_phase": rf.PHASES[p0],
                "last_tick": t1,
                "last_phase": rf.PHASES[p1],
                "dropped": item[6],
                "dropped_total": self.dropped,
            }
            self._emit_json(rf.TOPIC_GAP, lt, body)
        elif tag == _CONFIG:
            self._emit_json(rf.TOPIC_CONFIG, lt, item[4])

    def _error(self, item: tuple[Any, ...], phase: int, tick: int) -> None:
        sid, mono, exc, where, extra = item[1], item[3], item[4], item[5], item[6]
        direction = "tx" if where in ("send", "write") else "rx"
        err = json.dumps(error_spec(exc))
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
        if tag == _CAN_RX:
            msg, timeout = item[4], item[5]
            t_us = -1 if timeout is None else round(float(timeout) * 1e6)
            if msg is None:
                ci = rf.CanItem(rf.KIND_NONE, phase, tick, timeout_us=t_us)
            else:
                ci = _can_item(msg, phase, tick, t_us, self._log_time(mono))
            self._add(sid, "rx", mono, ci)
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
            self._ticks += 1
        msg = rf.TickMsg(k, t_ns, slept, now_s, streak, missed, tau_r, tau_l, state, end is not None)
        self._add_message(self._channel(rf.TOPIC_TICKS), self._log_time(mono), rf.encode_tick(msg))


def _can_item(msg: can.Message, phase: int, tick: int, timeout_us: int, rx_wall_ns: int | None) -> rf.CanItem:
    flags = 0
    if msg.is_extended_id:
        flags |= rf.F_EXT
    if msg.is_remote_frame:
        flags |= rf.F_RTR
    if msg.is_error_frame:
        flags |= rf.F_ERR
    if msg.is_fd:
        flags |= rf.F_FD
        if msg.bitrate_switch:
            flags |= rf.F_BRS
        if msg.error_state_indicator:
            flags |= rf.F_ESI
    if not msg.is_rx:
        flags |= rf.F_TX_ECHO
    data = bytes(msg.data)
    age = rf.NO_AGE
    ts = msg.timestamp
    if rx_wall_ns is not None and ts and math.isfinite(ts):
        age = max(-(2**31) + 1, min(2**31 - 1, round(rx_wall_ns / 1000 - ts * 1e6)))
    return rf.CanItem(
        rf.KIND_FRAME, phase, tick, 0, msg.arbitration_id, flags, msg.dlc, data, age, timeout_us
    )


def start_recording(
    path: str | os.PathLike[str], cfg: RuntimeConfig, runtime: Runtime, **kwargs: Any
) -> Recorder:
    """A recorder writing to ``path``, attached to ``runtime`` (``wmr run --record``).

    ValueError when there is nothing to record: fake drivers read the simulated plant, not a device."""
    if cfg.sim is not None and cfg.sim.devices == "fake":
        raise ValueError(
            "the fake drivers read the simulated plant directly: there is no device input to record "
            "(record the robot, or the emulated robot: sim.devices: emulated)"
        )
    rec = Recorder(path, cfg, **kwargs)
    rec.attach(runtime)
    return rec
