"""The estimator's bounded catch-up for delayed measurements (issue 15, docs/estimation.md "Delay handling").

A fix measured at t_meas is gated and applied at its history entry at once; the entries after it are
re-propagated at most ``catchup_steps_per_tick`` a tick while the current estimate is predicted on
its own; the corrected branch then replaces it. What is checked: the work per tick is bounded; while
the catch-up runs the state is the one of a filter that has not had the fix, once it has landed it is,
bit for bit, the one of the unbounded filter (``catchup_steps_per_tick=0``, everything at once, as
before), which is also the on-time filter (tests/control/test_estimator.py); measurements arriving
during a catch-up (held ones, older ones, IMU yaw), resets and non-finite inputs.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_estimator import FIX_DELAY, FIX_EVERY, Run, closed_loop
from wmr.control.estimator import EstimatorSettings, PoseEstimator, wrap_angle
from wmr.control.estimator_history import UPDATE_STEPS
from wmr.control.slip import PaperSlip
from wmr.control.trajectories import PAPER_CIRCLE

K = EstimatorSettings().catchup_steps_per_tick
UNBOUNDED = EstimatorSettings(catchup_steps_per_tick=0)


@pytest.fixture(scope="module")
def circle() -> Run:
    return closed_loop(PAPER_CIRCLE, PaperSlip(), 4.0)


def _drive(rate_hz: float, n: int, settings: EstimatorSettings | None = None) -> PoseEstimator:
    """A filter reset at the origin and driven n ticks on an arc (0.5 m/s, 0.3 rad/s, gyro every tick)."""
    est = PoseEstimator(settings)
    est.reset(0.0, 0.0, 0.0, 0.0)
    for k in range(1, n + 1):
        est.predict(k / rate_hz, 0.5, 0.3, 0.3)
    return est


def _tick(est: PoseEstimator, rate_hz: float, k: int) -> None:
    est.predict(k / rate_hz, 0.5, 0.3, 0.3)


def _fix_at(rate_hz: float, k: int, dx: float, dy: float, dyaw: float) -> tuple[float, float, float]:
    """A fix of the pose the undisturbed filter has at tick k, off by (dx, dy, dyaw)."""
    x, y, yaw = _drive(rate_hz, k).filter_pose()
    return x + dx, y + dy, yaw + dyaw


@pytest.mark.parametrize(("rate_hz", "delay_s"), [(1000.0, 0.05), (1000.0, 0.45), (500.0, 0.45)])
def test_work_per_tick_is_bounded_and_the_fix_lands_bit_for_bit(rate_hz: float, delay_s: float) -> None:
    """One fix delay_s late: no tick re-propagates more than K entries; until the corrected branch has
    caught up the state is the one without the fix, then the one of the unbounded filter."""
    n0 = round(1.0 * rate_hz)
    est, twin, none = _drive(rate_hz, n0), _drive(rate_hz, n0, UNBOUNDED), _drive(rate_hz, n0)
    backlog = round(delay_s * rate_hz)
    t_meas = (n0 - backlog) / rate_hz
    z = _fix_at(rate_hz, n0 - backlog, 0.015, -0.01, 0.005)
    steps0 = est.catchup_steps
    assert est.update_fix(t_meas, *z) is True and twin.update_fix(t_meas, *z) is True
    first = K - UPDATE_STEPS  # the arrival tick's budget, less the fix's own gate
    assert est.catchup_steps - steps0 == first and est.catching_up
    assert est.catchup_backlog == backlog - first
    assert est.fixes_accepted == 1 and est.last_fix_age(n0 / rate_hz) == pytest.approx(delay_s)
    assert est.state() == none.state()  # not landed: the current estimate has not moved
    assert est.last_correction_m == 0.0
    ticks = 0
    k = n0
    while est.catching_up:
        k += 1
        ticks += 1
        before = est.catchup_steps
        for e in (est, twin, none):
            _tick(e, rate_hz, k)
        assert est.catchup_steps - before <= K
        if est.catching_up:
            assert est.state() == none.state()
        assert ticks < 1000
    # The backlog shrinks by K - 1 a tick (each tick adds its own entry): delay / (K - 1) in time.
    assert ticks == math.ceil((backlog - first) / (K - 1))
    assert est.state() == twin.state() and est.covariance() == twin.covariance()
    assert est.corrections_landed == 1 and est.last_correction_m > 0.01
    for j in range(k + 1, k + 50):
        for e in (est, twin):
            _tick(e, rate_hz, j)
        assert est.state() == twin.state()
    assert est.buffer_len == twin.buffer_len


def _circle_run(
    circle: Run, settings: EstimatorSettings, imu_yaw: bool = False
) -> tuple[np.ndarray, np.ndarray, list[bool | None], PoseEstimator]:
    """The circle's sensor log at 500 Hz, fixes 50 ms late; with ``imu_yaw`` an IMU yaw (truth + 0.02
    rad noise) with every gyro sample, delivered in its tick. State and catching_up per tick."""
    t = circle.t.tolist()
    rng = np.random.default_rng(7)
    est = PoseEstimator(settings)
    est.reset(0.0, 0.0, 0.0, t[0])
    states = np.zeros((len(t), 6))
    busy = np.zeros(len(t), dtype=bool)
    yaw_results: list[bool | None] = []
    for k in range(len(t)):
        est.predict(t[k], circle.v_enc[k], circle.w_enc[k], circle.gyro[k])
        if imu_yaw and circle.gyro[k] is not None:
            yaw_results.append(
                est.update_imu_yaw(t[k], wrap_angle(float(circle.phi[k]) + rng.normal(0.0, 0.02)))
            )
        j = k - FIX_DELAY
        if j >= 0 and j % FIX_EVERY == 0:
            est.update_fix(t[j], *circle.fix[j])
        states[k] = est.state()
        busy[k] = est.catching_up
    return states, busy, yaw_results, est


@pytest.mark.parametrize("imu_yaw", [False, True])
def test_closed_loop_circle_lands_on_the_unbounded_filter(circle: Run, imu_yaw: bool) -> None:
    """On the closed-loop circle every tick outside a catch-up equals the unbounded filter bit for bit;
    each 50 ms late fix is caught up two ticks after it arrives. IMU yaw updates arriving during a
    catch-up are held (None) and gated when it gets to them, on the same prior: the same decisions."""
    st = EstimatorSettings(use_imu_yaw=True, imu_yaw_std_rad=0.02) if imu_yaw else EstimatorSettings()
    a_s, a_busy, a_yaw, a = _circle_run(circle, st, imu_yaw)
    b_s, b_busy, b_yaw, b = _circle_run(
        circle, EstimatorSettings(**{**_kw(st), "catchup_steps_per_tick": 0}), imu_yaw
    )
    assert not b_busy.any()
    assert np.array_equal(a_s[~a_busy], b_s[~a_busy])
    assert a_busy.any() and not np.array_equal(a_s, b_s)
    assert a.fixes_accepted == b.fixes_accepted == 40 and a.corrections_landed >= 40
    # each fix: the 25 entries after it at K = 12 a tick, within its arrival tick and the next two;
    # with IMU yaw updates (gated, stored on every second or third entry: UPDATE_STEPS each): seven
    assert a_busy.sum() == (7 if imu_yaw else 2) * 40
    if imu_yaw:
        held = [i for i, r in enumerate(a_yaw) if r is None]
        assert held and all(r is not None for r in b_yaw)
        assert a.imu_yaw_accepted == b.imu_yaw_accepted > 700 and a.imu_yaw_rejected == b.imu_yaw_rejected
        assert [r for r in a_yaw if r is not None] == [r for i, r in enumerate(b_yaw) if i not in held]


def _kw(st: EstimatorSettings) -> dict[str, object]:
    return {f: getattr(st, f) for f in st.__dataclass_fields__}


def test_fixes_arriving_during_a_catch_up() -> None:
    """Three fixes in one tick of a 1 kHz run: the first 0.4 s old starts a catch-up; one older than
    the cursor is decided at once and moves it back; one ahead of it is held (None) and decided when
    reached; an outlier held the same way is rejected then and leaves no trace. After landing: the
    unbounded filter, bit for bit."""
    rate = 1000.0
    n0 = 1000
    est, twin, clean = _drive(rate, n0), _drive(rate, n0, UNBOUNDED), _drive(rate, n0)
    z6, z9, z55 = (_fix_at(rate, k, 0.01, -0.01, 0.004) for k in (600, 900, 550))
    z95 = _fix_at(rate, 950, 1.0, 0.0, 0.0)

    def fixes(e: PoseEstimator, outlier: bool) -> list[bool | None]:
        out = [e.update_fix(0.6, *z6)]  # 0.4 s old
        out.append(e.update_fix(0.9, *z9))  # ahead of the cursor
        out.append(e.update_fix(0.55, *z55))  # behind it
        if outlier:
            out.append(e.update_fix(0.95, *z95))
        return out

    got = fixes(est, True)
    assert got == [True, None, True, None]
    assert fixes(twin, True) == [True, True, True, False]
    fixes(clean, False)
    assert est.fixes_accepted == 2 and est.fixes_rejected == 0  # two decided, two held
    k = n0
    while est.catching_up:
        k += 1
        for e in (est, twin, clean):
            _tick(e, rate, k)
    assert est.fixes_accepted == twin.fixes_accepted == 3
    assert est.fixes_rejected == twin.fixes_rejected == 1 and est.last_mahalanobis2 > est.settings.gate_chi2
    assert est.state() == twin.state() == clean.state()
    assert est.covariance() == twin.covariance()


def test_reset_and_nonfinite_inputs_during_a_catch_up() -> None:
    rate = 1000.0
    est, ref = _drive(rate, 1000), _drive(rate, 1000)
    z = _fix_at(rate, 600, 0.01, 0.01, 0.0)
    for e in (est, ref):
        assert e.update_fix(0.6, *z)
    backlog = est.catchup_backlog
    est.predict(math.nan, 0.5, 0.3, 0.3)  # skipped: no step, no catch-up work either
    est.predict(1.001, math.inf, 0.3, 0.3)
    assert est.catchup_backlog == backlog and est.nonfinite_inputs == 2
    assert est.update_fix(0.7, math.nan, 0.0, 0.0) is False
    k = 1000
    while ref.catching_up:
        k += 1
        for e in (est, ref):
            _tick(e, rate, k)
    assert est.state() == ref.state() and not est.catching_up
    # A reset in a catch-up drops it (and anything held) with the history.
    assert est.update_fix(k / rate - 0.3, *_fix_at(rate, k - 300, 0.0, 0.0, 0.0)) is True
    assert est.catching_up
    assert est.update_fix(k / rate - 0.01, *_fix_at(rate, k - 10, 0.0, 0.0, 0.0)) is None
    est.reset(1.0, 2.0, 0.5, k / rate)
    assert not est.catching_up and est.catchup_backlog == 0 and est.buffer_len == 1
    accepted = est.fixes_accepted
    for j in range(k + 1, k + 200):
        _tick(est, rate, j)
    assert est.fixes_accepted == accepted and est.fixes_rejected == 0 and not est.catching_up
    assert est.health(k / rate + 0.2).initialised


def test_health_during_a_catch_up() -> None:
    """The fix counts as accepted (fix age, health) when decided; the covariance is the current estimate's
    until the corrected branch lands."""
    rate = 1000.0
    est = _drive(rate, 1000)
    est.predict(1.001, 0.5, 0.3, 0.3)
    std_before = est.health(1.001).position_std_m
    assert est.update_fix(0.7, *_fix_at(rate, 700, 0.02, 0.0, 0.0))
    h = est.health(1.001)
    assert est.catching_up and h.fix_fresh and h.fix_age_s == pytest.approx(0.301)
    assert h.position_std_m == std_before
    k = 1001
    while est.catching_up:
        k += 1
        _tick(est, rate, k)
    assert est.health(k / rate).position_std_m < std_before


def test_a_small_budget_catches_up_a_whole_history() -> None:
    """K = 2 at 1 kHz, a fix 0.49 s old: one entry net a tick, about 0.5 s; it lands on the unbounded
    filter (the entries not yet re-propagated are never dropped)."""
    rate = 1000.0
    slow = EstimatorSettings(catchup_steps_per_tick=2)
    est, twin = _drive(rate, 1000, slow), _drive(rate, 1000, UNBOUNDED)
    z = _fix_at(rate, 510, 0.01, 0.01, 0.0)
    for e in (est, twin):
        assert e.update_fix(0.51, *z)
    k = 1000
    while est.catching_up:
        k += 1
        for e in (est, twin):
            _tick(e, rate, k)
        assert est.buffer_len <= twin.buffer_len
    assert 450 <= k - 1000 <= 500
    assert est.state() == twin.state()
    _tick(est, rate, k + 1)
    assert est.buffer_len <= round(est.settings.buffer_s * rate) + 2


def test_stored_measurements_count_against_the_budget() -> None:
    """The gate of a new fix costs UPDATE_STEPS of its tick's budget; a fix older than one already
    fused re-applies it on the way: that entry costs 1 + UPDATE_STEPS."""
    rate = 1000.0
    est = _drive(rate, 1000)
    assert est.update_fix(0.997, est.x, est.y, est.yaw_continuous) is True  # 3 entries: lands at once
    assert not est.catching_up
    _tick(est, rate, 1001)
    steps = est.catchup_steps
    # 6 entries back: 1 unit for the first, 1 + UPDATE_STEPS for the one holding the fix at 0.997
    assert est.update_fix(0.995, est.x, est.y, est.yaw_continuous) is True
    assert est.catchup_steps - steps == 2 and est.catchup_backlog == 4


@pytest.mark.parametrize("value", [1, -1, 2.5, True])
def test_catchup_setting_is_validated(value: object) -> None:
    with pytest.raises(ValueError, match="catchup_steps_per_tick"):
        EstimatorSettings(catchup_steps_per_tick=value)  # type: ignore[arg-type]


@pytest.mark.parametrize("idx", [(0, 1, 2), (2,)])
def test_measurement_updates_match_numpy(idx: tuple[int, ...]) -> None:
    """The written-out pose and yaw updates (the gate's cost in a fix tick) equal numpy's Kalman update
    and the general path's to rounding; a non positive definite S is refused."""
    from wmr.control.estimator_math import correct, correct_general, pack, unpack

    rng = np.random.default_rng(3)
    a = rng.normal(size=(6, 6)) * 0.05
    p = a @ a.T + np.eye(6) * 1e-4
    pf = pack(p.tolist())
    s = (0.3, -0.2, 0.7, 0.01, 0.05, -0.1)
    r = (1e-4, 2e-4, 3e-4)[: len(idx)]
    y = [0.004, -0.003, 0.002][: len(idx)]
    h = np.eye(6)[list(idx)]
    sm = h @ p @ h.T + np.diag(r)
    k = p @ h.T @ np.linalg.inv(sm)
    res = correct(s, pf, idx, y, r, math.inf)
    assert res is not None
    d2, s1, p1 = res
    assert d2 == pytest.approx(float(np.array(y) @ np.linalg.solve(sm, np.array(y))), rel=1e-12)
    assert np.allclose(s1, np.array(s) + k @ np.array(y), rtol=0.0, atol=1e-15)
    assert np.allclose(np.array(unpack(p1)), p - k @ h @ p, rtol=0.0, atol=1e-15)
    general = correct_general(s, pf, idx, y, r, math.inf)
    assert general is not None and general[0] == pytest.approx(d2, rel=1e-12)
    assert np.allclose(general[1], s1, rtol=0.0, atol=1e-15) and np.allclose(
        general[2], p1, rtol=0.0, atol=1e-15
    )
    gated = correct(s, pf, idx, y, r, 0.5 * d2)
    assert gated == (d2, s, pf)
    bad = list(pf)
    bad[0] = bad[6] = bad[11] = -1.0
    assert correct(s, tuple(bad), idx, y, r, math.inf) is None
