"""The default ultrasonic ring: the geometry a robot's range sensors have unless its config says otherwise.

Shared by the real sensor-board driver and the simulated ring (drivers/sim/fake/ranges.py), so the two
describe the same robot; neither owns it. ``RingReadout``: their RangeSensors accessors.
"""

from __future__ import annotations

import math

from wmr.drivers.interfaces import RangeReading, RangeSensorGeometry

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
