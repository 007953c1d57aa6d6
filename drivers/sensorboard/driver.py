"""The safety sensor board on CAN: three drivers (ranges, obstacle, touch) over one bus connection.

Design. The runtime builds every driver on its own from the registry (``Cls(settings)``), yet the
three sensors are one board on one CAN channel. They meet in ``_BoardLink``, a module-level transport
keyed by (interface, channel, DBC file) with reference counting: the first ``open()`` opens the
python-can bus with kernel filters for the DBC's frame ids, the last ``close()`` shuts it down. The
link knows nothing of the mapping: each driver builds its own ``BoardDecoder`` from its own settings
and subscribes to the frame ids that feed it, so the three settings blocks need only agree on the
interface, channel and DBC (each may carry just its own part of the mapping).

Per tick: the first driver polled with a new ``now_s`` drains the bus once (``recv(timeout=0)``, at
most ``max_frames_per_poll`` frames: poll never blocks) and the link hands every frame to the queue
of each driver it feeds, stamped with that ``now_s``; then, and in the other drivers' polls of the
same tick, each driver decodes its own queue. A driver polled less often than the others still sees
every frame (its queue holds ``_QUEUE_TICKS`` ticks' worth; beyond that frames are counted as dropped).

Health, per driver: ``messages``/``last_rx_s`` count the well-formed frames that feed it (the status
message feeds all three), ``malformed`` the frames on its ids that did not decode, ``dropped`` the gaps
in its messages' rolling counters (``counter_signals``) plus queue overflow, ``errors`` bus errors,
CAN error frames, repeated counters and each new non-zero value of a ``fault_signals`` signal, and
``timeouts`` each time its data went stale. ``stale(now_s)``: no data within ``board_timeout_s``.
Sample times are the ``now_s`` of the poll that received the frame.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from dataclasses import dataclass
from typing import ClassVar

import can
from wmr.drivers.can_socket import ERROR_FRAMES_DOC, RECEIVE_BUFFER_DOC, CanBusOptions, open_can
from wmr.drivers.errors import DriverConfigError, DriverError, DriverOpenError
from wmr.drivers.interfaces import DriverHealth, ObstacleState, RangeReading, RangeSensorGeometry, TouchState
from wmr.drivers.lifecycle import DeviceDriver
from wmr.drivers.sensorboard.dbc import (
    BoardDecoder,
    BoardMapping,
    Role,
    SensorUpdate,
    can_filters,
    load_database,
    parse_signal_list,
    resolve_dbc_path,
)
from wmr.drivers.settings import SettingError, check_settings, setting
from wmr.drivers.transport import TransportFactory
from wmr.drivers.ultrasonic_ring import DEFAULT_RING, RingReadout, check_ring

#: Defaults that match the shipped configs/sensors.dbc.
DEFAULT_RANGE_SIGNALS = ",".join(f"ULTRASONIC_{1 + i // 4}.US_RANGE_{i}" for i in range(8))
DEFAULT_TOUCH_SIGNALS = "TOUCH.TOUCH_FRONT,TOUCH.TOUCH_REAR,TOUCH.TOUCH_LEFT,TOUCH.TOUCH_RIGHT"
DEFAULT_COUNTER_SIGNALS = "OBSTACLE.OBS_COUNTER,TOUCH.TOUCH_COUNTER,BOARD_STATUS.BOARD_HEARTBEAT"
DEFAULT_FAULT_SIGNALS = "OBSTACLE.OBS_STATUS,BOARD_STATUS.BOARD_ERRORS"
#: The obstacle detector's default cone (x_m, y_m, yaw_rad, fov_rad, range_m): the fake's defaults.
DEFAULT_OBSTACLE: tuple[float, float, float, float, float] = (0.35, 0.0, 0.0, math.radians(30.0), 0.5)

#: A driver's frame queue holds this many ticks' worth of max_frames_per_poll.
_QUEUE_TICKS = 8

_SIGNALS_DOC = 'comma-separated "MESSAGE.SIGNAL" names of the DBC'


@dataclass(frozen=True, slots=True)
class SensorBoardSettings:
    """Settings of the CAN sensor board (one class for the ranges, obstacle and touch drivers).

    Drivers with the same interface, channel and dbc_path share one bus connection. Lists of signals
    are comma-separated strings ("MESSAGE.SIGNAL,MESSAGE.SIGNAL"), as settings hold no list of strings.
    """

    interface: str = setting("socketcan", doc="python-can interface (socketcan; virtual in tests)")
    channel: str = setting("can0", doc="CAN channel the board is on")
    receive_buffer_bytes: int = setting(0, unit="bytes", min=0, doc=RECEIVE_BUFFER_DOC)
    error_frames: bool = setting(True, doc=ERROR_FRAMES_DOC)
    dbc_path: str = setting("", doc="DBC file describing the board; empty = the shipped configs/sensors.dbc")
    range_signals: str = setting(
        DEFAULT_RANGE_SIGNALS, doc=f"{_SIGNALS_DOC}: one per ultrasonic sensor, in the order of sensors"
    )
    no_echo_value_m: float = setting(
        65.535, unit="m", gt=0.0, doc="a decoded range at or above this is no echo (inf); distance: nan"
    )
    obstacle_detected_signal: str = setting(
        "OBSTACLE.OBS_DETECTED", doc="MESSAGE.SIGNAL, non-zero = detected"
    )
    obstacle_distance_signal: str = setting(
        "OBSTACLE.OBS_DISTANCE", doc="MESSAGE.SIGNAL of the obstacle distance; empty = none given (nan)"
    )
    touch_signals: str = setting(
        DEFAULT_TOUCH_SIGNALS, doc=f"{_SIGNALS_DOC}: bumper zones, any pressed = pressed"
    )
    counter_signals: str = setting(
        DEFAULT_COUNTER_SIGNALS,
        doc=f"{_SIGNALS_DOC}: rolling counters (+1 per frame); jumps count as dropped",
    )
    fault_signals: str = setting(
        DEFAULT_FAULT_SIGNALS, doc=f"{_SIGNALS_DOC}: non-zero = the board reports a fault"
    )
    status_message: str = setting(
        "BOARD_STATUS", doc="the board's status message (feeds every driver); empty = none"
    )
    sensors: tuple[tuple[float, ...], ...] = setting(
        DEFAULT_RING, doc="per ultrasonic sensor (x_m, y_m, yaw_rad, fov_rad, max_range_m) in P's body frame"
    )
    obstacle_x_m: float = setting(DEFAULT_OBSTACLE[0], unit="m", doc="obstacle detector position, forward")
    obstacle_y_m: float = setting(DEFAULT_OBSTACLE[1], unit="m", doc="obstacle detector position, left")
    obstacle_yaw_rad: float = setting(DEFAULT_OBSTACLE[2], unit="rad", doc="direction the detector faces")
    obstacle_fov_rad: float = setting(
        DEFAULT_OBSTACLE[3], unit="rad", gt=0.0, lt=math.pi, doc="obstacle detector field of view"
    )
    obstacle_range_m: float = setting(DEFAULT_OBSTACLE[4], unit="m", gt=0.0, doc="obstacle detection range")
    board_timeout_s: float = setting(0.2, unit="s", gt=0.0, doc="data older than this is stale")
    max_frames_per_poll: int = setting(64, min=1, max=10000, doc="frames read from the bus per tick at most")

    def __post_init__(self) -> None:
        check_settings(self)
        check_ring(self.sensors)
        lists = {}
        for name in ("range_signals", "touch_signals", "counter_signals", "fault_signals"):
            try:
                lists[name] = parse_signal_list(getattr(self, name))
            except ValueError as exc:
                raise SettingError(name, f"{_SIGNALS_DOC} ({exc})", getattr(self, name)) from None
        for name in ("obstacle_detected_signal", "obstacle_distance_signal"):
            value = getattr(self, name)
            try:
                if value and len(parse_signal_list(value)) != 1:
                    raise ValueError("one signal expected")
            except ValueError as exc:
                raise SettingError(name, f'one "MESSAGE.SIGNAL" or empty ({exc})', value) from None
        if any(c in self.status_message for c in "., \t"):
            raise SettingError("status_message", "a message name or empty", self.status_message)
        if len(lists["range_signals"]) != len(self.sensors):
            raise SettingError(
                "range_signals",
                f"{len(self.sensors)} signals, one per entry of sensors",
                self.range_signals,
            )

    def mapping(self) -> BoardMapping:
        return BoardMapping(
            range_signals=parse_signal_list(self.range_signals),
            no_echo_value_m=self.no_echo_value_m,
            obstacle_detected_signal=self.obstacle_detected_signal,
            obstacle_distance_signal=self.obstacle_distance_signal,
            touch_signals=parse_signal_list(self.touch_signals),
            counter_signals=parse_signal_list(self.counter_signals),
            fault_signals=parse_signal_list(self.fault_signals),
            status_message=self.status_message,
        )

    def sensor_geometry(self) -> tuple[RangeSensorGeometry, ...]:
        return tuple(RangeSensorGeometry(*row) for row in self.sensors)

    def obstacle_geometry(self) -> RangeSensorGeometry:
        return RangeSensorGeometry(
            self.obstacle_x_m,
            self.obstacle_y_m,
            self.obstacle_yaw_rad,
            self.obstacle_fov_rad,
            self.obstacle_range_m,
        )


# ------------------------------------------------------------------ the shared link

LinkKey = tuple[str, str, str]  # (interface, channel, resolved DBC path)


class _Subscription:
    """One driver's view of the link: the frame ids it reads and the frames not yet decoded."""

    __slots__ = ("capacity", "health", "ids", "max_frames", "queue")

    def __init__(self, ids: frozenset[tuple[int, bool]], health: DriverHealth, max_frames: int) -> None:
        self.ids = ids
        self.health = health
        self.max_frames = max_frames
        self.capacity = _QUEUE_TICKS * max_frames
        self.queue: deque[tuple[float, int, bytes]] = deque()

    def push(self, item: tuple[float, int, bytes]) -> None:
        if len(self.queue) >= self.capacity:
            self.health.dropped += 1
            self.health.last_error = "frame queue full: the driver is polled too rarely"
            return
        self.queue.append(item)


