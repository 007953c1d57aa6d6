"""The robot's zenoh node: state and event publishers, status and command queryables, a liveliness token.

Keys (``<id>`` is robot_id):

- ``wmr/<id>/telemetry/state``: declared publisher, congestion control DROP, priority DATA_HIGH,
  express. ``offer_state(sample)`` serialises and puts in the caller's thread, the telemetry sender's
  (runtime/telemetry/sender.py: the loop only fills a record of its ring), and never blocks: when
  zenoh's queue is full the sample is dropped by zenoh. What we can count (a put that raised) is in
  ``drops``; zenoh 1.x does not report its own DROP discards to the application (no per-publisher
  counter in the Python API, and the admin space's ``_stats`` come back empty in the 1.10 wheel:
  a compile-time zenoh feature), so a subscriber sees loss as gaps in ``tick``. DROP waits at most
  ``DROP_WAIT_US`` (100 us, set by ``zenoh_config``) for room in a full queue before dropping.
- ``wmr/<id>/telemetry/events``: RELIABLE + BLOCK, every event delivered; published by a small
  background thread fed by a bounded queue, so ``offer_event`` never blocks either. An overflow of
  that queue is counted (``events_dropped``) and logged (``event_queue_overflow``, once a second).
- ``wmr/<id>/status``: queryable, replies ``status()`` as JSON (wmr.status/1) with version, uptime and
  the node's own counters added.
- ``wmr/<id>/alive``: liveliness token, for as long as the node is open.
- ``wmr/<id>/cmd/operator/*``: liveliness subscriber. An operator that drives the robot (``wmr teleop``,
  a station) declares a token there for as long as it does (``subscriber.declare_operator``); a
  one-shot ``wmr cmd`` or a viewer declares none. ``link_lost()`` is about those tokens only.
- ``wmr/<id>/cmd/<name>``: queryable. The callback validates the command and its payload, puts it in
  the CommandBox, waits up to ``command_timeout_s`` for the loop's answer and replies JSON
  ``{accepted, reason, command}`` (wmr.command.reply/1). Each refusal is logged once: by the loop
  (``event=command accepted=False``) when the loop refused it, else here (``command_refused``).

Process rules. ``open()`` only after any ``fork()``: a zenoh session runs threads (its Rust runtime)
that a forked child does not have; a child that inherits an open node sees it as closed and must not
use zenoh at all. ``close()`` always (sessions with Python callbacks left open at interpreter exit can
hang it): the node registers an ``atexit`` safeguard while open, and is a context manager.

The e-stop never depends on the network: a network e-stop is one more way in (``cmd/estop``), losing
the network is not a fault; with ``link_loss_stop`` the runtime asks ``link_lost()`` and performs a
controlled stop when it returns True.
"""

from __future__ import annotations

import atexit
import contextlib
import math
import os
import queue
import re
import threading
import time
import weakref
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from wmr.runtime.log import Throttle, log
from wmr.runtime.loop.commands import COMMANDS, CommandBox
from wmr.runtime.loop.live_changes import trajectory_args
from wmr.runtime.loop.paths import velocity_args
from wmr.runtime.loop.timing import Histogram
from wmr.runtime.telemetry.config import TelemetryConfig, keys, operator_key, zenoh_config
from wmr.runtime.telemetry.schema import (
    COMMAND_REPLY_SCHEMA,
    EVENT_SCHEMA,
    ODOM_SCHEMA,
    SCENE_SCHEMA,
    STATE_SCHEMA,
    STATUS_SCHEMA,
    dumps,
    encoding,
)

if TYPE_CHECKING:
    import zenoh

EVENT_QUEUE_CAPACITY = 256
_GAIN_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_.]{0,63}")
_GAIN_VALUE = re.compile(r"[A-Za-z0-9_.+-]{1,64}")
_EVENT = re.compile(r"[a-z][a-z0-9_]*")
_LEVELS = ("debug", "info", "warn", "error")
_STOP = object()

_open_nodes: weakref.WeakSet[TelemetryNode] = weakref.WeakSet()
_forked_leftovers: list[object] = []  # a forked child's inherited zenoh objects, never dropped


def _after_fork_in_child() -> None:
    for node in list(_open_nodes):
        node._forked()


os.register_at_fork(after_in_child=_after_fork_in_child)


class TelemetryError(RuntimeError):
    """The node could not be opened (zenoh refused the configuration, an endpoint is taken, ...)."""


