"""The drivers of a replay of a recording at the driver interface (a run on fake drivers).

Each one implements its device kind's interface (drivers/interfaces.py) and serves what the recorded
driver returned: a read (``latest()``, ``take_fix()``, ``fault``, ...) returns the value recorded at
its segment and ordinal (the n-th read of that name in that tick), or the one before it when the
value did not change; a recorded exception is raised again at the same call. The calls the loop
makes (``command``, ``write``, ``quick_stop``, ``reset_fault``, ``activate`` ...) go nowhere: they
are kept and compared with the recorded ones, bit for bit, per segment (``/drivers/<kind>/tx``); a
recorded value the replay never read is a divergence too (``/drivers/<kind>/rx``). The plant's
truth is not an input: the loop of the replay sees only what these return.
"""

from __future__ import annotations

from typing import Any

from wmr.drivers.devices import Devices
from wmr.drivers.interfaces import (
    DriverHealth,
    DriverSet,
    ImuSample,
    ObstacleState,
    PositionFix,
    RangeReading,
    RangeSensorGeometry,
    TouchState,
    WheelState,
)
from wmr.runtime.record import format as rf
from wmr.runtime.record.compare import Note
from wmr.runtime.record.driver_calls import (
    ACTIVATE,
    CALL_NAMES,
    CLOSE,
    COMMAND,
    COUNT,
    DEACTIVATE,
    DRIVER_INTERFACE,
    ENABLED,
    FAULT,
    FORM_ERROR,
    GEOMETRY,
    IN_DEAD_ZONE,
    LATEST,
    N_CALLS,
    OPEN,
    POLL,
    QUICK_STOP,
    RECORDING_KINDS,
    RESET_ANSWER,
    RESET_FAULT,
    TAKE_FIX,
    TOPIC_PREFIX,
    TRANSPORT,
    WRITE,
    CallItem,
    DeviceCalls,
    call_text,
    driver_topic,
    make_driver_error,
    recording_kind,
    same_call,
)
from wmr.runtime.record.recording import Recording, RecordingError
from wmr.runtime.record.replay_transport import Segments


class RecordingKindError(RecordingError):
    """The file's /config says one kind of recording and holds another (or a kind unknown here)."""


def check_recording_kind(rec: Recording) -> str:
    """The recording's kind, checked against what the file holds; RecordingKindError when they differ."""
    kind = recording_kind(rec.config)
    if kind not in RECORDING_KINDS:
        raise RecordingKindError(
            f"{rec.path}: /config says recording_kind {kind!r}, which this software does not replay "
            f"(it replays {' and '.join(RECORDING_KINDS)}): update wmr-runtime"
        )
    raw = sorted(s.topic_rx.rsplit("/", 1)[0] for s in rec.streams.values())
    if kind == TRANSPORT and rec.driver_calls:
        raise RecordingKindError(
            f"{rec.path}: /config says a recording of the buses and ports (recording_kind transport), "
            f"but the file holds driver-interface topics ({TOPIC_PREFIX}{', '.join(sorted(rec.driver_calls))}): "
            "it is inconsistent"
        )
    if kind == DRIVER_INTERFACE:
        if raw:
            raise RecordingKindError(
                f"{rec.path}: /config says a recording at the driver interface (recording_kind "
                f"driver_interface), but the file holds bus and port streams ({', '.join(raw)}): "
                "it is inconsistent"
            )
        if "drives" not in rec.driver_calls and rec.ticks:
            raise RecordingKindError(
                f"{rec.path}: /config says a recording at the driver interface, but the file holds no "
                f"{driver_topic('drives', 'rx')} (nothing the wheel drives returned)"
            )
    return kind


class _Served:
    """What every replayed driver does: serve recorded reads by segment and ordinal, keep the calls."""

    def __init__(self, kind: str, name: str, calls: DeviceCalls, where: Segments) -> None:
        self.kind = kind
        self.name = name
        self.health = DriverHealth()
        self._calls = calls
        self._where = where
        self._reads = {code: sorted(r, key=lambda x: (x.seg, x.n)) for code, r in calls.reads.items()}
        self._count = [0] * N_CALLS
        self._seg = [-1] * N_CALLS
        self._k = [0] * N_CALLS
        self._pos = [0] * N_CALLS
        self._cur: list[Any] = [None] * N_CALLS
        self.sent: list[tuple[int, CallItem]] = []  # (segment, the call made)
        self.missed: list[tuple[int, int, int]] = []  # (recorded segment, call, ordinal) never read

    def _ordinal(self, code: int, seg: int) -> int:
        self._count[code] += 1
        if seg == self._seg[code]:
            k = self._k[code] + 1
        else:
            self._seg[code] = seg
            k = 0
        self._k[code] = k
        return k

    def _read(self, code: int) -> Any:
        seg = self._where.seg
        k = self._ordinal(code, seg)
        changes = self._reads.get(code)
        if changes is None:
            return self._cur[code]
        i = self._pos[code]
        while i < len(changes):
            ch = changes[i]
            if ch.seg > seg or (ch.seg == seg and ch.n > k):
                break
            i += 1
            self._pos[code] = i
            if ch.seg < seg:  # a read of an earlier segment the replay did not make: catch up
                self.missed.append((ch.seg, code, ch.n))
            elif ch.error is not None:
                raise make_driver_error(ch.error)
            if ch.error is None:
                self._cur[code] = ch.value
        return self._cur[code]

    def _call(self, code: int, args: tuple[float, ...] = ()) -> None:
        seg = self._where.seg
        k = self._ordinal(code, seg)
        if code != POLL:
            phase, tick = rf.seg_phase(seg)
            self.sent.append((seg, CallItem(code, phase, tick, k, 0, args)))
        recorded = self._calls.calls.get(code)
        it = recorded.get((seg, k)) if recorded is not None else None
        if it is not None and it.form == FORM_ERROR:
            raise make_driver_error(_spec(it))

    def open(self) -> None:
        self._call(OPEN)

    def activate(self) -> None:
        self._call(ACTIVATE)

    def deactivate(self) -> None:
        self._call(DEACTIVATE)

    def close(self) -> None:
        self._call(CLOSE)

    def poll(self, now_s: float) -> None:
        return None  # not recorded: nothing a poll returns reaches the loop

    def counts(self) -> dict[str, int]:
        return {CALL_NAMES[c]: n for c, n in enumerate(self._count) if n}


