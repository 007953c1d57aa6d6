"""The StarGazer driver: a PositionSensor over a serial port (pyserial).

open() does the vendor's start-up handshake and may block (each step with its timeout, failures
are DriverTimeout/DriverOpenError with the reason); poll() never blocks: it reads what is waiting
(at most MAX_READ bytes a tick), decodes it and keeps the newest fix.

Start-up (open): open the port (8N1, no flow control, non-blocking reads), flush stale input,
CalcStop resent until acknowledged, Version read (best effort, kept in ``version``), the configured
parameter writes (MarkType, MarkHeight, HeightFix, MarkMode; each acknowledged), then SetEnd and
the wait for ``~!ParameterUpdate``` (flash write), HeightCalc if asked (waits for the same), and
CalcStart (acknowledged, or the first report seen). Every byte sent is followed by byte_pause_s
(vendor pacing); a command unanswered for ack_timeout_s is resent, ``retries`` times at most.

Fixes: modes I (normal) and F (map building) give a fix of P from the first marker of the newest
report in a poll, stamped ``now_s - latency_s``; Z (height calculation) reports give none.
``in_dead_zone`` is True after a ``~*DeadZone``` until the next report, and while nothing at all
(no report, no dead-zone message) has arrived for dead_zone_timeout_s (``silent`` tells the two apart).
"""

from __future__ import annotations

import contextlib
import errno
import logging
import math
import os
from collections.abc import Callable
from dataclasses import dataclass

import serial
from wmr.drivers.errors import DriverError, DriverFault, DriverOpenError, DriverTimeout
from wmr.drivers.interfaces import PositionFix
from wmr.drivers.lifecycle import DeviceDriver
from wmr.drivers.settings import check_settings, setting
from wmr.drivers.stargazer.protocol import (
    MARK_MODES,
    MARK_TYPES,
    Ack,
    DeadZone,
    DecodeError,
    MapId,
    Message,
    ParameterUpdate,
    PositionReport,
    StarGazerDecoder,
    Value,
    command,
    read_param,
    to_fix,
    write_param,
)
from wmr.drivers.transport import SerialLike, TransportFactory

log = logging.getLogger(__name__)

#: Most bytes one poll reads (115200 baud is 11.5 bytes/ms: a 1 kHz loop needs far less).
MAX_READ = 2048
#: How often the blocking waits of open() look at the port.
_WAIT_STEP_S = 0.002
_VANISHED_ERRNOS = {errno.EIO, errno.ENXIO, errno.ENODEV, errno.EBADF}
_PI = math.pi


