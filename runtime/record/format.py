"""The wire format of a wmr recording (an MCAP file): topics, schemas, and their encoders and decoders.

High-rate topics are ROS 1 messages (MCAP message encoding ``ros1``, schema encoding ``ros1msg``),
which Foxglove decodes from the definitions below without any plugin; they are compact and carry
floats bit for bit. Low-rate topics (configuration, transport events, commands, the start-up clock,
gap markers, the summary) are JSON with a JSON schema.

| topic | encoding | one message per |
|---|---|---|
| ``/config`` | json | recording: YAML text, version, robot id, effective driver settings |
| ``/ticks`` | ros1 ``wmr/Tick`` | tick: start (clock, now_s, overrun streak, missed ticks), outputs (torques, state) |
| ``/can/<stream>/rx``, ``/tx`` | ros1 ``wmr/CanFrames`` | stream and 20 ms (at most 128 items, each with its tick) |
| ``/serial/<stream>/rx``, ``/tx`` | ros1 ``wmr/SerialChunks`` | likewise |
| ``/transport`` | json | open, open_failed, close, set_filters, reset_input_buffer |
| ``/commands`` | json | tick in which the loop took operator commands |
| ``/clock/startup`` | json | recording: the loop clock's values before tick 0 |
| ``/clock/drivers`` | json | segment (up to 256 values): the drivers' own clock's values, in order |
| ``/recorder/gap`` | json | gap: inputs dropped because the writer fell behind |
| ``/recorder/summary`` | json | recording (last message): counts, drops, how the run ended |
| ``/drivers/<kind>/rx``, ``/tx`` | ros1 ``wmr/DriverCalls`` | fake drivers: device kind and 20 ms of interface calls |
"""

from __future__ import annotations

import dataclasses
import math
import struct
from dataclasses import dataclass
from typing import Any

from wmr.runtime.record.json_schemas import RECORDING_JSON_SCHEMAS

FORMAT = "wmr-recording"
FORMAT_VERSION = 1
# wmr replay reads a recording whole: a larger file is refused (about 5 hours of the robot at ~115 KB/s).
RECORDING_MAX_BYTES = 2 * 1024 * 1024 * 1024

TOPIC_CONFIG = "/config"
TOPIC_TICKS = "/ticks"
TOPIC_CLOCK = "/clock/startup"
# The drivers' own clock (TransportFactory.monotonic: their blocking phases' deadlines), in call order
# per segment. Added within format version 1: optional, older readers skip it (a replay of a file
# without it reads the real clock, as before).
TOPIC_DRIVER_CLOCK = "/clock/drivers"
TOPIC_COMMANDS = "/commands"
TOPIC_TRANSPORT = "/transport"
TOPIC_GAP = "/recorder/gap"
TOPIC_SUMMARY = "/recorder/summary"

# /config's "tick_clock": the tick's start is the scheduler's own clock read (files without the key:
# the loop read the clock once more after the scheduler; the replay clock drops that read's
# predecessor from the start-up values, so tick 0 starts at the same time).
TICK_CLOCK_SCHEDULER = "scheduler"

PHASES = ("startup", "tick", "after")
KIND_FRAME, KIND_NONE, KIND_ERROR = 0, 1, 2  # CanItem.kind
KIND_DATA, KIND_EMPTY = 0, 1  # SerialItem.kind (KIND_ERROR = 2 as for CAN)

# CanItem.flags
F_EXT, F_RTR, F_ERR, F_FD, F_BRS, F_ESI, F_TX_ECHO = 1, 2, 4, 8, 16, 32, 64
NO_AGE = -(2**31)  # CanItem.age_us: the bus gave the frame no timestamp

_SEP = "=" * 80

