"""Tests for wmr.control.estimator on synthetic sensors built from the plant.

The robot (wmr.control.plant.Plant, the paper's dynamics with skid and slip) is driven in closed loop by
ASMC using its TRUE pose, from rest at the origin; the estimator only listens. Sensors, at the runtime's
500 Hz loop:
- encoders: zeta = (v, w) from the wheel-angle increments over the last tick, as an encoder gives it,
  plus white noise (1 mm/s, 0.005 rad/s);
- gyro, 200 Hz: the mean true yaw rate since the previous sample + 0.01 rad/s bias + N(0, 0.002);
- StarGazer, 10 Hz: true pose of P + N(0, 1 cm) / N(0, 0.01 rad), delivered 50 ms late with
  t_meas = capture time.
Each closed-loop run is simulated once per module; the estimator scenarios replay its sensor log.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest
from wmr.control.asmc import AsmcController
from wmr.control.estimator import EstimatorSettings, PoseEstimator, wrap_angle
from wmr.control.params import PAPER_ROBOT, PlantParams
from wmr.control.plant import Plant
from wmr.control.slip import PaperSlip, StepSlip
from wmr.control.trajectories import PAPER_CIRCLE, Line
from wmr.control.types import Measurement, SlipProfile, Trajectory

DT = 0.002  # 500 Hz loop
GYRO_HZ = 200.0
GYRO_BIAS = 0.01
FIX_EVERY = 50  # ticks: 10 Hz
FIX_DELAY = 25  # ticks: 50 ms
R_WHEEL = PAPER_ROBOT.wheel_radius_m
B_HALF = PAPER_ROBOT.half_track_m


@dataclass
class Run:
    """Truth and sensor log of one closed-loop run (one row per tick)."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    phi: np.ndarray
    delta_v: np.ndarray  # encoder v - true forward velocity
    u: np.ndarray  # true lateral skid velocity
    v_enc: list[float] = field(default_factory=list)
    w_enc: list[float] = field(default_factory=list)
    gyro: list[float | None] = field(default_factory=list)
    fix: list[tuple[float, float, float]] = field(default_factory=list)  # noisy pose, every tick


def closed_loop(traj: Trajectory, slip: SlipProfile, duration_s: float, seed: int = 1) -> Run:
    plant = Plant(PlantParams(PAPER_ROBOT), slip)
    plant.reset(0.0, 0.0, 0.0)
    ctl = AsmcController()
    ctl.reset()
    n = round(duration_s / DT)
    rows = []
    for k in range(n + 1):
        st = plant.state()
        m = Measurement(st.x_p_m, st.y_p_m, st.phi_rad, st.v_mps, st.w_radps)
        cmd, _ = ctl.update(m, traj.sample(st.t_s), DT)
        ctl.applied(cmd.right_nm, cmd.left_nm)
        rows.append((st.t_s, st.x_p_m, st.y_p_m, st.phi_rad, st.psi_r_rad, st.psi_l_rad,
                     st.v_mps, st.w_radps, st.forward_mps, st.lateral_mps, st.yaw_rate_radps))  # fmt: skip
        if k < n:
            plant.step(cmd.right_nm, cmd.left_nm, DT)
    a = np.array(rows)
    t, x, y, phi, psr, psl, v, w, fwd, lat, yr = a.T
    run = Run(t, x, y, phi, v - fwd, lat)
    rng = np.random.default_rng(seed)
    dpr, dpl = np.diff(psr, prepend=psr[0]), np.diff(psl, prepend=psl[0])
    v_enc = R_WHEEL * (dpr + dpl) / (2.0 * DT) + rng.normal(0.0, 0.001, t.size)
    w_enc = R_WHEEL * (dpr - dpl) / (2.0 * B_HALF * DT) + rng.normal(0.0, 0.005, t.size)
    v_enc[0], w_enc[0] = v[0], w[0]
    run.v_enc, run.w_enc = v_enc.tolist(), w_enc.tolist()
    slot = np.floor(t * GYRO_HZ + 1e-9)
    last = 0
    for k in range(t.size):
        if k == 0 or slot[k] > slot[k - 1]:
            rate = yr[0] if k == 0 else (phi[k] - phi[last]) / (t[k] - t[last])
            run.gyro.append(float(rate + GYRO_BIAS + rng.normal(0.0, 0.002)))
            last = k
        else:
            run.gyro.append(None)
    fx = x + rng.normal(0.0, 0.01, t.size)
    fy = y + rng.normal(0.0, 0.01, t.size)
    fyaw = phi + rng.normal(0.0, 0.01, t.size)
    run.fix = [(float(a), float(b), wrap_angle(float(c))) for a, b, c in zip(fx, fy, fyaw, strict=True)]
    return run


# A fix, as delivered: (measurement time, x, y, yaw) or None (dead zone).
FixHook = Callable[[int, float, tuple[float, float, float]], tuple[float, float, float] | None]


