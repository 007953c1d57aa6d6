"""A path from a planner or an operator, made into a trajectory the tracking controller can follow.

``check_path`` refuses what cannot be a path (with the reason, as a :class:`PathError`); ``plan_path``
joins the path to the reference where it is spliced in, fits a curve with continuous heading and
curvature through the points and times it along its arc length under the robot's limits (speed,
acceleration, jerk, lateral acceleration, wheel speed, the given per-point speeds; see
:mod:`wmr.control.path_curve` for the curve and the profile). The result, a :class:`TimedPath`, is a
:class:`~wmr.control.types.Trajectory`; :class:`SplicedTrajectory` replaces a running trajectory by
a new one at a splice time without a jump in the reference.

Per-point speeds are caps, interpolated linearly in arc length between the points; a speed above
``v_max_mps`` is refused rather than clamped (the sender learns its request was not possible instead
of getting a slower robot silently), and so is a speed of 0 (the path would never arrive: a stop
is the end of a path).
"""

from __future__ import annotations

import math
from array import array
from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from wmr.control import path_curve as pc
from wmr.control.params import PAPER_ROBOT
from wmr.control.types import Reference, Trajectory

__all__ = ["PathError", "PathLimits", "SplicedTrajectory", "TimedPath", "check_path", "plan_path"]

#: Consecutive points closer than this (m) are one point.
_SAME_POINT_M = 1e-6
#: Leading points within this distance (m) of the start are where the robot already is (a planner
#: starts its path at the position it estimated, which the robot has left since): they are dropped.
JOIN_MERGE_M = 0.05
_INF = math.inf


class PathError(ValueError):
    """A path refused, with the reason a person can act on."""


@dataclass(frozen=True, slots=True)
class PathLimits:
    """What a planned path may ask of the robot, SI units.

    ``v_max_mps``, ``a_max_mps2``, ``j_max_mps3``: forward speed, acceleration and (approximately)
    jerk of the reference; ``a_lat_max_mps2``: lateral acceleration v^2 |kappa|; the wheels
    (radius ``wheel_radius_m``, half track ``half_track_m``) turn at most ``wheel_speed_max_radps``;
    ``max_points``, ``max_length_m``: what a request may be (bounds the planning time and memory);
    ``sample_step_m``: the spacing of the samples the curve and the profile are computed on.
    """

    v_max_mps: float = 0.5
    a_max_mps2: float = 0.5
    j_max_mps3: float = 2.0
    a_lat_max_mps2: float = 0.5
    wheel_speed_max_radps: float = 30.0
    wheel_radius_m: float = PAPER_ROBOT.wheel_radius_m
    half_track_m: float = PAPER_ROBOT.half_track_m
    max_points: int = 10_000
    max_length_m: float = 1000.0
    sample_step_m: float = 0.02

    def __post_init__(self) -> None:
        for name in (
            "v_max_mps", "a_max_mps2", "j_max_mps3", "a_lat_max_mps2", "wheel_speed_max_radps",
            "wheel_radius_m", "half_track_m", "max_length_m", "sample_step_m",
        ):  # fmt: skip
            value = getattr(self, name)
            if not (isinstance(value, float | int) and math.isfinite(value) and value > 0.0):
                raise ValueError(f"PathLimits.{name} must be a finite number > 0, got {value!r}")
        if not (isinstance(self.max_points, int) and self.max_points >= 2):
            raise ValueError(f"PathLimits.max_points must be an integer >= 2, got {self.max_points!r}")
        if self.sample_step_m > 1.0:
            raise ValueError(f"PathLimits.sample_step_m must be <= 1 m, got {self.sample_step_m!r}")


