"""The WitMotion WT901 / JY901 serial protocol: pure decoding and encoding, no I/O.

Device -> host, 11-byte packets: ``0x55, type, 8 data bytes, SUM``, SUM = low byte of the sum of
bytes 0-9. The data are four little-endian int16 words (the time packet excepted):

====  ==============  =========================================  ================================
type  packet          words 0-2                                   word 3
====  ==============  =========================================  ================================
0x50  Time            YY MM DD hh mm ss (bytes), ms (uint16)
0x51  Acceleration    raw / 32768 * 16 g (g = 9.80665 m/s^2)      temperature raw / 100 degC
0x52  AngularRate     raw / 32768 * 2000 deg/s (given in rad/s)   temperature raw / 100 degC
0x53  Angle           roll, pitch, yaw raw / 32768 * 180 deg       version (raw)
                      (given in rad)
0x54  Magnetic        raw counts                                   temperature raw / 100 degC
0x59  Quaternion      q0..q3 raw / 32768 (four words, q0 = w)
====  ==============  =========================================  ================================

Values are in the *device's* axes; mounting and REP-103 are the driver's business.

Synchronisation: a candidate packet starts at a 0x55 byte. When its type is unknown or its checksum
is wrong the decoder moves on by ONE byte, not by a whole packet: a 0x55 byte inside the data of a
packet is common (any word with 0x55 in it), and skipping 11 bytes from a false header would skip
the start of the next real packet. Types the family may send but this decoder does not interpret
(0x55 port, 0x56 pressure, 0x57 position, 0x58 GPS, 0x5A GPS accuracy) are checked and skipped whole.

Host -> device, 5-byte register writes ``FF AA reg lo hi``: unlock ``FF AA 69 88 B5`` (newer
firmware ignores writes for ~10 s after power-up unless unlocked), then the write, then
save ``FF AA 00 00 00`` to keep it over a power cycle.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Final

HEADER: Final = 0x55
PACKET_LEN: Final = 11
GRAVITY_MPS2: Final = 9.80665

TYPE_TIME: Final = 0x50
TYPE_ACCELERATION: Final = 0x51
TYPE_ANGULAR_RATE: Final = 0x52
TYPE_ANGLE: Final = 0x53
TYPE_MAGNETIC: Final = 0x54
TYPE_QUATERNION: Final = 0x59

#: Types the family sends that are checked and skipped (not decoded): port, pressure, GPS...
SKIPPED_TYPES: Final = frozenset({0x55, 0x56, 0x57, 0x58, 0x5A})
DECODED_TYPES: Final = frozenset(
    {TYPE_TIME, TYPE_ACCELERATION, TYPE_ANGULAR_RATE, TYPE_ANGLE, TYPE_MAGNETIC, TYPE_QUATERNION}
)
KNOWN_TYPES: Final = DECODED_TYPES | SKIPPED_TYPES

ACCEL_SCALE: Final = 16.0 * GRAVITY_MPS2 / 32768.0  # m/s^2 per count
GYRO_SCALE: Final = math.radians(2000.0) / 32768.0  # rad/s per count
ANGLE_SCALE: Final = math.pi / 32768.0  # rad per count
TEMP_SCALE: Final = 0.01  # degC per count
QUAT_SCALE: Final = 1.0 / 32768.0

# Configuration registers and values (WT901 family; other WitMotion lines, e.g. HWT101, differ).
REG_SAVE: Final = 0x00
REG_RRATE: Final = 0x03
REG_BAUD: Final = 0x04
REG_KEY: Final = 0x69
KEY_UNLOCK: Final = 0xB588
RATE_ONCE: Final = 0x0C  # one packet set, then none
RATE_NONE: Final = 0x0D  # no output

#: Output rate (Hz) -> RRATE code. 125 Hz exists on the WT931 only.
RATE_CODES: Final[dict[float, int]] = {
    0.2: 0x01, 0.5: 0x02, 1.0: 0x03, 2.0: 0x04, 5.0: 0x05, 10.0: 0x06,
    20.0: 0x07, 50.0: 0x08, 100.0: 0x09, 125.0: 0x0A, 200.0: 0x0B,
}  # fmt: skip
#: Baud rate -> BAUD code.
BAUD_CODES: Final[dict[int, int]] = {
    4800: 1, 9600: 2, 19200: 3, 38400: 4, 57600: 5, 115200: 6, 230400: 7, 460800: 8, 921600: 9,
}  # fmt: skip

_WORDS = struct.Struct("<hhhh")
_TIME = struct.Struct("<BBBBBBH")
_CONFIG_HEAD = b"\xff\xaa"
_MAX_RAW = 64  # bytes of junk kept in a DecodeError


# ---------------------------------------------------------------------------------------- packets


@dataclass(frozen=True, slots=True)
class Acceleration:
    """Specific force in the device's axes (m/s^2) and the chip temperature (degC)."""

    ax: float
    ay: float
    az: float
    temp_c: float


