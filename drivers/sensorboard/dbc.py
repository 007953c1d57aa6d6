"""The sensor board's wire format: a DBC file (loaded with cantools) plus a mapping that names which
signal feeds which sensor. Nothing here knows the shipped board's message names: another board needs
another DBC and another mapping (settings), not code.

``BoardDecoder.decode(frame_id, data)`` is pure given the loaded database and the mapping: it turns a
frame into ``SensorUpdate``s and never raises; a frame it cannot decode (wrong length, a cantools
decode error) comes back as one ``"malformed"`` update for the caller to count.

Values, after the DBC's factor and offset (physical units, m for distances):

- ``"range"``: slot = the sensor (position in ``range_signals``), value in m; a value at or above
  ``no_echo_value_m`` (raw 0xFFFF with factor 0.001) is ``inf``: nothing in range.
- ``"obstacle_detected"``: 1.0 or 0.0.  ``"obstacle_distance"``: m, ``nan`` at/above no_echo_value_m.
- ``"touch"``: slot = position in ``touch_signals``, 1.0 pressed or 0.0.
- ``"counter"``: a rolling counter's raw value (modulus in ``BoardDecoder.counter_modulus``).
- ``"fault"``: a fault signal's raw value, 0 = healthy.
- ``"status"``: every signal of the status message (firmware version, ...), as decoded.
- ``"malformed"``: value nan, ``signal`` says what was wrong.
"""

from __future__ import annotations

import functools
import importlib.resources
import math
import os
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Literal, NamedTuple

import cantools
from cantools.database.can import Database, Message
from cantools.database.errors import Error as CantoolsError
from wmr.drivers.errors import DriverConfigError

#: The DBC shipped in the configs package; an empty dbc_path means this one.
SHIPPED_DBC = "sensors.dbc"

#: The drivers a message can feed.
Role = Literal["ranges", "obstacle", "touch"]
ROLES: tuple[Role, ...] = ("ranges", "obstacle", "touch")

UpdateKind = Literal[
    "range", "obstacle_detected", "obstacle_distance", "touch", "counter", "fault", "status", "malformed"
]

#: Decoded values this close below no_echo_value_m still mean "no echo" (float scaling of 0xFFFF).
_NO_ECHO_TOL = 1e-6


class SensorUpdate(NamedTuple):
    """One value decoded from a frame; ``signal`` is its "MESSAGE.SIGNAL" (or, if malformed, why)."""

    kind: UpdateKind
    slot: int
    value: float
    signal: str


def parse_signal_list(text: str) -> tuple[str, ...]:
    """ "A.B, C.D" -> ("A.B", "C.D"); empty entries are refused, an empty string gives ()."""
    if not text.strip():
        return ()
    items = tuple(part.strip() for part in text.split(","))
    for item in items:
        check_signal_ref(item)
    return items


def check_signal_ref(ref: str) -> tuple[str, str]:
    """ "MESSAGE.SIGNAL" -> (message, signal); ValueError if it is not of that form."""
    message, dot, signal = ref.partition(".")
    if not dot or not message or not signal or "." in signal or any(c.isspace() for c in ref):
        raise ValueError(f"{ref!r} is not MESSAGE.SIGNAL")
    return message, signal


@dataclass(frozen=True, slots=True)
class BoardMapping:
    """Which signal feeds which sensor. "" / () means the board has no such signal."""

    range_signals: tuple[str, ...] = ()
    no_echo_value_m: float = 65.535
    obstacle_detected_signal: str = ""
    obstacle_distance_signal: str = ""
    touch_signals: tuple[str, ...] = ()
    counter_signals: tuple[str, ...] = ()
    fault_signals: tuple[str, ...] = ()
    status_message: str = ""


# ------------------------------------------------------------------ loading


def shipped_dbc_text() -> str:
    return importlib.resources.files("wmr.configs").joinpath(SHIPPED_DBC).read_text(encoding="utf-8")


def resolve_dbc_path(path: str) -> str:
    """A stable key for a DBC: "configs:sensors.dbc" for the shipped one, else the real path."""
    return f"configs:{SHIPPED_DBC}" if not path else os.path.realpath(path)


def load_database(path: str = "") -> Database:
    """The CAN database of a DBC file ("" = the shipped configs/sensors.dbc), cached per file version.

    DriverConfigError if the file cannot be read or is not a valid DBC.
    """
    if not path:
        return _load(resolve_dbc_path(path), 0)
    key = resolve_dbc_path(path)
    try:
        mtime = os.stat(key).st_mtime_ns
    except OSError as exc:
        raise DriverConfigError(f"dbc_path {path!r}: cannot read: {exc}") from exc
    return _load(key, mtime)


