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
measurements applied) to a short history; a fix measured at t_meas is gated and applied at the entry
nearest t_meas, and the entries after it are re-propagated through the stored inputs, re-applying the
measurements stored on them, at most ``catchup_steps_per_tick`` a tick (control/estimator_history.py):
the current estimate goes on being predicted meanwhile, and the corrected branch replaces it when it
has caught up (a 50 ms old fix, a few ticks later). Fixes that fail the gate but agree with each other (they move as the odometry
says the robot moved, up to one rigid offset) mean the filter, not the sensor, is wrong: at the second
such fix in a row the slip covariance is raised and the fix gated again (a skid faster than the random
walk); at the fifth the filter re-localises onto it (a kidnap).

Output smoothing: the filter state takes every correction at once, where it belongs in time; the pose
given out (``x``, ``y``, ``yaw``, ``pose()``, ``measurement()``: what the controller sees) is the state
minus a correction offset that takes each correction and decays as exp(-t / output_smoothing_s), so
a fix does not step the controller's pose. A reset, a re-localisation and a correction larger than
``output_smoothing_max_m`` are passed at once. ``state()``, ``filter_pose()`` and ``last_correction_m``
(the safety's pose-jump input) are the filter's own.

robot_localization's ekf_node is the anchor (an EKF with a Mahalanobis gate per sensor and the same
revert-and-replay idea as its ``smooth_lagged_data`` / ``history_length``); the differences and the
reasons are in docs/estimation.md.

