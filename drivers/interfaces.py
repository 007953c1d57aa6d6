"""One interface per device kind. Real drivers, fakes and emulator-backed drivers implement these.

Lifecycle (DESIGN.md convention 5): ``open()`` -> opened (reading only) -> ``activate()`` -> active
(commands allowed) -> ``deactivate()`` (zero torque, disabled) -> ``close()``. ``poll(now_s)`` runs
once a tick in the read stage: it reads what the device sent without blocking, decodes it and keeps
the latest sample with its time. Times are the runtime's monotonic clock in seconds (``now_s``).
Samples carry the time they were *measured* when the device or the driver knows its latency,
else the time they were received.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol, cast, runtime_checkable


@dataclass(slots=True)
class DriverHealth:
    """Counters every driver keeps (telemetry, status, safety)."""

    messages: int = 0  # well-formed messages decoded
    malformed: int = 0  # frames/packets counted and skipped
    dropped: int = 0  # lost on the way (queue full, ENOBUFS, dropped by a fake)
    timeouts: int = 0
    errors: int = 0  # bus errors, EMCY, device-reported faults
    last_rx_s: float = -math.inf  # when the last good message arrived
    last_error: str = ""

    def as_dict(self) -> dict[str, float | int | str]:
        return {
            "messages": self.messages,
            "malformed": self.malformed,
            "dropped": self.dropped,
            "timeouts": self.timeouts,
            "errors": self.errors,
            "last_rx_s": self.last_rx_s if math.isfinite(self.last_rx_s) else None,  # type: ignore[dict-item]
            "last_error": self.last_error,
        }


class WheelState(NamedTuple):
    """Both wheels at t_s: angles (rad), rates (rad/s) and torque actual (N m), right then left."""

    t_s: float
    psi_r_rad: float
    psi_l_rad: float
    psi_r_dot: float
    psi_l_dot: float
    tau_r_nm: float
    tau_l_nm: float


class PositionFix(NamedTuple):
    """An absolute position fix of the robot's tracked point P in the map frame (StarGazer, after the
    mounting offset and axis convention have been applied). t_s is the measurement time."""

    t_s: float
    x_m: float
    y_m: float
    yaw_rad: float
    marker_id: int


class ImuSample(NamedTuple):
    """Body rates (rad/s), accelerations (m/s^2) and attitude (rad). Accelerations and attitude are nan
    until the device has sent them (a stream opened mid-cycle starts with rates alone); rates never are."""

    t_s: float
    gyro_x: float
    gyro_y: float
    gyro_z: float
    accel_x: float
    accel_y: float
    accel_z: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float


class RangeReading(NamedTuple):
    """One ultrasonic sensor's range (m; inf when nothing is in range) at t_s."""

    t_s: float
    sensor: int
    range_m: float


class ObstacleState(NamedTuple):
    t_s: float
    detected: bool
    distance_m: float  # nan when the detector gives no distance


class TouchState(NamedTuple):
    t_s: float
    pressed: bool


@runtime_checkable
class Driver(Protocol):
    name: str
    health: DriverHealth

    def open(self) -> None: ...

    def activate(self) -> None: ...

    def deactivate(self) -> None: ...

    def close(self) -> None: ...

    def poll(self, now_s: float) -> None: ...


@runtime_checkable
class WheelDrives(Driver, Protocol):
    """Both wheel drives (torque command; angle, rate, torque feedback; enable/disable)."""

    @property
    def enabled(self) -> bool: ...

    @property
    def fault(self) -> str:
        """Empty when healthy, else why (EMCY text, heartbeat lost, fault state)."""
        ...

    def latest(self) -> WheelState | None: ...

    def command(self, tau_r_nm: float, tau_l_nm: float) -> None:
        """Set the torque for the next write; ignored (zero sent) unless active."""
        ...

    def write(self, now_s: float) -> None:
        """Send the commanded torques: one bus transaction (SYNC + RPDOs on CAN)."""
        ...

    def quick_stop(self) -> None:
        """Stop both wheels on the drives' own quick stop ramp (CiA 402 quick stop, option code 2:
        decelerate, then torque off at standstill), so the stop does not depend on the host loop.
        Never blocks; torque commands are ignored until ``activate()``."""
        ...

    def reset_fault(self, now_s: float) -> str:
        """Try a fault reset of the drives (bounded time): "" once no fault remains, else why not."""
        ...


@runtime_checkable
class PositionSensor(Driver, Protocol):
    """An absolute position sensor (StarGazer): low rate, delayed, sometimes absent."""

    def take_fix(self) -> PositionFix | None:
        """The newest fix not yet taken (each fix is returned once), or None."""
        ...

    @property
    def in_dead_zone(self) -> bool: ...


@runtime_checkable
class Imu(Driver, Protocol):
    def latest(self) -> ImuSample | None: ...


@runtime_checkable
class RangeSensors(Driver, Protocol):
    @property
    def count(self) -> int: ...

    def latest(self) -> tuple[RangeReading | None, ...]:
        """One entry per sensor (None until it has reported)."""
        ...


@runtime_checkable
class ObstacleDetector(Driver, Protocol):
    def latest(self) -> ObstacleState | None: ...


@runtime_checkable
class TouchSensor(Driver, Protocol):
    def latest(self) -> TouchState | None: ...


@dataclass(frozen=True, slots=True)
class RangeSensorGeometry:
    """Where an ultrasonic sensor sits on the robot (body frame of P, REP-103) and what it sees."""

    x_m: float
    y_m: float
    yaw_rad: float
    fov_rad: float = math.radians(30.0)
    max_range_m: float = 3.0


@dataclass(slots=True)
class DriverSet:
    """The devices of one robot, as the runtime holds them."""

    drives: WheelDrives
    position: PositionSensor | None = None
    imu: Imu | None = None
    ranges: RangeSensors | None = None
    obstacle: ObstacleDetector | None = None
    touch: TouchSensor | None = None
    extra: list[Driver] = field(default_factory=list)

    @classmethod
    def of_kinds(cls, made: Mapping[str, object]) -> DriverSet:
        """The set of the devices in ``made``, keyed by device kind (``drives`` required)."""
        return cls(
            drives=cast(WheelDrives, made["drives"]),
            position=cast(PositionSensor | None, made.get("position")),
            imu=cast(Imu | None, made.get("imu")),
            ranges=cast(RangeSensors | None, made.get("ranges")),
            obstacle=cast(ObstacleDetector | None, made.get("obstacle")),
            touch=cast(TouchSensor | None, made.get("touch")),
        )

    def all(self) -> list[Driver]:
        out: list[Driver] = [self.drives]
        for d in (self.position, self.imu, self.ranges, self.obstacle, self.touch):
            if d is not None:
                out.append(d)
        return out + self.extra


class SimulatedPlant(Protocol):
    """The simulated robot behind fake or emulated devices, as the loop may see it (wmr.drivers.sim.host).

    ``fed_by_loop``: the loop advances it between ticks (fakes); False when device emulators advance it
    on their own clock, as real devices do not wait for the controller. ``true_position`` is P's true
    position, for the estimator's error in the run summary.
    """

    @property
    def fed_by_loop(self) -> bool: ...

    def advance(self, t_s: float) -> None: ...

    def true_position(self) -> tuple[float, float]: ...
