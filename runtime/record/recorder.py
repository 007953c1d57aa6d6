"""``wmr run --record FILE``: every driver input as it arrived, and every tick's outputs, in one MCAP file.

What is recorded (docs/replay.md has the layout and how to read it in Foxglove):

- every frame a CAN bus returned from ``recv()`` and every frame ``send()`` passed (``/can/<stream>/rx``,
  ``/can/<stream>/tx``), every chunk of bytes a serial port returned from ``read()`` and every
  ``write()`` (``/serial/<stream>/rx``, ``/serial/<stream>/tx``), each with its receive time and the
  tick (or phase) it arrived in; a ``recv()`` that returned nothing and an empty ``read()`` are
  recorded too where they matter to the driver's control flow (see "Empty reads" below), and so are
  the exceptions the libraries raised (a replay raises them again at the same call);
- opens and closes of the buses and ports (``/transport``), operator commands as the loop took them
  (``/commands``), the loop clock's values before the first tick (``/clock/startup``), the values of
  the drivers' own clock (``TransportFactory.monotonic``: their blocking phases' deadlines) in call
  order per segment (``/clock/drivers``);
- each tick's start (its clock value, ``now_s``, the overrun streak and missed ticks the safety
  stage sees) and outputs (torques, safety state): ``/ticks``;
- the configuration: the YAML text (attachment ``config.yaml`` and ``/config``), the software version,
  the robot id, and the effective settings of every driver as they were built (an emulated robot's
  virtual bus and pseudo-terminals included): ``/config`` and the ``wmr`` metadata record.

*Fake drivers* (the default configuration) read the simulated plant: they have no bus or port. A
run on them is recorded at the driver interface instead (``Recorder.kind``, the ``/config`` key
``recording_kind``): each device kind's readings as the loop received them from its interface
methods, and the calls that matter for the outputs (torques written, quick stops, resets ...),
on ``/drivers/<kind>/rx`` and ``/tx`` (runtime/record/record_drivers.py, driver_calls.py).

A *stream* is one opened bus or port, named after the driver that opened it (``cia402``,
``sensorboard``, ``stargazer``, ``witmotion_imu``; ``-2``, ``-3`` ... when the same driver opens
again): channel and port names change from run to run, the drivers and their order do not.

*Phases.* Inputs before the loop's first tick (driver ``open()``, the start-up wait, ``activate()``)
are the ``startup`` phase; inputs between the start and the end of tick k are ``tick`` k; inputs
after the end of tick k and before the start of tick k + 1 are ``after`` k (the shutdown
conversation is ``after`` the last tick).

*Empty reads.* A ``recv()`` that returned None (or a ``read()`` that returned no bytes) is recorded
unless it was the last call on its stream in its phase or tick: a replay returns nothing once a
segment's recorded inputs are used up. So is a serial ``in_waiting`` that returned 0 with no
``read()`` after it (``where: in_waiting``; a WitMotion poll that found nothing): in a segment of many
polls (the start-up), a replay hands each recorded read to the poll that took it, not to the first.

*Never blocking the loop.* The loop side (this module, and the transport wrappers of
runtime/record/record_transport.py) only appends a tuple to a bounded deque (runtime/record/items.py:
no encoding, no I/O, no lock). A writer thread (runtime/record/writer.py) encodes and writes, while
the loop sleeps. When the deque is full, inputs are dropped and counted, and a gap marker
(``/recorder/gap``: first and last tick of the gap, how many) is written where they were lost: a
replay compares only what precedes the first gap.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
from collections import deque
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from wmr.drivers.transport import TransportFactory
from wmr.runtime.loop.clock import monotonic_ns, sleep_until_ns
from wmr.runtime.loop.commands import Command, CommandBox
from wmr.runtime.loop.ports import Ports, TickHook, TickObserver
from wmr.runtime.record import format as rf
from wmr.runtime.record.driver_calls import DRIVER_INTERFACE, RECORDING_KIND, TRANSPORT
from wmr.runtime.record.foxglove_channels import FoxgloveTap
from wmr.runtime.record.items import CLOCK, CMD, CONFIG, END, GAP, TICK, StreamInfo
from wmr.runtime.record.record_transport import RecordingTransportFactory
from wmr.runtime.record.writer import RecordWriter

if TYPE_CHECKING:
    from wmr.drivers.devices import Devices
    from wmr.drivers.interfaces import DriverSet
    from wmr.runtime.config.runtime_config import RuntimeConfig
    from wmr.runtime.loop.runtime import Runtime
    from wmr.runtime.record.record_drivers import RecordedDrivers

_mono = time.monotonic_ns


@dataclasses.dataclass(slots=True)
class RecordingSummary:
    path: str
    messages: int
    bytes: int
    dropped: int
    gaps: int
    ticks: int
    error: str = ""
    kind: str = TRANSPORT  # what was recorded: the buses and ports, or the driver interface (fakes)

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def text(self) -> str:
        what = " (at the driver interface)" if self.kind == DRIVER_INTERFACE else ""
        s = (
            f"recording {self.path}{what}: {self.messages} messages, {self.bytes} bytes, {self.ticks} ticks, "
            f"{self.dropped} inputs dropped in {self.gaps} gap(s)"
        )
        return s + (f"; FAILED: {self.error}" if self.error else "")


def _config_text(cfg: RuntimeConfig) -> str:
    try:
        return Path(cfg.source).read_text(encoding="utf-8")
    except OSError:
        return ""


def driver_snapshot(ds: DriverSet | None, cfg: RuntimeConfig) -> dict[str, Any]:
    """The drivers as built (kind -> backend, seed, settings): the driver objects when there are any."""
    from wmr.drivers import registry

    out: dict[str, Any] = {}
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
        out[kind] = {"backend": backend, "seed": dcfg.seed, "settings": rf.jsonable(settings)}
    return out


class Recorder:
    """Records one run into an MCAP file (see the module doc). Create it, run a Runtime on its
    ``ports()``, then ``close()``.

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
        from wmr.runtime import __version__

        if buffer_items < 1:
            raise ValueError("buffer_items must be >= 1")
        self.path = str(path)
        self.cfg = cfg
        self.version = __version__
        self.config_text = config_text if config_text is not None else _config_text(cfg)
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
        self._slept = 0  # deadline of the last sleep since the end of the previous tick (0: none)
        self._closed = False
        self.streams: list[StreamInfo] = []
        self._owner_counts: dict[str, int] = {}
        self._drivers: DriverSet | None = None
        self._awaiting_devices = False  # ports() built: the config snapshot waits for the devices
        self._config_sent = False
        self.end: dict[str, Any] = {}  # how the run ended (close): the summary's reason and error
        # Fake drivers have no bus or port: their interface calls are recorded (record_drivers.py).
        fakes = any(d.backend == "fake" for d in cfg.drivers.values())
        self.kind = DRIVER_INTERFACE if fakes else TRANSPORT
        self._interface: RecordedDrivers | None = None
        self.factory = RecordingTransportFactory(self, inner_factory)
        self.foxglove = FoxgloveTap(self.q, self.cap, cfg)  # the Foxglove channels (foxglove_channels.py)
        self.writer = RecordWriter(
            self,
            self.path,
            realtime=realtime,
            margin_us=margin_us,
            chunk_bytes=chunk_bytes,
            batch_ms=batch_ms,
        )
        self.writer.thread.start()

    @property
    def in_startup(self) -> bool:
        """Before the first tick (the loop clock's values are still being kept)."""
        return self._clock_log is not None

    # ------------------------------------------------------------------ wiring

    def ports(
        self,
        *,
        transports: TransportFactory | None = None,
        commands: CommandBox | None = None,
        clock: Callable[[], int] = monotonic_ns,
        sleep_until: Callable[[int], None] = sleep_until_ns,
        tick_hooks: Sequence[TickHook] = (),
        tick_observers: Sequence[TickObserver] = (),
        make_devices: Callable[[], Devices] | None = None,
        **kwargs: Any,
    ) -> Ports:
        """The ports of the recorded run of ``cfg``: its devices opened through recording transports
        around ``transports`` (the real devices when None), ``clock`` and ``sleep_until`` wrapped, what
        the loop takes from ``commands`` recorded, the recorder's tick hook and observer after the given
        ones; ``make_devices``: what builds the devices instead of ``cfg``'s drivers section (a replay's);
        ``kwargs`` are the other Ports fields."""
        from wmr.runtime.ports import robot_ports

        if transports is not None:
            self.factory = RecordingTransportFactory(self, transports)
        self._inner_clock = clock
        self._inner_sleep = sleep_until
        box = commands if commands is not None else CommandBox()
        box.on_take = self.record_commands
        ports = robot_ports(
            self.cfg,
            transports=self.factory,
            clock=self.clock,
            sleep_until=self.sleep_until,
            commands=box,
            tick_hooks=[*tick_hooks, self.on_tick_start, self.foxglove.on_tick_start],
            tick_observers=[*tick_observers, self.on_tick, self.foxglove.on_tick],
            **kwargs,
        )
        build = make_devices if make_devices is not None else ports.devices
        self._awaiting_devices = True

        def devices() -> Devices:
            made = build()
            self._drivers = made.drivers  # what snapshot_config records: the drivers as built
            if self.kind == DRIVER_INTERFACE:
                from wmr.runtime.record.record_drivers import record_drivers

                self._interface = record_drivers(made.drivers, self)
                self.snapshot_config()  # no bus or port will open: the configuration now
                return dataclasses.replace(made, drivers=self._interface.drivers)
            return made

        ports.devices = devices
        return ports

    def record_commands(self, items: list[Command], estop: bool) -> None:
        """The operators' commands as the loop took them (the box's ``on_take``)."""
        if items or estop:
            self.put((CMD, 0, self.seg, _mono(), [(c.name, c.args, c.source) for c in items], estop))

    def clock(self) -> int:
        t = self._inner_clock()
        self._last_clock = t
        log = self._clock_log
        if log is not None:
            log.append(t)
        return t

    def sleep_until(self, deadline_ns: int) -> None:
        w = self.writer
        w.sleep_deadline = self._slept = deadline_ns
        w.kick.set()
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
            self.put((CLOCK, 0, rf.SEG_STARTUP, _mono(), log))
        tick = (
            TICK,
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
        self.put((END, 0, self.seg, _mono(), tick, tau_r, tau_l, state))
        self.seg = 2 * tick + 2

    def new_stream(self, kind: str, owner: str, params: dict[str, Any]) -> int:
        self.snapshot_config()
        n = self._owner_counts.get(owner, 0) + 1
        self._owner_counts[owner] = n
        key = owner if n == 1 else f"{owner}-{n}"
        key = "".join(c if c.isalnum() or c in "_-." else "_" for c in key)
        sid = len(self.streams)
        self.streams.append(StreamInfo(sid, kind, key, owner, params))
        return sid

    def snapshot_config(self, force: bool = False) -> None:
        """The configuration and the drivers as built, once (at the first open, tick or close)."""
        if self._config_sent:
            return
        if self._awaiting_devices and self._drivers is None and not force:
            return  # not built yet: wait for the first open
        self._config_sent = True
        cfg = self.cfg
        body = {
            "format": rf.FORMAT,
            "format_version": rf.FORMAT_VERSION,
            # The loop reads its clock once per tick boundary (the scheduler's read is the tick's
            # start): files without this key have one more start-up read (ReplayClock).
            "tick_clock": rf.TICK_CLOCK_SCHEDULER,
            "version": self.version,
            "robot_id": cfg.robot_id,
            "source": cfg.source,
            "rate_hz": cfg.loop.rate_hz,
            "simulated": cfg.sim is not None,
            "devices": cfg.sim.devices if cfg.sim is not None else "real",
            "yaml": self.config_text,
            "drivers": driver_snapshot(self._drivers, cfg),
            RECORDING_KIND: self.kind,
            "batch_ms": self.writer.batch_ns / 1e6,
            "python": sys.version.split()[0],
        }
        if self._interface is not None:
            body["interface"] = self._interface.names()  # kind -> driver name
        self.put((CONFIG, 0, self.seg, _mono(), body))

    # ------------------------------------------------------------------ the loop side

    def put(self, item: tuple[Any, ...]) -> None:
        """Append for the writer; never blocks. Full: count the drop, remember the gap."""
        q = self.q
        if len(q) < self.cap and not self._closed:
            if self._gap_n:
                q.append((GAP, 0, self.seg, _mono(), self._gap_first_seg, self._gap_last_seg, self._gap_n))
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
                self.put((CLOCK, 0, rf.SEG_STARTUP, _mono(), log))
            if self._gap_n:
                self.q.append(
                    (GAP, 0, self.seg, _mono(), self._gap_first_seg, self._gap_last_seg, self._gap_n)
                )
                self._gap_n = 0
            self.end = {"reason": reason, "error": error}
            if self._interface is not None:
                self.end["driver_calls"] = self._interface.counts()
            self._closed = True
            w = self.writer
            w.closing = True
            w.kick.set()
            w.thread.join(timeout_s)
            if w.thread.is_alive():
                w.error = w.error or f"the writer did not finish within {timeout_s:g} s (disk stalled?)"
        try:
            size = os.path.getsize(self.path)
        except OSError:
            size = 0
        w = self.writer
        return RecordingSummary(
            self.path, w.messages, size, self.dropped, self.gaps, w.ticks, w.error, self.kind
        )


def start_recording(path: str | os.PathLike[str], cfg: RuntimeConfig, **kwargs: Any) -> Recorder:
    """A recorder writing to ``path`` (``wmr run --record``): run ``Runtime(cfg, recorder.ports())``.

    Real and emulated drivers are recorded at their buses and ports; fake drivers, which read the
    simulated plant, at their interface (``Recorder.kind``; runtime/record/record_drivers.py)."""
    return Recorder(path, cfg, **kwargs)
