"""The operator side: subscribe to one robot or all, show them live, record to MCAP, plot a recording, command.

``FleetSubscriber`` opens a zenoh client session (scouting off, endpoints pinned) and subscribes to
``wmr/<robot|*>/telemetry/state`` and ``.../events`` and to the liveliness tokens ``wmr/<robot|*>/alive``.
zenoh's callbacks only append to a queue; the caller's thread drains it (``drain()``), so nothing of
ours runs long on zenoh's threads. ``McapRecorder`` writes what was received to an MCAP file: one
channel per key (``wmr/r1/telemetry/state`` ...), message encoding ``json``, each with the JSON Schema
of its payload kind, which Foxglove reads as it is. ``plot_recording`` draws a recording afterwards.
``send_command`` is ``wmr cmd``: one query to ``wmr/<robot>/cmd/<name>`` and the robot's answer.
"""

from __future__ import annotations

import atexit
import contextlib
import json
import math
import queue
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any, BinaryIO

from wmr.runtime.telemetry.config import client_config, operator_key
from wmr.runtime.telemetry.schema import (
    COMMAND_REPLY_SCHEMA,
    EVENT_SCHEMA,
    ODOM_SCHEMA,
    SCENE_SCHEMA,
    STATE_SCHEMA,
    STATUS_SCHEMA,
    schema_for,
)

if TYPE_CHECKING:
    import zenoh

DEFAULT_CONNECT = "tcp/127.0.0.1:7447"
DEFAULT_CONNECT_TLS = "tls/127.0.0.1:7447"
_KIND_SCHEMA = {
    "state": STATE_SCHEMA,
    "events": EVENT_SCHEMA,
    "status": STATUS_SCHEMA,
    "cmd": COMMAND_REPLY_SCHEMA,
    "odom": ODOM_SCHEMA,
    "scene": SCENE_SCHEMA,
}


class TelemetryClientError(RuntimeError):
    """No session could be opened (nothing listening, TLS refused, a bad endpoint)."""


@dataclass(frozen=True, slots=True)
class Received:
    """One thing that arrived: a sample's key and payload, or a liveliness change (kind alive/gone)."""

    key: str
    kind: str  # "state", "events", "status", "alive", "gone"
    robot: str
    payload: bytes
    encoding: str
    unix_ns: int  # wall clock at reception (MCAP log time)
    mono_ns: int  # monotonic clock at reception (same-host latency)


def robot_of(key: str) -> str:
    parts = key.split("/")
    return parts[1] if len(parts) > 1 and parts[0] == "wmr" else "?"


def _kind_of(key: str) -> str:
    parts = key.split("/")
    if len(parts) >= 4 and parts[2] == "telemetry":
        return parts[3]
    return parts[2] if len(parts) >= 3 else "?"


def open_client(
    connect: Sequence[str],
    *,
    tls_ca: str | None = None,
    tls_cert: str | None = None,
    tls_key: str | None = None,
    timeout_s: float = 3.0,
) -> zenoh.Session:
    """A zenoh client session to the first reachable endpoint; TelemetryClientError when none is."""
    import zenoh

    cfg = client_config(
        tuple(connect), tls_ca=tls_ca, tls_cert=tls_cert, tls_key=tls_key, timeout_ms=int(timeout_s * 1000)
    )
    try:
        return zenoh.open(cfg)
    except zenoh.ZError as exc:
        raise TelemetryClientError(
            f"cannot connect to {', '.join(connect)}: {str(exc).split(' at ')[0]}"
        ) from None


def declare_operator(session: zenoh.Session, robot: str) -> Any:
    """Declare this session ``robot``'s operator for as long as it drives it (``wmr teleop``): the
    robot's ``link_loss_stop`` watches these tokens; a one-shot command client declares none. Returns
    the token (undeclared with the session, or by ``token.undeclare()``)."""
    return session.liveliness().declare_token(operator_key(robot, str(session.info.zid())))


