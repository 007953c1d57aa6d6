"""Slip-compensating ESO-ASMC ("slip-asmc"): the paper's ESO-ASMC fed with the body's motion.

Ready: this module is complete (SlipAsmcController, SlipCompensation); docs/model.md derives it.

The wheel encoders measure zeta = (v, w), the body moves with (v - delta_v, w - delta_w) and a lateral
skid u (the paper's (6)). The paper's controllers close the kinematic loop on zeta, so every slip
they cannot see brakes or turns the body. This controller takes, from the runtime's estimate of the
body's motion (control/body_motion.py: the accelerometer held to the estimated position), delta_v and
u, and the gyro's true yaw rate (delta_w = w - gyro), and:

1. Kinematic level, on the body: the Kanayama law (13) on the pose error, with the error's
   derivative (14) from the body's rates. A persistent skid u is compensated on the course angle (the
   direction P travels), not the heading: to travel along phi_d at v_d with a skid u the robot must
   head phi_d - asin(u / v_d) at a forward speed sqrt(v_d^2 - u^2); the offset's rate is fed forward
   into w_c so the heading turns with it. u is low-passed (``skid_filter_s``) and passed through a
   small deadband (``skid_deadband_mps``) first: a fast skid corrected through the heading makes
   things worse, and so would the estimate's own bias. A bounded, leaky integral of the cross-track
   error removes what the skid estimate leaves.
2. Slip feed-forward: the body's commanded rates become wheel-rate commands by adding the slip back,
   zeta_c = (v_cb + delta_v, w_cb + delta_w) (low-passed, ``slip_filter_s``), so the wheels spin as
   much faster as the slip needs instead of braking the body.
3. Dynamic level: the ASMC of (24)-(27) on the wheel rates with a linear ESO at a higher bandwidth
   (the fast disturbance channel), a tanh boundary layer, the leaky adaptive gain and anti-windup.
4. Regulation where the reference stops (v_d = w_d = 0 for ``park_dwell_s``, and not slowed by the
   supervisor: ``Reference.speed_scale`` is 1): the Kanayama law cannot remove a lateral error at
   v_d = 0, so the goal is regulated by a polar point-stabiliser (drive to the point, forwards or
   backwards, at a bounded speed, then turn to the goal heading).

Without these inputs (``Measurement`` defaults: no slip, no skid, no gyro) it is ESO-ASMC with its own
gains. Per-tick cost: plain floats, 7.9 us median against ESO-ASMC's 3.6 us (bench/controller_step.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from wmr.control.asmc import AsmcController, AsmcGains
from wmr.control.checks import check_fields, finite_nonnegative
from wmr.control.controller import ControlStep
from wmr.control.eso import Eso
from wmr.control.kinematic import KinematicOutput, wrap_angle
from wmr.control.params import PAPER_ROBOT, KinematicGains, RobotParams
from wmr.control.types import ZERO_TORQUE_INVALID, Measurement, Reference, step_inputs_finite

_HALF_PI = 0.5 * math.pi


def _deadband(x: float, width: float) -> float:
    """x moved towards 0 by width, and 0 within it (continuous: no step at the edge)."""
    return x - width if x > width else (x + width if x < -width else 0.0)


@dataclass(frozen=True, slots=True)
class SlipCompensation:
    """How the body's motion enters (docs/model.md, "slip-asmc"). SI units.

    - ``skid_filter_s``: time constant of the low-pass on the skid estimate before the course
      correction (a 2 Hz skid is attenuated ~13x at 1 s).
    - ``slip_filter_s``: time constant of the low-pass on the slip feed-forward (delta_v, delta_w).
    - ``max_skid_ratio``: |u / v_d| is bounded by this in the course correction.
    - ``skid_deadband_mps``, ``slip_deadband_mps``: skid and forward slip below these are not
      compensated (the body-motion estimate's own offset, ~1 cm/s).
    - ``lateral_ki``: integral gain on the cross-track error (1/s^2 per m); ``lateral_integral_limit``
      bounds the integral (m s); ``lateral_leak_per_s`` lets it forget.
    - ``stop_speed_mps``: |v_d| below this is a stopped reference (no course correction, no integral).
    - ``park_dwell_s``: the reference must stand still this long before the goal is regulated;
      ``park_gain``: 1/s on the distance; ``park_speed_mps``: the speed bound while regulating;
      ``park_tolerance_m``: inside it only the heading is regulated.
    """

    skid_filter_s: float = 0.5
    slip_filter_s: float = 0.15
    max_skid_ratio: float = 0.8
    skid_deadband_mps: float = 0.02
    slip_deadband_mps: float = 0.015
    lateral_ki: float = 0.5
    lateral_integral_limit: float = 0.2
    lateral_leak_per_s: float = 0.02
    stop_speed_mps: float = 0.02
    park_dwell_s: float = 0.5
    park_gain: float = 1.0
    park_speed_mps: float = 0.15
    park_tolerance_m: float = 0.005

    def __post_init__(self) -> None:
        check_fields(self, finite_nonnegative, "finite and >= 0", "slip compensation ")
        if not 0.0 < self.max_skid_ratio < 1.0:
            raise ValueError(f"max_skid_ratio must be in (0, 1), got {self.max_skid_ratio!r}")
        if self.park_speed_mps <= 0.0 or self.stop_speed_mps <= 0.0:
            raise ValueError("park_speed_mps and stop_speed_mps must be > 0")


class SlipAsmcController(AsmcController):
    """ESO-ASMC on the wheel rates, commanded from the body's motion (module docstring)."""

    # AsmcController's signature and its compensation: a signature, not logic.
    def __init__(
        self,
        params: RobotParams = PAPER_ROBOT,
        kinematic: KinematicGains | None = None,
        gains: AsmcGains | None = None,
        observers: tuple[Eso, Eso] | None = None,
        compensation: SlipCompensation | None = None,
    ) -> None:
        self.compensation = compensation if compensation is not None else SlipCompensation()
        super().__init__(params, kinematic, gains, observers)
        self.name = "slip-asmc"

    def reset(self, v_mps: float = 0.0, w_radps: float = 0.0) -> None:
        super().reset(v_mps, w_radps)
        self.slip_v = 0.0  # filtered delta_v, delta_w, u (and the first poles of their filters)
        self.slip_w = 0.0
        self.skid_u = 0.0
        self._slip_v1 = self._slip_w1 = self._skid_u1 = 0.0
        self.int_y = 0.0  # cross-track integral (m s)
        self.parking = False
        self._stopped_s = 0.0
        self._offset = 0.0
        self._offset_valid = False
        self._parked = False

    def update(self, m: Measurement, ref: Reference, dt_s: float) -> ControlStep:
        if not step_inputs_finite(m, ref, dt_s):
            return ZERO_TORQUE_INVALID, self._status
        c = self.compensation
        v, w = m.v_mps, m.w_radps
        # The body's motion: slip, skid and the gyro's yaw rate (a missing input keeps the last value).
        dv, u, gyro = m.v_slip_mps, m.u_skid_mps, m.yaw_rate_radps
        # Two-pole low-passes (each pole at twice the set time constant's rate): no direct path for
        # the estimate's noise into the commands, so little torque chatter from it.
        a_fast = dt_s / (0.5 * c.slip_filter_s + dt_s)
        if dv - dv == 0.0:
            self._slip_v1 += a_fast * (dv - self._slip_v1)
            self.slip_v += a_fast * (self._slip_v1 - self.slip_v)
        if gyro - gyro == 0.0:
            self._slip_w1 += a_fast * ((w - gyro) - self._slip_w1)
            self.slip_w += a_fast * (self._slip_w1 - self.slip_w)
        if u - u == 0.0:
            a_skid = dt_s / (0.5 * c.skid_filter_s + dt_s)
            self._skid_u1 += a_skid * (u - self._skid_u1)
            self.skid_u += a_skid * (self._skid_u1 - self.skid_u)
        vb = v - self.slip_v
        wb = w - self.slip_w
        k = self._body_law(m, ref, vb, wb, dt_s)
        # Wheel-rate command: the body's command plus the slip the wheels must make up for. (Its rate
        # is not fed forward: differentiated, the estimate's noise costs more torque than it buys.)
        # The forward slip passes a deadband: the body-motion estimate's own offset (~1 cm/s) would
        # otherwise hold the robot 1 cm behind its reference for good.
        sv = _deadband(self.slip_v, c.slip_deadband_mps)
        k = k._replace(v_c=k.v_c + sv, w_c=k.w_c + self.slip_w)
        return self._dynamic(v, w, k, dt_s)

    def _body_law(self, m: Measurement, ref: Reference, vb: float, wb: float, dt: float) -> KinematicOutput:
        c = self.compensation
        kg = self.law.gains
        k1, k2, k3 = kg.k1, kg.k2, kg.k3
        vd, wd = ref.v_mps, ref.w_radps
        phi = m.phi_rad
        cp, sp = math.cos(phi), math.sin(phi)
        dx, dy = ref.x_m - m.x_m, ref.y_m - m.y_m
        xe = cp * dx + sp * dy
        ye = cp * dy - sp * dx
        moving = abs(vd) > c.stop_speed_mps
        if moving or abs(wd) > c.stop_speed_mps or ref.speed_scale < 1.0:
            self._stopped_s = 0.0
            self.parking = False
        else:
            self._stopped_s += dt
            self.parking = self._stopped_s >= c.park_dwell_s
        if self.parking:
            self._offset_valid = False  # no course-offset rate across a stop (park_dwell_s may be 0)
            return self._park(xe, ye, wrap_angle(ref.phi_rad - phi), vb, wb)
        # Course correction for the low-passed skid: head off by -asin(u / v_d), go sqrt(v_d^2 - u^2).
        if moving:
            # A deadband: the estimate's own small bias (a yaw error of 0.01 rad is 5 mm/s of skid at
            # 0.5 m/s) is not turned into a heading offset; the cross-track integral takes the rest.
            ratio = _deadband(self.skid_u, c.skid_deadband_mps) / vd
            lim = c.max_skid_ratio
            ratio = lim if ratio > lim else (-lim if ratio < -lim else ratio)
            offset = -math.asin(ratio)
            along = math.sqrt(1.0 - ratio * ratio)
        else:
            offset, along = 0.0, 1.0
            self._offset_valid = False  # no rate across a stop (the offset is dropped, not turned)
        vde = vd * along
        # The heading must turn with the offset: its rate is fed forward (a finite difference of a
        # low-passed signal; the first tick after a reset has none).
        offset_rate = (offset - self._offset) / dt if self._offset_valid else 0.0
        self._offset, self._offset_valid = offset, moving
        wd = wd + offset_rate
        pe = wrap_angle(ref.phi_rad + offset - phi)
        cpe, spe = math.cos(pe), math.sin(pe)
        # Leaky, bounded cross-track integral, frozen while stopped or while the torque is held.
        if moving and not self._held:
            iy = self.int_y + (ye - c.lateral_leak_per_s * self.int_y) * dt
            lim_i = c.lateral_integral_limit
            self.int_y = lim_i if iy > lim_i else (-lim_i if iy < -lim_i else iy)
        lateral = k2 * ye + k3 * spe + c.lateral_ki * self.int_y
        v_c = vde * cpe + k1 * xe
        w_c = wd + vde * lateral
        # q_e_dot from the body's motion: P moves with (vb, u) in the robot frame, the reference point
        # with v_d along ref.phi_rad; the slowly varying course offset is taken as constant.
        cr, sr = math.cos(pe - offset), math.sin(pe - offset)
        u = self.skid_u
        xe_dot = vd * cr - vb + ye * wb
        ye_dot = vd * sr - u - xe * wb
        pe_dot = wd - wb
        vde_dot = ref.v_dot * along
        v_c_dot = vde_dot * cpe - vde * spe * pe_dot + k1 * xe_dot
        w_c_dot = ref.w_dot + vde_dot * lateral + vde * (k2 * ye_dot + k3 * cpe * pe_dot + c.lateral_ki * ye)
        return KinematicOutput(v_c, w_c, v_c_dot, w_c_dot, xe, ye, pe)

    def _park(self, xe: float, ye: float, pe: float, vb: float, wb: float) -> KinematicOutput:
        """Regulate the goal (x_e, y_e in the robot frame): farther than the tolerance, turn towards it
        (or its reverse) and drive onto it; within it, turn to the goal heading. The two phases switch
        with a hysteresis (in at the tolerance, out at 4x it): a goal a few mm away has no bearing."""
        c = self.compensation
        kg = self.law.gains
        rho = math.hypot(xe, ye)
        tol = c.park_tolerance_m
        self._parked = rho <= (4.0 * tol if self._parked else tol)
        if self._parked:
            return KinematicOutput(kg.k1 * xe, kg.k3 * math.sin(pe), 0.0, 0.0, xe, ye, pe)
        alpha = math.atan2(ye, xe)  # bearing of the goal from the heading
        sign = 1.0
        if alpha > _HALF_PI:  # behind: reverse onto it rather than turn around
            alpha -= math.pi
            sign = -1.0
        elif alpha < -_HALF_PI:
            alpha += math.pi
            sign = -1.0
        ca = math.cos(alpha)
        speed = min(c.park_gain * rho, c.park_speed_mps) * ca * ca  # drive once facing it
        return KinematicOutput(sign * speed * ca, kg.k3 * alpha, 0.0, 0.0, xe, ye, pe)
