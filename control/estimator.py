"""Pose estimation of the tracked point P (x, y, yaw) in the map frame: an EKF with slip states.

State, in this order: [x, y, yaw, gyro_bias, v_slip, u_skid]. v_slip is the paper's delta_v (encoder v
minus the true forward velocity of P), u_skid its u (lateral skid velocity of P, positive to the left);
both, and the gyro bias, are random walks. Inputs every tick: the encoders' zeta = (v, w) and, when
one arrived, an IMU gyro z sample (true yaw rate + bias + noise). The motion model is the paper's (6)
for P (docs/model.md):

    x_dot = (v - v_slip) cos yaw - u_skid sin yaw,   y_dot = (v - v_slip) sin yaw + u_skid cos yaw
    yaw_dot = gyro_z - gyro_bias   (or the encoder w when no gyro sample is fresh, with more noise)

Updates: StarGazer fixes of (x, y, yaw), delayed (the fix carries its measurement time), gated by the
squared Mahalanobis distance (chi-square, 3 dof); optionally the IMU's own yaw (off by default).
Delayed measurements are applied where they belong: every tick appends (t, state, covariance, inputs,
measurements applied) to a short history; a fix measured at t_meas is applied to the entry nearest
t_meas and the filter is re-propagated to now through the stored inputs, re-applying the measurements
stored on later entries. Fixes that fail the gate but agree with each other (they move as the odometry
says the robot moved, up to one rigid offset) mean the filter, not the sensor, is wrong: at the second
such fix in a row the slip covariance is raised and the fix gated again (a skid faster than the random
walk); at the fifth the filter re-localises onto it (a kidnap).

robot_localization's ekf_node is the anchor (an EKF with a Mahalanobis gate per sensor and the same
revert-and-replay idea as its ``smooth_lagged_data`` / ``history_length``); the differences and the
reasons are in docs/estimation.md.

Pure: no I/O, no clock, no threads. The per-tick path (``predict``) is plain float arithmetic with the
covariance kept as its 21 upper-triangle entries and F P F^T written out for the sparse Jacobian.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, fields
from typing import NamedTuple

from control.types import Measurement

__all__ = ["N_STATES", "STATE_NAMES", "EstimatorHealth", "EstimatorSettings", "PoseEstimator", "wrap_angle"]

STATE_NAMES = ("x", "y", "yaw", "gyro_bias", "v_slip", "u_skid")
N_STATES = 6

_TWO_PI = 2.0 * math.pi

# Upper-triangle storage of the symmetric 6x6 covariance: _IDX[i][j] is the flat index of P[i][j].
_IDX: tuple[tuple[int, ...], ...] = tuple(
    tuple(
        (min(i, j) * (2 * N_STATES - min(i, j) + 1)) // 2 + (max(i, j) - min(i, j)) for j in range(N_STATES)
    )
    for i in range(N_STATES)
)
_DIAG = tuple(_IDX[i][i] for i in range(N_STATES))
_N_UPPER = N_STATES * (N_STATES + 1) // 2

_FIX = 0  # measurement kinds stored in the history
_YAW = 1
_RELOC = 2
_INFLATE = 3

State = tuple[float, float, float, float, float, float]
Cov = tuple[float, ...]  # 21 upper-triangle entries, row-major
Meas = tuple[int, float, float, float]  # kind, then (x, y, yaw) or (yaw, 0, 0)
# t, state, covariance, dt of the step that ended at t, v, w, gyro used (None: encoder w), measurements
Entry = tuple[float, State, Cov, float, float, float, float | None, tuple[Meas, ...]]


def wrap_angle(a: float) -> float:
    """Wrap to [-pi, pi)."""
    return (a + math.pi) % _TWO_PI - math.pi


@dataclass(frozen=True, slots=True)
class EstimatorSettings:
    """Noise model, gates and buffers of :class:`PoseEstimator`. SI units throughout.

    Process noise is given as densities (the standard deviation gained after 1 s of a white-noise
    driven random walk), so it does not depend on the loop rate: variance added per step = density^2 dt.

    - ``position_noise``: m/sqrt(s), white velocity error of P not explained by the slip states
      (encoder quantisation, wheel radius error, floor bumps).
    - ``gyro_noise``: rad/sqrt(s), the angle random walk of the gyro (yaw noise while a gyro sample is fresh).
    - ``encoder_yaw_noise``: rad/sqrt(s), yaw noise when the yaw rate comes from the encoder w (no
      fresh gyro sample): much larger, as w includes the unmodelled yaw slip delta_w.
    - ``gyro_bias_walk``: rad/s/sqrt(s), how fast the gyro bias may wander.
    - ``v_slip_walk``, ``u_skid_walk``: m/s/sqrt(s), how fast the slip and skid velocities may change
      (they are what lets the filter follow the slip that the encoders cannot see).
    - ``fix_std_xy_m``, ``fix_std_yaw_rad``: StarGazer fix noise (1 sigma).
    - ``gate_chi2``: squared-Mahalanobis gate on the 3-dof fix innovation (16.27 = chi-square 99.9 %).
    - ``inflate_after``: when this many fixes in a row fail the gate and agree with each other (see
      below), the filter is taken to have diverged (locked onto a wrong slip, e.g. a skid changing
      faster than the random walk allows) rather than to see outliers: the slip covariance is raised
      by its initial value at the first of them and the newest is gated again (0 disables).
    - ``relocalise_after``: N. When N fixes in a row fail the gate and each agrees with the one before
      (same rigid offset from the estimate, within ``relocalise_tol_m``/``_rad``), the N-th is not
      rejected but taken as a re-localisation: the pose is reset onto it (N - 1 fixes were rejected).
      0 disables it.
    - ``buffer_s``: history kept for delayed fixes (older fixes are dropped as stale).
    - ``fix_time_tolerance_s``: how far outside the history a fix time may lie and still be applied at
      the nearest entry.
    - ``gyro_hold_s``: a gyro sample is used for this long after it arrived (the gyro is slower than
      the loop); after that the encoder w takes over until the next sample.
    - ``dt_max_s``: longest prediction step (a longer gap between ticks is clamped and counted).
    - ``initial_*``: 1-sigma initial uncertainty set by ``reset`` (the slip ones are large so that the
      filter picks up a robot that is already skidding; they also apply after a re-localisation).
    - ``use_imu_yaw``: fuse the IMU's own absolute yaw (off: it drifts and is magnetically disturbed);
      ``imu_yaw_std_rad`` is its weight, ``imu_yaw_offset_rad`` turns the IMU's yaw into the map frame,
      ``imu_yaw_gate_chi2`` gates it (1 dof; 10.83 = 99.9 %).
    - ``max_position_std_m``: ``health()`` reports not ok when the position 1-sigma exceeds this.
    """

    position_noise: float = 0.005
    gyro_noise: float = 0.002
    encoder_yaw_noise: float = 0.05
    gyro_bias_walk: float = 0.0005
    v_slip_walk: float = 0.02
    u_skid_walk: float = 0.04
    fix_std_xy_m: float = 0.01
    fix_std_yaw_rad: float = 0.01
    gate_chi2: float = 16.27
    inflate_after: int = 2
    relocalise_after: int = 5
    relocalise_tol_m: float = 0.15
    relocalise_tol_rad: float = 0.15
    buffer_s: float = 0.5
    fix_time_tolerance_s: float = 0.02
    gyro_hold_s: float = 0.02
    dt_max_s: float = 0.1
    initial_position_std_m: float = 0.01
    initial_yaw_std_rad: float = 0.01
    initial_gyro_bias_std: float = 0.02
    initial_v_slip_std: float = 0.1
    initial_u_skid_std: float = 0.3
    use_imu_yaw: bool = False
    imu_yaw_std_rad: float = 0.05
    imu_yaw_offset_rad: float = 0.0
    imu_yaw_gate_chi2: float = 10.83
    max_position_std_m: float = 0.1

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "use_imu_yaw":
                if not isinstance(value, bool):
                    raise ValueError(f"use_imu_yaw must be a bool, got {value!r}")
                continue
            if f.name in ("relocalise_after", "inflate_after"):
                if not (isinstance(value, int) and not isinstance(value, bool) and value >= 0):
                    raise ValueError(f"{f.name} must be an integer >= 0, got {value!r}")
                continue
            if isinstance(value, bool) or not isinstance(value, float | int) or not math.isfinite(value):
                raise ValueError(f"{f.name} must be a finite number, got {value!r}")
            if f.name == "imu_yaw_offset_rad":
                continue
            if f.name in ("gyro_hold_s", "fix_time_tolerance_s"):
                if value < 0.0:
                    raise ValueError(f"{f.name} must be >= 0, got {value!r}")
            elif not value > 0.0:
                raise ValueError(f"{f.name} must be > 0, got {value!r}")
        if self.dt_max_s > 1.0:
            raise ValueError(f"dt_max_s must be <= 1 s, got {self.dt_max_s!r}")


class EstimatorHealth(NamedTuple):
    """What the runtime's safety layer needs to decide whether the pose may be used."""

    ok: bool  # initialised, finite, a fresh fix and a small enough position uncertainty
    initialised: bool
    fix_age_s: float  # since the measurement time of the newest accepted fix (inf: none yet)
    fix_fresh: bool
    position_std_m: float  # sqrt of the larger of var(x), var(y)
    yaw_std_rad: float
    reject_streak: int  # consecutive rejected fixes