_RUST_SOURCE = re.compile(r"\s+at\s+\S+\.rs:\d+\.?")


def _zenoh_reason(exc: BaseException) -> str:
    """zenoh's error text without the Rust source locations it appends (one readable line)."""
    return " ".join(_RUST_SOURCE.sub("", str(exc)).split())


def parse_command(key: str, payload: str) -> tuple[str, tuple[tuple[str, str], ...]] | str:
    """``(name, args)`` of a command query, or the reason it is refused.

    The key is ``wmr/<id>/cmd/<name>`` (``<id>`` may be a wildcard: fleet-wide commands); the payload
    is empty, the trajectory kind and its ``KEY=VALUE`` parameters (``trajectory``) or ``KEY=VALUE``
    pairs separated by spaces or commas (``gains``). This is the syntax only: the loop checks names,
    keys and values against the configuration's rules (runtime/loop/live_changes.py) and answers with
    its reason.
    """
    parts = key.split("/")
    if len(parts) != 4 or parts[0] != "wmr" or parts[2] != "cmd":
        return f"malformed command key {key!r}: expected wmr/<robot>/cmd/<command>"
    name = parts[3]
    if name not in COMMANDS:
        return f"unknown command {name!r}; known: {', '.join(COMMANDS)}"
    text = payload.strip()
    if name == "path":  # JSON: checked and planned by the runtime's path handler, off the loop
        if not text:
            return "path needs a JSON path message as payload (docs/telemetry.md, cmd/path)"
        return name, (("json", text),)
    if name == "velocity":
        return velocity_args(text)
    if name == "trajectory":  # KIND [KEY=VALUE ...]
        got = trajectory_args(text)
        return got if isinstance(got, str) else (name, got)
    if name == "gains":
        items = [t for t in re.split(r"[\s,]+", text) if t]
        if not items:
            return "gains needs KEY=VALUE pairs as payload"
        args: list[tuple[str, str]] = []
        for item in items:
            k, sep, v = item.partition("=")
            if not sep or not _GAIN_KEY.fullmatch(k) or not _GAIN_VALUE.fullmatch(v):
                return f"gains: expected KEY=VALUE (a number or a word such as tanh), got {item!r}"
            try:
                f = float(v)
            except ValueError:
                f = 0.0  # a word (switching=tanh): the loop checks it like the config does
            if not math.isfinite(f):
                return f"gains: {k} must be finite, got {v!r}"
            args.append((k, v))
        return name, tuple(args)
    if text:
        return f"{name} takes no payload, got {text[:40]!r}"
    return name, ()


