"""Slowing and stopping along the path by time-scaling the reference trajectory.

The supervisor says how fast the robot may go as a fraction ``target`` in [0, 1] of the reference
speed (RUN 1, SLOW in between, STOP 0). Scaling the *time* of the trajectory keeps the robot on its
path: the runtime samples the trajectory at a path time tau with

    tau_dot = s                     (s: the scale, rate-limited towards the target)

and hands the controller the time-scaled reference (chain rule, ' = d/dtau):

    v = s v_d(tau)                  w = s w_d(tau)
    v_dot = s^2 v_d'(tau) + s_dot v_d(tau)          w_dot = s^2 w_d'(tau) + s_dot w_d(tau)

x, y and phi are the trajectory's at tau. With s = 0 the reference stands still where it is.

The scale moves towards the target no faster than the deceleration and the wheel acceleration
allow: the term s_dot v_d is the forward acceleration the scaling adds, so

    |s_dot| <= decel / max(|v_d|, v_min)      and      |s_dot| <= wheel_accel / max(|psi_r_d|, |psi_l_d|, v_min / r)

with psi_{r,l}_d = (v_d +- b w_d) / r the reference's wheel rates. At 1 m/s and 1 m/s^2 a STOP
takes 1 s and 0.5 m. The same rate applies when speeding up again, so a restart is gentle too.

Wiring (one tick): ``ref_d = trajectory.sample(scaler.tau)``; ``ref = scaler.scaled(ref_d)`` to the
controller; ``inputs.v_ref_mps = ref_d.v_mps``; ``out = supervisor.update(inputs)``;
``scaler.step(out.speed_scale, dt, ref_d.v_mps, ref_d.w_radps)`` (the new scale is used from the next
tick: one tick of lag, 2 ms at 500 Hz); in ESTOP/FAULT ``scaler.halt()``.

Pure: no I/O, no clock. ``step`` is a handful of float operations.
"""

from __future__ import annotations

import math

from wmr.control.types import Reference
from wmr.runtime.safety.config import SafetyConfig

__all__ = ["SpeedScaler"]


class SpeedScaler:
    """A rate-limited speed scale ``s`` in [0, 1] and the path time ``tau`` it integrates to."""

    __slots__ = (
        "_b",
        "_decel",
        "_inv_r",
        "_v_min",
        "_wheel_acc",
        "_wheel_min",
        "scale",
        "scale_dot",
        "tau",
    )

    # Constructor parameters (a signature, not logic: alike in shape only to other signatures).
    def __init__(
        self,
        decel_mps2: float,
        wheel_accel_limit_radps2: float,
        wheel_radius_m: float,
        half_track_m: float,
        *,
        min_ref_speed_mps: float = 0.05,
        scale: float = 0.0,
        tau: float = 0.0,
    ) -> None:
        for name, value in (
            ("decel_mps2", decel_mps2),
            ("wheel_accel_limit_radps2", wheel_accel_limit_radps2),
            ("wheel_radius_m", wheel_radius_m),
            ("half_track_m", half_track_m),
            ("min_ref_speed_mps", min_ref_speed_mps),
        ):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        _check_start(tau, scale)
        self._decel = decel_mps2
        self._wheel_acc = wheel_accel_limit_radps2
        self._inv_r = 1.0 / wheel_radius_m
        self._b = half_track_m
        self._v_min = min_ref_speed_mps
        self._wheel_min = min_ref_speed_mps / wheel_radius_m
        self.scale = scale
        self.scale_dot = 0.0
        self.tau = tau

    @classmethod
    def from_config(
        cls, cfg: SafetyConfig, wheel_radius_m: float, half_track_m: float, *, tau: float = 0.0
    ) -> SpeedScaler:
        """Starts at scale 0 (standing still): the first RUN ramps the reference up."""
        return cls(
            cfg.decel_mps2,
            cfg.wheel_accel_limit_radps2,
            wheel_radius_m,
            half_track_m,
            min_ref_speed_mps=cfg.min_ref_speed_mps,
            tau=tau,
        )

    def max_rate(self, v_ref: float, w_ref: float) -> float:
        """The largest |s_dot| (1/s) allowed for the reference speeds (v_ref, w_ref) at the current tau."""
        av = abs(v_ref)
        rate = self._decel / (av if av > self._v_min else self._v_min)
        bw = abs(self._b * w_ref)
        psi = (av + bw) * self._inv_r  # the faster wheel: max(|v + b w|, |v - b w|) = |v| + |b w|
        # A NaN reference compares False everywhere and gets the rates of a reference at v_min.
        wheel = self._wheel_acc / (psi if psi > self._wheel_min else self._wheel_min)
        return wheel if wheel < rate else rate

    def step(self, target: float, dt: float, v_ref: float, w_ref: float) -> float:
        """Move the scale towards ``target`` (clipped to [0, 1]; NaN counts as 0) for ``dt`` seconds,
        advance tau by the mean scale over the step, and return the new scale.

        v_ref, w_ref: the trajectory's own (unscaled) rates at the current tau.
        """
        if not dt > 0.0 or dt == math.inf:  # also NaN
            self.scale_dot = 0.0
            return self.scale
        if not target > 0.0:  # also NaN
            target = 0.0
        elif target > 1.0:
            target = 1.0
        s0 = self.scale
        limit = self.max_rate(v_ref, w_ref) * dt
        d = target - s0
        if d > limit:
            d = limit
        elif d < -limit:
            d = -limit
        s1 = s0 + d
        if s1 < 0.0:  # rounding
            s1 = 0.0
        elif s1 > 1.0:
            s1 = 1.0
        self.scale = s1
        self.scale_dot = (s1 - s0) / dt
        self.tau += 0.5 * (s0 + s1) * dt
        return s1

    def halt(self) -> None:
        """Freeze the reference at once (ESTOP/FAULT: torque is off, the ramp is meaningless)."""
        self.scale = 0.0
        self.scale_dot = 0.0

    def reset(self, tau: float = 0.0, scale: float = 0.0) -> None:
        """Restart at path time ``tau`` (e.g. a new trajectory, re-anchored at the robot's pose)."""
        _check_start(tau, scale)
        self.tau = tau
        self.scale = scale
        self.scale_dot = 0.0

    def scaled(self, ref: Reference) -> Reference:
        """The time-scaled reference for the controller, from the trajectory sampled at ``tau``."""
        s = self.scale
        if s == 1.0 and self.scale_dot == 0.0:
            return ref
        sd = self.scale_dot
        s2 = s * s
        return Reference(
            ref.x_m,
            ref.y_m,
            ref.phi_rad,
            s * ref.v_mps,
            s * ref.w_radps,
            s2 * ref.v_dot + sd * ref.v_mps,
            s2 * ref.w_dot + sd * ref.w_radps,
            s,
        )


def _check_start(tau: float, scale: float) -> None:
    """A start (construction, reset): ``scale`` in [0, 1], ``tau`` finite."""
    if not 0.0 <= scale <= 1.0:
        raise ValueError(f"scale must be in [0, 1], got {scale!r}")
    if not math.isfinite(tau):
        raise ValueError(f"tau must be finite, got {tau!r}")
