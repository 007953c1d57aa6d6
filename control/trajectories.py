"""Reference trajectories for the tracked point P (the axle midpoint).

Every trajectory is a pure function of time returning a :class:`~wmr.control.types.Reference`:
position, heading phi = atan2(ydot, xdot), speed v = |(xdot, ydot)|, yaw rate w = d phi / dt and
the derivatives v_dot, w_dot that the controller's feed-forward needs. All derivatives are analytic
(closed-form chain rule), so sample() costs a handful of float operations and is safe at 1 kHz.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Iterable, Mapping
from dataclasses import MISSING, dataclass, field, fields
from typing import Any

from wmr.control.checks import check_finite_init_fields as _check_finite
from wmr.control.timed_csv import MAX_CSV_ROWS, check_timed_columns, parse_timed_csv
from wmr.control.types import Reference, Trajectory

#: ``_new(Reference, (...))`` is ``Reference(...)`` without the NamedTuple's generated __new__ (a Python
#: frame, half a sample's cost): every field given, in order, speed_scale too.
_new = tuple.__new__

__all__ = [
    "MAX_CSV_ROWS",
    "PAPER_CIRCLE",
    "PAPER_LINE",
    "Circle",
    "CsvTrajectory",
    "FigureEight",
    "Lemniscate",
    "Line",
    "make_trajectory",
    "parse_trajectory_csv",
]

_TWO_PI = 2.0 * math.pi
_HALF_PI = 0.5 * math.pi
_cos, _sin = math.cos, math.sin  # one global read a call, not two
#: Below this speed (m/s) the heading of a spline is undefined and the knot heading is kept.
_SPEED_EPS = 1e-9


def _check_positive(name: str, value: float) -> None:
    if not value > 0.0:
        raise ValueError(f"{name} must be > 0, got {value!r}")


def _check_periodic(curve: FigureEight | Lemniscate) -> None:
    """The checks of a closed curve of size a_m run once per period_s, and its rate _k = 2 pi / T."""
    _check_finite(curve)
    _check_positive("a_m", curve.a_m)
    _check_positive("period_s", curve.period_s)
    object.__setattr__(curve, "_k", _TWO_PI / curve.period_s)


def _from_derivatives(
    x: float, y: float, phi: float, xd: float, yd: float, xdd: float, ydd: float, xddd: float, yddd: float
) -> Reference:
    """Build a Reference from the first three time derivatives of (x, y) (speed must be > 0).

    v = |r'|, v_dot = r'.r''/v, w = (r' x r'')/v^2, w_dot = d/dt of that (the r'' x r'' term vanishes).
    """
    v2 = xd * xd + yd * yd
    v = math.sqrt(v2)
    dot = xd * xdd + yd * ydd
    cross = xd * ydd - yd * xdd
    cross_dot = xd * yddd - yd * xddd
    w = cross / v2
    return _new(Reference, (x, y, phi, v, w, dot / v, cross_dot / v2 - 2.0 * w * dot / v2, 1.0))


@dataclass(frozen=True, slots=True)
class Line:
    """Straight line at constant velocity: x = x0 + vx t, y = y0 + vy t (paper Table 2: x = y = t)."""

    vx_mps: float = 1.0
    vy_mps: float = 1.0
    x0_m: float = 0.0
    y0_m: float = 0.0
    _phi: float = field(init=False, repr=False, compare=False)
    _v: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        _check_finite(self)
        speed = math.hypot(self.vx_mps, self.vy_mps)
        if speed == 0.0:
            raise ValueError(f"(vx_mps, vy_mps) must not both be 0 (heading undefined), got {speed!r}")
        object.__setattr__(self, "_phi", math.atan2(self.vy_mps, self.vx_mps))
        object.__setattr__(self, "_v", speed)

    @property
    def name(self) -> str:
        return "line"

    def sample(self, t_s: float) -> Reference:
        x, y = self.x0_m + self.vx_mps * t_s, self.y0_m + self.vy_mps * t_s
        return _new(Reference, (x, y, self._phi, self._v, 0.0, 0.0, 0.0, 1.0))


@dataclass(frozen=True, slots=True)
class Circle:
    """Circle of radius R about (cx, cy): x = cx + R sin s, y = cy + R cos s, s = phase - omega t.

    omega_radps is the yaw rate (> 0 counter-clockwise); phase_rad is the start point's bearing from
    the centre, clockwise from +y. The defaults give exactly the paper's x = sin t, y = cos t (w = -1).
    The heading is returned unwrapped: phi = omega t - phase (+ pi when omega > 0).
    """

    radius_m: float = 1.0
    omega_radps: float = -1.0
    cx_m: float = 0.0
    cy_m: float = 0.0
    phase_rad: float = 0.0
    _phi0: float = field(init=False, repr=False, compare=False)
    _v: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        _check_finite(self)
        _check_positive("radius_m", self.radius_m)
        if self.omega_radps == 0.0:
            raise ValueError(f"omega_radps must be != 0, got {self.omega_radps!r}")
        phi0 = -self.phase_rad + (math.pi if self.omega_radps > 0.0 else 0.0)
        object.__setattr__(self, "_phi0", phi0)
        object.__setattr__(self, "_v", self.radius_m * abs(self.omega_radps))  # the speed, once

    @property
    def name(self) -> str:
        return "circle"

    def sample(self, t_s: float) -> Reference:
        r, w = self.radius_m, self.omega_radps
        s = self.phase_rad - w * t_s
        x, y = self.cx_m + r * _sin(s), self.cy_m + r * _cos(s)
        return _new(Reference, (x, y, self._phi0 + w * t_s, self._v, w, 0.0, 0.0, 1.0))


@dataclass(frozen=True, slots=True)
class FigureEight:
    """Lemniscate of Gerono: x = cx + a sin(k t), y = cy + (a/2) sin(2 k t), k = 2 pi / T.

    Starts at the crossing heading +45 deg; the speed never drops below a k sqrt(7)/4. The heading
    stays in [-5pi/4, pi/4], so a fixed atan2 branch centred on -pi/2 makes it continuous.
    """

    a_m: float = 2.0
    period_s: float = 20.0
    cx_m: float = 0.0
    cy_m: float = 0.0
    _k: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        _check_periodic(self)

    @property
    def name(self) -> str:
        return "figure-eight"

    def sample(self, t_s: float) -> Reference:
        a, k = self.a_m, self._k
        s1, c1 = math.sin(k * t_s), math.cos(k * t_s)
        s2, c2 = 2.0 * s1 * c1, 2.0 * c1 * c1 - 1.0
        ak, ak2, ak3 = a * k, a * k * k, a * k * k * k
        xd, yd = ak * c1, ak * c2
        phi = math.atan2(xd, -yd) - _HALF_PI
        return _from_derivatives(
            self.cx_m + a * s1, self.cy_m + 0.5 * a * s2, phi,
            xd, yd, -ak2 * s1, -2.0 * ak2 * s2, -ak3 * c1, -4.0 * ak3 * c2,
        )  # fmt: skip


@dataclass(frozen=True, slots=True)
class Lemniscate:
    """Lemniscate of Bernoulli: x = a cos s/(1+sin^2 s), y = a sin s cos s/(1+sin^2 s), s = k t + phase.

    k = 2 pi / T. The curve is regular (|dr/ds| = a/sqrt(1+sin^2 s) >= a/sqrt 2), so the motion is
    defined for any phase; the default phase pi/2 starts at the crossing. The heading stays in
    [-pi/4, 5pi/4], so a fixed atan2 branch centred on pi/2 makes it continuous.
    """

    # A closed curve of FigureEight's kind: its fields, and its checks in _check_periodic (declarations).
    a_m: float = 2.0
    period_s: float = 20.0
    phase_rad: float = _HALF_PI
    cx_m: float = 0.0
    cy_m: float = 0.0
    _k: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        _check_periodic(self)

    @property
    def name(self) -> str:
        return "lemniscate"

    def sample(self, t_s: float) -> Reference:
        a, k = self.a_m, self._k
        s = k * t_s + self.phase_rad
        sn, cs = math.sin(s), math.cos(s)
        s2, c2 = 2.0 * sn * cs, 2.0 * cs * cs - 1.0
        # g = 1/D with D = 1 + sin^2 s; D' = sin 2s, D'' = 2 cos 2s, D''' = -4 sin 2s.
        g = 1.0 / (1.0 + sn * sn)
        d1, d2, d3 = s2, 2.0 * c2, -4.0 * s2
        g1 = -d1 * g * g
        g2 = (2.0 * d1 * d1 * g - d2) * g * g
        g3 = (-6.0 * d1**3 * g * g + 6.0 * d1 * d2 * g - d3) * g * g
        # Numerators and their s-derivatives: a cos s and (a/2) sin 2s; Leibniz rule for N * g.
        nx0, nx1, nx2, nx3 = a * cs, -a * sn, -a * cs, a * sn
        ny0, ny1, ny2, ny3 = 0.5 * a * s2, a * c2, -2.0 * a * s2, -4.0 * a * c2
        xd = k * (nx1 * g + nx0 * g1)
        yd = k * (ny1 * g + ny0 * g1)
        k2, k3 = k * k, k * k * k
        return _from_derivatives(
            self.cx_m + nx0 * g, self.cy_m + ny0 * g, math.atan2(-xd, yd) + _HALF_PI,
            xd, yd,
            k2 * (nx2 * g + 2.0 * nx1 * g1 + nx0 * g2), k2 * (ny2 * g + 2.0 * ny1 * g1 + ny0 * g2),
            k3 * (nx3 * g + 3.0 * nx2 * g1 + 3.0 * nx1 * g2 + nx0 * g3),
            k3 * (ny3 * g + 3.0 * ny2 * g1 + 3.0 * ny1 * g2 + ny0 * g3),
        )  # fmt: skip


def _natural_spline(t: list[float], y: list[float]) -> list[tuple[float, float, float, float]]:
    """Per-segment (a, b, c, d) of the natural cubic spline: S = a + b u + c u^2 + d u^3, u = t - t_i.

    Natural end conditions (S'' = 0 at both ends) give C2 continuity (continuous velocity and
    acceleration) with no extra parameters; solved by the Thomas algorithm.
    """
    n = len(t) - 1
    h = [t[i + 1] - t[i] for i in range(n)]
    m = [0.0] * (n + 1)  # second derivatives at the knots
    cp = [0.0] * (n + 1)
    dp = [0.0] * (n + 1)
    for i in range(1, n):
        rhs = 6.0 * ((y[i + 1] - y[i]) / h[i] - (y[i] - y[i - 1]) / h[i - 1])
        denom = 2.0 * (h[i - 1] + h[i]) - h[i - 1] * cp[i - 1]
        cp[i] = h[i] / denom
        dp[i] = (rhs - h[i - 1] * dp[i - 1]) / denom
    for i in range(n - 1, 0, -1):
        m[i] = dp[i] - cp[i] * m[i + 1]
    return [
        (y[i], (y[i + 1] - y[i]) / h[i] - h[i] * (2.0 * m[i] + m[i + 1]) / 6.0, 0.5 * m[i],
         (m[i + 1] - m[i]) / (6.0 * h[i]))
        for i in range(n)
    ]  # fmt: skip


class CsvTrajectory:
    """A trajectory through timed points (t, x, y), interpolated by a natural cubic spline per axis.

    Velocity and acceleration are continuous inside [t0, tN]; before t0 the first point and after tN
    the last point are held with v = w = 0 (a deliberate jump in v at the ends). The heading follows
    the spline's velocity, unwrapped from knot to knot (continuous unless it turns by more than pi
    within one segment); where the speed is ~0 the heading of the segment's start knot is kept.
    """

    __slots__ = ("_cx", "_cy", "_end", "_knot_phi", "_name", "_t")

    def __init__(self, t: Iterable[float], x: Iterable[float], y: Iterable[float], name: str = "csv") -> None:
        ts, xs, ys = [float(v) for v in t], [float(v) for v in x], [float(v) for v in y]
        if not len(ts) == len(xs) == len(ys):
            raise ValueError(f"t, x, y must have equal lengths, got {len(ts)}, {len(xs)}, {len(ys)}")
        if len(ts) < 4:
            raise ValueError(f"need at least 4 points, got {len(ts)}")
        check_timed_columns(("t", "x", "y"), (ts, xs, ys))
        self._name = name
        self._t = tuple(ts)
        self._cx = tuple(_natural_spline(ts, xs))
        self._cy = tuple(_natural_spline(ts, ys))
        if not all(math.isfinite(c) for seg in (*self._cx, *self._cy) for c in seg):
            raise ValueError("the spline through these points overflows (values or slopes too large)")
        # Knot headings: velocity direction at each knot, unwrapped along t; zero-speed knots inherit.
        raw: list[float | None] = []
        for i in range(len(ts)):
            j, u = (i, 0.0) if i < len(ts) - 1 else (i - 1, ts[i] - ts[i - 1])
            bx, cx, dx = self._cx[j][1:]
            by, cy, dy = self._cy[j][1:]
            vx, vy = bx + u * (2.0 * cx + 3.0 * dx * u), by + u * (2.0 * cy + 3.0 * dy * u)
            raw.append(math.atan2(vy, vx) if math.hypot(vx, vy) > _SPEED_EPS else None)
        first = next((p for p in raw if p is not None), 0.0)
        phis = [first]
        for p in raw[1:]:
            phis.append(phis[-1] if p is None else phis[-1] + math.remainder(p - phis[-1], _TWO_PI))
        self._knot_phi = tuple(phis)
        self._end = (xs[-1], ys[-1])

    @classmethod
    def from_points(
        cls, t: Iterable[float], x: Iterable[float], y: Iterable[float], name: str = "csv"
    ) -> CsvTrajectory:
        """Build from sequences or arrays of timed points (the caller reads any file)."""
        return cls(t, x, y, name)

    @property
    def name(self) -> str:
        return self._name

    @property
    def t_range(self) -> tuple[float, float]:
        """(first, last) knot time in seconds."""
        return self._t[0], self._t[-1]

    def sample(self, t_s: float) -> Reference:
        ts = self._t
        if t_s < ts[0]:
            return Reference(self._cx[0][0], self._cy[0][0], self._knot_phi[0], 0.0, 0.0, 0.0, 0.0)
        if t_s > ts[-1]:
            return Reference(self._end[0], self._end[1], self._knot_phi[-1], 0.0, 0.0, 0.0, 0.0)
        i = min(bisect_right(ts, t_s) - 1, len(ts) - 2)
        u = t_s - ts[i]
        ax, bx, cx, dx = self._cx[i]
        ay, by, cy, dy = self._cy[i]
        x = ax + u * (bx + u * (cx + u * dx))
        y = ay + u * (by + u * (cy + u * dy))
        xd, yd = bx + u * (2.0 * cx + 3.0 * dx * u), by + u * (2.0 * cy + 3.0 * dy * u)
        xdd, ydd = 2.0 * cx + 6.0 * dx * u, 2.0 * cy + 6.0 * dy * u
        knot_phi = self._knot_phi[i]
        if math.hypot(xd, yd) <= _SPEED_EPS:  # momentary stop: keep heading, v_dot is the restart value
            return Reference(x, y, knot_phi, 0.0, 0.0, math.hypot(xdd, ydd), 0.0)
        phi = knot_phi + math.remainder(math.atan2(yd, xd) - knot_phi, _TWO_PI)
        return _from_derivatives(x, y, phi, xd, yd, xdd, ydd, 6.0 * dx, 6.0 * dy)


def parse_trajectory_csv(text: str, name: str = "csv", max_rows: int = MAX_CSV_ROWS) -> CsvTrajectory:
    """Parse CSV text with columns t,x,y (header optional; blank and '#' lines skipped).

    Raises ValueError naming the 1-based line of a bad row, a non-finite value, a non-increasing t,
    or the row past ``max_rows`` (the runtime also bounds the file's size; a bad line is echoed cut).
    """
    ts, xs, ys = parse_timed_csv(text, ("t", "x", "y"), max_rows, 4, say_strictly=True)
    return CsvTrajectory(ts, xs, ys, name)


@dataclass(frozen=True, slots=True)
class Hold:
    """Standing still at a pose: the reference of a robot that waits for a path (cmd/path) or a start."""

    x0_m: float = 0.0
    y0_m: float = 0.0
    phi0_rad: float = 0.0
    _ref: Reference = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        _check_finite(self)
        object.__setattr__(self, "_ref", Reference(self.x0_m, self.y0_m, self.phi0_rad, 0.0, 0.0, 0.0, 0.0))

    @property
    def name(self) -> str:
        return "hold"

    def sample(self, t_s: float) -> Reference:
        return self._ref


_KINDS: dict[str, Any] = {
    "line": Line,
    "circle": Circle,
    "figure-eight": FigureEight,
    "lemniscate": Lemniscate,
    "hold": Hold,
}
#: The kinds ``make_trajectory`` builds (a configuration's ``trajectory.kind`` also takes ``csv``).
TRAJECTORY_KINDS = tuple(_KINDS)


def make_trajectory(kind: str, params: Mapping[str, float]) -> Trajectory:
    """Build a trajectory by kind name (config files); unknown kinds or parameters are ValueErrors."""
    cls = _KINDS.get(kind)
    if cls is None:
        raise ValueError(f"unknown trajectory kind {kind!r}, expected one of {sorted(_KINDS)}")
    allowed = [f.name for f in fields(cls) if f.init]
    for key in params:
        if key not in allowed:
            raise ValueError(f"unknown parameter {key!r} for trajectory {kind!r}, allowed: {allowed}")
    missing = [f.name for f in fields(cls) if f.init and f.default is MISSING and f.name not in params]
    if missing:
        raise ValueError(f"missing parameters {missing} for trajectory {kind!r}")
    traj: Trajectory = cls(**{k: float(v) for k, v in params.items()})
    return traj


#: Table 2 of the paper: x_d = t, y_d = t.
PAPER_LINE = Line()
#: Table 2 of the paper: x_d = sin t, y_d = cos t.
PAPER_CIRCLE = Circle()
