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
#: delta_v, delta_w, their derivatives, u, and the slip's terms of v_dot and w_dot (Plant._slip_terms).
_SlipTerms = tuple[float, float, float, float, float, float, float, float]
#: A NamedTuple built without its generated __new__ (a Python frame): every field given, in order.
_new = tuple.__new__
_cos, _sin = math.cos, math.sin  # one global read a call, not two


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
    """RK4 integration of the skidding, slipping WMR, with substeps no longer than ``max_substep_s``.

    ``wheel_angles=False`` leaves psi_r, psi_l out of the integration (they stay 0): the pure
    simulation's plant, which records only the wheel rates; everything else is unchanged, to the bit.
    """

    def __init__(
        self,
        plant_params: PlantParams = PAPER_PLANT,
        slip: SlipProfile | None = None,
        *,
        max_substep_s: float = 0.001,
        wheel_angles: bool = True,
    ) -> None:
        if not (max_substep_s > 0.0 and math.isfinite(max_substep_s)):
            raise ValueError(f"max_substep_s must be finite and > 0, got {max_substep_s!r}")
        self.plant_params = plant_params
        p = plant_params.robot
        self.params = p
        self.slip: SlipProfile = slip if slip is not None else _NoSlip()
        self._ripple_w = 2.0 * math.pi * plant_params.load_ripple_hz
        self._load = plant_params.load_torque_nm
        # Rolling resistance: a drag torque m g Crr r / 2 per wheel against its rotation, smoothed
        # through zero (tanh over 0.05 rad/s) so the integration stays smooth at standstill.
        self._rr_nm = plant_params.rolling_resistance * p.mass_kg * 9.80665 * p.wheel_radius_m / 2.0
        self._ripple = plant_params.load_ripple_nm
        self._loaded = True
        self._check_loaded()
        self.max_substep_s = max_substep_s
        #: Integrate the wheel angles psi_r, psi_l (False: they stay where reset put them, 0; nothing in
        #: the dynamics reads them, and the pure simulation records only their rates).
        self.wheel_angles = wheel_angles
        self._substeps = (math.nan, 1, 0.0, max_substep_s)  # dt, substeps, their length, for max_substep_s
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
        self._slip_at: tuple[float, SlipProfile | None, _SlipTerms] = (math.nan, None, (0.0,) * 8)
        self.reset()

    @property
    def load_torque_nm(self) -> tuple[float, float]:
        return self._load

    @load_torque_nm.setter
    def load_torque_nm(self, value: tuple[float, float]) -> None:
        self._load = value
        self._check_loaded()

    @property
    def load_ripple_nm(self) -> tuple[float, float]:
        return self._ripple

    @load_ripple_nm.setter
    def load_ripple_nm(self, value: tuple[float, float]) -> None:
        self._ripple = value
        self._check_loaded()

    def _check_loaded(self) -> None:
        """No load and no ripple (positive zeros): load_torque is exactly (0.0, 0.0) at any t, and step
        skips it."""
        self._loaded = not all(
            q == 0.0 and math.copysign(1.0, q) > 0.0 for q in (*self._load, *self._ripple)
        ) or not math.isfinite(self._ripple_w)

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

    def _slip_terms(self, sl: SlipSample) -> _SlipTerms:
        """What the derivative reads of a slip sample: delta, delta_dot, u and the slip's own terms of
        v_dot and w_dot, computed once per sample (the RK4 stages share them) exactly as _deriv does."""
        u, thr, thl, u_dot, thr_dot, thl_dot = sl
        r, b = self._r, self._b
        return (
            r * (thr + thl) * 0.5,
            r * (thr - thl) / (2.0 * b),
            r * (thr_dot + thl_dot) * 0.5,
            r * (thr_dot - thl_dot) / (2.0 * b),
            u,
            self._iw_r * (thr_dot + thl_dot),
            self._md * u_dot,
            self._iw_r * b * (thr_dot - thl_dot),
        )

    def _slip_terms_at(self, t: float) -> _SlipTerms:
        """The slip terms at t, from the cache when the last step ended at t with this profile."""
        t_cached, profile, terms = self._slip_at
        slip = self.slip
        if t_cached != t or profile is not slip:
            terms = self._slip_terms(slip.sample(t))
            self._slip_at = (t, slip, terms)
        return terms

    def step(self, tau_r_nm: float, tau_l_nm: float, dt_s: float) -> None:
        """Advance by dt with the wheel torques held; non-finite torques are refused (ValueError).

        RK4 with _deriv written out four times (the inner loop of every simulation: a call per stage,
        the stage tuples and the slip samples were half its time, bench/sim_speed.py). The arithmetic
        is _deriv's, operation for operation, so the result is the same to the bit
        (tests/control/test_sim_identity.py); the slip terms are computed once per sample, and the
        step's first sample is the last one of the step before."""
        if not (math.isfinite(tau_r_nm) and math.isfinite(tau_l_nm) and math.isfinite(dt_s) and dt_s >= 0.0):
            raise ValueError(
                f"plant step needs finite torques and dt >= 0, got {tau_r_nm}, {tau_l_nm}, {dt_s}"
            )
        if dt_s == 0.0:
            return
        dt_last, n, h, substep = self._substeps  # the substeps of the last dt (the loop's is constant)
        if dt_s != dt_last or substep != self.max_substep_s:
            n = max(1, math.ceil(dt_s / self.max_substep_s - 1e-9))
            h = dt_s / n
            self._substeps = (dt_s, n, h, self.max_substep_s)
        x, y, p, a, c, v, w = self._s
        t = self.t
        if self._loaded:
            tr, tl = self.load_torque(t)
        else:
            tr = tl = 0.0  # what load_torque returns for a robot without load or ripple
        tr += tau_r_nm
        tl += tau_l_nm
        if self._rr_nm > 0.0:  # held over the step, like the drive torque
            tr -= self._rr_nm * math.tanh((v + self._b * w) / self._r / 0.05)
            tl -= self._rr_nm * math.tanh((v - self._b * w) / self._r / 0.05)
        r, b, d = self._r, self._b, self._d
        md, m, inv11, inv22 = self._md, self._m, self._inv_m11, self._inv_m22
        fv = (tr + tl) / r  # the torque's terms of v_dot and w_dot, held over the step
        fw = b * (tr - tl) / r
        cos, sin = math.cos, math.sin
        sample = self.slip.sample
        t_cached, profile, sl0 = self._slip_at  # _slip_terms_at, inline: the last step ended at t
        if t_cached != t or profile is not self.slip:
            sl0 = self._slip_terms_at(t)
        hh = 0.5 * h
        h6 = h / 6.0
        angles = self.wheel_angles
        iw_r, b2 = self._iw_r, 2.0 * b
        for _ in range(n):
            # stage 1: at the state, the slip at t
            dv, dw, ddv, ddw, u, cv, cu, cw = sl0
            cs, sn = cos(p), sin(p)
            vb = v - dv
            wb = w - dw
            lat = d * wb + u
            k1x = vb * cs - lat * sn
            k1y = vb * sn + lat * cs
            k1p = wb
            k1v = ddv + (fv + md * wb * wb - cv + m * wb * u) * inv11
            k1w = ddw + (fw - md * wb * vb - cu - cw) * inv22
            # stage 2: half a step along k1, the slip at t + h/2 (its terms as _slip_terms computes them,
            # written out here and at t + h: a call and a tuple less per sample)
            u, thr, thl, u_dot, thr_dot, thl_dot = sample(t + hh)
            dv, dw = r * (thr + thl) * 0.5, r * (thr - thl) / b2
            ddv, ddw = r * (thr_dot + thl_dot) * 0.5, r * (thr_dot - thl_dot) / b2
            cv, cu, cw = iw_r * (thr_dot + thl_dot), md * u_dot, iw_r * b * (thr_dot - thl_dot)
            p2, v2, w2 = p + hh * k1p, v + hh * k1v, w + hh * k1w
            cs, sn = cos(p2), sin(p2)
            vb = v2 - dv
            wb = w2 - dw
            lat = d * wb + u
            k2x = vb * cs - lat * sn
            k2y = vb * sn + lat * cs
            k2p = wb
            k2v = ddv + (fv + md * wb * wb - cv + m * wb * u) * inv11
            k2w = ddw + (fw - md * wb * vb - cu - cw) * inv22
            # stage 3: half a step along k2, the same slip
            p3, v3, w3 = p + hh * k2p, v + hh * k2v, w + hh * k2w
            cs, sn = cos(p3), sin(p3)
            vb = v3 - dv
            wb = w3 - dw
            lat = d * wb + u
            k3x = vb * cs - lat * sn
            k3y = vb * sn + lat * cs
            k3p = wb
            k3v = ddv + (fv + md * wb * wb - cv + m * wb * u) * inv11
            k3w = ddw + (fw - md * wb * vb - cu - cw) * inv22
            # stage 4: a whole step along k3, the slip at t + h
            u, thr, thl, u_dot, thr_dot, thl_dot = sample(t + h)
            dv, dw = r * (thr + thl) * 0.5, r * (thr - thl) / b2
            ddv, ddw = r * (thr_dot + thl_dot) * 0.5, r * (thr_dot - thl_dot) / b2
            cv, cu, cw = iw_r * (thr_dot + thl_dot), md * u_dot, iw_r * b * (thr_dot - thl_dot)
            p4, v4, w4 = p + h * k3p, v + h * k3v, w + h * k3w
            cs, sn = cos(p4), sin(p4)
            vb = v4 - dv
            wb = w4 - dw
            lat = d * wb + u
            k4x = vb * cs - lat * sn
            k4y = vb * sn + lat * cs
            k4p = wb
            k4v = ddv + (fv + md * wb * wb - cv + m * wb * u) * inv11
            k4w = ddw + (fw - md * wb * vb - cu - cw) * inv22
            if angles:  # psi_dot = (v +- b w) / r at each stage's state: nothing else depends on psi
                a = a + h6 * (
                    (v + b * w) / r + 2.0 * ((v2 + b * w2) / r + (v3 + b * w3) / r) + (v4 + b * w4) / r
                )
                c = c + h6 * (
                    (v - b * w) / r + 2.0 * ((v2 - b * w2) / r + (v3 - b * w3) / r) + (v4 - b * w4) / r
                )
            x = x + h6 * (k1x + 2.0 * (k2x + k3x) + k4x)
            y = y + h6 * (k1y + 2.0 * (k2y + k3y) + k4y)
            p = p + h6 * (k1p + 2.0 * (k2p + k3p) + k4p)
            v = v + h6 * (k1v + 2.0 * (k2v + k3v) + k4v)
            w = w + h6 * (k1w + 2.0 * (k2w + k3w) + k4w)
            t += h
            sl0 = (dv, dw, ddv, ddw, u, cv, cu, cw)
        self._s = (x, y, p, a, c, v, w)
        self.t = t
        self._slip_at = (t, self.slip, sl0)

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
            self._load[0] + self._ripple[0] * ripple,
            self._load[1] + self._ripple[1] * ripple,
        )

    def state(self) -> PlantState:
        return _new(PlantState, self.state_values())

    def state_values(self) -> tuple[float, ...]:
        """``state()`` as a plain tuple, in PlantState's field order: for the pure simulation's loop,
        where building and unpacking the NamedTuple cost more than the numbers in it."""
        x, y, phi, psr, psl, v, w = self._s
        r, b, d = self._r, self._b, self._d
        t = self.t
        t_cached, profile, terms = self._slip_at  # _slip_terms_at, inline: once per tick
        if t_cached != t or profile is not self.slip:
            terms = self._slip_terms_at(t)
        dv, dw, _, _, u, _, _, _ = terms
        c, sn = _cos(phi), _sin(phi)
        return (
            t,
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
            u,
            w - dw,
        )

    def kinetic_energy(self) -> float:
        """Kinetic energy of the unslipping robot, 1/2 zeta^T M_bar zeta (J)."""
        v, w = self._s[5], self._s[6]
        p = self.params
        return 0.5 * (p.m11 * v * v + p.m22 * w * w)
