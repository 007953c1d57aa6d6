"""Tests for wmr.control.model: the constraint geometry, the reduced dynamics and the closed forms.

The matrix functions are the reference (they follow the paper's construction J^T M J etc.); the
float closed forms the plant and the controllers use must agree with them for any parameters.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from wmr.control import model
from wmr.control.params import PAPER_ROBOT, PlantParams, RobotParams
from wmr.control.plant import Plant
from wmr.control.slip import PaperSlip
from wmr.control.types import NO_SLIP, SlipSample

angles = st.floats(-4.0 * math.pi, 4.0 * math.pi, allow_nan=False)
rates = st.floats(-5.0, 5.0, allow_nan=False)
torques = st.floats(-50.0, 50.0, allow_nan=False)


@st.composite
def robot_params(draw: st.DrawFn) -> RobotParams:
    return RobotParams(
        mass_kg=draw(st.floats(1.0, 500.0)),
        inertia_kgm2=draw(st.floats(0.01, 50.0)),
        wheel_inertia_kgm2=draw(st.floats(0.0, 0.1)),
        wheel_radius_m=draw(st.floats(0.02, 0.5)),
        half_track_m=draw(st.floats(0.05, 1.0)),
        centroid_offset_m=draw(st.floats(0.0, 0.5)),
    )


params_st = st.one_of(st.just(PAPER_ROBOT), robot_params())


def _expected_mbar(p: RobotParams) -> np.ndarray:
    m, i, iw, r, b, d = (
        p.mass_kg,
        p.inertia_kgm2,
        p.wheel_inertia_kgm2,
        p.wheel_radius_m,
        p.half_track_m,
        p.centroid_offset_m,
    )
    return np.diag([m + 2.0 * iw / r**2, i + m * d**2 + 2.0 * iw * b**2 / r**2])


# --- constraint geometry --------------------------------------------------------------------------


@given(p=params_st, phi=angles)
def test_constraints_annihilate_null_space(p: RobotParams, phi: float) -> None:
    a = model.constraint_matrix(p, phi)
    j = model.null_space_matrix(p, phi)
    assert a.shape == (3, 5)
    assert j.shape == (5, 2)
    assert np.abs(a @ j).max() <= 1e-12 * max(1.0, np.abs(a).max() * np.abs(j).max())
    # J spans the whole null space of A: rank(A) = 3, rank(J) = 2, 3 + 2 = 5.
    assert np.linalg.matrix_rank(a) == 3
    assert np.linalg.matrix_rank(j) == 2


@given(p=params_st, phi=angles, phi_dot=rates)
def test_null_space_and_slip_matrix_derivatives(p: RobotParams, phi: float, phi_dot: float) -> None:
    h = 1e-6
    fd_j = (model.null_space_matrix(p, phi + h) - model.null_space_matrix(p, phi - h)) / (2 * h) * phi_dot
    np.testing.assert_allclose(model.null_space_matrix_dot(p, phi, phi_dot), fd_j, atol=1e-7)
    fd_n = (model.slip_matrix(phi + h) - model.slip_matrix(phi - h)) / (2 * h) * phi_dot
    np.testing.assert_allclose(model.slip_matrix_dot(phi, phi_dot), fd_n, atol=1e-7)


def test_inertia_coriolis_input_matrices() -> None:
    p = PAPER_ROBOT
    np.testing.assert_array_equal(np.diag(model.inertia_matrix(p)), [76.0, 76.0, 4.8, 0.00072, 0.00072])
    np.testing.assert_array_equal(model.coriolis_matrix(p), np.zeros((5, 5)))
    t = model.input_matrix()
    assert t.shape == (5, 2)
    np.testing.assert_array_equal(t[3:], np.eye(2))
    np.testing.assert_array_equal(t[:3], np.zeros((3, 2)))


# --- reduced dynamics -----------------------------------------------------------------------------


@given(p=params_st)
def test_reduced_inertia_closed_form_and_spd(p: RobotParams) -> None:
    mbar = model.reduced_inertia(p)
    np.testing.assert_allclose(mbar, _expected_mbar(p), rtol=1e-12, atol=1e-12)
    # J^T M J in floating point: symmetric up to round-off in the (zero) off-diagonal terms.
    np.testing.assert_allclose(mbar, mbar.T, rtol=0, atol=1e-14 * np.abs(mbar).max())
    assert np.all(np.linalg.eigvalsh(mbar) > 0.0)
    assert mbar[0, 0] == pytest.approx(p.m11, rel=1e-12)
    assert mbar[1, 1] == pytest.approx(p.m22, rel=1e-12)


@given(p=params_st, phi1=angles, phi2=angles)
def test_reduced_inertia_independent_of_heading(p: RobotParams, phi1: float, phi2: float) -> None:
    m = model.inertia_matrix(p)
    j1, j2 = model.null_space_matrix(p, phi1), model.null_space_matrix(p, phi2)
    np.testing.assert_allclose(j1.T @ m @ j1, j2.T @ m @ j2, rtol=1e-12, atol=1e-10)


@given(p=params_st, phi=angles, phi_dot=rates)
def test_reduced_coriolis_and_skew_symmetry(p: RobotParams, phi: float, phi_dot: float) -> None:
    vbar = model.reduced_coriolis(p, phi, phi_dot)
    mdw = p.mass_kg * p.centroid_offset_m * phi_dot
    np.testing.assert_allclose(vbar, [[0.0, -mdw], [mdw, 0.0]], atol=1e-12 * max(1.0, abs(mdw)))
    # M_bar is constant, so M_bar_dot - 2 V_bar = -2 V_bar must be skew-symmetric.
    mbar_dot = np.zeros((2, 2))
    k = mbar_dot - 2.0 * vbar
    np.testing.assert_allclose(k + k.T, np.zeros((2, 2)), atol=1e-12 * max(1.0, abs(mdw)))
    # Energy consequence: zeta^T V_bar zeta = 0 for any zeta.
    zeta = np.array([1.3, -0.7])
    assert zeta @ vbar @ zeta == pytest.approx(0.0, abs=1e-12 * max(1.0, abs(mdw)))


@given(p=params_st, phi=angles)
def test_reduced_input(p: RobotParams, phi: float) -> None:
    r, b = p.wheel_radius_m, p.half_track_m
    np.testing.assert_allclose(model.reduced_input(p, phi), [[1 / r, 1 / r], [b / r, -b / r]], rtol=1e-12)


def test_s1_wheel_torque_form_is_not_spd_for_the_paper_robot() -> None:
    """Documented finding: the paper's Property 1 (S1 SPD) does not hold for the wheel-torque S1 of (8)."""
    p = PAPER_ROBOT
    s1 = model.s1(p)
    assert not np.allclose(s1, s1.T, rtol=1e-3, atol=0.0)
    assert abs(s1[0, 1] - s1[1, 0]) > 1.0  # far from symmetric: (r/2)(M22/b - M11)
    assert np.linalg.det(s1) < 0.0  # indefinite: one negative eigenvalue of its symmetric part too
    sym = 0.5 * (s1 + s1.T)
    assert np.linalg.eigvalsh(sym).min() < 0.0


