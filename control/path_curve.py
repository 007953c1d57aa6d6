"""The numerics behind :mod:`wmr.control.path_plan`: the curve through a path's points and its speed.

Both run once per plan, vectorised with numpy (no Python loop over the points or samples), so that a
10,000-point path plans in a few tens of milliseconds.

The curve is a piecewise **quintic Hermite** spline. At every knot it takes a tangent and a curvature
estimated locally from the parabola through the knot and its two neighbours (chord-length
parameters, second-order accurate); each segment's quintic matches position, unit tangent and
curvature vector at both ends, so heading and curvature are continuous (G2) everywhere. Local
estimates keep a bad point's effect to its two segments (an interpolating C2 spline spreads it along
the path and needs a sequential tridiagonal solve). Segments longer than ``KNOT_SPACING_M`` are split
first, so the straight legs of a sparse operator path stay straight and a corner is rounded within
about that distance of it.

The speed is planned on v^2 along the arc length: the limits, a backward pass (braking) and a forward
pass (acceleration) as cumulative minima, where the acceleration is capped at min(a_max, sqrt(2 j v))
(which makes starts from rest and the final stop jerk-limited: v grows as t^2), then a smoothing of
the transitions (a sliding minimum followed by a sliding mean, which never raises the profile, of
half-width a_max v_max / j_max, which bounds the jerk of a change from a_max to -a_max by about
j_max; the window tapers to 0 at both ends, so the start keeps its speed and the end is reached),
then the two passes again. Speed and acceleration limits hold exactly; the jerk limit approximately.
A curve that nearly stops inside a segment (a cusp, where the path folds back) is reported, not planned.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]

#: Segments longer than this (m) are split before the spline is fitted (see the module's docstring).
KNOT_SPACING_M = 0.5
#: Half-width of the smoothing window near the ends, as a fraction of the distance to the end: the
#: profile keeps its value at the start (the start speed) and at the end (0).
_END_TAPER = 1.0 / 3.0
#: The heading turns by at most this (rad) between two samples.
MAX_TURN_RAD = 0.05
#: A segment whose parameter speed drops below this fraction of its chord folds back on itself.
PINCH = 0.1


def densify(points: Array, spacing: float, first_fixed: bool) -> tuple[Array, Array]:
    """Split segments longer than ``spacing`` into equal pieces; returns the points and, for each
    input point, its index in the result. ``first_fixed``: the first segment (the join from the
    start) is left whole, so the join turns over its full length."""
    seg = np.diff(points, axis=0)
    length = np.hypot(seg[:, 0], seg[:, 1])
    pieces = np.maximum(1, np.ceil(length / spacing - 1e-9)).astype(np.int64)
    if first_fixed:
        pieces[0] = 1
    owner = np.repeat(np.arange(len(seg)), pieces)
    start = np.concatenate(([0], np.cumsum(pieces)[:-1]))
    frac = (np.arange(len(owner)) - start[owner]) / pieces[owner]
    out = np.empty((len(owner) + 1, 2))
    out[:-1] = points[owner] + frac[:, None] * seg[owner]
    out[-1] = points[-1]
    return out, np.concatenate((start, [len(owner)]))


def _cross(a: Array, b: Array) -> Array:
    out: Array = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def knot_frames(p: Array, heading0: float, kappa0: float) -> tuple[Array, Array, Array]:
    """Unit tangents (n, 2), signed curvatures (n,) and chord lengths (n-1,) at the knots ``p``.

    The first knot is the start: its tangent is the start heading and its curvature the start's
    (so the reference's heading and yaw rate do not jump at a splice). Elsewhere the parabola through
    the knot and its neighbours gives both; at a point where the path doubles back exactly, the
    tangent is taken across (a small loop) rather than undefined. The curvature is capped at
    4 / (the shorter adjacent chord), which bounds a spike where the polyline folds.
    """
    n = len(p)
    h = np.hypot(*np.diff(p, axis=0).T)
    d = np.diff(p, axis=0) / h[:, None]
    tan0 = np.array([math.cos(heading0), math.sin(heading0)])
    dp = np.empty((n, 2))
    ddp = np.empty((n, 2))
    if n == 2:  # the parabola leaving the start along its heading through the end point
        dp[1] = 2.0 * d[0] - tan0
        ddp[1] = 2.0 * (d[0] - tan0) / h[0]
    else:
        h0, h1 = h[:-1, None], h[1:, None]
        c = (d[1:] - d[:-1]) / (h0 + h1)
        dp[1:-1] = (h1 * d[:-1] + h0 * d[1:]) / (h0 + h1)
        ddp[1:-1] = 2.0 * c
        dp[-1] = d[-2] + c[-1] * (h[-2] + 2.0 * h[-1])
        ddp[-1] = 2.0 * c[-1]
    norm2 = np.einsum("ij,ij->i", dp, dp)
    fold = norm2 < 1e-12
    if fold.any():
        prev = d[np.maximum(np.nonzero(fold)[0] - 1, 0)]
        dp[fold] = np.column_stack((-prev[:, 1], prev[:, 0]))
        norm2[fold] = 1.0
    tangent = dp / np.sqrt(norm2)[:, None]
    kappa = _cross(tangent, ddp) / norm2
    shortest = np.minimum(np.concatenate(([np.inf], h)), np.concatenate((h, [np.inf])))
    kappa = np.clip(kappa, -4.0 / shortest, 4.0 / shortest)
    tangent[0], kappa[0] = tan0, kappa0
    return tangent, kappa, h


def quintic_coefficients(p: Array, tangent: Array, kappa: Array, h: Array) -> Array:
    """Per segment (m, 6, 2): c0..c5 of P(u) = sum c_i u^i, u in [0, 1], matching at both ends the
    position, the velocity h * tangent and the acceleration h^2 * kappa * normal (unit speed in the
    chord-length parameter, so the curvature vector is kappa * normal)."""
    normal = np.column_stack((-tangent[:, 1], tangent[:, 0])) * kappa[:, None]
    hh = h[:, None]
    v0, v1 = hh * tangent[:-1], hh * tangent[1:]
    a0, a1 = hh * hh * normal[:-1], hh * hh * normal[1:]
    dd = p[1:] - p[:-1] - v0 - 0.5 * a0
    ee = v1 - v0 - a0
    ff = a1 - a0
    return np.stack(
        (
            p[:-1],
            v0,
            0.5 * a0,
            10.0 * dd - 4.0 * ee + 0.5 * ff,
            -15.0 * dd + 7.0 * ee - ff,
            6.0 * dd - 3.0 * ee + 0.5 * ff,
        ),
        axis=1,
    )


def _derivatives(coef_t: Array, seg: npt.NDArray[np.int64], u: Array, orders: tuple[int, ...]) -> list[Array]:
    """The u-derivatives of P of the given orders at (seg, u), each (2, k) (coef_t: (6, 2, m), so one
    gather and contiguous Horner steps along the samples)."""
    c = np.take(coef_t, seg, axis=2)
    out = []
    for order in orders:
        w = [math.perm(i, order) for i in range(6)]
        acc: Array = w[5] * c[5]
        for i in range(4, order - 1, -1):
            acc = acc * u + w[i] * c[i]
        out.append(acc)
    return out


def sample_curve(coef: Array, h: Array, step: float) -> tuple[Array, Array, Array, Array, Array, int]:
    """Samples at most ``step`` apart (at least 2 per segment): positions (k, 2), arc length s,
    unwrapped heading, curvature, each knot's sample index (knot i is sample knot_index[i]), and the
    first segment where the curve nearly stops (|dP/du| < PINCH h: it folds back into a cusp), or -1."""
    # Enough samples that the heading turns by at most MAX_TURN_RAD between two (the per-interval
    # cubics that TimedPath evaluates are accurate to a small fraction of that), estimated on a
    # coarse pass of 8 points a segment.
    m = len(h)
    coef_t = np.ascontiguousarray(coef.transpose(1, 2, 0))
    cseg = np.repeat(np.arange(m), 9)
    cv, ca = _derivatives(coef_t, cseg, np.tile(np.linspace(0.0, 1.0, 9), m), (1, 2))
    bend = np.abs(cv[0] * ca[1] - cv[1] * ca[0]) / np.maximum(cv[0] ** 2 + cv[1] ** 2, 1e-300)
    turn = bend.reshape(m, 9).max(axis=1)
    pieces = np.maximum(np.maximum(2, np.ceil(h / step)), np.ceil(turn / MAX_TURN_RAD)).astype(np.int64)
    seg = np.repeat(np.arange(m), pieces)
    first = np.concatenate(([0], np.cumsum(pieces)))
    u = (np.arange(len(seg)) - first[seg]) / pieces[seg]
    seg = np.append(seg, m - 1)
    u = np.append(u, 1.0)
    pos, vel, acc = _derivatives(coef_t, seg, u, (0, 1, 2))
    speed = np.hypot(vel[0], vel[1])
    kappa = (vel[0] * acc[1] - vel[1] * acc[0]) / speed**3
    # Arc length per interval by Simpson's rule on |dP/du|. An interval's end is evaluated in its own
    # segment (u = 1 rather than the next segment's u = 0: the parameter's speed differs between
    # segments), which changes only the last interval of each segment.
    boundary = np.nonzero(np.diff(seg) != 0)[0]
    u_end = u[1:].copy()
    u_end[boundary] = 1.0
    (vmid,) = _derivatives(coef_t, seg[:-1], 0.5 * (u[:-1] + u_end), (1,))
    speed_end = speed[1:].copy()
    (vb,) = _derivatives(coef_t, seg[boundary], u_end[boundary], (1,))
    speed_end[boundary] = np.hypot(vb[0], vb[1])
    ds = (u_end - u[:-1]) / 6.0 * (speed[:-1] + 4.0 * np.hypot(vmid[0], vmid[1]) + speed_end)
    s = np.concatenate(([0.0], np.cumsum(ds)))
    phi = np.unwrap(np.arctan2(vel[1], vel[0]))
    pinched = np.nonzero(speed < PINCH * h[seg])[0]
    return pos.T, s, phi, kappa, first, int(seg[pinched[0]]) if len(pinched) else -1


class Accel:
    """The acceleration cap min(a_max, sqrt(2 j v)) as the distance G(v) it takes to reach v from rest:
    G is increasing, and along a feasible profile |dG/ds| <= 1, so both passes are cumulative minima."""

    def __init__(self, a_max: float, j_max: float) -> None:
        self.a = a_max
        self.k = math.sqrt(2.0 * j_max)
        self.vc = a_max * a_max / (2.0 * j_max)
        self.gc = 2.0 / 3.0 * self.vc**1.5 / self.k

    def g(self, v: Array) -> Array:
        v = np.maximum(v, 0.0)
        low = 2.0 / 3.0 * np.minimum(v, self.vc) ** 1.5 / self.k
        out: Array = np.where(v < self.vc, low, self.gc + (v * v - self.vc**2) / (2.0 * self.a))
        return out

    def v(self, g: Array) -> Array:
        g = np.maximum(g, 0.0)
        low = (1.5 * np.minimum(g, self.gc) * self.k) ** (2.0 / 3.0)
        out: Array = np.where(
            g < self.gc, low, np.sqrt(self.vc**2 + 2.0 * self.a * np.maximum(g - self.gc, 0.0))
        )
        return out


def passes(s: Array, limit_g: Array, g0: float) -> tuple[Array, float]:
    """Backward then forward pass on G: the fastest profile under ``limit_g`` that starts at ``g0``
    and respects the cap. Returns it and the backward bound at s = 0 (below g0: cannot brake in time)."""
    back = np.minimum.accumulate((limit_g + s)[::-1])[::-1] - s
    bound0 = float(back[0])
    back[0] = min(g0, bound0)
    fwd = np.minimum(np.minimum.accumulate(back - s) + s, back)
    return fwd, bound0


def _window_min(u: Array, lo: npt.NDArray[np.int64], hi: npt.NDArray[np.int64]) -> Array:
    """min(u[lo[k] : hi[k] + 1]) for every k, from a sparse table (O(n log n), vectorised)."""
    n = len(u)
    levels = max(1, int(n).bit_length())
    table = np.full((levels, n), np.inf)
    table[0] = u
    for q in range(1, levels):
        half, span = 1 << (q - 1), 1 << q
        if span > n:
            break
        table[q, : n - span + 1] = np.minimum(table[q - 1, : n - span + 1], table[q - 1, half : n - half + 1])
    width = hi - lo + 1
    q = np.floor(np.log2(width)).astype(np.int64)
    out: Array = np.minimum(table[q, lo], table[q, hi - (1 << q) + 1])
    return out


def start_zone(window: float) -> float:
    """Where the smoothing window is tapered at the start (m): within it, a profile that brakes from
    the start is made steeper by the widening minimum (the caller keeps the unsmoothed one there)."""
    return window / _END_TAPER


def smooth_never_higher(s: Array, u: Array, window: float) -> Array:
    """Sliding mean of the sliding minimum of u over s (half-width ``window``, tapering to 0 at both
    ends). The minimum's window is wider than the mean's by what the taper needs, so every value the
    mean takes in is at most u at the centre (up to the interpolation at the window's edges; a final
    minimum with u makes it exact): the result never exceeds u, and its slope is a mean of slopes."""
    if window <= 0.0 or len(s) < 3:
        return u
    length = s[-1]
    w = np.minimum(window, _END_TAPER * np.minimum(s, length - s))
    w[0] = w[-1] = 0.0
    reach = w / (1.0 - _END_TAPER)
    lo = np.searchsorted(s, s - reach, side="left")
    hi = np.searchsorted(s, s + reach, side="right") - 1
    eroded = _window_min(u, lo, hi)
    integral = np.concatenate(([0.0], np.cumsum(0.5 * (eroded[1:] + eroded[:-1]) * np.diff(s))))
    wide = w > 1e-12
    mean = eroded.copy()
    sw = s[wide]
    mean[wide] = (np.interp(sw + w[wide], s, integral) - np.interp(sw - w[wide], s, integral)) / (
        2.0 * w[wide]
    )
    out: Array = np.minimum(mean, u)
    return out