class TelemetryNode:
    """One robot's zenoh session and everything it declares. Not thread-safe to open/close concurrently."""

    def __init__(
        self,
        cfg: TelemetryConfig,
        robot_id: str,
        box: CommandBox,
        status: Callable[[], dict[str, Any]],
    ) -> None:
        self.cfg = cfg
        self.robot_id = robot_id
        self.box = box
        #: Turns a cmd/path message into (args, plan) for the box, or a refusal (set by the runtime).
        self.path_handler: Callable[[str], tuple[tuple[tuple[str, str], ...], object] | str] | None = None
        self.status = status
        self.keys = keys(robot_id)
        self.drops = 0  # state samples whose put failed (zenoh's own DROP discards are not reported)
        self.cleaned = 0  # samples that needed non-finite numbers replaced by null
        self.states = 0  # state samples handed to zenoh
        self.events_published = 0
        self.events_dropped = 0  # event queue overflow (loud: logged)
        self.events_failed = 0  # an event put that raised
        self.commands = 0
        self.commands_refused = 0
        self.offer_cost = Histogram("telemetry_offer_state")
        self.sender: Any = None  # the loop's TelemetrySender (runtime/telemetry/sender.py): its counters
        self._session: zenoh.Session | None = None
        self._state_pub: zenoh.Publisher | None = None
        self._odom_pub: zenoh.Publisher | None = None
        self._event_pub: zenoh.Publisher | None = None
        self._decls: list[Any] = []
        self._events: queue.Queue[object] = queue.Queue(EVENT_QUEUE_CAPACITY)
        self._event_thread: threading.Thread | None = None
        self._overflow_log = Throttle(1.0)
        self._seq = 0
        self._seq_lock = threading.Lock()
        self._opened_at = 0.0
        self._pid = 0
        self._operators: set[str] = set()  # the operator tokens now declared (zenoh's callback thread)
        self._had_operator = False

    # ------------------------------------------------------------------ lifecycle

    @property
    def is_open(self) -> bool:
        return self._session is not None

    def open(self) -> TelemetryNode:
        """Open the session and declare everything. Call it after any fork, never before one."""
        if self._session is not None:
            return self
        import zenoh

        zenoh.try_init_log_from_env()  # type: ignore[no-untyped-call]  # RUST_LOG=...: zenoh's own log (ACL decisions at trace) on stdout
        try:
            session = zenoh.open(zenoh_config(self.cfg, self.robot_id))
        except zenoh.ZError as exc:
            raise TelemetryError(f"telemetry: cannot open the zenoh session: {_zenoh_reason(exc)}") from None
        self._session = session
        self._pid = os.getpid()
        self._opened_at = time.monotonic()
        _open_nodes.add(self)
        atexit.register(self.close)
        try:
            k = self.keys
            self._state_pub = session.declare_publisher(
                k["state"],
                encoding=encoding(STATE_SCHEMA),
                congestion_control=zenoh.CongestionControl.DROP,
                priority=zenoh.Priority.DATA_HIGH,
                express=True,
            )
            self._odom_pub = session.declare_publisher(
                k["odom"],
                encoding=encoding(ODOM_SCHEMA),
                congestion_control=zenoh.CongestionControl.DROP,
                priority=zenoh.Priority.DATA_HIGH,
            )
            self._event_pub = session.declare_publisher(
                k["events"],
                encoding=encoding(EVENT_SCHEMA),
                congestion_control=zenoh.CongestionControl.BLOCK,
                priority=zenoh.Priority.DATA,
                reliability=zenoh.Reliability.RELIABLE,
            )
            self._decls = [
                session.declare_queryable(k["status"], self._on_status),
                session.declare_queryable(k["cmd"], self._on_command),
                session.liveliness().declare_token(k["alive"]),
                session.liveliness().declare_subscriber(
                    operator_key(self.robot_id, "*"), self._on_operator, history=True
                ),
            ]
        except zenoh.ZError as exc:
            self.close()
            raise TelemetryError(
                f"telemetry: declaring {self.robot_id}'s keys failed: {_zenoh_reason(exc)}"
            ) from None
        self._events = queue.Queue(EVENT_QUEUE_CAPACITY)  # fresh: a reopen must not inherit a stop mark
        self._event_thread = threading.Thread(
            target=self._event_worker, name="wmr-telemetry-events", daemon=True
        )
        self._event_thread.start()
        log(
            "info",
            "telemetry_open",
            robot=self.robot_id,
            mode=self.cfg.mode,
            listen=",".join(self.cfg.listen) or "-",
            connect=",".join(self.cfg.connect) or "-",
            tls=self.cfg.tls.enabled,
            access_control=self.cfg.access_control.enabled,
        )
        return self

    def close(self) -> None:
        """Undeclare everything and close the session (idempotent; flushes queued events first, 1 s max)."""
        with contextlib.suppress(Exception):
            atexit.unregister(self.close)
        session, self._session = self._session, None
        if session is None:
            return
        _open_nodes.discard(self)
        t = self._event_thread
        self._event_thread = None
        if t is not None:
            with contextlib.suppress(queue.Full):
                self._events.put(_STOP, timeout=1.0)
            t.join(timeout=1.0)
        for d in reversed(self._decls):
            with contextlib.suppress(Exception):
                d.undeclare()
        self._decls = []
        for pub in (self._state_pub, self._odom_pub, self._event_pub):
            if pub is not None:
                with contextlib.suppress(Exception):
                    pub.undeclare()  # type: ignore[no-untyped-call]
        self._state_pub = self._odom_pub = self._event_pub = None
        with contextlib.suppress(Exception):
            session.close()  # type: ignore[no-untyped-call]
        log(
            "info",
            "telemetry_closed",
            robot=self.robot_id,
            states=self.states,
            drops=self.drops,
            events=self.events_published,
            events_dropped=self.events_dropped,
        )

    def _forked(self) -> None:
        # In a forked child zenoh's threads are not there: forget the session without touching it, and
        # keep the zenoh objects referenced for good (dropping one runs its undeclare, which could hang).
        _forked_leftovers.append(
            (self._session, self._state_pub, self._odom_pub, self._event_pub, self._decls)
        )
        self._session = None
        self._state_pub = self._odom_pub = self._event_pub = None
        self._decls = []
        self._event_thread = None
        with contextlib.suppress(Exception):
            atexit.unregister(self.close)

    def __enter__(self) -> TelemetryNode:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def every(self, loop_rate_hz: float) -> int:
        """Offer a state sample every N ticks (``cfg.rate_hz`` at a loop of ``loop_rate_hz``)."""
        return self.cfg.every(loop_rate_hz)

    # ------------------------------------------------------------------ loop side (never blocks)

    def offer_state(self, sample: dict[str, Any]) -> bool:
        """Serialise and publish one state sample; False when it was not handed to zenoh."""
        t0 = time.perf_counter_ns()
        pub = self._state_pub
        if pub is None:
            return False
        text, cleaned = dumps(sample)
        if cleaned:
            self.cleaned += 1
        try:
            pub.put(text)
        except Exception:  # a closed session, a zenoh error: never the loop's problem
            self.drops += 1
            return False
        self.states += 1
        self.offer_cost.record(time.perf_counter_ns() - t0)
        return True

    def offer_odom(self, sample: dict[str, Any]) -> bool:
        """Publish one odometry sample (nav_msgs/Odometry's fields); False when it was not handed on."""
        pub = self._odom_pub
        if pub is None:
            return False
        try:
            pub.put(dumps(sample)[0])
        except Exception:  # never the loop's problem
            return False
        return True

    def offer_scene(self, sample: dict[str, Any]) -> bool:
        """Publish the scene (runtime/telemetry/scene.py; about once a second: a put, no publisher)."""
        session = self._session
        if session is None:
            return False
        import zenoh

        try:
            session.put(
                self.keys["scene"],
                dumps(sample)[0],
                encoding=encoding(SCENE_SCHEMA),
                congestion_control=zenoh.CongestionControl.DROP,
            )
        except Exception:  # never the loop's problem
            return False
        return True

    def offer_event(self, event: str, level: str = "info", **fields: object) -> bool:
        """Queue an event for reliable delivery; False (counted, logged) when the queue is full."""
        if self._event_pub is None:
            return False
        if not _EVENT.fullmatch(event):
            raise ValueError(f"event names are lower_snake_case, got {event!r}")
        if level not in _LEVELS:
            raise ValueError(f"level must be one of {_LEVELS}, got {level!r}")
        with self._seq_lock:
            self._seq += 1
            seq = self._seq
        payload = {
            "schema": EVENT_SCHEMA,
            "robot": self.robot_id,
            "seq": seq,
            "unix_s": time.time(),
            "mono_ns": time.monotonic_ns(),
            "level": level,
            "event": event,
            "fields": fields,
        }
        try:
            self._events.put_nowait(payload)
        except queue.Full:
            self.events_dropped += 1
            n = self._overflow_log.ready(time.monotonic())
            if n:
                log(
                    "error",
                    "event_queue_overflow",
                    robot=self.robot_id,
                    lost=n,
                    total=self.events_dropped,
                    capacity=EVENT_QUEUE_CAPACITY,
                    name=event,
                )
            return False
        return True

    def link_lost(self) -> bool:
        """True when ``link_loss_stop`` is set and every operator we had is gone (cheap, any thread).

        An operator is a session that declared an operator token for this robot
        (``wmr/<id>/cmd/operator/<zid>``, ``subscriber.declare_operator``; with access control only
        ``access_control.operators`` may): ``wmr teleop`` does while it drives. Its token goes when it
        closes its session or when zenoh loses it (a closed connection at once, a silent one after the
        lease). A session that only sent a command or a query (``wmr cmd``, ``wmr telemetry``) is no
        operator link: its closing is not a loss. Never True before a first operator.
        """
        if not self.cfg.link_loss_stop:
            return False
        return self._had_operator and not self._operators

    # ------------------------------------------------------------------ zenoh callbacks and thread

    def _event_worker(self) -> None:
        q = self._events
        while True:
            item = q.get()
            if item is _STOP:
                return
            pub = self._event_pub
            if pub is None:
                return
            text, _ = dumps(item)  # type: ignore[arg-type]
            try:
                pub.put(text)  # BLOCK: waits for zenoh's queue (releases the GIL)
                self.events_published += 1
            except Exception as exc:
                self.events_failed += 1
                log("error", "event_publish_failed", robot=self.robot_id, error=str(exc))

    def _on_operator(self, sample: zenoh.Sample) -> None:
        import zenoh

        key = str(sample.key_expr)
        if sample.kind == zenoh.SampleKind.PUT:
            self._operators.add(key)
            self._had_operator = True
            return
        if key not in self._operators:
            return
        self._operators.discard(key)
        if not self._operators:  # not a fault unless link_loss_stop: then the runtime stops (link_lost())
            level = "warn" if self.cfg.link_loss_stop else "info"
            who = key.rsplit("/", 1)[-1]
            log(level, "operator_link_lost", robot=self.robot_id, operator=who, stop=self.cfg.link_loss_stop)

    def counters(self) -> dict[str, object]:
        h = self.offer_cost
        return {
            "states": self.states,
            "drops": self.drops,
            "cleaned": self.cleaned,
            "events_published": self.events_published,
            "events_dropped": self.events_dropped,
            "events_failed": self.events_failed,
            "events_queued": self._events.qsize(),
            "commands": self.commands,
            "commands_refused": self.commands_refused,
            "offer_state_mean_us": round(h.sum_ns / h.count / 1000.0, 2) if h.count else None,
            "offer_state_max_us": round(h.max_ns / 1000.0, 1) if h.count else None,
            "operator_links": len(self._operators),
            **(self.sender.counters() if self.sender is not None else {}),
        }

    def _on_status(self, query: zenoh.Query) -> None:
        from wmr.runtime import __version__

        try:
            body: dict[str, Any] = {
                "schema": STATUS_SCHEMA,
                "robot": self.robot_id,
                "version": __version__,
                "uptime_s": round(time.monotonic() - self._opened_at, 3),
                "telemetry": {**self.counters(), **self.cfg.summary()},
            }
            body.update(self.status())
            text, _ = dumps(body)
            query.reply(self.keys["status"], text, encoding=encoding(STATUS_SCHEMA))
        except Exception as exc:  # never let a status bug kill zenoh's thread
            with contextlib.suppress(Exception):
                query.reply_err(f"status failed: {exc}")

    def _on_command(self, query: zenoh.Query) -> None:
        key = str(query.key_expr)
        payload = query.payload.to_string() if query.payload is not None else ""
        parsed = parse_command(key, payload)
        self.commands += 1
        name = key.rsplit("/", 1)[-1]
        if isinstance(parsed, str):
            self._reply_command(query, name, (), False, parsed)
            return
        name, args = parsed
        plan: object = None
        if name == "path":
            prepared = (
                self.path_handler(args[0][1])
                if self.path_handler is not None
                else "this robot takes no paths"
            )
            if isinstance(prepared, str):
                self._reply_command(query, name, (), False, prepared)
                return
            args, plan = prepared
        token = self.box.put(name, args, source="zenoh", payload=plan)
        if token == 0:
            self._reply_command(query, name, args, False, "command box full: the loop is not taking commands")
            return
        result = self.box.wait(token, self.cfg.command_timeout_s)  # releases the GIL while it waits
        if result is None:
            reason = f"no answer from the loop within {self.cfg.command_timeout_s:g} s (it may still apply)"
            self._reply_command(query, name, args, False, reason)
            return
        self._reply_command(query, name, args, result.accepted, result.reason, loop_logged=True)

    def _reply_command(
        self,
        query: zenoh.Query,
        name: str,
        args: tuple[tuple[str, str], ...],
        accepted: bool,
        reason: str,
        *,
        loop_logged: bool = False,
    ) -> None:
        """Reply; a refusal decided here (syntax, box full, no answer in time) is logged here, once: the
        loop logs its own answers (``event=command``), so an answer from it is not logged again."""
        if not accepted:
            self.commands_refused += 1
            if not loop_logged:
                log(
                    "warn",
                    "command_refused",
                    robot=self.robot_id,
                    command=name,
                    reason=reason,
                    source="zenoh",
                )
        body = {
            "schema": COMMAND_REPLY_SCHEMA,
            "robot": self.robot_id,
            "command": name,
            "args": [list(a) for a in args if a[0] != "json"],  # a path message is not echoed back
            "accepted": accepted,
            "reason": reason,
        }
        text, _ = dumps(body)
        reply_key = f"wmr/{self.robot_id}/cmd/{name}" if name in COMMANDS else str(query.key_expr)
        try:
            query.reply(reply_key, text, encoding=encoding(COMMAND_REPLY_SCHEMA))
        except Exception:
            # The query's key has wildcards we cannot answer on: answer with an error reply instead.
            with contextlib.suppress(Exception):
                query.reply_err(text, encoding=encoding(COMMAND_REPLY_SCHEMA))
