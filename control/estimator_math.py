"""The EKF algebra of wmr.control.estimator: the 6-state covariance kept as its 21 upper-triangle entries,
the prediction step with F P F^T written out for the sparse Jacobian, and the measurement update.

Pure functions of plain floats and tuples (no numpy in the tick). State order STATE_NAMES; the
derivation is in docs/estimation.md ("The model").
"""

from __future__ import annotations

import math

__all__ = [
    "DIAG",
    "FIX",
    "IDX",
    "INFLATE",
    "N_STATES",
    "N_UPPER",
    "RELOC",
    "STATE_NAMES",
    "YAW",
    "Cov",
    "Entry",
    "Meas",
    "State",
    "correct",
    "correct_general",
    "innovation",
    "inverse",
    "pack",
    "propagate",
    "unpack",
    "wrap_angle",
]

STATE_NAMES = ("x", "y", "yaw", "gyro_bias", "v_slip", "u_skid")
N_STATES = 6

_TWO_PI = 2.0 * math.pi

# Upper-triangle storage of the symmetric 6x6 covariance: IDX[i][j] is the flat index of P[i][j].
IDX: tuple[tuple[int, ...], ...] = tuple(
    tuple(
        (min(i, j) * (2 * N_STATES - min(i, j) + 1)) // 2 + (max(i, j) - min(i, j)) for j in range(N_STATES)
    )
    for i in range(N_STATES)
)
DIAG = tuple(IDX[i][i] for i in range(N_STATES))
N_UPPER = N_STATES * (N_STATES + 1) // 2

FIX = 0  # measurement kinds stored in the history
YAW = 1
RELOC = 2
INFLATE = 3

State = tuple[float, float, float, float, float, float]
Cov = tuple[float, ...]  # 21 upper-triangle entries, row-major
Meas = tuple[int, float, float, float]  # kind, then (x, y, yaw) or (yaw, 0, 0)
# t, state, covariance, dt of the step that ended at t, v, w, gyro used (None: encoder w), measurements
Entry = tuple[float, State, Cov, float, float, float, float | None, tuple[Meas, ...]]


def wrap_angle(a: float) -> float:
    """Wrap to [-pi, pi)."""
    return (a + math.pi) % _TWO_PI - math.pi


def propagate(
    s: State, p: Cov, dt: float, v: float, w: float, g: float | None, q: tuple[float, ...]
) -> tuple[State, Cov]:
    """One prediction step: state by the midpoint rule, covariance F P F^T + Q written out.

    F = I + dt A with A nonzero only in rows x, y (d/d yaw, d/d v_slip, d/d u_skid) and, with a gyro,
    A[yaw][bias] = -1. (The O(dt^2) dependence of x, y on the bias through the midpoint yaw is dropped.)
    q = (position, yaw with gyro, bias, v_slip, u_skid, yaw with encoder) variance densities.
    """
    x, y, yaw, b, vs, us = s
    if g is None:
        rate = w
        a23 = 0.0
        q_yaw = q[5]
    else:
        rate = g - b
        a23 = -dt
        q_yaw = q[1]
    ym = yaw + 0.5 * dt * rate
    c = math.cos(ym)
    sn = math.sin(ym)
    vf = v - vs
    xd = vf * c - us * sn
    yd = vf * sn + us * c
    a02 = -dt * yd
    a04 = -dt * c
    a05 = -dt * sn
    a12 = dt * xd
    (p00, p01, p02, p03, p04, p05, p11, p12, p13, p14, p15,
     p22, p23, p24, p25, p33, p34, p35, p44, p45, p55) = p  # fmt: skip
    # N = F P: rows x, y, yaw change (only the entries the result needs).
    n00 = p00 + a02 * p02 + a04 * p04 + a05 * p05
    n01 = p01 + a02 * p12 + a04 * p14 + a05 * p15
    n02 = p02 + a02 * p22 + a04 * p24 + a05 * p25
    n03 = p03 + a02 * p23 + a04 * p34 + a05 * p35
    n04 = p04 + a02 * p24 + a04 * p44 + a05 * p45
    n05 = p05 + a02 * p25 + a04 * p45 + a05 * p55
    n11 = p11 + a12 * p12 + a05 * p14 - a04 * p15
    n12 = p12 + a12 * p22 + a05 * p24 - a04 * p25
    n13 = p13 + a12 * p23 + a05 * p34 - a04 * p35
    n14 = p14 + a12 * p24 + a05 * p44 - a04 * p45
    n15 = p15 + a12 * p25 + a05 * p45 - a04 * p55
    n22 = p22 + a23 * p23
    n23 = p23 + a23 * p33
    n24 = p24 + a23 * p34
    n25 = p25 + a23 * p35
    # P' = N F^T + Q dt (columns x, y, yaw change).
    return (x + dt * xd, y + dt * yd, yaw + dt * rate, b, vs, us), (
        n00 + a02 * n02 + a04 * n04 + a05 * n05 + q[0] * dt,
        n01 + a12 * n02 + a05 * n04 - a04 * n05,
        n02 + a23 * n03,
        n03,
        n04,
        n05,
        n11 + a12 * n12 + a05 * n14 - a04 * n15 + q[0] * dt,
        n12 + a23 * n13,
        n13,
        n14,
        n15,
        n22 + a23 * n23 + q_yaw * dt,
        n23,
        n24,
        n25,
        p33 + q[2] * dt,
        p34,
        p35,
        p44 + q[3] * dt,
        p45,
        p55 + q[4] * dt,
    )