@dataclass(frozen=True, slots=True)
class StarGazerSettings:
    """Settings of the StarGazer driver (registry: kind "position", backend "stargazer")."""

    port: str = setting("/dev/wmr-stargazer", doc="serial device (a udev symlink)")
    baudrate: int = setting(115200, unit="Bd", min=9600, max=115200, doc="line rate (8N1)")
    byte_pause_s: float = setting(
        0.02, unit="s", min=0.0, max=0.2, doc="pause after each byte sent (vendor pacing)"
    )
    ack_timeout_s: float = setting(0.5, unit="s", gt=0.0, max=10.0, doc="wait for an ack before resending")
    retries: int = setting(5, min=0, max=50, doc="resends of an unacknowledged command")
    update_timeout_s: float = setting(
        4.0, unit="s", gt=0.0, max=60.0, doc="wait for ParameterUpdate after SetEnd or HeightCalc"
    )
    latency_s: float = setting(
        0.05, unit="s", min=0.0, max=1.0, doc="measurement time = receive time - latency_s"
    )
    dead_zone_timeout_s: float = setting(
        1.0, unit="s", gt=0.0, max=60.0, doc="no report this long counts as a dead zone"
    )
    # axis and sign mapping, sensor convention -> REP-103 (docs/drivers.md)
    swap_xy: bool = setting(False, doc="exchange the sensor's x and y before the signs")
    sign_x: int = setting(1, choices=(-1, 1), doc="sign applied to the (swapped) x")
    sign_y: int = setting(1, choices=(-1, 1), doc="sign applied to the (swapped) y")
    sign_angle: int = setting(1, choices=(-1, 1), doc="sign applied to the reported angle")
    angle_offset_rad: float = setting(
        0.0, unit="rad", min=-_PI, max=_PI, doc="added to the signed angle (marker frame)"
    )
    # the sensor's mounting pose in P's body frame
    sensor_x_m: float = setting(0.0, unit="m", min=-5.0, max=5.0, doc="sensor ahead of P")
    sensor_y_m: float = setting(0.0, unit="m", min=-5.0, max=5.0, doc="sensor left of P")
    sensor_yaw_rad: float = setting(0.0, unit="rad", min=-_PI, max=_PI, doc="sensor heading vs the body")
    # the marker (or StarGazer map) frame in the robot's map frame
    map_x_m: float = setting(0.0, unit="m", min=-1e4, max=1e4, doc="marker frame origin x in the map")
    map_y_m: float = setting(0.0, unit="m", min=-1e4, max=1e4, doc="marker frame origin y in the map")
    map_yaw_rad: float = setting(0.0, unit="rad", min=-_PI, max=_PI, doc="marker frame heading in the map")
    # sensor configuration written at open (empty / 0 / False = leave the sensor's value)
    mark_type: str = setting("", choices=("", *MARK_TYPES), doc="marker type (MarkType)")
    mark_height_mm: int = setting(0, unit="mm", min=0, max=10000, doc="marker height (MarkHeight)")
    height_fix: str = setting("", choices=("", "Yes", "No"), doc="use the fixed MarkHeight (HeightFix)")
    mark_mode: str = setting("", choices=("", *MARK_MODES), doc="Alone or Map (MarkMode)")
    run_height_calc: bool = setting(False, doc="run HeightCalc at open (marker in view)")

    def __post_init__(self) -> None:
        check_settings(self)

    def parameter_writes(self) -> list[tuple[str, str]]:
        """The (parameter, value) writes these settings ask for, in the order they are sent."""
        out: list[tuple[str, str]] = []
        if self.mark_type:
            out.append(("MarkType", self.mark_type))
        if self.height_fix:
            out.append(("HeightFix", self.height_fix))
        if self.mark_height_mm:
            out.append(("MarkHeight", str(self.mark_height_mm)))
        if self.mark_mode:
            out.append(("MarkMode", self.mark_mode))
        return out


