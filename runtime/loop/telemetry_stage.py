"""The loop's telemetry stage: a tick record every N ticks, safety events as they happen, a cached
status for the zenoh queryable, and the operator-link check. Nothing here blocks the loop.

The loop fills a preallocated record of the tick's values (runtime/telemetry/tick_record.py) in the
sender's ring and advances an index; the sender's thread (runtime/telemetry/sender.py) builds the
state and odometry samples from it, encodes and puts them, and the scene once a second from the path
ahead the loop sampled. A full ring drops the record (counted in the status reply's ``telemetry``
block, ``records_dropped``; logged and sent as a ``telemetry_dropped`` event at most once a second).

It opens before any device is touched. A node that cannot open (port taken, bad certificate) is a
start-up error when ``telemetry.required`` is true (the robot expects its operators' commands: it must
not run on deaf, nor a second runtime on the first one's port); when false it is a warning and the
robot runs on without telemetry or commands.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from wmr.control.controller import ControllerStatus
from wmr.control.estimator import PoseEstimator
from wmr.control.types import Reference
from wmr.drivers.interfaces import DriverSet
from wmr.runtime import __version__
from wmr.runtime.config.runtime_config import RuntimeConfig
from wmr.runtime.log import Log, Throttle
from wmr.runtime.loop.commands import CommandBox
from wmr.runtime.loop.path_stage import LoopView, PathStage
from wmr.runtime.loop.paths import PathProgress
from wmr.runtime.loop.timing import LoopStats
from wmr.runtime.safety import SafetyInputs, SafetyOutput, Transition
from wmr.runtime.telemetry.publisher import TelemetryError, TelemetryNode
from wmr.runtime.telemetry.scene import Cone, cones, path_ahead, scene_sample
from wmr.runtime.telemetry.sender import TelemetrySender
from wmr.runtime.telemetry.tick_record import TICK, fill

#: How long closing waits for the sender to send what is queued and end.
SENDER_JOIN_S = 1.0
_mono = time.monotonic_ns
_wall = time.time


class TelemetryStage:
    def __init__(
        self,
        cfg: RuntimeConfig,
        box: CommandBox,
        stats: LoopStats,
        drivers: DriverSet | None = None,
        safety_status: Callable[[], dict[str, object]] | None = None,
        log_to: Log | None = None,
    ) -> None:
        self._say = log_to if log_to is not None else Log()  # the runtime's log port
        self.cfg = cfg
        self.stats = stats
        self.drivers = drivers
        self._safety_status = safety_status
        self._status: dict[str, Any] = {"config": cfg.summary(), "version": __version__}
        self._wake_p99 = float("nan")
        self._compute_p99 = float("nan")
        self._next_refresh = 0.0
        self.node: TelemetryNode | None = TelemetryNode(
            cfg.telemetry, cfg.robot_id, box, status=lambda: self._status
        )
        self.every = self.node.every(cfg.loop.rate_hz)
        self._countdown = 0
        self._stop_sent = False
        self._view: Callable[[], LoopView] | None = None  # the path stage's: the scene's path ahead
        self._cones: tuple[list[Cone], Cone | None] = ([], None)
        self._estimator: PoseEstimator | None = None
        self._inputs: SafetyInputs | None = None
        self._prox: tuple[bool, bool, bool] | None = None  # (any, obstacle detector, touch sensor)
        self.sender: TelemetrySender | None = None  # while the node is open
        self._full_log = Throttle(1.0)
        self._error_log = Throttle(1.0)

    def attach(
        self,
        drivers: DriverSet,
        safety_status: Callable[[], dict[str, object]],
        paths: PathStage | None = None,
        estimator: PoseEstimator | None = None,
        inputs: SafetyInputs | None = None,
    ) -> None:
        """The opened drivers, the supervisor's status (the status reply shows them), the path stage
        (it plans the paths sent to cmd/path; its view gives the scene's path ahead), the estimator
        (odometry's covariances) and the supervisor's inputs (the proximity block's readings)."""
        self.drivers = drivers
        self._safety_status = safety_status
        self._estimator = estimator
        self._inputs = inputs
        self._view = paths.view if paths is not None else None
        self._cones = cones(drivers)
        has_obstacle, has_touch = drivers.obstacle is not None, drivers.touch is not None
        if drivers.ranges is not None or has_obstacle or has_touch:
            self._prox = (True, has_obstacle, has_touch)
        if self.node is not None:
            self.node.path_handler = paths.prepare if paths is not None else None

    def open(self) -> None:
        """Open the node; TelemetryError when it cannot and ``telemetry.required``, else a warning."""
        assert self.node is not None
        try:
            self.node.open()
            self._say(
                "info", "telemetry_open", robot=self.cfg.robot_id, listen=",".join(self.cfg.telemetry.listen)
            )
            self.node.offer_event("started", robot=self.cfg.robot_id, version=__version__)
            self.sender = TelemetrySender(
                self.node, self.cfg.robot_id, scene=self._scene_sample, on_error=self._sender_error
            ).start()
            self.node.sender = self.sender  # its counters in the status reply
        except TelemetryError as exc:
            self.node = None
            if self.cfg.telemetry.required:
                raise
            self._say(
                "warn",
                "telemetry_unavailable",
                error=str(exc),
                consequence="running without telemetry or operator commands (telemetry.required is false)",
            )

    def close(self) -> None:
        sender, self.sender = self.sender, None
        if sender is not None and not sender.close(SENDER_JOIN_S):
            self._say(
                "warn",
                "telemetry_sender_stuck",
                pending=sender.head - sender.tail,
                consequence=f"not ended within {SENDER_JOIN_S:g} s: closing the node under it",
            )
        if self.node is not None:
            self.node.offer_event("stopping")
            self.node.close()
            self.node = None

    def on_transition(self, tr: Transition) -> None:
        if self.node is not None:
            level = "warn" if tr.to_state.value in ("ESTOP", "FAULT") else "info"
            self.node.offer_event(
                "safety_state",
                level=level,
                state=tr.to_state.value,
                previous=tr.from_state.value,
                reasons=list(tr.reasons),
                t_s=tr.t_s,
            )

    def link_lost(self) -> bool:
        """True once per loss, when link_loss_stop is configured and the operators went away: again
        after an operator came back and went (each loss is a controlled stop, not only the first)."""
        node = self.node
        if node is None or not self.cfg.telemetry.link_loss_stop:
            return False
        if not node.link_lost():
            self._stop_sent = False
            return False
        if self._stop_sent:
            return False
        self._stop_sent = True
        return True

    def tick(
        self,
        tick: int,
        now_s: float,
        pose: tuple[float, float, float],
        ref: Reference,
        status: ControllerStatus,
        v: float,
        w: float,
        cmd: tuple[float, float],
        tau: tuple[float, float],
        out: SafetyOutput,
        paths: PathProgress | None = None,
        path_time_s: float = 0.0,
    ) -> None:
        sender = self.sender
        if sender is None:
            return
        if now_s >= self._next_refresh:
            self._refresh(now_s)
            self._offer_scene(now_s, sender)
        self._countdown -= 1
        if self._countdown > 0:
            return
        self._countdown = self.every
        rec = sender.claim()
        if rec is None:
            self._ring_full(now_s, sender)
            return
        s = self.stats
        fill(
            rec,
            tick,
            now_s,
            _mono(),
            _wall(),
            pose,
            ref,
            status,
            v,
            w,
            cmd[0],
            cmd[1],
            tau[0],
            tau[1],
            out,
            self._wake_p99,
            self._compute_p99,
            s.overruns,
            s.missed_ticks,
            paths,
            path_time_s,
            self._prox,
            self._inputs,
            self._estimator,
        )
        sender.publish()

    def last_record(self, tick: int) -> list[Any] | None:
        """The record this stage handed over for ``tick`` (the Foxglove recorder's tap copies it), if any."""
        sender = self.sender
        if sender is None or sender.head == 0:
            return None
        rec = sender.last()
        return rec if rec[TICK] == tick else None

    def _ring_full(self, now_s: float, sender: TelemetrySender) -> None:
        n = self._full_log.ready(now_s)
        if not n:
            return
        fields: dict[str, object] = {"lost": n, "total": sender.dropped, "capacity": sender.capacity}
        self._say(
            "warn", "telemetry_ring_full", **fields, consequence="state samples dropped: the sender is behind"
        )
        if self.node is not None:
            self.node.offer_event("telemetry_dropped", level="warn", **fields)

    def _sender_error(self, exc: BaseException) -> None:  # the sender's thread
        n = self._error_log.ready(time.monotonic())
        if n:
            self._say("error", "telemetry_sender_error", error=repr(exc), count=n)

    def _offer_scene(self, now_s: float, sender: TelemetrySender) -> None:
        """Once a second: the reference path ahead, sampled here (the loop's trajectory); the sender
        builds the scene around it (runtime/telemetry/scene.py)."""
        view = self._view
        if view is None:
            return
        trajectory, tau = view()[:2]
        sender.offer_scene(now_s, path_ahead(trajectory, tau))

    def _scene_sample(self, t_s: float, path: list[tuple[float, float, float]]) -> dict[str, Any]:
        """The scene around ``path`` (the sender's thread: the cones and the model are fixed)."""
        ring, det = self._cones
        model = self.cfg.model
        return scene_sample(
            robot=self.cfg.robot_id,
            t_s=t_s,
            half_track_m=model.half_track_m,
            wheel_radius_m=model.wheel_radius_m,
            sensors=ring,
            detector=det,
            path=path,
        )

    def _refresh(self, now_s: float) -> None:
        """Once a second: percentiles and the status the queryable answers with (zenoh threads read it)."""
        self._next_refresh = now_s + 1.0
        s = self.stats
        self._wake_p99 = s.wake.percentile_us(99)
        self._compute_p99 = s.tick.percentile_us(99)
        self._status = {
            "config": self.cfg.summary(),
            "version": __version__,
            "loop": {
                "ticks": s.ticks,
                "overruns": s.overruns,
                "missed_ticks": s.missed_ticks,
                "wake_p99_us": self._wake_p99,
                "compute_p99_us": self._compute_p99,
            },
            "safety": self._safety_status() if self._safety_status is not None else None,
            "drivers": {d.name: d.health.as_dict() for d in self.drivers.all()}
            if self.drivers is not None
            else {},
        }
