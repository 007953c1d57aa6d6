"""The WitMotion WT901 / JY901 IMU backend ("imu", "witmotion"): pyserial, non-blocking, REP-103.

``poll(now_s)`` reads the bytes waiting on the port (never blocks), decodes them and keeps the latest
``ImuSample``. A sample is made when an angular-rate packet (0x52) arrives: it carries that gyro and
the latest acceleration (0x51) and attitude (0x53, or 0x59 with ``use_quaternion``) received before
it; acceleration and attitude are nan until their first packet. The device sends its packets of one
cycle in type order (0x51, 0x52, 0x53, ...), so the attitude in a sample is one output period older
than its gyro. Sample time = the poll's time - ``latency_s``.

Mounting (body frame B: x forward, y left, z up; device frame D as printed on the module):
``R_BD = Rz(yaw_offset_rad) * diag(1, z_sign, z_sign)``. z_sign = -1 is a module mounted upside
down (turned 180 deg about its x axis), yaw_offset_rad the angle from body x to device x about body
z. Vectors go ``v_B = R_BD v_D``; the attitude goes ``R_WB = R_WD R_BD^T`` (so an upside-down module,
which reports roll near 180 deg, gives roll 0 and the heading of the body). The device's yaw origin
is its own (power-up heading, or magnetic north in 9-axis mode): the body yaw it gives is relative.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass
from typing import Any

import serial
from wmr.drivers.errors import DriverError, DriverOpenError, DriverTimeout
from wmr.drivers.interfaces import ImuSample
from wmr.drivers.lifecycle import DeviceDriver
from wmr.drivers.settings import SettingError, check_settings, setting
from wmr.drivers.transport import TransportFactory
from wmr.drivers.witmotion import protocol as wp

#: The rates ``configure_rate_hz`` may ask for (0 = leave the device's rate).
CONFIG_RATES_HZ = (0, 1, 2, 5, 10, 20, 50, 100, 200)
#: At most this many bytes are decoded per poll; an older backlog (after a stall) is dropped.
MAX_POLL_BYTES = 1024

_SERIAL_ERRORS = (serial.SerialException, OSError)

Matrix = tuple[float, float, float, float, float, float, float, float, float]  # row-major 3x3


@dataclass(frozen=True, slots=True)
class WitMotionSettings:
    """Settings of the WitMotion serial IMU."""

    port: str = setting("/dev/wmr-imu", doc="serial device (a udev symlink to the IMU's tty)")
    baudrate: int = setting(
        115200, unit="Bd", choices=sorted(wp.BAUD_CODES), doc="9600 on bare modules, 115200 on USB models"
    )
    configure_rate_hz: int = setting(
        0,
        unit="Hz",
        choices=CONFIG_RATES_HZ,
        doc="0 = leave the device's output rate; else unlock and write the rate register at open",
    )
    save_config: bool = setting(False, doc="save the configuration written at open in the device's flash")
    z_sign: int = setting(
        1, choices=(1, -1), doc="+1: device z up; -1: mounted upside down (180 deg about x)"
    )
    yaw_offset_rad: float = setting(
        0.0, unit="rad", min=-math.pi, max=math.pi, doc="angle from body x to device x, about body z"
    )
    latency_s: float = setting(
        0.0, unit="s", min=0.0, max=1.0, doc="sample time = receive time - latency (filter and transfer)"
    )
    use_quaternion: bool = setting(
        False, doc="attitude from the 0x59 quaternion packet (else from the 0x53 angle packet)"
    )
    stale_timeout_s: float = setting(
        0.1, unit="s", gt=0.0, doc="no new sample for this long counts one timeout (health) and sets stale"
    )
    config_gap_s: float = setting(
        0.05, unit="s", min=0.0, max=1.0, doc="pause after each configuration write at open"
    )
    reopen_interval_s: float = setting(
        1.0, unit="s", min=0.0, doc="after a serial error in poll, retry opening this often (0 = never)"
    )

    def __post_init__(self) -> None:
        check_settings(self)
        if not self.port:
            raise SettingError("port", "a serial device path", self.port)


# ---------------------------------------------------------------------------------------- mounting


def euler_to_matrix(roll: float, pitch: float, yaw: float) -> Matrix:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (Z-Y-X Tait-Bryan, as the device reports its angles)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return (
        cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,
        sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,
        -sp, cp * sr, cp * cr,
    )  # fmt: skip


def matrix_to_euler(m: Matrix) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of a rotation matrix, Z-Y-X; pitch in [-pi/2, pi/2]."""
    roll = math.atan2(m[7], m[8])
    pitch = math.asin(max(-1.0, min(1.0, -m[6])))
    yaw = math.atan2(m[3], m[0])
    return roll, pitch, yaw


