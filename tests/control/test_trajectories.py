"""Tests for wmr.control.trajectories: paper Table 2 exactly, analytic derivatives vs finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from wmr.control.trajectories import (
    PAPER_CIRCLE,
    PAPER_LINE,
    Circle,
    CsvTrajectory,
    FigureEight,
    Lemniscate,
    Line,
    make_trajectory,
    parse_trajectory_csv,
)
from wmr.control.types import Reference, Trajectory

H = 1e-5  # finite-difference step (s)


def _csv_wavy() -> CsvTrajectory:
    t = np.linspace(0.0, 10.0, 21)
    return CsvTrajectory.from_points(t, 2.0 * np.cos(0.4 * t), np.sin(0.8 * t) + 0.1 * t)


ANALYTIC: list[Trajectory] = [
    PAPER_LINE,
    Line(vx_mps=-0.3, vy_mps=0.7, x0_m=1.0, y0_m=-2.0),
    PAPER_CIRCLE,
    Circle(radius_m=2.5, omega_radps=0.4, cx_m=1.0, cy_m=-1.0, phase_rad=0.3),
    Circle(radius_m=0.5, omega_radps=-3.0, phase_rad=-2.0),
    FigureEight(),
    FigureEight(a_m=0.7, period_s=5.0, cx_m=3.0, cy_m=1.0),
    Lemniscate(),
    Lemniscate(a_m=3.0, period_s=8.0, phase_rad=0.0, cx_m=-1.0),
]


def _fd(traj: Trajectory, t: float) -> tuple[Reference, Reference, Reference]:
    return traj.sample(t - H), traj.sample(t), traj.sample(t + H)


def _check_derivatives(traj: Trajectory, t: float) -> None:
    a, r, b = _fd(traj, t)
    xd, yd = (b.x_m - a.x_m) / (2 * H), (b.y_m - a.y_m) / (2 * H)
    scale = max(1.0, r.v_mps)
    assert r.v_mps >= 0.0
    assert r.v_mps == pytest.approx(math.hypot(xd, yd), rel=1e-6, abs=1e-7)
    # heading points along the velocity: the cross product vanishes and the dot product is the speed
    assert math.cos(r.phi_rad) * yd - math.sin(r.phi_rad) * xd == pytest.approx(0.0, abs=1e-6 * scale)
    assert math.cos(r.phi_rad) * xd + math.sin(r.phi_rad) * yd == pytest.approx(r.v_mps, rel=1e-6, abs=1e-7)
    assert r.w_radps == pytest.approx((b.phi_rad - a.phi_rad) / (2 * H), rel=1e-5, abs=1e-6)
    assert r.v_dot == pytest.approx((b.v_mps - a.v_mps) / (2 * H), rel=1e-5, abs=1e-6)
    assert r.w_dot == pytest.approx((b.w_radps - a.w_radps) / (2 * H), rel=1e-5, abs=1e-6)


# --- paper Table 2 ---------------------------------------------------------------------------------


@pytest.mark.parametrize("t", [0.0, 0.25, 1.0, 3.7, 10.0, 123.456])
def test_paper_line_is_x_eq_t_y_eq_t(t: float) -> None:
    r = PAPER_LINE.sample(t)
    assert (r.x_m, r.y_m) == (t, t)
    assert r.phi_rad == pytest.approx(math.pi / 4, abs=1e-15)
    assert r.v_mps == pytest.approx(math.sqrt(2.0), abs=1e-15)
    assert (r.w_radps, r.v_dot, r.w_dot) == (0.0, 0.0, 0.0)


@pytest.mark.parametrize("t", [0.0, 0.25, 1.0, math.pi / 2, 3.7, 10.0, 123.456])
def test_paper_circle_is_sin_cos_clockwise(t: float) -> None:
    r = PAPER_CIRCLE.sample(t)
    assert r.x_m == math.sin(t)
    assert r.y_m == math.cos(t)
    assert r.v_mps == 1.0
    assert r.w_radps == -1.0
    assert (r.v_dot, r.w_dot) == (0.0, 0.0)
    assert r.phi_rad == pytest.approx(-t, abs=1e-12)  # unwrapped: phi_d(0) = 0, decreasing
    # velocity of (sin t, cos t) is (cos t, -sin t)
    assert math.cos(r.phi_rad) == pytest.approx(math.cos(t), abs=1e-12)
    assert math.sin(r.phi_rad) == pytest.approx(-math.sin(t), abs=1e-12)


def test_paper_circle_starts_at_heading_zero() -> None:
    r = PAPER_CIRCLE.sample(0.0)
    assert (r.x_m, r.y_m, r.phi_rad) == (0.0, 1.0, 0.0)


def test_circle_geometry_general() -> None:
    c = Circle(radius_m=2.0, omega_radps=0.5, cx_m=1.0, cy_m=-3.0, phase_rad=1.2)
    for t in np.linspace(-5.0, 20.0, 101):
        r = c.sample(float(t))
        assert math.hypot(r.x_m - 1.0, r.y_m + 3.0) == pytest.approx(2.0, abs=1e-12)
        assert r.v_mps == pytest.approx(1.0)
        assert r.w_radps == 0.5
    start = c.sample(0.0)  # phase is the bearing clockwise from +y
    assert (start.x_m, start.y_m) == pytest.approx((1.0 + 2.0 * math.sin(1.2), -3.0 + 2.0 * math.cos(1.2)))


# --- analytic derivatives -------------------------------------------------------------------------


@pytest.mark.parametrize("traj", ANALYTIC, ids=lambda tr: repr(tr))
def test_derivatives_match_finite_differences_on_grid(traj: Trajectory) -> None:
    for t in np.linspace(-3.0, 25.0, 157):
        _check_derivatives(traj, float(t))


@settings(max_examples=200, deadline=None)
@given(
    idx=st.integers(0, len(ANALYTIC) - 1),
    t=st.floats(-50.0, 50.0, allow_nan=False),
)
def test_derivatives_match_finite_differences_hypothesis(idx: int, t: float) -> None:
    _check_derivatives(ANALYTIC[idx], t)


@settings(max_examples=100, deadline=None)
@given(
    a=st.floats(0.1, 10.0),
    period=st.floats(2.0, 100.0),
    phase=st.floats(-4.0, 4.0),
    t=st.floats(-20.0, 20.0),
)
def test_lemniscate_derivatives_any_parameters(a: float, period: float, phase: float, t: float) -> None:
    _check_derivatives(Lemniscate(a_m=a, period_s=period, phase_rad=phase), t)
    _check_derivatives(FigureEight(a_m=a, period_s=period), t)


@pytest.mark.parametrize("traj", [*ANALYTIC, _csv_wavy()], ids=lambda tr: repr(tr))
def test_heading_is_continuous(traj: Trajectory) -> None:
    ts = np.linspace(-1.0, 41.0, 20001)
    phis = np.array([traj.sample(float(t)).phi_rad for t in ts])
    assert np.max(np.abs(np.diff(phis))) < 0.05


def test_figure_eight_shape_and_speed_floor() -> None:
    f = FigureEight(a_m=2.0, period_s=20.0)
    k = 2 * math.pi / 20.0
    ts = np.linspace(0.0, 20.0, 4001)
    samples = [f.sample(float(t)) for t in ts]
    for t, r in zip(ts, samples, strict=True):
        assert r.x_m == pytest.approx(2.0 * math.sin(k * t), abs=1e-12)
        assert r.y_m == pytest.approx(math.sin(2 * k * t), abs=1e-12)
    speeds = [r.v_mps for r in samples]
    assert min(speeds) >= 2.0 * k * math.sqrt(7.0) / 4.0 - 1e-12
    assert min(speeds) == pytest.approx(2.0 * k * math.sqrt(7.0) / 4.0, rel=1e-4)
    assert samples[0].phi_rad == pytest.approx(math.pi / 4)
    assert samples[-1].phi_rad == pytest.approx(samples[0].phi_rad, abs=1e-9)  # no net winding


def test_lemniscate_shape_and_speed_floor() -> None:
    lem = Lemniscate(a_m=2.0, period_s=20.0)
    k = 2 * math.pi / 20.0
    r0 = lem.sample(0.0)
    assert (r0.x_m, r0.y_m) == pytest.approx((0.0, 0.0), abs=1e-12)  # default phase: the crossing
    for t in np.linspace(0.0, 20.0, 2001):
        r = lem.sample(float(t))
        # implicit form of the Bernoulli lemniscate: (x^2 + y^2)^2 = a^2 (x^2 - y^2)
        lhs = (r.x_m**2 + r.y_m**2) ** 2
        assert lhs == pytest.approx(4.0 * (r.x_m**2 - r.y_m**2), abs=1e-12)
        assert r.v_mps >= 2.0 * k / math.sqrt(2.0) - 1e-12
        s = k * t + math.pi / 2
        assert r.v_mps == pytest.approx(2.0 * k / math.sqrt(1.0 + math.sin(s) ** 2), rel=1e-12)


# --- validation and factory -----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("factory", "match"),
    [
        (lambda: Circle(radius_m=-1.0), "radius_m must be > 0, got -1"),
        (lambda: Circle(omega_radps=0.0), "omega_radps must be != 0"),
        (lambda: Circle(cx_m=math.nan), "cx_m must be finite"),
        (lambda: Line(vx_mps=0.0, vy_mps=0.0), "must not both be 0"),
        (lambda: Line(x0_m=math.inf), "x0_m must be finite"),
        (lambda: FigureEight(a_m=0.0), "a_m must be > 0"),
        (lambda: FigureEight(period_s=-2.0), "period_s must be > 0"),
        (lambda: Lemniscate(period_s=math.nan), "period_s must be finite"),
        (lambda: Lemniscate(a_m=-3.0), "a_m must be > 0"),
    ],
)
def test_constructor_validation(factory: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        factory()  # type: ignore[operator]


def test_make_trajectory_kinds_and_defaults() -> None:
    assert make_trajectory("line", {}) == PAPER_LINE
    assert make_trajectory("circle", {}) == PAPER_CIRCLE
    c = make_trajectory("circle", {"radius_m": 2, "omega_radps": 0.5})
    assert isinstance(c, Circle) and c.radius_m == 2.0 and c.omega_radps == 0.5
    f = make_trajectory("figure-eight", {"a_m": 1.5, "period_s": 12.0})
    assert isinstance(f, FigureEight) and f.sample(3.0) == FigureEight(1.5, 12.0).sample(3.0)
    lem = make_trajectory("lemniscate", {"phase_rad": 0.0})
    assert isinstance(lem, Lemniscate) and lem.name == "lemniscate"
    assert {make_trajectory(k, {}).name for k in ("line", "circle", "figure-eight", "lemniscate")} == {
        "line",
        "circle",
        "figure-eight",
        "lemniscate",
    }


def test_make_trajectory_errors() -> None:
    with pytest.raises(ValueError, match=r"unknown trajectory kind 'spiral'.*'circle'"):
        make_trajectory("spiral", {})
    with pytest.raises(ValueError, match=r"unknown parameter 'radius'.*'radius_m'.*'omega_radps'"):
        make_trajectory("circle", {"radius": 1.0})
    with pytest.raises(ValueError, match="unknown parameter '_phi'"):
        make_trajectory("line", {"_phi": 1.0})
    with pytest.raises(ValueError, match="radius_m must be > 0"):
        make_trajectory("circle", {"radius_m": 0.0})


# --- CSV spline -----------------------------------------------------------------------------------

CSV_TEXT = "t,x,y\n0,0,0\n1,1,0.5\n2,2,2\n3,2.5,3\n4,2,4\n"


def test_parse_csv_with_and_without_header_passes_through_points() -> None:
    with_header = parse_trajectory_csv(CSV_TEXT)
    without = parse_trajectory_csv("\n".join(CSV_TEXT.splitlines()[1:]), name="route")
    assert without.name == "route" and with_header.name == "csv"
    for line in CSV_TEXT.splitlines()[1:]:
        t, x, y = (float(c) for c in line.split(","))
        for traj in (with_header, without):
            r = traj.sample(t)
            assert (r.x_m, r.y_m) == pytest.approx((x, y), abs=1e-12)
    assert with_header.t_range == (0.0, 4.0)


def test_parse_csv_skips_blank_and_comment_lines() -> None:
    traj = parse_trajectory_csv("# route\n\n T , X , Y \n0,0,0\n\n1,1,1\n2,2,2\n# mid\n3,3,3\n")
    assert traj.sample(1.5).x_m == pytest.approx(1.5)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("t,x,y\n0,0,0\n1,1,1\n2,abc,2\n3,3,3\n", "line 4: expected numbers"),
        ("t,x,y\n0,0,0\n1,1\n2,2,2\n3,3,3\n", "line 3: expected 3 columns"),
        ("0,0,0\n1,1,1\n1,2,2\n3,3,3\n", "line 3: t must be strictly increasing"),
        ("0,0,0\n1,1,1\n0.5,2,2\n3,3,3\n", "line 3: t must be strictly increasing"),
        ("0,0,0\n1,1,1\n2,2,2\n\n3,nan,3\n", "line 5: values must be finite"),
        ("0,0,0\n1,1,1\n2,inf,2\n3,3,3\n", "line 3: values must be finite"),
        ("t,x,y\n0,0,0\n1,1,1\n2,2,2\n", "need at least 4 points, got 3"),
        ("t,x,y\nt,x,y\n0,0,0\n1,1,1\n2,2,2\n3,3,3\n", "line 2: expected numbers"),
        ("time,x,y\n0,0,0\n1,1,1\n2,2,2\n3,3,3\n", "line 1: expected numbers"),
    ],
)
def test_parse_csv_errors_name_the_line(text: str, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        parse_trajectory_csv(text)


def test_a_vanishing_time_step_is_refused() -> None:
    """Issue 10: steps of 1e-320 s gave a NaN reference; now refused with the line."""
    with pytest.raises(ValueError, match=r"line 3: t must increase by at least 1e-06 s"):
        parse_trajectory_csv("t,x,y\n0,0,0\n1e-320,1,1\n2e-320,2,2\n3e-320,3,3\n")


def test_from_points_validation() -> None:
    with pytest.raises(ValueError, match="equal lengths"):
        CsvTrajectory.from_points([0, 1, 2, 3], [0, 1, 2], [0, 1, 2, 3])
    with pytest.raises(ValueError, match="at least 4 points"):
        CsvTrajectory.from_points([0, 1, 2], [0, 1, 2], [0, 1, 2])
    with pytest.raises(ValueError, match=r"t must increase by at least 1e-06 s, got t\[2\]"):
        CsvTrajectory.from_points([0, 1, 1, 3], [0, 1, 2, 3], [0, 1, 2, 3])
    with pytest.raises(ValueError, match=r"y\[1\] must be finite"):
        CsvTrajectory.from_points([0, 1, 2, 3], [0, 1, 2, 3], [0, math.nan, 2, 3])


def test_spline_of_straight_line_is_exact() -> None:
    traj = CsvTrajectory.from_points([0.0, 1.0, 3.0, 4.0, 7.0], [0, 2, 6, 8, 14], [1, 0, -2, -3, -6])
    for t in np.linspace(0.0, 7.0, 71):
        r = traj.sample(float(t))
        assert (r.x_m, r.y_m) == pytest.approx((2 * t, 1 - t), abs=1e-12)
        assert r.v_mps == pytest.approx(math.sqrt(5.0), abs=1e-12)
        assert r.phi_rad == pytest.approx(math.atan2(-1.0, 2.0), abs=1e-12)
        assert (r.w_radps, r.v_dot, r.w_dot) == pytest.approx((0.0, 0.0, 0.0), abs=1e-10)


def test_spline_derivatives_between_knots() -> None:
    traj = _csv_wavy()
    for t in np.linspace(0.0, 10.0, 201):
        if abs(t / 0.5 - round(t / 0.5)) < 0.02:  # w_dot jumps at knots (piecewise-constant jerk)
            continue
        _check_derivatives(traj, float(t))


def test_spline_velocity_and_acceleration_continuous_at_knots() -> None:
    traj = _csv_wavy()
    eps = 1e-9
    for knot in np.linspace(0.5, 9.5, 19):
        a, b = traj.sample(float(knot) - eps), traj.sample(float(knot) + eps)
        assert b.v_mps == pytest.approx(a.v_mps, abs=1e-6)
        assert b.phi_rad == pytest.approx(a.phi_rad, abs=1e-6)
        assert b.w_radps == pytest.approx(a.w_radps, abs=1e-6)  # w depends on the acceleration
        assert b.v_dot == pytest.approx(a.v_dot, abs=1e-6)


def test_spline_holds_outside_its_range() -> None:
    traj = parse_trajectory_csv(CSV_TEXT)
    first, last = traj.sample(0.0), traj.sample(4.0)
    before, after = traj.sample(-5.0), traj.sample(100.0)
    assert (before.x_m, before.y_m, before.v_mps, before.w_radps) == (0.0, 0.0, 0.0, 0.0)
    assert before.phi_rad == pytest.approx(first.phi_rad)
    assert (after.x_m, after.y_m, after.v_mps, after.w_radps) == (2.0, 4.0, 0.0, 0.0)
    assert (after.v_dot, after.w_dot) == (0.0, 0.0)
    assert after.phi_rad == pytest.approx(last.phi_rad)
    assert last.v_mps > 0.0  # the spline itself still moves at its last knot


def test_spline_keeps_heading_when_stopped() -> None:
    # Robot stops at x = 1 (t in [1, 2]), then drives on: the knot heading is kept while v ~ 0.
    traj = CsvTrajectory.from_points([0, 1, 2, 3, 4], [0, 1, 1, 1, 1], [0, 0, 0, 0, 0])
    for t in np.linspace(-1.0, 5.0, 121):
        r = traj.sample(float(t))
        assert math.isfinite(r.phi_rad) and math.isfinite(r.w_radps) and math.isfinite(r.w_dot)
        assert r.w_radps == 0.0
    still = CsvTrajectory.from_points([0, 1, 2, 3], [5, 5, 5, 5], [1, 1, 1, 1])
    r = still.sample(1.5)
    assert (r.x_m, r.y_m, r.v_mps, r.phi_rad) == (5.0, 1.0, 0.0, 0.0)
