"""One contract suite per driver interface, run against every backend in BACKEND_CASES.

To check another backend (a real driver over an emulator, say), append a BackendCase whose factory
builds it on the given SimWorld: every test of its kind then runs against it unchanged.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import pytest

from drivers import registry
from drivers.fake.world import Obstacle, SimWorld
from drivers.interfaces import (
    Driver,
    DriverHealth,
    Imu,
    ObstacleDetector,
    PositionSensor,
    RangeSensors,
    TouchSensor,
    WheelDrives,
)

DT = 0.001  # the loop's tick


@dataclass(frozen=True)
class BackendCase:
    kind: str
    backend: str
    make: Callable[[SimWorld, int], Driver]

    def __str__(self) -> str:
        return f"{self.kind}-{self.backend}"


def _registry_case(kind: str, backend: str) -> BackendCase:
    def make(world: SimWorld, seed: int) -> Driver:
        settings = registry.settings_type(kind, backend)()
        return registry.create(kind, backend, settings, world=world, seed=seed)

    return BackendCase(kind, backend, make)


BACKEND_CASES: list[BackendCase] = [_registry_case(kind, "fake") for kind in registry.known_kinds()]


def _cases(kind: str | None = None) -> list[Any]:
    return [pytest.param(c, id=str(c)) for c in BACKEND_CASES if kind is None or c.kind == kind]


@pytest.fixture
def world() -> SimWorld:
    """A robot moving forward and turning, with obstacles ahead, aside and touching-distance close."""
    w = SimWorld(obstacles=[Obstacle(1.2, 0.0, 0.2), Obstacle(0.0, 1.5, 0.3), Obstacle(-2.0, -1.0, 0.4)])
    w.apply_torque(0.6, 0.4)
    return w


def _run(driver: Driver, t0: float, t1: float) -> Iterator[float]:
    """Poll at the loop rate from t0 to t1 (exclusive), yielding each tick's time after the poll."""
    for k in range(round((t1 - t0) / DT)):
        now = t0 + k * DT
        driver.poll(now)
        yield now


def _poll_until(driver: Driver, t0: float, t1: float) -> float:
    """Poll from t0 to t1 (exclusive); the time of the last poll."""
    last = t0
    for last in _run(driver, t0, t1):  # noqa: B007 - the last value is the point
        pass
    return last


def _sample(driver: Driver) -> Any:
    """The driver's latest sample (for a position sensor: the fix taken now, if any)."""
    if isinstance(driver, PositionSensor):
        return driver.take_fix()
    return driver.latest()  # type: ignore[attr-defined]


def _values(sample: Any) -> list[tuple[float, list[float]]]:
    """(t_s, numbers that must be finite) of a sample of any kind."""
    if isinstance(sample, tuple) and sample and not hasattr(sample, "_fields"):  # ranges: one per sensor
        out: list[tuple[float, list[float]]] = []
        for r in sample:
            if r is not None:
                assert not math.isnan(r.range_m) and r.range_m >= 0.0
                out.append((r.t_s, []))
        return out
    fields = sample._asdict()
    t = fields.pop("t_s")
    if "distance_m" in fields:  # nan when nothing detected or no distance given
        d = fields.pop("distance_m")
        assert math.isnan(d) or d >= 0.0
    if "yaw_rad" in fields and "gyro_z" in fields:  # nan when the IMU gives no attitude
        fields.pop("yaw_rad")
    return [(t, [float(v) for v in fields.values()])]


# ---------------------------------------------------------------- every interface


@pytest.mark.parametrize("case", _cases())
def test_implements_its_interface(case: BackendCase, world: SimWorld) -> None:
    driver = case.make(world, 0)
    assert isinstance(driver, Driver)
    assert isinstance(driver, registry.INTERFACES[case.kind])
    assert isinstance(driver.name, str) and driver.name
    assert isinstance(driver.health, DriverHealth)


@pytest.mark.parametrize("case", _cases())
def test_health_counters_move(case: BackendCase, world: SimWorld) -> None:
    driver = case.make(world, 0)
    driver.open()
    before = driver.health.messages
    last = _poll_until(driver, 0.0, 0.5)
    assert driver.health.messages > before
    assert 0.0 <= driver.health.last_rx_s <= last
    assert driver.health.as_dict()["messages"] == driver.health.messages
    driver.close()


