"""An emulator of the CAN safety sensor board, fed from the simulated world, encoding with cantools.

It reads the same DBC and signal mapping as the driver (``SensorBoardSettings``: which signal carries
which sensor, the sensor geometry), so an emulated board follows a new DBC without code. Each message
that carries a mapped signal is sent at its role's rate: ultrasonic (range signals) 20 Hz, obstacle
20 Hz, touch 50 Hz, status 10 Hz by default. Signals the mapping does not name are sent at their DBC
start value (GenSigStartValue, else raw 0) unless ``set_signal`` overrides them. Rolling counters
(``counter_signals``) advance once per frame made, also for frames dropped on purpose.

The world: each ultrasonic reads ``world.cone_range`` over its cone (inf -> no echo), the obstacle
detector over its cone (detected when finite), the bumper ``world.touching()``. With
``touch_override`` True the first touch signal (front) is pressed; a contact found by geometry presses
the zone by the obstacle's bearing when there are four touch signals (front, rear, left, right).

Fault injection: ``inject_silence(s)`` (the board stops sending, its counters stop too),
``inject_garbage(n)`` (wrong-length frames on the board's ids), ``drop_probability`` (frames lost on
the way: counters jump), ``stuck_sensor(i, value_m)`` (one ultrasonic reads a fixed value).
"""

from __future__ import annotations

import math
import random
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import can
from cantools.database.can import Message, Signal
from wmr.drivers.sensorboard.dbc import BoardMapping, check_signal_ref, load_database
from wmr.drivers.sensorboard.driver import SensorBoardSettings
from wmr.drivers.sim.emulators.thread import EmulatorThread
from wmr.drivers.sim.world import SimWorld

_BEARING_ZONES = (0, 2, 1, 3)  # bearing quadrant (front, left, rear, right) -> touch signal index


def _start_value(signal: Signal) -> float:
    """A signal's physical start value (GenSigStartValue, else raw 0)."""
    raw = signal.raw_initial if signal.raw_initial is not None else 0
    value = signal.conversion.raw_to_scaled(raw, decode_choices=False)
    return float(value) if isinstance(value, (int, float)) else 0.0


@dataclass(slots=True)
class _Scheduled:
    message: Message
    period_s: float
    ranges: list[tuple[int, str]] = field(default_factory=list)  # (sensor, signal)
    detected: str = ""
    distance: str = ""
    touches: list[tuple[int, str]] = field(default_factory=list)  # (zone, signal)
    counters: list[tuple[str, int]] = field(default_factory=list)  # (signal, modulus)
    defaults: dict[str, float] = field(default_factory=dict)  # every signal at its start value
    next_s: float = 0.0