@given(p=params_st)
def test_s1_closed_form_and_negative_determinant(p: RobotParams) -> None:
    s1 = model.s1(p)
    r, b = p.wheel_radius_m, p.half_track_m
    expected = 0.5 * r * np.array([[p.m11, p.m22 / b], [p.m11, -p.m22 / b]])
    np.testing.assert_allclose(s1, expected, rtol=1e-10)
    assert np.linalg.det(s1) < 0.0
    assert np.linalg.det(s1) == pytest.approx(-0.5 * r * r * p.m11 * p.m22 / b, rel=1e-9)


@given(p=params_st)
def test_s1_generalised_is_spd_and_s2_inverts_s1(p: RobotParams) -> None:
    g = model.s1_generalised(p)
    np.testing.assert_allclose(g, model.reduced_inertia(p), rtol=0, atol=0)
    np.testing.assert_allclose(g, g.T, rtol=0, atol=1e-14 * np.abs(g).max())
    assert np.all(np.linalg.eigvalsh(g) > 0.0)
    np.testing.assert_allclose(model.s2(p) @ model.s1(p), np.eye(2), atol=1e-10)
    np.testing.assert_allclose(model.s1(p) @ model.s2(p), np.eye(2), atol=1e-10)


@given(p=params_st, phi=angles, phi_dot=rates)
def test_u2_is_minus_mbar_inverse_vbar(p: RobotParams, phi: float, phi_dot: float) -> None:
    u2 = model.u2(p, phi, phi_dot)
    np.testing.assert_allclose(
        model.reduced_inertia(p) @ u2,
        -model.reduced_coriolis(p, phi, phi_dot),
        atol=1e-10 * max(1.0, abs(phi_dot) * p.mass_kg),
    )


# --- closed forms against the matrices ------------------------------------------------------------


@given(p=params_st, v=rates, w=rates, phi=angles)
def test_drift_matches_u2_zeta(p: RobotParams, v: float, w: float, phi: float) -> None:
    expected = model.u2(p, phi, w) @ np.array([v, w])
    got = model.drift(p, v, w)
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-12)


@given(p=params_st, a_v=rates, a_w=rates)
def test_torque_from_acceleration_matches_s2_inverse(p: RobotParams, a_v: float, a_w: float) -> None:
    expected = np.linalg.solve(model.s2(p), np.array([a_v, a_w]))
    got = model.torque_from_acceleration(p, a_v, a_w)
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-9 * (1.0 + np.abs(expected).max()))
    np.testing.assert_allclose(got, model.s1(p) @ np.array([a_v, a_w]), rtol=1e-9, atol=1e-9)


