"""Tests for wmr.control.eso on a first-order channel y_dot = g(t) + D(t) with g known, D to estimate.

The observer is driven as the controller drives it: once per period dt with the new measurement y_k and
the known input over the period that just ended (here the exact interval mean of g, as for a torque held
by a drive). Bounds are derived from the observer's double pole at -w_o:
- constant D: the error decays like (1 + w_o t) e^{-w_o t}, below 1 % of D after 10 / w_o;
- D varying: D_hat = w_o^2 / (s + w_o)^2 D, so the lag error is about 2 |dD/dt| / w_o;
- white noise of std sigma on y: var(D_hat) = sigma^2 dt w_o^3 / 4 (integral of |w_o^2 s / (s + w_o)^2|^2).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from wmr.control.eso import Eso, FalEso, LinearEso, ObserverUnstable, fal, make_eso

G_AMP, G_FREQ = 1.0, 2.0


def _g_integral(t: float) -> float:
    """Antiderivative of the known input g(t) = G_AMP sin(G_FREQ t)."""
    return -G_AMP * math.cos(G_FREQ * t) / G_FREQ


def run_channel(
    eso: Eso,
    d_integral: Callable[[float], float],
    d_value: Callable[[float], float],
    dt: float,
    duration: float,
    noise: float = 0.0,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Simulate y_dot = g + D exactly; return the sample times and the estimation error D_hat - D."""
    rng = np.random.default_rng(seed)
    n = round(duration / dt)
    y0 = 0.0
    eso.reset(y0)
    times = np.empty(n)
    errors = np.empty(n)
    for k in range(n):
        t0, t1 = k * dt, (k + 1) * dt
        y1 = y0 + (_g_integral(t1) - _g_integral(0.0)) + (d_integral(t1) - d_integral(0.0))
        g_mean = (_g_integral(t1) - _g_integral(t0)) / dt
        y_meas = y1 + (noise * rng.standard_normal() if noise else 0.0)
        d_hat = eso.update(y_meas, g_mean, dt)
        times[k] = t1
        errors[k] = d_hat - d_value(t1)
    return times, errors


def constant(d: float) -> tuple[Callable[[float], float], Callable[[float], float]]:
    return (lambda t: d * t), (lambda t: d)


def make(kind: str, w_o: float) -> Eso:
    return LinearEso(w_o) if kind == "linear" else FalEso(w_o)


KINDS = ["linear", "fal"]


# --- constant disturbance -------------------------------------------------------------------------


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize(("w_o", "d"), [(20.0, 1.0), (40.0, -2.0), (10.0, 0.5)])
def test_constant_disturbance_converges(kind: str, w_o: float, d: float) -> None:
    dt = 0.001
    t, err = run_channel(make(kind, w_o), *constant(d), dt=dt, duration=max(2.0, 20.0 / w_o))
    settle = 10.0 / w_o
    assert abs(err[0]) > 0.5 * abs(d) * 0.9  # starts from D_hat = 0: really had to converge
    after = np.abs(err[t >= settle])
    assert after.max() < 0.01 * abs(d)
    # Before ~2 / w_o it is still far off (no magic: the bandwidth sets the speed).
    assert np.abs(err[t <= 1.0 / w_o]).min() > 0.2 * abs(d)


# --- slowly varying disturbance -------------------------------------------------------------------


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("w_o", [10.0, 20.0, 40.0])
def test_slowly_varying_disturbance_tracking_bound(kind: str, w_o: float) -> None:
    amp, freq = 0.5, 0.5
    d_int = lambda t: -amp * math.cos(freq * t) / freq  # noqa: E731
    d_val = lambda t: amp * math.sin(freq * t)  # noqa: E731
    t, err = run_channel(make(kind, w_o), d_int, d_val, dt=0.001, duration=15.0)
    max_d_dot = amp * freq
    lag_bound = 2.0 * max_d_dot / w_o
    steady = np.abs(err[t >= 10.0 / w_o])
    assert steady.max() < 1.2 * lag_bound + 0.003
    # And the bound is not vacuous: the lag is really there, of the predicted size.
    assert steady.max() > 0.7 * lag_bound


# --- measurement noise ----------------------------------------------------------------------------


