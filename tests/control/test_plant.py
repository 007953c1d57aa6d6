"""Tests for wmr.control.plant: energy, the unicycle of P, the reduced dynamics, slip, RK4 order, loads."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from wmr.control import model
from wmr.control.params import PAPER_PLANT, PAPER_ROBOT, PlantParams
from wmr.control.plant import Plant
from wmr.control.slip import SinusoidSlip
from wmr.control.types import SlipSample

P = PAPER_ROBOT
#: A heading, zeta and wheel torques for one step of the plant.
_STEP_INPUTS = {
    "phi": st.floats(-math.pi, math.pi),
    "v": st.floats(-1.5, 1.5),
    "w": st.floats(-2.0, 2.0),
    "tr": st.floats(-20.0, 20.0),
    "tl": st.floats(-20.0, 20.0),
}


class ConstantSlip(NamedTuple):
    """A constant skid/slip profile (derivatives zero)."""

    u: float = 0.0
    theta_r: float = 0.0
    theta_l: float = 0.0

    @property
    def name(self) -> str:
        return "constant"

    def sample(self, t_s: float) -> SlipSample:
        return SlipSample(self.u, self.theta_r, self.theta_l, 0.0, 0.0, 0.0)


def _state_vector(plant: Plant) -> np.ndarray:
    s = plant.state()
    return np.array([s.x_m, s.y_m, s.phi_rad, s.psi_r_rad, s.psi_l_rad, s.v_mps, s.w_radps])


# --- energy ---------------------------------------------------------------------------------------


def test_kinetic_energy_conserved_unforced_no_slip() -> None:
    plant = Plant(PAPER_PLANT)
    plant.reset(0.3, -0.2, 0.4, 1.0, 0.7)
    e0 = plant.kinetic_energy()
    assert e0 == pytest.approx(0.5 * (P.m11 * 1.0 + P.m22 * 0.49), rel=1e-12)
    worst = 0.0
    for _ in range(100):  # 10 s in 0.1 s steps of 1 ms RK4 substeps
        plant.step(0.0, 0.0, 0.1)
        worst = max(worst, abs(plant.kinetic_energy() - e0) / e0)
    assert worst < 1e-9
    st_ = plant.state()
    assert st_.t_s == pytest.approx(10.0, abs=1e-9)
    # Something happened: the centrifugal coupling trades yaw for forward speed at constant energy.
    assert abs(st_.w_radps - 0.7) > 0.1


def test_kinetic_energy_matches_matrix_form() -> None:
    plant = Plant(PAPER_PLANT)
    plant.reset(0.0, 0.0, 1.0, -0.4, 1.3)
    zeta = np.array([-0.4, 1.3])
    assert plant.kinetic_energy() == pytest.approx(0.5 * zeta @ model.reduced_inertia(P) @ zeta, rel=1e-12)


# --- kinematics of P without slip -----------------------------------------------------------------


def test_reset_places_p_and_centroid() -> None:
    plant = Plant(PAPER_PLANT)
    plant.reset(1.0, 2.0, math.pi / 2, 0.5, -0.25)
    s = plant.state()
    assert (s.x_p_m, s.y_p_m, s.phi_rad) == pytest.approx((1.0, 2.0, math.pi / 2))
    assert (s.x_m, s.y_m) == pytest.approx((1.0, 2.0 + P.centroid_offset_m))
    assert (s.v_mps, s.w_radps) == (0.5, -0.25)
    assert (s.psi_r_dot, s.psi_l_dot) == pytest.approx(model.wheel_rates(P, 0.5, -0.25))
    assert (s.forward_mps, s.lateral_mps, s.yaw_rate_radps) == (0.5, 0.0, -0.25)


@pytest.mark.parametrize("phi", [0.0, 0.7, -2.5])
def test_pure_translation_moves_p_by_v_t(phi: float) -> None:
    plant = Plant(PAPER_PLANT)
    plant.reset(0.5, -1.0, phi, 1.2, 0.0)
    plant.step(0.0, 0.0, 2.0)
    s = plant.state()
    assert (s.v_mps, s.w_radps, s.phi_rad) == pytest.approx((1.2, 0.0, phi), abs=1e-12)
    assert s.x_p_m == pytest.approx(0.5 + 2.4 * math.cos(phi), abs=1e-9)
    assert s.y_p_m == pytest.approx(-1.0 + 2.4 * math.sin(phi), abs=1e-9)
    wr, wl = model.wheel_rates(P, 1.2, 0.0)
    assert (s.psi_r_rad, s.psi_l_rad) == pytest.approx((2.0 * wr, 2.0 * wl), rel=1e-9)


def test_pure_rotation_keeps_p_fixed() -> None:
    """Spin in place at w: the torque that cancels the drift f(zeta) holds v = 0, and P does not move."""
    w = 0.8
    plant = Plant(PAPER_PLANT)
    plant.reset(0.2, 0.3, 0.1, 0.0, w)
    f_v, f_w = model.drift(P, 0.0, w)
    assert f_v > 0.0 and f_w == 0.0  # the centrifugal term alone would push the robot forward
    tr, tl = model.torque_from_acceleration(P, -f_v, -f_w)
    plant.step(tr, tl, 3.0)
    s = plant.state()
    assert s.v_mps == pytest.approx(0.0, abs=1e-12)
    assert s.w_radps == pytest.approx(w, abs=1e-12)
    assert (s.x_p_m, s.y_p_m) == pytest.approx((0.2, 0.3), abs=1e-9)
    assert s.phi_rad == pytest.approx(0.1 + 3.0 * w, abs=1e-9)


def test_unforced_spin_drifts_forward() -> None:
    """Without the cancelling torque the same spin accelerates the robot forward at m d w^2 / M11."""
    w = 0.8
    plant = Plant(PAPER_PLANT)
    plant.reset(0.0, 0.0, 0.0, 0.0, w)
    h = 1e-4
    plant.step(0.0, 0.0, h)
    assert plant.state().v_mps / h == pytest.approx(P.mass_kg * P.centroid_offset_m * w * w / P.m11, rel=1e-3)


@settings(max_examples=40, deadline=None)
@given(**_STEP_INPUTS)
def test_p_moves_as_unicycle_without_slip(phi: float, v: float, w: float, tr: float, tl: float) -> None:
    """x_p_dot = v cos phi, y_p_dot = v sin phi, phi_dot = w (checked over a short step at midpoint values)."""
    plant = Plant(PAPER_PLANT)
    plant.reset(0.0, 0.0, phi, v, w)
    s0 = plant.state()
    h = 1e-3
    plant.step(tr, tl, h)
    s1 = plant.state()
    v_mid = 0.5 * (s0.v_mps + s1.v_mps)
    phi_mid = 0.5 * (s0.phi_rad + s1.phi_rad)
    w_mid = 0.5 * (s0.w_radps + s1.w_radps)
    tol = 5e-6
    assert (s1.x_p_m - s0.x_p_m) / h == pytest.approx(v_mid * math.cos(phi_mid), abs=tol)
    assert (s1.y_p_m - s0.y_p_m) / h == pytest.approx(v_mid * math.sin(phi_mid), abs=tol)
    assert (s1.phi_rad - s0.phi_rad) / h == pytest.approx(w_mid, abs=tol)
    # No lateral motion of P: its displacement is along the (mid) heading.
    cross = -(s1.x_p_m - s0.x_p_m) * math.sin(phi_mid) + (s1.y_p_m - s0.y_p_m) * math.cos(phi_mid)
    assert abs(cross) < tol * h


# --- reduced dynamics -----------------------------------------------------------------------------


@settings(max_examples=40, deadline=None)
@given(**_STEP_INPUTS)
def test_zeta_dot_matches_reduced_dynamics(phi: float, v: float, w: float, tr: float, tl: float) -> None:
    """M_bar zeta_dot + V_bar zeta = T_bar tau, with the numpy matrices of wmr.control.model."""
    plant = Plant(PAPER_PLANT)
    plant.reset(0.0, 0.0, phi, v, w)
    h = 1e-6
    plant.step(tr, tl, h)
    s = plant.state()
    fd = np.array([(s.v_mps - v) / h, (s.w_radps - w) / h])
    zeta = np.array([v, w])
    rhs = model.reduced_input(P, phi) @ np.array([tr, tl]) - model.reduced_coriolis(P, phi, w) @ zeta
    expected = np.linalg.solve(model.reduced_inertia(P), rhs)
    # A forward difference over h is off by ~h/2 * |zeta_ddot| (up to ~1e-5 here): allow 1e-4.
    np.testing.assert_allclose(fd, expected, rtol=1e-5, atol=1e-4)


# --- skid and slip --------------------------------------------------------------------------------


def test_wheel_slip_reduces_body_speed_but_not_encoder_speed() -> None:
    theta = 1.0
    plant = Plant(PAPER_PLANT, ConstantSlip(theta_r=theta, theta_l=theta))
    plant.reset(0.0, 0.0, 0.0, 0.8, 0.0)
    s0 = plant.state()
    dv, dw = model.slip_velocity(P, theta, theta)
    assert dv == pytest.approx(P.wheel_radius_m * theta)
    assert dw == 0.0
    assert s0.forward_mps == pytest.approx(0.8 - P.wheel_radius_m * theta)
    plant.step(0.0, 0.0, 2.0)
    s = plant.state()
    assert s.v_mps == pytest.approx(0.8, abs=1e-12)  # encoders still see v
    assert s.forward_mps == pytest.approx(0.8 - 0.06, abs=1e-12)
    assert s.x_p_m == pytest.approx(2.0 * (0.8 - 0.06), abs=1e-9)  # the body moved slower
    assert s.y_p_m == pytest.approx(0.0, abs=1e-12)
    # The wheels turned at the encoder rate (v + b w) / r.
    assert s.psi_r_rad == pytest.approx(2.0 * 0.8 / P.wheel_radius_m, rel=1e-9)


def test_differential_slip_reduces_yaw_rate() -> None:
    plant = Plant(PAPER_PLANT, ConstantSlip(theta_r=0.5, theta_l=-0.5))
    plant.reset(0.0, 0.0, 0.0, 0.0, 1.0)
    _, dw = model.slip_velocity(P, 0.5, -0.5)
    s = plant.state()
    assert s.yaw_rate_radps == pytest.approx(1.0 - dw)
    h = 1e-4
    plant.step(0.0, 0.0, h)
    assert (plant.state().phi_rad - 0.0) / h == pytest.approx(1.0 - dw, rel=1e-4)


@pytest.mark.parametrize("phi", [0.0, math.pi / 3, -2.0])
def test_lateral_skid_moves_p_sideways(phi: float) -> None:
    u = 0.3
    plant = Plant(PAPER_PLANT, ConstantSlip(u=u))
    plant.reset(0.0, 0.0, phi, 0.0, 0.0)
    assert plant.state().lateral_mps == u
    plant.step(0.0, 0.0, 1.5)
    s = plant.state()
    assert s.x_p_m == pytest.approx(-u * 1.5 * math.sin(phi), abs=1e-9)
    assert s.y_p_m == pytest.approx(u * 1.5 * math.cos(phi), abs=1e-9)
    assert s.phi_rad == pytest.approx(phi, abs=1e-12)
    assert (s.v_mps, s.w_radps) == pytest.approx((0.0, 0.0), abs=1e-12)


# --- integrator -----------------------------------------------------------------------------------


SINE_SLIP = SinusoidSlip(
    freq_hz=0.7, u_amp=0.2, theta_r_amp=1.0, theta_l_amp=-0.5, u_offset=0.1, phase_rad=0.4
)


@pytest.mark.parametrize("slip", [None, SINE_SLIP], ids=["no-slip", "sine-slip"])
def test_rk4_fourth_order_convergence(slip: SinusoidSlip | None) -> None:
    def final(h: float) -> np.ndarray:
        plant = Plant(PAPER_PLANT, slip, max_substep_s=h)
        plant.reset(0.1, -0.2, 0.3, 0.8, 0.9)
        plant.step(3.0, -2.0, 2.0)
        return _state_vector(plant)

    ref = final(2e-4)
    e1 = np.abs(final(0.1) - ref).max()
    e2 = np.abs(final(0.05) - ref).max()
    assert e1 > 1e-8  # the coarse step really has an error to measure
    assert e1 / e2 > 8.0  # order 4 gives ~16


def test_substeps_cover_dt_exactly() -> None:
    plant = Plant(PAPER_PLANT, max_substep_s=0.003)
    plant.step(0.0, 0.0, 0.01)
    assert plant.state().t_s == pytest.approx(0.01, abs=1e-15)
    plant.step(0.0, 0.0, 0.0)  # dt = 0 is a no-op
    assert plant.state().t_s == pytest.approx(0.01, abs=1e-15)


@pytest.mark.parametrize(
    ("tr", "tl", "dt"),
    [
        (math.nan, 0.0, 0.01),
        (0.0, math.inf, 0.01),
        (-math.inf, 0.0, 0.01),
        (0.0, 0.0, -0.01),
        (0.0, 0.0, math.nan),
    ],
)
def test_step_refuses_non_finite_input(tr: float, tl: float, dt: float) -> None:
    plant = Plant(PAPER_PLANT)
    plant.reset(0.0, 0.0, 0.0, 0.5, 0.1)
    before = _state_vector(plant)
    with pytest.raises(ValueError):
        plant.step(tr, tl, dt)
    np.testing.assert_array_equal(_state_vector(plant), before)


@pytest.mark.parametrize("substep", [0.0, math.inf, math.nan])
def test_constructor_validation(substep: float) -> None:
    with pytest.raises(ValueError, match="max_substep_s"):
        Plant(PAPER_PLANT, max_substep_s=substep)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"load_torque_nm": (math.nan, 0.0)},
        {"load_torque_nm": (1.0,)},
        {"load_ripple_nm": (0.0, math.inf)},
        {"load_ripple_hz": -1.0},
        {"load_ripple_hz": math.nan},
        {"rolling_resistance": 1.0},
        {"rolling_resistance": -0.01},
        {"friction_mu": -0.1},
        {"friction_mu": math.inf},
    ],
)
def test_plant_params_validation(kwargs: dict[str, object]) -> None:
    with pytest.raises(ValueError):
        PlantParams(P, **kwargs)  # type: ignore[arg-type]


def test_plant_params_unloaded_keeps_the_floor_friction_only() -> None:
    loaded = PlantParams(P.scaled(1.2), (1.0, 2.0), (0.5, 0.5), 1.0, 0.01, 0.3)
    assert loaded.unloaded(P) == PlantParams(P, friction_mu=0.3)
    assert Plant(loaded).params == loaded.robot and Plant(loaded).plant_params is loaded


# --- load torque ----------------------------------------------------------------------------------


def test_load_torque_accelerates_from_rest() -> None:
    load = (-1.5, -2.5)
    a_v = sum(load) / (P.wheel_radius_m * P.m11)
    a_w = P.half_track_m * (load[0] - load[1]) / (P.wheel_radius_m * P.m22)
    assert (a_v, a_w) == pytest.approx(model.acceleration_from_torque(P, *load))
    # From rest: v_dot = sum(load) / (r M11) (the coupling terms m d w^2, m d v w are second order in t).
    dt = 1e-3
    plant = Plant(PlantParams(P, load_torque_nm=load))
    plant.step(0.0, 0.0, dt)
    s = plant.state()
    assert s.v_mps / dt == pytest.approx(a_v, rel=1e-5)
    assert s.w_radps / dt == pytest.approx(a_w, rel=1e-5)
    # An equal load on both wheels is a pure forward channel: exact over a long step.
    plant = Plant(PlantParams(P, load_torque_nm=(-2.0, -2.0)))
    plant.step(0.0, 0.0, 0.5)
    s = plant.state()
    assert s.v_mps == pytest.approx(-4.0 / (P.wheel_radius_m * P.m11) * 0.5, rel=1e-12)
    assert s.w_radps == 0.0


def test_load_torque_decelerates_a_moving_robot() -> None:
    load = (-2.0, -2.0)
    plant = Plant(PlantParams(P, load_torque_nm=load))
    plant.reset(0.0, 0.0, 0.0, 1.0, 0.0)
    plant.step(0.0, 0.0, 0.5)
    s = plant.state()
    a_v = sum(load) / (P.wheel_radius_m * P.m11)
    assert a_v < 0.0
    assert s.v_mps == pytest.approx(1.0 + a_v * 0.5, rel=1e-12)
    assert s.w_radps == pytest.approx(0.0, abs=1e-15)
    # Opposite drive torque cancels the load exactly.
    plant2 = Plant(PlantParams(P, load_torque_nm=load))
    plant2.reset(0.0, 0.0, 0.0, 1.0, 0.0)
    plant2.step(2.0, 2.0, 0.5)
    assert plant2.state().v_mps == pytest.approx(1.0, abs=1e-12)


def test_load_ripple() -> None:
    plant = Plant(PlantParams(P, load_torque_nm=(1.0, 0.5), load_ripple_nm=(0.2, -0.4), load_ripple_hz=2.0))
    assert plant.load_torque(0.0) == pytest.approx((1.0, 0.5))
    assert plant.load_torque(0.125) == pytest.approx((1.2, 0.1))  # quarter period: sin = 1
