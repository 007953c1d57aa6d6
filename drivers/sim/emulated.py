"""Emulated backends: the real driver of a device kind, talking its wire protocol to a device emulator.

``backend: emulated`` (or ``sim.devices: emulated``, which selects it for every fake device) runs the
real CiA 402, StarGazer, WitMotion and sensor-board drivers end to end, against emulators fed from the
simulated plant (wmr.drivers.sim.host): CiA 402 drives and the sensor board on a private python-can
``virtual`` bus (or on SocketCAN: ``sim.can_interface``/``sim.can_channel``), the StarGazer and the
IMU on pseudo-terminals. The emulator settings are the backend's own; the real driver's settings are derived from them and are what a recording stores, so a replay
builds the real driver alone.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from wmr.drivers.cia402.driver import Cia402Drives
from wmr.drivers.cia402.settings import Cia402Settings
from wmr.drivers.sensorboard.driver import (
    SensorBoardObstacle,
    SensorBoardRanges,
    SensorBoardSettings,
    SensorBoardTouch,
)
from wmr.drivers.settings import check_settings, setting
from wmr.drivers.sim.emulators.cia402_drive import Cia402DriveEmulator
from wmr.drivers.sim.emulators.sensorboard import SensorBoardEmulator
from wmr.drivers.sim.emulators.stargazer import StarGazerEmulator
from wmr.drivers.sim.emulators.witmotion import WitMotionEmulator
from wmr.drivers.sim.host import SimHost
from wmr.drivers.sim.world import SimWorld
from wmr.drivers.stargazer.driver import StarGazerSensor, StarGazerSettings
from wmr.drivers.transport import TransportFactory
from wmr.drivers.witmotion.driver import WitMotionImu, WitMotionSettings

# The settings classes below are declarations (fields, units, bounds): alike in shape, not logic.


@dataclass(frozen=True, slots=True)
class EmulatedDrivesSettings:
    """Two emulated CiA 402 drives; the driver's supervision is looser than on the robot."""

    # The emulator is a thread of this process sharing a loaded machine: its answers can take longer
    # than a real drive's, and a start-up timeout would not replay bit for bit.
    heartbeat_timeout_s: float = setting(0.3, unit="s", gt=0.0, doc="driver's heartbeat supervision")
    pdo_timeout_s: float = setting(0.3, unit="s", gt=0.0, doc="driver's PDO feedback timeout")
    consumer_heartbeat_ms: int = setting(300, unit="ms", min=1, doc="the drives' consumer heartbeat time")
    sdo_timeout_s: float = setting(1.0, unit="s", gt=0.0, doc="driver's SDO answer timeout")
    startup_timeout_s: float = setting(3.0, unit="s", gt=0.0, doc="driver's bound of open() and activate()")

    def __post_init__(self) -> None:
        check_settings(self)


@dataclass(frozen=True, slots=True)
class EmulatedStarGazerSettings:
    """An emulated StarGazer on a pseudo-terminal."""

    rate_hz: float = setting(10.0, unit="Hz", gt=0.0, doc="fix rate")
    noise_xy_m: float = setting(0.01, unit="m", min=0.0, doc="std of the position noise")
    noise_yaw_rad: float = setting(0.01, unit="rad", min=0.0, doc="std of the heading noise")

    def __post_init__(self) -> None:
        check_settings(self)


@dataclass(frozen=True, slots=True)
class EmulatedImuSettings:
    """An emulated WitMotion IMU on a pseudo-terminal."""

    rate_hz: float = setting(200.0, unit="Hz", gt=0.0, doc="output rate")
    gyro_bias_radps: float = setting(0.01, unit="rad/s", doc="z gyro bias")
    gyro_noise_radps: float = setting(0.002, unit="rad/s", min=0.0, doc="std of the z gyro noise")

    def __post_init__(self) -> None:
        check_settings(self)


