"""The paper's controllers for many robots at once: ASMC, ESO-ASMC (linear ESO) and the PI baseline.

Each class is the scalar one of control/asmc.py, control/eso.py (``LinearEso``, the exact
discretisation) and control/pi.py with every state an array over the lanes, and one numpy expression
per state update per step. The fal form of the ESO (``FalEso``) is not vectorised: the Monte Carlo
uses the linear observer, the shipped default. Non-finite inputs are not refused lane by lane as the
scalar ``update`` does (it would cost a mask per step): a lane that goes non-finite stays so, and the
caller counts it as diverged.

The kinematic law (13)-(14) of control/kinematic.py is ``kinematic_law`` here.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Protocol

import numpy as np

from control.asmc import AsmcGains, Switching
from control.batch_plant import Array
from control.params import PAPER_ROBOT, KinematicGains, RobotParams
from control.pi import PiGains

_PI = math.pi
_TWO_PI = 2.0 * math.pi


class BatchReference(NamedTuple):
    """control.types.Reference with arrays (or floats) broadcastable to the lanes."""

    x_m: Array
    y_m: Array
    phi_rad: Array
    v_mps: Array
    w_radps: Array
    v_dot: Array
    w_dot: Array


class BatchMeasurement(NamedTuple):
    """control.types.Measurement with arrays over the lanes."""

    x_m: Array
    y_m: Array
    phi_rad: Array
    v_mps: Array
    w_radps: Array
    v_slip_mps: Array
    u_skid_mps: Array
    yaw_rate_radps: Array


class BatchKinematic(NamedTuple):
    v_c: Array
    w_c: Array
    v_c_dot: Array
    w_c_dot: Array
    x_e: Array
    y_e: Array
    phi_e: Array


class BatchController(Protocol):
    """What run_monte_carlo needs; ``standard_law``: the controller's zeta_c is kinematic_law's with
    control.montecarlo.KINEMATIC, so the caller may compute it once for every lane and pass ``kin``."""

    name: str
    standard_law: bool

    def reset(self, v_mps: Array, w_radps: Array) -> None: ...

    def applied(self, tau_r_nm: Array, tau_l_nm: Array) -> None: ...

    def update(
        self, m: BatchMeasurement, ref: BatchReference, dt_s: float, kin: BatchKinematic | None = None
    ) -> tuple[Array, Array]: ...


def wrap_angles(a: Array) -> Array:
    """control.kinematic.wrap_angle over an array: [-pi, pi)."""
    w = np.remainder(a + _PI, _TWO_PI) - _PI
    out: Array = np.where(w >= _PI, -_PI, w)
    return out


def kinematic_law(
    gains: KinematicGains,
    m: BatchMeasurement,
    ref: BatchReference,
    cos_sin: tuple[Array, Array] | None = None,
) -> BatchKinematic:
    """KinematicLaw.compute over the lanes: zeta_c of (13), zeta_c_dot of (14) with q_e_dot of (12)."""
    k1, k2, k3 = gains.k1, gains.k2, gains.k3
    phi = m.phi_rad
    c, s = (np.cos(phi), np.sin(phi)) if cos_sin is None else cos_sin
    dx = ref.x_m - m.x_m
    dy = ref.y_m - m.y_m
    xe = c * dx + s * dy
    ye = c * dy - s * dx
    pe = wrap_angles(ref.phi_rad - phi)
    vd, wd = ref.v_mps, ref.w_radps
    cpe, spe = np.cos(pe), np.sin(pe)
    w = m.w_radps
    lateral = k2 * ye + k3 * spe
    v_c = vd * cpe + k1 * xe
    w_c = wd + vd * lateral
    xe_dot = vd * cpe - m.v_mps + ye * w
    ye_dot = vd * spe - xe * w
    pe_dot = wd - w
    v_c_dot = ref.v_dot * cpe - vd * spe * pe_dot + k1 * xe_dot
    w_c_dot = ref.w_dot + ref.v_dot * lateral + vd * (k2 * ye_dot + k3 * cpe * pe_dot)
    return BatchKinematic(v_c, w_c, v_c_dot, w_c_dot, xe, ye, pe)


class BatchLinearEso:
    """control.eso.LinearEso over the lanes (current estimator, double pole at e^{-w_o h})."""

    def __init__(self, bandwidth_radps: float, shape: tuple[int, ...]) -> None:
        if not (math.isfinite(bandwidth_radps) and bandwidth_radps > 0.0):
            raise ValueError(f"bandwidth_radps must be finite and > 0, got {bandwidth_radps!r}")
        self.bandwidth_radps = bandwidth_radps
        self.z1: Array = np.zeros(shape)
        self.z2: Array = np.zeros(shape)
        self._dt = -1.0
        self._l1 = 0.0
        self._l2 = 0.0

    def reset(self, zeta: Array) -> None:
        self.z1 = np.array(np.broadcast_to(zeta, self.z1.shape), dtype=np.float64)
        self.z2 = np.zeros_like(self.z1)

    def update(self, y: Array, g: Array, dt: float) -> Array:
        if dt != self._dt:
            p = math.exp(-self.bandwidth_radps * dt)
            self._l1 = 1.0 - p * p
            self._l2 = (1.0 - p) ** 2 / dt
            self._dt = dt
        d = self.z2
        predicted = self.z1 + dt * (g + d)
        innovation = y - predicted
        self.z1 = predicted + self._l1 * innovation
        self.z2 = d + self._l2 * innovation
        return self.z2


class BatchAsmc:
    """control.asmc.AsmcController over the lanes; ESO-ASMC when given an observer bandwidth."""

    def __init__(
        self,
        shape: tuple[int, ...],
        params: RobotParams = PAPER_ROBOT,
        kinematic: KinematicGains | None = None,
        gains: AsmcGains | None = None,
        observer_bandwidth_radps: float | None = None,
    ) -> None:
        self.shape = shape
        self.kinematic = kinematic if kinematic is not None else KinematicGains()
        self.gains = gains if gains is not None else AsmcGains()
        bw = observer_bandwidth_radps
        self.observers = None if bw is None else (BatchLinearEso(bw, shape), BatchLinearEso(bw, shape))
        self.name = "asmc" if bw is None else "eso-asmc"
        self.standard_law = True
        p = params
        self._m11, self._m22 = p.m11, p.m22
        self._md = p.mass_kg * p.centroid_offset_m
        self._half_r = 0.5 * p.wheel_radius_m
        self._b = p.half_track_m
        self._s2v = 1.0 / (p.wheel_radius_m * p.m11)
        self._s2w = p.half_track_m / (p.wheel_radius_m * p.m22)
        self.reset(np.zeros(shape), np.zeros(shape))

    def reset(self, v_mps: Array, w_radps: Array) -> None:
        g, z = self.gains, np.zeros(self.shape)
        self.int_v, self.int_w = z, z.copy()
        self.mu_hat_v, self.mu_hat_w = np.full(self.shape, float(g.mu_v)), np.full(self.shape, float(g.mu_w))
        self.d_hat_v, self.d_hat_w = z.copy(), z.copy()
        self._f_v, self._f_w = z.copy(), z.copy()
        self._applied = (z.copy(), z.copy())
        self._started = False
        if self.observers is not None:
            self.observers[0].reset(v_mps)
            self.observers[1].reset(w_radps)

    def applied(self, tau_r_nm: Array, tau_l_nm: Array) -> None:
        self._applied = (tau_r_nm, tau_l_nm)

    def _observe(self, v: Array, w: Array, dt: float) -> None:
        obs = self.observers
        if obs is None:
            return
        if self._started:
            tr, tl = self._applied
            self.d_hat_v = obs[0].update(v, self._f_v + (tr + tl) * self._s2v, dt)
            self.d_hat_w = obs[1].update(w, self._f_w + (tr - tl) * self._s2w, dt)
        else:
            obs[0].reset(v)
            obs[1].reset(w)

    def update(
        self, m: BatchMeasurement, ref: BatchReference, dt_s: float, kin: BatchKinematic | None = None
    ) -> tuple[Array, Array]:
        """AsmcController.update; ``kin``: kinematic_law(self.kinematic, m, ref) when already computed."""
        self._observe(m.v_mps, m.w_radps, dt_s)
        self._started = True
        k = kinematic_law(self.kinematic, m, ref) if kin is None else kin
        return self.dynamic(m.v_mps, m.w_radps, k, dt_s)

    def dynamic(self, v: Array, w: Array, k: BatchKinematic, dt: float) -> tuple[Array, Array]:
        """(24)-(27) and tau_D from zeta_c and its derivative: AsmcController.update after the law."""
        g = self.gains
        e_v = k.v_c - v
        e_w = k.w_c - w
        int_v = self.int_v + e_v * dt
        int_w = self.int_w + e_w * dt
        lim = g.integral_limit
        if lim > 0.0:
            int_v = np.clip(int_v, -lim, lim)
            int_w = np.clip(int_w, -lim, lim)
        s_v = e_v + g.lambda_v * int_v
        s_w = e_w + g.lambda_w * int_w
        mu_v = np.clip(self.mu_hat_v + g.eta * np.abs(s_v) * dt, g.mu_min, g.mu_max)
        mu_w = np.clip(self.mu_hat_w + g.eta * np.abs(s_w) * dt, g.mu_min, g.mu_max)
        if g.switching is Switching.SIGN:
            sw_v, sw_w = np.sign(s_v), np.sign(s_w)
        elif g.switching is Switching.TANH:
            sw_v, sw_w = np.tanh(s_v / g.boundary_layer), np.tanh(s_w / g.boundary_layer)
        else:
            sw_v = np.clip(s_v / g.boundary_layer, -1.0, 1.0)
            sw_w = np.clip(s_w / g.boundary_layer, -1.0, 1.0)
        md = self._md
        f_v = md * w * w / self._m11
        f_w = -md * v * w / self._m22
        a_v = k.v_c_dot - f_v + g.lambda_v * e_v + mu_v * sw_v - self.d_hat_v
        a_w = k.w_c_dot - f_w + g.lambda_w * e_w + mu_w * sw_w - self.d_hat_w
        force = self._m11 * a_v
        moment_b = self._m22 * a_w / self._b
        tau_r = self._half_r * (force + moment_b)
        tau_l = self._half_r * (force - moment_b)
        self.int_v, self.int_w = int_v, int_w
        self.mu_hat_v, self.mu_hat_w = mu_v, mu_w
        self._f_v, self._f_w = f_v, f_w
        self._applied = (tau_r, tau_l)
        return tau_r, tau_l


class BatchPi:
    """control.pi.PiController over the lanes (per-wheel PI, conditional integration at the limit)."""

    name = "pi"
    standard_law = True

    def __init__(
        self,
        shape: tuple[int, ...],
        params: RobotParams = PAPER_ROBOT,
        kinematic: KinematicGains | None = None,
        gains: PiGains | None = None,
    ) -> None:
        self.shape = shape
        self.kinematic = kinematic if kinematic is not None else KinematicGains()
        self.gains = gains if gains is not None else PiGains.from_bandwidth(params)
        self._r = params.wheel_radius_m
        self._b = params.half_track_m
        self.reset(np.zeros(shape), np.zeros(shape))

    def reset(self, v_mps: Array, w_radps: Array) -> None:
        self.int_r: Array = np.zeros(self.shape)
        self.int_l: Array = np.zeros(self.shape)

    def applied(self, tau_r_nm: Array, tau_l_nm: Array) -> None:
        """Nothing to do, as PiController.applied."""

    def update(
        self, m: BatchMeasurement, ref: BatchReference, dt_s: float, kin: BatchKinematic | None = None
    ) -> tuple[Array, Array]:
        """PiController.update; ``kin`` as for BatchAsmc.update."""
        k = kinematic_law(self.kinematic, m, ref) if kin is None else kin
        r, b = self._r, self._b
        g = self.gains
        lim = g.torque_limit_nm
        err_r = (k.v_c + b * k.w_c) / r - (m.v_mps + b * m.w_radps) / r
        err_l = (k.v_c - b * k.w_c) / r - (m.v_mps - b * m.w_radps) / r
        out: list[Array] = []
        for side, err in (("r", err_r), ("l", err_l)):
            integ: Array = self.int_r if side == "r" else self.int_l
            trial = integ + err * dt_s
            tau = g.kp * err + g.ki * trial
            held = np.abs(tau) > lim
            tau = np.where(held, np.copysign(lim, tau), tau)
            new_int: Array = np.where(held, integ, trial)
            if side == "r":
                self.int_r = new_int
            else:
                self.int_l = new_int
            out.append(tau)
        return out[0], out[1]