def unpack(p: Cov) -> list[list[float]]:
    return [[p[k] for k in row] for row in IDX]


def pack(m: list[list[float]]) -> Cov:
    return tuple(m[i][j] for i in range(N_STATES) for j in range(i, N_STATES))


def inverse(a: list[list[float]]) -> list[list[float]] | None:
    """Inverse of a small symmetric positive definite matrix by Gauss-Jordan; None if singular."""
    n = len(a)
    m = [[*row, *(1.0 if i == j else 0.0 for j in range(n))] for i, row in enumerate(a)]
    for col in range(n):
        piv = m[col][col]
        if not (piv > 0.0 and math.isfinite(piv)):
            return None
        inv = 1.0 / piv
        m[col] = [e * inv for e in m[col]]
        for r in range(n):
            if r != col:
                f = m[r][col]
                if f != 0.0:
                    m[r] = [e - f * pe for e, pe in zip(m[r], m[col], strict=True)]
    return [row[n:] for row in m]


def innovation(s: State, meas: Meas) -> tuple[tuple[int, ...], list[float]]:
    kind, a, b, c = meas
    if kind == YAW:
        return (2,), [wrap_angle(a - s[2])]
    return (0, 1, 2), [a - s[0], b - s[1], wrap_angle(c - s[2])]


def correct(
    s: State, p: Cov, idx: tuple[int, ...], innov: list[float], r: tuple[float, ...], gate: float
) -> tuple[float, State, Cov] | None:
    """EKF update for a measurement of the states ``idx`` (H selects them).

    Returns (squared Mahalanobis distance, state, covariance); the state is unchanged when the
    distance exceeds ``gate``. None when the innovation covariance is not positive definite.
    The two measurements the estimator has, the pose (x, y, yaw) and the yaw alone, are written out
    (a 3x3 inverse by cofactors: about a fifth of the general path's time); any other selection
    takes the general path.
    """
    if idx == _POSE:
        return _correct_pose(s, p, innov, r, gate)
    if idx == _YAW_ONLY:
        return _correct_yaw(s, p, innov[0], r[0], gate)
    return correct_general(s, p, idx, innov, r, gate)


def correct_general(
    s: State, p: Cov, idx: tuple[int, ...], innov: list[float], r: tuple[float, ...], gate: float
) -> tuple[float, State, Cov] | None:
    """``correct`` for any selection: Gauss-Jordan inverse, dense products."""
    full = unpack(p)
    m = len(idx)
    sm = [[full[i][j] + (r[a] if a == b else 0.0) for b, j in enumerate(idx)] for a, i in enumerate(idx)]
    si = inverse(sm)
    if si is None:
        return None
    d2 = sum(innov[a] * si[a][b] * innov[b] for a in range(m) for b in range(m))
    if not (d2 <= gate):
        return d2, s, p
    # K = P H^T S^-1 (6 x m); x += K innov; P -= K H P.
    ph = [[row[j] for j in idx] for row in full]
    k = [[sum(ph_i[c] * si[c][b] for c in range(m)) for b in range(m)] for ph_i in ph]
    hp = [full[j] for j in idx]
    new_s = tuple(s[i] + sum(k[i][a] * innov[a] for a in range(m)) for i in range(N_STATES))
    new_p = tuple(
        full[i][j] - sum(k[i][a] * hp[a][j] for a in range(m))
        for i in range(N_STATES)
        for j in range(i, N_STATES)
    )
    if not all(math.isfinite(e) for e in new_s) or not all(new_p[d] > 0.0 for d in DIAG):
        return None
    return d2, (new_s[0], new_s[1], new_s[2], new_s[3], new_s[4], new_s[5]), new_p