@pytest.mark.parametrize("kind", KINDS)
def test_measurement_noise_bounded_and_grows_with_bandwidth(kind: str) -> None:
    sigma, dt, d = 0.01, 0.001, 1.0
    stds = {}
    for w_o in (10.0, 40.0):
        t, err = run_channel(make(kind, w_o), *constant(d), dt=dt, duration=8.0, noise=sigma, seed=7)
        e = err[t >= 1.5]
        predicted_std = sigma * math.sqrt(dt * w_o**3 / 4.0)  # 0.005 at w_o = 10, 0.04 at w_o = 40
        assert abs(float(np.mean(e))) < 0.5 * predicted_std + 0.002  # unbiased
        assert float(np.std(e)) < 1.5 * predicted_std
        assert np.abs(e).max() < 6.0 * predicted_std + 0.002
        stds[w_o] = float(np.std(e))
    # 4x the bandwidth: about 4^1.5 = 8x the noise in D_hat.
    assert stds[40.0] > 4.0 * stds[10.0]


# --- discretisation -------------------------------------------------------------------------------


def test_linear_eso_stable_where_forward_euler_diverges() -> None:
    """w_o dt = 5: forward Euler's error pole 1 - w_o dt = -4 diverges; the discrete design does not."""
    w_o, dt, d = 50.0, 0.1, 1.0
    # Forward Euler of the same observer blows up.
    z1 = z2 = y = 0.0
    for _ in range(50):
        y += d * dt
        e = z1 - y
        z1, z2 = z1 + dt * (z2 - 2 * w_o * e), z2 - dt * w_o * w_o * e
    assert abs(z2) > 1e10
    eso = LinearEso(w_o)
    eso.reset(0.0)
    y = 0.0
    history = []
    for _ in range(100):
        y += d * dt
        history.append(eso.update(y, 0.0, dt))
    h = np.array(history)
    assert np.all(np.isfinite(h))
    assert np.abs(h).max() < 10.0 * d
    assert abs(h[-1] - h[-2]) < 1e-9  # settled to a fixed point
    assert abs(eso.z1 - y) < 0.1


@pytest.mark.parametrize(("w_o", "dt"), [(50.0, 0.1), (20.0, 0.05), (20.0, 0.001)])
@pytest.mark.parametrize("g", [0.0, 1.0, -2.0])
def test_linear_eso_unbiased_at_any_period(w_o: float, dt: float, g: float) -> None:
    """Regression: the first LinearEso ("exact ZOH" of the continuous observer, y held over the period)
    settled at D_hat = D - (g + D) beta(w_o dt), beta ~ (w_o dt)^2 / 12, 0.08 at w_o dt = 1, 0.83 at 5.
    The discrete current-estimator design recovers a constant D exactly, whatever g and dt."""
    d = 1.0
    eso = LinearEso(w_o)
    eso.reset(0.0)
    y = 0.0
    d_hat = 0.0
    for _ in range(round(max(2.0, 30.0 / w_o) / dt)):
        y += (g + d) * dt
        d_hat = eso.update(y, g, dt)
    assert d_hat == pytest.approx(d, abs=1e-6)
    assert eso.z1 == pytest.approx(y, abs=1e-6)


@pytest.mark.parametrize(("w_o", "dt"), [(20.0, 0.001), (20.0, 0.05), (50.0, 0.1)])
def test_linear_eso_error_has_double_pole_at_exp_minus_w_dt(w_o: float, dt: float) -> None:
    """Noise-free constant D: the error obeys e[k+2] - 2 p e[k+1] + p^2 e[k] = 0 with p = e^{-w_o dt}."""
    p = math.exp(-w_o * dt)
    d = 1.0
    eso = LinearEso(w_o)
    eso.reset(0.0)
    y = 0.0
    errs = []
    for _ in range(12):
        y += (0.5 + d) * dt
        errs.append(eso.update(y, 0.5, dt) - d)
    e = np.array(errs)
    residual = e[2:] - 2.0 * p * e[1:-1] + p * p * e[:-2]
    assert np.abs(residual).max() < 1e-12
    assert abs(e[0]) > 1e-3  # a real transient to check


def test_linear_eso_rediscretises_on_new_dt() -> None:
    a, b = LinearEso(20.0), LinearEso(20.0)
    a.reset(0.0)
    b.reset(0.0)
    a.update(0.01, 0.0, 0.001)
    a.update(0.03, 0.0, 0.002)
    b.update(0.01, 0.0, 0.001)
    fresh = LinearEso(20.0)
    fresh.reset(b.z1, b.z2)
    fresh.update(0.03, 0.0, 0.002)
    assert (a.z1, a.z2) == pytest.approx((fresh.z1, fresh.z2), rel=1e-12, abs=1e-15)


# --- fal() and stability limit --------------------------------------------------------------------