class _BoardLink:
    """One python-can bus shared by the drivers of one board (see the module doc)."""

    # Shared within one robot's transports (its drivers), never across robots on the same channel name.
    _links: ClassVar[dict[tuple[TransportFactory, LinkKey], _BoardLink]] = {}
    _links_lock: ClassVar[threading.Lock] = threading.Lock()

    def __init__(self, key: LinkKey, bus: can.BusABC, transports: TransportFactory) -> None:
        self.transports = transports  # the factory that opened the bus
        self.key = key
        self.bus = bus
        self.frames = 0  # frames read from the bus
        self._subs: list[_Subscription] = []
        self._routes: dict[tuple[int, bool], tuple[_Subscription, ...]] = {}
        self._max_frames = 1
        self._pumped_s = math.nan

    @classmethod
    def attach(
        cls,
        settings: SensorBoardSettings,
        decoder: BoardDecoder,
        ids: tuple[int, ...],
        health: DriverHealth,
        transports: TransportFactory,
    ) -> tuple[_BoardLink, _Subscription]:
        key = (settings.interface, settings.channel, resolve_dbc_path(settings.dbc_path))
        with cls._links_lock:
            link = cls._links.get((transports, key))
            if link is None:
                link = cls(key, _open_bus(settings, decoder, transports), transports)
                cls._links[(transports, key)] = link
            sub = _Subscription(
                frozenset((i, decoder.is_extended(i)) for i in ids), health, settings.max_frames_per_poll
            )
            link._subs.append(sub)
            link._reroute()
        return link, sub

    def detach(self, sub: _Subscription) -> None:
        with self._links_lock:
            if sub in self._subs:
                self._subs.remove(sub)
            self._reroute()
            if self._subs:
                return
            if self._links.get((self.transports, self.key)) is self:
                del self._links[(self.transports, self.key)]
        try:
            self.bus.shutdown()
        except (can.CanError, OSError) as exc:
            raise DriverError(
                f"sensorboard {self.key[0]}/{self.key[1]}: closing the bus failed: {exc}"
            ) from exc

    @property
    def users(self) -> int:
        return len(self._subs)

    def _reroute(self) -> None:
        routes: dict[tuple[int, bool], list[_Subscription]] = {}
        for sub in self._subs:
            for fid in sub.ids:
                routes.setdefault(fid, []).append(sub)
        self._routes = {k: tuple(v) for k, v in routes.items()}
        self._max_frames = max((s.max_frames for s in self._subs), default=1)

    def pump(self, now_s: float) -> None:
        """Drain the bus once per tick (the first call with a new now_s), never blocking."""
        if now_s == self._pumped_s:
            return
        self._pumped_s = now_s
        bus = self.bus
        routes = self._routes
        for _ in range(self._max_frames):
            try:
                msg = bus.recv(timeout=0.0)
            except (can.CanError, OSError, ValueError) as exc:
                self._bus_error(f"CAN receive failed: {exc}")
                return
            if msg is None:
                return
            self.frames += 1
            if msg.is_error_frame:
                self._bus_error("CAN error frame")
                continue
            if msg.is_remote_frame:
                continue
            subs = routes.get((msg.arbitration_id, msg.is_extended_id))
            if subs:
                item = (now_s, msg.arbitration_id, bytes(msg.data))
                for sub in subs:
                    sub.push(item)

    def _bus_error(self, text: str) -> None:
        for sub in self._subs:
            sub.health.errors += 1
            sub.health.last_error = text


