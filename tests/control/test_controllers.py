"""Tests for the kinematic law (13)-(14), ASMC / ESO-ASMC (24)-(27) and the PI baseline."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from wmr.control import model
from wmr.control.asmc import AsmcController, AsmcGains, Switching
from wmr.control.eso import FalEso, LinearEso
from wmr.control.kinematic import KinematicLaw, wrap_angle
from wmr.control.params import PAPER_ROBOT, KinematicGains
from wmr.control.pi import PiController, PiGains
from wmr.control.simulation import SimSetup, simulate
from wmr.control.slip import NoSlip
from wmr.control.types import Measurement, Reference

P = PAPER_ROBOT


class UnitCircle:
    """x = sin t, y = cos t (clockwise): phi = -t, v = 1, w = -1."""

    name = "unit-circle"

    def sample(self, t_s: float) -> Reference:
        return Reference(math.sin(t_s), math.cos(t_s), -t_s, 1.0, -1.0, 0.0, 0.0)


class Ellipse:
    """x = A sin t, y = B (1 - cos t): speed varies, so v_dot != 0 (analytic derivatives)."""

    name = "ellipse"

    def __init__(self, a: float = 1.5, b: float = 0.8) -> None:
        self.a, self.b = a, b

    def sample(self, t: float) -> Reference:
        a, b = self.a, self.b
        xd, yd = a * math.cos(t), b * math.sin(t)
        xdd, ydd = -a * math.sin(t), b * math.cos(t)
        v = math.hypot(xd, yd)
        v_dot = (xd * xdd + yd * ydd) / v
        w = a * b / v**2  # (xd ydd - yd xdd) / v^2
        w_dot = -2.0 * a * b * v_dot / v**3
        return Reference(a * math.sin(t), b * (1.0 - math.cos(t)), math.atan2(yd, xd), v, w, v_dot, w_dot)


def _unicycle(x: float, y: float, phi: float, v: float, w: float, h: float) -> tuple[float, float, float]:
    """Exact unicycle motion of P over h at constant (v, w): a chord of length v h sinc(w h / 2)."""
    half = 0.5 * w * h
    sinc = math.sin(half) / half if abs(half) > 1e-4 else 1.0 - half * half / 6.0
    chord = v * h * sinc
    mid = phi + half
    return x + chord * math.cos(mid), y + chord * math.sin(mid), phi + w * h


# --- kinematic law --------------------------------------------------------------------------------


@given(
    x=st.floats(-5, 5),
    y=st.floats(-5, 5),
    phi=st.floats(-10, 10),
    v_d=st.floats(-2, 2),
    w_d=st.floats(-2, 2),
    v_dot=st.floats(-1, 1),
    w_dot=st.floats(-1, 1),
    v=st.floats(-2, 2),
    w=st.floats(-2, 2),
)
def test_zero_pose_error_gives_reference_rates(
    x: float, y: float, phi: float, v_d: float, w_d: float, v_dot: float, w_dot: float, v: float, w: float
) -> None:
    out = KinematicLaw().compute(Measurement(x, y, phi, v, w), Reference(x, y, phi, v_d, w_d, v_dot, w_dot))
    assert (out.x_e, out.y_e, out.phi_e) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    assert out.v_c == pytest.approx(v_d, abs=1e-12)
    assert out.w_c == pytest.approx(w_d, abs=1e-12)


def test_pose_error_in_robot_frame() -> None:
    out = KinematicLaw().compute(
        Measurement(1.0, 1.0, math.pi / 2, 0.0, 0.0),
        Reference(1.0, 3.0, math.pi / 2 + 0.3, 0.0, 0.0, 0.0, 0.0),
    )
    # The reference is 2 m straight ahead.
    assert (out.x_e, out.y_e, out.phi_e) == pytest.approx((2.0, 0.0, 0.3))
    assert out.v_c == pytest.approx(KinematicGains().k1 * 2.0)


#: A time on the reference and the robot's offset from it, and its zeta.
_POSE_OFFSETS = {
    "t0": st.floats(0.0, 6.0),
    "dx": st.floats(-1.0, 1.0),
    "dy": st.floats(-1.0, 1.0),
    "dphi": st.floats(-3.0, 3.0),
    "v": st.floats(-1.5, 1.5),
    "w": st.floats(-2.0, 2.0),
}


def _check_derivative(
    law: KinematicLaw,
    traj: Ellipse | UnitCircle,
    t0: float,
    dx: float,
    dy: float,
    dphi: float,
    v: float,
    w: float,
) -> tuple[float, float]:
    ref0 = traj.sample(t0)
    x0, y0, phi0 = ref0.x_m + dx, ref0.y_m + dy, ref0.phi_rad + dphi
    out = law.compute(Measurement(x0, y0, phi0, v, w), ref0)
    h = 1e-5
    vals = []
    for sgn in (1.0, -1.0):
        xs, ys, ps = _unicycle(x0, y0, phi0, v, w, sgn * h)
        o = law.compute(Measurement(xs, ys, ps, v, w), traj.sample(t0 + sgn * h))
        vals.append((o.v_c, o.w_c))
    fd_v = (vals[0][0] - vals[1][0]) / (2 * h)
    fd_w = (vals[0][1] - vals[1][1]) / (2 * h)
    assert out.v_c_dot == pytest.approx(fd_v, rel=1e-5, abs=1e-5)
    assert out.w_c_dot == pytest.approx(fd_w, rel=1e-5, abs=1e-5)
    return out.w_c_dot, out.phi_e


@settings(max_examples=60)
@given(**_POSE_OFFSETS)
@example(t0=0.7, dx=0.3, dy=-0.2, dphi=0.9, v=0.4, w=0.5)
def test_zeta_c_dot_matches_finite_difference_varying_speed(
    t0: float, dx: float, dy: float, dphi: float, v: float, w: float
) -> None:
    _check_derivative(KinematicLaw(), Ellipse(), t0, dx, dy, dphi, v, w)


@settings(max_examples=30)
@given(**_POSE_OFFSETS)
def test_zeta_c_dot_matches_finite_difference_circle(
    t0: float, dx: float, dy: float, dphi: float, v: float, w: float
) -> None:
    _check_derivative(KinematicLaw(KinematicGains(2.0, 3.0, 1.0)), UnitCircle(), t0, dx, dy, dphi, v, w)


def test_v_d_dot_sin_phi_e_term_is_needed() -> None:
    """The k3 v_d_dot sin(phi_e) term the paper's (14) drops: significant in this case, and included."""
    traj = Ellipse()
    t0 = 0.7
    ref = traj.sample(t0)
    assert abs(ref.v_dot) > 0.3
    _, phi_e = _check_derivative(KinematicLaw(), traj, t0, 0.3, -0.2, 0.9, 0.4, 0.5)
    term = KinematicGains().k3 * ref.v_dot * math.sin(phi_e)
    assert abs(term) > 0.3  # far above the 1e-5 finite-difference tolerance