_POSE = (0, 1, 2)
_YAW_ONLY = (2,)
_PAIRS = tuple((i, j) for i in range(N_STATES) for j in range(i, N_STATES))  # packed order


def _finish(s: State, new_s: list[float], new_p: Cov, d2: float) -> tuple[float, State, Cov] | None:
    if not math.isfinite(sum(new_s)) or not all(new_p[d] > 0.0 for d in DIAG):
        return None
    return d2, (new_s[0], new_s[1], new_s[2], new_s[3], new_s[4], new_s[5]), new_p


def _correct_pose(
    s: State, p: Cov, innov: list[float], r: tuple[float, ...], gate: float
) -> tuple[float, State, Cov] | None:
    """``correct`` for H = [I3 0]: C = P H^T (the first three columns), S = C[:3] + R, w = S^-1 y,
    x += C w, P -= C S^-1 C^T."""
    (p00, p01, p02, p03, p04, p05, p11, p12, p13, p14, p15,
     p22, p23, p24, p25, _, _, _, _, _, _) = p  # fmt: skip
    s00 = p00 + r[0]
    s11 = p11 + r[1]
    s22 = p22 + r[2]
    c00 = s11 * s22 - p12 * p12
    c01 = p02 * p12 - p01 * s22
    c02 = p01 * p12 - p02 * s11
    det = s00 * c00 + p01 * c01 + p02 * c02
    m2 = s00 * s11 - p01 * p01
    # positive definite: the leading minors are positive (as the pivots of the general path)
    if not (s00 > 0.0 and m2 > 0.0 and det > 0.0 and math.isfinite(det)):
        return None
    inv = 1.0 / det
    i00 = c00 * inv
    i01 = c01 * inv
    i02 = c02 * inv
    i11 = (s00 * s22 - p02 * p02) * inv
    i12 = (p01 * p02 - s00 * p12) * inv
    i22 = m2 * inv
    y0, y1, y2 = innov
    w0 = i00 * y0 + i01 * y1 + i02 * y2
    w1 = i01 * y0 + i11 * y1 + i12 * y2
    w2 = i02 * y0 + i12 * y1 + i22 * y2
    d2 = y0 * w0 + y1 * w1 + y2 * w2
    if not d2 <= gate:
        return d2, s, p
    cols = (
        (p00, p01, p02),
        (p01, p11, p12),
        (p02, p12, p22),
        (p03, p13, p23),
        (p04, p14, p24),
        (p05, p15, p25),
    )
    gains = [
        (a * i00 + b * i01 + c * i02, a * i01 + b * i11 + c * i12, a * i02 + b * i12 + c * i22)
        for a, b, c in cols
    ]
    new_s = [si + a * w0 + b * w1 + c * w2 for si, (a, b, c) in zip(s, cols, strict=True)]
    new_p = tuple(
        p[n] - (gains[i][0] * cols[j][0] + gains[i][1] * cols[j][1] + gains[i][2] * cols[j][2])
        for n, (i, j) in enumerate(_PAIRS)
    )
    return _finish(s, new_s, new_p, d2)


def _correct_yaw(s: State, p: Cov, y: float, r: float, gate: float) -> tuple[float, State, Cov] | None:
    """``correct`` for H = e_yaw: C = P[:, yaw], S = P[yaw][yaw] + r."""
    sv = p[11] + r
    if not (sv > 0.0 and math.isfinite(sv)):
        return None
    d2 = y * y / sv
    if not d2 <= gate:
        return d2, s, p
    col = (p[2], p[7], p[11], p[12], p[13], p[14])
    w = y / sv
    new_s = [si + c * w for si, c in zip(s, col, strict=True)]
    gains = [c / sv for c in col]
    new_p = tuple(p[n] - gains[i] * col[j] for n, (i, j) in enumerate(_PAIRS))
    return _finish(s, new_s, new_p, d2)
