"""The simulated robot: the paper's dynamics with skid and slip, integrated with RK4.

State: centroid pose (x, y, phi), wheel angles (psi_r, psi_l) and zeta = (v, w), the body rates the
wheel encoders see. The body itself moves by (6), q_dot = J (zeta - delta) + N p0, and zeta obeys
the reduced dynamics obtained by substituting (7) into (1) and eliminating the constraint forces
with J^T (docs/model.md, "Plant"):

  M11 (v_dot - delta_v_dot) = (tau_r + tau_l)/r + m d phi_dot (w - delta_w) - I_w/r (th_r_dot + th_l_dot)
                              + m phi_dot u
  M22 (w_dot - delta_w_dot) = b (tau_r - tau_l)/r - m d phi_dot (v - delta_v) - m d u_dot
                              - I_w b/r (th_r_dot - th_l_dot)

with phi_dot = w - delta_w. Wheel torques are held constant over a step (zero-order hold, as a drive
applies them). The robot, its load and its floor come as one PlantParams (control/params.py):
``load_torque_nm`` adds a matched disturbance (a slope, a drag) on each wheel, ``load_ripple_nm`` a
sinusoidal one, ``rolling_resistance`` a drag against each wheel's rotation.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from wmr.control.params import PAPER_PLANT, PlantParams
from wmr.control.types import SlipProfile, SlipSample

_NO_SLIP_SAMPLE = SlipSample(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


class PlantState(NamedTuple):
    """A snapshot of the true robot (for fake drivers, emulators and metrics)."""

    t_s: float
    x_m: float  # centroid C
    y_m: float
    phi_rad: float
    psi_r_rad: float
    psi_l_rad: float
    v_mps: float  # zeta, from wheel rates
    w_radps: float
    psi_r_dot: float
    psi_l_dot: float
    x_p_m: float  # axle midpoint P (the tracked point)
    y_p_m: float
    forward_mps: float  # true body velocity of P in the body frame
    lateral_mps: float
    yaw_rate_radps: float


class _NoSlip:
    name = "none"

    def sample(self, t_s: float) -> SlipSample:
        return _NO_SLIP_SAMPLE


class Plant:
    """RK4 integration of the skidding, slipping WMR, with substeps no longer than ``max_substep_s``."""

    def __init__(
        self,
        plant_params: PlantParams = PAPER_PLANT,
        slip: SlipProfile | None = None,
        *,
        max_substep_s: float = 0.001,
    ) -> None:
        if not (max_substep_s > 0.0 and math.isfinite(max_substep_s)):
            raise ValueError(f"max_substep_s must be finite and > 0, got {max_substep_s!r}")
        self.plant_params = plant_params
        p = plant_params.robot
        self.params = p
        self.slip: SlipProfile = slip if slip is not None else _NoSlip()
        self.load_torque_nm = plant_params.load_torque_nm
        # Rolling resistance: a drag torque m g Crr r / 2 per wheel against its rotation, smoothed
        # through zero (tanh over 0.05 rad/s) so the integration stays smooth at standstill.
        self._rr_nm = plant_params.rolling_resistance * p.mass_kg * 9.80665 * p.wheel_radius_m / 2.0
        self.load_ripple_nm = plant_params.load_ripple_nm
        self._ripple_w = 2.0 * math.pi * plant_params.load_ripple_hz
        self.max_substep_s = max_substep_s
        self._inv_m11 = 1.0 / p.m11
        self._inv_m22 = 1.0 / p.m22
        self._md = p.mass_kg * p.centroid_offset_m
        self._m = p.mass_kg
        self._r = p.wheel_radius_m
        self._b = p.half_track_m
        self._d = p.centroid_offset_m
        self._iw_r = p.wheel_inertia_kgm2 / p.wheel_radius_m
        self.t = 0.0
        self._s: tuple[float, ...] = (0.0,) * 7
        self._slip_at: tuple[float, SlipSample] = (math.nan, _NO_SLIP_SAMPLE)
        self.reset()

    def reset(
        self,
        x_p_m: float = 0.0,
        y_p_m: float = 0.0,
        phi_rad: float = 0.0,
        v_mps: float = 0.0,
        w_radps: float = 0.0,
        t_s: float = 0.0,
    ) -> None:
        """Place the robot with its axle midpoint P at (x_p, y_p), heading phi, wheel rates giving (v, w)."""
        d = self._d
        self.t = t_s
        self._s = (
            x_p_m + d * math.cos(phi_rad),
            y_p_m + d * math.sin(phi_rad),
            phi_rad,
            0.0,
            0.0,
            v_mps,
            w_radps,
        )

    # The derivative, written out in floats: this is the inner loop of every simulation.
    def _deriv(
        self, s: tuple[float, ...], sl: SlipSample, tau_r: float, tau_l: float
    ) -> tuple[float, float, float, float, float, float, float]:
        _, _, phi, _, _, v, w = s
        u, thr, thl, u_dot, thr_dot, thl_dot = sl
        r, b, d = self._r, self._b, self._d
        dv = r * (thr + thl) * 0.5
        dw = r * (thr - thl) / (2.0 * b)
        ddv = r * (thr_dot + thl_dot) * 0.5
        ddw = r * (thr_dot - thl_dot) / (2.0 * b)
        c, sn = math.cos(phi), math.sin(phi)
        vb = v - dv
        wb = w - dw  # phi_dot
        x_dot = vb * c - (d * wb + u) * sn
        y_dot = vb * sn + (d * wb + u) * c
        v_dot = (
            ddv
            + ((tau_r + tau_l) / r + self._md * wb * wb - self._iw_r * (thr_dot + thl_dot) + self._m * wb * u)
            * self._inv_m11
        )
        w_dot = (
            ddw
            + (
                b * (tau_r - tau_l) / r
                - self._md * wb * vb
                - self._md * u_dot
                - self._iw_r * b * (thr_dot - thl_dot)
            )
            * self._inv_m22
        )
        return x_dot, y_dot, wb, (v + b * w) / r, (v - b * w) / r, v_dot, w_dot

    def step(self, tau_r_nm: float, tau_l_nm: float, dt_s: float) -> None:
        """Advance by dt with the wheel torques held; non-finite torques are refused (ValueError)."""
        if not (math.isfinite(tau_r_nm) and math.isfinite(tau_l_nm) and math.isfinite(dt_s) and dt_s >= 0.0):
            raise ValueError(
                f"plant step needs finite torques and dt >= 0, got {tau_r_nm}, {tau_l_nm}, {dt_s}"
            )
        if dt_s == 0.0:
            return
        n = max(1, math.ceil(dt_s / self.max_substep_s - 1e-9))
        h = dt_s / n
        s = self._s
        t = self.t
        tr, tl = self.load_torque(t)
        tr += tau_r_nm
        tl += tau_l_nm
        if self._rr_nm > 0.0:  # held over the step, like the drive torque
            v0, w0 = s[5], s[6]
            tr -= self._rr_nm * math.tanh((v0 + self._b * w0) / self._r / 0.05)
            tl -= self._rr_nm * math.tanh((v0 - self._b * w0) / self._r / 0.05)
        slip = self.slip.sample
        deriv = self._deriv
        sl0 = slip(t)
        for _ in range(n):
            slm = slip(t + 0.5 * h)
            sl1 = slip(t + h)
            hh = 0.5 * h
            # Unrolled RK4 over the 7 states, stage by stage, on purpose: the inner loop of every
            # simulation (a loop over stages or tuple comprehensions cost ~2x here).
            x, y, p, a, c, v, w = s
            k1 = deriv(s, sl0, tr, tl)
            k2 = deriv(
                (
                    x + hh * k1[0],
                    y + hh * k1[1],
                    p + hh * k1[2],
                    a + hh * k1[3],
                    c + hh * k1[4],
                    v + hh * k1[5],
                    w + hh * k1[6],
                ),
                slm,
                tr,
                tl,
            )
            k3 = deriv(
                (
                    x + hh * k2[0],
                    y + hh * k2[1],
                    p + hh * k2[2],
                    a + hh * k2[3],
                    c + hh * k2[4],
                    v + hh * k2[5],
                    w + hh * k2[6],
                ),
                slm,
                tr,
                tl,
            )
            k4 = deriv(
                (
                    x + h * k3[0],
                    y + h * k3[1],
                    p + h * k3[2],
                    a + h * k3[3],
                    c + h * k3[4],
                    v + h * k3[5],
                    w + h * k3[6],
                ),
                sl1,
                tr,
                tl,
            )
            h6 = h / 6.0
            s = (
                x + h6 * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0]),
                y + h6 * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1]),
                p + h6 * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2]),
                a + h6 * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3]),
                c + h6 * (k1[4] + 2.0 * (k2[4] + k3[4]) + k4[4]),
                v + h6 * (k1[5] + 2.0 * (k2[5] + k3[5]) + k4[5]),
                w + h6 * (k1[6] + 2.0 * (k2[6] + k3[6]) + k4[6]),
            )
            t += h
            sl0 = sl1
        self._s = s
        self.t = t
        self._slip_at = (t, sl0)

    def zeta_dot(
        self, t_s: float, phi_rad: float, v_mps: float, w_radps: float, tau_r_nm: float, tau_l_nm: float
    ) -> tuple[float, float]:
        """(v_dot, w_dot) of the plant at time t in state (phi, v, w) under drive torques tau held: the
        derivative ``step`` integrates (the load torque and rolling resistance added, the slip at t).
        For analysis (the true lumped disturbance, control/disturbance.py); ``step`` does not call it."""
        tr, tl = self.load_torque(t_s)
        tr += tau_r_nm
        tl += tau_l_nm
        if self._rr_nm > 0.0:
            tr -= self._rr_nm * math.tanh((v_mps + self._b * w_radps) / self._r / 0.05)
            tl -= self._rr_nm * math.tanh((v_mps - self._b * w_radps) / self._r / 0.05)
        d = self._deriv((0.0, 0.0, phi_rad, 0.0, 0.0, v_mps, w_radps), self.slip.sample(t_s), tr, tl)
        return d[5], d[6]

    def load_torque(self, t_s: float) -> tuple[float, float]:
        """The matched disturbance on each wheel at t: a constant plus a sinusoidal ripple (N m)."""
        ripple = math.sin(self._ripple_w * t_s)
        return (
            self.load_torque_nm[0] + self.load_ripple_nm[0] * ripple,
            self.load_torque_nm[1] + self.load_ripple_nm[1] * ripple,
        )

    def state(self) -> PlantState:
        x, y, phi, psr, psl, v, w = self._s
        r, b, d = self._r, self._b, self._d
        t_cached, sl = self._slip_at
        if t_cached != self.t:
            sl = self.slip.sample(self.t)
            self._slip_at = (self.t, sl)
        dv = r * (sl.theta_r_radps + sl.theta_l_radps) * 0.5
        dw = r * (sl.theta_r_radps - sl.theta_l_radps) / (2.0 * b)
        c, sn = math.cos(phi), math.sin(phi)
        return PlantState(
            self.t,
            x,
            y,
            phi,
            psr,
            psl,
            v,
            w,
            (v + b * w) / r,
            (v - b * w) / r,
            x - d * c,
            y - d * sn,
            v - dv,
            sl.u_mps,
            w - dw,
        )

    def kinetic_energy(self) -> float:
        """Kinetic energy of the unslipping robot, 1/2 zeta^T M_bar zeta (J)."""
        v, w = self._s[5], self._s[6]
        p = self.params
        return 0.5 * (p.m11 * v * v + p.m22 * w * w)