@given(a=st.floats(-1e4, 1e4, allow_nan=False))
def test_wrap_angle_range_and_equivalence(a: float) -> None:
    r = wrap_angle(a)
    assert -math.pi <= r <= math.pi
    assert math.cos(r) == pytest.approx(math.cos(a), abs=1e-9)
    assert math.sin(r) == pytest.approx(math.sin(a), abs=1e-9)


def test_wrap_angle_values() -> None:
    assert wrap_angle(0.0) == 0.0
    assert wrap_angle(math.pi) == -math.pi  # half-open: +pi maps to -pi
    assert wrap_angle(-math.pi) == -math.pi
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_angle(-7.0) == pytest.approx(-7.0 + 2 * math.pi)


def test_wrap_angle_half_open_just_below_minus_pi() -> None:
    a = math.nextafter(-math.pi, -math.inf)
    assert -math.pi <= wrap_angle(a) < math.pi


# --- helpers for the dynamic controllers ----------------------------------------------------------


def eso_asmc(gains: AsmcGains | None = None, kind: str = "linear") -> AsmcController:
    obs = (LinearEso(20.0), LinearEso(20.0)) if kind == "linear" else (FalEso(20.0), FalEso(20.0))
    return AsmcController(P, gains=gains, observers=obs)


def controllers() -> list[Any]:
    return [AsmcController(P), eso_asmc(), eso_asmc(kind="fal"), PiController(P)]