@functools.lru_cache(maxsize=16)
def _load(key: str, mtime_ns: int) -> Database:
    del mtime_ns  # part of the cache key only: an edited file is loaded again
    try:
        if key == resolve_dbc_path(""):
            text = shipped_dbc_text()
        else:
            with open(key, encoding="utf-8") as f:
                text = f.read()
    except (OSError, UnicodeDecodeError) as exc:
        raise DriverConfigError(f"dbc_path {key!r}: cannot read: {exc}") from exc
    try:
        db = cantools.database.load_string(text, database_format="dbc", strict=True)
    except (CantoolsError, ValueError, KeyError, IndexError) as exc:
        raise DriverConfigError(f"dbc_path {key!r}: not a valid DBC: {exc}") from exc
    if not isinstance(db, Database) or not db.messages:
        raise DriverConfigError(f"dbc_path {key!r}: no CAN messages in it")
    return db


# ------------------------------------------------------------------ decoding


class _Entry(NamedTuple):
    kind: UpdateKind
    slot: int
    signal: str  # the signal's name in its message
    ref: str  # "MESSAGE.SIGNAL"


@dataclass(frozen=True, slots=True)
class _Plan:
    """What to take from one message."""

    message: Message
    entries: tuple[_Entry, ...]
    roles: frozenset[Role]
    is_status: bool