ROS1_SCHEMAS: dict[str, str] = {
    "wmr/Tick": """\
# One control tick: its start (the loop clock, now_s, the overrun streak and missed ticks the safety
# stage sees) and its outputs (the gated torques written to the drives, the safety state).
int32 tick
int64 t_ns               # loop clock at the start of the tick (ns, CLOCK_MONOTONIC)
int64 sleep_ns           # the deadline the loop slept to before this tick (0: it did not sleep, it was late)
float64 now_s            # runtime time of the tick
int32 overrun_streak
int32 missed_ticks
float64 tau_r_nm
float64 tau_l_nm
string state             # RUN, SLOW, STOP, ESTOP, FAULT ("" if the tick did not finish)
bool complete            # false: the tick started but did not finish (the run ended in it)
""",
    "wmr/CanFrames": f"""\
# What one CAN stream (a bus opened by one driver) passed, in order, over up to 20 ms.
wmr/CanItem[] items
{_SEP}
MSG: wmr/CanItem
uint8 kind               # 0 a frame, 1 recv() returned None, 2 an exception (error: JSON)
uint8 phase              # 0 startup (driver open, start-up wait, activate), 1 tick, 2 after the tick
int32 tick               # the tick (-1 in the start-up phase)
int32 us                 # receive time: us after the tick's start (the log time of its /ticks
                         # message); in start-up, after the recording's start (created_unix_ns)
uint32 id
uint8 flags              # 1 extended, 2 remote, 4 error frame, 8 FD, 16 BRS, 32 ESI, 64 not rx
uint8 dlc
uint8[] data
int32 age_us             # receive time - the bus's timestamp of the frame (us); -2147483648: none
int32 timeout_us         # the recv() timeout; -1: None (blocking); sends: 0
string error
""",
    "wmr/DriverCalls": f"""\
# A recording at the driver interface (fake drivers: runtime/record/driver_calls.py). rx: what one
# device's interface methods returned to the loop; tx: the calls the loop made that matter for the
# outputs. In order, over up to 20 ms.
wmr/DriverCall[] items
{_SEP}
MSG: wmr/DriverCall
uint8 call               # rx: 0 latest, 1 take_fix, 2 fault, 3 enabled, 4 reset_fault's answer,
                         # 5 in_dead_zone, 6 count, 7 geometry; tx: 16 open, 17 activate,
                         # 18 deactivate, 19 close, 20 (reserved: poll), 21 command,
                         # 22 write, 23 quick_stop, 24 reset_fault
uint8 phase              # 0 startup, 1 tick, 2 after the tick
int32 tick               # the tick (-1 in the start-up phase)
uint32 n                 # ordinal: the n-th call of this name on this driver in its phase or tick
                         # (from 0); a read is written when its value changes (implied until then)
uint8 form               # 0 a value, 1 None, 2 an exception (text: JSON)
float64[] values         # the sample's fields in order (bools 0/1), or the call's arguments:
                         # latest (drives) t_s psi_r psi_l psi_r_dot psi_l_dot tau_r tau_l;
                         # command tau_r tau_l; write / reset_fault now_s
string text              # fault and reset_fault's answer; the exception
""",
    "wmr/SerialChunks": f"""\
# What one serial stream (a port opened by one driver) passed, in order, over up to 20 ms.
wmr/SerialItem[] items
{_SEP}
MSG: wmr/SerialItem
uint8 kind               # 0 bytes, 1 read() returned nothing (or, where: in_waiting, in_waiting
                         # was 0 and nothing was read after it), 2 an exception (error: JSON)
uint8 phase              # 0 startup, 1 tick, 2 after the tick
int32 tick               # the tick (-1 in the start-up phase)
int32 us                 # receive time: us after the tick's start (the log time of its /ticks
                         # message); in start-up, after the recording's start (created_unix_ns)
int32 size               # bytes asked for (read)
string where             # the call: read, write, in_waiting
uint8[] data
string error
""",
}

JSON_SCHEMAS: dict[str, dict[str, Any]] = {
    "wmr.Config": {
        "type": "object",
        "description": "YAML text, version, robot id, effective driver settings",
    },
    "wmr.TransportEvent": {"type": "object"},
    "wmr.Commands": {"type": "object"},
    "wmr.StartupClock": {"type": "object", "properties": {"values_ns": {"type": "array"}}},
    "wmr.DriverClock": {
        "type": "object",
        "description": "values (s) the drivers' own clock returned in one segment, in call order",
        "properties": {
            "phase": {"type": "string"},
            "tick": {"type": "integer"},
            "values": {"type": "array"},
        },
    },
    "wmr.Gap": {
        "type": "object",
        "properties": {
            "first_tick": {"type": "integer"},
            "first_phase": {"type": "string"},
            "last_tick": {"type": "integer"},
            "last_phase": {"type": "string"},
            "dropped": {"type": "integer"},
            "dropped_total": {"type": "integer"},
        },
    },
    "wmr.Summary": {"type": "object"},
}
JSON_SCHEMAS.update(RECORDING_JSON_SCHEMAS)  # their real schemas, Foxglove-safe (json_schemas.py)

