"""Scripted events for scenario files (``events:``), injected into the real loop at their times.

Kinds: obstacle (appears ahead of the robot or at a point, optionally approaching), touch (a press),
silence (a device goes quiet), garbage (a device sends malformed frames), emcy (a drive fault),
heartbeat_loss (the drives go silent), stall (the loop hangs), command (an operator command).
Each event's outcome is measured: the state the supervisor entered, the ticks until it reacted, the
distance travelled until standstill and, for obstacles, the minimum clearance.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from wmr.drivers.registry import KINDS
from wmr.drivers.settings import describe_setting, setting
from wmr.runtime.config.sections import read_key
from wmr.runtime.config.tools import ConfigError, Section
from wmr.runtime.loop.live_changes import trajectory_args
from wmr.runtime.loop.paths import command_args

if TYPE_CHECKING:
    from wmr.drivers.sim.world import SimWorld
    from wmr.runtime.loop.runtime import Runtime

EVENT_KINDS = ("obstacle", "touch", "silence", "garbage", "emcy", "heartbeat_loss", "stall", "command")
DEVICES = KINDS
SCENARIO_COMMANDS = ("start", "stop", "estop", "reset", "gains", "trajectory", "path", "velocity")
STANDSTILL_MPS = 0.01
#: After an event ends, how long a transition may still be its reaction.
REACTION_WINDOW_S = 2.0


def cause_signatures(ev: Event) -> tuple[str, ...]:
    """Texts of the supervisor's reasons (docs/safety.md) that this event causes: a transition is
    credited to the event only when one of its reasons contains one of these."""
    if ev.kind == "command":
        return {
            "start": ("operator start",),
            "stop": ("operator stop",),
            "estop": ("operator e-stop",),
            "reset": ("operator reset",),
            "gains": ("controller output invalid",),
            "trajectory": ("tracking error",),
            "path": ("tracking error",),
            "velocity": ("tracking error",),
        }[ev.command]
    if ev.kind in ("silence", "garbage"):
        label = {
            "drives": ("drive feedback", "drive fault"),
            "position": ("position fix", "position std", "pose jump"),
            "imu": ("IMU",),
            "ranges": ("ultrasonic",),
            "obstacle": ("obstacle detector",),
            "touch": ("touch sensor",),
        }[ev.device]
        return label
    return {
        "obstacle": ("obstacle",),
        "touch": ("touch pressed",),
        "emcy": ("drive fault: EMCY",),
        "heartbeat_loss": ("drive feedback", "heartbeat lost", "drive fault"),
        "stall": ("loop overruns", "drive feedback"),
    }[ev.kind]


@dataclass(frozen=True, slots=True)
class Event:
    kind: str
    at_s: float
    duration_s: float = 0.0
    device: str = ""
    frames: int = 0
    code: int = 0
    command: str = ""
    ahead_m: float = math.nan  # obstacle: placed this far ahead of P along the heading
    x_m: float = math.nan  # ... or at this map point
    y_m: float = math.nan
    radius_m: float = setting(0.2, unit="m", gt=0.0, doc="obstacle: its radius")
    approach_mps: float = setting(
        0.0, unit="m/s", min=0.0, max=5.0, doc="obstacle: moving towards where the robot was when it appeared"
    )
    persistent: bool = setting(False, doc="emcy: a fault reset cannot clear it (a broken power stage)")
    payload: str = ""  # command: KEY=VALUE pairs (gains), KIND [KEY=VALUE ...] (trajectory), as `wmr cmd`


# The keys whose file default is the Event's own (the other keys' defaults depend on the kind).
_RADIUS, _APPROACH, _PERSISTENT = (
    describe_setting(Event, k) for k in ("radius_m", "approach_mps", "persistent")
)


def parse_events(raw: list[Any], path: str = "events") -> tuple[Event, ...]:
    out: list[Event] = []
    for i, item in enumerate(raw):
        sec = Section(item, f"{path}[{i}]")
        kind = sec.get_str("kind", choices=EVENT_KINDS)
        at = sec.get_float("at_s", min=0.0, unit="s")
        ev = Event(kind, at)
        if kind == "obstacle":
            has_point = sec.has("x_m") or sec.has("y_m")
            if has_point == sec.has("ahead_m"):
                raise ConfigError(sec.path, "an obstacle needs either ahead_m or x_m and y_m")
            ev = Event(
                kind,
                at,
                ahead_m=sec.get_float("ahead_m", math.nan) if not has_point else math.nan,
                x_m=sec.get_float("x_m") if has_point else math.nan,
                y_m=sec.get_float("y_m") if has_point else math.nan,
                radius_m=read_key(sec, _RADIUS),
                approach_mps=read_key(sec, _APPROACH),
            )
        elif kind in ("touch", "stall", "heartbeat_loss"):
            if kind == "heartbeat_loss" and not sec.has("duration_s"):
                ev = Event(kind, at, duration_s=math.inf)  # the drives never come back
            else:
                default = 0.2 if kind == "touch" else 0.05
                ev = Event(kind, at, duration_s=sec.get_float("duration_s", default, gt=0.0, unit="s"))
        elif kind == "silence":
            ev = Event(
                kind,
                at,
                duration_s=sec.get_float("duration_s", gt=0.0),
                device=sec.get_str("device", choices=DEVICES),
            )
        elif kind == "garbage":
            ev = Event(
                kind,
                at,
                device=sec.get_str("device", choices=DEVICES),
                frames=sec.get_int("frames", 20, min=1),
            )
        elif kind == "emcy":
            ev = Event(
                kind,
                at,
                code=sec.get_int("code", 0x2310, min=0, max=0xFFFF),
                device=sec.get_str("wheel", "right", choices=("right", "left")),
                persistent=read_key(sec, _PERSISTENT),
            )
        elif kind == "command" and sec.raw("command", "") == "path":
            sec.get_str("command")
            body = {"path_id": sec.get_str("path_id", f"event{i}"), "points": sec.get_list("points")}
            if sec.has("speeds"):
                body["speeds"] = sec.get_list("speeds")
            ev = Event(kind, at, command="path", payload=json.dumps(body))  # the robot checks it
        elif kind == "command" and sec.raw("command", "") == "velocity":
            sec.get_str("command")
            # Sent at rate_hz for duration_s, then no more: a lost link (the dead-man stops the robot).
            v = sec.get_float("v_mps", unit="m/s")
            w = sec.get_float("w_radps", 0.0, unit="rad/s")
            rate = sec.get_float("rate_hz", 20.0, gt=0.0, max=500.0, unit="Hz")
            ev = Event(
                kind,
                at,
                duration_s=sec.get_float("duration_s", 2.0, gt=0.0, max=600.0, unit="s"),
                command="velocity",
                payload=f"{v!r} {w!r} {rate!r}",
            )
        elif kind == "command":
            name = sec.get_str("command", choices=SCENARIO_COMMANDS)
            payload = sec.get_str("payload", "") if name in ("gains", "trajectory") else ""
            if name in ("gains", "trajectory") and not payload:
                raise ConfigError(f"{sec.path}.payload", f"a {name} command needs a payload")
            ev = Event(kind, at, command=name, payload=payload[:1000])
        sec.finish()
        out.append(ev)
    return tuple(sorted(out, key=lambda e: e.at_s))


@dataclass(slots=True)
class EventOutcome:
    event: Event
    fired_at_s: float = math.nan
    fired_tick: int = -1
    state_entered: str = ""
    reaction_ticks: int | None = None
    reasons: tuple[str, ...] = ()
    standstill_at_s: float = math.nan
    distance_m: float = 0.0
    min_clearance_m: float = math.inf
    _start_xy: tuple[float, float] = (0.0, 0.0)
    _last_xy: tuple[float, float] = (0.0, 0.0)
    _start_yaw: float = 0.0
    yaw_change_rad: float = 0.0  # heading change from the event until standstill
    obstacle_index: int = -1
    token: int = 0  # a command event's token in the command box
    command_answer: str = ""
    caused_none: bool = False  # no transition was this event's reaction

    def as_json(self) -> dict[str, object]:
        e = self.event
        return {
            "kind": e.kind,
            "time_s": e.at_s,
            "device": e.device or None,
            "state_entered": self.state_entered or None,
            "caused_transition": bool(self.state_entered),
            "reasons": list(self.reasons),
            "ticks_until_reaction": self.reaction_ticks,
            "distance_until_standstill_m": round(self.distance_m, 4)
            if math.isfinite(self.standstill_at_s)
            else None,
            "standstill_after_s": round(self.standstill_at_s - self.fired_at_s, 4)
            if math.isfinite(self.standstill_at_s)
            else None,
            "yaw_change_until_standstill_deg": round(math.degrees(self.yaw_change_rad), 3)
            if math.isfinite(self.standstill_at_s)
            else None,
            "min_obstacle_clearance_m": round(self.min_clearance_m, 4) if e.kind == "obstacle" else None,
            "command": e.command or None,
            "answer": self.command_answer or None,
        }


def _command_args(ev: Event) -> tuple[tuple[str, str], ...]:
    """A command event's payload as the command box takes it (the loop validates the values)."""
    if ev.command == "trajectory":  # KIND [KEY=VALUE ...], as `wmr cmd ROBOT trajectory` sends it
        got = trajectory_args(ev.payload)
        return (("name", ev.payload),) if isinstance(got, str) else got
    if ev.command == "gains":
        pairs = (item.partition("=") for item in re.split(r"[\s,]+", ev.payload) if item)
        return tuple((k, v) for k, _, v in pairs)
    return ()


