"""Fake proximity devices over the world's circular obstacles: ultrasonic ranges, an obstacle
detector and a touch (bumper) sensor.

Why here together: all three ask the world the same geometric question (what lies in a cone from a
point on the body, what overlaps the footprint) at their own rate; ``SimWorld`` answers it.
A cone sees the nearest point of an obstacle that lies inside it, so an obstacle behind a sensor is
not seen; beyond the sensor's maximum range the reading is inf.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from wmr.drivers.interfaces import ObstacleState, RangeReading, RangeSensorGeometry, TouchState
from wmr.drivers.settings import check_settings, setting
from wmr.drivers.sim.world import FakeDriver, Schedule, SimWorld
from wmr.drivers.ultrasonic_ring import DEFAULT_RING, RING_RADIUS_M, RingReadout, check_ring


@dataclass(frozen=True, slots=True)
class FakeRangeSettings:
    """Settings of the fake ultrasonic ring."""

    sensors: tuple[tuple[float, ...], ...] = setting(
        DEFAULT_RING, doc="per sensor (x_m, y_m, yaw_rad, fov_rad, max_range_m) in P's body frame"
    )
    rate_hz: float = setting(20.0, unit="Hz", gt=0.0, doc="measurement rate (all sensors together)")
    noise_m: float = setting(0.01, unit="m", min=0.0, doc="std of the range noise")

    def __post_init__(self) -> None:
        check_settings(self)
        check_ring(self.sensors)


class FakeRangeSensors(RingReadout, FakeDriver):
    """A set of ultrasonic range sensors on the robot."""

    def __init__(self, settings: FakeRangeSettings, world: SimWorld, *, seed: int = 0) -> None:
        super().__init__("fake_ranges", world, seed)
        self.settings = settings
        self._geometry = tuple(RangeSensorGeometry(*row) for row in settings.sensors)
        self._schedule = Schedule(settings.rate_hz)
        self._latest: tuple[RangeReading | None, ...] = (None,) * len(self._geometry)

    def _poll(self, now_s: float) -> None:
        if not self._schedule.due(now_s):
            return
        world = self.world
        noise = self.settings.noise_m
        out = []
        for i, g in enumerate(self._geometry):
            x, y, heading = world.body_to_map(g.x_m, g.y_m, g.yaw_rad)
            r = world.cone_range(x, y, heading, g.fov_rad, g.max_range_m)
            e = self._rng.gauss(0.0, noise)  # drawn for every sensor, seen or not: stable streams
            if math.isfinite(r):
                r = max(0.0, r + e)
            out.append(RangeReading(now_s, i, r))
        self._latest = tuple(out)
        self._received(now_s)


@dataclass(frozen=True, slots=True)
class FakeObstacleSettings:
    """Settings of the fake obstacle detector (a single forward-facing cone)."""

    x_m: float = setting(RING_RADIUS_M, unit="m", doc="position on the body (P's frame), forward")
    y_m: float = setting(0.0, unit="m", doc="position on the body, left")
    yaw_rad: float = setting(0.0, unit="rad", doc="direction it faces on the body")
    fov_rad: float = setting(math.radians(30.0), unit="rad", gt=0.0, lt=math.pi, doc="field of view")
    range_m: float = setting(0.5, unit="m", gt=0.0, doc="detection range")
    rate_hz: float = setting(20.0, unit="Hz", gt=0.0, doc="report rate")
    reports_distance: bool = setting(True, doc="whether the device gives a distance (else nan)")
    noise_m: float = setting(0.0, unit="m", min=0.0, doc="std of the distance noise")

    def __post_init__(self) -> None:
        check_settings(self)


class FakeObstacleDetector(FakeDriver):
    """Detected when an obstacle lies within range_m in the detector's cone."""

    def __init__(self, settings: FakeObstacleSettings, world: SimWorld, *, seed: int = 0) -> None:
        super().__init__("fake_obstacle", world, seed)
        self.settings = settings
        self._schedule = Schedule(settings.rate_hz)
        self._latest: ObstacleState | None = None

    def latest(self) -> ObstacleState | None:
        return self._latest

    def _poll(self, now_s: float) -> None:
        if not self._schedule.due(now_s):
            return
        cfg = self.settings
        x, y, heading = self.world.body_to_map(cfg.x_m, cfg.y_m, cfg.yaw_rad)
        r = self.world.cone_range(x, y, heading, cfg.fov_rad, cfg.range_m)
        e = self._rng.gauss(0.0, cfg.noise_m)
        detected = math.isfinite(r)
        dist = max(0.0, r + e) if detected and cfg.reports_distance else math.nan
        self._latest = ObstacleState(now_s, detected, dist)
        self._received(now_s)


@dataclass(frozen=True, slots=True)
class FakeTouchSettings:
    """Settings of the fake touch sensor (the footprint is SimWorld.robot_radius_m around P)."""

    rate_hz: float = setting(100.0, unit="Hz", gt=0.0, doc="report rate")

    def __post_init__(self) -> None:
        check_settings(self)


class FakeTouchSensor(FakeDriver):
    """Pressed while an obstacle overlaps the footprint, or as SimWorld.touch_override says."""

    def __init__(self, settings: FakeTouchSettings, world: SimWorld, *, seed: int = 0) -> None:
        super().__init__("fake_touch", world, seed)
        self.settings = settings
        self._schedule = Schedule(settings.rate_hz)
        self._latest: TouchState | None = None

    def latest(self) -> TouchState | None:
        return self._latest

    def _poll(self, now_s: float) -> None:
        if not self._schedule.due(now_s):
            return
        self._latest = TouchState(now_s, self.world.touching())
        self._received(now_s)