class StarGazerSensor(DeviceDriver[StarGazerSettings]):
    """A StarGazer on a serial port, as a PositionSensor."""

    def __init__(self, settings: StarGazerSettings, *, transports: TransportFactory | None = None) -> None:
        super().__init__("stargazer", settings, transports)
        self.version = ""  # the sensor's Version answer ("" if it gave none)
        self.last_map_id: int | None = None  # the last ~*MAPID| seen
        self._ser: SerialLike | None = None
        self._decoder = StarGazerDecoder()
        self._fix: PositionFix | None = None
        self._in_dead_zone = False
        self._silent = False
        self._last_report_s: float | None = None  # report or dead-zone message (sensor alive)
        self._first_poll_s: float | None = None
        self._synced = False  # a good frame seen since open (errors before it are not counted)

    # ------------------------------------------------------------------ PositionSensor

    @property
    def opened(self) -> bool:
        return self._ser is not None

    @property
    def in_dead_zone(self) -> bool:
        """No marker in view: the last message said so, or nothing came for dead_zone_timeout_s."""
        return self._in_dead_zone

    @property
    def silent(self) -> bool:
        """Nothing at all (no report, no dead-zone message) for dead_zone_timeout_s."""
        return self._silent

    def take_fix(self) -> PositionFix | None:
        fix, self._fix = self._fix, None
        return fix

    def open(self) -> None:
        """Open the port and run the start-up handshake (blocks; DriverError on failure)."""
        if self._ser is not None:
            return
        cfg = self.settings
        try:
            self._ser = self._transports.open_serial(
                cfg.port, cfg.baudrate, owner=self.name, bytesize=serial.EIGHTBITS,
                parity=serial.PARITY_NONE, stopbits=serial.STOPBITS_ONE, timeout=0,
                write_timeout=0.5, xonxoff=False, rtscts=False, dsrdtr=False,
            )  # fmt: skip
            self._ser.reset_input_buffer()
        except (serial.SerialException, OSError, ValueError) as exc:
            self._ser = None
            raise DriverOpenError(f"StarGazer: cannot open {cfg.port}: {exc}") from exc
        self._decoder = StarGazerDecoder()
        self._fix, self._last_report_s, self._first_poll_s = None, None, None
        self._in_dead_zone = self._silent = self._synced = False
        try:
            self._handshake()
        except BaseException:
            self._close_port()
            raise

    def close(self) -> None:
        """CalcStop (best effort, no wait) and close the port."""
        self._active = False
        if self._ser is None:
            return
        with contextlib.suppress(DriverError):
            self._send(command("CalcStop"))
        self._close_port()

    def poll(self, now_s: float) -> None:
        """Read what is waiting (never blocks), decode it, keep the newest fix, update the flags."""
        ser = self._ser
        if ser is None:
            return
        if self._first_poll_s is None:
            self._first_poll_s = now_s
        try:
            waiting = ser.in_waiting
            data = ser.read(min(max(waiting, 1), MAX_READ))
        except (serial.SerialException, OSError) as exc:
            self.health.errors += 1
            self.health.last_error = f"read {self.settings.port}: {exc}"
            if self._vanished(exc):
                raise DriverFault(f"StarGazer: port {self.settings.port} vanished: {exc}") from exc
            data = b""
        if data:
            self._process(self._decoder.feed(data), now_s)
        since = self._last_report_s if self._last_report_s is not None else self._first_poll_s
        silent = now_s - since > self.settings.dead_zone_timeout_s
        if silent and not self._silent:
            self.health.timeouts += 1
            self.health.last_error = f"no report for {self.settings.dead_zone_timeout_s:g} s"
        self._silent = silent
        if silent:
            self._in_dead_zone = True

    # ------------------------------------------------------------------ running

    def _process(self, messages: list[Message], now_s: float) -> None:
        newest: PositionReport | None = None
        for msg in messages:
            if isinstance(msg, DecodeError):
                if self._synced:
                    self.health.malformed += 1
                    self.health.last_error = f"malformed: {msg.reason}"
                continue
            self._synced = True
            self.health.messages += 1
            self.health.last_rx_s = now_s
            if isinstance(msg, PositionReport):
                self._last_report_s = now_s
                self._in_dead_zone = False
                if msg.mode != "Z":
                    newest = msg
            elif isinstance(msg, DeadZone):
                self._last_report_s = now_s
                self._in_dead_zone = True
            elif isinstance(msg, MapId):
                self.last_map_id = msg.id
        if newest is not None:
            self._fix = to_fix(newest.markers[0], self.settings, now_s - self.settings.latency_s)

    def _vanished(self, exc: BaseException) -> bool:
        """Whether a read error means the device is gone (unplugged, pty master closed)."""
        if not os.path.exists(self.settings.port):
            return True
        if isinstance(exc, OSError) and exc.errno in _VANISHED_ERRNOS:
            return True
        text = str(exc)
        return "returned no data" in text or any(f"[Errno {e}]" in text for e in _VANISHED_ERRNOS)

    # ------------------------------------------------------------------ start-up

    def _handshake(self) -> None:
        cfg = self.settings
        self._transact(command("CalcStop"), "CalcStop", _ack("CalcStop"))
        self._read_version()
        writes = cfg.parameter_writes()
        for name, value in writes:
            self._transact(write_param(name, value), f"{name}|{value}", _ack(name))
        if writes:
            self._flash("SetEnd")
        if cfg.run_height_calc:
            self._flash("HeightCalc")
        self._transact(
            command("CalcStart"),
            "CalcStart",
            lambda m: _ack("CalcStart")(m) or isinstance(m, (PositionReport, DeadZone)),
        )
        log.info("StarGazer on %s started (version %r)", cfg.port, self.version)

    def _read_version(self) -> None:
        try:
            msg = self._transact(
                read_param("Version"),
                "Version read",
                lambda m: isinstance(m, Value) and m.name == "Version",
                attempts=min(2, self.settings.retries + 1),
            )
        except DriverTimeout as exc:
            log.warning("StarGazer on %s: %s; carrying on", self.settings.port, exc)
            return
        assert isinstance(msg, Value)
        self.version = msg.value
        log.info("StarGazer on %s: version %s", self.settings.port, msg.value)

    def _flash(self, name: str) -> None:
        """A command that ends with ~!ParameterUpdate` (SetEnd, HeightCalc): ack, then the update."""
        got = self._transact(command(name), name, lambda m: _ack(name)(m) or isinstance(m, ParameterUpdate))
        if isinstance(got, ParameterUpdate):
            return
        timeout = self.settings.update_timeout_s
        if self._wait(lambda m: isinstance(m, ParameterUpdate), timeout) is None:
            self.health.timeouts += 1
            raise DriverTimeout(
                f"StarGazer on {self.settings.port}: {name} acknowledged but no ~!ParameterUpdate` "
                f"within {timeout:g} s (flash write)"
            )

    def _transact(
        self, frame: bytes, what: str, done: Callable[[Message], bool], attempts: int | None = None
    ) -> Message:
        """Send frame until a message satisfying done arrives; DriverTimeout after the attempts."""
        cfg = self.settings
        n = cfg.retries + 1 if attempts is None else attempts
        for _ in range(n):
            self._send(frame)
            got = self._wait(done, cfg.ack_timeout_s)
            if got is not None:
                return got
            self.health.timeouts += 1
        raise DriverTimeout(
            f"StarGazer on {cfg.port}: no answer to {what} after {n} attempt(s) "
            f"({cfg.ack_timeout_s:g} s each); check power, wiring and the baud rate ({cfg.baudrate})"
        )

    def _wait(self, done: Callable[[Message], bool], timeout_s: float) -> Message | None:
        deadline = self._transports.monotonic() + timeout_s
        while True:
            for msg in self._read_blocking_step():
                if done(msg):
                    return msg
            if self._transports.monotonic() >= deadline:
                return None
            self._transports.sleep(_WAIT_STEP_S)

    def _read_blocking_step(self) -> list[Message]:
        assert self._ser is not None
        try:
            data = self._ser.read(max(self._ser.in_waiting, 1))
        except (serial.SerialException, OSError) as exc:
            raise DriverError(f"StarGazer: reading {self.settings.port} failed: {exc}") from exc
        messages = self._decoder.feed(data) if data else []
        for msg in messages:
            if not isinstance(msg, DecodeError):
                self._synced = True
            elif self._synced:  # bytes before the first good frame: the port opened mid-frame
                self.health.malformed += 1
        return messages

    def _send(self, frame: bytes) -> None:
        """Write one frame byte by byte with the vendor's pause between bytes."""
        assert self._ser is not None
        pause = self.settings.byte_pause_s
        try:
            for i in range(len(frame)):
                if i and pause > 0.0:
                    self._transports.sleep(pause)
                self._ser.write(frame[i : i + 1])
        except (serial.SerialException, OSError) as exc:
            raise DriverError(f"StarGazer: writing to {self.settings.port} failed: {exc}") from exc

    def _close_port(self) -> None:
        ser, self._ser = self._ser, None
        if ser is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                ser.close()


def _ack(name: str) -> Callable[[Message], bool]:
    return lambda m: isinstance(m, Ack) and m.name == name
