"""Which proximity sensors protect which direction of travel, precomputed once per robot.

A differential-drive robot translates along its body x axis only (the lateral skid is small and not
steered), so there are two directions of travel: forward (+x) and backward (-x). A sensor protects
a direction when that direction lies inside its field of view widened by a margin:

    angle(sensor axis, direction) <= fov / 2 + margin   <=>   u . d >= cos(fov / 2 + margin)

with u the sensor's unit vector in the body frame (REP-103: x forward, y left). A sensor facing
sideways therefore does not stop forward motion, and one facing backward does not either: an obstacle
behind does not stop the robot driving away from it. Everything is computed at construction; the
per-tick work is a minimum over a short tuple of indices (:func:`min_range`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from wmr.drivers.interfaces import RangeSensorGeometry

__all__ = ["BACKWARD", "FORWARD", "SensorCone", "SensorLayout", "min_range"]

FORWARD = 1
BACKWARD = -1


@dataclass(frozen=True, slots=True)
class SensorCone:
    """One sensor's precomputed view: unit vector (ux, uy) of its axis and its half field of view."""

    name: str
    ux: float
    uy: float
    half_fov_rad: float
    max_range_m: float

    @classmethod
    def of(cls, name: str, g: RangeSensorGeometry) -> SensorCone:
        if not (math.isfinite(g.yaw_rad) and math.isfinite(g.fov_rad) and 0.0 < g.fov_rad < 2.0 * math.pi):
            raise ValueError(f"{name}: yaw_rad and fov_rad must be finite, 0 < fov < 2 pi, got {g!r}")
        return cls(name, math.cos(g.yaw_rad), math.sin(g.yaw_rad), 0.5 * g.fov_rad, g.max_range_m)

    def sees(self, dx: float, dy: float, margin_rad: float) -> bool:
        """Does the unit direction (dx, dy) lie within half FOV + margin of this sensor's axis?"""
        reach = self.half_fov_rad + margin_rad
        if reach >= math.pi:
            return True
        # 1e-12: a direction exactly on the edge (e.g. a 90 deg sensor with a 90 deg reach) counts.
        return self.ux * dx + self.uy * dy >= math.cos(reach) - 1e-12


@dataclass(frozen=True, slots=True)
class SensorLayout:
    """The range sensors (in the runtime's sensor order) and the obstacle detector, by direction.

    ``forward`` / ``backward``: indices of the range sensors protecting that direction;
    ``detector_forward`` / ``detector_backward``: whether the obstacle detector protects it.
    """

    cones: tuple[SensorCone, ...]
    detector: SensorCone | None
    forward: tuple[int, ...]
    backward: tuple[int, ...]
    detector_forward: bool
    detector_backward: bool

    @classmethod
    def build(
        cls,
        ranges: tuple[RangeSensorGeometry, ...],
        detector: RangeSensorGeometry | None,
        margin_deg: float,
    ) -> SensorLayout:
        margin = math.radians(margin_deg)
        cones = tuple(SensorCone.of(f"ultrasonic {i}", g) for i, g in enumerate(ranges))
        det = SensorCone.of("obstacle detector", detector) if detector is not None else None
        fwd = tuple(i for i, c in enumerate(cones) if c.sees(1.0, 0.0, margin))
        back = tuple(i for i, c in enumerate(cones) if c.sees(-1.0, 0.0, margin))
        return cls(
            cones,
            det,
            fwd,
            back,
            det is not None and det.sees(1.0, 0.0, margin),
            det is not None and det.sees(-1.0, 0.0, margin),
        )

    def indices(self, direction: int) -> tuple[int, ...]:
        """Range sensors protecting FORWARD (+1) or BACKWARD (-1); none for 0 (not translating)."""
        if direction > 0:
            return self.forward
        if direction < 0:
            return self.backward
        return ()

    def detector_protects(self, direction: int) -> bool:
        if direction > 0:
            return self.detector_forward
        if direction < 0:
            return self.detector_backward
        return False

    def coverage(self) -> dict[str, tuple[str, ...]]:
        """Names of the sensors protecting each direction (for status pages and docs)."""
        out: dict[str, tuple[str, ...]] = {}
        for label, idx, det in (
            ("forward", self.forward, self.detector_forward),
            ("backward", self.backward, self.detector_backward),
        ):
            names = [self.cones[i].name for i in idx]
            if det and self.detector is not None:
                names.append(self.detector.name)
            out[label] = tuple(names)
        return out


def min_range(ranges: tuple[float | None, ...], indices: tuple[int, ...]) -> tuple[float, int, int]:
    """(clearance, sensor, bad) over ``indices``: the smallest range, the sensor that reported it (-1:
    none did) and the first sensor whose value is invalid (NaN or negative; -1: none).

    ``None`` (never reported) and indices beyond ``ranges`` are skipped: staleness is checked
    separately, from the stream's sample time. ``inf`` means nothing in range.
    """
    best = math.inf
    who = -1
    bad = -1
    n = len(ranges)
    for i in indices:
        if i >= n:
            continue
        r = ranges[i]
        if r is None:
            continue
        if r < best:
            if r < 0.0:
                if bad < 0:
                    bad = i
                continue
            best = r
            who = i
        elif r != r and bad < 0:  # NaN: every comparison is False
            bad = i
    return best, who, bad