def _open_bus(
    settings: SensorBoardSettings, decoder: BoardDecoder, transports: TransportFactory
) -> can.BusABC:
    """The bus with filters for the DBC's frame ids, below Python where the interface can
    (wmr.drivers.can_socket: elsewhere the link's routing, which ignores unknown ids, filters)."""
    options = CanBusOptions(can_filters(decoder.db), settings.error_frames, settings.receive_buffer_bytes)
    try:
        return open_can(transports, settings.interface, settings.channel, options, owner="sensorboard").bus
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise DriverOpenError(
            f"sensorboard: cannot open CAN {settings.interface}/{settings.channel}: {exc}"
        ) from exc


def shared_links() -> dict[LinkKey, int]:
    """The open board links and how many drivers use each (diagnostics, tests)."""
    with _BoardLink._links_lock:
        out: dict[LinkKey, int] = {}
        for link in _BoardLink._links.values():
            out[link.key] = out.get(link.key, 0) + link.users
        return out


# ------------------------------------------------------------------ the drivers


class _SensorBoardDriver(DeviceDriver[SensorBoardSettings]):
    """Lifecycle, link, decoding and health shared by the three drivers."""

    role: ClassVar[Role]

    def __init__(self, settings: SensorBoardSettings, *, transports: TransportFactory | None = None) -> None:
        if not isinstance(settings, SensorBoardSettings):
            raise DriverConfigError(
                f"{type(self).__name__} needs SensorBoardSettings, got {type(settings).__name__}"
            )
        super().__init__(f"sensorboard_{self.role}", settings, transports)
        self._decoder = BoardDecoder(load_database(settings.dbc_path), settings.mapping())
        self._ids = self._decoder.frame_ids_for(self.role)
        self._timeout_s = settings.board_timeout_s
        self._link: _BoardLink | None = None
        self._sub: _Subscription | None = None
        self._counters: dict[str, tuple[int, float]] = {}  # signal -> (last value, when)
        self._faults: dict[str, float] = {}
        self._status: dict[str, float] = {}
        self._was_stale = True
        self._fresh = False  # this frame carried the driver's own data

    # ------------------------------------------------------------------ lifecycle

    @property
    def opened(self) -> bool:
        return self._sub is not None

    @property
    def link_key(self) -> LinkKey | None:
        """(interface, channel, DBC) of the shared link while open, else None."""
        return self._link.key if self._link is not None else None

    def open(self) -> None:
        if self._sub is not None:
            return
        self._link, self._sub = _BoardLink.attach(
            self.settings, self._decoder, self._ids, self.health, self._transports
        )

    def close(self) -> None:
        self._active = False
        link, sub = self._link, self._sub
        self._link = self._sub = None
        if link is not None and sub is not None:
            link.detach(sub)

    # ------------------------------------------------------------------ reading

    def poll(self, now_s: float) -> None:
        """Read what arrived (the link drains the bus once per tick) and decode this driver's frames."""
        link, sub = self._link, self._sub
        if link is None or sub is None:
            return
        link.pump(now_s)
        queue = sub.queue
        decode = self._decoder.decode
        while queue:
            rx_s, frame_id, data = queue.popleft()
            self._frame(rx_s, decode(frame_id, data))
        stale = self.stale(now_s)
        if stale and not self._was_stale:
            self.health.timeouts += 1
            self.health.last_error = f"no data for {self._timeout_s:g} s (board_timeout_s)"
        self._was_stale = stale

    def _frame(self, rx_s: float, updates: list[SensorUpdate]) -> None:
        h = self.health
        if not updates:
            return
        if updates[0].kind == "malformed":
            h.malformed += 1
            h.last_error = updates[0].signal
            return
        h.messages += 1
        h.last_rx_s = rx_s
        self._fresh = False
        for u in updates:
            kind = u.kind
            if kind == "counter":
                self._counter(rx_s, u)
            elif kind == "fault":
                self._fault(u)
            elif kind == "status":
                self._status[u.signal] = u.value
            else:
                self._apply(u)
        if self._fresh:
            self._publish(rx_s)

    def _counter(self, rx_s: float, u: SensorUpdate) -> None:
        value = int(u.value)
        prev = self._counters.get(u.signal)
        self._counters[u.signal] = (value, rx_s)
        if prev is None or rx_s - prev[1] > self._timeout_s:
            return  # first frame, or the first after a silence (already a timeout): a fresh start
        modulus = self._decoder.counter_modulus[u.signal]
        gap = (value - prev[0] - 1) % modulus
        if gap == modulus - 1:
            self.health.errors += 1
            self.health.last_error = f"{u.signal} repeated ({value}): the board sent stale data again"
        elif gap:
            self.health.dropped += gap
            self.health.last_error = f"{u.signal} jumped {prev[0]} -> {value}: {gap} frame(s) lost"

    def _fault(self, u: SensorUpdate) -> None:
        prev = self._faults.get(u.signal, 0.0)
        self._faults[u.signal] = u.value
        if u.value != 0.0 and u.value != prev:
            self.health.errors += 1
            self.health.last_error = f"{u.signal} = {self._decoder.describe(u.signal, u.value)}"

    def _apply(self, u: SensorUpdate) -> None:
        raise NotImplementedError

    def _publish(self, rx_s: float) -> None:
        raise NotImplementedError

    def _sample_time(self) -> float:
        raise NotImplementedError

    # ------------------------------------------------------------------ status

    def stale(self, now_s: float) -> bool:
        """True when this driver's data are older than board_timeout_s (or never came)."""
        return not now_s - self._sample_time() <= self._timeout_s

    @property
    def fault(self) -> str:
        """Empty when no fault signal of this driver's messages is non-zero, else which and why."""
        return "; ".join(
            f"{ref} = {self._decoder.describe(ref, v)}" for ref, v in self._faults.items() if v != 0.0
        )

    def board_status(self) -> dict[str, float]:
        """The latest value of every signal of the board's status message ("MESSAGE.SIGNAL" -> value)."""
        return dict(self._status)


