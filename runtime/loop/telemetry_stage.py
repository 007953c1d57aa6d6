"""The loop's telemetry stage: a state sample every N ticks, safety events as they happen, a cached
status for the zenoh queryable, and the operator-link check. Nothing here blocks the loop.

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
from wmr.runtime.log import Log
from wmr.runtime.loop.commands import CommandBox
from wmr.runtime.loop.path_stage import LoopView, PathStage
from wmr.runtime.loop.paths import PathProgress
from wmr.runtime.loop.timing import LoopStats
from wmr.runtime.safety import SafetyOutput, Transition
from wmr.runtime.telemetry.publisher import TelemetryError, TelemetryNode
from wmr.runtime.telemetry.scene import Cone, cones, drivers_proximity, path_ahead, scene_sample
from wmr.runtime.telemetry.schema import odom_sample, state_sample, wrap_pi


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

    def attach(
        self,
        drivers: DriverSet,
        safety_status: Callable[[], dict[str, object]],
        paths: PathStage | None = None,
        estimator: PoseEstimator | None = None,
    ) -> None:
        """The opened drivers, the supervisor's status (the status reply shows them) and the path stage
        (it plans the paths sent to cmd/path; its view gives the scene's path ahead), once they exist."""
        self.drivers = drivers
        self._safety_status = safety_status
        self._estimator = estimator  # odometry's covariances
        self._view = paths.view if paths is not None else None
        self._cones = cones(drivers)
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
        node = self.node
        if node is None:
            return
        if now_s >= self._next_refresh:
            self._refresh(now_s)
            self._scene(now_s, node)
        self._countdown -= 1
        if self._countdown > 0:
            return
        self._countdown = self.every
        s = self.stats
        x, y, yaw = pose
        yaw = wrap_pi(yaw)  # every published angle in (-pi, pi]: the reference's heading too (below)
        # One keyword a field, written out: the publish stage's hot path (no dict or loop built per sample).
        node.offer_state(
            state_sample(
                robot=self.cfg.robot_id,
                t_s=now_s,
                tick=tick,
                x=x,
                y=y,
                yaw=yaw,
                x_d=ref.x_m,
                y_d=ref.y_m,
                phi_d=wrap_pi(ref.phi_rad),
                v_d=ref.v_mps,
                w_d=ref.w_radps,
                x_e=status.x_e,
                y_e=status.y_e,
                phi_e=status.phi_e,
                v=v,
                w=w,
                v_c=status.v_c,
                w_c=status.w_c,
                tau_cmd_r=cmd[0],
                tau_cmd_l=cmd[1],
                tau_r=tau[0],
                tau_l=tau[1],
                d_v=status.d_hat_v,
                d_w=status.d_hat_w,
                mu_v=status.mu_hat_v,
                mu_w=status.mu_hat_w,
                safety=out.state.value,
                reasons=out.reasons,
                wake_p99_us=self._wake_p99,
                compute_p99_us=self._compute_p99,
                overruns=s.overruns,
                missed_ticks=s.missed_ticks,
                mono_ns=time.monotonic_ns(),
                path=paths.state(path_time_s) if paths is not None and paths.plan is not None else None,
                proximity=drivers_proximity(self.drivers, out.clearance_m)
                if self.drivers is not None
                else None,
            )
        )
        est = self._estimator
        if est is not None:  # at the state's rate: odometry for planners (nav_msgs/Odometry's fields)
            xx, xy, xa, yy, ya, aa = est.pose_covariance()
            _, _, _, gyro_var, slip_var, skid_var = est.covariance_diag()
            node.offer_odom(
                odom_sample(
                    robot=self.cfg.robot_id,
                    t_s=now_s,
                    mono_ns=time.monotonic_ns(),
                    unix_s=time.time(),
                    x=x,
                    y=y,
                    yaw=yaw,
                    v=v,
                    w=w,
                    pose_cov=((xx, xy, xa), (xy, yy, ya), (xa, ya, aa)),
                    twist_var=(slip_var, skid_var, gyro_var),  # what the encoders' v and the gyro's w lack
                )
            )

    def _scene(self, now_s: float, node: TelemetryNode) -> None:
        """Once a second: the body, the cones and the reference path ahead (runtime/telemetry/scene.py)."""
        view = self._view
        if view is None:
            return
        trajectory, tau = view()[:2]
        ring, det = self._cones
        model = self.cfg.model
        node.offer_scene(
            scene_sample(
                robot=self.cfg.robot_id,
                t_s=now_s,
                half_track_m=model.half_track_m,
                wheel_radius_m=model.wheel_radius_m,
                sensors=ring,
                detector=det,
                path=path_ahead(trajectory, tau),
            )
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