@dataclass
class Result:
    est: PoseEstimator
    state: np.ndarray  # n x 6
    cov: np.ndarray  # n x 6 (diagonal)
    accepted: dict[float, bool]  # t_meas -> update_fix result
    out: np.ndarray  # n x 3: pose() (the smoothed output the controller sees)

    def pos_error(self, run: Run) -> np.ndarray:
        err: np.ndarray = np.hypot(self.state[:, 0] - run.x, self.state[:, 1] - run.y)
        return err


def replay(
    run: Run,
    settings: EstimatorSettings | None = None,
    fix_hook: FixHook | None = None,
    delay: int = FIX_DELAY,
    n: int | None = None,
) -> Result:
    """Feed the estimator tick by tick: predict, then the fix delivered this tick (if any)."""
    t = run.t.tolist()
    n = len(t) if n is None else n
    est = PoseEstimator(settings)
    est.reset(0.0, 0.0, 0.0, t[0])
    state = np.zeros((n, 6))
    cov = np.zeros((n, 6))
    accepted: dict[float, bool] = {}
    out = np.zeros((n, 3))
    for k in range(n):
        est.predict(t[k], run.v_enc[k], run.w_enc[k], run.gyro[k])
        j = k - delay
        if j >= 0 and j % FIX_EVERY == 0:
            z = run.fix[j] if fix_hook is None else fix_hook(j, t[j], run.fix[j])
            if z is not None:
                accepted[t[j]] = est.update_fix(t[j], *z)
        state[k] = est.state()
        cov[k] = est.covariance_diag()
        out[k] = est.pose()
    return Result(est, state, cov, accepted, out)


def rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(a))))


@pytest.fixture(scope="module")
def circle() -> Run:
    """The paper's circle under the paper's slip, 20 s, ASMC on the true pose from rest at the origin."""
    return closed_loop(PAPER_CIRCLE, PaperSlip(), 20.0)


@pytest.fixture(scope="module")
def circle_result(circle: Run) -> Result:
    return replay(circle)


@pytest.fixture(scope="module")
def icy_line() -> Run:
    """A 1 m/s line with sustained slip from 2 s: delta_v = 0.105 m/s, delta_w = 0.075 rad/s, u = 0.1 m/s."""
    return closed_loop(Line(1.0, 0.0), StepSlip(2.0, 20.0, 0.1, 2.0, 1.5, ramp_s=0.2), 10.0, seed=2)


# --------------------------------------------------------------------------- accuracy


def test_position_rms_on_paper_circle_within_2cm(circle: Run, circle_result: Result) -> None:
    err = circle_result.pos_error(circle)
    assert rms(err) <= 0.02  # measured 0.0105 m (docs/estimation.md)
    assert rms(err[circle.t >= 2.0]) <= 0.012  # after the start-up skid (u = 0.5 m/s at t = 0)
    yaw_err = np.array([wrap_angle(a) for a in circle_result.state[:, 2] - circle.phi])
    assert rms(yaw_err) <= 0.01
    est = circle_result.est
    assert est.fixes_rejected == 0 and est.relocalisations == 0
    assert est.fixes_accepted == len(circle_result.accepted) == 200
    assert est.encoder_yaw_ticks == 0  # the gyro sample is held between its 200 Hz samples


def test_gyro_bias_converges(circle: Run, circle_result: Result) -> None:
    bias = circle_result.state[:, 3]
    assert np.all(np.abs(bias[circle.t >= 10.0] - GYRO_BIAS) <= 0.003)
    assert abs(circle_result.est.gyro_bias - GYRO_BIAS) <= 0.001


def test_slip_states_track_paper_slip(circle: Run, circle_result: Result) -> None:
    late = circle.t >= 2.0
    s = circle_result.state
    assert rms(s[late, 5] - circle.u[late]) <= 0.03
    assert rms(s[late, 4] - circle.delta_v[late]) <= 0.02
    # u = 0.5 e^-t: the estimate follows it down, lagging (a random walk has no decay rate): measured
    # mean error 0.068 m/s over [1, 2) s, 0.026 over [2, 4), 0.002 over [4, 20).
    k1 = round(1.0 / DT)
    assert 0.1 < s[k1, 5] < circle.u[k1] + 0.1
    for (a, b), tol in (((2.0, 4.0), 0.04), ((4.0, 20.0), 0.01)):
        m = (circle.t >= a) & (circle.t < b)
        assert abs(np.mean(s[m, 5] - circle.u[m])) <= tol
        assert abs(np.mean(s[m, 4] - circle.delta_v[m])) <= tol


