"""The loop's safety stage: operator commands, the supervisor's decision, the torque gate, the speed
scale of the reference, drive enable/disable and bumpless re-engagement.

Order within a tick: commands are taken at the start; the reference is sampled at the path time tau
the speed scaler integrates (the scale decided on the previous tick, one period of lag); after the
controller, the supervisor decides on this tick's inputs and gates this tick's torque, so a touch
removes torque on the same tick. The gated torque is what the controller's ESO is told was applied.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable

from wmr.control.controller import TrackingController
from wmr.control.estimator import PoseEstimator
from wmr.control.twist_reference import TwistReference
from wmr.control.types import Reference, Trajectory, WheelTorques
from wmr.drivers.interfaces import DriverSet, WheelState
from wmr.runtime.log import Log
from wmr.runtime.loop.commands import CommandBox
from wmr.runtime.safety import (
    SafetyConfig,
    SafetyInputs,
    SafetyOutput,
    SafetyState,
    SafetySupervisor,
    SpeedScaler,
    Transition,
)

_INF = math.inf
#: In a STOP, a robot this far ahead of its reference along the path (m) re-anchors the path at the
#: robot: beyond the along-track error of tracking; it ran on (a stall) and must not drive back.
REANCHOR_ON_STOP_M = 0.05
#: The states in which the supervisor stops the robot: entering one ends a velocity twist.
_STOPPED = (SafetyState.STOP, SafetyState.ESTOP, SafetyState.FAULT)


class SafetyStage:
    def __init__(
        self,
        cfg: SafetyConfig,
        drivers: DriverSet,
        controller: TrackingController,
        box: CommandBox,
        wheel_radius_m: float,
        half_track_m: float,
        *,
        max_log: int = 1000,
        log_to: Log | None = None,
    ) -> None:
        self._say = log_to if log_to is not None else Log()  # the runtime's log port
        geometry = (
            drivers.ranges.geometry()
            if drivers.ranges is not None and hasattr(drivers.ranges, "geometry")
            else ()
        )
        obstacle_geometry = None
        if drivers.obstacle is not None and hasattr(drivers.obstacle, "geometry"):
            obstacle_geometry = drivers.obstacle.geometry()
        self.supervisor = SafetySupervisor(cfg, tuple(geometry), obstacle_geometry)
        self.scaler = SpeedScaler.from_config(cfg, wheel_radius_m, half_track_m)
        self.inputs = SafetyInputs(
            position_t_s=-_INF if drivers.position is not None else None,
            imu_t_s=-_INF if drivers.imu is not None else None,
            ranges_t_s=-_INF if drivers.ranges is not None else None,
            obstacle_t_s=-_INF if drivers.obstacle is not None else None,
            touch_t_s=-_INF if drivers.touch is not None else None,
        )
        self.drivers = drivers
        self.trajectory: Trajectory | None = None  # set by the runtime: the reference to re-anchor on
        self.controller = controller
        self.box = box
        self.output: SafetyOutput = self.supervisor.last_output
        self.log: deque[tuple[float, str, tuple[str, ...], int]] = deque(
            maxlen=max_log
        )  # t, state, reasons, tick
        self._torque_was_enabled = True
        self._drives_were_enabled = True
        self._tick = 0
        self.autostart = False  # keep asking for a start until the first RUN (set by the runtime)
        # Live changes (trajectory, gains): the runtime applies them between ticks; returns (ok, reasons).
        self.transition_listeners: list[Callable[[Transition], None]] = []  # telemetry events
        self.on_change: (
            Callable[[str, tuple[tuple[str, str], ...], object], tuple[bool, list[str]]] | None
        ) = None
        self._next_autostart_s = 0.0
        self.now_s = 0.0  # the loop's time at the start of the current tick (velocity commands' dead-man)

    # ------------------------------------------------------------------ start of tick

    def take_commands(self, now_s: float) -> None:
        sup = self.supervisor
        self.now_s = now_s
        if self.autostart:
            if self.output.state in (SafetyState.RUN, SafetyState.SLOW):
                self.autostart = False
            elif (
                self.output.awaiting_start
                and not self.output.awaiting_reset
                and now_s >= self._next_autostart_s
            ):
                self._next_autostart_s = now_s + 0.2  # until every stream has reported: a start is refused
                sup.command_start()
        items, estop = self.box.take()
        if estop:
            sup.command_estop()
        for c in items:
            if c.name == "estop":
                self.box.answer(c.token, True, "e-stop")
                continue
            if c.name == "stop":
                sup.command_stop()
                ok, reasons = True, ["controlled stop"]
            elif c.name == "start":
                ok, reasons = sup.command_start()
            elif c.name == "reset":
                ok, reasons = self._reset(now_s)
            elif c.name in ("trajectory", "gains", "path", "velocity") and self.on_change is not None:
                ok, reasons = self.on_change(c.name, c.args, c.payload)
            else:
                ok, reasons = False, [f"command {c.name!r} is not handled by the safety stage"]
            self.box.answer(c.token, ok, "; ".join(reasons) if reasons else "accepted")
            if ok and c.name == "velocity":
                continue  # a stream of them (teleoperation): only refusals are logged
            level = "info" if ok else "warn"
            self._say(level, "command", name=c.name, source=c.source, accepted=ok, reason="; ".join(reasons))

    def _reset(self, now_s: float) -> tuple[bool, list[str]]:
        """An operator reset: a latched drive fault is first reset in the drives (the fault-reset edge
        of CiA 402); the supervisor then judges the reset on the drives' fault as it is now."""
        drives = self.drivers.drives
        if self.output.awaiting_reset and drives.fault:
            why = drives.reset_fault(now_s)
            if why:
                self._say("warn", "drive_fault_reset_refused", reason=why)
        return self.supervisor.request_reset(drives.fault)

    def reference(self, trajectory: Trajectory) -> tuple[Reference, Reference]:
        """(scaled reference for the controller, the trajectory's own sample at tau). A velocity twist is
        moved on to tau first (its speeds held while the supervisor stops the robot)."""
        if type(trajectory) is TwistReference:
            trajectory.advance(self.scaler.tau, self.now_s, self.output.speed_scale == 0.0)
        raw = trajectory.sample(self.scaler.tau)
        return self.scaler.scaled(raw), raw

    # ------------------------------------------------------------------ after control

    def decide_and_gate(
        self,
        now_s: float,
        dt: float,
        wheels: WheelState,
        v: float,
        w: float,
        cmd: WheelTorques,
        tracking_error_m: float,
        est: PoseEstimator,
        raw: Reference,
        overrun_streak: int,
    ) -> tuple[float, float]:
        ds = self.drivers
        inp = self.inputs
        inp.now_s = now_s
        inp.v_mps = v
        inp.w_radps = w
        inp.set_wheels(wheels)
        inp.tau_r_nm = cmd.right_nm
        inp.tau_l_nm = cmd.left_nm
        inp.cmd_valid = cmd.valid
        inp.v_ref_mps = raw.v_mps
        inp.tracking_error_m = tracking_error_m
        inp.drive_fault = ds.drives.fault
        inp.overrun_streak = overrun_streak
        inp.fix_age_s = est.last_fix_age(now_s) if ds.position is not None else 0.0
        inp.last_correction_m = est.last_correction_m
        cov = est.covariance_diag()
        inp.position_std_m = (cov[0] if cov[0] > cov[1] else cov[1]) ** 0.5
        if ds.position is not None:
            inp.position_t_s = now_s - inp.fix_age_s
        if ds.imu is not None:
            s = ds.imu.latest()
            inp.imu_t_s = s.t_s if s is not None else -_INF
        if ds.ranges is not None:
            inp.set_ranges(ds.ranges.latest())
        if ds.obstacle is not None:
            inp.set_obstacle(ds.obstacle.latest())
        if ds.touch is not None:
            inp.set_touch(ds.touch.latest())
        sup = self.supervisor
        out = sup.update(inp)
        self.output = out
        if out.state is SafetyState.STOP and out.torque_enabled:
            ahead = (est.x - raw.x_m) * math.cos(raw.phi_rad) + (est.y - raw.y_m) * math.sin(raw.phi_rad)
            if ahead > REANCHOR_ON_STOP_M:
                # The robot is past its stopping reference (it ran on through a stall, or a fix moved
                # the estimate): stop where it is, rather than drive back to a point it has passed.
                self.reanchor(est.x, est.y, back_s=0.0, ahead_s=10.0, scale=self.scaler.scale, yaw=est.yaw)
        self._tick += 1
        if out.torque_enabled:
            self.scaler.step(out.speed_scale, dt, raw.v_mps, raw.w_radps)
        else:
            self.scaler.halt()
        tau = (
            sup.gate(cmd.right_nm, cmd.left_nm, wheels.psi_r_dot, wheels.psi_l_dot)
            if cmd.valid
            else (0.0, 0.0)
        )
        if not cmd.valid and out.torque_enabled:
            tau = sup.gate(math.nan, math.nan, wheels.psi_r_dot, wheels.psi_l_dot)  # non-finite output: FAULT
        if out.torque_enabled and not self._torque_was_enabled:
            tau = (0.0, 0.0)  # this tick's command came from the state before re-engagement: not applied
        self._drive_enable(out, v, w, est)
        twist = self.trajectory if type(self.trajectory) is TwistReference else None
        for tr in sup.take_transitions():
            if twist is not None and tr.to_state in _STOPPED and tr.from_state is not tr.to_state:
                self._end_twist(twist, tr.to_state, est)
            self.log.append((tr.t_s, tr.to_state.value, tr.reasons, self._tick))
            for listener in self.transition_listeners:
                listener(tr)
            self._say(
                "warn" if tr.to_state in (SafetyState.ESTOP, SafetyState.FAULT) else "info",
                "safety",
                state=tr.to_state.value,
                previous=tr.from_state.value,
                reasons="; ".join(tr.reasons),
            )
        if twist is not None and self.scaler.scale == 0.0:
            twist.rest(now_s)  # the reference stands: a twist with nothing to follow is at rest
        return tau

    def _end_twist(self, twist: TwistReference, state: SafetyState, est: PoseEstimator) -> None:
        """The supervisor stopped the robot: the twist follows no command any more, and a controlled
        STOP runs from where the robot is, along its motion. A twist has no path to be re-anchored on
        in path time: its integrated pose, started where it took over, can lie beside or ahead of the
        robot, which a STOP holding it there would drive back to (and the stop monitor take for a stop
        that does not progress)."""
        if state is SafetyState.STOP and self.output.torque_enabled and not twist.ended:
            twist.anchor(est.x, est.y, est.yaw)
        twist.end()

    def _drive_enable(self, out: SafetyOutput, v: float, w: float, est: PoseEstimator) -> None:
        drives = self.drivers.drives
        if not out.drives_enabled:
            if self._drives_were_enabled:
                # ESTOP and FAULT: an active stop by the drives' own quick stop ramp (stop category 1,
                # torque off at standstill), not a coast; it runs in the drives, not in this loop.
                drives.command(0.0, 0.0)
                drives.quick_stop()
        elif not drives.enabled:
            drives.activate()
        self._drives_were_enabled = out.drives_enabled
        if out.torque_enabled and not self._torque_was_enabled:
            # Re-engagement after torque was off (ESTOP/FAULT, a touch): the robot may have rolled
            # away from the frozen reference. Re-anchor the path time at the closest point of the
            # trajectory and restart the observer, the sliding integral and the adaptive gain from the
            # measured state, so that motion resumes without a torque jump.
            self.reanchor(est.x, est.y, yaw=est.yaw)
            self.controller.reset(v, w)
        self._torque_was_enabled = out.torque_enabled

    def reanchor(
        self,
        x: float,
        y: float,
        back_s: float = 5.0,
        ahead_s: float = 20.0,
        scale: float = 0.0,
        yaw: float = math.nan,
    ) -> float:
        """Move the path time tau to the point of the trajectory closest to (x, y) near the current tau
        (a coarse search, then a finer one around the best): done at re-engagement only, not every tick.
        A velocity twist is not a path in time (its sample is the same at every tau): its pose is moved
        to the robot's (x, y and ``yaw``, its own heading kept when NaN) instead."""
        trajectory = self.trajectory
        if trajectory is None:
            return self.scaler.tau
        if type(trajectory) is TwistReference:
            trajectory.anchor(x, y, yaw if yaw == yaw else trajectory.sample(self.scaler.tau).phi_rad)
            self.scaler.reset(self.scaler.tau, scale)
            return self.scaler.tau
        sample = trajectory.sample
        tau0 = self.scaler.tau
        best_t, best_d = tau0, math.inf
        lo, hi, step = max(0.0, tau0 - back_s), tau0 + ahead_s, 0.02
        for _ in range(2):
            t = lo
            while t <= hi:
                r = sample(t)
                d = (r.x_m - x) ** 2 + (r.y_m - y) ** 2
                if d < best_d:
                    best_t, best_d = t, d
                t += step
            lo, hi, step = max(0.0, best_t - step), best_t + step, step / 20.0
        self.scaler.reset(best_t, scale)
        return best_t

    @property
    def ticks(self) -> int:
        """Decisions taken so far (the tick index the transition log refers to)."""
        return self._tick

    def transitions_since(self, t_s: float) -> list[tuple[float, str, tuple[str, ...], int]]:
        """The logged transitions at or after t_s, oldest first: (t, state, reasons, tick)."""
        return [entry for entry in self.log if entry[0] >= t_s]

    def status(self) -> dict[str, object]:
        out = self.output
        return {
            "state": out.state.value,
            "reasons": list(out.reasons),
            "speed_scale": round(self.scaler.scale, 3),
            "awaiting_start": out.awaiting_start,
            "awaiting_reset": out.awaiting_reset,
            "counters": dict(self.supervisor.counters),
        }