def _spec(it: CallItem) -> dict[str, Any]:
    import json

    try:
        spec = json.loads(it.text)
    except ValueError:
        spec = None
    return spec if isinstance(spec, dict) else {"type": "DriverError", "args": [it.text], "text": it.text}


class ReplayWheelDrives(_Served):
    @property
    def enabled(self) -> bool:
        return bool(self._read(ENABLED))

    @property
    def fault(self) -> str:
        return str(self._read(FAULT) or "")

    def latest(self) -> WheelState | None:
        value: WheelState | None = self._read(LATEST)
        return value

    def command(self, tau_r_nm: float, tau_l_nm: float) -> None:
        self._call(COMMAND, (tau_r_nm, tau_l_nm))

    def write(self, now_s: float) -> None:
        self._call(WRITE, (now_s,))

    def quick_stop(self) -> None:
        self._call(QUICK_STOP)

    def reset_fault(self, now_s: float) -> str:
        self._call(RESET_FAULT, (now_s,))
        return str(self._read(RESET_ANSWER) or "")


class ReplayPositionSensor(_Served):
    def take_fix(self) -> PositionFix | None:
        value: PositionFix | None = self._read(TAKE_FIX)
        return value

    @property
    def in_dead_zone(self) -> bool:
        return bool(self._read(IN_DEAD_ZONE))


class ReplayImu(_Served):
    def latest(self) -> ImuSample | None:
        value: ImuSample | None = self._read(LATEST)
        return value


class ReplayRangeSensors(_Served):
    @property
    def count(self) -> int:
        return int(self._read(COUNT) or 0)

    def latest(self) -> tuple[RangeReading | None, ...]:
        value = self._read(LATEST)
        return tuple(value) if value is not None else ()

    def geometry(self) -> tuple[RangeSensorGeometry, ...]:
        value = self._read(GEOMETRY)
        return tuple(value) if value is not None else ()


class ReplayObstacleDetector(_Served):
    def latest(self) -> ObstacleState | None:
        value: ObstacleState | None = self._read(LATEST)
        return value

    def geometry(self) -> Any:
        return self._read(GEOMETRY)  # None: the recorded detector had none (as its absence means)


class ReplayTouchSensor(_Served):
    def latest(self) -> TouchState | None:
        value: TouchState | None = self._read(LATEST)
        return value


_REPLAYED: dict[str, type[_Served]] = {
    "drives": ReplayWheelDrives,
    "position": ReplayPositionSensor,
    "imu": ReplayImu,
    "ranges": ReplayRangeSensors,
    "obstacle": ReplayObstacleDetector,
    "touch": ReplayTouchSensor,
}


class InterfaceReplay:
    """The replayed devices of a driver-interface recording (``devices()`` is the replay's
    ``Ports.devices``) and, after the run, their comparison with the recording."""

    def __init__(self, rec: Recording, where: Segments) -> None:
        self.rec = rec
        self.where = where
        self.served: dict[str, _Served] = {}

    def devices(self) -> Devices:
        names = self.rec.config.get("interface") or {}
        kinds = [k for k in self.rec.config.get("drivers", {}) if k in _REPLAYED]
        made: dict[str, Any] = {}
        for kind in kinds:
            calls = self.rec.driver_calls.get(kind) or DeviceCalls(kind)
            made[kind] = _REPLAYED[kind](kind, str(names.get(kind, kind)), calls, self.where)
        self.served = made
        return Devices(DriverSet.of_kinds(made))

    def compare(self, limit: int, note: Note) -> None:
        """The calls made against the recorded ones in the segments before ``limit`` (after-tick
        segments, the shutdown, are served, not compared: the replay's clock ends at the last tick),
        and recorded values of reads the replay did not make. (A replay may read more often than the
        recording: the telemetry, off in a replay, reads the proximity sensors too; what it read
        was the value already served.)"""

        def compared(seg: int) -> bool:
            return seg < limit and (seg % 2 == 1 or seg == rf.SEG_STARTUP)

        for kind, d in self.served.items():
            rx = driver_topic(kind, "rx")
            for rec_seg, code, n in d.missed:
                if compared(rec_seg):
                    note(rec_seg, f"{rx} ({CALL_NAMES[code]})", f"read #{n} made", "not made")
                    break
            made: dict[int, list[CallItem]] = {}
            for seg, it in d.sent:
                made.setdefault(seg, []).append(it)
            recorded = self.rec.driver_calls.get(kind) or DeviceCalls(kind)
            tx = driver_topic(kind, "tx")
            for seg in sorted(set(made) | set(recorded.sent)):
                if not compared(seg):
                    continue
                exp, got = recorded.sent.get(seg, []), made.get(seg, [])
                for i in range(max(len(exp), len(got))):
                    e = exp[i] if i < len(exp) else None
                    a = got[i] if i < len(got) else None
                    if e is None or a is None or not same_call(e, a):
                        et = call_text(e) if e is not None else "nothing"
                        at = call_text(a) if a is not None else "nothing"
                        note(seg, tx, f"#{i}: {et}", f"#{i}: {at}")
                        break