CONTROLLER_IDS = ["asmc", "eso-asmc-linear", "eso-asmc-fal", "pi"]


def snapshot(c: Any) -> dict[str, float]:
    names = (
        "int_v",
        "int_w",
        "s_v",
        "s_w",
        "int_r",
        "int_l",
        "_status",
        "_started",
        "_applied",
        "_f_v",
        "_f_w",
    )
    out = {n: getattr(c, n) for n in names if hasattr(c, n)}
    if getattr(c, "observers", None) is not None:
        for i, o in enumerate(c.observers):
            out[f"obs{i}"] = (o.z1, o.z2)
    return out


def warm_up(c: Any, steps: int = 50) -> None:
    traj = UnitCircle()
    dt = 0.01
    for k in range(steps):
        t = k * dt
        cmd, _ = c.update(Measurement(0.1 * t, -0.05 * t, 0.02 * t, 0.3 + 0.1 * t, 0.2), traj.sample(t), dt)
        assert cmd.valid
        c.applied(0.5 * cmd.right_nm, 0.5 * cmd.left_nm)


GOOD_M = Measurement(0.6, 0.0, -0.2, 0.5, 0.1)
GOOD_REF = UnitCircle().sample(0.6)


def _bad_inputs(check_ref_rates: bool) -> list[tuple[Measurement, Reference, float]]:
    bad: list[tuple[Measurement, Reference, float]] = []
    for i in range(5):
        for val in (math.nan, math.inf, -math.inf):
            bad.append((GOOD_M._replace(**{GOOD_M._fields[i]: val}), GOOD_REF, 0.01))
    n_ref = 7 if check_ref_rates else 5
    for i in range(n_ref):
        for val in (math.nan, math.inf):
            bad.append((GOOD_M, GOOD_REF._replace(**{GOOD_REF._fields[i]: val}), 0.01))
    for dt in (0.0, -0.01, math.nan, math.inf):
        bad.append((GOOD_M, GOOD_REF, dt))
    return bad


@pytest.mark.parametrize("idx", range(4), ids=CONTROLLER_IDS)
def test_invalid_input_refused_and_state_unchanged(idx: int) -> None:
    c = controllers()[idx]
    twin = controllers()[idx]
    warm_up(c)
    warm_up(twin)
    is_pi = isinstance(c, PiController)
    for m, ref, dt in _bad_inputs(check_ref_rates=not is_pi):
        before = snapshot(c)
        cmd, status = c.update(m, ref, dt)
        assert cmd.valid is False
        assert (cmd.right_nm, cmd.left_nm) == (0.0, 0.0)
        assert snapshot(c) == before, (m, ref, dt)
        assert status == c.status == before["_status"]  # a refused step reports the status it had
    # And the next good step is exactly what it would have been without the refused ones.
    assert c.update(GOOD_M, GOOD_REF, 0.01) == twin.update(GOOD_M, GOOD_REF, 0.01)


@pytest.mark.parametrize("field", ["v_dot", "w_dot"])
def test_pi_refuses_non_finite_reference_rates(field: str) -> None:
    cmd, _ = PiController(P).update(GOOD_M, GOOD_REF._replace(**{field: math.nan}), 0.01)
    assert cmd.valid is False


