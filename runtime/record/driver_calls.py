"""Recordings at the driver interface: the calls, their values, and their wire form.

Fake drivers read the simulated plant: there is no bus or port to record. What the loop receives is
what their interface methods (drivers/interfaces.py) return, so a recording of a run on fakes keeps
that: per device kind, each value a read returned (``latest()``, ``take_fix()``, ``fault``,
``enabled``, ``reset_fault``'s answer, ``geometry()`` ...) on the ``rx`` topic, and each call the
loop made that matters for the outputs (``command``, ``write``, ``quick_stop``, ``reset_fault``,
``activate``, ``open`` ...) on the ``tx`` topic, each with its segment (start-up, tick k, after
tick k) and its *ordinal* n (the n-th call of that name on that driver in that segment, from 0). A
read is written only when it returns another object than the call before (a new sample): the same
value is implied until then, and a replay gives it back at the same segment and ordinal (a replay
that reads less often in one tick is back in step at the next). An exception a call raised is written in
its place (and raised again by the replay at the same call). ``poll()`` is not written: nothing it
returns reaches the loop, and one that raises ends the run (or its start-up) in a tick that is then
not compared.

The ``/config`` message says which kind a recording is (``recording_kind``: ``transport`` for the
raw buses and ports, ``driver_interface`` for this); a file without the key is a raw one (they came
first). Topics: ``/drivers/<kind>/rx`` and ``/drivers/<kind>/tx``, ROS 1 ``wmr/DriverCalls``
(runtime/record/format.py), at most 128 items or ``batch_ms`` a message.
"""

from __future__ import annotations

import builtins
import json
import math
import struct
from dataclasses import dataclass, field
from typing import Any, Protocol

from wmr.drivers import errors as driver_errors
from wmr.drivers.interfaces import (
    ImuSample,
    ObstacleState,
    PositionFix,
    RangeReading,
    RangeSensorGeometry,
    TouchState,
    WheelState,
)
from wmr.runtime.record import format as rf

RECORDING_KIND = "recording_kind"  # the /config key
TRANSPORT = "transport"
DRIVER_INTERFACE = "driver_interface"
RECORDING_KINDS = (TRANSPORT, DRIVER_INTERFACE)
TOPIC_PREFIX = "/drivers/"

# Reads (rx): what an interface method or property returned.
LATEST, TAKE_FIX, FAULT, ENABLED, RESET_ANSWER, IN_DEAD_ZONE, COUNT, GEOMETRY = range(8)
N_READS = 8
# Calls (tx): what the loop asked of the driver.
OPEN, ACTIVATE, DEACTIVATE, CLOSE, POLL, COMMAND, WRITE, QUICK_STOP, RESET_FAULT = range(16, 25)
N_CALLS = 25
CALL_NAMES = {
    LATEST: "latest",
    TAKE_FIX: "take_fix",
    FAULT: "fault",
    ENABLED: "enabled",
    RESET_ANSWER: "reset_fault answer",
    IN_DEAD_ZONE: "in_dead_zone",
    COUNT: "count",
    GEOMETRY: "geometry",
    OPEN: "open",
    ACTIVATE: "activate",
    DEACTIVATE: "deactivate",
    CLOSE: "close",
    POLL: "poll",
    COMMAND: "command",
    WRITE: "write",
    QUICK_STOP: "quick_stop",
    RESET_FAULT: "reset_fault",
}
FORM_VALUE, FORM_NONE, FORM_ERROR = 0, 1, 2


def driver_topic(kind: str, direction: str) -> str:
    return f"{TOPIC_PREFIX}{kind}/{direction}"


def recording_kind(config: dict[str, Any]) -> str:
    """What a recording's ``/config`` says it recorded (files from before the key: the transports)."""
    return str(config.get(RECORDING_KIND, TRANSPORT))


# ---------------------------------------------------------------------------------------- values


