"""The default ultrasonic ring: the geometry a robot's range sensors have unless its config says otherwise.

Shared by the real sensor-board driver and the simulated ring (drivers/sim/fake/ranges.py), so the two
describe the same robot; neither owns it. ``RingReadout``: their RangeSensors accessors.
"""

from __future__ import annotations

import math

from wmr.drivers.interfaces import RangeReading, RangeSensorGeometry
from wmr.drivers.settings import SettingError, check_rows

RING_RADIUS_M = 0.35
_RING_FOV_RAD = math.radians(30.0)
_RING_RANGE_M = 3.0
#: A ring of 8 sensors around a 0.35 m radius body, facing outwards: (x, y, yaw, fov, max range).
DEFAULT_RING: tuple[tuple[float, ...], ...] = tuple(
    (
        round(RING_RADIUS_M * math.cos(k * math.pi / 4.0), 12),
        round(RING_RADIUS_M * math.sin(k * math.pi / 4.0), 12),
        k * math.pi / 4.0 if k <= 4 else (k - 8) * math.pi / 4.0,
        _RING_FOV_RAD,
        _RING_RANGE_M,
    )
    for k in range(8)
)


def check_ring(sensors: tuple[tuple[float, ...], ...]) -> None:
    """A ``sensors`` setting: rows of (x_m, y_m, yaw_rad, fov_rad, max_range_m), each fov in (0, pi) and
    each range > 0 (SettingError naming the row otherwise)."""
    check_rows("sensors", sensors, 5, "(x_m, y_m, yaw_rad, fov_rad, max_range_m)")
    for i, row in enumerate(sensors):
        if not 0.0 < row[3] < math.pi:
            raise SettingError(f"sensors[{i}][3]", "a field of view > 0 and < 3.14159 rad", row[3])
        if not row[4] > 0.0:
            raise SettingError(f"sensors[{i}][4]", "a maximum range > 0 m", row[4])


class RingReadout:
    """``count``, ``geometry()`` and ``latest()`` of a RangeSensors, from its ``_geometry`` and ``_latest``."""

    _geometry: tuple[RangeSensorGeometry, ...]
    _latest: tuple[RangeReading | None, ...]

    @property
    def count(self) -> int:
        return len(self._geometry)

    def geometry(self) -> tuple[RangeSensorGeometry, ...]:
        return self._geometry

    def latest(self) -> tuple[RangeReading | None, ...]:
        return self._latest