TOPIC_SCHEMA = {
    TOPIC_CONFIG: "wmr.Config",
    TOPIC_TICKS: "wmr/Tick",
    TOPIC_CLOCK: "wmr.StartupClock",
    TOPIC_DRIVER_CLOCK: "wmr.DriverClock",
    TOPIC_COMMANDS: "wmr.Commands",
    TOPIC_TRANSPORT: "wmr.TransportEvent",
    TOPIC_GAP: "wmr.Gap",
    TOPIC_SUMMARY: "wmr.Summary",
}


def stream_topic(kind: str, key: str, direction: str) -> str:
    return f"/{kind}/{key}/{direction}"


def schema_for_topic(topic: str) -> str:
    name = TOPIC_SCHEMA.get(topic)
    if name is not None:
        return name
    if topic.startswith("/can/"):
        return "wmr/CanFrames"
    if topic.startswith("/serial/"):
        return "wmr/SerialChunks"
    if topic.startswith("/drivers/"):
        return "wmr/DriverCalls"
    raise KeyError(topic)


# ---------------------------------------------------------------------------------------- segments

SEG_STARTUP = 0  # 0 = start-up, 2k + 1 = tick k, 2k + 2 = after tick k


def seg_tick(k: int) -> int:
    return 2 * k + 1


def seg_after(k: int) -> int:
    return 2 * k + 2


def seg_phase(seg: int) -> tuple[int, int]:
    """(phase, tick): (0, -1) start-up, (1, k) tick k, (2, k) after tick k."""
    if seg <= 0:
        return 0, -1
    k, r = divmod(seg - 1, 2)
    return (1, k) if r == 0 else (2, k)


def phase_seg(phase: int, tick: int) -> int:
    if phase == 0:
        return SEG_STARTUP
    if phase == 1:
        return seg_tick(tick)
    if phase == 2:
        return seg_after(tick)
    raise ValueError(f"unknown phase {phase}")


def seg_text(seg: int) -> str:
    phase, tick = seg_phase(seg)
    return "start-up" if phase == 0 else (f"tick {tick}" if phase == 1 else f"after tick {tick}")


# ---------------------------------------------------------------------------------------- json values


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


def error_spec(exc: BaseException) -> dict[str, Any]:
    """An exception as JSON, enough to raise an equivalent one in a replay
    (runtime/record/recording.py ``make_error``)."""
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


# ---------------------------------------------------------------------------------------- ros1 codec


class FormatError(ValueError):
    """A message that does not decode as its schema says."""


_I32 = struct.Struct("<i")
_I32X2 = struct.Struct("<ii")
_U32 = struct.Struct("<I")
_TICK_HEAD = struct.Struct("<iqqdiidd")
_COUNT = struct.Struct("<I")
_CAN_ITEM = struct.Struct("<BBiiIBB")
_SER_ITEM = struct.Struct("<BBiii")


@dataclass(slots=True)
class TickMsg:
    tick: int
    t_ns: int
    sleep_ns: int
    now_s: float
    overrun_streak: int
    missed_ticks: int
    tau_r_nm: float
    tau_l_nm: float
    state: str
    complete: bool


# Record items: field declarations alike in shape (kind, phase, tick first), no logic.
@dataclass(slots=True)
class CanItem:
    kind: int
    phase: int
    tick: int
    us: int = 0
    id: int = 0
    flags: int = 0
    dlc: int = 0
    data: bytes = b""
    age_us: int = NO_AGE
    timeout_us: int = 0
    error: str = ""


@dataclass(slots=True)
class SerialItem:
    kind: int
    phase: int
    tick: int
    us: int = 0
    size: int = 0
    where: str = "read"
    data: bytes = b""
    error: str = ""


