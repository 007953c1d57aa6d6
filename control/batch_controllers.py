"""The controllers for many robots at once: ASMC, ESO-ASMC (linear ESO), slip-asmc and the PI baseline.

Each class is the scalar one of control/asmc.py, control/slip_asmc.py, control/eso.py (``LinearEso``,
the exact discretisation) and control/pi.py with every state an array over the lanes. The fal form
of the ESO (``FalEso``) is not vectorised: the Monte Carlo uses the linear observer, the shipped
default. Non-finite inputs are not refused lane by lane as the scalar ``update`` does (it would cost
a mask per step), and slip-asmc does not keep its last value of a missing (nan) body-motion input:
a lane that goes non-finite stays so, and the caller counts it as diverged.

Angles: the heading error enters only through its cosine and sine, so it is not wrapped; with the
cosine and sine of the measured and the reference heading given (``BatchMeasurement.cos_phi``,
``BatchReference.cos_phi``, ...) they come from the angle-difference identities, without a
trigonometric call per lane. Both differ from the scalar classes' values in rounding only.

The kinematic law (13)-(14) of control/kinematic.py is ``kinematic_law`` here.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray
from wmr.control.asmc import AsmcGains, Switching, model_constants
from wmr.control.batch_plant import Array
from wmr.control.params import PAPER_ROBOT, KinematicGains, RobotParams
from wmr.control.pi import PiGains
from wmr.control.slip_asmc import SlipCompensation

_HALF_PI = 0.5 * math.pi
BoolArray = NDArray[np.bool_]


class BatchReference(NamedTuple):
    """wmr.control.types.Reference with arrays (or floats) broadcastable to the lanes; optionally the
    cosine and sine of phi_rad (computed when None)."""

    x_m: Array
    y_m: Array
    phi_rad: Array
    v_mps: Array
    w_radps: Array
    v_dot: Array
    w_dot: Array
    cos_phi: Array | None = None
    sin_phi: Array | None = None
    speed_scale: Array | float = 1.0


class BatchMeasurement(NamedTuple):
    """wmr.control.types.Measurement with arrays over the lanes; optionally the cosine and sine of
    phi_rad (computed when None)."""

    # The fields of Measurement (as BatchReference's are Reference's), typed as arrays: declarations.

    x_m: Array
    y_m: Array
    phi_rad: Array
    v_mps: Array
    w_radps: Array
    v_slip_mps: Array
    u_skid_mps: Array
    yaw_rate_radps: Array
    cos_phi: Array | None = None
    sin_phi: Array | None = None


class BatchKinematic(NamedTuple):
    """wmr.control.kinematic.KinematicOutput; phi_e is not wrapped (see the module docstring)."""

    v_c: Array
    w_c: Array
    v_c_dot: Array
    w_c_dot: Array
    x_e: Array
    y_e: Array
    phi_e: Array


class BatchController(Protocol):
    """What run_monte_carlo needs; ``standard_law``: the controller's zeta_c is kinematic_law's with
    wmr.control.montecarlo.KINEMATIC, so the caller may compute it once for every lane and pass ``kin``."""

    name: str
    standard_law: bool

    def reset(self, v_mps: Array, w_radps: Array) -> None: ...

    def applied(self, tau_r_nm: Array, tau_l_nm: Array) -> None: ...

    def update(
        self, m: BatchMeasurement, ref: BatchReference, dt_s: float, kin: BatchKinematic | None = None
    ) -> tuple[Array, Array]: ...


def heading_trig(m: BatchMeasurement, ref: BatchReference) -> tuple[Array, Array, Array, Array]:
    """cos, sin of the measured heading phi and of the heading error phi_d - phi."""
    phi = m.phi_rad
    c = np.cos(phi) if m.cos_phi is None else m.cos_phi
    s = np.sin(phi) if m.sin_phi is None else m.sin_phi
    if ref.cos_phi is None or ref.sin_phi is None:
        pe = ref.phi_rad - phi
        return c, s, np.cos(pe), np.sin(pe)
    cr, sr = ref.cos_phi, ref.sin_phi
    return c, s, cr * c + sr * s, sr * c - cr * s


def kinematic_law(gains: KinematicGains, m: BatchMeasurement, ref: BatchReference) -> BatchKinematic:
    """KinematicLaw.compute over the lanes: zeta_c of (13), zeta_c_dot of (14) with q_e_dot of (12)."""
    # Mirrors KinematicLaw.compute line by line on purpose (same operations, same order: the batch
    # reproduces the scalar runs); the scalar hot path stays plain floats, no shared array code.
    k1, k2, k3 = gains.k1, gains.k2, gains.k3
    c, s, cpe, spe = heading_trig(m, ref)
    dx = ref.x_m - m.x_m
    dy = ref.y_m - m.y_m
    xe = c * dx + s * dy
    ye = c * dy - s * dx
    vd, wd = ref.v_mps, ref.w_radps
    w = m.w_radps
    lateral = k2 * ye + k3 * spe
    v_c = vd * cpe + k1 * xe
    w_c = wd + vd * lateral
    xe_dot = vd * cpe - m.v_mps + ye * w
    ye_dot = vd * spe - xe * w
    pe_dot = wd - w
    v_c_dot = ref.v_dot * cpe - vd * spe * pe_dot + k1 * xe_dot
    w_c_dot = ref.w_dot + ref.v_dot * lateral + vd * (k2 * ye_dot + k3 * cpe * pe_dot)
    return BatchKinematic(v_c, w_c, v_c_dot, w_c_dot, xe, ye, ref.phi_rad - m.phi_rad)


def _deadband(x: Array, dead: float) -> Array:
    """x - dead above dead, x + dead below -dead, 0 between (exactly the scalar expressions)."""
    out: Array = np.abs(x)
    out -= dead
    np.maximum(out, 0.0, out=out)
    return np.copysign(out, x, out=out)


class BatchLinearEso:
    """wmr.control.eso.LinearEso over the lanes (current estimator, double pole at e^{-w_o h})."""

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
        predicted = g + d
        predicted *= dt
        predicted += self.z1
        innovation = y - predicted
        self.z1 = predicted + self._l1 * innovation
        self.z2 = d + self._l2 * innovation
        return self.z2


class BatchAsmc:
    """wmr.control.asmc.AsmcController over the lanes; ESO-ASMC when given an observer bandwidth."""

    # The parameters of BatchPlant and AsmcController (shape, robot, gains): a signature, not logic.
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
        self._m11, self._m22, self._md, self._half_r, self._b, self._s2v, self._s2w = model_constants(params)
        self.reset(np.zeros(shape), np.zeros(shape))

    def reset(self, v_mps: Array, w_radps: Array) -> None:
        g, z = self.gains, np.zeros(self.shape)
        self.int_v, self.int_w = z, z.copy()
        self.mu_hat_v, self.mu_hat_w = np.full(self.shape, float(g.mu_v)), np.full(self.shape, float(g.mu_w))
        self.d_hat_v, self.d_hat_w = z.copy(), z.copy()
        self._f_v, self._f_w = z.copy(), z.copy()
        self._cmd = (z.copy(), z.copy())  # the last command (anti-windup compares the applied torque)
        self._applied = (z.copy(), z.copy())
        self._held: BoolArray = np.zeros(self.shape, dtype=np.bool_)
        self._started = False
        if self.observers is not None:
            self.observers[0].reset(v_mps)
            self.observers[1].reset(w_radps)

    def applied(self, tau_r_nm: Array, tau_l_nm: Array) -> None:
        """AsmcController.applied: held where the applied torque is not the command (copied)."""
        cmd_r, cmd_l = self._cmd
        self._held = (tau_r_nm != cmd_r) | (tau_l_nm != cmd_l)
        np.copyto(self._applied[0], tau_r_nm)
        np.copyto(self._applied[1], tau_l_nm)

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

    def _integral(self, prev: Array, e: Array, dt: float) -> Array:
        """int e, frozen where the last torque was held (anti-windup), bounded by integral_limit."""
        g = self.gains
        out: Array = e * dt
        out += prev
        if g.anti_windup:
            out = np.where(self._held, prev, out)
        if g.integral_limit > 0.0:
            np.maximum(out, -g.integral_limit, out=out)
            np.minimum(out, g.integral_limit, out=out)
        return out

    def _gain(self, mu_hat: Array, mu0: float, s: Array, dt: float) -> Array:
        """(27) with the leakage towards mu0, projected onto [mu_min, mu_max]."""
        g = self.gains
        out: Array = np.abs(s)
        out *= g.eta * dt
        out += mu_hat
        if g.leakage_per_s > 0.0:
            leak = mu_hat - mu0
            leak *= g.leakage_per_s * dt
            out -= leak
        np.maximum(out, g.mu_min, out=out)
        np.minimum(out, g.mu_max, out=out)
        return out

    def _switch(self, s: Array) -> Array:
        g = self.gains
        if g.switching is Switching.SIGN:
            return np.sign(s)
        out: Array = s / g.boundary_layer
        if g.switching is Switching.TANH:
            return np.tanh(out, out=out)
        np.maximum(out, -1.0, out=out)
        return np.minimum(out, 1.0, out=out)

    def dynamic(self, v: Array, w: Array, k: BatchKinematic, dt: float) -> tuple[Array, Array]:
        """(24)-(27) and tau_D from zeta_c and its derivative: AsmcController.update after the law."""
        g = self.gains
        e_v = k.v_c - v
        e_w = k.w_c - w
        int_v = self._integral(self.int_v, e_v, dt)
        int_w = self._integral(self.int_w, e_w, dt)
        s_v = g.lambda_v * int_v
        s_v += e_v
        s_w = g.lambda_w * int_w
        s_w += e_w
        mu_v = self._gain(self.mu_hat_v, g.mu_v, s_v, dt)
        mu_w = self._gain(self.mu_hat_w, g.mu_w, s_w, dt)
        md = self._md
        f_v = (md / self._m11) * w * w
        f_w = (-md / self._m22) * v * w
        # a = zeta_c_dot - f + Lambda e + mu sw(s) - D_hat, per channel.
        a_v = k.v_c_dot - f_v
        a_v += g.lambda_v * e_v
        a_v += mu_v * self._switch(s_v)
        a_v -= self.d_hat_v
        a_w = k.w_c_dot - f_w
        a_w += g.lambda_w * e_w
        a_w += mu_w * self._switch(s_w)
        a_w -= self.d_hat_w
        force = (self._half_r * self._m11) * a_v
        moment_b = (self._half_r * self._m22 / self._b) * a_w
        tau_r = force + moment_b
        tau_l = force - moment_b
        self.int_v, self.int_w = int_v, int_w
        self.mu_hat_v, self.mu_hat_w = mu_v, mu_w
        self._f_v, self._f_w = f_v, f_w
        self._cmd = (tau_r, tau_l)
        np.copyto(self._applied[0], tau_r)  # until told otherwise
        np.copyto(self._applied[1], tau_l)
        return tau_r, tau_l


class BatchSlipAsmc(BatchAsmc):
    """wmr.control.slip_asmc.SlipAsmcController over the lanes: the body law on the body's motion, the slip
    fed forward, the ASMC with its ESO (BatchAsmc.dynamic); the goal regulated where the reference
    stops (computed only on steps where some lane parks)."""

    def __init__(
        self,
        shape: tuple[int, ...],
        params: RobotParams = PAPER_ROBOT,
        kinematic: KinematicGains | None = None,
        gains: AsmcGains | None = None,
        observer_bandwidth_radps: float = 100.0,
        compensation: SlipCompensation | None = None,
    ) -> None:
        self.compensation = compensation if compensation is not None else SlipCompensation()
        super().__init__(shape, params, kinematic, gains, observer_bandwidth_radps)
        self.name = "slip-asmc"
        self.standard_law = False

    def reset(self, v_mps: Array, w_radps: Array) -> None:
        super().reset(v_mps, w_radps)
        z, f = np.zeros(self.shape), np.zeros(self.shape, dtype=np.bool_)
        self.slip_v, self.slip_w, self.skid_u = z, z.copy(), z.copy()  # filtered delta_v, delta_w, u
        self._slip_v1, self._slip_w1, self._skid_u1 = z.copy(), z.copy(), z.copy()  # their first poles
        self.int_y = z.copy()
        self.parking = f
        self._stopped_s = z.copy()
        self._offset = z.copy()
        self._offset_valid = f.copy()
        self._parked = f.copy()

    def update(
        self, m: BatchMeasurement, ref: BatchReference, dt_s: float, kin: BatchKinematic | None = None
    ) -> tuple[Array, Array]:
        """SlipAsmcController.update (``kin`` is not used: this controller has its own law)."""
        c = self.compensation
        v, w = m.v_mps, m.w_radps
        # Two-pole low-passes of delta_v, delta_w = w - gyro and u (SlipAsmcController.update).
        a_fast = dt_s / (0.5 * c.slip_filter_s + dt_s)
        a_skid = dt_s / (0.5 * c.skid_filter_s + dt_s)
        self._slip_v1 = self._slip_v1 + a_fast * (m.v_slip_mps - self._slip_v1)
        self.slip_v = self.slip_v + a_fast * (self._slip_v1 - self.slip_v)
        self._slip_w1 = self._slip_w1 + a_fast * ((w - m.yaw_rate_radps) - self._slip_w1)
        self.slip_w = self.slip_w + a_fast * (self._slip_w1 - self.slip_w)
        self._skid_u1 = self._skid_u1 + a_skid * (m.u_skid_mps - self._skid_u1)
        self.skid_u = self.skid_u + a_skid * (self._skid_u1 - self.skid_u)
        k = self._body_law(m, ref, v - self.slip_v, w - self.slip_w, dt_s)
        # Wheel-rate command: the body's command plus the slip the wheels must make up for, the
        # forward slip past its deadband.
        sv = _deadband(self.slip_v, c.slip_deadband_mps)
        k = k._replace(v_c=k.v_c + sv, w_c=k.w_c + self.slip_w)
        self._observe(v, w, dt_s)
        self._started = True
        return self.dynamic(v, w, k, dt_s)

    def _body_law(
        self, m: BatchMeasurement, ref: BatchReference, vb: Array, wb: Array, dt: float
    ) -> BatchKinematic:
        """SlipAsmcController._body_law, the parking branch selected lane by lane (np.where)."""
        c = self.compensation
        kg = self.kinematic
        k1, k2, k3 = kg.k1, kg.k2, kg.k3
        vd, wd = ref.v_mps, ref.w_radps
        cp, sp, cpe0, spe0 = heading_trig(m, ref)  # cpe0, spe0: of phi_d - phi
        dx, dy = ref.x_m - m.x_m, ref.y_m - m.y_m
        xe = cp * dx + sp * dy
        ye = cp * dy - sp * dx
        moving = np.abs(vd) > c.stop_speed_mps
        still = ~(moving | (np.abs(wd) > c.stop_speed_mps)) & (np.asarray(ref.speed_scale) >= 1.0)
        self._stopped_s = np.where(still, self._stopped_s + dt, 0.0)
        parking = still & (self._stopped_s >= c.park_dwell_s)
        self.parking = parking
        # Course correction for the low-passed skid past its deadband: head off by offset =
        # -asin(u / v_d), go v_d sqrt(1 - (u / v_d)^2); none where the reference is stopped.
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = _deadband(self.skid_u, c.skid_deadband_mps) / vd
        lim = c.max_skid_ratio
        ratio = np.where(moving, np.clip(ratio, -lim, lim), 0.0)
        offset = -np.arcsin(ratio)
        along = np.sqrt(1.0 - ratio * ratio)
        vde = vd * along
        # The offset's rate fed forward (none on the first tick after a reset or a stop).
        offset_rate = np.where(self._offset_valid & moving, (offset - self._offset) / dt, 0.0)
        self._offset = np.where(parking, self._offset, offset)
        self._offset_valid = np.where(parking, self._offset_valid, moving)
        wde = wd + offset_rate
        # cos, sin of pe = phi_d + offset - phi: cos(offset) = along, sin(offset) = -ratio.
        cpe = cpe0 * along + spe0 * ratio
        spe = spe0 * along - cpe0 * ratio
        # Leaky, bounded cross-track integral, frozen while stopped or while the torque is held.
        iy = np.clip(
            self.int_y + (ye - c.lateral_leak_per_s * self.int_y) * dt,
            -c.lateral_integral_limit,
            c.lateral_integral_limit,
        )
        self.int_y = np.where(moving & ~self._held, iy, self.int_y)
        lateral = k2 * ye + k3 * spe + c.lateral_ki * self.int_y
        v_c = vde * cpe + k1 * xe
        w_c = wde + vde * lateral
        # q_e_dot from the body's motion; cos, sin of pe - offset are cpe0, spe0.
        xe_dot = vd * cpe0 - vb + ye * wb
        ye_dot = vd * spe0 - self.skid_u - xe * wb
        pe_dot = wde - wb
        vde_dot = ref.v_dot * along
        v_c_dot = vde_dot * cpe - vde * spe * pe_dot + k1 * xe_dot
        w_c_dot = ref.w_dot + vde_dot * lateral + vde * (k2 * ye_dot + k3 * cpe * pe_dot + c.lateral_ki * ye)
        pe = ref.phi_rad + offset - m.phi_rad
        if parking.any():
            v_p, w_p = self._park(xe, ye, spe0, parking)
            v_c = np.where(parking, v_p, v_c)
            w_c = np.where(parking, w_p, w_c)
            v_c_dot = np.where(parking, 0.0, v_c_dot)
            w_c_dot = np.where(parking, 0.0, w_c_dot)
            pe = np.where(parking, ref.phi_rad - m.phi_rad, pe)
        return BatchKinematic(v_c, w_c, v_c_dot, w_c_dot, xe, ye, pe)

    def _park(self, xe: Array, ye: Array, spe: Array, parking: BoolArray) -> tuple[Array, Array]:
        """SlipAsmcController._park on every lane (the caller keeps the parking ones): (v_c, w_c).
        Within the tolerance (hysteresis: out at 4x it) turn to the goal heading (spe = sin of the
        heading error); farther, turn towards the goal or its reverse and drive onto it."""
        c = self.compensation
        kg = self.kinematic
        rho = np.hypot(xe, ye)
        tol = c.park_tolerance_m
        parked = rho <= np.where(self._parked, 4.0 * tol, tol)
        self._parked = np.where(parking, parked, self._parked)
        alpha = np.arctan2(ye, xe)  # bearing of the goal from the heading
        behind = np.abs(alpha) > _HALF_PI  # reverse onto it rather than turn around
        alpha = np.where(
            alpha > _HALF_PI, alpha - math.pi, np.where(alpha < -_HALF_PI, alpha + math.pi, alpha)
        )
        ca = np.cos(alpha)
        speed = np.minimum(c.park_gain * rho, c.park_speed_mps) * ca * ca  # drive once facing it
        v_p = np.where(parked, kg.k1 * xe, np.where(behind, -speed, speed) * ca)
        w_p = np.where(parked, kg.k3 * spe, kg.k3 * alpha)
        return v_p, w_p


class BatchPi:
    """wmr.control.pi.PiController over the lanes (per-wheel PI, conditional integration at the limit)."""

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

    def _wheel(self, integ: Array, err: Array, dt: float) -> tuple[Array, Array]:
        """(torque, new integral) of one wheel: the integral held where the torque is at the limit."""
        g = self.gains
        lim = g.torque_limit_nm
        trial = err * dt
        trial += integ
        tau = g.kp * err
        tau += g.ki * trial
        held = np.abs(tau) > lim
        return np.where(held, np.copysign(lim, tau), tau), np.where(held, integ, trial)

    def update(
        self, m: BatchMeasurement, ref: BatchReference, dt_s: float, kin: BatchKinematic | None = None
    ) -> tuple[Array, Array]:
        """PiController.update; ``kin`` as for BatchAsmc.update."""
        k = kinematic_law(self.kinematic, m, ref) if kin is None else kin
        r, b = self._r, self._b
        err_r = (k.v_c + b * k.w_c) / r - (m.v_mps + b * m.w_radps) / r
        err_l = (k.v_c - b * k.w_c) / r - (m.v_mps - b * m.w_radps) / r
        tau_r, self.int_r = self._wheel(self.int_r, err_r, dt_s)
        tau_l, self.int_l = self._wheel(self.int_l, err_l, dt_s)
        return tau_r, tau_l