def _validated(
    points: Sequence[Sequence[float]] | np.ndarray,
    speeds: Sequence[float] | np.ndarray | None,
    limits: PathLimits,
) -> tuple[np.ndarray, np.ndarray | None]:
    """check_path's checks; the points (n, 2) and speeds (n,) without consecutive duplicates."""
    n = len(points)
    if n < 2:
        raise PathError(f"a path needs at least 2 points, got {n}")
    if n > limits.max_points:
        raise PathError(f"a path may have at most {limits.max_points} points, got {n}")
    try:
        p = np.array(points, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise PathError(f"points must be (x, y) pairs of numbers: {e}") from None
    if p.shape != (n, 2):
        raise PathError(f"points must be (x, y) pairs, got an array of shape {p.shape}")
    bad = np.nonzero(~np.isfinite(p).all(axis=1))[0]
    if len(bad):
        raise PathError(f"point {int(bad[0])} is not finite: {tuple(p[bad[0]].tolist())}")
    v = None
    if speeds is not None:
        try:
            v = np.array(speeds, dtype=np.float64)
        except (TypeError, ValueError) as e:
            raise PathError(f"speeds must be numbers: {e}") from None
        if v.shape != (n,):
            raise PathError(f"need one speed per point ({n}), got shape {v.shape}")
        wrong = np.nonzero(~(np.isfinite(v) & (v > 0.0) & (v <= limits.v_max_mps)))[0]
        if len(wrong):
            i = int(wrong[0])
            raise PathError(
                f"speed {float(v[i])!r} at point {i} must be finite, > 0 and <= v_max {limits.v_max_mps:g} m/s"
            )
    step = np.hypot(*np.diff(p, axis=0).T)
    keep = np.concatenate(([True], step > _SAME_POINT_M))
    if v is not None and not keep.all():  # a run of duplicates keeps its lowest speed
        group = np.cumsum(keep) - 1
        low = np.full(int(group[-1]) + 1, _INF)
        np.minimum.at(low, group, v)
        v = low
    p = p[keep]
    if len(p) < 2:
        raise PathError("the path has zero length (all its points are the same)")
    length = float(np.sum(step[step > _SAME_POINT_M]))
    if length > limits.max_length_m:
        raise PathError(f"the path is {length:.1f} m long, more than the {limits.max_length_m:g} m allowed")
    return p, v


def check_path(
    points: Sequence[Sequence[float]] | np.ndarray,
    speeds: Sequence[float] | np.ndarray | None = None,
    limits: PathLimits | None = None,
) -> list[tuple[float, float]]:
    """The points as they will be planned (consecutive duplicates dropped), or a PathError with the
    reason: fewer than 2 or more than ``max_points`` points, a non-finite coordinate, zero length, a
    polyline longer than ``max_length_m``, a speed that is not one finite number in (0, v_max] per
    point. Pure: nothing is applied, whatever the outcome."""
    p, _ = _validated(points, speeds, limits or PathLimits())
    return [(float(x), float(y)) for x, y in p]


class TimedPath:
    """A planned path as a trajectory: ``sample(t)`` is the reference at time t along it.

    Before t = 0 the start; after ``duration_s`` the last point at rest (heading kept). Between the
    samples the plan was computed on (at most ``sample_step_m`` apart, and close enough that the
    heading turns by at most 0.05 rad), the acceleration is constant (it steps from one interval to
    the next by about j_max times the interval's duration), the heading the cubic in arc length matching
    heading and curvature, the position the cubic matching position and heading: w = v kappa,
    v_dot and w_dot are the derivatives of that motion. ``sample`` costs a bisection only when t moves
    back or jumps ahead (a cursor follows increasing t), then ~20 array reads and ~80 float operations.
    """

    __slots__ = ("_cursor", "_d", "_end", "_n", "_path_id", "_start", "_t", "duration_s", "length_m")

    #: Per sample: t, s, v, a (of the interval that starts there), phi, kappa, x, y, cos phi, sin phi.
    _STRIDE = 10

    def __init__(self, columns: Sequence[np.ndarray], path_id: str) -> None:
        t = columns[0]
        self._n = len(t)
        self._t = array("d", t.tobytes())
        self._d = array("d", np.column_stack(columns).ravel().tobytes())
        self._cursor = 0
        self._path_id = path_id
        self.duration_s = float(t[-1])
        self.length_m = float(columns[1][-1])
        self._start = self._at(0, 0.0)
        o = (self._n - 1) * self._STRIDE
        d = self._d
        self._end = Reference(d[o + 6], d[o + 7], d[o + 4], 0.0, 0.0, 0.0, 0.0)

    @property
    def name(self) -> str:
        return "path"

    @property
    def path_id(self) -> str:
        return self._path_id

    def _index(self, t_s: float) -> int:
        """The interval [t_k, t_k+1) holding t_s (0 < t_s < duration): the cursor, its successor, or a bisection."""
        ts, k = self._t, self._cursor
        if not ts[k] <= t_s < ts[k + 1]:
            k = k + 1 if ts[k + 1] <= t_s < ts[k + 2] else min(bisect_right(ts, t_s) - 1, self._n - 2)
            self._cursor = k
        return k

    def _motion(self, k: int, tau: float) -> tuple[float, float, float]:
        """(s into the interval, v, a) at tau after sample k: constant acceleration between samples."""
        d, o = self._d, k * self._STRIDE
        v0, a = d[o + 2], d[o + 3]
        return tau * (v0 + 0.5 * a * tau), v0 + a * tau, a

    def _at(self, k: int, tau: float) -> Reference:
        sigma, v, a = self._motion(k, tau)
        d, o, o1 = self._d, k * self._STRIDE, (k + 1) * self._STRIDE
        ds = d[o1 + 1] - d[o + 1]
        phi0, k0, k1 = d[o + 4], d[o + 5], d[o1 + 5]
        slope = (d[o1 + 4] - phi0) / ds
        p2 = (3.0 * slope - 2.0 * k0 - k1) / ds
        p3 = (k0 + k1 - 2.0 * slope) / (ds * ds)
        phi = phi0 + sigma * (k0 + sigma * (p2 + sigma * p3))
        kappa = k0 + sigma * (2.0 * p2 + 3.0 * p3 * sigma)
        kappa_s = 2.0 * p2 + 6.0 * p3 * sigma
        x0, y0, c0, s0, c1, s1 = d[o + 6], d[o + 7], d[o + 8], d[o + 9], d[o1 + 8], d[o1 + 9]
        sx, sy = (d[o1 + 6] - x0) / ds, (d[o1 + 7] - y0) / ds
        x = x0 + sigma * (c0 + sigma * ((3.0 * sx - 2.0 * c0 - c1) + sigma * (c0 + c1 - 2.0 * sx) / ds) / ds)
        y = y0 + sigma * (s0 + sigma * ((3.0 * sy - 2.0 * s0 - s1) + sigma * (s0 + s1 - 2.0 * sy) / ds) / ds)
        return Reference(x, y, phi, v, v * kappa, a, a * kappa + v * v * kappa_s)

    def sample(self, t_s: float) -> Reference:
        if t_s <= 0.0:
            return self._start
        if t_s >= self.duration_s:
            return self._end
        k = self._index(t_s)
        return self._at(k, t_s - self._t[k])

    def arc_length_at(self, t_s: float) -> float:
        """Distance along the path (m) the reference has covered at t_s: 0 before the start, the
        length after the end."""
        if t_s <= 0.0:
            return 0.0
        if t_s >= self.duration_s:
            return self.length_m
        k = self._index(t_s)
        return self._d[k * self._STRIDE + 1] + self._motion(k, t_s - self._t[k])[0]

    def remaining_m(self, t_s: float) -> float:
        """Distance (m) still to go along the path at t_s."""
        return max(0.0, self.length_m - self.arc_length_at(t_s))

    def time_to_go_s(self, t_s: float) -> float:
        """Time (s) until the reference arrives at rest at the last point."""
        return max(0.0, self.duration_s - max(t_s, 0.0))


class SplicedTrajectory:
    """``before`` until ``t_splice_s``, then ``after`` shifted by it (after's t = 0 at the splice).

    Plan ``after`` from ``before.sample(t_splice_s)`` and the reference does not jump: a running path
    is replaced while the controller keeps its time base.
    """

    __slots__ = ("_after", "_before", "t_splice_s")

    def __init__(self, before: Trajectory, after: Trajectory, t_splice_s: float) -> None:
        if not math.isfinite(t_splice_s):
            raise ValueError(f"t_splice_s must be finite, got {t_splice_s!r}")
        self._before, self._after, self.t_splice_s = before, after, float(t_splice_s)

    @property
    def name(self) -> str:
        return self._after.name

    @property
    def after(self) -> Trajectory:
        return self._after

    def sample(self, t_s: float) -> Reference:
        if t_s < self.t_splice_s:
            return self._before.sample(t_s)
        return self._after.sample(t_s - self.t_splice_s)


def _peak_curvature(s: np.ndarray, phi: np.ndarray, kappa: np.ndarray) -> np.ndarray:
    """At each sample, a bound on |kappa| over the intervals on either side, as TimedPath evaluates it
    (the derivative of the heading's cubic, a quadratic with the ends' curvatures and the interval's
    mean curvature, whose middle value is 1.5 mean - 0.5 (k0 + k1) / 2). The speed is linear in time
    within an interval, so capping both of its samples by this bounds it everywhere between them."""
    k0, k1 = kappa[:-1], kappa[1:]
    mean = np.diff(phi) / np.diff(s)
    inner = np.abs(1.5 * mean - 0.25 * (k0 + k1)) + 0.5 * np.abs(k1 - k0)
    per = np.maximum(np.maximum(np.abs(k0), np.abs(k1)), inner)
    out: np.ndarray = np.maximum(np.append(per, 0.0), np.insert(per, 0, 0.0))
    return out


def _speed_caps(
    s: np.ndarray,
    phi: np.ndarray,
    kappa: np.ndarray,
    knot_sample: np.ndarray,
    speeds: np.ndarray | None,
    v0: float,
    lim: PathLimits,
    scale: float,
) -> np.ndarray:
    """The highest speed each sample allows: v_max * scale, the lateral acceleration, the wheels,
    the given speeds (linear in s between their points; the join from the start ramps from
    max(v0, the first speed)). The start is allowed the speed it already has."""
    ak = _peak_curvature(s, phi, kappa)
    with np.errstate(divide="ignore", over="ignore"):
        lateral = np.sqrt(lim.a_lat_max_mps2 / ak)
    wheel = lim.wheel_radius_m * lim.wheel_speed_max_radps / (1.0 + lim.half_track_m * ak)
    cap = np.minimum(np.minimum(lateral, wheel), lim.v_max_mps * scale)
    if speeds is not None:
        at = np.concatenate(([0.0], s[knot_sample]))
        cap = np.minimum(cap, np.interp(s, at, np.concatenate(([max(v0, speeds[0])], speeds))))
    cap[0] = max(cap[0], v0)
    cap[-1] = 0.0
    return cap


def _point_of(index: np.ndarray, segment: int, dropped: int) -> int:
    """The given point (counted as the caller gave them) at the start of a densified segment."""
    return int(np.searchsorted(index, segment, side="right")) - 2 + dropped


def _timing(s: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sample times and each interval's constant acceleration (v1^2 - v0^2) / (2 ds): position and
    speed are exactly continuous from interval to interval (dt = 2 ds / (v0 + v1))."""
    ds = np.diff(s)
    dt = 2.0 * ds / (v[:-1] + v[1:])
    acc = np.append((v[1:] - v[:-1]) / dt, 0.0)
    return np.concatenate(([0.0], np.cumsum(dt))), acc


def plan_path(
    points: Sequence[Sequence[float]] | np.ndarray,
    *,
    start: Reference,
    limits: PathLimits,
    speeds: Sequence[float] | np.ndarray | None = None,
    slip_speed_scale: float = 1.0,
    path_id: str = "",
) -> TimedPath:
    """The timed path from ``start`` (the reference where it is spliced in) through ``points``, ending
    at rest on the last one. PathError for what check_path refuses, a start that is not finite or
    moves backwards, a ``slip_speed_scale`` outside (0, 1], every point within JOIN_MERGE_M of the
    start, or a start too fast to slow down for the path's first turn or its end in time."""
    p, v = _validated(points, speeds, limits)
    if not all(math.isfinite(f) for f in start):
        raise PathError(f"the start reference must be finite, got {start!r}")
    if start.v_mps < 0.0:
        raise PathError(f"the start reference moves backwards ({start.v_mps:g} m/s); paths run forwards")
    if not (math.isfinite(slip_speed_scale) and 0.0 < slip_speed_scale <= 1.0):
        raise PathError(f"slip_speed_scale must be in (0, 1], got {slip_speed_scale!r}")
    here = np.array([start.x_m, start.y_m])
    far = np.nonzero(np.hypot(*(p - here).T) > JOIN_MERGE_M)[0]
    if not len(far):
        raise PathError(f"every point is within {JOIN_MERGE_M:g} m of the start: the robot is already there")
    p, v = p[far[0] :], None if v is None else v[far[0] :]
    v0 = float(start.v_mps)
    kappa0 = start.w_radps / v0 if v0 > 1e-6 else 0.0
    knots, index = pc.densify(np.vstack((here, p)), pc.KNOT_SPACING_M, first_fixed=True)
    tangent, kn_kappa, h = pc.knot_frames(knots, start.phi_rad, kappa0)
    coef = pc.quintic_coefficients(knots, tangent, kn_kappa, h)
    pos, s, phi, kappa, knot_sample, fold = pc.sample_curve(coef, h, limits.sample_step_m)
    if fold >= 0 or not (np.isfinite(kappa).all() and np.isfinite(s).all()):
        where = (
            "from the start to the first point"
            if fold <= 0
            else f"near point {_point_of(index, fold, far[0])}"
        )
        raise PathError(
            f"the path turns back on itself {where}: a curve through it would have a cusp"
            " (turn towards the path first, or give points that turn less sharply)"
        )
    phi += start.phi_rad - phi[0]
    cap = _speed_caps(s, phi, kappa, knot_sample[index[1:]], v, v0, limits, slip_speed_scale)
    accel = pc.Accel(limits.a_max_mps2, limits.j_max_mps3)
    g0 = float(accel.g(np.array([v0]))[0])
    g, bound0 = pc.passes(s, accel.g(cap), g0)
    if bound0 < g0 - 1e-9:
        reach = float(accel.v(np.array([bound0]))[0])
        raise PathError(
            f"the start speed {v0:.2f} m/s is too fast for this path: it must be at most {reach:.2f} m/s"
            " to slow down in time for its first turn or its end"
        )
    window = limits.a_max_mps2 * limits.v_max_mps * slip_speed_scale / limits.j_max_mps3
    first = accel.v(g) ** 2
    u = pc.smooth_never_higher(s, first, window)
    g, bound = pc.passes(s, accel.g(np.sqrt(u)), g0)
    if bound < g0 - 1e-9:  # braking right from a moving start: the smoothing's taper made it steeper
        u = np.where(s < pc.start_zone(window), first, u)
        g, _ = pc.passes(s, accel.g(np.sqrt(u)), g0)
    speed = accel.v(g)
    speed[0], speed[-1] = v0, 0.0
    t, acc = _timing(s, speed)
    columns = (t, s, speed, acc, phi, kappa, pos[:, 0], pos[:, 1], np.cos(phi), np.sin(phi))
    return TimedPath(columns, path_id)
