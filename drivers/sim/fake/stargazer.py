"""A fake StarGazer: low-rate, delayed, noisy absolute fixes of P, with dropouts, outliers, dead zones.

Why: the pose estimator must cope with what the real sensor does (10 Hz, tens of ms late, sometimes
wrong, sometimes blind under an unmarked ceiling). At each measurement instant of its own clock the
fake captures the true pose of P; the fix (stamped with that instant) arrives latency_s later.
A measurement inside a dead zone arrives as a "no marker" report: no fix, ``in_dead_zone`` True.
A dropout loses the measurement (``health.dropped``).

``take_fix`` returns the newest arrived fix once; older arrived fixes not taken are superseded
silently (with the loop taking fixes every tick, at most one arrives per tick anyway).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from wmr.drivers.interfaces import PositionFix
from wmr.drivers.settings import check_rows, check_settings, setting
from wmr.drivers.sim.world import Delayed, FakeDriver, Schedule, SimWorld


@dataclass(frozen=True, slots=True)
class FakeStarGazerSettings:
    """Settings of the fake StarGazer."""

    rate_hz: float = setting(10.0, unit="Hz", gt=0.0, doc="measurement rate")
    latency_s: float = setting(0.05, unit="s", min=0.0, max=5.0, doc="from measurement to arrival")
    noise_xy_m: float = setting(0.01, unit="m", min=0.0, doc="std of the position noise (each axis)")
    noise_yaw_rad: float = setting(0.01, unit="rad", min=0.0, doc="std of the heading noise")
    dropout_prob: float = setting(0.0, min=0.0, max=1.0, doc="probability a measurement is lost")
    outlier_prob: float = setting(0.0, min=0.0, max=1.0, doc="probability of a gross position error")
    outlier_m: float = setting(0.5, unit="m", min=0.0, doc="size of a gross error (random direction)")
    marker_id: int = setting(1, min=0, doc="marker id reported with each fix")
    dead_zones: tuple[tuple[float, ...], ...] = setting(
        (), unit="m", doc="rectangles (x0, y0, x1, y1) of the map where no marker is visible"
    )

    def __post_init__(self) -> None:
        check_settings(self)
        check_rows("dead_zones", self.dead_zones, 4, "(x0, y0, x1, y1)")


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


class FakeStarGazer(FakeDriver):
    """Absolute fixes of the tracked point P in the map frame."""

    def __init__(self, settings: FakeStarGazerSettings, world: SimWorld, *, seed: int = 0) -> None:
        super().__init__("fake_stargazer", world, seed)
        self.settings = settings
        self._schedule = Schedule(settings.rate_hz)
        self._pending: Delayed[PositionFix | None] = Delayed(settings.latency_s)
        self._zones = tuple(
            (min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1)) for x0, y0, x1, y1 in settings.dead_zones
        )
        self._ready: PositionFix | None = None
        self._in_dead_zone = False

    def take_fix(self) -> PositionFix | None:
        fix, self._ready = self._ready, None
        return fix

    @property
    def in_dead_zone(self) -> bool:
        """Whether the last report that arrived said "no marker"."""
        return self._in_dead_zone

    def _poll(self, now_s: float) -> None:
        if self._schedule.due(now_s):
            self._measure(now_s)
        for fix in self._pending.arrived(now_s):
            self._received(now_s)
            if fix is None:
                self._in_dead_zone = True
            else:
                self._in_dead_zone = False
                self._ready = fix

    def _measure(self, now_s: float) -> None:
        cfg = self.settings
        rng = self._rng
        # Draw every random number every time, so one setting does not shift the others' streams.
        lost = rng.random() < cfg.dropout_prob
        outlier = rng.random() < cfg.outlier_prob
        direction = rng.uniform(-math.pi, math.pi)
        ex, ey, eyaw = rng.gauss(0.0, 1.0), rng.gauss(0.0, 1.0), rng.gauss(0.0, 1.0)
        if lost:
            self.health.dropped += 1
            return
        s = self.world.state()
        x, y = s.x_p_m, s.y_p_m
        if any(x0 <= x <= x1 and y0 <= y <= y1 for x0, y0, x1, y1 in self._zones):
            self._pending.push(now_s, None)
            return
        x += cfg.noise_xy_m * ex
        y += cfg.noise_xy_m * ey
        if outlier:
            x += cfg.outlier_m * math.cos(direction)
            y += cfg.outlier_m * math.sin(direction)
        yaw = _wrap(s.phi_rad + cfg.noise_yaw_rad * eyaw)
        self._pending.push(now_s, PositionFix(now_s, x, y, yaw, cfg.marker_id))
