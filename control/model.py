"""The paper's WMR model: M(q), V, T(q), A(q), J(q), N(q), the reduced S1, S2, U2 and the lumped D.

Coordinates q = [x, y, phi, psi_r, psi_l]: (x, y) is the centroid C, a distance d ahead of the
axle midpoint P along the heading. The paper omits M and V; with the kinetic energy
T = 1/2 m (x_dot^2 + y_dot^2) + 1/2 I phi_dot^2 + 1/2 I_w (psi_r_dot^2 + psi_l_dot^2), I about C,
M = diag(m, m, I, I_w, I_w) and V = 0 in these coordinates (docs/model.md has the derivation).

The numpy functions here are for analysis and tests (batch work). The plant and the controllers
use the closed forms at the bottom (plain floats), which the tests check against the matrices.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from wmr.control.params import RobotParams
from wmr.control.types import SlipSample

Matrix = NDArray[np.float64]


def inertia_matrix(p: RobotParams) -> Matrix:
    """M(q) = diag(m, m, I, I_w, I_w) (constant in these coordinates)."""
    return np.diag([p.mass_kg, p.mass_kg, p.inertia_kgm2, p.wheel_inertia_kgm2, p.wheel_inertia_kgm2])


def coriolis_matrix(p: RobotParams) -> Matrix:
    """V(q, q_dot) = 0: M is constant, so there are no Christoffel terms."""
    return np.zeros((5, 5))


def input_matrix() -> Matrix:
    """T(q): the wheel torques act on psi_r and psi_l."""
    t = np.zeros((5, 2))
    t[3, 0] = 1.0
    t[4, 1] = 1.0
    return t


def constraint_matrix(p: RobotParams, phi: float) -> Matrix:
    """A(q) of (3): no lateral motion of P, rolling without slip of both wheels."""
    s, c = math.sin(phi), math.cos(phi)
    d, b, r = p.centroid_offset_m, p.half_track_m, p.wheel_radius_m
    return np.array([[-s, c, -d, 0.0, 0.0], [c, s, b, -r, 0.0], [c, s, -b, 0.0, -r]])


def null_space_matrix(p: RobotParams, phi: float) -> Matrix:
    """J(q), with A(q) J(q) = 0: q_dot = J(q) zeta for zeta = (v, w) when nothing slips."""
    s, c = math.sin(phi), math.cos(phi)
    d, b, r = p.centroid_offset_m, p.half_track_m, p.wheel_radius_m
    return np.array([[c, -d * s], [s, d * c], [0.0, 1.0], [1.0 / r, b / r], [1.0 / r, -b / r]])


def null_space_matrix_dot(p: RobotParams, phi: float, phi_dot: float) -> Matrix:
    """dJ/dt = dJ/dphi * phi_dot."""
    s, c = math.sin(phi), math.cos(phi)
    d = p.centroid_offset_m
    jd = np.zeros((5, 2))
    jd[0] = [-s * phi_dot, -d * c * phi_dot]
    jd[1] = [c * phi_dot, -d * s * phi_dot]
    return jd


def slip_matrix(phi: float) -> Matrix:
    """N(q) of (6): how p0 = (u, theta_r, theta_l) enters q_dot."""
    s, c = math.sin(phi), math.cos(phi)
    n = np.zeros((5, 3))
    n[0, 0] = -s
    n[1, 0] = c
    n[3, 1] = 1.0
    n[4, 2] = 1.0
    return n


def slip_matrix_dot(phi: float, phi_dot: float) -> Matrix:
    s, c = math.sin(phi), math.cos(phi)
    nd = np.zeros((5, 3))
    nd[0, 0] = -c * phi_dot
    nd[1, 0] = -s * phi_dot
    return nd


def reduced_inertia(p: RobotParams) -> Matrix:
    """M_bar = J^T M J = diag(m + 2 I_w / r^2, I + m d^2 + 2 I_w b^2 / r^2) (independent of phi)."""
    j = null_space_matrix(p, 0.0)
    out: Matrix = j.T @ inertia_matrix(p) @ j
    return out


def reduced_coriolis(p: RobotParams, phi: float, phi_dot: float) -> Matrix:
    """V_bar = J^T (M J_dot + V J) = [[0, -m d phi_dot], [m d phi_dot, 0]]."""
    j = null_space_matrix(p, phi)
    out: Matrix = j.T @ (inertia_matrix(p) @ null_space_matrix_dot(p, phi, phi_dot) + coriolis_matrix(p) @ j)
    return out


def reduced_input(p: RobotParams, phi: float = 0.0) -> Matrix:
    """T_bar = J^T T = [[1/r, 1/r], [b/r, -b/r]]."""
    out: Matrix = null_space_matrix(p, phi).T @ input_matrix()
    return out


def s1(p: RobotParams) -> Matrix:
    """S1 = T_bar^-1 M_bar, as (8) defines it for wheel-torque inputs.

    Property 1 claims S1 symmetric positive definite. With wheel torques as inputs it is neither:
    S1 = (r/2) [[M11, M22/b], [M11, -M22/b]], det < 0. What the energy argument needs, and what holds,
    is M_bar symmetric positive definite with M_bar_dot - 2 V_bar skew-symmetric; that is S1 for the
    generalised input T_bar tau (see ``s1_generalised``). docs/model.md records this.
    """
    out: Matrix = np.asarray(np.linalg.solve(reduced_input(p), reduced_inertia(p)), dtype=np.float64)
    return out


def s1_generalised(p: RobotParams) -> Matrix:
    """S1 for the generalised input tau_bar = T_bar tau (force, moment about P): S1 = M_bar."""
    return reduced_inertia(p)


def s2(p: RobotParams) -> Matrix:
    """S2 = S1^-1 = M_bar^-1 T_bar: acceleration of zeta per unit wheel torque."""
    out: Matrix = np.asarray(np.linalg.solve(reduced_inertia(p), reduced_input(p)), dtype=np.float64)
    return out


def u2(p: RobotParams, phi: float, phi_dot: float) -> Matrix:
    """U2 = -S1^-1 U1 = -M_bar^-1 V_bar, so f(zeta) = U2 zeta."""
    out: Matrix = -np.asarray(
        np.linalg.solve(reduced_inertia(p), reduced_coriolis(p, phi, phi_dot)), dtype=np.float64
    )
    return out


def lumped_disturbance(p: RobotParams, phi: float, zeta: Matrix, slip: SlipSample, tau: Matrix) -> Matrix:
    """D of (9)-(10) for the paper's model with no parameter error and no external torque.

    D = -U2 delta + delta_dot - S2 [P1 p0_dot + P2 p0] + (U2(true phi_dot) - U2(w)) zeta,
    where the last term appears because the controller's f(zeta) uses the encoder yaw rate w while
    the body turns at phi_dot = w - delta_w. ``tau`` is unused but kept so that a caller can add
    parameter-error terms (Delta S2 tau) in one place.
    """
    del tau
    delta_v, delta_w = slip_velocity(p, slip.theta_r_radps, slip.theta_l_radps)
    ddelta_v, ddelta_w = slip_velocity(p, slip.theta_r_dot, slip.theta_l_dot)
    phi_dot = float(zeta[1]) - delta_w
    mbar_t = np.linalg.inv(reduced_inertia(p))
    j = null_space_matrix(p, phi)
    m = inertia_matrix(p)
    u2_true = u2(p, phi, phi_dot)
    delta = np.array([delta_v, delta_w])
    p0 = np.array([slip.u_mps, slip.theta_r_radps, slip.theta_l_radps])
    p0_dot = np.array([slip.u_dot, slip.theta_r_dot, slip.theta_l_dot])
    coupling = j.T @ m @ slip_matrix(phi) @ p0_dot + j.T @ m @ slip_matrix_dot(phi, phi_dot) @ p0
    d: Matrix = (
        -u2_true @ delta
        + np.array([ddelta_v, ddelta_w])
        - mbar_t @ coupling
        + (u2_true - u2(p, phi, float(zeta[1]))) @ zeta
    )
    return d


# ---------------------------------------------------------------- closed forms (plain floats)


def slip_velocity(p: RobotParams, theta_r: float, theta_l: float) -> tuple[float, float]:
    """delta = (r (theta_r + theta_l) / 2, r (theta_r - theta_l) / (2 b)) of (6)."""
    r = p.wheel_radius_m
    return r * (theta_r + theta_l) * 0.5, r * (theta_r - theta_l) / (2.0 * p.half_track_m)


def wheel_rates(p: RobotParams, v: float, w: float) -> tuple[float, float]:
    """Wheel rates (psi_r_dot, psi_l_dot) that give zeta = (v, w)."""
    r, b = p.wheel_radius_m, p.half_track_m
    return (v + b * w) / r, (v - b * w) / r


def body_rates(p: RobotParams, psi_r_dot: float, psi_l_dot: float) -> tuple[float, float]:
    """zeta = (v, w) from the wheel rates, as the encoders see it."""
    r, b = p.wheel_radius_m, p.half_track_m
    return r * (psi_r_dot + psi_l_dot) * 0.5, r * (psi_r_dot - psi_l_dot) / (2.0 * b)


def drift(p: RobotParams, v: float, w: float) -> tuple[float, float]:
    """f(zeta) = U2 zeta = -M_bar^-1 V_bar zeta with phi_dot = w: (m d w^2 / M11, -m d v w / M22)."""
    md = p.mass_kg * p.centroid_offset_m
    return md * w * w / p.m11, -md * v * w / p.m22


def torque_from_acceleration(p: RobotParams, a_v: float, a_w: float) -> tuple[float, float]:
    """tau = S2^-1 a = T_bar^-1 M_bar a: wheel torques (right, left) that give acceleration a."""
    force = p.m11 * a_v
    moment_per_b = p.m22 * a_w / p.half_track_m
    half_r = 0.5 * p.wheel_radius_m
    return half_r * (force + moment_per_b), half_r * (force - moment_per_b)


def acceleration_from_torque(p: RobotParams, tau_r: float, tau_l: float) -> tuple[float, float]:
    """a = S2 tau = M_bar^-1 T_bar tau."""
    r = p.wheel_radius_m
    return (tau_r + tau_l) / (r * p.m11), p.half_track_m * (tau_r - tau_l) / (r * p.m22)