@dataclass
class EventRunner:
    """A Runtime hook that fires the events and measures what followed."""

    events: tuple[Event, ...]
    stall: Callable[[float], None]
    world: SimWorld  # the simulated robot the events act on (wmr.runtime.ports.sim_host)
    outcomes: list[EventOutcome] = field(default_factory=list)
    _next: int = 0
    _moving: list[tuple[int, float, float, float]] = field(
        default_factory=list
    )  # obstacle idx, ux, uy, speed
    _release: list[tuple[float, Callable[[], None]]] = field(default_factory=list)
    # Velocity command streams: [next send (runtime s), end, period, v, w, outcome]; one seq for all.
    _streams: list[list[Any]] = field(default_factory=list)
    _seq: int = 0

    def __call__(self, rt: Runtime, now_s: float) -> None:
        t = now_s - rt.motion_start_s
        world = self.world
        truth = world.state()
        while self._next < len(self.events) and self.events[self._next].at_s <= t:
            ev = self.events[self._next]
            self._next += 1
            assert rt.safety is not None
            out = EventOutcome(ev, fired_at_s=t, fired_tick=rt.safety.ticks)
            out._start_xy = out._last_xy = (truth.x_p_m, truth.y_p_m)
            out._start_yaw = truth.phi_rad
            self._fire(rt, ev, out, now_s)
            self.outcomes.append(out)
        for when, action in list(self._release):
            if t >= when:
                action()
                self._release.remove((when, action))
        self._send_velocities(rt, now_s)
        self._move_obstacles(rt, t)
        self._measure(rt, t)

    def _fire(self, rt: Runtime, ev: Event, out: EventOutcome, now_s: float) -> None:
        from wmr.drivers.sim.world import Obstacle

        world = self.world
        assert rt.drivers is not None
        truth = world.state()
        t = ev.at_s
        if ev.kind == "obstacle":
            if math.isnan(ev.ahead_m):
                ox, oy = ev.x_m, ev.y_m
            else:
                ox = truth.x_p_m + ev.ahead_m * math.cos(truth.phi_rad)
                oy = truth.y_p_m + ev.ahead_m * math.sin(truth.phi_rad)
            world.obstacles.append(Obstacle(ox, oy, ev.radius_m))
            out.obstacle_index = len(world.obstacles) - 1
            if ev.approach_mps > 0.0:
                dx, dy = truth.x_p_m - ox, truth.y_p_m - oy
                n = math.hypot(dx, dy) or 1.0
                self._moving.append((out.obstacle_index, dx / n, dy / n, ev.approach_mps))
        elif ev.kind == "touch":
            world.touch_override = True
            self._release.append((t + ev.duration_s, lambda: setattr(world, "touch_override", None)))
        elif ev.kind in ("silence", "garbage"):
            driver = getattr(rt.drivers, ev.device)
            if driver is None:
                raise ConfigError("events", f"device {ev.device!r} is not configured")
            if ev.kind == "silence":
                driver.inject_silence(now_s, ev.duration_s)
            else:
                driver.inject_garbage(ev.frames)
        elif ev.kind == "emcy":
            from wmr.drivers.cia402.protocol import emcy_text

            rt.drivers.drives.inject_fault(  # type: ignore[attr-defined]
                f"EMCY 0x{ev.code:04X} ({emcy_text(ev.code)})",
                wheel=0 if ev.device == "right" else 1,
                persistent=ev.persistent,
            )
        elif ev.kind == "heartbeat_loss":
            duration = ev.duration_s if math.isfinite(ev.duration_s) else 1e9
            rt.drivers.drives.inject_silence(now_s, duration)  # type: ignore[attr-defined]
        elif ev.kind == "stall":
            self.stall(ev.duration_s)
        elif ev.kind == "command" and ev.command == "path":
            # What the robot's command thread does (check, plan), here between ticks: a simulation.
            assert rt.safety is not None
            t_splice = rt.safety.scaler.tau + rt.cfg.paths.splice_lead_s
            out.token = rt.commands.put("path", command_args(ev.payload, t_splice), source="scenario")
        elif ev.kind == "command" and ev.command == "velocity":
            v, w, rate = (float(f) for f in ev.payload.split())
            self._streams.append([now_s, now_s + ev.duration_s, 1.0 / rate, v, w, out])
        elif ev.kind == "command":
            out.token = rt.commands.put(ev.command, _command_args(ev), source="scenario")

    def _send_velocities(self, rt: Runtime, now_s: float) -> None:
        """The teleoperation streams' commands that are due; a stream past its end sends no more."""
        for stream in self._streams:
            next_s, end_s, period, v, w, out = stream
            if next_s <= now_s < end_s:
                self._seq += 1
                args = (("v", repr(v)), ("w", repr(w)), ("seq", str(self._seq)))
                token = rt.commands.put("velocity", args, source="scenario")
                out.token = out.token or token
                stream[0] = next_s + period * max(1, math.floor((now_s - next_s) / period) + 1)

    def _credit(self, rt: Runtime, out: EventOutcome, t: float) -> None:
        """The first transition since the event whose reasons name the event's cause; none within the
        event's duration plus REACTION_WINDOW_S: the event caused no transition (said so in the report)."""
        ev = out.event
        signatures = cause_signatures(ev)
        since = out.fired_at_s + rt.motion_start_s
        for tr in rt.transitions_since(since):
            if any(sig in reason for reason in tr[2] for sig in signatures):
                out.state_entered, out.reasons = tr[1], tr[2]
                out.reaction_ticks = max(0, tr[3] - out.fired_tick - 1)  # 0: the same tick
                return
        length = ev.duration_s if math.isfinite(ev.duration_s) else 0.0
        if t > out.fired_at_s + length + REACTION_WINDOW_S:
            out.caused_none = True

    def _move_obstacles(self, rt: Runtime, t: float) -> None:
        from wmr.drivers.sim.world import Obstacle

        world = self.world
        dt = rt.cfg.loop.period_s
        for idx, ux, uy, speed in self._moving:
            o = world.obstacles[idx]
            world.obstacles[idx] = Obstacle(o.x_m + ux * speed * dt, o.y_m + uy * speed * dt, o.radius_m)

    def _measure(self, rt: Runtime, t: float) -> None:
        world = self.world
        truth = world.state()
        speed = abs(truth.forward_mps)
        for out in self.outcomes:
            if out.token and not out.command_answer:
                res = rt.commands.wait(out.token, 0.0)
                if res is not None:
                    out.command_answer = ("accepted: " if res.accepted else "refused: ") + res.reason
            if not out.state_entered and not out.caused_none:
                self._credit(rt, out, t)
            if not math.isfinite(out.standstill_at_s):
                lx, ly = out._last_xy
                out.distance_m += math.hypot(truth.x_p_m - lx, truth.y_p_m - ly)
                out._last_xy = (truth.x_p_m, truth.y_p_m)
                out.yaw_change_rad = truth.phi_rad - out._start_yaw
                if out.state_entered and speed < STANDSTILL_MPS:
                    out.standstill_at_s = t
            if out.obstacle_index >= 0:
                o = world.obstacles[out.obstacle_index]
                gap = math.hypot(o.x_m - truth.x_p_m, o.y_m - truth.y_p_m) - o.radius_m - world.robot_radius_m
                out.min_clearance_m = min(out.min_clearance_m, gap)