def quaternion_to_matrix(w: float, x: float, y: float, z: float) -> Matrix | None:
    """The rotation of a quaternion (normalised here); None for a zero quaternion."""
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not n > 1e-6:
        return None
    w, x, y, z = w / n, x / n, y / n, z / n
    return (
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    )  # fmt: skip


def matmul(a: Matrix, b: Matrix) -> Matrix:
    return (
        a[0] * b[0] + a[1] * b[3] + a[2] * b[6], a[0] * b[1] + a[1] * b[4] + a[2] * b[7],
        a[0] * b[2] + a[1] * b[5] + a[2] * b[8],
        a[3] * b[0] + a[4] * b[3] + a[5] * b[6], a[3] * b[1] + a[4] * b[4] + a[5] * b[7],
        a[3] * b[2] + a[4] * b[5] + a[5] * b[8],
        a[6] * b[0] + a[7] * b[3] + a[8] * b[6], a[6] * b[1] + a[7] * b[4] + a[8] * b[7],
        a[6] * b[2] + a[7] * b[5] + a[8] * b[8],
    )  # fmt: skip


def transpose(m: Matrix) -> Matrix:
    return (m[0], m[3], m[6], m[1], m[4], m[7], m[2], m[5], m[8])


class Mounting:
    """Device axes <-> body axes: ``R_BD = Rz(yaw_offset) * diag(1, z_sign, z_sign)``."""

    def __init__(self, z_sign: int = 1, yaw_offset_rad: float = 0.0) -> None:
        if z_sign not in (1, -1):
            raise ValueError(f"z_sign must be +1 or -1, got {z_sign!r}")
        c, s, k = math.cos(yaw_offset_rad), math.sin(yaw_offset_rad), float(z_sign)
        self.identity = z_sign == 1 and yaw_offset_rad == 0.0
        self.r_bd: Matrix = (c, -s * k, 0.0, s, c * k, 0.0, 0.0, 0.0, k)
        self.r_db: Matrix = transpose(self.r_bd)

    def to_body(self, x: float, y: float, z: float) -> tuple[float, float, float]:
        if self.identity:
            return x, y, z
        return _apply(self.r_bd, x, y, z)

    def to_device(self, x: float, y: float, z: float) -> tuple[float, float, float]:
        if self.identity:
            return x, y, z
        return _apply(self.r_db, x, y, z)

    def body_attitude(self, r_wd: Matrix) -> tuple[float, float, float]:
        """Body (roll, pitch, yaw) from the device's attitude matrix R_WD."""
        return matrix_to_euler(r_wd if self.identity else matmul(r_wd, self.r_db))

    def device_attitude(self, r_wb: Matrix) -> Matrix:
        """The device's attitude matrix R_WD for a body attitude R_WB (for emulators)."""
        return r_wb if self.identity else matmul(r_wb, self.r_bd)


def _apply(m: Matrix, x: float, y: float, z: float) -> tuple[float, float, float]:
    return (
        m[0] * x + m[1] * y + m[2] * z,
        m[3] * x + m[4] * y + m[5] * z,
        m[6] * x + m[7] * y + m[8] * z,
    )


# ---------------------------------------------------------------------------------------- driver