def test_slip_states_track_sustained_slip_and_bound_dead_zone_drift(icy_line: Run) -> None:
    run = icy_line
    dead = (5.0, 8.0)

    def hook(j: int, t_meas: float, z: tuple[float, float, float]) -> tuple[float, float, float] | None:
        return None if dead[0] <= t_meas < dead[1] else z

    res = replay(run, fix_hook=hook)
    s, t = res.state, run.t
    plateau = (t >= 3.0) & (t < dead[0])
    assert rms(s[plateau, 4] - run.delta_v[plateau]) <= 0.02
    assert rms(s[plateau, 5] - run.u[plateau]) <= 0.02
    assert abs(np.mean(s[plateau, 4]) - 0.105) <= 0.02 and abs(np.mean(s[plateau, 5]) - 0.1) <= 0.02

    err = res.pos_error(run)
    before = err[(t >= 3.0) & (t < dead[0])]
    in_dead = (t >= dead[0]) & (t < dead[1] + 0.05)  # the first fix after it arrives 50 ms late
    std = np.sqrt(res.cov[:, 0])
    # The error grows (and the filter knows it), but the slip estimates bound the drift.
    assert err[in_dead].max() < 0.15
    assert err[in_dead].max() > 2.0 * rms(before)
    assert std[in_dead].max() > 3.0 * std[(t >= 3.0) & (t < dead[0])].max()
    # Recovered within 1 s after the fixes return (the first one is delivered at dead[1] + 50 ms).
    after = t >= dead[1] + 0.05 + 1.0
    assert err[after].max() <= 0.03
    assert all(ok for tm, ok in res.accepted.items() if tm >= dead[1])  # the wider gate takes them
    # A genuine fix may fail the 99.9 % gate now and then (here once, at 3 s); no re-localisation.
    assert res.est.fixes_rejected <= 2 and res.est.relocalisations == 0
    h = res.est.health(float(t[-1]))
    assert h.ok and h.fix_fresh

    # Without slip states (pinned at 0, pose noise raised instead, as a plain odometry EKF is tuned)
    # the same dead zone drifts far more: the slip the encoders cannot see.
    plain = EstimatorSettings(
        position_noise=0.1,
        v_slip_walk=1e-9,
        u_skid_walk=1e-9,
        initial_v_slip_std=1e-9,
        initial_u_skid_std=1e-9,
    )
    err_plain = replay(run, plain, fix_hook=hook).pos_error(run)
    assert err_plain[in_dead].max() > 0.3


def test_health_reports_dead_zone(icy_line: Run) -> None:
    est = PoseEstimator()
    assert not est.health(0.0).ok and not est.initialised
    res = replay(icy_line, fix_hook=lambda j, t, z: None if t >= 5.0 else z, n=round(6.0 / DT) + 1)
    h = res.est.health(6.0, max_fix_age_s=0.5)
    assert h.initialised and not h.fix_fresh and not h.ok
    assert h.fix_age_s == pytest.approx(6.0 - 4.9)
    assert res.est.last_fix_age(6.0) == pytest.approx(1.1)


# --------------------------------------------------------------------------- robustness


def test_outlier_fix_is_rejected_and_pose_does_not_jump(circle: Run, circle_result: Result) -> None:
    j_out = round(10.0 / DT)  # the fix captured at t = 10 s is 1 m off in x

    def outlier(j: int, t_meas: float, z: tuple[float, float, float]) -> tuple[float, float, float]:
        return (z[0] + 1.0, z[1], z[2]) if j == j_out else z

    def dropped(j: int, t_meas: float, z: tuple[float, float, float]) -> tuple[float, float, float] | None:
        return None if j == j_out else z

    res = replay(circle, fix_hook=outlier)
    t_out = float(circle.t[j_out])
    assert res.accepted[t_out] is False
    assert res.est.fixes_rejected == 1 and res.est.relocalisations == 0
    assert res.est.fixes_accepted == 199 and res.est.slip_inflations == 0
    # A rejected fix leaves no trace: the run equals the one where that fix never came.
    assert np.array_equal(res.state, replay(circle, fix_hook=dropped).state)
    # The pose does not jump (2 mm of motion per tick at 1 m/s, plus the normal fix corrections).
    near = np.abs(circle.t - t_out) <= 0.5
    steps = np.hypot(np.diff(res.state[:, 0]), np.diff(res.state[:, 1]))
    assert steps[near[1:]].max() < 0.01
    assert res.pos_error(circle)[near].max() < 0.03
    assert rms(res.pos_error(circle)) <= 0.02


def test_outlier_diagnostics() -> None:
    est = PoseEstimator()
    est.reset(0.0, 0.0, 0.0, 0.0)
    for k in range(1, 51):
        est.predict(k * DT, 0.0, 0.0, GYRO_BIAS)
    assert est.update_fix(0.1, 0.002, -0.001, 0.001)  # on time: applied and landed at once
    assert est.last_innovation_m == pytest.approx(math.hypot(0.002, 0.001))
    assert not est.catching_up
    before = est.pose()
    assert not est.update_fix(0.08, 1.0, 0.0, 0.0)
    assert est.last_innovation_m == pytest.approx(1.0, abs=0.01)
    assert est.last_mahalanobis2 > est.settings.gate_chi2
    assert est.pose() == before
    assert est.reject_streak == 1 and est.health(0.1).reject_streak == 1