def test_asmc_non_finite_reference_rates_refused() -> None:
    c = AsmcController(P)
    for field in ("v_dot", "w_dot"):
        assert c.update(GOOD_M, GOOD_REF._replace(**{field: math.nan}), 0.01)[0].valid is False


# --- adaptation, switching, reset, applied --------------------------------------------------------


@pytest.mark.parametrize("with_eso", [False, True])
def test_mu_hat_projected_under_persistent_error(with_eso: bool) -> None:
    g = AsmcGains(mu_v=1.0, mu_w=2.0, eta=5.0, mu_min=0.5, mu_max=3.0)
    c = eso_asmc(g) if with_eso else AsmcController(P, gains=g)
    m = Measurement(0.0, 0.0, 0.0, 0.0, 0.0)  # the robot never moves: the error persists and grows
    ref = Reference(10.0, -8.0, 2.0, 1.0, 0.5, 0.0, 0.0)
    seen_v, seen_w = [], []
    for _ in range(3000):
        cmd, _ = c.update(m, ref, 0.01)
        assert cmd.valid
        c.applied(cmd.right_nm, cmd.left_nm)
        seen_v.append(c.status.mu_hat_v)
        seen_w.append(c.status.mu_hat_w)
    assert min(seen_v) >= g.mu_min and max(seen_v) <= g.mu_max
    assert min(seen_w) >= g.mu_min and max(seen_w) <= g.mu_max
    assert seen_v[-1] == g.mu_max and seen_w[-1] == g.mu_max  # it did grow to the bound and stopped
    assert seen_v[0] < g.mu_max
    assert np.all(np.diff(seen_v) >= 0.0)  # the adaptive law only grows


def test_mu_hat_growth_rate() -> None:
    g = AsmcGains(eta=0.5)
    c = AsmcController(P, gains=g)
    c.update(Measurement(0.0, 0.0, 0.0, 0.0, 0.0), Reference(1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), 0.01)
    assert c.status.mu_hat_v == pytest.approx(g.mu_v + g.eta * abs(c.s_v) * 0.01)


@pytest.fixture(scope="module")
def switching_runs() -> dict[Switching, Any]:
    setup = SimSetup(UnitCircle(), NoSlip(), duration_s=2.0, dt_s=0.001)
    out = {}
    for sw in Switching:
        out[sw] = simulate(setup, AsmcController(P, gains=AsmcGains(switching=sw, boundary_layer=0.05)))
    return out


def test_switching_laws_finite_and_smooth_ones_chatter_less(switching_runs: dict[Switching, Any]) -> None:
    for run in switching_runs.values():
        assert run.invalid_steps == 0
        assert np.all(np.isfinite(run.signals["tau_r"])) and np.all(np.isfinite(run.signals["tau_l"]))
    tv = {sw: run.metrics.torque_tv for sw, run in switching_runs.items()}
    assert tv[Switching.SIGN] > 100.0 * tv[Switching.TANH]
    assert tv[Switching.SIGN] > 100.0 * tv[Switching.SATURATION]
    # Chattering costs nothing in tracking here: all three reduce the 1 m initial error alike.
    finals = [run.metrics.final_error_m for run in switching_runs.values()]
    assert max(finals) < 0.6
    assert max(finals) - min(finals) < 0.01