def _str(s: str) -> bytes:
    b = s.encode()
    return _U32.pack(len(b)) + b


def _blob(b: bytes) -> bytes:
    return _U32.pack(len(b)) + b


def encode_tick(m: TickMsg) -> bytes:
    head = _TICK_HEAD.pack(
        m.tick, m.t_ns, m.sleep_ns, m.now_s, m.overrun_streak, m.missed_ticks, m.tau_r_nm, m.tau_l_nm
    )
    return head + _str(m.state) + (b"\x01" if m.complete else b"\x00")


def encode_can_batch(items: list[CanItem]) -> bytes:
    out = [_COUNT.pack(len(items))]
    for it in items:
        out.append(_CAN_ITEM.pack(it.kind, it.phase, it.tick, it.us, it.id, it.flags, it.dlc))
        out.append(_blob(it.data))
        out.append(_I32X2.pack(it.age_us, it.timeout_us))
        out.append(_str(it.error))
    return b"".join(out)


def encode_serial_batch(items: list[SerialItem]) -> bytes:
    out = [_COUNT.pack(len(items))]
    for it in items:
        out.append(_SER_ITEM.pack(it.kind, it.phase, it.tick, it.us, it.size))
        out.append(_str(it.where))
        out.append(_blob(it.data))
        out.append(_str(it.error))
    return b"".join(out)


class _Reader:
    __slots__ = ("buf", "pos")

    def __init__(self, buf: bytes) -> None:
        self.buf = buf
        self.pos = 0

    def take(self, s: struct.Struct) -> tuple[Any, ...]:
        if self.pos + s.size > len(self.buf):
            raise FormatError(f"ends at byte {len(self.buf)}, needs {self.pos + s.size}")
        v = s.unpack_from(self.buf, self.pos)
        self.pos += s.size
        return v

    def blob(self) -> bytes:
        (n,) = self.take(_U32)
        end = self.pos + n
        if end > len(self.buf):
            raise FormatError(f"a {n}-byte field runs past the end ({len(self.buf)} bytes)")
        b = self.buf[self.pos : end]
        self.pos = end
        return bytes(b)

    def text(self) -> str:
        try:
            return self.blob().decode()
        except UnicodeDecodeError as exc:
            raise FormatError(f"a text field is not UTF-8: {exc}") from None

    def done(self) -> None:
        if self.pos != len(self.buf):
            raise FormatError(f"{len(self.buf) - self.pos} bytes left over")


def decode_tick(data: bytes) -> TickMsg:
    r = _Reader(data)
    tick, t_ns, sleep_ns, now_s, streak, missed, tau_r, tau_l = r.take(_TICK_HEAD)
    state = r.text()
    (flag,) = r.take(struct.Struct("<B"))
    r.done()
    return TickMsg(tick, t_ns, sleep_ns, now_s, streak, missed, tau_r, tau_l, state, bool(flag))


def _check(kind: int, phase: int) -> None:
    if kind not in (0, 1, 2):
        raise FormatError(f"item kind {kind} is not 0, 1 or 2")
    if phase not in (0, 1, 2):
        raise FormatError(f"phase {phase} is not 0, 1 or 2")


def decode_can_batch(data: bytes) -> list[CanItem]:
    r = _Reader(data)
    (n,) = r.take(_COUNT)
    items: list[CanItem] = []
    for _ in range(n):
        kind, phase, tick, us, ident, flags, dlc = r.take(_CAN_ITEM)
        _check(kind, phase)
        payload = r.blob()
        age_us, timeout_us = r.take(_I32X2)
        items.append(CanItem(kind, phase, tick, us, ident, flags, dlc, payload, age_us, timeout_us, r.text()))
    r.done()
    return items


def decode_serial_batch(data: bytes) -> list[SerialItem]:
    r = _Reader(data)
    (n,) = r.take(_COUNT)
    items: list[SerialItem] = []
    for _ in range(n):
        kind, phase, tick, us, size = r.take(_SER_ITEM)
        _check(kind, phase)
        where = r.text()
        payload = r.blob()
        items.append(SerialItem(kind, phase, tick, us, size, where, payload, r.text()))
    r.done()
    return items