@pytest.mark.parametrize(("w_o", "dt"), [(20.0, 0.05), (20.0, 0.1), (100.0, 0.011), (1.0, 1.0)])
def test_fal_eso_refuses_unstable_period(w_o: float, dt: float) -> None:
    eso = FalEso(w_o)
    eso.reset(0.25, 0.5)
    with pytest.raises(ObserverUnstable) as info:
        eso.update(0.3, 0.0, dt)
    assert isinstance(info.value, ValueError)
    msg = str(info.value)
    assert f"bandwidth {w_o:g}" in msg
    assert f"dt = {dt:g}" in msg
    assert (eso.z1, eso.z2) == (0.25, 0.5)  # refused before touching the state
    with pytest.raises(ObserverUnstable):
        eso.check_stable(dt)


@pytest.mark.parametrize("dt", [0.0, -0.001, math.nan, math.inf])
def test_fal_eso_refuses_bad_dt(dt: float) -> None:
    with pytest.raises(ObserverUnstable):
        FalEso(20.0).check_stable(dt)


def test_fal_eso_accepts_period_just_below_limit() -> None:
    eso = FalEso(20.0)
    eso.check_stable(0.0499)
    eso.reset(0.0)
    assert math.isfinite(eso.update(0.01, 0.0, 0.0499))


@given(
    alpha=st.floats(0.05, 1.0),
    sigma=st.floats(1e-4, 1.0),
    e=st.floats(-10.0, 10.0, allow_nan=False),
)
def test_fal_is_odd(alpha: float, sigma: float, e: float) -> None:
    assert fal(-e, alpha, sigma) == -fal(e, alpha, sigma)


@given(alpha=st.floats(0.05, 1.0), sigma=st.floats(1e-4, 1.0))
def test_fal_continuous_at_sigma(alpha: float, sigma: float) -> None:
    at = fal(sigma, alpha, sigma)
    assert at == pytest.approx(sigma**alpha, rel=1e-12)
    eps = 1e-9 * sigma
    assert fal(sigma - eps, alpha, sigma) == pytest.approx(at, rel=1e-7)
    assert fal(sigma + eps, alpha, sigma) == pytest.approx(at, rel=1e-7)
    assert fal(-sigma - eps, alpha, sigma) == pytest.approx(-at, rel=1e-7)


def test_fal_values() -> None:
    assert fal(0.0, 0.5, 0.01) == 0.0
    assert fal(0.005, 0.5, 0.01) == pytest.approx(0.005 / 0.1)  # linear zone: e / sigma^(1 - alpha)
    assert fal(4.0, 0.5, 0.01) == pytest.approx(2.0)  # |e|^alpha
    assert fal(-4.0, 0.5, 0.01) == pytest.approx(-2.0)
    assert fal(3.0, 1.0, 0.01) == 3.0  # alpha = 1 is linear


# --- construction, reset, factory -----------------------------------------------------------------


@pytest.mark.parametrize("kind", KINDS)
def test_reset_sets_state(kind: str) -> None:
    eso = make(kind, 20.0)
    eso.reset(0.1)
    eso.update(0.2, 1.0, 0.001)
    eso.reset(1.2, -0.4)
    assert (eso.z1, eso.z2) == (1.2, -0.4)
    eso.reset(0.7)
    assert (eso.z1, eso.z2) == (0.7, 0.0)


@pytest.mark.parametrize("w_o", [0.0, -1.0, math.nan, math.inf])
def test_bandwidth_validation(w_o: float) -> None:
    with pytest.raises(ValueError, match="bandwidth"):
        LinearEso(w_o)
    with pytest.raises(ValueError, match="bandwidth"):
        FalEso(w_o)


@pytest.mark.parametrize(
    ("alpha", "sigma"), [(0.0, 0.01), (1.5, 0.01), (-0.5, 0.01), (0.5, 0.0), (0.5, -1.0)]
)
def test_fal_eso_shape_validation(alpha: float, sigma: float) -> None:
    with pytest.raises(ValueError):
        FalEso(20.0, alpha, sigma)


def test_make_eso() -> None:
    lin = make_eso("linear", 15.0)
    assert isinstance(lin, LinearEso)
    assert lin.bandwidth_radps == 15.0
    f = make_eso("fal", 15.0, alpha=0.7, sigma=0.02)
    assert isinstance(f, FalEso)
    assert (f.bandwidth_radps, f.alpha, f.sigma) == (15.0, 0.7, 0.02)
    assert f.beta1 == 30.0
    assert f.beta2 == pytest.approx(225.0 * 0.02**0.3)
    for bad in ("Linear", "nonlinear", ""):
        with pytest.raises(ValueError, match="observer kind"):
            make_eso(bad, 15.0)