@dataclass(frozen=True, slots=True)
class AngularRate:
    """Angular rate in the device's axes (rad/s) and the chip temperature (degC)."""

    wx: float
    wy: float
    wz: float
    temp_c: float


@dataclass(frozen=True, slots=True)
class Angle:
    """The device's Z-Y-X Euler angles (rad, each in [-pi, pi)) and the 4th word (version)."""

    roll: float
    pitch: float
    yaw: float
    version: int


@dataclass(frozen=True, slots=True)
class Magnetic:
    """Magnetic field in raw counts (device axes) and the chip temperature (degC)."""

    hx: int
    hy: int
    hz: int
    temp_c: float


@dataclass(frozen=True, slots=True)
class Quaternion:
    """The device's attitude quaternion, q0 = w (the family sends it unnormalised to 1/32768)."""

    q0: float
    q1: float
    q2: float
    q3: float


@dataclass(frozen=True, slots=True)
class Time:
    """The device's clock (two-digit year 20yy)."""

    yy: int
    month: int
    day: int
    hour: int
    minute: int
    second: int
    ms: int


@dataclass(frozen=True, slots=True)
class DecodeError:
    """Bytes that were not a packet: ``reason`` is "checksum", "unknown type 0x.." or "junk"."""

    reason: str
    raw: bytes


Measurement = Acceleration | AngularRate | Angle | Magnetic | Quaternion | Time
Packet = Measurement | DecodeError


# ---------------------------------------------------------------------------------------- decoding


def _decode(ptype: int, buf: bytearray | bytes, start: int) -> Measurement:
    """The measurement of a checked packet of a decoded type starting at buf[start]."""
    if ptype == TYPE_TIME:
        return Time(*_TIME.unpack_from(buf, start + 2))
    w0, w1, w2, w3 = _WORDS.unpack_from(buf, start + 2)
    if ptype == TYPE_ANGULAR_RATE:
        return AngularRate(w0 * GYRO_SCALE, w1 * GYRO_SCALE, w2 * GYRO_SCALE, w3 * TEMP_SCALE)
    if ptype == TYPE_ACCELERATION:
        return Acceleration(w0 * ACCEL_SCALE, w1 * ACCEL_SCALE, w2 * ACCEL_SCALE, w3 * TEMP_SCALE)
    if ptype == TYPE_ANGLE:
        return Angle(w0 * ANGLE_SCALE, w1 * ANGLE_SCALE, w2 * ANGLE_SCALE, w3)
    if ptype == TYPE_MAGNETIC:
        return Magnetic(w0, w1, w2, w3 * TEMP_SCALE)
    return Quaternion(w0 * QUAT_SCALE, w1 * QUAT_SCALE, w2 * QUAT_SCALE, w3 * QUAT_SCALE)


