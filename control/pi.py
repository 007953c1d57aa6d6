"""Baseline: a PI wheel-velocity loop on the same kinematic law (13).

This is what a ros2_control diff_drive_controller user runs today: (v_c, w_c) becomes wheel-rate
set-points, and each drive closes a PI loop on its wheel rate. Gains are chosen from the robot's
reduced inertia per wheel on the forward channel, J = M11 r^2 / 2, for a closed-loop natural frequency
w_n and damping zeta_pi: Kp = 2 zeta_pi w_n J, Ki = w_n^2 J (docs/model.md). Anti-windup: the
integrator stops while the output is at the torque limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from wmr.control.controller import ZERO_STATUS, ControllerStatus, ControlStep, fast_new
from wmr.control.kinematic import KinematicLaw
from wmr.control.params import PAPER_ROBOT, KinematicGains, RobotParams
from wmr.control.types import ZERO_TORQUE_INVALID, Measurement, Reference, WheelTorques, step_inputs_finite


@dataclass(frozen=True, slots=True)
class PiGains:
    kp: float
    ki: float
    torque_limit_nm: float = 50.0

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "torque_limit_nm"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"PI gain {name} must be finite and >= 0, got {v!r}")
        if self.torque_limit_nm <= 0.0:
            raise ValueError("PI torque_limit_nm must be > 0")

    @staticmethod
    def from_bandwidth(
        params: RobotParams = PAPER_ROBOT,
        natural_freq_radps: float = 10.0,
        damping: float = 1.0,
        torque_limit_nm: float = 50.0,
    ) -> PiGains:
        j = params.m11 * params.wheel_radius_m**2 / 2.0
        return PiGains(2.0 * damping * natural_freq_radps * j, natural_freq_radps**2 * j, torque_limit_nm)


class PiController:
    """Per-wheel PI on the wheel-rate error; the set-points come from the kinematic law."""

    name = "pi"

    def __init__(
        self,
        params: RobotParams = PAPER_ROBOT,
        kinematic: KinematicGains | None = None,
        gains: PiGains | None = None,
    ) -> None:
        self.params = params
        self.law = KinematicLaw(kinematic)
        self.gains = gains if gains is not None else PiGains.from_bandwidth(params)
        self._r = params.wheel_radius_m
        self._b = params.half_track_m
        self.reset()

    def reset(self, v_mps: float = 0.0, w_radps: float = 0.0) -> None:
        self.int_r = 0.0
        self.int_l = 0.0
        self._status = ZERO_STATUS

    @property
    def status(self) -> ControllerStatus:
        """The status as of the last update or reset (no observer, no adaptive gain: zeros for them)."""
        return self._status

    def applied(self, tau_r_nm: float, tau_l_nm: float) -> None:
        """Nothing to do: the PI loop has no model of the applied torque (anti-windup uses its own limit)."""

    def update(self, m: Measurement, ref: Reference, dt_s: float) -> ControlStep:
        if not step_inputs_finite(m, ref, dt_s):
            return ZERO_TORQUE_INVALID, self._status
        v_c, w_c, _, _, x_e, y_e, phi_e = self.law.compute(m, ref)  # one unpack, not nine field reads
        status = fast_new(ControllerStatus, (v_c, w_c, x_e, y_e, phi_e, 0.0, 0.0, 0.0, 0.0))
        self._status = status
        r, b = self._r, self._b
        err_r = (v_c + b * w_c) / r - (m.v_mps + b * m.w_radps) / r
        err_l = (v_c - b * w_c) / r - (m.v_mps - b * m.w_radps) / r
        g = self.gains
        lim = g.torque_limit_nm
        out = []
        for err, integ in ((err_r, self.int_r), (err_l, self.int_l)):
            trial = integ + err * dt_s
            tau = g.kp * err + g.ki * trial
            if abs(tau) > lim:  # conditional integration: hold the integrator at the limit
                tau = math.copysign(lim, tau)
                trial = integ
            out.append((tau, trial))
        (tau_r, self.int_r), (tau_l, self.int_l) = out
        return fast_new(WheelTorques, (tau_r, tau_l, True)), status