def test_switching_function_shapes() -> None:
    """With D_hat = 0 and f = 0, a_v = v_c_dot + lambda e + mu sw(s): check sw for a small s."""
    ref = Reference(0.0, 0.0, 0.0, 0.02, 0.0, 0.0, 0.0)
    m = Measurement(0.0, 0.0, 0.0, 0.0, 0.0)
    dt = 1e-6
    accel = {}
    for sw in Switching:
        g = AsmcGains(switching=sw, boundary_layer=0.05, eta=0.0)
        c = AsmcController(P, gains=g)
        cmd, _ = c.update(m, ref, dt)
        a_v, _ = model.acceleration_from_torque(P, cmd.right_nm, cmd.left_nm)
        s = c.s_v
        assert s == pytest.approx(0.02, rel=1e-5)
        v_c_dot = KinematicGains().k1 * 0.02  # x_e_dot = v_d - v with the robot at rest
        accel[sw] = (a_v - v_c_dot - g.lambda_v * 0.02) / g.mu_v
    assert accel[Switching.SIGN] == pytest.approx(1.0, rel=1e-9)
    assert accel[Switching.SATURATION] == pytest.approx(0.02 / 0.05, rel=1e-5)
    assert accel[Switching.TANH] == pytest.approx(math.tanh(0.02 / 0.05), rel=1e-5)


@pytest.mark.parametrize("kind", ["linear", "fal"])
def test_reset_restarts_state(kind: str) -> None:
    c = eso_asmc(kind=kind)
    warm_up(c)
    assert c.int_v != 0.0 and c.status.d_hat_v != 0.0 and c.status.mu_hat_v > c.gains.mu_v
    assert c.observers is not None
    assert c.observers[0].z2 != 0.0
    c.reset(0.3, -0.2)
    assert (c.observers[0].z1, c.observers[0].z2) == (0.3, 0.0)
    assert (c.observers[1].z1, c.observers[1].z2) == (-0.2, 0.0)
    st = c.status
    assert (c.int_v, c.int_w, st.d_hat_v, st.d_hat_w, c.s_v, c.s_w) == (0.0,) * 6
    assert (st.mu_hat_v, st.mu_hat_w) == (c.gains.mu_v, c.gains.mu_w)
    assert (st.v_c, st.w_c, st.x_e, st.y_e, st.phi_e) == (0.0,) * 5
    # After reset it behaves as a fresh controller.
    fresh = eso_asmc(kind=kind)
    fresh.reset(0.3, -0.2)
    assert c.update(GOOD_M, GOOD_REF, 0.01) == fresh.update(GOOD_M, GOOD_REF, 0.01)


def test_pi_reset_clears_integrators() -> None:
    c = PiController(P)
    warm_up(c)
    assert c.int_r != 0.0
    c.reset()
    assert (c.int_r, c.int_l) == (0.0, 0.0)
    assert c.update(GOOD_M, GOOD_REF, 0.01) == PiController(P).update(GOOD_M, GOOD_REF, 0.01)