class SensorBoardRanges(RingReadout, _SensorBoardDriver):
    """The ultrasonic ring (RangeSensors). A range beyond a sensor's max_range_m reads inf."""

    role = "ranges"

    def __init__(self, settings: SensorBoardSettings, *, transports: TransportFactory | None = None) -> None:
        super().__init__(settings, transports=transports)
        self._geometry = settings.sensor_geometry()
        self._max_range = tuple(g.max_range_m for g in self._geometry)
        self._readings: list[RangeReading | None] = [None] * len(self._geometry)
        self._latest: tuple[RangeReading | None, ...] = tuple(self._readings)
        self._pending: list[tuple[int, float]] = []

    def _apply(self, u: SensorUpdate) -> None:
        if u.kind == "range":
            v = u.value if u.value <= self._max_range[u.slot] else math.inf
            self._pending.append((u.slot, v))
            self._fresh = True

    def _publish(self, rx_s: float) -> None:
        for i, v in self._pending:
            self._readings[i] = RangeReading(rx_s, i, v)
        self._pending.clear()
        self._latest = tuple(self._readings)

    def _sample_time(self) -> float:
        """The oldest sensor's time: the ring is stale as soon as one sensor is."""
        oldest = math.inf
        for r in self._readings:
            if r is None:
                return -math.inf
            oldest = min(oldest, r.t_s)
        return oldest if self._readings else -math.inf

    def stale_sensors(self, now_s: float) -> tuple[bool, ...]:
        """Per sensor: no reading within board_timeout_s."""
        return tuple(r is None or not now_s - r.t_s <= self._timeout_s for r in self._readings)


