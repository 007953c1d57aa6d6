"""The safety supervisor: one snapshot of the robot in, a safety state and a torque gate out, every tick.

States (docs/safety.md has the diagram):

- RUN: full speed. SLOW: the reference is time-scaled down because of an obstacle ahead.
- STOP: controlled stop to zero speed (stop category 1: the controller brakes along the path, the
  drives stay enabled) and then holding. A STOP by obstacle clearance (or a stream that has never
  reported yet) clears by itself; every other STOP waits for a start once its cause has cleared.
- ESTOP: torque off, drives disabled (stop category 0), latched: reset (refused while a cause
  persists or the robot still moves), then start.
- FAULT: as ESTOP, for faults of the machine itself (drive fault, non-finite numbers, drives silent).

Pure: no I/O, no clock, no threads, no logging. The runtime fills one :class:`SafetyInputs` per tick
(plain floats), calls :meth:`SafetySupervisor.update`, then :meth:`SafetySupervisor.gate` on the
controller's torques, writes the gated torques and hands the same values to ``controller.applied()``.
Cause kinds are bits of an int, so a quiet tick costs a few comparisons; strings are only built for
causes that are active.
"""

from __future__ import annotations

import math
from collections import deque

from wmr.drivers.interfaces import RangeSensorGeometry
from wmr.runtime.safety.causes import (
    AUTO,
    B_CTL_INVALID,
    B_DRIVE_FAULT,
    B_FIX_AGE,
    B_INVALID_RANGES,
    B_NONFINITE,
    B_OBSTACLE,
    B_OP_ESTOP,
    B_OP_STOP,
    B_OVERRUN,
    B_POS_STD,
    B_POSE_JUMP,
    B_SATURATION,
    B_SLOW,
    B_STOP_MONITOR,
    B_TOUCH,
    B_TRACKING,
    CAUSE_KINDS,
    ESTOP,
    EVENTS,
    FAULT,
    LATCHING,
    NODATA_BIT,
    STALE_BIT,
    START_BLOCK,
    STOP,
)
from wmr.runtime.safety.config import SafetyConfig
from wmr.runtime.safety.geometry import SensorLayout, min_range
from wmr.runtime.safety.inputs import SafetyInputs, SafetyOutput, SafetyState, Transition
from wmr.runtime.safety.limits import limit_torques, overspeed_brake

__all__ = ["CAUSE_KINDS", "SafetyInputs", "SafetyOutput", "SafetyState", "SafetySupervisor", "Transition"]

_INF = math.inf


_LABEL = ("drive feedback", "position fix", "IMU", "ultrasonic ranges", "obstacle detector", "touch sensor")
_ZERO = (0.0, 0.0)
_WHERE = ("", "ahead", "behind")  # indexed by direction: 1 ahead, -1 behind

Reasons = list[tuple[int, str]]


