"""Adaptive sliding mode control (24)-(27), alone (ASMC) or with an ESO per channel (ESO-ASMC).

  s      = e + Lambda int e,            e = zeta_c - zeta                      (24)
  tau_S  = S2^-1 [zeta_c_dot - f(zeta) + Lambda e + mu_hat sw(s)]              (26)
  mu_hat_dot = eta |s|, projected onto [mu_min, mu_max]                        (27) + projection
  tau    = tau_S - S2^-1 D_hat                                                 (ESO-ASMC, from (22))

The paper's adaptive law only grows; the projection bounds it (PAPER-NOTES item 5). sw is sign (the
paper), a saturation with boundary layer phi, or tanh(s / phi) (item 6). The ESO is fed the torque
actually applied (``applied``), not the one commanded, so it does not wind up while a drive is held
(item 7). Non-finite input never enters the state: the step is refused with an invalid zero command.

The held disturbance estimates and the adaptive gains live in the last ControllerStatus
(control/controller.py): the step reads them from it and returns the new one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from enum import Enum

from wmr.control.checks import check_fields, finite_nonnegative
from wmr.control.controller import ZERO_STATUS, ControllerStatus, ControlStep, fast_new
from wmr.control.eso import Eso, ObserverUnstable
from wmr.control.kinematic import KinematicLaw, KinematicOutput
from wmr.control.params import PAPER_ROBOT, KinematicGains, RobotParams
from wmr.control.types import ZERO_TORQUE_INVALID, Measurement, Reference, WheelTorques

_isfinite = math.isfinite


class Switching(Enum):
    SIGN = "sign"
    SATURATION = "saturation"
    TANH = "tanh"


@dataclass(frozen=True, slots=True)
class AsmcGains:
    """Sliding-mode gains. Paper (Section 5): Lambda = diag(0.5, 0.5), mu = diag(1.5, 1.5) (mu_hat(0)).

    eta (adaptation rate) is not given by the paper; mu_min/mu_max bound mu_hat; boundary_layer is phi
    for saturation/tanh (ignored by sign); integral_limit bounds |int e| (0 = off). Outside the paper:
    ``leakage_per_s`` pulls mu_hat back towards mu at that rate (sigma-modification: the gain can come
    down once the disturbance is gone; 0 = the paper's ratchet), and ``anti_windup`` freezes int e
    while the applied torque differs from the commanded one (a torque limit or the safety gate held it).
    """

    lambda_v: float = 0.5
    lambda_w: float = 0.5
    mu_v: float = 1.5
    mu_w: float = 1.5
    eta: float = 0.5
    mu_min: float = 0.0
    mu_max: float = 5.0
    switching: Switching = Switching.SIGN
    boundary_layer: float = 0.05
    integral_limit: float = 0.0
    leakage_per_s: float = 0.0
    anti_windup: bool = False

    def __post_init__(self) -> None:
        numbers = [f.name for f in fields(self) if f.name not in ("switching", "anti_windup")]
        check_fields(self, finite_nonnegative, "finite and >= 0", "ASMC gain ", numbers)
        if self.lambda_v <= 0.0 or self.lambda_w <= 0.0:
            raise ValueError("ASMC lambda_v and lambda_w must be > 0")
        if not (self.mu_min <= min(self.mu_v, self.mu_w) and max(self.mu_v, self.mu_w) <= self.mu_max):
            raise ValueError(
                f"ASMC needs mu_min <= mu_v, mu_w <= mu_max, got mu_min={self.mu_min}, "
                f"mu=({self.mu_v}, {self.mu_w}), mu_max={self.mu_max}"
            )
        if self.switching is not Switching.SIGN and self.boundary_layer <= 0.0:
            raise ValueError("ASMC boundary_layer must be > 0 for saturation/tanh switching")


def model_constants(p: RobotParams) -> tuple[float, float, float, float, float, float, float]:
    """What the sliding stage reads of the model: M11, M22, m d, r / 2, b and the S2 rows s2v, s2w
    (a_v = (tau_r + tau_l) s2v, a_w = (tau_r - tau_l) s2w); also BatchAsmc's."""
    s2v = 1.0 / (p.wheel_radius_m * p.m11)
    s2w = p.half_track_m / (p.wheel_radius_m * p.m22)
    return p.m11, p.m22, p.mass_kg * p.centroid_offset_m, 0.5 * p.wheel_radius_m, p.half_track_m, s2v, s2w


class AsmcController:
    """ASMC, or ESO-ASMC when given one observer per velocity channel (v, w)."""

    def __init__(
        self,
        params: RobotParams = PAPER_ROBOT,
        kinematic: KinematicGains | None = None,
        gains: AsmcGains | None = None,
        observers: tuple[Eso, Eso] | None = None,
    ) -> None:
        self.params = params
        self.law = KinematicLaw(kinematic)
        self.gains = gains if gains is not None else AsmcGains()  # also sets the step's copy, _g
        self.observers = observers
        self.name = "eso-asmc" if observers is not None else "asmc"
        self._m11, self._m22, self._md, self._half_r, self._b, self._s2v, self._s2w = model_constants(params)
        self.reset()

    def reset(self, v_mps: float = 0.0, w_radps: float = 0.0) -> None:
        """Restart from the measured state: observers at zeta with D_hat = 0, sliding integral 0, mu_hat = mu."""
        g = self.gains
        self.int_v = 0.0
        self.int_w = 0.0
        self.s_v = 0.0
        self.s_w = 0.0
        self._status = ZERO_STATUS._replace(mu_hat_v=g.mu_v, mu_hat_w=g.mu_w)
        self._started = False
        self._f_v = 0.0
        self._f_w = 0.0
        self._applied = (0.0, 0.0)
        self._held = False  # the last command was not applied as commanded (anti-windup)
        if self.observers is not None:
            self.observers[0].reset(v_mps)
            self.observers[1].reset(w_radps)

    @property
    def gains(self) -> AsmcGains:
        return self._gains

    @gains.setter
    def gains(self, gains: AsmcGains) -> None:
        self._gains = gains
        # What the step reads of the gains, in one tuple (one unpack, not fourteen attribute reads).
        self._g = (
            gains.lambda_v,
            gains.lambda_w,
            gains.mu_v,
            gains.mu_w,
            gains.eta,
            gains.mu_min,
            gains.mu_max,
            # the switching as two flags: an Enum member read costs more than the sign itself
            gains.switching is Switching.SIGN,
            gains.switching is Switching.TANH,
            gains.boundary_layer,
            gains.integral_limit,
            gains.leakage_per_s,
            gains.anti_windup,
        )

    @property
    def status(self) -> ControllerStatus:
        """The status as of the last update or reset (D_hat and mu_hat held there between steps)."""
        return self._status

    def applied(self, tau_r_nm: float, tau_l_nm: float) -> None:
        """Tell the controller the torque that was really applied (after limits and safety)."""
        if _isfinite(tau_r_nm) and _isfinite(tau_l_nm):
            cmd = self._applied
            self._held = tau_r_nm != cmd[0] or tau_l_nm != cmd[1]
            self._applied = (tau_r_nm, tau_l_nm)

    def update(self, m: Measurement, ref: Reference, dt_s: float) -> ControlStep:
        v, w = m.v_mps, m.w_radps
        # step_inputs_finite(m, ref, dt_s), inline: a call less per tick
        if not (
            dt_s > 0.0
            and _isfinite(dt_s)
            and _isfinite(m.x_m + m.y_m + m.phi_rad + v + w)
            and _isfinite(ref.x_m + ref.y_m + ref.phi_rad + ref.v_mps + ref.w_radps + ref.v_dot + ref.w_dot)
        ):
            return ZERO_TORQUE_INVALID, self._status
        return self._dynamic(v, w, self.law.compute(m, ref), dt_s)

    def _dynamic(self, v: float, w: float, k: KinematicOutput, dt_s: float) -> ControlStep:
        """The sliding-mode stage on zeta = (v, w) towards zeta_c of ``k`` (with the ESO if any)."""
        lam_v, lam_w, mu_v_ref, mu_w_ref, eta, mu_min, mu_max, sign, tanh, phi, lim, leak, anti_windup = (
            self._g
        )
        prev = self._status
        _, _, _, _, _, d_v, d_w, mu_v0, mu_w0 = prev  # the held D_hat and mu_hat (one unpack: cheap)
        obs = self.observers
        if obs is not None:
            if self._started:
                tr, tl = self._applied
                try:
                    d_v = obs[0].update(v, self._f_v + (tr + tl) * self._s2v, dt_s)
                    d_w = obs[1].update(w, self._f_w + (tr - tl) * self._s2w, dt_s)
                except ObserverUnstable:
                    # An observer that cannot step at this dt (a clamped dt after a stall, a live
                    # change): no usable torque; the supervisor picks the fail-safe. Never raise.
                    return ZERO_TORQUE_INVALID, prev
            else:
                obs[0].reset(v)
                obs[1].reset(w)
        self._started = True

        v_c, w_c, v_c_dot, w_c_dot, x_e, y_e, phi_e = k  # one unpack, not seven field reads
        e_v = v_c - v
        e_w = w_c - w
        if anti_windup and self._held:
            int_v, int_w = self.int_v, self.int_w
        else:
            int_v = self.int_v + e_v * dt_s
            int_w = self.int_w + e_w * dt_s
        if lim > 0.0:
            int_v = min(lim, max(-lim, int_v))
            int_w = min(lim, max(-lim, int_w))
        s_v = e_v + lam_v * int_v
        s_w = e_w + lam_w * int_w
        mu_v = mu_v0 + eta * abs(s_v) * dt_s
        mu_w = mu_w0 + eta * abs(s_w) * dt_s
        if leak > 0.0:
            mu_v -= leak * (mu_v0 - mu_v_ref) * dt_s
            mu_w -= leak * (mu_w0 - mu_w_ref) * dt_s
        # the projection onto [mu_min, mu_max]; strictly inside it, min(max(...)) is mu itself
        if not mu_min < mu_v < mu_max:
            mu_v = min(mu_max, max(mu_min, mu_v))
        if not mu_min < mu_w < mu_max:
            mu_w = min(mu_max, max(mu_min, mu_w))

        if sign:  # sign(s): 0.0 at 0 and for NaN
            sw_v = 1.0 if s_v > 0.0 else -1.0 if s_v < 0.0 else 0.0
            sw_w = 1.0 if s_w > 0.0 else -1.0 if s_w < 0.0 else 0.0
        elif tanh:
            sw_v = math.tanh(s_v / phi)
            sw_w = math.tanh(s_w / phi)
        else:
            sw_v = min(1.0, max(-1.0, s_v / phi))
            sw_w = min(1.0, max(-1.0, s_w / phi))

        md = self._md
        f_v = md * w * w / self._m11
        f_w = -md * v * w / self._m22
        a_v = v_c_dot - f_v + lam_v * e_v + mu_v * sw_v - d_v
        a_w = w_c_dot - f_w + lam_w * e_w + mu_w * sw_w - d_w
        force = self._m11 * a_v
        moment_b = self._m22 * a_w / self._b
        tau_r = self._half_r * (force + moment_b)
        tau_l = self._half_r * (force - moment_b)
        if not (_isfinite(tau_r) and _isfinite(tau_l)):
            # The observer's and the kinematic law's outputs stand; the adaptive gain is not taken.
            self._status = ControllerStatus(v_c, w_c, x_e, y_e, phi_e, d_v, d_w, mu_v0, mu_w0)
            return ZERO_TORQUE_INVALID, self._status
        self.int_v, self.int_w = int_v, int_w
        self.s_v, self.s_w = s_v, s_w
        status = fast_new(ControllerStatus, (v_c, w_c, x_e, y_e, phi_e, d_v, d_w, mu_v, mu_w))
        self._status = status
        self._f_v, self._f_w = f_v, f_w
        self._applied = (tau_r, tau_l)  # until told otherwise
        return fast_new(WheelTorques, (tau_r, tau_l, True)), status