def _run_accelerating_robot(c: AsmcController, tell_zero: bool, a_true: float, steps: int = 1000) -> float:
    """The robot accelerates at a_true (w = 0, so f = 0) whatever the controller commands."""
    dt = 0.001
    ref = Reference(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for k in range(steps):
        v = a_true * k * dt
        cmd, _ = c.update(Measurement(0.5 * a_true * (k * dt) ** 2, 0.0, 0.0, v, 0.0), ref, dt)
        assert cmd.valid
        if tell_zero:
            c.applied(0.0, 0.0)
            c.applied(math.nan, 1.0)  # ignored: non-finite
    return c.status.d_hat_v


def test_applied_torque_is_what_the_eso_sees() -> None:
    a_true = 0.8
    told = eso_asmc()
    d_told = _run_accelerating_robot(told, tell_zero=True, a_true=a_true)
    # Nothing was applied, so the whole measured acceleration is disturbance.
    assert d_told == pytest.approx(a_true, abs=0.02)
    untold = eso_asmc()
    d_untold = _run_accelerating_robot(untold, tell_zero=False, a_true=a_true)
    # Believing its (braking) command was applied, the ESO attributes the rest to D: a different D_hat.
    assert abs(d_untold - d_told) > 0.5
    assert d_untold > a_true


def test_pi_applied_is_a_no_op() -> None:
    a, b = PiController(P), PiController(P)
    a.update(GOOD_M, GOOD_REF, 0.01)
    b.update(GOOD_M, GOOD_REF, 0.01)
    a.applied(0.0, 0.0)
    assert a.update(GOOD_M, GOOD_REF, 0.01) == b.update(GOOD_M, GOOD_REF, 0.01)


def test_pi_torque_limit_and_anti_windup() -> None:
    gains = PiGains.from_bandwidth(P, natural_freq_radps=10.0, damping=1.0, torque_limit_nm=3.0)
    c = PiController(P, gains=gains)
    m = Measurement(0.0, 0.0, 0.0, 0.0, 0.0)
    ref = Reference(5.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    for _ in range(200):
        cmd, _ = c.update(m, ref, 0.01)
        assert abs(cmd.right_nm) <= 3.0 and abs(cmd.left_nm) <= 3.0
    assert cmd.right_nm == pytest.approx(3.0)
    # Saturated from the first step: conditional integration never let the integrator wind up.
    assert (c.int_r, c.int_l) == (0.0, 0.0)
    # Unsaturated, the same error does integrate.
    c2 = PiController(P, gains=PiGains(gains.kp, gains.ki, torque_limit_nm=1e6))
    c2.update(m, ref, 0.01)
    assert c2.int_r > 0.0


def test_pi_gains_from_bandwidth() -> None:
    g = PiGains.from_bandwidth(P, natural_freq_radps=8.0, damping=0.7)
    j = P.m11 * P.wheel_radius_m**2 / 2.0
    assert g.kp == pytest.approx(2.0 * 0.7 * 8.0 * j)
    assert g.ki == pytest.approx(64.0 * j)


# --- gain validation ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "field",
    ["lambda_v", "lambda_w", "mu_v", "mu_w", "eta", "mu_min", "mu_max", "boundary_layer", "integral_limit"],
)
@pytest.mark.parametrize("value", [-0.1, math.nan, math.inf, -math.inf])
def test_asmc_gains_reject_negative_or_non_finite(field: str, value: float) -> None:
    with pytest.raises(ValueError):
        AsmcGains(**{field: value})  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "kwargs",
    [
        {"mu_min": 2.0},  # mu_min > mu_v = mu_w = 1.5
        {"mu_min": 1.0, "mu_v": 0.9},
        {"mu_max": 1.0},  # mu > mu_max
        {"mu_w": 6.0},
        {"lambda_v": 0.0},
        {"lambda_w": 0.0},
        {"switching": Switching.TANH, "boundary_layer": 0.0},
        {"switching": Switching.SATURATION, "boundary_layer": 0.0},
    ],
)
def test_asmc_gains_consistency(kwargs: dict[str, Any]) -> None:
    with pytest.raises(ValueError):
        AsmcGains(**kwargs)


def test_asmc_gains_accepted_edge_cases() -> None:
    assert AsmcGains(switching=Switching.SIGN, boundary_layer=0.0).boundary_layer == 0.0
    assert AsmcGains(mu_min=1.5, mu_max=1.5).mu_max == 1.5
    assert AsmcGains(eta=0.0).eta == 0.0


@pytest.mark.parametrize(
    "kwargs",
    [
        {"kp": -1.0, "ki": 1.0},
        {"kp": 1.0, "ki": -1.0},
        {"kp": math.nan, "ki": 1.0},
        {"kp": 1.0, "ki": math.inf},
        {"kp": 1.0, "ki": 1.0, "torque_limit_nm": 0.0},
        {"kp": 1.0, "ki": 1.0, "torque_limit_nm": -5.0},
        {"kp": 1.0, "ki": 1.0, "torque_limit_nm": math.inf},
    ],
)
def test_pi_gains_validation(kwargs: dict[str, float]) -> None:
    with pytest.raises(ValueError):
        PiGains(**kwargs)


def test_kinematic_gains_validation() -> None:
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError):
            KinematicGains(k1=bad)