def to_values(kind: str, code: int, value: Any) -> tuple[int, tuple[float, ...], str]:
    """(form, values, text) of what a call returned (reads) or was given (calls)."""
    if value is None:
        return FORM_NONE, (), ""
    if code in (FAULT, RESET_ANSWER):
        return FORM_VALUE, (), str(value)
    if code in (ENABLED, IN_DEAD_ZONE):
        return FORM_VALUE, (1.0 if value else 0.0,), ""
    if code == COUNT:
        return FORM_VALUE, (float(value),), ""
    if code == GEOMETRY:
        if isinstance(value, RangeSensorGeometry):
            return FORM_VALUE, (-1.0, *_geometry(value)), ""
        rows = tuple(value)
        return FORM_VALUE, (float(len(rows)), *(v for g in rows for v in _geometry(g))), ""
    if kind == "ranges" and code == LATEST:
        out: list[float] = []
        for r in value:
            out.extend((0.0, 0.0, 0.0, 0.0) if r is None else (1.0, r.t_s, float(r.sensor), r.range_m))
        return FORM_VALUE, tuple(out), ""
    # A NamedTuple sample (bools and ints as floats: exact) or a call's arguments.
    return FORM_VALUE, tuple(float(v) for v in value), ""


def _geometry(g: RangeSensorGeometry) -> tuple[float, float, float, float, float]:
    return (g.x_m, g.y_m, g.yaw_rad, g.fov_rad, g.max_range_m)


def _geometry_rows(v: tuple[float, ...]) -> tuple[RangeSensorGeometry, ...]:
    return tuple(RangeSensorGeometry(*v[i : i + 5]) for i in range(0, len(v), 5))


_SAMPLES: dict[str, Any] = {
    "drives": WheelState,
    "imu": ImuSample,
    "obstacle": ObstacleState,
    "touch": TouchState,
}


def from_values(kind: str, code: int, form: int, values: tuple[float, ...], text: str) -> Any:
    """The inverse of ``to_values``: the object the replayed driver returns (reads) or the arguments."""
    if form == FORM_NONE:
        return None
    if code in (FAULT, RESET_ANSWER):
        return text
    if code in (ENABLED, IN_DEAD_ZONE):
        return bool(values[0])
    if code == COUNT:
        return int(values[0])
    if code == GEOMETRY:
        if values and values[0] == -1.0:
            return RangeSensorGeometry(*values[1:6])
        return _geometry_rows(values[1:])
    if code == TAKE_FIX:
        t, x, y, yaw, marker = values
        return PositionFix(t, x, y, yaw, int(marker))
    if code != LATEST:
        return values
    if kind == "ranges":
        return tuple(
            RangeReading(values[i + 1], int(values[i + 2]), values[i + 3]) if values[i] else None
            for i in range(0, len(values), 4)
        )
    if kind == "obstacle":
        t, detected, dist = values
        return ObstacleState(t, bool(detected), dist)
    if kind == "touch":
        t, pressed = values
        return TouchState(t, bool(pressed))
    cls = _SAMPLES.get(kind)
    if cls is None:
        raise rf.FormatError(f"no sample type for a {kind} latest()")
    return cls(*values)


def make_driver_error(spec: dict[str, Any]) -> BaseException:
    """An exception like the one a driver call raised (runtime/record/format.py ``error_spec``)."""
    name = str(spec.get("type", ""))
    args = [a for a in spec.get("args", []) if isinstance(a, str | int | float | bool)]
    cls = getattr(driver_errors, name, None)
    if not (isinstance(cls, type) and issubclass(cls, Exception)):
        cls = getattr(builtins, name, None)
    if not (isinstance(cls, type) and issubclass(cls, Exception)):
        return driver_errors.DriverError(str(spec.get("text", name)))
    try:
        return cls(*args)
    except TypeError:
        return driver_errors.DriverError(str(spec.get("text", name)))


