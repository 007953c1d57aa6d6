"""Tests of the fake drivers against the plant they read: rates, latency, noise, geometry, the world."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from wmr.control.slip import StepSlip
from wmr.drivers.interfaces import PositionFix
from wmr.drivers.sim.fake.drives import FakeDriveSettings, FakeWheelDrives
from wmr.drivers.sim.fake.imu import GRAVITY_MPS2, FakeImu, FakeImuSettings
from wmr.drivers.sim.fake.ranges import (
    FakeObstacleDetector,
    FakeObstacleSettings,
    FakeRangeSensors,
    FakeRangeSettings,
    FakeTouchSensor,
    FakeTouchSettings,
)
from wmr.drivers.sim.fake.stargazer import FakeStarGazer, FakeStarGazerSettings
from wmr.drivers.sim.world import Obstacle, SimWorld

DT = 0.001


def _ticks(t0: float, t1: float) -> list[float]:
    return [t0 + k * DT for k in range(round((t1 - t0) / DT))]


# ---------------------------------------------------------------- SimWorld


def test_world_first_advance_sets_the_origin_and_never_goes_back() -> None:
    w = SimWorld()
    w.advance(100.0)
    assert w.t_s == 0.0 and w.now_s == 100.0
    w.apply_torque(1.0, 1.0)
    w.advance(100.2)
    assert w.t_s == pytest.approx(0.2)
    s = w.state()
    w.advance(100.2)  # idempotent
    assert w.state() is s
    w.advance(100.1)  # backwards: ignored
    assert w.t_s == pytest.approx(0.2) and w.now_s == 100.2
    assert w.state() is s
    w.advance(100.3)
    assert w.state() is not s and w.t_s == pytest.approx(0.3)


def test_world_caps_a_long_advance_and_counts_the_rest() -> None:
    w = SimWorld()
    w.advance(0.0)
    w.advance(10.0)
    assert w.t_s == pytest.approx(0.5)
    assert w.skipped_s == pytest.approx(9.5)
    w.advance(10.1)
    assert w.t_s == pytest.approx(0.6)


def test_world_holds_torque_and_rejects_nan() -> None:
    w = SimWorld()
    w.apply_torque(math.nan, 1.0)
    assert w.torque == (0.0, 1.0) and w.rejected_torques == 1
    w.apply_torque(math.inf, -math.inf)
    assert w.torque == (0.0, 0.0) and w.rejected_torques == 3
    w.apply_torque(0.5, 0.5)
    w.advance(0.0)
    w.advance(1.0)
    assert w.state().v_mps > 0.0  # the torque was held over the whole advance
    with pytest.raises(ValueError):
        w.advance(math.nan)


def test_world_reset_places_the_robot_without_moving_time() -> None:
    w = SimWorld()
    w.advance(0.0)
    w.advance(0.3)
    w.reset(1.0, 2.0, 0.5, 0.2, 0.1)
    s = w.state()
    assert (s.x_p_m, s.y_p_m, s.phi_rad, s.v_mps, s.w_radps) == pytest.approx((1.0, 2.0, 0.5, 0.2, 0.1))
    assert s.t_s == pytest.approx(0.3)


def test_cone_range_sees_only_the_part_of_an_obstacle_inside_the_cone() -> None:
    b = math.radians(20.0)
    w = SimWorld(obstacles=[Obstacle(2.0 * math.cos(b), 2.0 * math.sin(b), 0.3)])
    h = 2.0 * math.sin(math.radians(5.0))  # centre to the +15 deg edge ray
    want = 2.0 * math.cos(math.radians(5.0)) - math.sqrt(0.3**2 - h**2)
    assert w.cone_range(0.0, 0.0, 0.0, math.radians(30.0), 5.0) == pytest.approx(want)
    assert math.isinf(w.cone_range(0.0, 0.0, 0.0, math.radians(30.0), want - 0.01))
    assert math.isinf(w.cone_range(0.0, 0.0, math.pi, math.radians(30.0), 5.0))
    assert w.cone_range(2.0, 0.7, 0.0, 0.5, 5.0) == 0.0  # inside the obstacle


def _brute_cone(dx: float, dy: float, radius: float, heading: float, fov: float) -> float:
    """Nearest point of disk and cone by sampling the circle and the two edge rays."""
    a = np.linspace(0.0, 2.0 * np.pi, 20001)
    px, py = dx + radius * np.cos(a), dy + radius * np.sin(a)
    ang = np.abs(np.angle(np.exp(1j * (np.arctan2(py, px) - heading))))
    pts = [np.hypot(px, py)[ang <= fov / 2]]
    t = np.linspace(0.0, 10.0, 20001)
    for e in (heading - fov / 2, heading + fov / 2):
        rx, ry = t * np.cos(e), t * np.sin(e)
        pts.append(t[np.hypot(rx - dx, ry - dy) <= radius])
    allp = np.concatenate(pts)
    return float(allp.min()) if allp.size else math.inf


@settings(max_examples=60, deadline=None)
@given(
    r=st.floats(0.5, 4.0),
    bearing=st.floats(-math.pi, math.pi),
    radius=st.floats(0.05, 0.6),
    heading=st.floats(-math.pi, math.pi),
    fov=st.floats(0.1, 2.0),
)
def test_cone_range_matches_brute_force(
    r: float, bearing: float, radius: float, heading: float, fov: float
) -> None:
    w = SimWorld(obstacles=[Obstacle(1.0 + r * math.cos(bearing), -2.0 + r * math.sin(bearing), radius)])
    got = w.cone_range(1.0, -2.0, heading, fov, 100.0)
    want = _brute_cone(r * math.cos(bearing), r * math.sin(bearing), radius, heading, fov)
    if math.isinf(want):
        # the sampling can miss a sliver of overlap a few um wide
        assert math.isinf(got) or got >= r - radius - 1e-9
    else:
        assert got == pytest.approx(want, abs=2e-3)


# ---------------------------------------------------------------- wheel drives


def test_encoders_follow_the_plant() -> None:
    w = SimWorld()
    cfg = FakeDriveSettings(rate_noise_radps=0.01, counts_per_rev=4096)
    d = FakeWheelDrives(cfg, w, seed=3)
    d.open()
    d.activate()
    q = 2.0 * math.pi / 4096
    errors = []
    for now in _ticks(0.0, 1.0):
        d.poll(now)
        d.command(0.8, 0.2)
        d.write(now)
        s, m = w.state(), d.latest()
        assert m is not None and m.t_s == now
        assert 0.0 <= s.psi_r_rad - m.psi_r_rad < q + 1e-12
        assert 0.0 <= s.psi_l_rad - m.psi_l_rad < q + 1e-12
        assert abs(m.psi_r_rad / q - round(m.psi_r_rad / q)) < 1e-6
        errors += [m.psi_r_dot - s.psi_r_dot, m.psi_l_dot - s.psi_l_dot]
    assert w.state().psi_r_dot > 1.0
    assert max(abs(e) for e in errors) < 5 * 0.01
    assert float(np.std(errors)) == pytest.approx(0.01, rel=0.15)


def test_drive_clamps_to_its_own_limit() -> None:
    w = SimWorld()
    d = FakeWheelDrives(FakeDriveSettings(torque_limit_nm=2.0), w)
    d.open()
    d.activate()
    d.command(5.0, -7.0)
    d.write(0.0)
    assert w.torque == (2.0, -2.0)
    d.command(math.nan, 1.0)
    d.write(0.001)
    assert w.torque == (0.0, 1.0) and w.rejected_torques == 1


# ---------------------------------------------------------------- StarGazer


def _gazer(world: SimWorld, seed: int = 0, **kw: object) -> FakeStarGazer:
    g = FakeStarGazer(FakeStarGazerSettings(**kw), world, seed=seed)  # type: ignore[arg-type]
    g.open()
    return g


def _collect(g: FakeStarGazer, t1: float) -> list[tuple[float, PositionFix]]:
    out = []
    for now in _ticks(0.0, t1):
        g.poll(now)
        fix = g.take_fix()
        if fix is not None:
            out.append((now, fix))
    return out


def test_stargazer_rate_and_latency() -> None:
    w = SimWorld()
    w.apply_torque(0.5, 0.4)
    g = _gazer(w)
    got = _collect(g, 10.0)
    assert 95 <= len(got) <= 105
    for now, fix in got:
        assert fix.t_s <= now - 0.05 + 1e-9
        assert now - fix.t_s < 0.05 + 2 * DT
    assert g.health.messages == len(got)


def test_stargazer_measures_p_with_noise() -> None:
    w = SimWorld()
    w.reset(1.0, 2.0, 0.3)
    g = _gazer(w, noise_xy_m=0.01, noise_yaw_rad=0.02, rate_hz=200.0, latency_s=0.0)
    fixes = [f for _, f in _collect(g, 2.0)]
    ex = np.array([f.x_m - 1.0 for f in fixes])
    eyaw = np.array([f.yaw_rad - 0.3 for f in fixes])
    assert abs(ex.mean()) < 0.003 and ex.std() == pytest.approx(0.01, rel=0.2)
    assert eyaw.std() == pytest.approx(0.02, rel=0.2)
    assert all(f.marker_id == 1 for f in fixes)


def test_stargazer_dead_zone() -> None:
    w = SimWorld()
    g = _gazer(w, dead_zones=((-1.0, -1.0, 1.0, 1.0),))
    assert _collect(g, 1.0) == []
    assert g.in_dead_zone
    assert g.health.messages > 0  # "no marker" reports still arrive
    w.reset(3.0, 0.0)
    got = _collect_from(g, 1.0, 1.5)
    assert got and not g.in_dead_zone


def _collect_from(g: FakeStarGazer, t0: float, t1: float) -> list[PositionFix]:
    out = []
    for now in _ticks(t0, t1):
        g.poll(now)
        fix = g.take_fix()
        if fix is not None:
            out.append(fix)
    return out


def test_stargazer_dropout_statistics() -> None:
    g = _gazer(SimWorld(), dropout_prob=0.3, rate_hz=1000.0, latency_s=0.0)
    n = len(_collect(g, 3.0))
    measured = n + g.health.dropped
    assert measured == 3000
    assert g.health.dropped / measured == pytest.approx(0.3, abs=0.04)


def test_stargazer_outliers_are_gross() -> None:
    g = _gazer(SimWorld(), outlier_prob=1.0, noise_xy_m=0.0, latency_s=0.0)
    fixes = [f for _, f in _collect(g, 1.0)]
    assert fixes
    assert all(math.hypot(f.x_m, f.y_m) == pytest.approx(0.5) for f in fixes)


def test_stargazer_is_deterministic_per_seed() -> None:
    def run(seed: int) -> list[tuple[float, PositionFix]]:
        w = SimWorld()
        w.apply_torque(0.5, 0.3)
        return _collect(_gazer(w, seed, dropout_prob=0.2, outlier_prob=0.1), 2.0)

    assert run(7) == run(7)
    assert run(7) != run(8)


# ---------------------------------------------------------------- IMU


def test_imu_gyro_is_the_true_yaw_rate_plus_bias_under_slip() -> None:
    slip = StepSlip(0.1, 100.0, 0.05, 2.0, -2.0)  # the wheels spin 0.6 rad/s of yaw the body does not do
    w = SimWorld(slip=slip)
    w.apply_torque(0.6, -0.2)
    imu = FakeImu(FakeImuSettings(), w, seed=1)
    imu.open()
    err, slip_gap = [], []
    n = 0
    for now in _ticks(0.0, 2.0):
        imu.poll(now)
        sample = imu.latest()
        if sample is not None and sample.t_s == now:
            n += 1
            s = w.state()
            err.append(sample.gyro_z - imu.bias_radps - s.yaw_rate_radps)
            slip_gap.append(abs(sample.gyro_z - s.w_radps))
            assert sample.accel_z == GRAVITY_MPS2
            if now > 0.5:  # the skid is constant: the lateral specific force is the centripetal one
                assert sample.accel_y == pytest.approx(s.forward_mps * s.yaw_rate_radps, abs=2e-3)
            assert sample.yaw_rad == pytest.approx(s.phi_rad, abs=0.03)
    assert 398 <= n <= 402
    assert imu.bias_radps == 0.01
    assert max(abs(e) for e in err) < 5 * 0.002
    assert min(slip_gap[-100:]) > 0.3


def test_imu_accelerations_are_the_specific_force_with_the_skid() -> None:
    """a_x = v_x_dot - w v_y, a_y = v_y_dot + w v_x at P: a skid that builds up shows in a_y."""
    slip = StepSlip(0.2, 100.0, 0.3, 0.0, 0.0, ramp_s=0.4)
    w = SimWorld(slip=slip)
    w.reset(0.0, 0.0, 0.0, 0.5, 0.0)
    imu = FakeImu(FakeImuSettings(gyro_noise_radps=0.0, accel_bias_mps2=0.02), w)
    imu.open()
    lateral, integral = [], 0.0
    prev_t = None
    for now in _ticks(0.0, 1.5):
        imu.poll(now)
        sample = imu.latest()
        if sample is not None and sample.t_s == now:
            s = w.state()
            if prev_t is not None:
                integral += (sample.accel_y - 0.02 - s.forward_mps * s.yaw_rate_radps) * (now - prev_t)
            prev_t = now
            lateral.append(s.lateral_mps)
    assert integral == pytest.approx(lateral[-1] - lateral[0], abs=0.02)  # integrates to the skid


def test_imu_forward_acceleration_and_options() -> None:
    w = SimWorld()
    w.apply_torque(1.0, 1.0)
    cfg = FakeImuSettings(provides_yaw=False, gyro_noise_radps=0.0, gyro_bias_radps=0.0, rate_hz=100.0)
    imu = FakeImu(cfg, w)
    imu.open()
    for now in _ticks(0.0, 0.5):
        imu.poll(now)
    sample = imu.latest()
    assert sample is not None and math.isnan(sample.yaw_rad)
    a = 2.0 / (w.plant.params.wheel_radius_m * w.plant.params.m11)
    assert sample.accel_x == pytest.approx(a, rel=0.05)
    assert sample.gyro_z == 0.0


def test_imu_latency_and_bias_walk() -> None:
    w = SimWorld()
    imu = FakeImu(FakeImuSettings(latency_s=0.02, gyro_bias_walk=0.01), w, seed=2)
    imu.open()
    for now in _ticks(0.0, 1.0):
        imu.poll(now)
        s = imu.latest()
        if s is not None:
            assert s.t_s <= now - 0.02 + 1e-9
    assert imu.bias_radps != 0.01


# ---------------------------------------------------------------- ranges, obstacle, touch


def _ranges(world: SimWorld) -> FakeRangeSensors:
    r = FakeRangeSensors(FakeRangeSettings(noise_m=0.0), world)
    r.open()
    r.poll(0.0)
    return r


def test_range_sees_an_obstacle_ahead_not_one_behind() -> None:
    w = SimWorld(obstacles=[Obstacle(2.0, 0.0, 0.3)])
    r = _ranges(w)
    got = [x.range_m for x in r.latest() if x is not None]
    assert len(got) == 8
    assert got[0] == pytest.approx(2.0 - 0.3 - 0.35)
    assert math.isinf(got[4])  # the sensor facing backwards
    assert sum(math.isfinite(g) for g in got) == 1
    geo = r.geometry()
    assert len(geo) == r.count == 8 and geo[2].yaw_rad == pytest.approx(math.pi / 2)

    w2 = SimWorld(obstacles=[Obstacle(-2.0, 0.0, 0.3)])
    got2 = [x.range_m for x in _ranges(w2).latest() if x is not None]
    assert math.isinf(got2[0]) and got2[4] == pytest.approx(1.35)


def test_range_follows_the_robot_pose_and_max_range() -> None:
    w = SimWorld(obstacles=[Obstacle(0.0, 2.0, 0.3), Obstacle(10.0, 0.0, 0.3)])
    w.reset(0.0, 0.0, math.pi / 2)
    got = [x.range_m for x in _ranges(w).latest() if x is not None]
    assert got[0] == pytest.approx(1.35)
    assert math.isinf(got[6])  # obstacle at 10 m to the right of the robot: beyond 3 m


def test_range_rate() -> None:
    w = SimWorld()
    r = FakeRangeSensors(FakeRangeSettings(), w)
    r.open()
    for now in _ticks(0.0, 2.0):
        r.poll(now)
    assert 39 <= r.health.messages <= 41


def test_obstacle_detector() -> None:
    w = SimWorld(obstacles=[Obstacle(0.35 + 0.3 + 0.1, 0.0, 0.1)])
    det = FakeObstacleDetector(FakeObstacleSettings(), w)
    det.open()
    det.poll(0.0)
    s = det.latest()
    assert s is not None and s.detected and s.distance_m == pytest.approx(0.3)
    w.obstacles[:] = [Obstacle(2.0, 0.0, 0.1)]
    det.poll(0.1)
    s = det.latest()
    assert s is not None and not s.detected and math.isnan(s.distance_m)
    w.obstacles[:] = [Obstacle(-0.8, 0.0, 0.1)]  # close, but behind
    det.poll(0.2)
    s = det.latest()
    assert s is not None and not s.detected


def test_touch_pressed_on_overlap_and_override() -> None:
    w = SimWorld(obstacles=[Obstacle(0.5, 0.0, 0.2)])
    touch = FakeTouchSensor(FakeTouchSettings(), w)
    touch.open()
    touch.poll(0.0)
    s = touch.latest()
    assert s is not None and s.pressed
    w.touch_override = False
    touch.poll(0.01)
    s = touch.latest()
    assert s is not None and not s.pressed
    w.touch_override = None
    w.obstacles.clear()
    touch.poll(0.02)
    s = touch.latest()
    assert s is not None and not s.pressed
    w.touch_override = True
    touch.poll(0.03)
    s = touch.latest()
    assert s is not None and s.pressed