@pytest.mark.parametrize("case", _cases())
def test_poll_without_new_data_is_quick_and_keeps_the_sample(case: BackendCase, world: SimWorld) -> None:
    driver = case.make(world, 0)
    driver.open()
    now = _poll_until(driver, 0.0, 0.3)
    if isinstance(driver, PositionSensor):
        kept = driver.in_dead_zone
    else:
        kept = _sample(driver)
        assert kept is not None
    t = time.perf_counter()
    for _ in range(200):
        driver.poll(now)  # same instant: nothing new can have arrived
    per_poll = (time.perf_counter() - t) / 200
    assert per_poll < 0.002
    if isinstance(driver, PositionSensor):
        assert driver.in_dead_zone == kept
    else:
        assert _sample(driver) == kept
    driver.close()


@pytest.mark.parametrize("case", _cases())
def test_samples_are_finite_with_increasing_times(case: BackendCase, world: SimWorld) -> None:
    driver = case.make(world, 0)
    driver.open()
    times: list[float] = []
    last: Any = None
    for now in _run(driver, 0.0, 1.0):
        sample = _sample(driver)
        if sample is None or sample == last:
            continue
        last = sample
        for t, numbers in _values(sample):
            assert t <= now + 1e-12
            assert all(math.isfinite(v) for v in numbers), sample
            times.append(t)
    assert len(times) >= 2
    distinct = sorted(set(times))
    assert distinct == sorted(distinct) and all(b > a for a, b in itertools.pairwise(distinct))
    assert times == sorted(times)
    driver.close()


# ---------------------------------------------------------------- wheel drives


@pytest.mark.parametrize("case", _cases("drives"))
def test_drives_ignore_commands_until_active(case: BackendCase, world: SimWorld) -> None:
    drives = case.make(world, 0)
    assert isinstance(drives, WheelDrives)
    drives.open()
    drives.poll(0.0)
    assert not drives.enabled
    drives.command(2.0, -1.0)
    drives.write(0.0)
    assert world.torque == (0.0, 0.0)
    drives.activate()
    assert drives.enabled
    assert drives.fault == ""
    drives.write(0.001)
    assert world.torque == (0.0, 0.0)  # the command given before activate was not kept
    drives.command(2.0, -1.0)
    drives.write(0.002)
    assert world.torque == (2.0, -1.0)
    drives.poll(0.003)
    st = drives.latest()
    assert st is not None and (st.tau_r_nm, st.tau_l_nm) == (2.0, -1.0)
    drives.close()


@pytest.mark.parametrize("case", _cases("drives"))
def test_drives_deactivate_sends_zero_torque(case: BackendCase, world: SimWorld) -> None:
    drives = case.make(world, 0)
    assert isinstance(drives, WheelDrives)
    drives.open()
    drives.activate()
    drives.command(1.5, 1.5)
    drives.write(0.0)
    assert world.torque == (1.5, 1.5)
    drives.deactivate()
    assert world.torque == (0.0, 0.0)
    assert not drives.enabled
    drives.command(1.0, 1.0)
    drives.write(0.01)
    assert world.torque == (0.0, 0.0)
    drives.activate()
    drives.write(0.02)
    assert world.torque == (0.0, 0.0)  # the command does not survive a deactivate
    drives.command(1.0, 1.0)
    drives.write(0.03)
    drives.close()
    assert world.torque == (0.0, 0.0)


# ---------------------------------------------------------------- position


@pytest.mark.parametrize("case", _cases("position"))
def test_take_fix_returns_each_fix_once(case: BackendCase, world: SimWorld) -> None:
    sensor = case.make(world, 0)
    assert isinstance(sensor, PositionSensor)
    sensor.open()
    fixes = []
    for _ in _run(sensor, 0.0, 1.0):
        fix = sensor.take_fix()
        if fix is not None:
            fixes.append(fix)
            assert sensor.take_fix() is None
    assert len(fixes) >= 3
    assert len(set(fixes)) == len(fixes)
    assert all(b.t_s > a.t_s for a, b in itertools.pairwise(fixes))
    sensor.close()


# ---------------------------------------------------------------- the others


@pytest.mark.parametrize("case", _cases("ranges"))
def test_ranges_one_entry_per_sensor(case: BackendCase, world: SimWorld) -> None:
    ranges = case.make(world, 0)
    assert isinstance(ranges, RangeSensors)
    ranges.open()
    assert len(ranges.latest()) == ranges.count
    for _ in _run(ranges, 0.0, 0.2):
        pass
    got = ranges.latest()
    assert len(got) == ranges.count
    assert [r.sensor for r in got if r is not None] == list(range(ranges.count))


@pytest.mark.parametrize("case", _cases("imu") + _cases("obstacle") + _cases("touch"))
def test_nothing_before_the_first_sample(case: BackendCase, world: SimWorld) -> None:
    driver = case.make(world, 0)
    assert isinstance(driver, Imu | ObstacleDetector | TouchSensor)
    assert driver.latest() is None
    driver.open()
    driver.poll(0.0)
    assert driver.latest() is not None or case.kind == "imu"