@given(p=params_st, tr=torques, tl=torques)
def test_acceleration_from_torque_matches_s2(p: RobotParams, tr: float, tl: float) -> None:
    expected = model.s2(p) @ np.array([tr, tl])
    got = model.acceleration_from_torque(p, tr, tl)
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-9 * (1.0 + np.abs(expected).max()))


@given(p=params_st, a_v=rates, a_w=rates)
def test_acceleration_torque_round_trip(p: RobotParams, a_v: float, a_w: float) -> None:
    back = model.acceleration_from_torque(p, *model.torque_from_acceleration(p, a_v, a_w))
    assert back == pytest.approx((a_v, a_w), rel=1e-9, abs=1e-12)


@given(p=params_st, v=rates, w=rates, phi=angles)
def test_wheel_rates_are_rows_4_5_of_j(p: RobotParams, v: float, w: float, phi: float) -> None:
    q_dot = model.null_space_matrix(p, phi) @ np.array([v, w])
    got = model.wheel_rates(p, v, w)
    np.testing.assert_allclose(got, q_dot[3:], rtol=1e-12, atol=1e-12)
    assert model.body_rates(p, *got) == pytest.approx((v, w), rel=1e-9, abs=1e-12)


@given(p=params_st, wr=st.floats(-100.0, 100.0), wl=st.floats(-100.0, 100.0))
def test_body_rates_invert_wheel_rates(p: RobotParams, wr: float, wl: float) -> None:
    v, w = model.body_rates(p, wr, wl)
    j45 = model.null_space_matrix(p, 0.0)[3:]
    np.testing.assert_allclose(np.linalg.solve(j45, [wr, wl]), [v, w], rtol=1e-9, atol=1e-9)
    assert model.wheel_rates(p, v, w) == pytest.approx((wr, wl), rel=1e-9, abs=1e-9)


@given(p=params_st, thr=rates, thl=rates)
def test_slip_velocity_matches_matrix_form(p: RobotParams, thr: float, thl: float) -> None:
    """delta is the zeta whose wheel rates (J rows 4-5) are the slip rates: J45 delta = (theta_r, theta_l)."""
    dv, dw = model.slip_velocity(p, thr, thl)
    j45 = model.null_space_matrix(p, 0.0)[3:]
    np.testing.assert_allclose(j45 @ np.array([dv, dw]), [thr, thl], rtol=1e-9, atol=1e-12)
    assert (dv, dw) == pytest.approx(model.body_rates(p, thr, thl), rel=1e-12, abs=1e-15)


def test_slip_velocity_values() -> None:
    p = PAPER_ROBOT
    assert model.slip_velocity(p, 1.0, 1.0) == pytest.approx((0.06, 0.0))
    assert model.slip_velocity(p, 1.0, -1.0) == pytest.approx((0.0, 0.06 / 0.2))


# --- lumped disturbance against the plant ----------------------------------------------------------


@pytest.mark.parametrize("t0", [0.0, 0.3, 1.5])
@settings(max_examples=20, deadline=None)
@given(phi=angles, v=st.floats(-1.5, 1.5), w=st.floats(-2.0, 2.0), tr=torques, tl=torques)
def test_lumped_disturbance_explains_plant_acceleration(
    t0: float, phi: float, v: float, w: float, tr: float, tl: float
) -> None:
    """zeta_dot of the plant = f(zeta) + S2 tau + D, with D from lumped_disturbance (paper slip)."""
    p = PAPER_ROBOT
    slip = PaperSlip()
    h = 1e-6
    plant = Plant(PlantParams(p), slip)
    plant.reset(0.0, 0.0, phi, v, w, t_s=t0)
    plant.step(tr, tl, h)
    st1 = plant.state()
    zeta_dot = np.array([(st1.v_mps - v) / h, (st1.w_radps - w) / h])
    zeta = np.array([v, w])
    tau = np.array([tr, tl])
    d = model.lumped_disturbance(p, phi, zeta, slip.sample(t0), tau)
    predicted = np.array(model.drift(p, v, w)) + model.s2(p) @ tau + d
    np.testing.assert_allclose(zeta_dot, predicted, rtol=1e-4, atol=1e-4)


def test_lumped_disturbance_is_zero_without_slip() -> None:
    d = model.lumped_disturbance(PAPER_ROBOT, 0.4, np.array([0.8, -0.3]), NO_SLIP, np.zeros(2))
    np.testing.assert_allclose(d, [0.0, 0.0], atol=1e-15)


def test_lumped_disturbance_nonzero_under_slip() -> None:
    s = SlipSample(0.2, 1.0, 0.5, 0.0, 0.0, 0.0)
    d = model.lumped_disturbance(PAPER_ROBOT, 0.0, np.array([0.8, 0.3]), s, np.zeros(2))
    assert np.abs(d).max() > 1e-3