class SafetySupervisor:
    """See the module docstring. ``range_geometry``: the range sensors in the order of
    ``SafetyInputs.ranges``; ``obstacle_geometry``: the obstacle detector's (None: assume it faces
    forward with a 30 deg field of view)."""

    def __init__(
        self,
        config: SafetyConfig,
        range_geometry: tuple[RangeSensorGeometry, ...] = (),
        obstacle_geometry: RangeSensorGeometry | None = None,
        *,
        max_transitions: int = 256,
    ) -> None:
        self.config = config
        det = obstacle_geometry if obstacle_geometry is not None else RangeSensorGeometry(0.0, 0.0, 0.0)
        self.layout = SensorLayout.build(tuple(range_geometry), det, config.fov_margin_deg)
        self._n_ranges = len(self.layout.cones)
        self._timeouts = (
            config.drives_timeout_s,
            config.position_timeout_s,
            config.imu_timeout_s,
            config.ranges_timeout_s,
            config.obstacle_timeout_s,
            config.touch_timeout_s,
        )
        self._slow_span = config.slow_distance_m - config.stop_distance_m
        self.counters: dict[str, int] = dict.fromkeys(CAUSE_KINDS, 0)
        self.resets_accepted = 0
        self.resets_refused = 0
        self.starts_refused = 0
        self.limited_ticks = 0
        self.transitions_dropped = 0
        self._transitions: deque[Transition] = deque(maxlen=max_transitions)
        self._now = -_INF
        self._seen = 0  # bit i: stream i has been fresh at least once
        self._mask = 0  # causes active at the last update (gate() may add nonfinite)
        self._reasons: Reasons = []
        self._latched: SafetyState | None = None
        self._awaiting_start = config.require_start_after_reset
        self._status: tuple[str, ...] = ("start required (power-on)",) if self._awaiting_start else ()
        self._state = SafetyState.STOP if self._awaiting_start else SafetyState.RUN
        self._torque_enabled = True
        self._moving = False
        self._vw = (0.0, 0.0)
        self._obstacle_stop = False
        self._sat_since = _INF
        # The monitored stop: armed when a STOP starts while moving, from the speed then (v0, w0) and
        # the ramp time it was given; see _stop_too_slow.
        self._stop_t0 = _INF
        self._stop_v0 = 0.0
        self._stop_w0 = 0.0
        self._stop_ramp_s = 0.0
        self._pending_start = False
        self._pending_stop = False
        self._pending_estop = False
        self._pending_reset = False
        self.last_output = SafetyOutput(
            self._state, self._status, 0.0, True, True, False, self._awaiting_start, False, _INF, 0
        )

    # ------------------------------------------------------------------ state, read-only

    @property
    def state(self) -> SafetyState:
        return self._state

    @property
    def awaiting_start(self) -> bool:
        return self._latched is None and self._awaiting_start

    @property
    def awaiting_reset(self) -> bool:
        return self._latched is not None

    @property
    def torque_enabled(self) -> bool:
        return self._torque_enabled

    def take_transitions(self) -> list[Transition]:
        """The state transitions since the last call (oldest first)."""
        out = list(self._transitions)
        self._transitions.clear()
        return out

    # ------------------------------------------------------------------ operator commands

    def command_estop(self) -> None:
        """E-stop (latched ESTOP) at the next update."""
        self._pending_estop = True

    def command_stop(self) -> None:
        """Controlled stop at the next update; a start is needed afterwards."""
        self._pending_stop = True

    def command_start(self) -> tuple[bool, list[str]]:
        """Leave a STOP that waits for a start. Judged now against the last update (and again at the
        next, which applies it; a stop arriving in the same tick wins)."""
        if self._latched is not None:
            self.starts_refused += 1
            return False, [f"{self._latched.value}: reset required first"]
        blocking = self._persisting(START_BLOCK)
        if blocking:
            self.starts_refused += 1
            return False, blocking
        self._pending_start = True
        return True, []

    def request_reset(self, drive_fault: str | None = None) -> tuple[bool, list[str]]:
        """Leave ESTOP/FAULT (to STOP awaiting start, or RUN if ``require_start_after_reset`` is off).
        Refused, with the reasons, while a latching cause persists or the robot still moves.
        ``drive_fault``: the drives' fault now (after a fault reset), instead of the last tick's."""
        if self._latched is None:
            return False, [f"nothing to reset: state {self._state.value}"]
        if drive_fault is None:
            reasons = self._persisting(LATCHING)
        else:
            reasons = self._persisting(LATCHING & ~B_DRIVE_FAULT)
            if drive_fault:
                reasons.insert(0, f"drive fault: {drive_fault}")
        if self._moving:
            v, w = self._vw
            reasons.append(f"robot still moving ({v:.2f} m/s, {w:.2f} rad/s)")
        if reasons:
            self.resets_refused += 1
            return False, reasons
        self._pending_reset = True
        return True, []

    def _persisting(self, kinds: int) -> list[str]:
        m = kinds & ~EVENTS
        return [text for bit, text in self._reasons if bit & m]

    # ------------------------------------------------------------------ the tick

    def update(self, inp: SafetyInputs) -> SafetyOutput:
        # Every tick: each check is written out (its bit, its reason) rather than table-driven, on purpose.
        cfg = self.config
        now = inp.now_s
        self._now = now
        mask = 0
        rs: Reasons = []
        timeouts = self._timeouts
        seen = self._seen

        # --- FAULT: the machine itself
        fault = inp.drive_fault
        if fault:
            mask |= B_DRIVE_FAULT
            rs.append((B_DRIVE_FAULT, f"drive fault: {fault}"))
        pr = inp.psi_r_dot
        pl = inp.psi_l_dot
        v = inp.v_mps
        w = inp.w_radps
        if not (pr - pr == 0.0 and pl - pl == 0.0 and v - v == 0.0 and w - w == 0.0):
            mask |= B_NONFINITE
            rs.append((B_NONFINITE, "non-finite wheel rates"))
        tr = inp.tau_r_nm
        tl = inp.tau_l_nm
        if not (tr - tr == 0.0 and tl - tl == 0.0):
            mask |= B_NONFINITE
            rs.append((B_NONFINITE, "non-finite controller output"))

        # --- streams: silent too long (or never reported: automatic STOP until the first sample)
        # Unrolled on purpose (the tick's hot path): one block a stream, no loop, getattr or tuple per tick.
        t = inp.drives_t_s
        if t is not None:
            if now - t <= timeouts[0]:
                seen |= 1
            else:
                mask |= self._stale(0, t, now, seen, rs)
        t = inp.touch_t_s
        if t is not None:
            if now - t <= timeouts[5]:
                seen |= 32
            else:
                mask |= self._stale(5, t, now, seen, rs)
        t = inp.position_t_s
        position_on = t is not None
        if t is not None:
            if now - t <= timeouts[1]:
                seen |= 2
            else:
                mask |= self._stale(1, t, now, seen, rs)
        t = inp.imu_t_s
        if t is not None:
            if now - t <= timeouts[2]:
                seen |= 4
            else:
                mask |= self._stale(2, t, now, seen, rs)
        t = inp.ranges_t_s
        ranges_on = t is not None
        if t is not None:
            if now - t <= timeouts[3]:
                seen |= 8
            else:
                mask |= self._stale(3, t, now, seen, rs)
        t = inp.obstacle_t_s
        obstacle_on = t is not None
        if t is not None:
            if now - t <= timeouts[4]:
                seen |= 16
            else:
                mask |= self._stale(4, t, now, seen, rs)
        self._seen = seen

        # --- ESTOP
        if inp.touch_pressed:
            mask |= B_TOUCH
            rs.append((B_TOUCH, "touch pressed"))
        if self._pending_estop:
            self._pending_estop = False
            mask |= B_OP_ESTOP
            rs.append((B_OP_ESTOP, "operator e-stop"))
        moving = not (abs(v) <= cfg.holding_speed_mps and abs(w) <= cfg.holding_yaw_rate_radps)
        if moving and now > self._stop_t0 and self._stop_too_slow(now, v, w):
            mask |= B_STOP_MONITOR
            rs.append(
                (
                    B_STOP_MONITOR,
                    f"stop not progressing as commanded (still {v:.2f} m/s, {w:.2f} rad/s "
                    f"{now - self._stop_t0:.2f} s after a stop from {self._stop_v0:.2f} m/s)",
                )
            )

        # --- STOP, start needed once cleared
        if position_on:
            age = inp.fix_age_s
            if not age <= cfg.position_timeout_s:
                mask |= B_FIX_AGE
                rs.append((B_FIX_AGE, f"no accepted position fix for {age:.3g} s"))
            std = inp.position_std_m
            if not std <= cfg.max_position_std_m:
                mask |= B_POS_STD
                rs.append((B_POS_STD, f"position std {std:.3g} m > {cfg.max_position_std_m:g} m"))
            jump = inp.last_correction_m
            if not jump <= cfg.pose_jump_m:
                mask |= B_POSE_JUMP
                rs.append((B_POSE_JUMP, f"pose jump {jump:.3g} m > {cfg.pose_jump_m:g} m"))
        lim = cfg.torque_limit_nm
        if abs(tr) >= lim or abs(tl) >= lim:
            if self._sat_since > now:
                self._sat_since = now
            elif now - self._sat_since >= cfg.saturation_time_s:
                mask |= B_SATURATION
                rs.append((B_SATURATION, f"torque at the limit for {now - self._sat_since:.3g} s"))
        else:
            self._sat_since = _INF
        err_lim = cfg.tracking_error_limit_m
        if err_lim > 0.0:
            err = inp.tracking_error_m
            if not err <= err_lim:
                mask |= B_TRACKING
                rs.append((B_TRACKING, f"tracking error {err:.3g} m > {err_lim:g} m"))
        if inp.overrun_streak >= cfg.overrun_streak_limit:
            mask |= B_OVERRUN
            rs.append((B_OVERRUN, f"{inp.overrun_streak} loop overruns in a row"))
        if not inp.cmd_valid:
            mask |= B_CTL_INVALID
            rs.append((B_CTL_INVALID, "controller output invalid"))
        if self._pending_stop:
            self._pending_stop = False
            mask |= B_OP_STOP
            rs.append((B_OP_STOP, "operator stop"))

        # --- obstacle clearance in the direction of motion: SLOW / STOP, automatic
        db = cfg.direction_deadband_mps
        if v > db:
            direction = 1
        elif v < -db:
            direction = -1
        else:
            vr = inp.v_ref_mps
            direction = 1 if vr > 0.0 else (-1 if vr < 0.0 else 0)
        clearance = _INF
        source = ""
        detector_stop = False
        if direction:
            layout = self.layout
            if ranges_on:
                ranges = inp.ranges
                if len(ranges) != self._n_ranges:
                    mask |= B_INVALID_RANGES
                    rs.append(
                        (B_INVALID_RANGES, f"{len(ranges)} ranges for {self._n_ranges} ultrasonic sensors")
                    )
                idx = layout.forward if direction > 0 else layout.backward
                if idx:
                    c, who, bad = min_range(ranges, idx)
                    if bad >= 0:
                        mask |= B_INVALID_RANGES
                        rs.append((B_INVALID_RANGES, f"ultrasonic {bad} range invalid ({ranges[bad]!r})"))
                    if who >= 0:
                        clearance = c
                        source = layout.cones[who].name
            if (
                obstacle_on
                and inp.obstacle_detected
                and (layout.detector_forward if direction > 0 else layout.detector_backward)
            ):
                dist = inp.obstacle_distance_m
                if dist < clearance and dist >= 0.0:
                    clearance = dist
                    source = "obstacle detector"
                if cfg.obstacle_detector_stop:
                    detector_stop = True
                    where = _WHERE[direction]
                    text = (
                        f"obstacle detected {dist:.2f} m {where} (obstacle detector)"
                        if dist >= 0.0 and dist < _INF
                        else f"obstacle detected {where} (obstacle detector)"
                    )
                    rs.append((B_OBSTACLE, text))
        slow_scale = 1.0
        stop_d = cfg.stop_distance_m
        if clearance <= stop_d or (self._obstacle_stop and clearance <= stop_d + cfg.clearance_hysteresis_m):
            self._obstacle_stop = True
            mask |= B_OBSTACLE
            rs.append((B_OBSTACLE, f"obstacle {clearance:.2f} m {_WHERE[direction]} ({source})"))
        else:
            self._obstacle_stop = False
            if detector_stop:
                mask |= B_OBSTACLE
            if clearance < cfg.slow_distance_m:
                slow_scale = (clearance - stop_d) / self._slow_span
                mask |= B_SLOW
                rs.append((B_SLOW, f"slowing: obstacle {clearance:.2f} m {_WHERE[direction]} ({source})"))

        # --- commands, latching, state
        prev = self._state
        note = ""
        if self._pending_reset:
            self._pending_reset = False
            if self._apply_reset(mask, moving):
                note = "operator reset"
        if mask & FAULT:
            if self._latched is not SafetyState.FAULT:
                self._latch(SafetyState.FAULT, rs, FAULT)
        elif mask & ESTOP and self._latched is None:
            self._latch(SafetyState.ESTOP, rs, ESTOP)
        if mask & STOP and not self._awaiting_start:
            self._awaiting_start = True
            if self._latched is None:
                self._status = (f"start required (stopped by: {_join(rs, STOP)})",)
        if self._pending_start:
            self._pending_start = False
            if self._latched is None and not mask & START_BLOCK and self._awaiting_start:
                self._awaiting_start = False
                self._status = ()
                note = "operator start"
            elif self._latched is not None or mask & START_BLOCK:
                self.starts_refused += 1
        latched = self._latched
        if latched is not None:
            state = latched
            scale = 0.0
        elif self._awaiting_start or mask & AUTO:
            state = SafetyState.STOP
            scale = 0.0
        elif mask & B_SLOW:
            state = SafetyState.SLOW
            scale = slow_scale
        else:
            state = SafetyState.RUN
            scale = 1.0
        torque = latched is None
        self._torque_enabled = torque
        stopping = state is SafetyState.STOP
        holding = stopping and not moving
        if stopping and moving:
            if self._stop_t0 == _INF and cfg.stop_monitor_margin_s > 0.0:
                ramp_v = abs(v) / cfg.decel_mps2
                ramp_w = max(abs(pr), abs(pl)) / cfg.wheel_accel_limit_radps2
                self._stop_t0 = now
                self._stop_v0, self._stop_w0 = abs(v), abs(w)
                self._stop_ramp_s = max(ramp_v, ramp_w)
        else:
            self._stop_t0 = _INF
        self._moving = moving
        self._vw = (v, w)

        # --- bookkeeping: counters (rising edges), reasons, transitions
        rising = mask & ~self._mask
        if rising:
            self._count(rising)
        self._mask = mask
        self._reasons = rs
        reasons = (*(text for _, text in rs), *self._status) if rs else self._status
        if state is not prev:
            self._state = state
            why = reasons
            if note:
                why = (*reasons, note)
            elif not why:
                why = (f"cleared: {'; '.join(self.last_output.reasons) or '?'}",)
            self._record(now, prev, state, why)
        out = SafetyOutput(
            state,
            reasons,
            scale,
            torque,
            torque,
            holding,
            latched is None and self._awaiting_start,
            latched is not None,
            clearance,
            direction,
        )
        self.last_output = out
        return out

    def gate(self, tau_r: float, tau_l: float, psi_r_dot: float, psi_l_dot: float) -> tuple[float, float]:
        """The torques to write (and to give the controller's ESO as applied): zero unless torque is
        enabled, then the curvature-preserving torque limit and the wheel-speed limit. A non-finite
        torque or wheel rate gives zero and a FAULT at once."""
        if not self._torque_enabled:
            return _ZERO
        if not (
            tau_r - tau_r == 0.0
            and tau_l - tau_l == 0.0
            and psi_r_dot - psi_r_dot == 0.0
            and psi_l_dot - psi_l_dot == 0.0
        ):
            self._gate_fault()
            return _ZERO
        cfg = self.config
        tau_r, tau_l, limited = limit_torques(tau_r, tau_l, cfg.torque_limit_nm)
        tau_r, tau_l, braked = overspeed_brake(
            tau_r, tau_l, psi_r_dot, psi_l_dot, cfg.wheel_speed_limit_radps
        )
        if limited or braked:
            self.limited_ticks += 1
        return tau_r, tau_l

    # ------------------------------------------------------------------ internals (off the quiet path)

    def _stop_too_slow(self, now: float, v: float, w: float) -> bool:
        """A STOP slower than its ramp: after the margin, |v| and |w| above the ramp from (v0, w0) to
        zero over the ramp time plus the standstill tolerances (encoders, noise, creep): ESTOP."""
        cfg = self.config
        elapsed = now - self._stop_t0 - cfg.stop_monitor_margin_s
        if elapsed <= 0.0:
            return False
        ramp = self._stop_ramp_s
        left = 1.0 - elapsed / ramp if ramp > elapsed else 0.0
        return (
            abs(v) > self._stop_v0 * left + cfg.stop_monitor_speed_mps
            or abs(w) > self._stop_w0 * left + cfg.stop_monitor_yaw_rate_radps
        )

    def _stale(self, i: int, t: float, now: float, seen: int, rs: Reasons) -> int:
        if t == -_INF and not seen & (1 << i):
            bit = NODATA_BIT[i]
            rs.append((bit, f"{_LABEL[i]}: no data yet"))
        else:
            bit = STALE_BIT[i]
            rs.append((bit, f"{_LABEL[i]} {now - t:.3g} s old"))
        return bit

    def _latch(self, state: SafetyState, rs: Reasons, kinds: int) -> None:
        self._latched = state
        self._status = (f"reset required (latched by: {_join(rs, kinds)})",)

    def _apply_reset(self, mask: int, moving: bool) -> bool:
        if self._latched is None:
            return False
        if mask & LATCHING or moving:
            self.resets_refused += 1
            return False
        self.resets_accepted += 1
        self._latched = None
        self._awaiting_start = self.config.require_start_after_reset
        self._status = ("start required (after reset)",) if self._awaiting_start else ()
        return True

    def _gate_fault(self) -> None:
        rs: Reasons = [(B_NONFINITE, "non-finite torque or wheel rate at the gate")]
        if not self._mask & B_NONFINITE:
            self.counters["nonfinite"] += 1
        self._mask |= B_NONFINITE
        self._reasons = self._reasons + rs
        self._torque_enabled = False
        prev = self._state
        if self._latched is not SafetyState.FAULT:
            self._latch(SafetyState.FAULT, rs, FAULT)
        self._state = SafetyState.FAULT
        if prev is not SafetyState.FAULT:
            self._record(self._now, prev, SafetyState.FAULT, (rs[0][1], *self._status))

    def _count(self, rising: int) -> None:
        counters = self.counters
        while rising:
            low = rising & -rising
            counters[CAUSE_KINDS[low.bit_length() - 1]] += 1
            rising ^= low

    def _record(self, now: float, prev: SafetyState, state: SafetyState, reasons: tuple[str, ...]) -> None:
        q = self._transitions
        if q.maxlen is not None and len(q) == q.maxlen:
            self.transitions_dropped += 1
        q.append(Transition(now, prev, state, reasons))


def _join(rs: Reasons, kinds: int) -> str:
    return "; ".join(text for bit, text in rs if bit & kinds) or "?"
