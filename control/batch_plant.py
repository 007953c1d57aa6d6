"""The plant of control/plant.py for many robots at once: every state is a numpy array over the lanes.

Same equations as ``control.plant.Plant`` (docs/model.md, "The plant"), the same RK4 with substeps of
at most ``max_substep_s``, the torque held over a step (zero-order hold), the same load torque
(constant plus sinusoidal ripple, evaluated at the start of the step) and rolling resistance (a
tanh-smoothed drag held over the step), the same skid/slip inputs p0 = (u, theta_r, theta_l) and
their derivatives at t, t + h/2 and t + h of every substep. One numpy expression per state update
per step, across the lanes: a Monte Carlo of N robots costs one scalar step's Python overhead.

Lanes: any array shape (e.g. (2, C, N): run/twin x controller x draw). Mass, inertia and the load
parameters are arrays broadcastable to it; the wheel radius, half track, centroid offset and wheel
inertia are shared. The slip comes from a callable that writes the (6, ...) sample at t into a
buffer whose trailing shape broadcasts to the lanes, so a slip shared by many lanes is computed once.

Not integrated: the wheel angles psi_r, psi_l (nothing here reads them; their rates are algebraic in
zeta: psi_dot = (v +- b w) / r). Non-finite torques are not refused as Plant.step does: a lane that
diverges becomes nan and the caller flags it.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from control.params import PAPER_ROBOT, RobotParams

Array = NDArray[np.float64]
#: Writes the slip sample (u, theta_r, theta_l, u_dot, theta_r_dot, theta_l_dot) at t into out[0..5].
SlipSampler = Callable[[float, Array], None]
ArrayLike = Array | float

_G = 9.80665


class BatchPlant:
    """RK4 integration of many skidding, slipping WMRs (control.plant.Plant, vectorised over lanes)."""

    def __init__(
        self,
        shape: tuple[int, ...],
        params: RobotParams = PAPER_ROBOT,
        *,
        mass_kg: ArrayLike | None = None,
        inertia_kgm2: ArrayLike | None = None,
        slip: SlipSampler | None = None,
        slip_shape: tuple[int, ...] = (1,),
        load_torque_nm: tuple[ArrayLike, ArrayLike] = (0.0, 0.0),
        load_ripple_nm: tuple[ArrayLike, ArrayLike] = (0.0, 0.0),
        load_ripple_hz: ArrayLike = 0.0,
        rolling_resistance: ArrayLike = 0.0,
        max_substep_s: float = 0.001,
    ) -> None:
        if not (max_substep_s > 0.0 and math.isfinite(max_substep_s)):
            raise ValueError(f"max_substep_s must be finite and > 0, got {max_substep_s!r}")
        self.shape = shape
        self.max_substep_s = max_substep_s
        p = params
        m = np.asarray(p.mass_kg if mass_kg is None else mass_kg, dtype=np.float64)
        inertia = np.asarray(p.inertia_kgm2 if inertia_kgm2 is None else inertia_kgm2, dtype=np.float64)
        self._r, self._b, self._d = p.wheel_radius_m, p.half_track_m, p.centroid_offset_m
        self._iw_r = p.wheel_inertia_kgm2 / p.wheel_radius_m
        r, b, d = self._r, self._b, self._d
        m11 = m + 2.0 * p.wheel_inertia_kgm2 / r**2
        m22 = inertia + m * d**2 + 2.0 * p.wheel_inertia_kgm2 * b**2 / r**2
        self._inv_m11: Array = 1.0 / m11
        self._inv_m22: Array = 1.0 / m22
        self._m: Array = m
        self._md: Array = m * d
        self.m11, self.m22 = m11, m22
        self._load = (np.asarray(load_torque_nm[0], np.float64), np.asarray(load_torque_nm[1], np.float64))
        self._ripple = (np.asarray(load_ripple_nm[0], np.float64), np.asarray(load_ripple_nm[1], np.float64))
        self._ripple_w: Array = 2.0 * math.pi * np.asarray(load_ripple_hz, np.float64)
        self._rr_nm: Array = np.asarray(rolling_resistance, np.float64) * m * _G * r / 2.0
        self._has_rr = bool(np.any(self._rr_nm > 0.0))
        self._slip = slip
        # Three slip buffers (t, t + h/2, t + h), rotated; without a slip profile they stay zero.
        self._sl = [np.zeros((6, *slip_shape)) for _ in range(3)]
        self._sl_t = math.nan
        self.s: Array = np.zeros((5, *shape))  # x_C, y_C, phi, v, w
        self._k = [np.empty((5, *shape)) for _ in range(4)]
        self._tmp = np.empty((5, *shape))
        self.t = 0.0
        self.cos_phi: Array = np.ones(shape)
        self.sin_phi: Array = np.zeros(shape)

    def reset(
        self, x_p_m: ArrayLike, y_p_m: ArrayLike, phi_rad: ArrayLike, v_mps: ArrayLike, w_radps: ArrayLike
    ) -> None:
        """Place every robot with P at (x_p, y_p), heading phi, wheel rates giving (v, w); t = 0."""
        phi = np.broadcast_to(np.asarray(phi_rad, np.float64), self.shape)
        self.t = 0.0
        self._sl_t = math.nan
        c, s = np.cos(phi), np.sin(phi)
        self.s[0] = x_p_m + self._d * c
        self.s[1] = y_p_m + self._d * s
        self.s[2] = phi
        self.s[3] = v_mps
        self.s[4] = w_radps
        self.cos_phi, self.sin_phi = c, s

    # -- the state as the sensors and metrics see it -------------------------------------------
    @property
    def x_p(self) -> Array:
        out: Array = self.s[0] - self._d * self.cos_phi
        return out

    @property
    def y_p(self) -> Array:
        out: Array = self.s[1] - self._d * self.sin_phi
        return out

    @property
    def phi(self) -> Array:
        out: Array = self.s[2]
        return out

    @property
    def v(self) -> Array:
        out: Array = self.s[3]
        return out

    @property
    def w(self) -> Array:
        out: Array = self.s[4]
        return out

    def slip_sample(self) -> Array:
        """The (6, ...) slip sample at the current t (the buffer: read it before the next step)."""
        if self._sl_t != self.t:
            self._sample(self.t, self._sl[0])
        return self._sl[0]

    def _sample(self, t: float, out: Array) -> None:
        if self._slip is not None:
            self._slip(t, out)
        if out is self._sl[0]:
            self._sl_t = t

    # -- dynamics --------------------------------------------------------------------------------
    def _slip_terms(self, sl: Array) -> tuple[Array, Array, Array, Array, Array, Array, Array]:
        """Per slip sample (cheap: the slip's own shape): u, delta_v, delta_w, their rates, wheel terms."""
        u, thr, thl, u_dot, thr_dot, thl_dot = sl
        r, b = self._r, self._b
        dv = r * (thr + thl) * 0.5
        dw = r * (thr - thl) / (2.0 * b)
        ddv = r * (thr_dot + thl_dot) * 0.5
        ddw = r * (thr_dot - thl_dot) / (2.0 * b)
        a_v = self._iw_r * (thr_dot + thl_dot)
        a_w = self._md * u_dot + self._iw_r * b * (thr_dot - thl_dot)
        return u, dv, dw, ddv, ddw, a_v, a_w

    def _deriv(
        self,
        s: Array,
        terms: tuple[Array, Array, Array, Array, Array, Array, Array],
        force: Array,
        moment: Array,
        out: Array,
        trig: tuple[Array, Array] | None = None,
    ) -> None:
        u, dv, dw, ddv, ddw, a_v, a_w = terms
        phi, v, w = s[2], s[3], s[4]
        c, sn = (np.cos(phi), np.sin(phi)) if trig is None else trig
        vb = v - dv
        wb = w - dw  # phi_dot
        lat = self._d * wb + u
        np.subtract(vb * c, lat * sn, out=out[0])
        np.add(vb * sn, lat * c, out=out[1])
        out[2] = wb
        # Same grouping as Plant._deriv: (F + md wb^2 - I_w/r (th_dot sum) + m wb u) / M11.
        out[3] = ddv + (force + self._md * wb * wb - a_v + self._m * wb * u) * self._inv_m11
        out[4] = ddw + (moment - self._md * wb * vb - a_w) * self._inv_m22

    def step(self, tau_r_nm: Array, tau_l_nm: Array, dt_s: float) -> None:
        """Advance every lane by dt with its wheel torques held (dt > 0)."""
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"plant step needs dt > 0, got {dt_s!r}")
        n = max(1, math.ceil(dt_s / self.max_substep_s - 1e-9))
        h = dt_s / n
        t = self.t
        r, b = self._r, self._b
        ripple = np.sin(self._ripple_w * t)
        tr = self._load[0] + self._ripple[0] * ripple + tau_r_nm
        tl = self._load[1] + self._ripple[1] * ripple + tau_l_nm
        if self._has_rr:
            v0, w0 = self.s[3], self.s[4]
            tr = tr - self._rr_nm * np.tanh((v0 + b * w0) / r / 0.05)
            tl = tl - self._rr_nm * np.tanh((v0 - b * w0) / r / 0.05)
        force = (tr + tl) / r
        moment = b * (tr - tl) / r
        sl0 = self.slip_sample()
        terms0 = self._slip_terms(sl0)
        s = self.s
        k1, k2, k3, k4 = self._k
        tmp = self._tmp
        trig: tuple[Array, Array] | None = (self.cos_phi, self.sin_phi)
        for _ in range(n):
            slm, sl1 = self._sl[1], self._sl[2]
            self._sample(t + 0.5 * h, slm)
            self._sample(t + h, sl1)
            terms_m = self._slip_terms(slm)
            hh = 0.5 * h
            self._deriv(s, terms0, force, moment, k1, trig)
            np.multiply(k1, hh, out=tmp)
            tmp += s
            self._deriv(tmp, terms_m, force, moment, k2)
            np.multiply(k2, hh, out=tmp)
            tmp += s
            self._deriv(tmp, terms_m, force, moment, k3)
            np.multiply(k3, h, out=tmp)
            tmp += s
            terms1 = self._slip_terms(sl1)
            self._deriv(tmp, terms1, force, moment, k4)
            # s + h/6 (k1 + 2 (k2 + k3) + k4), as Plant.step.
            np.add(k2, k3, out=tmp)
            tmp *= 2.0
            tmp += k1
            tmp += k4
            tmp *= h / 6.0
            s += tmp
            t += h
            terms0 = terms1
            trig = None
            # The end sample becomes the next substep's (and the next step's) start sample.
            self._sl[0], self._sl[2] = sl1, self._sl[0]
        self._sl_t = t
        self.t = t
        self.cos_phi = np.cos(s[2])
        self.sin_phi = np.sin(s[2])