# ---------------------------------------------------------------------------------------- wire form

_ITEM = struct.Struct("<BBiIB")
_U32 = struct.Struct("<I")


@dataclass(slots=True)
class CallItem:
    """One recorded call (``wmr/DriverCall``)."""

    call: int
    phase: int
    tick: int
    n: int
    form: int = FORM_VALUE
    values: tuple[float, ...] = ()
    text: str = ""

    @property
    def seg(self) -> int:
        return rf.phase_seg(self.phase, self.tick)


def encode_calls(items: list[CallItem]) -> bytes:
    out = [_U32.pack(len(items))]
    for it in items:
        out.append(_ITEM.pack(it.call, it.phase, it.tick, it.n, it.form))
        out.append(_U32.pack(len(it.values)))
        if it.values:
            out.append(struct.pack(f"<{len(it.values)}d", *it.values))
        b = it.text.encode()
        out.append(_U32.pack(len(b)) + b)
    return b"".join(out)


def decode_calls(data: bytes) -> list[CallItem]:
    buf = memoryview(data)
    pos = 0

    def need(n: int) -> None:
        if pos + n > len(buf):
            raise rf.FormatError(f"ends at byte {len(buf)}, needs {pos + n}")

    need(4)
    (count,) = _U32.unpack_from(buf, 0)
    pos = 4
    items: list[CallItem] = []
    for _ in range(count):
        need(_ITEM.size + 4)
        call, phase, tick, n, form = _ITEM.unpack_from(buf, pos)
        (nv,) = _U32.unpack_from(buf, pos + _ITEM.size)
        pos += _ITEM.size + 4
        if call not in CALL_NAMES or phase not in (0, 1, 2) or form not in (0, 1, 2):
            raise rf.FormatError(f"call {call}, phase {phase}, form {form}: not a driver call")
        need(8 * nv + 4)
        values = struct.unpack_from(f"<{nv}d", buf, pos) if nv else ()
        pos += 8 * nv
        (nt,) = _U32.unpack_from(buf, pos)
        pos += 4
        need(nt)
        try:
            text = bytes(buf[pos : pos + nt]).decode()
        except UnicodeDecodeError as exc:
            raise rf.FormatError(f"a text field is not UTF-8: {exc}") from None
        pos += nt
        items.append(CallItem(call, phase, tick, n, form, values, text))
    if pos != len(buf):
        raise rf.FormatError(f"{len(buf) - pos} bytes left over")
    return items


# ---------------------------------------------------------------------------------------- writing


class MessageSink(Protocol):
    """The writer thread as the batches see it (runtime/record/writer.py)."""

    batch_ns: int

    def _channel(self, topic: str, metadata: dict[str, str] | None = None) -> int: ...

    def _log_time(self, mono_ns: int) -> int: ...

    def add_message(self, channel: int, log_time: int, data: bytes) -> None: ...


class CallBatches:
    """The writer's batches of driver calls: one message per device kind and direction for up to
    ``batch_ms`` (at most 128 items); written when full, at a tick start once older than batch_ms
    (all of them at the first tick), and at the end, as the raw streams' batches are."""

    def __init__(self, sink: MessageSink) -> None:
        self._sink = sink
        self._batches: dict[tuple[str, str], tuple[int, list[CallItem]]] = {}

    def add(self, item: tuple[Any, ...]) -> None:
        """A DCALL item (runtime/record/items.py): ``kind, code, n, value or arguments, exception``."""
        seg, mono, kind, code, n, value, exc = item[2], item[3], item[4], item[5], item[6], item[7], item[8]
        phase, tick = rf.seg_phase(seg)
        if exc is not None:
            args = () if code < 16 or value is None else tuple(float(v) for v in value)
            it = CallItem(code, phase, tick, n, FORM_ERROR, args, json.dumps(rf.error_spec(exc)))
        else:
            form, values, text = to_values(kind, code, value)
            it = CallItem(code, phase, tick, n, form, values, text)
        key = (kind, "rx" if code < 16 else "tx")
        b = self._batches.get(key)
        if b is not None and (len(b[1]) >= 128 or mono - b[0] > self._sink.batch_ns):
            self._flush(key)
            b = None
        if b is None:
            b = self._batches[key] = (mono, [])
        b[1].append(it)

    def at_tick(self, mono: int, first: bool) -> None:
        for key in [k for k, b in self._batches.items() if first or mono - b[0] > self._sink.batch_ns]:
            self._flush(key)

    def flush_all(self) -> None:
        for key in list(self._batches):
            self._flush(key)

    def _flush(self, key: tuple[str, str]) -> None:
        mono, items = self._batches.pop(key)
        kind, direction = key
        sink = self._sink
        meta = {"kind": kind, "direction": direction, "recorded": DRIVER_INTERFACE}
        channel = sink._channel(driver_topic(kind, direction), meta)
        sink.add_message(channel, sink._log_time(mono), encode_calls(items))