class BoardDecoder:
    """A loaded DBC plus a mapping: frame -> SensorUpdates. Build once; ``decode`` is pure.

    DriverConfigError (naming the setting) if the mapping names a message or signal the DBC lacks,
    or a counter signal that is not an unscaled unsigned integer.
    """

    def __init__(self, db: Database, mapping: BoardMapping) -> None:
        self.db = db
        self.mapping = mapping
        self.counter_modulus: dict[str, int] = {}
        entries: dict[int, list[_Entry]] = {}
        roles: dict[int, set[Role]] = {}
        self._signals: dict[str, tuple[Message, str]] = {}

        def add(setting: str, ref: str, kind: UpdateKind, slot: int, role: Role | None) -> None:
            msg, sig = self._lookup(setting, ref)
            entries.setdefault(msg.frame_id, []).append(_Entry(kind, slot, sig, ref))
            if role is not None:
                roles.setdefault(msg.frame_id, set()).add(role)

        for i, ref in enumerate(mapping.range_signals):
            add("range_signals", ref, "range", i, "ranges")
        if mapping.obstacle_detected_signal:
            add(
                "obstacle_detected_signal",
                mapping.obstacle_detected_signal,
                "obstacle_detected",
                0,
                "obstacle",
            )
        if mapping.obstacle_distance_signal:
            add(
                "obstacle_distance_signal",
                mapping.obstacle_distance_signal,
                "obstacle_distance",
                0,
                "obstacle",
            )
        for i, ref in enumerate(mapping.touch_signals):
            add("touch_signals", ref, "touch", i, "touch")
        for ref in mapping.counter_signals:
            add("counter_signals", ref, "counter", 0, None)
            msg, sig = self._signals[ref]
            s = msg.get_signal_by_name(sig)
            if s.is_float or s.is_signed or s.scale != 1 or s.offset != 0:
                raise DriverConfigError(
                    f"counter_signals: {ref} must be an unsigned integer signal without factor or offset"
                )
            self.counter_modulus[ref] = 1 << s.length
        for ref in mapping.fault_signals:
            add("fault_signals", ref, "fault", 0, None)

        status_id: int | None = None
        if mapping.status_message:
            status = self._message("status_message", mapping.status_message)
            status_id = status.frame_id
            for s in status.signals:
                entries.setdefault(status_id, []).append(
                    _Entry("status", 0, s.name, f"{status.name}.{s.name}")
                )
            roles[status_id] = set(ROLES)  # the board's status concerns every sensor on it

        self._plans: dict[int, _Plan] = {}
        for frame_id, items in entries.items():
            if frame_id not in roles:
                continue  # only counters/faults, in a message that feeds no sensor: nothing to track
            self._plans[frame_id] = _Plan(
                db.get_message_by_frame_id(frame_id),
                tuple(items),
                frozenset(roles[frame_id]),
                frame_id == status_id,
            )

    def _message(self, setting: str, name: str) -> Message:
        try:
            return self.db.get_message_by_name(name)
        except KeyError:
            known = ", ".join(m.name for m in self.db.messages)
            raise DriverConfigError(
                f"{setting}: no message {name!r} in the DBC (messages: {known})"
            ) from None

    def _lookup(self, setting: str, ref: str) -> tuple[Message, str]:
        try:
            msg_name, sig_name = check_signal_ref(ref)
        except ValueError as exc:
            raise DriverConfigError(f"{setting}: {exc}") from None
        msg = self._message(setting, msg_name)
        names = [s.name for s in msg.signals]
        if sig_name not in names:
            raise DriverConfigError(
                f"{setting}: no signal {sig_name!r} in message {msg_name} (signals: {', '.join(names)})"
            )
        self._signals[ref] = (msg, sig_name)
        return msg, sig_name

    # ------------------------------------------------------------------ queries

    @property
    def frame_ids(self) -> tuple[int, ...]:
        """The ids of every message the mapping reads from, sorted."""
        return tuple(sorted(self._plans))

    def frame_ids_for(self, role: Role) -> tuple[int, ...]:
        """The ids of the messages that feed a driver (the status message feeds all of them)."""
        return tuple(sorted(i for i, p in self._plans.items() if role in p.roles))

    def is_extended(self, frame_id: int) -> bool:
        return self._plans[frame_id].message.is_extended_frame

    def message_name(self, frame_id: int) -> str:
        plan = self._plans.get(frame_id)
        return plan.message.name if plan is not None else f"0x{frame_id:X}"

    def describe(self, ref: str, value: float) -> str:
        """A signal's value as text: its VAL_ name if it has one, else the number."""
        msg, sig = self._signals.get(ref, (None, ""))
        if msg is not None and math.isfinite(value) and value == int(value):
            choices = msg.get_signal_by_name(sig).choices
            if choices and int(value) in choices:
                return str(choices[int(value)])
            return f"{int(value)} (0x{int(value):X})"
        return f"{value:g}"

    def message_signals(self, ref: str) -> tuple[Message, str]:
        """The message and signal name of a mapped "MESSAGE.SIGNAL"."""
        return self._signals[ref]

    # ------------------------------------------------------------------ decoding

    def decode(self, frame_id: int, data: bytes | bytearray) -> list[SensorUpdate]:
        """The updates in one frame; [] for a frame the mapping does not read. Never raises."""
        plan = self._plans.get(frame_id)
        if plan is None:
            return []
        msg = plan.message
        if len(data) != msg.length:
            return [
                SensorUpdate(
                    "malformed", 0, math.nan, f"{msg.name}: {len(data)} bytes, expected {msg.length}"
                )
            ]
        try:
            decoded = msg.decode(
                bytes(data), decode_choices=False, scaling=True, allow_truncated=False, allow_excess=False
            )
        except Exception as exc:  # cantools raises assorted types (DecodeError, ValueError, KeyError)
            return [SensorUpdate("malformed", 0, math.nan, f"{msg.name}: {type(exc).__name__}: {exc}")]
        if not isinstance(decoded, dict):
            return [SensorUpdate("malformed", 0, math.nan, f"{msg.name}: not a plain message")]
        out: list[SensorUpdate] = []
        no_echo = self.mapping.no_echo_value_m - _NO_ECHO_TOL
        for e in plan.entries:
            raw = decoded.get(e.signal)
            if raw is None:
                continue  # a multiplexed signal absent from this frame
            if isinstance(raw, bool) or not isinstance(raw, (int, float)):
                return [SensorUpdate("malformed", 0, math.nan, f"{e.ref}: not a number: {raw!r}")]
            v = float(raw)
            if math.isnan(v):
                return [SensorUpdate("malformed", 0, math.nan, f"{e.ref}: nan")]
            if e.kind == "range":
                v = math.inf if v >= no_echo else max(0.0, v)
            elif e.kind == "obstacle_distance":
                v = math.nan if v >= no_echo else max(0.0, v)
            elif e.kind in ("obstacle_detected", "touch"):
                v = 1.0 if v != 0.0 else 0.0
            out.append(SensorUpdate(e.kind, e.slot, v, e.ref))
        return out


def can_filters(db: Database, frame_ids: Iterable[int] | None = None) -> list[dict[str, int | bool]]:
    """python-can filters that pass exactly these frame ids of the DBC (default: all its messages)."""
    ids = set(frame_ids) if frame_ids is not None else {m.frame_id for m in db.messages}
    out: list[dict[str, int | bool]] = []
    for m in sorted(db.messages, key=lambda m: m.frame_id):
        if m.frame_id in ids:
            ext = m.is_extended_frame
            out.append({"can_id": m.frame_id, "can_mask": 0x1FFFFFFF if ext else 0x7FF, "extended": ext})
    return out