def test_relocalisation_after_kidnap(circle: Run, circle_result: Result) -> None:
    """At 12 s the robot is carried 2 m away and turned by 0.5 rad: every later true pose is the rigid
    image of the recorded one, so encoders and gyro are unchanged and only the fixes see it."""
    t_kid, dyaw, shift = 12.0, 0.5, (2.0, 0.0)
    k0 = round(t_kid / DT)
    cx, cy = float(circle.x[k0]), float(circle.y[k0])
    c, s = math.cos(dyaw), math.sin(dyaw)

    def moved(x: Any, y: Any) -> tuple[Any, Any]:  # floats or arrays
        return cx + shift[0] + c * (x - cx) - s * (y - cy), cy + shift[1] + s * (x - cx) + c * (y - cy)

    def hook(j: int, t_meas: float, z: tuple[float, float, float]) -> tuple[float, float, float]:
        if j < k0:
            return z
        mx, my = moved(z[0], z[1])
        return mx, my, wrap_angle(z[2] + dyaw)

    res = replay(circle, fix_hook=hook)
    est = res.est
    n_after = est.settings.relocalise_after
    assert est.relocalisations == 1
    assert est.fixes_rejected == n_after - 1  # the 5th consistent fix in a row re-localises
    kid_fixes = sorted(tm for tm in res.accepted if tm >= circle.t[k0])
    # The second (inflate_after) is held for a second gate on the re-propagated, inflated prior (None)
    # and rejected then: fixes_rejected above counts it.
    expected = [False, None] + [False] * (n_after - 3) + [True]
    assert [res.accepted[tm] for tm in kid_fixes[:n_after]] == expected
    assert est.slip_inflations == 1
    assert all(res.accepted[tm] for tm in kid_fixes[n_after:])

    tx, ty = moved(circle.x, circle.y)  # the kidnapped truth (valid from t_kid on)
    t = circle.t
    err = np.hypot(res.state[:, 0] - tx, res.state[:, 1] - ty)
    t_reloc = kid_fixes[n_after - 1] + FIX_DELAY * DT
    # Until the re-localisation the estimate keeps following the odometry (no jump onto the fixes)...
    k_r = round(t_reloc / DT)  # the tick the re-localising fix arrives
    # Its correction reaches the current estimate when the 25 entries after it are re-propagated at
    # catchup_steps_per_tick = 12 a tick (6 in the arrival tick beside the gate, then 12 of 20, the
    # last 9).
    k_l = k_r + 2
    pre = slice(k0, k_l)
    assert np.hypot(np.diff(res.state[pre, 0]), np.diff(res.state[pre, 1])).max() < 0.005
    assert np.hypot(res.state[pre, 0] - circle.x[pre], res.state[pre, 1] - circle.y[pre]).max() < 0.03
    # ... then it lands on the kidnapped pose and tracks it: the output too, at once (not smoothed).
    assert err[k_l] < 0.05
    assert np.array_equal(res.out[k_l, :2], res.state[k_l, :2])
    assert est.output_jumps == 1
    late = t >= t_reloc + 1.0
    assert err[late].max() < 0.03
    yaw_err = np.array([wrap_angle(a) for a in res.state[late, 2] - (circle.phi[late] + dyaw)])
    assert np.abs(yaw_err).max() < 0.03


def test_sudden_skid_inflates_slip_covariance_instead_of_rejecting() -> None:
    """A skid that starts as a step (0.4 m/s sideways at 1 m/s) is far faster than the slip random walk:
    the first fix after it fails the gate, the second agrees with the first, so the filter inflates its
    slip covariance and takes it; no re-localisation, and u_skid converges to the skid."""
    est = PoseEstimator()
    est.reset(0.0, 0.0, 0.0, 0.0)
    u_step, t_step = 0.4, 2.0
    results = []
    for k in range(1, 2001):  # 4 s at 500 Hz, straight along x, fixes exact, no delay
        t = k * DT
        est.predict(t, 1.0, 0.0, GYRO_BIAS if k % 5 == 0 else None)
        if k % FIX_EVERY == 0:
            y = u_step * max(0.0, t - t_step)
            results.append(est.update_fix(t, t, y, 0.0))
    assert results.count(False) == 1 and est.slip_inflations == 1 and est.relocalisations == 0
    assert est.u_skid == pytest.approx(u_step, abs=0.02)
    assert math.hypot(est.x - 4.0, est.y - u_step * 2.0) < 0.01


def test_inconsistent_outliers_do_not_relocalise() -> None:
    """Ten rejected fixes in a row that disagree with each other (reflections) are not a re-localisation."""
    est = PoseEstimator()
    est.reset(0.0, 0.0, 0.0, 0.0)
    t = 0.0
    for i in range(30):  # 2 s standing still with good fixes, then 1 s of outliers
        for _ in range(50):
            t += DT
            est.predict(t, 0.0, 0.0, GYRO_BIAS)
        if i < 20:
            assert est.update_fix(t, 0.0, 0.0, 0.0)
        else:
            z = (1.0, 0.0) if i % 2 == 0 else (0.0, -1.5)
            assert not est.update_fix(t, z[0], z[1], 0.0)
    assert est.relocalisations == 0 and est.fixes_rejected == 10 and est.reject_streak == 1
    assert math.hypot(est.x, est.y) < 0.01