def _propagate(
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


def _full(p: Cov) -> list[list[float]]:
    return [[p[k] for k in row] for row in _IDX]


def _pack(m: list[list[float]]) -> Cov:
    return tuple(m[i][j] for i in range(N_STATES) for j in range(i, N_STATES))


def _inverse(a: list[list[float]]) -> list[list[float]] | None:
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


def _innovation(s: State, meas: Meas) -> tuple[tuple[int, ...], list[float]]:
    kind, a, b, c = meas
    if kind == _YAW:
        return (2,), [wrap_angle(a - s[2])]
    return (0, 1, 2), [a - s[0], b - s[1], wrap_angle(c - s[2])]


def _correct(
    s: State, p: Cov, idx: tuple[int, ...], innov: list[float], r: tuple[float, ...], gate: float
) -> tuple[float, State, Cov] | None:
    """EKF update for a measurement of the states ``idx`` (H selects them).

    Returns (squared Mahalanobis distance, state, covariance); the state is unchanged when the
    distance exceeds ``gate``. None when the innovation covariance is not positive definite.
    """
    full = _full(p)
    m = len(idx)
    sm = [[full[i][j] + (r[a] if a == b else 0.0) for b, j in enumerate(idx)] for a, i in enumerate(idx)]
    si = _inverse(sm)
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
    if not all(math.isfinite(e) for e in new_s) or not all(new_p[d] > 0.0 for d in _DIAG):
        return None
    return d2, (new_s[0], new_s[1], new_s[2], new_s[3], new_s[4], new_s[5]), new_p


class PoseEstimator:
    """The EKF. Call ``reset`` (or feed a first fix), then ``predict`` once a tick and the updates as
    measurements arrive. All times are the runtime's clock in seconds."""

    def __init__(self, settings: EstimatorSettings | None = None) -> None:
        self.settings = settings if settings is not None else EstimatorSettings()
        st = self.settings
        self._q = (
            st.position_noise**2,
            st.gyro_noise**2,
            st.gyro_bias_walk**2,
            st.v_slip_walk**2,
            st.u_skid_walk**2,
            st.encoder_yaw_noise**2,
        )
        self._r_fix = (st.fix_std_xy_m**2, st.fix_std_xy_m**2, st.fix_std_yaw_rad**2)
        self._r_yaw = (st.imu_yaw_std_rad**2,)
        self._buffer_s = st.buffer_s
        self._dt_max = st.dt_max_s
        self._hold = st.gyro_hold_s
        self._buf: deque[Entry] = deque()
        self._s: State = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._p: Cov = (0.0,) * _N_UPPER
        self._t = -math.inf
        self._initialised = False
        self._v_enc = 0.0
        self._w_enc = 0.0
        self._gyro = 0.0
        self._gyro_t = -math.inf
        self._g_used: float | None = None
        # counters (monotonic over the estimator's life; reset() keeps them)
        self.fixes_accepted = 0
        self.fixes_rejected = 0
        self.fixes_stale = 0
        self.relocalisations = 0
        self.slip_inflations = 0  # divergence suspected: slip covariance raised (see inflate_after)
        self.imu_yaw_accepted = 0
        self.imu_yaw_rejected = 0
        self.nonfinite_inputs = 0
        self.dt_clamped = 0
        self.encoder_yaw_ticks = 0  # ticks predicted with the encoder w (no fresh gyro sample)
        # last fix diagnostics
        self.last_innovation_m = 0.0  # position innovation of the last fix evaluated (before update)
        self.last_mahalanobis2 = 0.0
        self.last_correction_m = 0.0  # how far the current position moved on the last accepted fix
        self.reject_streak = 0
        self._last_fix_t = -math.inf
        self._last_rejected: tuple[float, float, float, float, float, float, float] | None = None

    # ------------------------------------------------------------------ set-up

    def reset(self, x: float, y: float, yaw: float, t_s: float, *, gyro_bias: float = 0.0) -> None:
        """Start at pose (x, y, yaw) at time t_s, slip estimates 0, initial covariance from the settings.

        The history is cleared; counters are kept. Non-finite arguments are refused (ValueError).
        """
        if not all(math.isfinite(a) for a in (x, y, yaw, t_s, gyro_bias)):
            raise ValueError(
                f"reset needs finite x, y, yaw, t_s, gyro_bias, got {(x, y, yaw, t_s, gyro_bias)}"
            )
        st = self.settings
        sd = (
            st.initial_position_std_m,
            st.initial_position_std_m,
            st.initial_yaw_std_rad,
            st.initial_gyro_bias_std,
            st.initial_v_slip_std,
            st.initial_u_skid_std,
        )
        p = [0.0] * _N_UPPER
        for i, d in enumerate(_DIAG):
            p[d] = sd[i] * sd[i]
        self._s = (x, y, wrap_angle(yaw), gyro_bias, 0.0, 0.0)
        self._p = tuple(p)
        self._t = t_s
        self._initialised = True
        self._g_used = None
        self._buf.clear()
        self._buf.append((t_s, self._s, self._p, 0.0, self._v_enc, self._w_enc, None, ()))
        self.reject_streak = 0
        self._last_rejected = None
        self._last_fix_t = -math.inf

    # ------------------------------------------------------------------ per tick

    def predict(self, t_s: float, v_enc: float, w_enc: float, gyro_z: float | None = None) -> None:
        """Propagate to the tick time t_s with the encoders' zeta = (v, w) and a new gyro sample, if any.

        dt is taken from the previous call and clamped to [0, dt_max_s]. ``gyro_z`` is a sample that
        arrived since the last tick, else None (passing an old sample again would restart its hold); a
        sample is used until it is gyro_hold_s old, then the encoder w. Non-finite t, v or w skip the tick (counted); a
        non-finite gyro sample is ignored (counted).
        """
        if not math.isfinite(t_s + v_enc + w_enc):
            self.nonfinite_inputs += 1
            return
        if gyro_z is not None:
            if math.isfinite(gyro_z):
                self._gyro = gyro_z
                self._gyro_t = t_s
            else:
                self.nonfinite_inputs += 1
        self._v_enc = v_enc
        self._w_enc = w_enc
        if not self._initialised:
            self._t = t_s
            return
        dt = t_s - self._t
        if not dt > 0.0:
            return
        if dt > self._dt_max:
            dt = self._dt_max
            self.dt_clamped += 1
        g: float | None = self._gyro if t_s - self._gyro_t <= self._hold else None
        if g is None:
            self.encoder_yaw_ticks += 1
        s, p = _propagate(self._s, self._p, dt, v_enc, w_enc, g, self._q)
        self._s = s
        self._p = p
        self._t = t_s
        self._g_used = g
        buf = self._buf
        buf.append((t_s, s, p, dt, v_enc, w_enc, g, ()))
        horizon = t_s - self._buffer_s
        while buf[0][0] < horizon:
            buf.popleft()

    # ------------------------------------------------------------------ updates

    def update_fix(self, t_meas_s: float, x: float, y: float, yaw: float) -> bool:
        """Fuse a StarGazer fix of (x, y, yaw) measured at t_meas_s; True if it entered the state.

        The fix is applied at the history entry nearest t_meas_s and the filter is re-propagated to the
        current time. Before the first reset the first fix initialises the filter. A fix failing the
        gate is rejected and counted; the ``relocalise_after``-th failing fix in a row that agrees with
        the ones before is accepted as a re-localisation instead (pose reset to it, counted in
        ``relocalisations`` and ``fixes_accepted``). Non-finite fixes are skipped and counted; fixes
        older than the history are dropped (``fixes_stale``).
        """
        if not math.isfinite(t_meas_s + x + y + yaw):
            self.nonfinite_inputs += 1
            return False
        if not self._initialised:
            self.reset(x, y, yaw, t_meas_s)
            self.fixes_accepted += 1
            self._last_fix_t = t_meas_s
            return True
        k = self._locate(t_meas_s)
        if k < 0:
            self.fixes_stale += 1
            return False
        entry = self._buf[k]
        s_k, p_k = entry[1], entry[2]
        meas: Meas = (_FIX, x, y, yaw)
        idx, innov = _innovation(s_k, meas)
        self.last_innovation_m = math.hypot(innov[0], innov[1])
        res = _correct(s_k, p_k, idx, innov, self._r_fix, self.settings.gate_chi2)
        if res is None:
            self.fixes_rejected += 1
            return False
        d2 = res[0]
        self.last_mahalanobis2 = d2
        if d2 <= self.settings.gate_chi2:
            self._commit(k, meas, (res[1], res[2]))
            self._fix_taken(t_meas_s)
            return True
        last = self._last_rejected
        consistent = last is not None and self._consistent(last, x, y, yaw, s_k)
        self.reject_streak = self.reject_streak + 1 if consistent else 1
        self._last_rejected = (t_meas_s, x, y, yaw, s_k[0], s_k[1], s_k[2])
        if last is not None and consistent and self.reject_streak == self.settings.inflate_after:
            k_first = self._locate(last[0])
            if k_first >= 0 and k_first <= k:
                self._commit(k_first, (_INFLATE, 0.0, 0.0, 0.0))
                self.slip_inflations += 1
                s_k, p_k = self._buf[k][1], self._buf[k][2]
                idx, innov = _innovation(s_k, meas)
                res = _correct(s_k, p_k, idx, innov, self._r_fix, self.settings.gate_chi2)
                if res is not None:
                    self.last_mahalanobis2 = res[0]
                    if res[0] <= self.settings.gate_chi2:
                        self._commit(k, meas, (res[1], res[2]))
                        self._fix_taken(t_meas_s)
                        return True
        n = self.settings.relocalise_after
        if n > 0 and self.reject_streak >= n:
            # The n-th consistent fix in a row is not rejected: it re-localises the filter.
            self._commit(k, (_RELOC, x, y, yaw))
            self.relocalisations += 1
            self._fix_taken(t_meas_s)
            return True
        self.fixes_rejected += 1
        return False

    def _fix_taken(self, t_meas_s: float) -> None:
        self.fixes_accepted += 1
        self.reject_streak = 0
        self._last_rejected = None
        self._last_fix_t = max(self._last_fix_t, t_meas_s)

    def update_imu_yaw(self, t_s: float, yaw: float) -> bool:
        """Fuse the IMU's absolute yaw (its frame + imu_yaw_offset_rad = map); True if it entered the state.

        Ignored (False) unless ``use_imu_yaw``; gated on 1 dof; applied in the history like a fix.
        """
        if not self.settings.use_imu_yaw or not self._initialised:
            return False
        if not math.isfinite(t_s + yaw):
            self.nonfinite_inputs += 1
            return False
        k = self._locate(t_s)
        if k < 0:
            return False
        meas: Meas = (_YAW, yaw + self.settings.imu_yaw_offset_rad, 0.0, 0.0)
        s_k, p_k = self._buf[k][1], self._buf[k][2]
        idx, innov = _innovation(s_k, meas)
        res = _correct(s_k, p_k, idx, innov, self._r_yaw, self.settings.imu_yaw_gate_chi2)
        if res is None or not res[0] <= self.settings.imu_yaw_gate_chi2:
            self.imu_yaw_rejected += 1
            return False
        self._commit(k, meas, (res[1], res[2]))
        self.imu_yaw_accepted += 1
        return True

    # ------------------------------------------------------------------ outputs

    @property
    def initialised(self) -> bool:
        return self._initialised

    @property
    def t_s(self) -> float:
        """Time of the current estimate (the last predicted tick)."""
        return self._t

    @property
    def x(self) -> float:
        return self._s[0]

    @property
    def y(self) -> float:
        return self._s[1]

    @property
    def yaw(self) -> float:
        """Heading wrapped to [-pi, pi)."""
        return wrap_angle(self._s[2])

    @property
    def yaw_continuous(self) -> float:
        """Heading as integrated (no 2 pi jumps; fix innovations are wrapped before they enter)."""
        return self._s[2]

    @property
    def gyro_bias(self) -> float:
        return self._s[3]

    @property
    def v_slip(self) -> float:
        """Estimated longitudinal slip velocity delta_v = encoder v - true forward velocity (m/s)."""
        return self._s[4]

    @property
    def u_skid(self) -> float:
        """Estimated lateral skid velocity u of P, positive to the left (m/s)."""
        return self._s[5]

    def state(self) -> State:
        """[x, y, yaw (continuous), gyro_bias, v_slip, u_skid]."""
        return self._s

    def pose(self) -> tuple[float, float, float]:
        """(x, y, yaw) of P in the map frame, yaw wrapped to [-pi, pi)."""
        s = self._s
        return s[0], s[1], wrap_angle(s[2])

    @property
    def zeta(self) -> tuple[float, float]:
        """zeta = (v, w) from the encoders, as the paper's controller uses it (last tick's input)."""
        return self._v_enc, self._w_enc

    def body_velocity(self) -> tuple[float, float]:
        """Estimated true body velocity of P: (forward = v - v_slip, yaw rate = gyro - bias, or w)."""
        s = self._s
        g = self._g_used
        return self._v_enc - s[4], (g - s[3]) if g is not None else self._w_enc

    def measurement(self) -> Measurement:
        """The controller's input: estimated pose of P and the encoders' zeta."""
        s = self._s
        return Measurement(s[0], s[1], wrap_angle(s[2]), self._v_enc, self._w_enc)

    def covariance_diag(self) -> tuple[float, float, float, float, float, float]:
        p = self._p
        return p[0], p[6], p[11], p[15], p[18], p[20]

    def covariance(self) -> tuple[tuple[float, ...], ...]:
        """The full 6x6 covariance (rows), state order STATE_NAMES."""
        return tuple(tuple(row) for row in _full(self._p))

    def last_fix_age(self, t_s: float) -> float:
        """Seconds since the measurement time of the newest accepted fix (inf if none)."""
        return t_s - self._last_fix_t

    def health(self, t_s: float, max_fix_age_s: float = 0.5) -> EstimatorHealth:
        """ok = initialised, finite, a fix accepted within max_fix_age_s and position 1-sigma small."""
        p = self._p
        pos_std = math.sqrt(max(p[0], p[6]))
        yaw_std = math.sqrt(p[11])
        age = self.last_fix_age(t_s)
        fresh = age <= max_fix_age_s
        finite = all(math.isfinite(e) for e in self._s) and all(math.isfinite(e) for e in p)
        ok = self._initialised and finite and fresh and pos_std <= self.settings.max_position_std_m
        return EstimatorHealth(ok, self._initialised, age, fresh, pos_std, yaw_std, self.reject_streak)

    @property
    def buffer_len(self) -> int:
        """Entries in the delay history (about buffer_s times the loop rate)."""
        return len(self._buf)

    # ------------------------------------------------------------------ internals

    def _locate(self, t_meas: float) -> int:
        """Index of the history entry nearest t_meas (the newest if t_meas is later), or -1 if t_meas is
        older than the oldest entry by more than fix_time_tolerance_s."""
        buf = self._buf
        k = len(buf) - 1
        while k > 0 and buf[k][0] > t_meas:
            k -= 1
        t_k = buf[k][0]
        if t_k > t_meas:  # k == 0: older than everything kept
            return 0 if t_k - t_meas <= self.settings.fix_time_tolerance_s else -1
        if k + 1 < len(buf) and buf[k + 1][0] - t_meas < t_meas - t_k:
            k += 1
        return k

    def _apply(self, s: State, p: Cov, meas: Meas) -> tuple[State, Cov]:
        """Apply an already accepted measurement (no gate: the decision was taken when it arrived)."""
        kind = meas[0]
        if kind == _RELOC:
            return self._relocalised(s, p, meas)
        if kind == _INFLATE:
            st = self.settings
            q = list(p)
            q[_DIAG[4]] += st.initial_v_slip_std**2
            q[_DIAG[5]] += st.initial_u_skid_std**2
            return s, tuple(q)
        idx, innov = _innovation(s, meas)
        res = _correct(s, p, idx, innov, self._r_yaw if kind == _YAW else self._r_fix, math.inf)
        if res is None:
            return s, p
        return res[1], res[2]

    def _relocalised(self, s: State, p: Cov, meas: Meas) -> tuple[State, Cov]:
        """Pose reset to the fix, pose covariance = fix noise, slip uncertainty back to its initial value.

        The gyro bias (estimated before the jump) and the slip estimates are kept; the pose is
        decorrelated from everything else.
        """
        _, zx, zy, zyaw = meas
        st = self.settings
        full = _full(p)
        for i in range(3):
            for j in range(N_STATES):
                full[i][j] = 0.0
                full[j][i] = 0.0
        for i in (4, 5):
            for j in range(N_STATES):
                full[i][j] = 0.0
                full[j][i] = 0.0
        full[0][0], full[1][1], full[2][2] = self._r_fix
        full[4][4] = st.initial_v_slip_std**2
        full[5][5] = st.initial_u_skid_std**2
        yaw = s[2] + wrap_angle(zyaw - s[2])
        return (zx, zy, yaw, s[3], s[4], s[5]), _pack(full)

    def _commit(self, k: int, meas: Meas, posterior: tuple[State, Cov] | None = None) -> None:
        """Apply ``meas`` at history entry k (``posterior``: already computed), then re-propagate and
        re-apply the measurements stored on later entries, up to now."""
        buf = self._buf
        before = self._s
        t, s, p, dt, v, w, g, ms = buf[k]
        s, p = self._apply(s, p, meas) if posterior is None else posterior
        buf[k] = (t, s, p, dt, v, w, g, (*ms, meas))
        q = self._q
        for j in range(k + 1, len(buf)):
            t, _, _, dt, v, w, g, ms = buf[j]
            s, p = _propagate(s, p, dt, v, w, g, q)
            for m in ms:
                s, p = self._apply(s, p, m)
            buf[j] = (t, s, p, dt, v, w, g, ms)
        self._s = s
        self._p = p
        if meas[0] != _INFLATE:
            self.last_correction_m = math.hypot(s[0] - before[0], s[1] - before[1])

    def _consistent(
        self,
        last: tuple[float, float, float, float, float, float, float],
        x: float,
        y: float,
        yaw: float,
        s_k: State,
    ) -> bool:
        """Does this rejected fix agree with the previous rejected one, up to one rigid map offset?

        With the offset (rotation d = fix yaw - estimated yaw), the fixes' displacement must equal the
        estimate's displacement rotated by d, and d must not change.
        """
        _, zx0, zy0, zyaw0, ex0, ey0, eyaw0 = last
        d = wrap_angle(yaw - s_k[2])
        d0 = wrap_angle(zyaw0 - eyaw0)
        if abs(wrap_angle(d - d0)) > self.settings.relocalise_tol_rad:
            return False
        c, sn = math.cos(d), math.sin(d)
        ex, ey = s_k[0] - ex0, s_k[1] - ey0
        rx = x - zx0 - (c * ex - sn * ey)
        ry = y - zy0 - (sn * ex + c * ey)
        return math.hypot(rx, ry) <= self.settings.relocalise_tol_m
