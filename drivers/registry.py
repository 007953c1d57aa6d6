"""Backends by name: (kind, backend) -> driver and settings, imported only when asked for.

Why lazy: a real backend pulls in python-can, pyserial or zenoh; a robot that uses only some of them,
and every tool that just lists backends, must not import (or even have) the others.

Construction convention, by where a backend's device lives:
- real devices: ``Cls(settings, transports=...)``, their buses and ports opened through the given
  ``TransportFactory`` (the real devices by default; recording and replay pass their own);
- ``fake`` (``WORLD_BACKENDS``): ``Cls(settings, world, seed=seed)``, reading the simulated world;
- ``emulated`` (``EMULATED_BACKENDS``): ``make(settings, host, transports)``, a factory that starts the
  device's emulator on the simulated robot (a ``SimHost``) and returns the real driver connected to it.
To add a backend, add a row to BACKENDS.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any, cast

from wmr.drivers.errors import DriverConfigError
from wmr.drivers.interfaces import (
    Driver,
    Imu,
    ObstacleDetector,
    PositionSensor,
    RangeSensors,
    TouchSensor,
    WheelDrives,
)
from wmr.drivers.transport import REAL_DEVICES, TransportFactory

if TYPE_CHECKING:
    from wmr.drivers.sim.host import SimHost
    from wmr.drivers.sim.world import SimWorld

#: The device kinds and the interface a backend of that kind implements.
INTERFACES: dict[str, type] = {
    "drives": WheelDrives,
    "position": PositionSensor,
    "imu": Imu,
    "ranges": RangeSensors,
    "obstacle": ObstacleDetector,
    "touch": TouchSensor,
}

#: The device kinds, in the order a robot's devices are built, listed and supervised: defined here only.
KINDS: tuple[str, ...] = tuple(INTERFACES)

#: (kind, backend) -> ("module:DriverClass", "module:SettingsClass").
BACKENDS: dict[tuple[str, str], tuple[str, str]] = {
    ("drives", "fake"): (
        "wmr.drivers.sim.fake.drives:FakeWheelDrives",
        "wmr.drivers.sim.fake.drives:FakeDriveSettings",
    ),
    ("position", "fake"): (
        "wmr.drivers.sim.fake.stargazer:FakeStarGazer",
        "wmr.drivers.sim.fake.stargazer:FakeStarGazerSettings",
    ),
    ("imu", "fake"): ("wmr.drivers.sim.fake.imu:FakeImu", "wmr.drivers.sim.fake.imu:FakeImuSettings"),
    ("ranges", "fake"): (
        "wmr.drivers.sim.fake.ranges:FakeRangeSensors",
        "wmr.drivers.sim.fake.ranges:FakeRangeSettings",
    ),
    ("obstacle", "fake"): (
        "wmr.drivers.sim.fake.ranges:FakeObstacleDetector",
        "wmr.drivers.sim.fake.ranges:FakeObstacleSettings",
    ),
    ("touch", "fake"): (
        "wmr.drivers.sim.fake.ranges:FakeTouchSensor",
        "wmr.drivers.sim.fake.ranges:FakeTouchSettings",
    ),
    # Real devices.
    ("drives", "cia402"): (
        "wmr.drivers.cia402.driver:Cia402Drives",
        "wmr.drivers.cia402.settings:Cia402Settings",
    ),
    ("position", "stargazer"): (
        "wmr.drivers.stargazer.driver:StarGazerSensor",
        "wmr.drivers.stargazer.driver:StarGazerSettings",
    ),
    ("imu", "witmotion"): (
        "wmr.drivers.witmotion.driver:WitMotionImu",
        "wmr.drivers.witmotion.driver:WitMotionSettings",
    ),
    ("ranges", "sensorboard"): (
        "wmr.drivers.sensorboard.driver:SensorBoardRanges",
        "wmr.drivers.sensorboard.driver:SensorBoardSettings",
    ),
    ("obstacle", "sensorboard"): (
        "wmr.drivers.sensorboard.driver:SensorBoardObstacle",
        "wmr.drivers.sensorboard.driver:SensorBoardSettings",
    ),
    ("touch", "sensorboard"): (
        "wmr.drivers.sensorboard.driver:SensorBoardTouch",
        "wmr.drivers.sensorboard.driver:SensorBoardSettings",
    ),
    # The real drivers against device emulators on the simulated robot.
    ("drives", "emulated"): (
        "wmr.drivers.sim.emulated:emulated_drives",
        "wmr.drivers.sim.emulated:EmulatedDrivesSettings",
    ),
    ("position", "emulated"): (
        "wmr.drivers.sim.emulated:emulated_stargazer",
        "wmr.drivers.sim.emulated:EmulatedStarGazerSettings",
    ),
    ("imu", "emulated"): (
        "wmr.drivers.sim.emulated:emulated_imu",
        "wmr.drivers.sim.emulated:EmulatedImuSettings",
    ),
    ("ranges", "emulated"): (
        "wmr.drivers.sim.emulated:emulated_ranges",
        "wmr.drivers.sim.emulated:EmulatedBoardSettings",
    ),
    ("obstacle", "emulated"): (
        "wmr.drivers.sim.emulated:emulated_obstacle",
        "wmr.drivers.sim.emulated:EmulatedBoardSettings",
    ),
    ("touch", "emulated"): (
        "wmr.drivers.sim.emulated:emulated_touch",
        "wmr.drivers.sim.emulated:EmulatedBoardSettings",
    ),
}

#: Backends that read the simulated world directly (fakes).
WORLD_BACKENDS: frozenset[tuple[str, str]] = frozenset(k for k in BACKENDS if k[1] == "fake")
#: Backends whose device is an emulator on the simulated robot.
EMULATED_BACKENDS: frozenset[tuple[str, str]] = frozenset(k for k in BACKENDS if k[1] == "emulated")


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


def create(
    kind: str,
    backend: str,
    settings: Any,
    *,
    world: SimWorld | None = None,
    seed: int = 0,
    transports: TransportFactory | None = None,
    sim: SimHost | None = None,
) -> Driver:
    """Build a driver of a kind from its backend name and settings (an instance of settings_type).

    ``transports``: where real drivers open their buses and ports (the real devices when None).
    ``sim``: the simulated robot for fake and emulated backends (``world`` alone serves fakes).
    """
    driver_ref, _ = _entry(kind, backend)
    expected = settings_type(kind, backend)
    if not isinstance(settings, expected):
        raise DriverConfigError(
            f"{kind} backend {backend!r} needs {expected.__name__} settings, got {type(settings).__name__}"
        )
    make = _load(driver_ref)
    key = (kind, backend)
    refused = f"{kind} backend {backend!r} runs on the simulated world: give it"
    if key in WORLD_BACKENDS:
        world = sim.world if sim is not None else world
        if world is None:
            raise DriverConfigError(f"{refused} a SimWorld")
        driver = make(settings, world, seed=seed)
    elif key in EMULATED_BACKENDS:
        if sim is None:
            raise DriverConfigError(f"{refused} a SimHost")
        driver = make(settings, sim, transports if transports is not None else REAL_DEVICES)
    else:
        driver = make(settings, transports=transports)
    if not isinstance(driver, INTERFACES[kind]):
        raise DriverConfigError(f"{driver_ref} does not implement {INTERFACES[kind].__name__}")
    return cast(Driver, driver)