def test_nonfinite_inputs_are_skipped_and_counted(circle: Run) -> None:
    """Bad inputs have no effect but the counter: the run equals one where they were never given."""
    n = round(4.0 / DT)
    t = circle.t.tolist()
    bad = PoseEstimator()
    ref = PoseEstimator()
    for e in (bad, ref):
        e.reset(0.0, 0.0, 0.0, 0.0)
    injected = 0
    for k in range(n):
        g = circle.gyro[k]
        if k % 97 == 13:  # a NaN or inf in t, v or w: the tick is skipped
            bad.predict([math.nan, t[k]][k % 2], [circle.v_enc[k], math.inf][k % 2], circle.w_enc[k], g)
            injected += 1
        elif g is not None and k % 89 == 7:  # a NaN gyro sample: ignored, the held sample goes on
            bad.predict(t[k], circle.v_enc[k], circle.w_enc[k], math.nan)
            ref.predict(t[k], circle.v_enc[k], circle.w_enc[k], None)
            injected += 1
        else:
            bad.predict(t[k], circle.v_enc[k], circle.w_enc[k], g)
            ref.predict(t[k], circle.v_enc[k], circle.w_enc[k], g)
        j = k - FIX_DELAY
        if j >= 0 and j % FIX_EVERY == 0:
            assert bad.update_fix(t[j], *circle.fix[j]) == ref.update_fix(t[j], *circle.fix[j])
            if j % (3 * FIX_EVERY) == 0:
                assert not bad.update_fix(t[j], math.nan, 0.0, 0.0)
                assert not bad.update_fix(math.inf, 0.0, 0.0, 0.0)
                injected += 2
    assert not bad.update_imu_yaw(1.0, math.nan)  # off by default: ignored before any check
    assert bad.nonfinite_inputs == injected > 20
    assert ref.nonfinite_inputs == 0
    assert all(math.isfinite(a) for a in (*bad.state(), *bad.covariance_diag()))
    # The skipped ticks are folded into the next tick's dt, exactly as if never called.
    assert bad.state() == ref.state() and bad.covariance_diag() == ref.covariance_diag()
    assert bad.fixes_accepted == ref.fixes_accepted and bad.fixes_rejected == 0


def test_deterministic(circle: Run) -> None:
    n = round(5.0 / DT)

    def hook(j: int, t_meas: float, z: tuple[float, float, float]) -> tuple[float, float, float]:
        return (z[0] + 1.0, z[1], z[2]) if j == 1500 else z

    a = replay(circle, fix_hook=hook, n=n)
    b = replay(circle, fix_hook=hook, n=n)
    assert np.array_equal(a.state, b.state) and np.array_equal(a.cov, b.cov)
    assert a.est.covariance() == b.est.covariance()
    assert (a.est.fixes_accepted, a.est.fixes_rejected) == (b.est.fixes_accepted, b.est.fixes_rejected)


# --------------------------------------------------------------------------- delay handling


def test_delayed_fix_equals_fix_applied_on_time(circle: Run) -> None:
    """Re-propagation through the stored inputs gives bit for bit what a filter that had each fix at its
    measurement time would have computed."""
    n = round(6.0 / DT)
    late = replay(circle, n=n)
    on_time = replay(circle, n=n, delay=0)
    assert np.array_equal(late.state[-1], on_time.state[-1])
    assert np.array_equal(late.cov[-1], on_time.cov[-1])
    # Between delivery times the delayed filter runs on the prediction only, so it differs there.
    assert not np.array_equal(late.state, on_time.state)


def test_out_of_order_fixes_are_reapplied(circle: Run) -> None:
    """A fix older than one already fused is applied in its place; the newer one is re-applied after it.
    In the same tick: (300, 350): the second is held (its entry not yet re-propagated) and decided when
    the catch-up gets there; (350, 300): the second is behind the cursor, decided at once."""
    t = circle.t.tolist()

    def run(order: tuple[int, int], settings: EstimatorSettings | None = None) -> PoseEstimator:
        est = PoseEstimator(settings)
        est.reset(0.0, 0.0, 0.0, 0.0)
        for k in range(400):
            est.predict(t[k], circle.v_enc[k], circle.w_enc[k], circle.gyro[k])
        got = [est.update_fix(t[j], *circle.fix[j]) for j in order]
        assert got == ([True, True] if settings is not None or order[0] > order[1] else [True, None])
        for k in range(400, 420):
            est.predict(t[k], circle.v_enc[k], circle.w_enc[k], circle.gyro[k])
        assert not est.catching_up and est.fixes_accepted == 2
        return est

    a, b = run((300, 350)), run((350, 300))
    unbounded = EstimatorSettings(catchup_steps_per_tick=0)
    assert run((300, 350)).state() == run((300, 350), unbounded).state()
    assert b.state() == run((350, 300), unbounded).state()
    assert a.state() == pytest.approx(b.state(), abs=1e-12)
    assert a.covariance_diag() == pytest.approx(b.covariance_diag(), abs=1e-15)


