"""Backends by name: (kind, backend) -> driver class and settings class, imported only when asked for.

Why lazy: a real backend pulls in python-can, pyserial or zenoh; a robot that uses only some of them,
and every tool that just lists backends, must not import (or even have) the others.

Construction convention: backends in ``WORLD_BACKENDS`` (fakes, emulator-fed drivers) are built as
``Cls(settings, world, seed=seed)`` and need a SimWorld; the others as ``Cls(settings)``.
To add a backend, add a row to BACKENDS (and to WORLD_BACKENDS if it reads the simulated world).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any, cast

from drivers.errors import DriverConfigError
from drivers.interfaces import (
    Driver,
    Imu,
    ObstacleDetector,
    PositionSensor,
    RangeSensors,
    TouchSensor,
    WheelDrives,
)

if TYPE_CHECKING:
    from drivers.fake.world import SimWorld

#: The device kinds and the interface a backend of that kind implements.
INTERFACES: dict[str, type] = {
    "drives": WheelDrives,
    "position": PositionSensor,
    "imu": Imu,
    "ranges": RangeSensors,
    "obstacle": ObstacleDetector,
    "touch": TouchSensor,
}

#: (kind, backend) -> ("module:DriverClass", "module:SettingsClass").
BACKENDS: dict[tuple[str, str], tuple[str, str]] = {
    ("drives", "fake"): ("drivers.fake.drives:FakeWheelDrives", "drivers.fake.drives:FakeDriveSettings"),
    ("position", "fake"): (
        "drivers.fake.stargazer:FakeStarGazer",
        "drivers.fake.stargazer:FakeStarGazerSettings",
    ),
    ("imu", "fake"): ("drivers.fake.imu:FakeImu", "drivers.fake.imu:FakeImuSettings"),
    ("ranges", "fake"): ("drivers.fake.ranges:FakeRangeSensors", "drivers.fake.ranges:FakeRangeSettings"),
    ("obstacle", "fake"): (
        "drivers.fake.ranges:FakeObstacleDetector",
        "drivers.fake.ranges:FakeObstacleSettings",
    ),
    ("touch", "fake"): ("drivers.fake.ranges:FakeTouchSensor", "drivers.fake.ranges:FakeTouchSettings"),
    # Real devices.
    ("drives", "cia402"): ("drivers.cia402.driver:Cia402Drives", "drivers.cia402.settings:Cia402Settings"),
    ("position", "stargazer"): (
        "drivers.stargazer.driver:StarGazerSensor",
        "drivers.stargazer.driver:StarGazerSettings",
    ),
    ("imu", "witmotion"): (
        "drivers.witmotion.driver:WitMotionImu",
        "drivers.witmotion.driver:WitMotionSettings",
    ),
    ("ranges", "sensorboard"): (
        "drivers.sensorboard.driver:SensorBoardRanges",
        "drivers.sensorboard.driver:SensorBoardSettings",
    ),
    ("obstacle", "sensorboard"): (
        "drivers.sensorboard.driver:SensorBoardObstacle",
        "drivers.sensorboard.driver:SensorBoardSettings",
    ),
    ("touch", "sensorboard"): (
        "drivers.sensorboard.driver:SensorBoardTouch",
        "drivers.sensorboard.driver:SensorBoardSettings",
    ),
}

#: Backends built with the simulated world.
WORLD_BACKENDS: frozenset[tuple[str, str]] = frozenset(k for k in BACKENDS if k[1] == "fake")


def known_kinds() -> list[str]:
    return list(INTERFACES)


def known_backends(kind: str) -> list[str]:
    """The backend names registered for a kind, sorted (DriverConfigError for an unknown kind)."""
    if kind not in INTERFACES:
        raise DriverConfigError(f"unknown device kind {kind!r}; known kinds: {', '.join(INTERFACES)}")
    return sorted(b for k, b in BACKENDS if k == kind)


def _entry(kind: str, backend: str) -> tuple[str, str]:
    known = known_backends(kind)
    entry = BACKENDS.get((kind, backend))
    if entry is None:
        raise DriverConfigError(
            f"unknown {kind} backend {backend!r}; known {kind} backends: {', '.join(known) or 'none'}"
        )
    return entry


def _load(ref: str) -> Any:
    module, _, attr = ref.partition(":")
    try:
        return getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as exc:
        raise DriverConfigError(f"backend {ref} cannot be loaded: {exc}") from exc


def settings_type(kind: str, backend: str) -> type:
    """The settings class of a backend (imports its module)."""
    cls: type = _load(_entry(kind, backend)[1])
    return cls


def create(kind: str, backend: str, settings: Any, *, world: SimWorld | None = None, seed: int = 0) -> Driver:
    """Build a driver of a kind from its backend name and settings (an instance of settings_type)."""
    driver_ref, _ = _entry(kind, backend)
    expected = settings_type(kind, backend)
    if not isinstance(settings, expected):
        raise DriverConfigError(
            f"{kind} backend {backend!r} needs {expected.__name__} settings, got {type(settings).__name__}"
        )
    cls = _load(driver_ref)
    if (kind, backend) in WORLD_BACKENDS:
        if world is None:
            raise DriverConfigError(
                f"{kind} backend {backend!r} runs on the simulated world: give it a SimWorld"
            )
        driver = cls(settings, world, seed=seed)
    else:
        driver = cls(settings)
    if not isinstance(driver, INTERFACES[kind]):
        raise DriverConfigError(f"{driver_ref} does not implement {INTERFACES[kind].__name__}")
    return cast(Driver, driver)
