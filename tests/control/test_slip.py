"""Tests for wmr.control.slip: paper profile, bounds, analytic derivatives vs finite differences, CSV, factory."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from wmr.control.slip import (
    CsvSlip,
    NoSlip,
    PaperSlip,
    RandomSlip,
    ScaledSlip,
    SinusoidSlip,
    StepSlip,
    make_slip,
    parse_slip_csv,
)
from wmr.control.types import NO_SLIP, SlipProfile, SlipSample

H = 1e-6


def _check_derivative(profile: SlipProfile, t: float) -> None:
    a, s, b = profile.sample(t - H), profile.sample(t), profile.sample(t + H)
    fd = [(bv - av) / (2 * H) for av, bv in zip(a[:3], b[:3], strict=True)]
    assert list(s[3:]) == pytest.approx(fd, rel=1e-5, abs=1e-5)


STEP = StepSlip(t1_s=2.0, t2_s=5.0, u_mps=0.3, theta_r_radps=-1.2, theta_l_radps=0.8, ramp_s=0.5)
SMOOTH: list[SlipProfile] = [
    STEP,
    SinusoidSlip(freq_hz=0.7, u_amp=0.2, theta_r_amp=1.0, theta_l_amp=-0.5, u_offset=0.1, phase_rad=0.4),
    RandomSlip(seed=3, u_max=0.4, theta_max=1.5, bandwidth_hz=2.0),
    RandomSlip(seed=11, u_max=1.0, theta_max=0.2, bandwidth_hz=0.5, n_components=3),
    ScaledSlip(RandomSlip(seed=5, u_max=0.3, theta_max=0.3, bandwidth_hz=1.0), 2.5),
]


# --- paper and none -------------------------------------------------------------------------------


@pytest.mark.parametrize("t", [0.0, 0.1, 0.5, 1.0, 2.0, 7.5])
def test_paper_slip_matches_section_5(t: float) -> None:
    s = PaperSlip().sample(t)
    assert s.u_mps == pytest.approx(0.5 * math.exp(-t), rel=1e-14)
    assert s.theta_r_radps == pytest.approx(0.5 * math.exp(-3 * t) + 0.1 * math.exp(-t), rel=1e-14)
    assert s.theta_l_radps == pytest.approx(0.5 * math.exp(-3 * t) - 0.1 * math.exp(-t), rel=1e-14, abs=1e-16)
    assert s.u_dot == pytest.approx(-0.5 * math.exp(-t), rel=1e-14)
    assert s.theta_r_dot == pytest.approx(-1.5 * math.exp(-3 * t) - 0.1 * math.exp(-t), rel=1e-14)
    assert s.theta_l_dot == pytest.approx(-1.5 * math.exp(-3 * t) + 0.1 * math.exp(-t), rel=1e-14)


def test_paper_slip_initial_values_and_negative_time() -> None:
    assert PaperSlip().sample(0.0)[:3] == pytest.approx((0.5, 0.6, 0.4))
    assert PaperSlip().sample(-0.1) == NO_SLIP
    assert PaperSlip().sample(-100.0) == NO_SLIP


def test_paper_slip_derivatives_and_decay() -> None:
    for t in np.linspace(0.01, 10.0, 100):
        _check_derivative(PaperSlip(), float(t))
    assert max(abs(v) for v in PaperSlip().sample(20.0)) < 1e-8


def test_no_slip_is_zero() -> None:
    for t in (-1.0, 0.0, 3.0):
        assert NoSlip().sample(t) == NO_SLIP
    assert NoSlip().name == "none"


# --- derivatives of all smooth profiles -----------------------------------------------------------


@pytest.mark.parametrize("profile", SMOOTH, ids=lambda p: p.name)
def test_derivatives_match_finite_differences(profile: SlipProfile) -> None:
    for t in np.linspace(-2.0, 12.0, 281):
        _check_derivative(profile, float(t))


# --- step -----------------------------------------------------------------------------------------


def test_step_is_zero_outside_and_full_inside() -> None:
    full = (0.3, -1.2, 0.8)
    for t in np.linspace(-5.0, 1.5, 50).tolist() + np.linspace(5.5, 20.0, 50).tolist() + [1.5, 5.5]:
        assert STEP.sample(t) == NO_SLIP
    for t in np.linspace(2.0, 5.0, 61):
        s = STEP.sample(float(t))
        assert s[:3] == full and s[3:] == (0.0, 0.0, 0.0)
    edge = STEP.sample(1.75)  # middle of the rising edge: half value, steepest slope pi / (2 ramp)
    assert edge[:3] == pytest.approx((0.15, -0.6, 0.4))
    assert edge.u_dot == pytest.approx(0.3 * math.pi / (2 * 0.5))
    assert STEP.sample(5.25).u_dot == pytest.approx(-0.3 * math.pi / (2 * 0.5))


def test_step_edges_are_monotone_and_derivative_bounded() -> None:
    ts = np.linspace(1.4, 2.1, 701)
    u = [STEP.sample(float(t)).u_mps for t in ts]
    assert all(b >= a for a, b in itertools.pairwise(u))
    ts = np.linspace(4.9, 5.6, 701)
    u = [STEP.sample(float(t)).u_mps for t in ts]
    assert all(b <= a for a, b in itertools.pairwise(u))
    bound = math.pi / (2 * 0.5) * 1.2
    for t in np.linspace(0.0, 7.0, 1401):
        assert max(abs(v) for v in STEP.sample(float(t))[3:]) <= bound + 1e-12


def test_step_validation() -> None:
    with pytest.raises(ValueError, match="ramp_s must be > 0, got 0"):
        StepSlip(1.0, 2.0, 0.1, 0.1, 0.1, ramp_s=0.0)
    with pytest.raises(ValueError, match="t2_s must be >= t1_s"):
        StepSlip(3.0, 2.0, 0.1, 0.1, 0.1)
    with pytest.raises(ValueError, match="u_mps must be finite"):
        StepSlip(1.0, 2.0, math.nan, 0.1, 0.1)


# --- sinusoid -------------------------------------------------------------------------------------


def test_sinusoid_values() -> None:
    p = SinusoidSlip(freq_hz=0.5, u_amp=0.2, theta_r_amp=1.0, theta_l_amp=-1.0, theta_l_offset=0.3)
    for t in np.linspace(0.0, 4.0, 41):
        s = p.sample(float(t))
        sn = math.sin(math.pi * t)
        assert s[:3] == pytest.approx((0.2 * sn, sn, 0.3 - sn), abs=1e-12)
    assert p.sample(1.0).theta_r_dot == pytest.approx(-math.pi)
    with pytest.raises(ValueError, match="freq_hz must be > 0"):
        SinusoidSlip(freq_hz=0.0)
    with pytest.raises(ValueError, match="phase_rad must be finite"):
        SinusoidSlip(freq_hz=1.0, phase_rad=math.inf)


# --- random ---------------------------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32),
    u_max=st.floats(0.0, 5.0),
    theta_max=st.floats(0.0, 5.0),
    bw=st.floats(0.01, 20.0),
    n=st.integers(1, 16),
)
def test_random_slip_never_exceeds_bound(
    seed: int, u_max: float, theta_max: float, bw: float, n: int
) -> None:
    p = RandomSlip(seed=seed, u_max=u_max, theta_max=theta_max, bandwidth_hz=bw, n_components=n)
    rate_u, rate_t = 2 * math.pi * bw * u_max, 2 * math.pi * bw * theta_max
    for t in np.linspace(-50.0, 200.0, 501):
        s = p.sample(float(t))
        assert abs(s.u_mps) <= u_max
        assert abs(s.theta_r_radps) <= theta_max and abs(s.theta_l_radps) <= theta_max
        assert abs(s.u_dot) <= rate_u * (1 + 1e-12) + 1e-300  # subnormal bounds round
        assert max(abs(s.theta_r_dot), abs(s.theta_l_dot)) <= rate_t * (1 + 1e-12) + 1e-300


def test_random_slip_uses_its_range() -> None:
    # Not degenerate: over a long run the channels reach a good part of their bound and vary.
    p = RandomSlip(seed=1, u_max=0.5, theta_max=2.0, bandwidth_hz=1.0)
    samples = np.array([p.sample(float(t))[:3] for t in np.linspace(0.0, 500.0, 20001)])
    assert np.max(np.abs(samples[:, 0])) > 0.25
    assert np.max(np.abs(samples[:, 1:])) > 1.0
    assert np.std(samples[:, 1] - samples[:, 2]) > 0.1  # right and left are independent


def test_random_slip_is_deterministic_per_seed() -> None:
    ts = [0.0, 0.37, 1.5, 42.0]
    a = RandomSlip(seed=7, u_max=0.3, theta_max=1.0, bandwidth_hz=2.0)
    b = RandomSlip(seed=7, u_max=0.3, theta_max=1.0, bandwidth_hz=2.0)
    c = RandomSlip(seed=8, u_max=0.3, theta_max=1.0, bandwidth_hz=2.0)
    assert [a.sample(t) for t in ts] == [b.sample(t) for t in ts]
    assert [a.sample(t) for t in ts] != [c.sample(t) for t in ts]
    assert a == b and a != c


def test_random_slip_validation() -> None:
    with pytest.raises(ValueError, match=r"u_max must be >= 0, got -0\.1"):
        RandomSlip(seed=0, u_max=-0.1, theta_max=1.0, bandwidth_hz=1.0)
    with pytest.raises(ValueError, match="bandwidth_hz must be > 0"):
        RandomSlip(seed=0, u_max=0.1, theta_max=1.0, bandwidth_hz=0.0)
    with pytest.raises(ValueError, match="n_components must be >= 1"):
        RandomSlip(seed=0, u_max=0.1, theta_max=1.0, bandwidth_hz=1.0, n_components=0)
    with pytest.raises(ValueError, match="theta_max must be finite"):
        RandomSlip(seed=0, u_max=0.1, theta_max=math.inf, bandwidth_hz=1.0)


# --- scaled ---------------------------------------------------------------------------------------


def test_scaled_slip_multiplies_everything() -> None:
    scaled = ScaledSlip(PaperSlip(), 2.0)
    for t in (0.0, 0.5, 3.0):
        assert scaled.sample(t) == pytest.approx([2.0 * v for v in PaperSlip().sample(t)])
    assert scaled.name == "paper*2"
    assert ScaledSlip(PaperSlip(), 0.0).sample(1.0) == NO_SLIP
    with pytest.raises(ValueError, match="factor must be finite"):
        ScaledSlip(PaperSlip(), math.nan)


# --- CSV ------------------------------------------------------------------------------------------

SLIP_CSV = "t,u,theta_r,theta_l\n0,0,0,0\n1,0.2,1.0,-1.0\n3,0.2,0.0,-1.0\n4,0,0,0\n"


def test_csv_slip_interpolates_linearly_with_slope_derivative() -> None:
    p = parse_slip_csv(SLIP_CSV)
    assert p.sample(0.5) == pytest.approx((0.1, 0.5, -0.5, 0.2, 1.0, -1.0))
    assert p.sample(2.0) == pytest.approx((0.2, 0.5, -1.0, 0.0, -0.5, 0.0))
    assert p.sample(3.5) == pytest.approx((0.1, 0.0, -0.5, -0.2, 0.0, 1.0))
    assert p.sample(1.0)[:3] == pytest.approx((0.2, 1.0, -1.0))  # passes through the knots
    assert p.sample(4.0)[:3] == pytest.approx((0.0, 0.0, 0.0))
    assert p.sample(-0.01) == NO_SLIP and p.sample(4.01) == NO_SLIP
    headerless = parse_slip_csv("\n".join(SLIP_CSV.splitlines()[1:]), name="log")
    assert headerless.name == "log" and headerless.sample(2.5) == p.sample(2.5)


def test_csv_slip_from_arrays() -> None:
    t = np.linspace(0.0, 1.0, 11)
    p = CsvSlip.from_points(t, 2 * t, -t, np.zeros_like(t))
    assert p.sample(0.55) == pytest.approx((1.1, -0.55, 0.0, 2.0, -1.0, 0.0))
    with pytest.raises(ValueError, match="equal lengths"):
        CsvSlip.from_points([0, 1], [0, 1], [0], [0, 1])
    with pytest.raises(ValueError, match="at least 2 points"):
        CsvSlip.from_points([0], [0], [0], [0])
    with pytest.raises(ValueError, match=r"t must increase by at least 1e-06 s, got t\[1\]"):
        CsvSlip.from_points([0, 0], [0, 1], [0, 1], [0, 1])


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("t,u,theta_r,theta_l\n0,0,0,0\n1,x,0,0\n", "line 3: expected numbers"),
        ("0,0,0,0\n1,0,0\n", "line 2: expected 4 columns"),
        ("0,0,0,0\n\n2,0,0,0\n2,1,1,1\n", "line 4: t must increase by at least 1e-06 s"),
        ("0,0,0,0\n1,nan,0,0\n", "line 2: values must be finite"),
        ("t,u,theta_r,theta_l\n0,0,0,0\n", "need at least 2 points, got 1"),
        ("t,u,tr,tl\n0,0,0,0\n1,0,0,0\n", "line 1: expected numbers"),
    ],
)
def test_parse_slip_csv_errors_name_the_line(text: str, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        parse_slip_csv(text)


# --- factory --------------------------------------------------------------------------------------


def test_make_slip_kinds() -> None:
    assert make_slip("paper", {}) == PaperSlip()
    assert make_slip("none", {}).sample(1.0) == NO_SLIP
    step = make_slip(
        "step",
        {"t1_s": 2.0, "t2_s": 5.0, "u_mps": 0.3, "theta_r_radps": -1.2, "theta_l_radps": 0.8, "ramp_s": 0.5},
    )
    assert step == STEP
    sin = make_slip("sinusoid", {"freq_hz": 1.0, "u_amp": 0.5})
    assert isinstance(sin, SinusoidSlip) and sin.sample(0.25).u_mps == pytest.approx(0.5)
    rnd = make_slip(
        "random", {"seed": 4.0, "u_max": 0.2, "theta_max": 1.0, "bandwidth_hz": 1.0, "n_components": 5}
    )
    assert isinstance(rnd, RandomSlip) and rnd.seed == 4 and isinstance(rnd.seed, int)
    assert rnd.sample(1.0) == RandomSlip(4, 0.2, 1.0, 1.0, 5).sample(1.0)


def test_make_slip_errors() -> None:
    with pytest.raises(ValueError, match=r"unknown slip kind 'ice'.*'paper'"):
        make_slip("ice", {})
    with pytest.raises(ValueError, match=r"unknown parameter 'amp' for slip 'sinusoid'.*'u_amp'"):
        make_slip("sinusoid", {"freq_hz": 1.0, "amp": 1.0})
    with pytest.raises(ValueError, match=r"unknown parameter 'scale' for slip 'paper', allowed: \[\]"):
        make_slip("paper", {"scale": 2.0})
    with pytest.raises(ValueError, match=r"missing parameters \['t2_s', 'theta_l_radps'\]"):
        make_slip("step", {"t1_s": 1.0, "u_mps": 0.1, "theta_r_radps": 0.1})
    with pytest.raises(ValueError, match=r"seed must be an integer, got 1\.5"):
        make_slip("random", {"seed": 1.5, "u_max": 0.2, "theta_max": 1.0, "bandwidth_hz": 1.0})
    with pytest.raises(ValueError, match="bandwidth_hz must be > 0"):
        make_slip("random", {"seed": 1, "u_max": 0.2, "theta_max": 1.0, "bandwidth_hz": -1.0})


def test_all_profiles_return_slip_samples() -> None:
    for p in [*SMOOTH, PaperSlip(), NoSlip(), parse_slip_csv(SLIP_CSV)]:
        s = p.sample(1.0)
        assert isinstance(s, SlipSample) and all(math.isfinite(v) for v in s)