def test_stale_and_future_fixes() -> None:
    est = PoseEstimator(EstimatorSettings(buffer_s=0.2))
    est.reset(0.0, 0.0, 0.0, 0.0)
    for k in range(1, 501):
        est.predict(k * DT, 0.5, 0.0, GYRO_BIAS)
    assert est.buffer_len <= round(0.2 / DT) + 1
    assert not est.update_fix(0.5, 0.25, 0.0, 0.0)  # 0.5 s old, history 0.2 s
    assert est.fixes_stale == 1 and est.fixes_rejected == 0
    assert est.update_fix(1.05, 0.5, 0.0, 0.0)  # slightly ahead of the filter: applied at the newest
    assert est.x == pytest.approx(0.5, abs=0.01)


def test_first_fix_initialises_and_dt_is_clamped() -> None:
    est = PoseEstimator()
    est.predict(0.0, 0.0, 0.0, None)  # not initialised: nothing to propagate
    assert not est.initialised
    assert est.update_fix(0.0, 1.0, 2.0, 3.0)
    assert est.initialised and est.pose() == pytest.approx((1.0, 2.0, 3.0))
    est.predict(0.01, 1.0, 0.0, 0.0)
    est.predict(5.0, 1.0, 0.0, None)  # a 5 s gap: one 0.1 s step
    assert est.dt_clamped == 1
    assert est.x == pytest.approx(1.0 + math.cos(3.0) * 0.11, abs=1e-9)
    est.predict(4.0, 1.0, 0.0, None)  # back in time: dt clamped to 0, nothing happens
    assert est.t_s == 5.0


def test_yaw_wraps_across_pi() -> None:
    """Heading near +-pi: a fix at -pi + 0.01 is 0.02 rad from an estimate at pi - 0.01, not 2 pi."""
    est = PoseEstimator()
    est.reset(0.0, 0.0, math.pi - 0.01, 0.0)
    for k in range(1, 51):
        est.predict(k * DT, 0.0, 0.0, GYRO_BIAS)
    yaw_before = est.yaw
    assert est.update_fix(0.1, 0.0, 0.0, -math.pi + 0.01)
    assert est.last_mahalanobis2 < 16.27
    assert abs(wrap_angle(est.filter_pose()[2] - (-math.pi + 0.005))) < 0.006
    assert -math.pi <= est.yaw < math.pi
    assert abs(wrap_angle(est.yaw - yaw_before)) < 1e-12  # the output takes the correction smoothly
    # The continuous heading did not jump by 2 pi.
    assert abs(est.yaw_continuous - math.pi) < 0.01
    for k in range(51, 551):
        est.predict(k * DT, 0.0, 0.0, GYRO_BIAS)
        assert -math.pi <= est.yaw < math.pi
    assert abs(wrap_angle(est.yaw - est.filter_pose()[2])) < 1e-6  # across the wrap, not 2 pi away


def test_gyro_held_then_encoder_fallback() -> None:
    est = PoseEstimator()
    est.reset(0.0, 0.0, 0.0, 0.0)
    est.predict(DT, 0.0, 0.5, 0.2)  # gyro says 0.2 rad/s, encoders 0.5
    est.predict(2 * DT, 0.0, 0.5, None)  # held
    assert est.encoder_yaw_ticks == 0
    assert est.body_velocity() == (0.0, 0.2)
    for k in range(3, 30):
        est.predict(k * DT, 0.0, 0.5, None)  # older than gyro_hold_s: encoder w
    assert 17 <= est.encoder_yaw_ticks <= 19  # ticks older than gyro_hold_s = 20 ms after the sample
    assert est.body_velocity()[1] == 0.5
    assert est.zeta == (0.0, 0.5)
    m = est.measurement()
    assert (m.v_mps, m.w_radps) == (0.0, 0.5) and m.phi_rad == est.yaw


def test_imu_yaw_update_is_optional_and_gated() -> None:
    off = PoseEstimator()
    off.reset(0.0, 0.0, 0.0, 0.0)
    assert not off.update_imu_yaw(0.0, 0.1)
    assert off.imu_yaw_accepted == 0 and off.yaw == 0.0

    on = PoseEstimator(EstimatorSettings(use_imu_yaw=True, imu_yaw_std_rad=0.01, imu_yaw_offset_rad=0.05))
    on.reset(0.0, 0.0, 0.0, 0.0)
    for k in range(1, 11):
        on.predict(k * DT, 0.0, 0.0, GYRO_BIAS)
    assert on.update_imu_yaw(10 * DT, -0.04)  # map yaw 0.01
    assert 0.0 < on.yaw < 0.01
    assert not on.update_imu_yaw(10 * DT, 1.0)  # 1 rad off: gated
    assert (on.imu_yaw_accepted, on.imu_yaw_rejected) == (1, 1)