# ---------------------------------------------------------------------------------------- reading


@dataclass(slots=True)
class Read:
    """A read's value from its segment and ordinal on (until the next recorded one)."""

    n: int
    seg: int
    form: int
    value: Any
    error: dict[str, Any] | None = None


@dataclass(slots=True)
class DeviceCalls:
    """One device's recorded calls: reads by name (in ordinal order), calls by name and ordinal, and
    the calls (not polls) per segment in order, for the comparison."""

    kind: str
    reads: dict[int, list[Read]] = field(default_factory=dict)
    calls: dict[int, dict[tuple[int, int], CallItem]] = field(default_factory=dict)
    sent: dict[int, list[CallItem]] = field(default_factory=dict)


def add_calls(devices: dict[str, DeviceCalls], topic: str, data: bytes) -> None:
    """A ``/drivers/<kind>/<rx|tx>`` message into ``devices`` (a topic of another shape: skipped)."""
    parts = topic.split("/")
    if len(parts) != 4 or parts[3] not in ("rx", "tx"):
        return
    kind, direction = parts[2], parts[3]
    dev = devices.get(kind)
    if dev is None:
        dev = devices[kind] = DeviceCalls(kind)
    for it in decode_calls(data):
        if (it.call < 16) != (direction == "rx"):
            raise rf.FormatError(f"a {CALL_NAMES[it.call]} call on the {direction} topic")
        if direction == "rx":
            err = _spec(it.text) if it.form == FORM_ERROR else None
            value = None if err is not None else from_values(kind, it.call, it.form, it.values, it.text)
            dev.reads.setdefault(it.call, []).append(Read(it.n, it.seg, it.form, value, err))
        else:
            dev.calls.setdefault(it.call, {})[(it.seg, it.n)] = it
            if it.call != POLL:
                dev.sent.setdefault(it.seg, []).append(it)


def _spec(text: str) -> dict[str, Any]:
    try:
        spec = json.loads(text) if text else {}
    except ValueError:
        spec = {"type": "DriverError", "args": [text], "text": text}
    return spec if isinstance(spec, dict) else {"type": "DriverError", "args": [], "text": str(spec)}


def call_text(it: CallItem) -> str:
    """A call as the comparison prints it: name, arguments (repr: exact), and whether it raised."""
    args = ", ".join(repr(v) for v in it.values)
    raised = " raised" if it.form == FORM_ERROR else ""
    return f"{CALL_NAMES.get(it.call, str(it.call))}({args}){raised}"


def same_call(a: CallItem, b: CallItem) -> bool:
    """The same call with the same arguments, bit for bit."""
    if a.call != b.call or len(a.values) != len(b.values):
        return False
    return all(
        struct.pack("<d", x) == struct.pack("<d", y) or (math.isnan(x) and math.isnan(y))
        for x, y in zip(a.values, b.values, strict=True)
    )