Pure: no I/O, no clock, no threads. The per-tick path (``predict``) is plain float arithmetic with the
covariance kept as its 21 upper-triangle entries and F P F^T written out for the sparse Jacobian.
"""

from __future__ import annotations

import math

from wmr.control.estimator_history import UPDATE_STEPS, DelayHistory, consistent
from wmr.control.estimator_math import (
    DIAG,
    FIX,
    INFLATE,
    N_STATES,
    RELOC,
    STATE_NAMES,
    YAW,
    Meas,
    State,
    correct,
    innovation,
    propagate,
    unpack,
    wrap_angle,
)
from wmr.control.estimator_settings import EstimatorHealth, EstimatorSettings
from wmr.control.types import Measurement

__all__ = ["N_STATES", "STATE_NAMES", "EstimatorHealth", "EstimatorSettings", "PoseEstimator", "wrap_angle"]


class PoseEstimator(DelayHistory):
    """The EKF. Call ``reset`` (or feed a first fix), then ``predict`` once a tick and the updates as
    measurements arrive. All times are the runtime's clock in seconds."""

    def __init__(self, settings: EstimatorSettings | None = None) -> None:
        self.settings = settings if settings is not None else EstimatorSettings()
        st = self.settings
        self._init_history(st)
        self._buffer_s = st.buffer_s
        self._dt_max = st.dt_max_s
        self._hold = st.gyro_hold_s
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
        # output smoothing: the pose given out is the state minus this offset (map frame, continuous yaw)
        self._tau = st.output_smoothing_s
        self._jump_m = st.output_smoothing_max_m
        self._ox = 0.0
        self._oy = 0.0
        self._oyaw = 0.0
        self.output_jumps = 0  # corrections passed to the output at once (re-localisation, too large)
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
        p = [0.0] * (N_STATES * (N_STATES + 1) // 2)
        for i, d in enumerate(DIAG):
            p[d] = sd[i] * sd[i]
        self._s = (x, y, wrap_angle(yaw), gyro_bias, 0.0, 0.0)
        self._p = tuple(p)
        self._t = t_s
        self._initialised = True
        self._g_used = None
        self._clear_history()
        self._ox = self._oy = self._oyaw = 0.0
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
        s, p = propagate(self._s, self._p, dt, v_enc, w_enc, g, self._q)
        self._s = s
        self._p = p
        self._t = t_s
        self._g_used = g
        if self._ox != 0.0 or self._oy != 0.0 or self._oyaw != 0.0:
            self._decay(dt)
        buf = self._buf
        buf.append((t_s, s, p, dt, v_enc, w_enc, g, ()))
        horizon = t_s - self._buffer_s
        c = self._c
        while buf[0][0] < horizon:
            if c >= 0:  # a catch-up keeps the entries it has not re-propagated yet
                if c == 0:
                    break
                c -= 1
            buf.popleft()
        self._c = c
        self._budget = self._per_tick
        if c >= 0:  # a catch-up under way: this tick's share of it, through this tick's entry too
            self._advance()

    # ------------------------------------------------------------------ updates

    def update_fix(self, t_meas_s: float, x: float, y: float, yaw: float) -> bool | None:
        """Fuse a StarGazer fix of (x, y, yaw) measured at t_meas_s: True if accepted, False if not,
        None while held (its entry not yet reached by a catch-up under way: decided when it is).

        The fix is gated and applied at the history entry nearest t_meas_s; the entries after it are
        re-propagated at most ``catchup_steps_per_tick`` a tick and the corrected branch replaces the
        current estimate when it has caught up (docs/estimation.md, "Delay handling"). Before the
        first reset the first fix initialises the filter. A fix failing the gate is rejected and
        counted; the ``relocalise_after``-th failing fix in a row that agrees with the ones before
        is accepted as a re-localisation instead (pose reset to it, counted in ``relocalisations``
        and ``fixes_accepted``). Non-finite fixes are skipped and counted; fixes older than the
        history are dropped (``fixes_stale``).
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
        return self._take(k, (FIX, x, y, yaw), t_meas_s)

    def update_imu_yaw(self, t_s: float, yaw: float) -> bool | None:
        """Fuse the IMU's absolute yaw (its frame + imu_yaw_offset_rad = map): True if accepted, None
        while held (as a fix).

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
        return self._take(k, (YAW, yaw + self.settings.imu_yaw_offset_rad, 0.0, 0.0), t_s)

    def _take(self, k: int, meas: Meas, t_meas: float) -> bool | None:
        """Decide on a measurement at entry k now if its prior is up to date, else hold it; then go on
        with the catch-up within this tick's budget."""
        self._seq += 1
        seq = self._seq
        if self._fresh(k):
            self._budget -= UPDATE_STEPS  # its gate, from the tick's budget (a held one pays when gated)
            r = self._decide(k, meas, t_meas, 0, seq)
            if r is not None:
                self._settle(-1)
                return r
        else:
            self._defer(k, seq, meas, t_meas, 0)
        return self._settle(seq)

    def _decide(self, k: int, meas: Meas, t_meas: float, stage: int, seq: int) -> bool | None:
        """Gate ``meas`` against the up-to-date entry k and act on it (None: held for a second gate)."""
        s_k, p_k = self._buf[k][1], self._buf[k][2]
        idx, innov = innovation(s_k, meas)
        st = self.settings
        if meas[0] == YAW:
            res = correct(s_k, p_k, idx, innov, self._r_yaw, st.imu_yaw_gate_chi2)
            if res is None or not res[0] <= st.imu_yaw_gate_chi2:
                self.imu_yaw_rejected += 1
                return False
            self._put(k, meas, (res[1], res[2]))
            self.imu_yaw_accepted += 1
            return True
        if stage == 0:
            self.last_innovation_m = math.hypot(innov[0], innov[1])
        res = correct(s_k, p_k, idx, innov, self._r_fix, st.gate_chi2)
        if res is None and stage == 0:
            self.fixes_rejected += 1
            return False
        if res is not None:
            self.last_mahalanobis2 = res[0]
            if res[0] <= st.gate_chi2:
                self._put(k, meas, (res[1], res[2]))
                self._fix_taken(t_meas)
                return True
        _, x, y, yaw = meas
        if stage == 0:
            last = self._last_rejected
            agrees = last is not None and consistent(
                last, x, y, yaw, s_k, st.relocalise_tol_m, st.relocalise_tol_rad
            )
            self.reject_streak = self.reject_streak + 1 if agrees else 1
            self._last_rejected = (t_meas, x, y, yaw, s_k[0], s_k[1], s_k[2])
            if last is not None and agrees and self.reject_streak == st.inflate_after:
                k_first = self._locate(last[0])
                if 0 <= k_first <= k:
                    # Raise the slip covariance at the first of them, gate this one again on the
                    # re-propagated prior (now if it is the same entry, else when the catch-up is there).
                    self._put(k_first, (INFLATE, 0.0, 0.0, 0.0))
                    self.slip_inflations += 1
                    if k_first == k:
                        return self._decide(k, meas, t_meas, 1, seq)
                    self._defer(k, seq, meas, t_meas, 1)
                    return None
        n = st.relocalise_after
        if n > 0 and self.reject_streak >= n:
            # The n-th consistent fix in a row is not rejected: it re-localises the filter.
            self._put(k, (RELOC, x, y, yaw))
            self.relocalisations += 1
            self._fix_taken(t_meas)
            return True
        self.fixes_rejected += 1
        return False

    def _fix_taken(self, t_meas_s: float) -> None:
        self.fixes_accepted += 1
        self.reject_streak = 0
        self._last_rejected = None
        self._last_fix_t = max(self._last_fix_t, t_meas_s)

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
        """Output x: the filter's x minus the decaying correction offset (output_smoothing_s)."""
        return self._s[0] - self._ox

    @property
    def y(self) -> float:
        """Output y (smoothed like x)."""
        return self._s[1] - self._oy

    @property
    def yaw(self) -> float:
        """Output heading (smoothed like x), wrapped to [-pi, pi)."""
        return wrap_angle(self._s[2] - self._oyaw)

    @property
    def yaw_continuous(self) -> float:
        """The filter's heading as integrated (no 2 pi jumps; fix innovations are wrapped before they
        enter); not smoothed."""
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
        """The filter's own state [x, y, yaw (continuous), gyro_bias, v_slip, u_skid] (not smoothed)."""
        return self._s

    def pose(self) -> tuple[float, float, float]:
        """Output (x, y, yaw) of P in the map frame, yaw wrapped to [-pi, pi): the filter's pose minus
        the decaying correction offset, so that a fix does not step it (output_smoothing_s)."""
        s = self._s
        return s[0] - self._ox, s[1] - self._oy, wrap_angle(s[2] - self._oyaw)

    def filter_pose(self) -> tuple[float, float, float]:
        """The filter's own (x, y, yaw), yaw wrapped: every correction taken at once."""
        s = self._s
        return s[0], s[1], wrap_angle(s[2])

    @property
    def output_offset(self) -> tuple[float, float, float]:
        """(dx, dy, dyaw) = filter pose - output pose: the part of the corrections not yet passed on."""
        return self._ox, self._oy, self._oyaw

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
        """The controller's input: the output pose of P (smoothed, as ``pose()``) and the encoders' zeta."""
        s = self._s
        return Measurement(
            s[0] - self._ox, s[1] - self._oy, wrap_angle(s[2] - self._oyaw), self._v_enc, self._w_enc
        )

    def covariance_diag(self) -> tuple[float, float, float, float, float, float]:
        p = self._p
        return p[0], p[6], p[11], p[15], p[18], p[20]

    def pose_covariance(self) -> tuple[float, float, float, float, float, float]:
        """(xx, xy, x-yaw, yy, y-yaw, yaw-yaw) of the covariance, read from its packed upper triangle."""
        p = self._p
        return p[0], p[1], p[2], p[6], p[7], p[11]

    def covariance(self) -> tuple[tuple[float, ...], ...]:
        """The full 6x6 covariance (rows), state order STATE_NAMES."""
        return tuple(tuple(row) for row in unpack(self._p))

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

    def _landed(self, before: State, reloc: bool, moved: bool) -> None:
        """The corrected branch replaced the current estimate (``before``): the output offset takes the
        change, unless it is a re-localisation or too large (then the output lands on the state)."""
        s = self._s
        dx = s[0] - before[0]
        dy = s[1] - before[1]
        dist = math.hypot(dx, dy)
        if moved:
            self.last_correction_m = dist
        if self._tau > 0.0:
            if reloc or not dist <= self._jump_m:
                self._ox = self._oy = self._oyaw = 0.0
                self.output_jumps += 1
            else:
                self._ox += dx
                self._oy += dy
                self._oyaw += s[2] - before[2]

    def _decay(self, dt: float) -> None:
        """The output offset decays by exp(-dt / tau) over a step of dt (exact for any dt: rate-independent);
        below 1 nm / 1 nrad it is dropped."""
        f = math.exp(-dt / self._tau)
        ox = self._ox * f
        oy = self._oy * f
        oyaw = self._oyaw * f
        if abs(ox) + abs(oy) + abs(oyaw) < 1e-9:
            ox = oy = oyaw = 0.0
        self._ox = ox
        self._oy = oy
        self._oyaw = oyaw