class FleetSubscriber:
    """Telemetry of one robot (``robot="r1"``) or of every robot (``robot="all"``) on the network."""

    def __init__(
        self,
        connect: Sequence[str] = (DEFAULT_CONNECT,),
        robot: str = "all",
        *,
        tls_ca: str | None = None,
        tls_cert: str | None = None,
        tls_key: str | None = None,
        timeout_s: float = 3.0,
        events: bool = True,
        kinds: Sequence[str] = (),
    ) -> None:
        self.connect = tuple(connect)
        self.kinds = tuple(kinds)  # more of telemetry/<kind> (odom, scene: wmr foxglove, --record)
        self.robot = robot
        self.sel = "*" if robot in ("all", "*") else robot
        self._tls = (tls_ca, tls_cert, tls_key)
        self.timeout_s = timeout_s
        self.events = events
        self.session: zenoh.Session | None = None
        self._q: queue.SimpleQueue[Received] = queue.SimpleQueue()
        self._decls: list[Any] = []

    def open(self) -> FleetSubscriber:
        ca, cert, key = self._tls
        self.session = open_client(
            self.connect, tls_ca=ca, tls_cert=cert, tls_key=key, timeout_s=self.timeout_s
        )
        atexit.register(self.close)
        s = self.session
        self._decls.append(s.declare_subscriber(f"wmr/{self.sel}/telemetry/state", self._on_sample))
        if self.events:
            self._decls.append(s.declare_subscriber(f"wmr/{self.sel}/telemetry/events", self._on_sample))
        for kind in self.kinds:
            self._decls.append(s.declare_subscriber(f"wmr/{self.sel}/telemetry/{kind}", self._on_sample))
        self._decls.append(
            s.liveliness().declare_subscriber(f"wmr/{self.sel}/alive", self._on_alive, history=True)
        )
        return self

    def close(self) -> None:
        with contextlib.suppress(Exception):
            atexit.unregister(self.close)
        s, self.session = self.session, None
        if s is None:
            return
        for d in reversed(self._decls):
            with contextlib.suppress(Exception):
                d.undeclare()
        self._decls = []
        with contextlib.suppress(Exception):
            s.close()  # type: ignore[no-untyped-call]

    def __enter__(self) -> FleetSubscriber:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # zenoh's threads: append and return
    def _on_sample(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        self._q.put(
            Received(
                key,
                _kind_of(key),
                robot_of(key),
                sample.payload.to_bytes(),
                str(sample.encoding),
                time.time_ns(),
                time.monotonic_ns(),
            )
        )

    def _on_alive(self, sample: zenoh.Sample) -> None:
        import zenoh

        key = str(sample.key_expr)
        kind = "alive" if sample.kind == zenoh.SampleKind.PUT else "gone"
        self._q.put(Received(key, kind, robot_of(key), b"", "", time.time_ns(), time.monotonic_ns()))

    def drain(self, timeout_s: float = 0.0) -> list[Received]:
        """Everything received so far (waits up to ``timeout_s`` for the first item when there is none)."""
        out: list[Received] = []
        try:
            out.append(self._q.get(timeout=timeout_s) if timeout_s > 0 else self._q.get_nowait())
        except queue.Empty:
            return out
        while True:
            try:
                out.append(self._q.get_nowait())
            except queue.Empty:
                return out

    def query_status(self, timeout_s: float = 2.0) -> list[Received]:
        """The status of every selected robot that answers within ``timeout_s``."""
        s = self.session
        if s is None:
            return []
        out: list[Received] = []
        for reply in s.get(f"wmr/{self.sel}/status", timeout=timeout_s):
            ok = reply.ok
            if ok is None:
                continue
            key = str(ok.key_expr)
            out.append(
                Received(
                    key,
                    "status",
                    robot_of(key),
                    ok.payload.to_bytes(),
                    str(ok.encoding),
                    time.time_ns(),
                    time.monotonic_ns(),
                )
            )
        return out


# ------------------------------------------------------------------------------------------ live view


@dataclass(slots=True)
class RobotView:
    """What the live view shows of one robot."""

    robot: str
    alive: bool | None = None
    last: dict[str, Any] | None = None
    samples: int = 0
    gaps: int = 0  # ticks expected between consecutive samples but missing (loss seen by us)
    last_event: str = ""
    _stamps: list[int] = field(default_factory=list)
    _last_tick: int = -1
    _tick_step: int = 0

    def add_state(self, payload: dict[str, Any], mono_ns: int) -> None:
        tick = payload.get("tick")
        if isinstance(tick, int):
            if self._last_tick >= 0 and tick > self._last_tick:
                step = tick - self._last_tick
                if self._tick_step == 0 or step < self._tick_step:
                    self._tick_step = step
                elif step > self._tick_step:
                    self.gaps += step // self._tick_step - 1
            self._last_tick = tick
        self.last = payload
        self.samples += 1
        self._stamps.append(mono_ns)
        if len(self._stamps) > 64:
            del self._stamps[:-64]

    def rate_hz(self) -> float:
        s = self._stamps
        if len(s) < 2 or s[-1] == s[0]:
            return math.nan
        return (len(s) - 1) * 1e9 / (s[-1] - s[0])


def _f(v: Any, fmt: str) -> str:
    return format(v, fmt) if isinstance(v, int | float) else "   -  "


def format_line(v: RobotView) -> str:
    """One terminal line: robot, safety state, pose, errors, loop health, rate."""
    alive = {None: "?", True: "up", False: "GONE"}[v.alive]
    p = v.last
    if p is None:
        return f"{v.robot:<12} {alive:<4} (no state yet){'  ' + v.last_event if v.last_event else ''}"
    pose, err, lp, sf = p.get("pose", {}), p.get("error", {}), p.get("loop", {}), p.get("safety", {})
    yaw = pose.get("yaw_rad")
    reasons = ",".join(str(r) for r in sf.get("reasons") or [])
    overruns = lp.get("overruns")
    return (
        f"{v.robot:<12} {alive:<4} {sf.get('state') or '?':<8} t={_f(p.get('t_s'), '8.2f')}s "
        f"pose=({_f(pose.get('x_m'), '+.3f')},{_f(pose.get('y_m'), '+.3f')},"
        f"{_f(math.degrees(yaw) if isinstance(yaw, int | float) else None, '+6.1f')}deg) "
        f"e={_f(err.get('position_m'), '.3f')}m "
        f"wake_p99={_f(lp.get('wake_p99_us'), '.0f')}us compute_p99={_f(lp.get('compute_p99_us'), '.0f')}us "
        f"overruns={'-' if overruns is None else overruns} rate={_f(v.rate_hz(), '.1f')}Hz gaps={v.gaps}"
        + (f" [{reasons}]" if reasons else "")
        + (f"  {v.last_event}" if v.last_event else "")
    )


# ------------------------------------------------------------------------------------------- MCAP


class McapRecorder:
    """Received samples into an MCAP file: a JSON channel per key, each with its payload's JSON Schema
    in a Foxglove-safe copy (runtime/foxglove/safe_schema.py: no $ref, const or type arrays; null members
    left out of the payload as that schema says), and the Foxglove channels of ``wmr foxglove`` beside
    them (``/<robot>/pose`` ...: runtime/foxglove/messages.py, the same mapping)."""

    def __init__(self, path: Path, *, fleet: bool = False) -> None:
        from mcap.writer import Writer

        self.path = path
        self._f: BinaryIO = path.open("wb")
        self._w = Writer(self._f)
        from wmr.runtime import __version__

        self._w.start(profile="", library=f"wmr-runtime {__version__}")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._seq: dict[str, int] = {}
        self.messages = 0
        from wmr.runtime.foxglove.mcap_channels import McapFoxglove
        from wmr.runtime.foxglove.messages import FleetMapper

        self._fox = McapFoxglove(self._w)
        self._mapper = FleetMapper(fleet)  # every robot recorded: a body frame each (R/base_link)

    def _channel(self, key: str, kind: str) -> int:
        ch = self._channels.get(key)
        if ch is not None:
            return ch
        name = _KIND_SCHEMA.get(kind, "")
        sid = 0
        if name:
            sid = self._schemas.get(name, 0)
            if sid == 0:
                from wmr.runtime.foxglove.safe_schema import foxglove_safe

                data = json.dumps(foxglove_safe(schema_for(name))).encode()
                sid = self._w.register_schema(name=name, encoding="jsonschema", data=data)
                self._schemas[name] = sid
        ch = self._w.register_channel(
            topic=key, message_encoding="json", schema_id=sid, metadata={"robot": robot_of(key)}
        )
        self._channels[key] = ch
        return ch

    def write(self, rec: Received) -> None:
        if rec.kind not in _KIND_SCHEMA:
            return
        ch = self._channel(rec.key, rec.kind)
        seq = self._seq.get(rec.key, 0) + 1
        self._seq[rec.key] = seq
        data = rec.payload
        try:
            payload = json.loads(data)
        except ValueError:
            payload = None
        if isinstance(payload, dict):
            from wmr.runtime.foxglove.safe_schema import strip_nulls

            data = json.dumps(strip_nulls(payload), separators=(",", ":")).encode()
            robot = str(payload.get("robot") or rec.robot)
            fox = self._mapper.map(rec.kind, robot, payload, rec.unix_ns)
            self.messages += self._fox.write(fox, rec.unix_ns)
        self._w.add_message(ch, log_time=rec.unix_ns, data=data, publish_time=rec.unix_ns, sequence=seq)
        self.messages += 1

    def close(self) -> None:
        if self._f.closed:
            return
        self._w.finish()  # type: ignore[no-untyped-call]
        self._f.close()


def read_recording(path: Path) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """(topic, log_time_ns, payload) of every message of an MCAP file written by McapRecorder."""
    from mcap.reader import make_reader

    with path.open("rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
            try:
                payload = json.loads(message.data)
            except ValueError:
                continue
            if isinstance(payload, dict):
                yield channel.topic, message.log_time, payload


# ------------------------------------------------------------------------------------------- plots


def _pyplot() -> ModuleType:
    try:
        import matplotlib
    except ImportError as exc:
        raise RuntimeError("plotting needs matplotlib: pip install 'wmr-runtime[plot]'") from exc
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _num(v: Any) -> float:
    return float(v) if isinstance(v, int | float) else math.nan


def plot_recording(path: Path, out: Path | None = None) -> Path:
    """A 2x2 figure of a recording, one colour per robot: x-y path and reference, position error,
    applied torques, loop wake/compute p99. Returns the PNG written (default: FILE.png beside FILE)."""
    series: dict[str, dict[str, list[float]]] = {}
    for topic, _t, p in read_recording(path):
        if p.get("schema") != STATE_SCHEMA:
            continue
        s = series.setdefault(
            robot_of(topic), {k: [] for k in ("t", "x", "y", "xd", "yd", "e", "tr", "tl", "wake", "comp")}
        )
        pose, ref, lp, tq = p.get("pose", {}), p.get("ref", {}), p.get("loop", {}), p.get("torque", {})
        s["t"].append(_num(p.get("t_s")))
        s["x"].append(_num(pose.get("x_m")))
        s["y"].append(_num(pose.get("y_m")))
        s["xd"].append(_num(ref.get("x_m")))
        s["yd"].append(_num(ref.get("y_m")))
        s["e"].append(_num(p.get("error", {}).get("position_m")))
        s["tr"].append(_num(tq.get("applied_r_nm")))
        s["tl"].append(_num(tq.get("applied_l_nm")))
        s["wake"].append(_num(lp.get("wake_p99_us")))
        s["comp"].append(_num(lp.get("compute_p99_us")))
    if not series:
        raise ValueError(f"{path}: no {STATE_SCHEMA} samples in this recording")
    plt = _pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(12, 8), dpi=110)
    (a_xy, a_e), (a_tau, a_loop) = axes
    for i, (robot, s) in enumerate(sorted(series.items())):
        c = f"C{i % 10}"
        a_xy.plot(s["xd"], s["yd"], "--", color="black", linewidth=1.0, label="reference" if i == 0 else None)
        a_xy.plot(s["x"], s["y"], color=c, label=robot)
        a_e.plot(s["t"], s["e"], color=c, label=robot)
        a_tau.plot(s["t"], s["tr"], color=c, label=f"{robot} right")
        a_tau.plot(s["t"], s["tl"], color=c, linestyle=":", label=f"{robot} left")
        a_loop.plot(s["t"], s["wake"], color=c, label=f"{robot} wake p99")
        a_loop.plot(s["t"], s["comp"], color=c, linestyle=":", label=f"{robot} compute p99")
    a_xy.set(title="Path (estimated) and reference", xlabel="x (m)", ylabel="y (m)")
    a_xy.set_aspect("equal", adjustable="datalim")
    a_e.set(title="Position error |P_d - P|", xlabel="t (s)", ylabel="m")
    a_tau.set(title="Applied wheel torque", xlabel="t (s)", ylabel="N m")
    a_loop.set(title="Loop health", xlabel="t (s)", ylabel="us")
    for a in (a_xy, a_e, a_tau, a_loop):
        a.grid(True, alpha=0.3)
        a.legend(fontsize="small")
    fig.suptitle(f"{path.name}: {', '.join(sorted(series))}")
    fig.tight_layout()
    target = out if out is not None else path.with_suffix(".png")
    fig.savefig(target)
    plt.close(fig)
    return target


# ------------------------------------------------------------------------------------------ commands


@dataclass(frozen=True, slots=True)
class CommandOutcome:
    accepted: bool
    reason: str
    reply: dict[str, Any] | None  # the robot's JSON reply (None: no reply)


def send_command(
    session: zenoh.Session, robot: str, name: str, payload: str = "", timeout_s: float = 2.0
) -> CommandOutcome:
    """Query ``wmr/<robot>/cmd/<name>`` and return the robot's answer (refused when none came)."""
    key = f"wmr/{robot}/cmd/{name}"
    replies = list(session.get(key, payload=payload or None, timeout=timeout_s))
    for reply in replies:
        if reply.ok is not None:
            try:
                body = json.loads(reply.ok.payload.to_bytes())
            except ValueError:
                return CommandOutcome(False, "malformed reply", None)
            if isinstance(body, dict):
                return CommandOutcome(bool(body.get("accepted")), str(body.get("reason", "")), body)
        elif reply.err is not None:
            text = reply.err.payload.to_string()
            with contextlib.suppress(ValueError):
                body = json.loads(text)
                if isinstance(body, dict):
                    return CommandOutcome(False, str(body.get("reason", text)), body)
            return CommandOutcome(False, f"error reply: {text}", None)
    return CommandOutcome(
        False,
        f"no reply from {key} within {timeout_s:g} s (robot not reachable, or access control refused the query)",
        None,
    )
