"""The Hagisonic StarGazer wire protocol, pure: frame decoder, command encoders, pose conversion.

Framing: ASCII messages ``~<type><body>``` (STX ``~``, ETX backquote), no checksum, no newline.
Types: ``@`` read, ``#`` write/command (host -> sensor), ``$`` value, ``!`` acknowledgement, ``*``
message, ``^`` position result (sensor -> host). Fields are separated by ``|``.

Position results come in three layouts (``PositionReport.layout``):

- ``fw209``  ``~^I2322|-131.56|+17.11|-25.64|171.98``` (mode I/F/Z, id, angle, x, y, z)
- ``multi``  ``~^1<id>|angle|x|y|z``` or ``~^2<id>|angle|x|y|z|<id>|angle|x|y|z``` (03.x firmware;
  the digit is the number of markers; mode is reported as ``I``)
- ``fw2008`` ``~^I-131.56|+17.11|-25.64|2322``` (mode, angle, x, y, id; no height: z is nan)

The decoder never raises on input: whatever arrives becomes messages and ``DecodeError`` records,
and its output does not depend on how the byte stream was split between ``feed`` calls.

Conversion (``to_fix``; ``from_pose`` is its exact inverse, used by the emulator), in three steps:

1. Axis mapping, sensor convention -> REP-103 in the marker frame (metres, radians)::

       (a, b)  = (y_cm, x_cm) if swap_xy else (x_cm, y_cm)
       x_s     = sign_x * a / 100,   y_s = sign_y * b / 100
       yaw_s   = sign_angle * radians(angle_deg) + angle_offset_rad

2. Marker frame -> map frame; (map_x_m, map_y_m, map_yaw_rad) is the marker frame's pose in the map::

       X_s = map_x + cos(map_yaw) x_s - sin(map_yaw) y_s
       Y_s = map_y + sin(map_yaw) x_s + cos(map_yaw) y_s
       Yaw_s = yaw_s + map_yaw

3. Sensor -> tracked point P; (sensor_x_m, sensor_y_m, sensor_yaw_rad) is the sensor's pose in P's
   body frame, so sensor = P o mount and P = sensor o mount^-1::

       phi = Yaw_s - sensor_yaw
       x_P = X_s - (cos(phi) sensor_x - sin(phi) sensor_y)
       y_P = Y_s - (sin(phi) sensor_x + cos(phi) sensor_y)
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Protocol

from wmr.drivers.interfaces import PositionFix

# What the package re-exports (wmr.drivers.stargazer).
__all__ = [
    "COMMANDS",
    "MARK_MODES",
    "MARK_TYPES",
    "MAX_FRAME",
    "PARAMETERS",
    "Ack",
    "Convention",
    "DeadZone",
    "DecodeError",
    "MapId",
    "MarkerPose",
    "Message",
    "Mounting",
    "ParameterUpdate",
    "PositionReport",
    "Request",
    "StarGazerDecoder",
    "Unknown",
    "Value",
    "command",
    "encode_report",
    "from_pose",
    "read_param",
    "to_fix",
    "write_param",
]

STX = 0x7E  # "~"
ETX = 0x60  # "`"
#: Longest frame body (bytes between STX and ETX) accepted; a longer one is dropped and counted.
MAX_FRAME = 128
#: How many bytes of a bad frame or a garbage run a DecodeError keeps (for logs).
RAW_KEEP = 48
#: Bytes ignored silently between frames (some adapters and firmware add line ends).
_IGNORED = b"\r\n"
_PRINTABLE = bytes(range(0x20, 0x7F))

_NUMBER = re.compile(r"[+-]?(?:\d+(?:\.\d*)?|\.\d+)")
_ID = re.compile(r"\d{1,10}")
_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_ ]*")
_WIRE_NAME = re.compile(r"[A-Za-z][A-Za-z0-9]*")
_WIRE_VALUE = re.compile(r"[A-Za-z0-9.+\- ]+")

#: Position modes of the letter layouts: I normal (alone or map), F building a map, Z height calc.
MODES = ("I", "F", "Z")
#: Commands (``~#<name>```) and parameters (``~@<name>```, ``~#<name>|<value>```) the vendor lists.
COMMANDS = ("CalcStart", "CalcStop", "SetEnd", "Reset", "HeightCalc")
PARAMETERS = (
    "Version",
    "MarkHeight",
    "HeightFix",
    "MarkType",
    "MarkMode",
    "IDNum",
    "RefID",
    "MapMode",
    "BaudRate",
)
MARK_TYPES = ("HLD1S", "HLD1L", "HLD2S", "HLD2L", "HLD3S", "HLD3L")
MARK_MODES = ("Alone", "Map")


# ---------------------------------------------------------------------------- messages


@dataclass(frozen=True, slots=True)
class MarkerPose:
    """One marker's result: the sensor's pose as the sensor reports it (degrees, cm)."""

    id: int
    angle_deg: float
    x_cm: float
    y_cm: float
    z_cm: float  # height of the marker above the sensor; math.nan when the layout has none


@dataclass(frozen=True, slots=True)
class PositionReport:
    """``~^...```: mode "I", "F" or "Z" and one or two markers (the first is the primary)."""

    mode: str
    markers: tuple[MarkerPose, ...]
    layout: str  # "fw209", "multi" or "fw2008"


@dataclass(frozen=True, slots=True)
class DeadZone:
    """``~*DeadZone``` (or ``~*Dead zone```): no marker in view."""


@dataclass(frozen=True, slots=True)
class MapId:
    """``~*MAPID|<id>```: a marker registered while building a map."""

    id: int


@dataclass(frozen=True, slots=True)
class Ack:
    """``~!<name>``` or ``~!<name>|<value>```: a command or parameter access acknowledged."""

    name: str
    value: str = ""


@dataclass(frozen=True, slots=True)
class Value:
    """``~$<name>|<value>```: the answer to a parameter read (value as text)."""

    name: str
    value: str


@dataclass(frozen=True, slots=True)
class ParameterUpdate:
    """``~!ParameterUpdate```: parameters written to flash (after SetEnd)."""


@dataclass(frozen=True, slots=True)
class Request:
    """``~#<name>[|<value>]``` or ``~@<name>```: a host command, as the sensor (emulator) sees it."""

    kind: str  # "#" write or command, "@" read
    name: str
    value: str = ""


@dataclass(frozen=True, slots=True)
class Unknown:
    """A well-framed printable message this decoder does not know (newer firmware)."""

    text: str


@dataclass(frozen=True, slots=True)
class DecodeError:
    """Something that is not a valid message; counted in ``StarGazerDecoder.malformed``."""

    reason: str
    raw: bytes


Message = PositionReport | DeadZone | MapId | Ack | Value | ParameterUpdate | Request | Unknown | DecodeError


# ---------------------------------------------------------------------------- decoder

_OUTSIDE, _IN_FRAME, _DISCARD = 0, 1, 2


class StarGazerDecoder:
    """Incremental frame decoder; ``feed`` returns the messages completed by the new bytes.

    Robustness rules: a ``~`` inside a frame abandons that frame (counted) and starts a new one; a
    body longer than MAX_FRAME is dropped (counted) and everything up to the next ``~`` is skipped;
    a frame with a byte outside printable ASCII is dropped (counted) at its ETX; a run of bytes
    between frames (other than CR/LF) is one DecodeError, reported when the next ``~`` arrives.
    """

    def __init__(self) -> None:
        self.frames = 0  # complete frames seen (good or bad)
        self.malformed = 0  # DecodeErrors returned
        self.skipped_bytes = 0  # bytes outside frames (garbage) and of dropped frames
        self._state = _OUTSIDE
        self._buf = bytearray()
        self._garbage = bytearray()  # first RAW_KEEP bytes of the current garbage run
        self._garbage_len = 0

    @property
    def pending(self) -> int:
        """Bytes of a frame begun but not finished (a capture that ends here was cut mid-frame)."""
        return len(self._buf) if self._state != _OUTSIDE else 0

    def reset(self) -> None:
        """Forget any partial frame or garbage run (counters are kept)."""
        self._state = _OUTSIDE
        self._buf.clear()
        self._garbage.clear()
        self._garbage_len = 0

    def feed(self, data: bytes) -> list[Message]:
        out: list[Message] = []
        i, n = 0, len(data)
        while i < n:
            if self._state != _IN_FRAME:
                j = data.find(b"~", i)
                end = n if j < 0 else j
                if self._state == _OUTSIDE and end > i:
                    self._add_garbage(data[i:end])
                else:
                    self.skipped_bytes += end - i
                if j < 0:
                    break
                self._flush_garbage(out)
                self._state = _IN_FRAME
                self._buf.clear()
                i = j + 1
                continue
            j_stx = data.find(b"~", i)
            j_etx = data.find(b"`", i)
            k = min((j for j in (j_stx, j_etx) if j >= 0), default=-1)
            self._buf += data[i : n if k < 0 else k]
            if len(self._buf) > MAX_FRAME:
                self._error(out, f"frame longer than {MAX_FRAME} bytes without ETX", self._buf)
                self.skipped_bytes += len(self._buf)
                self._buf.clear()
                self._state = _DISCARD
                i = n if k < 0 else k + (1 if k == j_etx else 0)
                continue
            if k < 0:
                break
            if k == j_etx:
                self.frames += 1
                out.append(self._frame(bytes(self._buf)))
                self._state = _OUTSIDE
                i = k + 1
            else:  # a new STX before the ETX
                self._error(out, "frame cut short by a new '~'", self._buf)
                self.skipped_bytes += len(self._buf)
                self._state = _OUTSIDE
                i = k
            self._buf.clear()
        return out

    def _add_garbage(self, chunk: bytes) -> None:
        junk = chunk.translate(None, _IGNORED)
        if not junk:
            return
        self.skipped_bytes += len(junk)
        self._garbage_len += len(junk)
        room = RAW_KEEP - len(self._garbage)
        if room > 0:
            self._garbage += junk[:room]

    def _flush_garbage(self, out: list[Message]) -> None:
        if self._garbage_len:
            self._error(out, f"{self._garbage_len} byte(s) outside a frame", self._garbage)
            self._garbage.clear()
            self._garbage_len = 0

    def _error(self, out: list[Message], reason: str, raw: bytes | bytearray) -> None:
        self.malformed += 1
        out.append(DecodeError(reason, bytes(raw[:RAW_KEEP])))

    def _frame(self, body: bytes) -> Message:
        msg = parse_body(body)
        if isinstance(msg, DecodeError):
            self.malformed += 1
            self.skipped_bytes += len(body) + 2
        return msg


def parse_body(body: bytes) -> Message:
    """One frame's body (between ``~`` and the backquote) as a message (DecodeError if invalid)."""
    raw = body[:RAW_KEEP]
    if not body:
        return DecodeError("empty frame", raw)
    if body.translate(None, _PRINTABLE):
        return DecodeError("non-printable or non-ASCII byte in frame", raw)
    text = body.decode("ascii")
    kind, rest = text[0], text[1:]
    if kind == "^":
        result = _position(rest)
        return result if isinstance(result, PositionReport) else DecodeError(result, raw)
    if kind == "*":
        return _notice(text, rest, raw)
    if kind in "!$#@":
        name, bar, value = rest.partition("|")
        if not _NAME.fullmatch(name):
            return DecodeError(f"bad name in '{kind}' message", raw)
        if kind == "!":
            return ParameterUpdate() if name == "ParameterUpdate" and not bar else Ack(name, value)
        if kind == "$":
            return Value(name, value) if bar else DecodeError("value message without '|'", raw)
        if kind == "@" and bar:
            return DecodeError("read request with a value", raw)
        return Request(kind, name, value)
    return Unknown(text)


def _notice(text: str, rest: str, raw: bytes) -> Message:
    if rest.replace(" ", "").lower() == "deadzone":
        return DeadZone()
    name, bar, value = rest.partition("|")
    if name == "MAPID" and bar:
        return MapId(int(value)) if _ID.fullmatch(value) else DecodeError("bad MAPID", raw)
    return Unknown(text)


def _number(field: str) -> float | None:
    return float(field) if _NUMBER.fullmatch(field) else None


def _marker(id_text: str, angle: str, x: str, y: str, z: str | None) -> MarkerPose | str:
    if not _ID.fullmatch(id_text):
        return f"bad marker id {id_text!r}"
    values = [_number(f) for f in (angle, x, y)]
    zv = math.nan if z is None else _number(z)
    if any(v is None for v in values) or zv is None:
        return "bad number in position result"
    a, xv, yv = (float(v) for v in values if v is not None)
    if abs(a) > 360.0:
        return f"angle {a} out of range"
    return MarkerPose(int(id_text), a, xv, yv, zv)


def _position(rest: str) -> PositionReport | str:
    """A position body (after ``^``) as a report, or the reason it is not one."""
    fields = rest.split("|")
    head = fields[0]
    if not head:
        return "empty position result"
    c = head[0]
    markers: list[MarkerPose | str] = []
    if c in MODES and len(fields) == 5:
        layout, mode = "fw209", c
        markers.append(_marker(head[1:], *fields[1:5]))
    elif c in MODES and len(fields) == 4:
        layout, mode = "fw2008", c
        markers.append(_marker(fields[3], head[1:], fields[1], fields[2], None))
    elif c in "12" and len(fields) == 5 * int(c):
        layout, mode = "multi", "I"
        markers.append(_marker(head[1:], *fields[1:5]))
        if c == "2":
            markers.append(_marker(*fields[5:10]))
    else:
        return f"position result of unknown layout ({len(fields)} fields, head {c!r})"
    good = [m for m in markers if isinstance(m, MarkerPose)]
    if len(good) != len(markers):
        return next(m for m in markers if isinstance(m, str))
    return PositionReport(mode, tuple(good), layout)


# ---------------------------------------------------------------------------- encoders


def _check_name(name: str) -> None:
    if not _WIRE_NAME.fullmatch(name):
        raise ValueError(f"not a StarGazer command or parameter name: {name!r}")


def command(name: str) -> bytes:
    """``~#<name>``` (CalcStart, CalcStop, SetEnd, Reset, HeightCalc)."""
    _check_name(name)
    return f"~#{name}`".encode("ascii")


def read_param(name: str) -> bytes:
    """``~@<name>```: answered by ``~!<name>``` then ``~$<name>|<value>```."""
    _check_name(name)
    return f"~@{name}`".encode("ascii")


def write_param(name: str, value: str | int) -> bytes:
    """``~#<name>|<value>```: acknowledged by ``~!<name>|<value>```; takes effect after SetEnd."""
    _check_name(name)
    text = str(value)
    if isinstance(value, bool) or not _WIRE_VALUE.fullmatch(text):
        raise ValueError(f"not a StarGazer parameter value: {value!r}")
    return f"~#{name}|{text}`".encode("ascii")


# ---------------------------------------------------------------------------- conversion


class Convention(Protocol):
    """The axis/sign mapping, mounting and map offset ``to_fix`` needs (StarGazerSettings has them)."""

    @property
    def swap_xy(self) -> bool: ...
    @property
    def sign_x(self) -> int: ...
    @property
    def sign_y(self) -> int: ...
    @property
    def sign_angle(self) -> int: ...
    @property
    def angle_offset_rad(self) -> float: ...
    @property
    def sensor_x_m(self) -> float: ...
    @property
    def sensor_y_m(self) -> float: ...
    @property
    def sensor_yaw_rad(self) -> float: ...
    @property
    def map_x_m(self) -> float: ...
    @property
    def map_y_m(self) -> float: ...
    @property
    def map_yaw_rad(self) -> float: ...


@dataclass(frozen=True, slots=True)
class Mounting:
    """A plain Convention (identity by default), for tests and the emulator."""

    swap_xy: bool = False
    sign_x: int = 1
    sign_y: int = 1
    sign_angle: int = 1
    angle_offset_rad: float = 0.0
    sensor_x_m: float = 0.0
    sensor_y_m: float = 0.0
    sensor_yaw_rad: float = 0.0
    map_x_m: float = 0.0
    map_y_m: float = 0.0
    map_yaw_rad: float = 0.0


def wrap_angle(a: float) -> float:
    """a in (-pi, pi]."""
    w = math.atan2(math.sin(a), math.cos(a))
    return math.pi if w == -math.pi else w


def to_fix(marker: MarkerPose, conv: Convention, t_s: float) -> PositionFix:
    """The pose of P in the map frame from one marker result (module docstring: the three steps)."""
    a, b = (marker.y_cm, marker.x_cm) if conv.swap_xy else (marker.x_cm, marker.y_cm)
    x_s = conv.sign_x * a / 100.0
    y_s = conv.sign_y * b / 100.0
    yaw_s = conv.sign_angle * math.radians(marker.angle_deg) + conv.angle_offset_rad
    cm, sm = math.cos(conv.map_yaw_rad), math.sin(conv.map_yaw_rad)
    xm = conv.map_x_m + cm * x_s - sm * y_s
    ym = conv.map_y_m + sm * x_s + cm * y_s
    phi = wrap_angle(yaw_s + conv.map_yaw_rad - conv.sensor_yaw_rad)
    c, s = math.cos(phi), math.sin(phi)
    x_p = xm - (c * conv.sensor_x_m - s * conv.sensor_y_m)
    y_p = ym - (s * conv.sensor_x_m + c * conv.sensor_y_m)
    return PositionFix(t_s, x_p, y_p, phi, marker.id)


def from_pose(x_p_m: float, y_p_m: float, phi_rad: float, conv: Convention) -> tuple[float, float, float]:
    """What the sensor reports (angle_deg in (-180, 180], x_cm, y_cm) when P is at this map pose."""
    c, s = math.cos(phi_rad), math.sin(phi_rad)
    xm = x_p_m + c * conv.sensor_x_m - s * conv.sensor_y_m
    ym = y_p_m + s * conv.sensor_x_m + c * conv.sensor_y_m
    cm, sm = math.cos(conv.map_yaw_rad), math.sin(conv.map_yaw_rad)
    dx, dy = xm - conv.map_x_m, ym - conv.map_y_m
    x_s = cm * dx + sm * dy
    y_s = -sm * dx + cm * dy
    yaw_s = phi_rad + conv.sensor_yaw_rad - conv.map_yaw_rad
    angle = math.degrees(wrap_angle(conv.sign_angle * (yaw_s - conv.angle_offset_rad)))
    a, b = conv.sign_x * x_s * 100.0, conv.sign_y * y_s * 100.0
    x_cm, y_cm = (b, a) if conv.swap_xy else (a, b)
    return angle, x_cm, y_cm


def encode_report(
    markers: tuple[MarkerPose, ...] | list[MarkerPose], layout: str = "fw209", mode: str = "I"
) -> bytes:
    """A position frame in one of the three layouts (the emulator's output; two decimals)."""

    def tail(m: MarkerPose) -> str:
        return f"{m.angle_deg:.2f}|{m.x_cm:+.2f}|{m.y_cm:+.2f}"

    if not markers:
        raise ValueError("a position report needs at least one marker")
    first = markers[0]
    if layout == "fw209":
        body = f"{mode}{first.id}|{tail(first)}|{first.z_cm:.2f}"
    elif layout == "fw2008":
        body = f"{mode}{tail(first)}|{first.id}"
    elif layout == "multi":
        if len(markers) > 2:
            raise ValueError("the multi-ID layout carries one or two markers")
        body = f"{len(markers)}" + "|".join(f"{m.id}|{tail(m)}|{m.z_cm:.2f}" for m in markers)
    else:
        raise ValueError(f"unknown layout {layout!r}")
    return f"~^{body}`".encode("ascii")