class SensorBoardEmulator(EmulatorThread):
    """The board in a thread of its own, sending on a python-can bus (``virtual`` in tests).

    ``settings`` gives the signal mapping and the geometry (default: the driver's defaults); the bus
    is ``interface``/``channel`` and the DBC ``dbc_path`` ("" = shipped), whatever settings say.
    """

    # Keyword parameters, one a knob (a signature: alike in shape to other emulators', not logic).
    def __init__(
        self,
        world: SimWorld,
        *,
        channel: str,
        interface: str = "virtual",
        dbc_path: str = "",
        settings: SensorBoardSettings | None = None,
        ultrasonic_hz: float = 20.0,
        obstacle_hz: float = 20.0,
        touch_hz: float = 50.0,
        status_hz: float = 10.0,
        noise_m: float = 0.005,
        seed: int = 0,
    ) -> None:
        super().__init__()
        for name, rate in (
            ("ultrasonic_hz", ultrasonic_hz),
            ("obstacle_hz", obstacle_hz),
            ("touch_hz", touch_hz),
            ("status_hz", status_hz),
        ):
            if not (math.isfinite(rate) and rate > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {rate!r}")
        self.world = world
        self.interface = interface
        self.channel = channel
        self.settings = settings if settings is not None else SensorBoardSettings()
        self.db = load_database(dbc_path)
        self.mapping: BoardMapping = self.settings.mapping()
        self.noise_m = noise_m
        self.drop_probability = 0.0
        self.frames_sent = 0
        self.frames_dropped = 0
        self.send_errors = 0
        self.last_error = ""
        self._geometry = self.settings.sensor_geometry()
        self._obstacle = self.settings.obstacle_geometry()
        self._rng = random.Random(seed)
        self._lock = threading.Lock()
        self._silent_until = -math.inf
        self._garbage: deque[str | None] = deque()
        self._stuck: dict[int, float] = {}
        self._overrides: dict[str, dict[str, float]] = {}  # message -> signal -> physical value
        self._counter_values: dict[str, int] = {}
        self._schedule = self._plan(ultrasonic_hz, obstacle_hz, touch_hz, status_hz)
        self._bus: can.BusABC | None = None
        self._wake = threading.Event()

    def _plan(self, us_hz: float, obs_hz: float, touch_hz: float, status_hz: float) -> list[_Scheduled]:
        m = self.mapping
        out: dict[str, _Scheduled] = {}
        rates: dict[str, float] = {}

        def entry(ref: str, rate: float) -> tuple[_Scheduled, str]:
            msg_name, sig = check_signal_ref(ref)
            if msg_name not in out:
                out[msg_name] = _Scheduled(self.db.get_message_by_name(msg_name), 0.0)
            rates[msg_name] = max(rates.get(msg_name, 0.0), rate)
            return out[msg_name], sig

        for i, ref in enumerate(m.range_signals):
            s, sig = entry(ref, us_hz)
            s.ranges.append((i, sig))
        if m.obstacle_detected_signal:
            s, sig = entry(m.obstacle_detected_signal, obs_hz)
            s.detected = sig
        if m.obstacle_distance_signal:
            s, sig = entry(m.obstacle_distance_signal, obs_hz)
            s.distance = sig
        for i, ref in enumerate(m.touch_signals):
            s, sig = entry(ref, touch_hz)
            s.touches.append((i, sig))
        if m.status_message and m.status_message not in out:
            out[m.status_message] = _Scheduled(self.db.get_message_by_name(m.status_message), 0.0)
            rates[m.status_message] = status_hz
        for ref in m.counter_signals:
            msg_name, sig = check_signal_ref(ref)
            if msg_name in out:
                length = out[msg_name].message.get_signal_by_name(sig).length
                out[msg_name].counters.append((sig, 1 << length))
        for name, s in out.items():
            s.period_s = 1.0 / rates[name]
            s.defaults = {sig.name: _start_value(sig) for sig in s.message.signals}
        return list(out.values())

    # ------------------------------------------------------------------ lifecycle

    @property
    def thread_name(self) -> str:  # type: ignore[override]
        return f"sensorboard-emu-{self.channel}"

    def _before_start(self) -> None:
        self._bus = can.Bus(interface=self.interface, channel=self.channel, receive_own_messages=False)

    def _signal_stop(self) -> None:
        self._stop.set()
        self._wake.set()

    def _after_stop(self) -> None:
        bus, self._bus = self._bus, None
        if bus is not None:
            bus.shutdown()

    # ------------------------------------------------------------------ fault injection

    def inject_silence(self, seconds: float) -> None:
        """Send nothing (and advance no counter) for this long from now."""
        with self._lock:
            self._silent_until = time.monotonic() + seconds

    def inject_garbage(self, n: int, message: str | None = None) -> None:
        """Send n frames of a wrong length on the board's ids (one message's id if named, else in turn)."""
        names = [s.message.name for s in self._schedule]
        if message is not None and message not in names:
            raise ValueError(f"no scheduled message {message!r}; have {', '.join(names)}")
        with self._lock:
            self._garbage.extend([message] * n)
        self._wake.set()

    def stuck_sensor(self, index: int, value_m: float | None) -> None:
        """Ultrasonic ``index`` reads value_m (inf = no echo) from now on; None releases it."""
        if not 0 <= index < len(self._geometry):
            raise IndexError(f"sensor {index} out of range 0..{len(self._geometry) - 1}")
        with self._lock:
            if value_m is None:
                self._stuck.pop(index, None)
            else:
                self._stuck[index] = value_m

    def set_signal(self, ref: str, value: float | None) -> None:
        """Send an unmapped signal ("MESSAGE.SIGNAL", physical value) as given; None: its start value.
        E.g. ``set_signal("BOARD_STATUS.BOARD_ERRORS", 0x08)`` reports undervoltage."""
        msg_name, sig = check_signal_ref(ref)
        self.db.get_message_by_name(msg_name).get_signal_by_name(sig)  # KeyError if unknown
        with self._lock:
            if value is None:
                self._overrides.get(msg_name, {}).pop(sig, None)
            else:
                self._overrides.setdefault(msg_name, {})[sig] = value

    # ------------------------------------------------------------------ the board's loop

    def _run(self) -> None:
        t0 = time.monotonic()
        for s in self._schedule:
            s.next_s = t0
        while not self._stop.is_set():
            now = time.monotonic()
            self._send_garbage()
            with self._lock:
                silent = now < self._silent_until
            for s in self._schedule:
                if now + 1e-4 < s.next_s:
                    continue
                s.next_s += s.period_s
                if s.next_s <= now:
                    s.next_s = now + s.period_s  # late: re-phase, no burst
                if not silent:
                    self._send_scheduled(s)
            wait = min(s.next_s for s in self._schedule) - time.monotonic()
            if wait > 0.0:
                self._wake.wait(wait)
                self._wake.clear()

    def _send(self, msg: can.Message) -> None:
        bus = self._bus
        if bus is None:
            return
        try:
            bus.send(msg)
            self.frames_sent += 1
        except (can.CanError, OSError) as exc:
            self.send_errors += 1
            self.last_error = str(exc)

    def _send_garbage(self) -> None:
        while True:
            with self._lock:
                if not self._garbage:
                    return
                name = self._garbage.popleft()
            if name is None:
                s = self._schedule[self.frames_sent % len(self._schedule)]
            else:
                s = next(x for x in self._schedule if x.message.name == name)
            length = s.message.length
            wrong = self._rng.choice([n for n in range(9) if n != length])
            data = bytes(self._rng.randrange(256) for _ in range(wrong))
            self._send(
                can.Message(
                    arbitration_id=s.message.frame_id,
                    is_extended_id=s.message.is_extended_frame,
                    data=data,
                )
            )

    def _send_scheduled(self, s: _Scheduled) -> None:
        values = self._values(s)
        with self._lock:
            drop = self._rng.random() < self.drop_probability
        if drop:
            self.frames_dropped += 1
            return
        try:
            data = s.message.encode(values, scaling=True, padding=False, strict=True)
        except Exception as exc:  # cantools: EncodeError, KeyError, ValueError from a bad override
            self.send_errors += 1
            self.last_error = f"{s.message.name}: {exc}"
            return
        self._send(
            can.Message(
                arbitration_id=s.message.frame_id, is_extended_id=s.message.is_extended_frame, data=data
            )
        )

    def _values(self, s: _Scheduled) -> dict[str, float]:
        msg = s.message
        values = dict(s.defaults)
        with self._lock:
            values.update(self._overrides.get(msg.name, {}))
            stuck = dict(self._stuck)
        no_echo = self.mapping.no_echo_value_m
        world = self.world
        with world.lock:
            for i, sig in s.ranges:
                if i in stuck:
                    r = stuck[i]
                else:
                    g = self._geometry[i]
                    x, y, heading = world.body_to_map(g.x_m, g.y_m, g.yaw_rad)
                    r = world.cone_range(x, y, heading, g.fov_rad, g.max_range_m)
                    if math.isfinite(r):
                        r = max(0.0, r + self._rng.gauss(0.0, self.noise_m))
                values[sig] = self._clamp(msg, sig, r, no_echo)
            if s.detected or s.distance:
                g = self._obstacle
                x, y, heading = world.body_to_map(g.x_m, g.y_m, g.yaw_rad)
                r = world.cone_range(x, y, heading, g.fov_rad, g.max_range_m)
                if s.detected:
                    values[s.detected] = 1.0 if math.isfinite(r) else 0.0
                if s.distance:
                    values[s.distance] = self._clamp(msg, s.distance, r, no_echo)
            if s.touches:
                pressed = self._touch_zone(world, len(s.touches))
                for zone, sig in s.touches:
                    values[sig] = 1.0 if zone == pressed else 0.0
        for sig, modulus in s.counters:
            n = self._counter_values.get(f"{msg.name}.{sig}", -1) + 1
            self._counter_values[f"{msg.name}.{sig}"] = n % modulus
            values[sig] = float(n % modulus)
        return values

    @staticmethod
    def _clamp(msg: Message, sig: str, r: float, no_echo: float) -> float:
        """A distance as the signal can carry it: inf -> the no-echo value, else within the signal's range
        and below the no-echo value."""
        if not math.isfinite(r):
            return no_echo
        signal = msg.get_signal_by_name(sig)
        hi = no_echo - float(signal.scale)
        if signal.maximum is not None:
            hi = min(hi, float(signal.maximum))
        lo = float(signal.minimum) if signal.minimum is not None else 0.0
        return min(max(r, lo), hi)

    @staticmethod
    def _touch_zone(world: SimWorld, zones: int) -> int:
        """Which touch signal is pressed now (-1: none)."""
        if world.touch_override is not None:
            return 0 if world.touch_override else -1
        if not world.touching():
            return -1
        if zones != 4:
            return 0
        st = world.state()
        nearest = min(
            world.obstacles, key=lambda ob: math.hypot(ob.x_m - st.x_p_m, ob.y_m - st.y_p_m) - ob.radius_m
        )
        bearing = math.atan2(nearest.y_m - st.y_p_m, nearest.x_m - st.x_p_m) - st.phi_rad
        quadrant = round(math.remainder(bearing, 2.0 * math.pi) / (math.pi / 2.0)) % 4
        return _BEARING_ZONES[quadrant]