@pytest.mark.parametrize("gyro", [0.3, None])
def test_covariance_step_matches_dense_jacobian(gyro: float | None) -> None:
    """The hand-written F P F^T + Q dt equals numpy's with a finite-difference Jacobian of the state step
    (the O(dt^2) bias term through the midpoint heading is dropped on purpose)."""
    from wmr.control.estimator_math import pack as _pack
    from wmr.control.estimator_math import propagate as _propagate
    from wmr.control.estimator_math import unpack as _full

    a = np.random.default_rng(0).normal(size=(6, 6))
    p = a @ a.T
    p_flat = _pack(p.tolist())
    s0 = np.array([0.3, -0.2, 0.7, 0.01, 0.05, -0.1])
    q = (1e-4, 4e-6, 2.5e-7, 4e-4, 1.6e-3, 2.5e-3)
    dt, v, w = 0.01, 0.8, -0.6

    def step(x: np.ndarray) -> np.ndarray:
        st = (float(x[0]), float(x[1]), float(x[2]), float(x[3]), float(x[4]), float(x[5]))
        return np.array(_propagate(st, p_flat, dt, v, w, gyro, q)[0])

    h = 1e-5
    jac = np.column_stack([(step(s0 + h * e) - step(s0 - h * e)) / (2 * h) for e in np.eye(6)])
    jac[0, 3] = jac[1, 3] = 0.0
    qd = np.diag([q[0], q[0], q[1] if gyro is not None else q[5], q[2], q[3], q[4]]) * dt
    s1, p1 = _propagate(tuple(float(e) for e in s0), p_flat, dt, v, w, gyro, q)  # type: ignore[arg-type]
    assert np.allclose(np.array(_full(p1)), jac @ p @ jac.T + qd, rtol=0.0, atol=1e-9)
    assert s1[2] == pytest.approx(0.7 + dt * ((gyro - 0.01) if gyro is not None else w))


# --------------------------------------------------------------------------- settings


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("position_noise", 0.0),
        ("gyro_noise", -1.0),
        ("v_slip_walk", math.nan),
        ("fix_std_xy_m", math.inf),
        ("gate_chi2", 0.0),
        ("relocalise_after", -1),
        ("relocalise_after", 2.5),
        ("buffer_s", 0.0),
        ("gyro_hold_s", -0.1),
        ("dt_max_s", 2.0),
        ("initial_u_skid_std", 0.0),
        ("use_imu_yaw", 1),
        ("imu_yaw_offset_rad", math.nan),
        ("output_smoothing_s", -0.1),
        ("output_smoothing_s", math.inf),
        ("output_smoothing_max_m", 0.0),
    ],
)
def test_settings_are_validated(name: str, value: object) -> None:
    with pytest.raises(ValueError, match=name):
        EstimatorSettings(**{name: value})  # type: ignore[arg-type]


def test_reset_refuses_nonfinite() -> None:
    with pytest.raises(ValueError, match="finite"):
        PoseEstimator().reset(0.0, math.nan, 0.0, 0.0)


# --------------------------------------------------------------------------- output smoothing


def test_output_smoothing_removes_fix_steps(circle: Run, circle_result: Result) -> None:
    """The filter state takes each fix at once (a step of up to centimetres on the tick it arrives);
    the output pose moves per tick no further than the robot did plus the offset times dt / tau
    (a fraction of a millimetre). After 2 s it is no less accurate than the state."""
    res = circle_result
    tau = res.est.settings.output_smoothing_s
    assert tau == 0.1
    moved = np.hypot(np.diff(circle.x), np.diff(circle.y))
    excess_filter = np.hypot(*np.diff(res.state[:, :2], axis=0).T) - moved
    excess_out = np.hypot(*np.diff(res.out[:, :2], axis=0).T) - moved
    late = circle.t[1:] >= 2.0
    assert excess_filter[late].max() > 0.005  # the raw corrections: about 1 cm at 10 Hz
    assert excess_out[late].max() < 5e-4
    offset = np.hypot(res.state[:, 0] - res.out[:, 0], res.state[:, 1] - res.out[:, 1])
    assert excess_out.max() <= offset.max() * DT / tau + 2e-4  # the start-up skid included
    err_out = np.hypot(res.out[:, 0] - circle.x, res.out[:, 1] - circle.y)
    assert rms(err_out[circle.t >= 2.0]) <= 1.05 * rms(res.pos_error(circle)[circle.t >= 2.0])
    assert rms(err_out) <= 0.02