class SensorBoardObstacle(_SensorBoardDriver):
    """The forward obstacle detector (ObstacleDetector); distance nan when not detected or not given."""

    role = "obstacle"

    def __init__(self, settings: SensorBoardSettings, *, transports: TransportFactory | None = None) -> None:
        super().__init__(settings, transports=transports)
        if not settings.obstacle_detected_signal:
            raise DriverConfigError("obstacle_detected_signal: the obstacle driver needs a detected signal")
        self._geometry = settings.obstacle_geometry()
        self._detected: bool | None = None
        self._distance = math.nan
        self._latest: ObstacleState | None = None

    def geometry(self) -> RangeSensorGeometry:
        """Where the detector sits and its cone (max_range_m = obstacle_range_m)."""
        return self._geometry

    def latest(self) -> ObstacleState | None:
        return self._latest

    def _apply(self, u: SensorUpdate) -> None:
        if u.kind == "obstacle_detected":
            self._detected = u.value != 0.0
            self._fresh = True
        elif u.kind == "obstacle_distance":
            self._distance = u.value
            self._fresh = True

    def _publish(self, rx_s: float) -> None:
        if self._detected is None:
            return
        self._latest = ObstacleState(rx_s, self._detected, self._distance if self._detected else math.nan)

    def _sample_time(self) -> float:
        return self._latest.t_s if self._latest is not None else -math.inf


class SensorBoardTouch(_SensorBoardDriver):
    """The bumper (TouchSensor): pressed when any zone of touch_signals is."""

    role = "touch"

    def __init__(self, settings: SensorBoardSettings, *, transports: TransportFactory | None = None) -> None:
        super().__init__(settings, transports=transports)
        self._names = parse_signal_list(settings.touch_signals)
        if not self._names:
            raise DriverConfigError("touch_signals: the touch driver needs at least one signal")
        self._zones: list[bool | None] = [None] * len(self._names)
        self._latest: TouchState | None = None

    def latest(self) -> TouchState | None:
        return self._latest

    def zones(self) -> dict[str, bool]:
        """Each zone that has reported: "MESSAGE.SIGNAL" -> pressed."""
        return {n: z for n, z in zip(self._names, self._zones, strict=True) if z is not None}

    def _apply(self, u: SensorUpdate) -> None:
        if u.kind == "touch":
            self._zones[u.slot] = u.value != 0.0
            self._fresh = True

    def _publish(self, rx_s: float) -> None:
        self._latest = TouchState(rx_s, any(z is True for z in self._zones))

    def _sample_time(self) -> float:
        return self._latest.t_s if self._latest is not None else -math.inf