class WitMotionDecoder:
    """Incremental decoder: ``feed`` bytes as they come, get the packets completed by them.

    Counters (never reset, except by ``reset_counters``):

    - ``packets``: packets decoded and returned; ``skipped``: valid packets of SKIPPED_TYPES;
    - ``malformed``: DecodeErrors returned: each rejected candidate (a 0x55 byte followed by an
      unknown type or by a wrong checksum), plus each run of junk bytes met while in sync;
    - ``resyncs``: times the decoder lost sync (went from "the next byte should be a header" to
      hunting for one), whatever it took to find the next valid packet;
    - ``skipped_bytes``: bytes that were not part of a valid packet.

    The decoder starts (and restarts after ``reset``) out of sync: the bytes before the first valid
    packet (a port opened in the middle of a packet) are skipped_bytes, not a malformed junk run
    and not a resync; a rejected candidate there is still malformed.

    Results do not depend on how the stream is split across feeds (except the ``raw`` of junk).
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._synced = False
        self.reset_counters()

    def reset_counters(self) -> None:
        self.packets = 0
        self.skipped = 0
        self.malformed = 0
        self.resyncs = 0
        self.skipped_bytes = 0

    def reset(self) -> None:
        """Forget a partial packet (after the byte stream was cut, e.g. a reopen or a flush)."""
        self._buf.clear()
        self._synced = False

    @property
    def pending(self) -> int:
        """Bytes held waiting for the rest of a packet (at most PACKET_LEN - 1)."""
        return len(self._buf)

    def feed(self, data: bytes | bytearray) -> list[Packet]:
        buf = self._buf
        buf += data
        out: list[Packet] = []
        n = len(buf)
        i = 0
        while i < n:
            if buf[i] != HEADER:
                j = buf.find(HEADER, i)
                if j < 0:
                    j = n
                self._junk(bytes(buf[i : min(j, i + _MAX_RAW)]), j - i, out)
                i = j
                continue
            if n - i < 2:
                break
            ptype = buf[i + 1]
            if ptype not in KNOWN_TYPES:
                self._reject(f"unknown type 0x{ptype:02X}", bytes(buf[i : i + 2]), out)
                i += 1
                continue
            if n - i < PACKET_LEN:
                break
            if sum(buf[i : i + PACKET_LEN - 1]) & 0xFF != buf[i + PACKET_LEN - 1]:
                self._reject("checksum", bytes(buf[i : i + PACKET_LEN]), out)
                i += 1
                continue
            if ptype in DECODED_TYPES:
                out.append(_decode(ptype, buf, i))
                self.packets += 1
            else:
                self.skipped += 1
            self._synced = True
            i += PACKET_LEN
        del buf[:i]
        return out

    def _lose_sync(self) -> None:
        if self._synced:
            self._synced = False
            self.resyncs += 1

    def _junk(self, raw: bytes, count: int, out: list[Packet]) -> None:
        self.skipped_bytes += count
        if self._synced:
            self.malformed += 1
            out.append(DecodeError("junk", raw))
        self._lose_sync()

    def _reject(self, reason: str, raw: bytes, out: list[Packet]) -> None:
        self.skipped_bytes += 1
        self.malformed += 1
        out.append(DecodeError(reason, raw))
        self._lose_sync()


def decode_all(data: bytes) -> list[Packet]:
    """Decode a complete byte string at once (tests, tools)."""
    return WitMotionDecoder().feed(data)


# ---------------------------------------------------------------------------------------- encoding


def checksum(data: bytes | bytearray) -> int:
    """Low byte of the sum of the bytes."""
    return sum(data) & 0xFF


def frame(ptype: int, payload: bytes) -> bytes:
    """A packet of a type around 8 data bytes: header, type, data, checksum."""
    if len(payload) != PACKET_LEN - 3:
        raise ValueError(f"a WitMotion packet carries 8 data bytes, got {len(payload)}")
    if not 0 <= ptype <= 0xFF:
        raise ValueError(f"packet type must be a byte, got {ptype!r}")
    head = bytes((HEADER, ptype)) + payload
    return head + bytes((checksum(head),))


def to_int16(value: float, scale: float) -> int:
    """round(value / scale), saturated to int16 (e.g. +180 deg becomes 32767, as the device does)."""
    if not math.isfinite(value):
        raise ValueError(f"cannot encode {value!r}")
    return max(-32768, min(32767, round(value / scale)))


def frame_words(ptype: int, w0: int, w1: int, w2: int, w3: int) -> bytes:
    return frame(ptype, _WORDS.pack(w0, w1, w2, w3))


def encode(packet: Measurement) -> bytes:
    """The 11 bytes of a measurement packet (values are rounded to the device's resolution)."""
    p = packet
    if isinstance(p, Time):
        fields = (p.yy, p.month, p.day, p.hour, p.minute, p.second)
        if not all(0 <= f <= 0xFF for f in fields) or not 0 <= p.ms <= 0xFFFF:
            raise ValueError(f"time fields out of range: {p!r}")
        return frame(TYPE_TIME, _TIME.pack(*fields, p.ms))
    ptype: int
    values: tuple[float, float, float, float]
    scales: tuple[float, float, float, float]
    if isinstance(p, AngularRate):
        ptype, values = TYPE_ANGULAR_RATE, (p.wx, p.wy, p.wz, p.temp_c)
        scales = (GYRO_SCALE, GYRO_SCALE, GYRO_SCALE, TEMP_SCALE)
    elif isinstance(p, Acceleration):
        ptype, values = TYPE_ACCELERATION, (p.ax, p.ay, p.az, p.temp_c)
        scales = (ACCEL_SCALE, ACCEL_SCALE, ACCEL_SCALE, TEMP_SCALE)
    elif isinstance(p, Angle):
        ptype, values = TYPE_ANGLE, (p.roll, p.pitch, p.yaw, p.version)
        scales = (ANGLE_SCALE, ANGLE_SCALE, ANGLE_SCALE, 1.0)
    elif isinstance(p, Magnetic):
        ptype, values = TYPE_MAGNETIC, (p.hx, p.hy, p.hz, p.temp_c)
        scales = (1.0, 1.0, 1.0, TEMP_SCALE)
    elif isinstance(p, Quaternion):
        ptype, values = TYPE_QUATERNION, (p.q0, p.q1, p.q2, p.q3)
        scales = (QUAT_SCALE, QUAT_SCALE, QUAT_SCALE, QUAT_SCALE)
    else:
        raise TypeError(f"cannot encode {p!r}")
    w0, w1, w2, w3 = (to_int16(v, s) for v, s in zip(values, scales, strict=True))
    return frame_words(ptype, w0, w1, w2, w3)


# ---------------------------------------------------------------------------------------- configuration


def write_register(register: int, value: int) -> bytes:
    """``FF AA reg lo hi``: write a 16-bit value to a configuration register."""
    if not 0 <= register <= 0xFF or not 0 <= value <= 0xFFFF:
        raise ValueError(f"register write out of range: reg={register!r} value={value!r}")
    return _CONFIG_HEAD + bytes((register, value & 0xFF, value >> 8))


def unlock() -> bytes:
    """``FF AA 69 88 B5``: allow configuration writes (newer firmware)."""
    return write_register(REG_KEY, KEY_UNLOCK)


def save() -> bytes:
    """``FF AA 00 00 00``: keep the configuration over a power cycle."""
    return write_register(REG_SAVE, 0)


def set_rate(rate_hz: float) -> bytes:
    """Write the output rate register (0x03): one of RATE_CODES."""
    code = RATE_CODES.get(float(rate_hz))
    if code is None:
        raise ValueError(f"no WitMotion output rate {rate_hz!r} Hz; rates: {sorted(RATE_CODES)}")
    return write_register(REG_RRATE, code)


def set_baud(baudrate: int) -> bytes:
    """Write the baud register (0x04); the device switches at once (reopen the port at the new rate)."""
    code = BAUD_CODES.get(baudrate)
    if code is None:
        raise ValueError(f"no WitMotion baud rate {baudrate!r}; rates: {sorted(BAUD_CODES)}")
    return write_register(REG_BAUD, code)


def rate_from_code(code: int) -> float | None:
    """The output rate (Hz) of an RRATE code; 0.0 for "once" and "none", None if unknown."""
    if code in (RATE_ONCE, RATE_NONE):
        return 0.0
    for hz, c in RATE_CODES.items():
        if c == code:
            return hz
    return None


@dataclass(frozen=True, slots=True)
class ConfigWrite:
    register: int
    value: int


class ConfigDecoder:
    """The device side of configuration writes (used by the emulator): ``FF AA reg lo hi`` frames,
    resynchronising by one byte on anything else (counted in ``junk_bytes``)."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.junk_bytes = 0

    def feed(self, data: bytes | bytearray) -> list[ConfigWrite]:
        buf = self._buf
        buf += data
        out: list[ConfigWrite] = []
        i = 0
        n = len(buf)
        while i < n:
            if buf[i] != 0xFF:
                i += 1
                self.junk_bytes += 1
                continue
            if n - i < 2:
                break
            if buf[i + 1] != 0xAA:
                i += 1
                self.junk_bytes += 1
                continue
            if n - i < 5:
                break
            out.append(ConfigWrite(buf[i + 2], buf[i + 3] | (buf[i + 4] << 8)))
            i += 5
        del buf[:i]
        return out