def test_output_offset_decays_to_the_filter_state() -> None:
    """A standing robot, one fix 3 cm and 0.02 rad off: the state jumps, the output does not; then the
    offset decays as exp(-t / tau) to zero, the output converges to the state, and the state is the
    one a filter without smoothing computes, bit for bit."""
    est = PoseEstimator()
    twin = PoseEstimator(EstimatorSettings(output_smoothing_s=0.0))
    for e in (est, twin):
        e.reset(0.0, 0.0, 0.0, 0.0)
        for k in range(1, 51):
            e.predict(k * DT, 0.0, 0.0, None)
    before = est.pose()
    assert est.update_fix(0.1, 0.03, -0.02, 0.02) and twin.update_fix(0.1, 0.03, -0.02, 0.02)
    assert est.pose() == before  # no step at the fix
    s_fix = est.state()
    ox, oy, oyaw = est.output_offset
    assert (ox, oy, oyaw) == pytest.approx((s_fix[0], s_fix[1], s_fix[2]), abs=1e-15)
    assert math.hypot(ox, oy) == pytest.approx(est.last_correction_m)  # the safety sees the raw jump
    assert est.last_correction_m == twin.last_correction_m
    tau = est.settings.output_smoothing_s
    n5 = round(5 * tau / DT)
    k = 50
    for k in range(51, 51 + n5):
        p0, f0 = est.pose(), est.filter_pose()
        est.predict(k * DT, 0.0, 0.0, None)
        twin.predict(k * DT, 0.0, 0.0, None)
        assert est.state() == twin.state()
        p1, f1 = est.pose(), est.filter_pose()
        # the output moves as the state does (the fix changed the slip states) plus a part of the offset
        rel = math.hypot(p1[0] - p0[0] - (f1[0] - f0[0]), p1[1] - p0[1] - (f1[1] - f0[1]))
        assert rel <= math.hypot(ox, oy) * DT / tau * 1.0001
    e5 = math.exp(-5.0)
    assert est.output_offset == pytest.approx((ox * e5, oy * e5, oyaw * e5), rel=1e-9)
    k_end = k
    for j in range(k_end + 1, k_end + 1 + round(15 * tau / DT)):
        est.predict(j * DT, 0.0, 0.0, None)
    assert est.output_offset == (0.0, 0.0, 0.0)  # dropped below 1 nm
    assert est.pose() == est.filter_pose()


def test_output_smoothing_zero_is_the_filter_state(circle: Run, circle_result: Result) -> None:
    """output_smoothing_s = 0: pose(), x, y, yaw and measurement() are the filter's pose, bit for bit
    (the behaviour before the smoothing); the filter state itself never depends on the smoothing."""
    n = round(6.0 / DT)
    off = replay(circle, EstimatorSettings(output_smoothing_s=0.0), n=n)
    assert np.array_equal(off.state, circle_result.state[:n])
    assert np.array_equal(off.cov, circle_result.cov[:n])
    yaw = np.array([wrap_angle(a) for a in off.state[:, 2]])
    assert np.array_equal(off.out, np.column_stack([off.state[:, 0], off.state[:, 1], yaw]))
    est = off.est
    m = est.measurement()
    assert (m.x_m, m.y_m, m.phi_rad) == est.filter_pose() == est.pose() == (est.x, est.y, est.yaw)
    assert est.output_offset == (0.0, 0.0, 0.0) and est.output_jumps == 0


def test_reset_and_large_corrections_are_not_smoothed() -> None:
    est = PoseEstimator(EstimatorSettings(output_smoothing_max_m=0.01))
    est.reset(0.0, 0.0, 0.0, 0.0)
    for k in range(1, 51):
        est.predict(k * DT, 0.0, 0.0, None)
    assert est.update_fix(0.1, 0.008, 0.0, 0.0)  # moves the state ~5 mm: smoothed
    assert est.output_offset[0] > 0.003 and est.output_jumps == 0
    assert est.update_fix(0.1, 0.04, 0.0, 0.0)  # moves it > 1 cm: passed at once, offset dropped
    assert est.last_correction_m > 0.01 and est.output_jumps == 1
    assert est.pose() == est.filter_pose() and est.output_offset == (0.0, 0.0, 0.0)
    assert est.update_fix(0.1, 0.03, 0.0, 0.0)
    assert est.output_offset != (0.0, 0.0, 0.0)
    est.reset(1.0, 2.0, 3.0, 0.1)  # a reset: at once
    assert est.pose() == (1.0, 2.0, wrap_angle(3.0)) and est.output_offset == (0.0, 0.0, 0.0)


def _offset_track(rate_hz: float) -> dict[int, tuple[float, float, float]]:
    """A straight 0.5 m/s drive, fixes 1 cm off every 0.1 s (50 ms late); offset at every 10 ms."""
    est = PoseEstimator()
    est.reset(0.0, 0.0, 0.0, 0.0)
    out: dict[int, tuple[float, float, float]] = {}
    n = round(2.0 * rate_hz)
    for k in range(1, n + 1):
        t = k / rate_hz
        est.predict(t, 0.5, 0.0, None)
        ms = round(t * 1000.0)
        if ms % 100 == 50 and ms >= 150:  # delivered now, measured 50 ms ago
            tm = (ms - 50) / 1000.0
            sign = 1.0 if (ms // 100) % 2 else -1.0
            assert est.update_fix(tm, 0.5 * tm, 0.01 * sign, 0.005 * sign)
        if ms % 10 == 0:
            out[ms] = est.output_offset
    return out


def test_output_smoothing_is_rate_independent() -> None:
    """The decay uses the measured dt (exp(-dt / tau) per step): the same offset track at 500 Hz and 1 kHz."""
    a, b = _offset_track(500.0), _offset_track(1000.0)
    assert a.keys() == b.keys()
    peak = max(math.hypot(o[0], o[1]) for o in a.values())
    assert peak > 0.004
    for ms in a:
        assert a[ms] == pytest.approx(b[ms], abs=5e-6), ms  # 0.02 % of the peak
