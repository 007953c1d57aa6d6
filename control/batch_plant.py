"""The plant of control/plant.py for many robots at once: every state is a numpy array over the lanes.

Same equations as ``wmr.control.plant.Plant`` (docs/model.md, "The plant"), the same RK4 with substeps of
at most ``max_substep_s``, the torque held over a step (zero-order hold), the same load torque
(constant plus sinusoidal ripple, evaluated at the start of the step) and rolling resistance (a
tanh-smoothed drag held over the step), the same skid/slip inputs p0 = (u, theta_r, theta_l) and
their derivatives at t, t + h/2 and t + h of every substep.

Lanes: any array shape (e.g. (2, C, N): run/twin x controller x draw). Mass, inertia and the load
parameters are arrays broadcastable to it; the wheel radius, half track, centroid offset and wheel
inertia are shared. The slip comes from a callable that writes the (6, ...) sample at t into a
buffer whose trailing shape broadcasts to the lanes, so a slip shared by many lanes is computed once.

Cost (the Monte Carlo's inner loop): every array the step needs is allocated once; the derivative
writes into its k buffer with in-place operations; the terms that depend only on the slip sample
(the slip's shape, e.g. one per draw) are computed once per sample, the torque's once per step; the
RK4 stages carry only (phi, v, w), the only states the derivative reads. The regrouped sums differ
from Plant's in rounding only (~1e-16; tests/control/test_batch.py checks 1e-9).

Not integrated: the wheel angles psi_r, psi_l (nothing here reads them; their rates are algebraic in
zeta: psi_dot = (v +- b w) / r). Non-finite torques are not refused as Plant.step does: a lane that
diverges becomes nan and the caller flags it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from wmr.control.params import PAPER_ROBOT, RobotParams

Array = NDArray[np.float64]
#: Writes the slip sample (u, theta_r, theta_l, u_dot, theta_r_dot, theta_l_dot) at t into out[0..5].
SlipSampler = Callable[[float, Array], None]
ArrayLike = Array | float

_G = 9.80665
_TWO_PI = 2.0 * math.pi
#: An RK4 stage's cos and sin of phi are the start's rotated by delta = h phi_dot, with the Taylor
#: series of cos and sin of delta to delta^4 and delta^5 while |delta| <= this (a yaw rate of 10 rad/s
#: at 1 ms): truncation below delta^6 / 720 = 1.4e-15; beyond it np.cos and np.sin.
TAYLOR_MAX_RAD = 0.01
#: The cos and sin of phi after a step are rotated from the step's start too, and taken exactly (np.cos,
#: np.sin) every this many steps: the rotations' rounding stays ~1e-15.
REANCHOR_STEPS = 16


class _SlipTerms(NamedTuple):
    """What the derivative needs of one slip sample (the slip's shape):
    v_dot = F / M11 + g_v + wb (md / M11 wb + m / M11 u),  w_dot = Mo / M22 + g_w - md / M22 wb vb."""

    u: Array
    dv: Array  # delta_v, delta_w
    dw: Array
    g_v: Array  # delta_v_dot - I_w / r (th_r_dot + th_l_dot) / M11
    g_w: Array  # delta_w_dot - (m d u_dot + I_w b / r (th_r_dot - th_l_dot)) / M22
    um: Array  # m u / M11


class BatchPlant:
    """RK4 integration of many skidding, slipping WMRs (wmr.control.plant.Plant, vectorised over lanes)."""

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
        r, b, d = self._r, self._b, self._d
        iw_r = p.wheel_inertia_kgm2 / r
        m11 = m + 2.0 * p.wheel_inertia_kgm2 / r**2
        m22 = inertia + m * d**2 + 2.0 * p.wheel_inertia_kgm2 * b**2 / r**2
        self.m11, self.m22 = m11, m22
        inv_m11, inv_m22 = 1.0 / m11, 1.0 / m22
        md = m * d
        # Per-lane coefficients of the regrouped derivative (_SlipTerms) and of the torque's terms.
        self._md_m11: Array = md * inv_m11
        self._md_m22: Array = md * inv_m22
        self._m_m11: Array = m * inv_m11
        self._c_gv: Array = 0.5 * r - iw_r * inv_m11  # g_v = (th_r_dot + th_l_dot) c_gv
        self._c_gw: Array = r / (2.0 * b) - iw_r * b * inv_m22  # g_w = (th_r_dot - th_l_dot) c_gw - ...
        self._f_m11: Array = inv_m11 / r  # F / M11 = (tau_r + tau_l) f_m11
        self._mo_m22: Array = b * inv_m22 / r  # Mo / M22 = (tau_r - tau_l) mo_m22
        self._load = (np.asarray(load_torque_nm[0], np.float64), np.asarray(load_torque_nm[1], np.float64))
        self._ripple = (np.asarray(load_ripple_nm[0], np.float64), np.asarray(load_ripple_nm[1], np.float64))
        self._ripple_w: Array = 2.0 * math.pi * np.asarray(load_ripple_hz, np.float64)
        self._has_ripple = bool(np.any(self._ripple[0] != 0.0) or np.any(self._ripple[1] != 0.0))
        self._rr_nm: Array = np.asarray(rolling_resistance, np.float64) * m * _G * r / 2.0
        self._has_rr = bool(np.any(self._rr_nm > 0.0))
        self._slip = slip
        # Three slip buffers (t, t + h/2, t + h), rotated; without a slip profile they stay zero.
        self._sl = [np.zeros((6, *slip_shape)) for _ in range(3)]
        self._sl_t = math.nan
        self.s: Array = np.zeros((5, *shape))  # x_C, y_C, phi, v, w
        self._k = [np.empty((5, *shape)) for _ in range(4)]
        self._stage = np.empty((3, *shape))  # phi, v, w of an RK4 stage
        self._acc = np.empty((5, *shape))
        self._tmp = [np.empty(shape) for _ in range(4)]
        self._fa, self._ma = np.empty(shape), np.empty(shape)
        self._cs = (np.empty(shape), np.empty(shape))  # cos, sin of a stage's phi
        self.t = 0.0
        self.cos_phi: Array = np.ones(shape)
        self.sin_phi: Array = np.zeros(shape)
        self._since = 0  # steps since cos_phi, sin_phi were taken exactly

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
        self._since = 0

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
    def _slip_terms(self, sl: Array) -> _SlipTerms:
        """The derivative's slip terms of one sample (cheap: the slip's own shape)."""
        u, thr, thl, u_dot, thr_dot, thl_dot = sl
        r, b = self._r, self._b
        g_w = (thr_dot - thl_dot) * self._c_gw
        g_w -= self._md_m22 * u_dot
        return _SlipTerms(
            u,
            (thr + thl) * (0.5 * r),
            (thr - thl) * (r / (2.0 * b)),
            (thr_dot + thl_dot) * self._c_gv,
            g_w,
            self._m_m11 * u,
        )

    def _deriv(self, phi_v_w: Array, cs: tuple[Array, Array], sl: _SlipTerms, out: Array) -> None:
        """out = the state's derivative at (phi, v, w) with cos, sin of phi and the slip terms."""
        _, v, w = phi_v_w
        c, sn = cs
        vb, lat, q, q2 = self._tmp
        wb = np.subtract(w, sl.dw, out=out[2])  # phi_dot
        np.subtract(v, sl.dv, out=vb)
        np.multiply(wb, self._d, out=lat)
        lat += sl.u  # lateral velocity of C
        np.multiply(vb, c, out=out[0])
        np.multiply(lat, sn, out=q)
        out[0] -= q
        np.multiply(vb, sn, out=out[1])
        np.multiply(lat, c, out=q)
        out[1] += q
        # v_dot = F / M11 + g_v + wb (md / M11 wb + m u / M11) (Plant._deriv's sum, regrouped).
        np.multiply(wb, self._md_m11, out=q)
        q += sl.um
        q *= wb
        q += self._fa
        np.add(q, sl.g_v, out=out[3])
        # w_dot = Mo / M22 + g_w - md / M22 wb vb.
        np.multiply(wb, self._md_m22, out=q2)
        q2 *= vb
        np.subtract(self._ma, q2, out=out[4])
        out[4] += sl.g_w

    def _rotate(self, cs0: tuple[Array, Array], delta: Array, out: tuple[Array, Array]) -> bool:
        """out = cos, sin of (phi0 + delta) from cs0 = cos, sin of phi0, by the Taylor series of cos
        and sin of delta; False (out not written) when some |delta| > TAYLOR_MAX_RAD."""
        c, s = out
        d2, t = self._tmp[0], self._tmp[1]
        np.abs(delta, out=d2)
        if not d2.max() <= TAYLOR_MAX_RAD:
            return False
        np.multiply(delta, delta, out=d2)
        # cos d = 1 - d2 (1/2 - d2/24), sin d = d (1 - d2 (1/6 - d2/120)).
        np.multiply(d2, -1.0 / 24.0, out=c)
        c += 0.5
        c *= d2
        np.subtract(1.0, c, out=c)
        np.multiply(d2, -1.0 / 120.0, out=s)
        s += 1.0 / 6.0
        s *= d2
        np.subtract(1.0, s, out=s)
        s *= delta
        # c = c0 cos d - s0 sin d, s = s0 cos d + c0 sin d.
        c0, s0 = cs0
        np.multiply(s0, s, out=t)
        np.multiply(c0, s, out=d2)
        np.multiply(s0, c, out=s)
        s += d2
        c *= c0
        c -= t
        return True

    def _stage_state(self, k: Array, h: float, cs0: tuple[Array, Array]) -> Array:
        """(phi, v, w) + h k[2:5], with the cos and sin of its phi into self._cs (rotated from the
        start's cs0 by h phi_dot)."""
        st = self._stage
        np.multiply(k[2:5], h, out=st)  # the increments
        rotated = self._rotate(cs0, st[0], self._cs)
        st += self.s[2:5]
        if not rotated:
            np.cos(st[0], out=self._cs[0])
            np.sin(st[0], out=self._cs[1])
        return st

    def _trig(self, phi: Array) -> tuple[Array, Array]:
        """cos and sin of phi, taken of phi wrapped to [-pi, pi] (np.cos is ~2x faster there)."""
        t = self._tmp[0]
        np.multiply(phi, 1.0 / _TWO_PI, out=t)
        np.rint(t, out=t)
        t *= _TWO_PI
        np.subtract(phi, t, out=t)
        return np.cos(t), np.sin(t)

    def step(self, tau_r_nm: Array, tau_l_nm: Array, dt_s: float) -> None:
        """Advance every lane by dt with its wheel torques held (dt > 0)."""
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"plant step needs dt > 0, got {dt_s!r}")
        n = max(1, math.ceil(dt_s / self.max_substep_s - 1e-9))
        h = dt_s / n
        t = self.t
        r, b = self._r, self._b
        tr = tau_r_nm + self._load[0]
        tl = tau_l_nm + self._load[1]
        if self._has_ripple:
            ripple = np.sin(self._ripple_w * t)
            tr += self._ripple[0] * ripple
            tl += self._ripple[1] * ripple
        if self._has_rr:
            v0, w0 = self.s[3], self.s[4]
            bw = b * w0
            tr -= self._rr_nm * np.tanh((v0 + bw) / r / 0.05)
            tl -= self._rr_nm * np.tanh((v0 - bw) / r / 0.05)
        np.add(tr, tl, out=self._fa)
        self._fa *= self._f_m11
        np.subtract(tr, tl, out=self._ma)
        self._ma *= self._mo_m22
        terms0 = self._slip_terms(self.slip_sample())
        s = self.s
        k1, k2, k3, k4 = self._k
        acc = self._acc
        cs0 = (self.cos_phi, self.sin_phi)
        hh = 0.5 * h
        for _ in range(n):
            slm, sl1 = self._sl[1], self._sl[2]
            self._sample(t + hh, slm)
            self._sample(t + h, sl1)
            terms_m = self._slip_terms(slm)
            terms1 = self._slip_terms(sl1)
            self._deriv(s[2:5], cs0, terms0, k1)
            self._deriv(self._stage_state(k1, hh, cs0), self._cs, terms_m, k2)
            self._deriv(self._stage_state(k2, hh, cs0), self._cs, terms_m, k3)
            self._deriv(self._stage_state(k3, h, cs0), self._cs, terms1, k4)
            # s + h/6 (k1 + 2 (k2 + k3) + k4), as Plant.step.
            np.add(k2, k3, out=acc)
            acc *= 2.0
            acc += k1
            acc += k4
            acc *= h / 6.0
            s += acc
            # The end's cos and sin: rotated by the step's phi increment, exact every REANCHOR steps.
            self._since += 1
            cs1 = (np.empty(self.shape), np.empty(self.shape))
            if self._since >= REANCHOR_STEPS or not self._rotate(cs0, acc[2], cs1):
                cs1, self._since = self._trig(s[2]), 0
            cs0 = cs1
            t += h
            terms0 = terms1
            # The end sample becomes the next substep's (and the next step's) start sample.
            self._sl[0], self._sl[2] = sl1, self._sl[0]
        self._sl_t = t
        self.t = t
        self.cos_phi, self.sin_phi = cs0