@dataclass(frozen=True, slots=True)
class EmulatedBoardSettings:
    """The emulated sensor board (ultrasonic ring, obstacle detector, bumpers), one per robot."""

    def __post_init__(self) -> None:
        check_settings(self)


def cia402_emulator(world: SimWorld, s: Cia402Settings, channel: str, seed: int = 0) -> Cia402DriveEmulator:
    """Two emulated drives on CAN ``channel`` of ``s.interface``, as the driver with settings ``s`` expects."""
    return Cia402DriveEmulator(
        world,
        interface=s.interface,
        channel=channel,
        node_ids=(s.right_node_id, s.left_node_id),
        master_node_id=s.master_node_id,
        counts_per_rev=s.counts_per_rev,
        gear_ratio=s.gear_ratio,
        signs=(s.right_sign, s.left_sign),
        seed=seed,
    )


def emulated_drives(
    settings: EmulatedDrivesSettings, host: SimHost, transports: TransportFactory
) -> Cia402Drives:
    s = dataclasses.replace(
        Cia402Settings(),
        interface=host.can_interface,
        channel=host.channel,
        heartbeat_timeout_s=settings.heartbeat_timeout_s,
        pdo_timeout_s=settings.pdo_timeout_s,
        consumer_heartbeat_ms=settings.consumer_heartbeat_ms,
        sdo_timeout_s=settings.sdo_timeout_s,
        startup_timeout_s=settings.startup_timeout_s,
    )

    def start(world: SimWorld, channel: str) -> Cia402DriveEmulator:
        emu = cia402_emulator(world, s, channel)
        emu.start()
        return emu

    host.emulator("drives", start)
    return Cia402Drives(s, transports=transports)


def emulated_stargazer(
    settings: EmulatedStarGazerSettings, host: SimHost, transports: TransportFactory
) -> StarGazerSensor:
    def start(world: SimWorld, channel: str) -> StarGazerEmulator:
        return StarGazerEmulator(
            world,
            rate_hz=settings.rate_hz,
            noise_xy_m=settings.noise_xy_m,
            noise_yaw_rad=settings.noise_yaw_rad,
        ).start()

    emu = host.emulator("position", start)
    # The emulator reports at once; the driver's latency correction is zero here.
    ps = dataclasses.replace(StarGazerSettings(), port=emu.path, latency_s=0.0)
    return StarGazerSensor(ps, transports=transports)


def emulated_imu(settings: EmulatedImuSettings, host: SimHost, transports: TransportFactory) -> WitMotionImu:
    def start(world: SimWorld, channel: str) -> WitMotionEmulator:
        return WitMotionEmulator(
            world,
            rate_hz=settings.rate_hz,
            gyro_bias_radps=settings.gyro_bias_radps,
            gyro_noise_radps=settings.gyro_noise_radps,
        ).start()

    emu = host.emulator("imu", start)
    return WitMotionImu(dataclasses.replace(WitMotionSettings(), port=emu.path), transports=transports)


def _board(host: SimHost) -> SensorBoardSettings:
    def start(world: SimWorld, channel: str) -> SensorBoardEmulator:
        return SensorBoardEmulator(world, channel=channel, interface=host.can_interface).start()

    host.emulator("sensorboard", start)
    return dataclasses.replace(SensorBoardSettings(), interface=host.can_interface, channel=host.channel)


def emulated_ranges(
    settings: EmulatedBoardSettings, host: SimHost, transports: TransportFactory
) -> SensorBoardRanges:
    return SensorBoardRanges(_board(host), transports=transports)


def emulated_obstacle(
    settings: EmulatedBoardSettings, host: SimHost, transports: TransportFactory
) -> SensorBoardObstacle:
    return SensorBoardObstacle(_board(host), transports=transports)


def emulated_touch(
    settings: EmulatedBoardSettings, host: SimHost, transports: TransportFactory
) -> SensorBoardTouch:
    return SensorBoardTouch(_board(host), transports=transports)