_NAN3 = (math.nan, math.nan, math.nan)


class WitMotionImu(DeviceDriver[WitMotionSettings]):
    """A WitMotion WT901-family IMU on a serial port (implements ``wmr.drivers.interfaces.Imu``)."""

    def __init__(
        self,
        settings: WitMotionSettings,
        *,
        name: str = "witmotion_imu",
        transports: TransportFactory | None = None,
    ) -> None:
        super().__init__(name, settings, transports)
        self.decoder = wp.WitMotionDecoder()
        self.mounting = Mounting(settings.z_sign, settings.yaw_offset_rad)
        self.samples = 0  # ImuSamples made (one per angular-rate packet)
        self.dropped_bytes = 0  # backlog dropped by the MAX_POLL_BYTES cap
        self.reopens = 0
        self.temperature_c = math.nan
        self.magnetic_raw: tuple[int, int, int] | None = None  # device axes, raw counts
        self.device_time: wp.Time | None = None
        self._port: Any = None
        self._opened = False
        self._latest: ImuSample | None = None
        self._accel = _NAN3
        self._attitude = _NAN3
        self._stale = False
        self._since_s: float | None = None  # first poll after open: the staleness origin
        self._sample_rx_s = -math.inf  # when the latest sample was received
        self._next_reopen_s = math.inf

    # ------------------------------------------------------------------ lifecycle

    @property
    def opened(self) -> bool:
        return self._opened

    @property
    def stale(self) -> bool:
        """No new sample (angular-rate packet) for more than stale_timeout_s, as of the last poll."""
        return self._stale

    def open(self) -> None:
        """Open the port (non-blocking reads) and write the configuration if asked for.

        Raises DriverOpenError (port missing, busy, permission) or DriverTimeout (a configuration
        write could not be sent), with the serial error as the cause."""
        if self._opened:
            return
        self._port = self._open_port()
        if self.settings.configure_rate_hz:
            try:
                self._configure()
            except DriverError:
                self._close_port()
                raise
            try:
                self._port.reset_input_buffer()  # drop what came at the old rate
            except _SERIAL_ERRORS as exc:
                self._close_port()
                raise DriverOpenError(f"{self.name}: {self.settings.port}: {exc}") from exc
        self.decoder.reset()
        self._opened = True
        self._stale = False
        self._since_s = None
        self._next_reopen_s = math.inf

    def close(self) -> None:
        self._active = False
        self._opened = False
        self._close_port()

    def latest(self) -> ImuSample | None:
        return self._latest

    def stats(self) -> dict[str, float | int | bool]:
        """Counters beyond DriverHealth, for telemetry."""
        d = self.decoder
        return {
            "samples": self.samples, "packets": d.packets, "skipped_packets": d.skipped,
            "resyncs": d.resyncs, "skipped_bytes": d.skipped_bytes, "dropped_bytes": self.dropped_bytes,
            "reopens": self.reopens, "stale": self._stale, "temperature_c": self.temperature_c,
        }  # fmt: skip

    # ------------------------------------------------------------------ poll

    def poll(self, now_s: float) -> None:
        """Read and decode what the device sent; never blocks; serial errors are counted."""
        if not self._opened:
            return
        if self._since_s is None:
            self._since_s = now_s
        if self._port is None:
            self._try_reopen(now_s)
        if self._port is not None:
            try:
                waiting = self._port.in_waiting
                data: bytes = self._port.read(waiting) if waiting else b""
            except _SERIAL_ERRORS as exc:
                self._serial_error(now_s, exc)
            else:
                if data:
                    self._decode(now_s, data)
        self._check_stale(now_s)

    def _decode(self, now_s: float, data: bytes) -> None:
        if len(data) > MAX_POLL_BYTES:
            cut = len(data) - MAX_POLL_BYTES
            self.dropped_bytes += cut
            self.health.dropped += -(-cut // wp.PACKET_LEN)  # in packets' worth
            data = data[cut:]
            self.decoder.reset()
        dec = self.decoder
        malformed0 = dec.malformed
        good = 0
        for p in dec.feed(data):
            if isinstance(p, wp.AngularRate):
                self._on_rate(now_s, p)
            elif isinstance(p, wp.Acceleration):
                self._accel = self.mounting.to_body(p.ax, p.ay, p.az)
                self.temperature_c = p.temp_c
            elif isinstance(p, wp.Angle):
                if not self.settings.use_quaternion:
                    r_wd = euler_to_matrix(p.roll, p.pitch, p.yaw)
                    self._attitude = self.mounting.body_attitude(r_wd)
            elif isinstance(p, wp.Quaternion):
                if self.settings.use_quaternion:
                    q = quaternion_to_matrix(p.q0, p.q1, p.q2, p.q3)
                    if q is not None:
                        self._attitude = self.mounting.body_attitude(q)
            elif isinstance(p, wp.Magnetic):
                self.magnetic_raw = (p.hx, p.hy, p.hz)
            elif isinstance(p, wp.Time):
                self.device_time = p
            else:
                continue  # DecodeError: counted through the decoder
            good += 1
        self.health.malformed += dec.malformed - malformed0
        if good:
            self.health.messages += good
            self.health.last_rx_s = now_s

    def _on_rate(self, now_s: float, p: wp.AngularRate) -> None:
        gx, gy, gz = self.mounting.to_body(p.wx, p.wy, p.wz)
        ax, ay, az = self._accel
        roll, pitch, yaw = self._attitude
        self._latest = ImuSample(now_s - self.settings.latency_s, gx, gy, gz, ax, ay, az, roll, pitch, yaw)
        self.samples += 1
        self.temperature_c = p.temp_c
        self._sample_rx_s = now_s
        self._stale = False

    def _check_stale(self, now_s: float) -> None:
        ref = self._sample_rx_s
        if self._since_s is not None and self._since_s > ref:
            ref = self._since_s
        if not self._stale and now_s - ref > self.settings.stale_timeout_s:
            self._stale = True
            self.health.timeouts += 1

    # ------------------------------------------------------------------ serial port

    def _open_port(self) -> Any:
        cfg = self.settings
        try:
            return self._transports.open_serial(
                cfg.port, cfg.baudrate, owner=self.name, timeout=0, write_timeout=1.0, exclusive=True
            )
        except (*_SERIAL_ERRORS, ValueError) as exc:
            raise DriverOpenError(f"{self.name}: cannot open {cfg.port}: {exc}") from exc

    def _configure(self) -> None:
        cfg = self.settings
        writes = [wp.unlock(), wp.set_rate(cfg.configure_rate_hz)]
        if cfg.save_config:
            writes.append(wp.save())
        for frame in writes:
            try:
                self._port.write(frame)
                self._port.flush()
            except serial.SerialTimeoutException as exc:
                raise DriverTimeout(f"{self.name}: configuration write to {cfg.port} timed out") from exc
            except _SERIAL_ERRORS as exc:
                raise DriverOpenError(f"{self.name}: configuration write to {cfg.port}: {exc}") from exc
            if cfg.config_gap_s > 0.0:
                self._transports.sleep(cfg.config_gap_s)

    def _close_port(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            with contextlib.suppress(*_SERIAL_ERRORS):
                port.close()

    def _serial_error(self, now_s: float, exc: BaseException) -> None:
        self.health.errors += 1
        self.health.last_error = f"{type(exc).__name__}: {exc}"
        self._close_port()
        self.decoder.reset()
        interval = self.settings.reopen_interval_s
        self._next_reopen_s = now_s + interval if interval > 0.0 else math.inf

    def _try_reopen(self, now_s: float) -> None:
        """Reopen after a serial error (without writing the configuration again)."""
        if now_s < self._next_reopen_s:
            return
        try:
            self._port = self._open_port()
        except DriverOpenError as exc:
            self._serial_error(now_s, exc)
            return
        self.reopens += 1
