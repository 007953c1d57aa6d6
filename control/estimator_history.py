"""The delay history of wmr.control.estimator.PoseEstimator and its bounded catch-up (issue 15).

Every tick appends an entry (t, state, covariance, dt, v, w, gyro used, measurements applied) to the
history. A measurement accepted at an older entry k is applied *there*, and the entries after it are
re-propagated from it through their stored inputs, re-applying the measurements stored on them: the
corrected branch. That work is bounded per tick: at most ``catchup_steps_per_tick`` units (a step is
one unit, a measurement update UPDATE_STEPS, the gate of a new one included), while the current estimate goes on being predicted on
its own branch. When the corrected branch reaches the newest entry it replaces the current estimate
(it *lands*, ``_landed``). A measurement whose entry the catch-up has not reached yet is held
(pending) and decided when it gets there, against the corrected prior: every decision is taken on
exactly the prior a filter that had each measurement on time would have had.

Pure: the catch-up is counted in steps, never in time, so the same inputs give the same outputs.
"""

from __future__ import annotations

import math
import sys
from collections import deque

from wmr.control.estimator_math import (
    DIAG,
    INFLATE,
    N_STATES,
    RELOC,
    YAW,
    Cov,
    Entry,
    Meas,
    State,
    correct,
    innovation,
    pack,
    propagate,
    unpack,
    wrap_angle,
)
from wmr.control.estimator_settings import EstimatorSettings

__all__ = ["UPDATE_STEPS", "DelayHistory", "consistent"]

#: What a measurement update (re-applying a stored one, or gating a pending one) counts against the
#: per-tick budget, in re-propagation steps: it costs about that many (a 3x3 solve in plain floats).
UPDATE_STEPS = 6

# pending: (entry time, sequence number, measurement, measurement time, stage: 0 new, 1 re-gate
# after the slip-covariance inflation)
Pending = tuple[float, int, Meas, float, int]


class DelayHistory:
    """The history, the live (current) state and the corrected branch being re-propagated.

    Subclassed by PoseEstimator, which decides on measurements (``_decide``) and owns the output
    (``_landed``). ``_c`` is the index of the next entry to re-propagate, -1 when no catch-up runs:
    entries before it are up to date, entries from it on hold their inputs but a stale state.
    """

    def _init_history(self, st: EstimatorSettings) -> None:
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
        self._slip_var = (st.initial_v_slip_std**2, st.initial_u_skid_std**2)
        self._tol_s = st.fix_time_tolerance_s
        k = st.catchup_steps_per_tick
        self._per_tick = k if k > 0 else sys.maxsize  # 0: no bound (all at once, as before issue 15)
        self._budget = self._per_tick
        self._buf: deque[Entry] = deque()
        self._s: State = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._p: Cov = (0.0,) * (N_STATES * (N_STATES + 1) // 2)
        self._c = -1
        self._cs: State = self._s
        self._cp: Cov = self._p
        self._pending: list[Pending] = []
        self._seq = 0
        self._await = -1  # the sequence number update_fix / update_imu_yaw waits for
        self._awaited: bool | None = None
        self._land_reloc = False  # a re-localisation is on the corrected branch
        self._land_moved = False  # a fix or IMU yaw update is (not only an inflation)
        self.corrections_landed = 0  # corrected branches that replaced the current estimate
        self.catchup_steps = 0  # entries re-propagated (over the estimator's life)

    def _clear_history(self) -> None:
        self._buf.clear()
        self._c = -1
        self._pending.clear()
        self._land_reloc = self._land_moved = False

    # ---------------------------------------------------------------- subclass hooks

    def _decide(self, k: int, meas: Meas, t_meas: float, stage: int, seq: int) -> bool | None:
        raise NotImplementedError

    def _landed(self, before: State, reloc: bool, moved: bool) -> None:
        raise NotImplementedError

    # ---------------------------------------------------------------- the history

    @property
    def catching_up(self) -> bool:
        """A corrected branch is being re-propagated (the current estimate does not hold it yet)."""
        return self._c >= 0

    @property
    def catchup_backlog(self) -> int:
        """Entries the corrected branch still has to re-propagate (0 when none is under way)."""
        return len(self._buf) - self._c if self._c >= 0 else 0

    def _locate(self, t_meas: float) -> int:
        """Index of the history entry nearest t_meas (the newest if t_meas is later), or -1 if t_meas is
        older than the oldest entry by more than fix_time_tolerance_s."""
        buf = self._buf
        k = len(buf) - 1
        while k > 0 and buf[k][0] > t_meas:
            k -= 1
        t_k = buf[k][0]
        if t_k > t_meas:  # k == 0: older than everything kept
            return 0 if t_k - t_meas <= self._tol_s else -1
        if k + 1 < len(buf) and buf[k + 1][0] - t_meas < t_meas - t_k:
            k += 1
        return k

    def _fresh(self, k: int) -> bool:
        """Is entry k up to date (no catch-up under way, or behind its cursor)?"""
        return self._c < 0 or k < self._c

    def _apply(self, s: State, p: Cov, meas: Meas) -> tuple[State, Cov]:
        """Apply an already accepted measurement (no gate: the decision was taken when it arrived)."""
        kind = meas[0]
        if kind == RELOC:
            return relocalised(s, p, meas, self._r_fix, self._slip_var)
        if kind == INFLATE:
            q = list(p)
            q[DIAG[4]] += self._slip_var[0]
            q[DIAG[5]] += self._slip_var[1]
            return s, tuple(q)
        idx, innov = innovation(s, meas)
        res = correct(s, p, idx, innov, self._r_yaw if kind == YAW else self._r_fix, math.inf)
        if res is None:
            return s, p
        return res[1], res[2]

    def _put(self, k: int, meas: Meas, posterior: tuple[State, Cov] | None = None) -> None:
        """Apply ``meas`` at the (up-to-date) entry k (``posterior``: already computed) and store it
        there; the entries after k are now stale: the corrected branch restarts from k."""
        buf = self._buf
        t, s, p, dt, v, w, g, ms = buf[k]
        s, p = self._apply(s, p, meas) if posterior is None else posterior
        buf[k] = (t, s, p, dt, v, w, g, (*ms, meas))
        self._cs = s
        self._cp = p
        self._c = k + 1
        kind = meas[0]
        if kind == RELOC:
            self._land_reloc = True
        if kind != INFLATE:
            self._land_moved = True

    def _defer(self, k: int, seq: int, meas: Meas, t_meas: float, stage: int) -> None:
        """Hold ``meas`` until the catch-up reaches entry k; first among those already held there."""
        t_k = self._buf[k][0]
        pend = self._pending
        i = 0
        while i < len(pend) and pend[i][0] < t_k:
            i += 1
        pend.insert(i, (t_k, seq, meas, t_meas, stage))

    def _advance(self) -> None:
        """Re-propagate the corrected branch within what is left of this tick's budget; land it when it
        reaches the newest entry. At least one entry per tick, so a catch-up always ends."""
        while self._c >= 0:
            c = self._c
            buf = self._buf
            if c >= len(buf):
                self._land()
                return
            if self._budget <= 0:
                return
            self._step(c)

    def _step(self, j: int) -> None:
        buf = self._buf
        t, _, _, dt, v, w, g, ms = buf[j]
        s, p = propagate(self._cs, self._cp, dt, v, w, g, self._q)
        cost = 1
        for m in ms:
            s, p = self._apply(s, p, m)
            cost += UPDATE_STEPS
        buf[j] = (t, s, p, dt, v, w, g, ms)
        self._cs = s
        self._cp = p
        self._c = j + 1
        self.catchup_steps += 1
        pend = self._pending
        # The measurements held for this entry, now that its prior is up to date (unless a decision
        # moved the catch-up back: an inflation at an earlier entry).
        while pend and pend[0][0] <= t and self._c == j + 1:
            _, seq, meas, t_meas, stage = pend.pop(0)
            cost += UPDATE_STEPS
            r = self._decide(j, meas, t_meas, stage, seq)
            if seq == self._await and r is not None:
                self._awaited = r
        self._budget -= cost

    def _land(self) -> None:
        """The corrected branch has reached the newest entry: it becomes the current estimate."""
        before = self._s
        self._s = self._cs
        self._p = self._cp
        self._c = -1
        reloc, moved = self._land_reloc, self._land_moved
        self._land_reloc = self._land_moved = False
        self.corrections_landed += 1
        self._landed(before, reloc, moved)

    def _settle(self, seq: int) -> bool | None:
        """After an update: go on with the catch-up in this tick's budget; the decision on ``seq`` if it
        was taken (None: still held)."""
        self._await = seq
        self._awaited = None
        self._advance()
        self._await = -1
        return self._awaited


def relocalised(
    s: State, p: Cov, meas: Meas, r_fix: tuple[float, ...], slip_var: tuple[float, float]
) -> tuple[State, Cov]:
    """Pose reset to the fix, pose covariance = fix noise, slip uncertainty back to its initial value.

    The gyro bias (estimated before the jump) and the slip estimates are kept; the pose is
    decorrelated from everything else.
    """
    _, zx, zy, zyaw = meas
    full = unpack(p)
    for i in (0, 1, 2, 4, 5):
        for j in range(N_STATES):
            full[i][j] = 0.0
            full[j][i] = 0.0
    full[0][0], full[1][1], full[2][2] = r_fix
    full[4][4], full[5][5] = slip_var
    yaw = s[2] + wrap_angle(zyaw - s[2])
    return (zx, zy, yaw, s[3], s[4], s[5]), pack(full)


def consistent(
    last: tuple[float, float, float, float, float, float, float],
    x: float,
    y: float,
    yaw: float,
    s_k: State,
    tol_m: float,
    tol_rad: float,
) -> bool:
    """Does this rejected fix agree with the previous rejected one, up to one rigid map offset?

    With the offset (rotation d = fix yaw - estimated yaw), the fixes' displacement must equal the
    estimate's displacement rotated by d, and d must not change.
    """
    _, zx0, zy0, zyaw0, ex0, ey0, eyaw0 = last
    d = wrap_angle(yaw - s_k[2])
    d0 = wrap_angle(zyaw0 - eyaw0)
    if abs(wrap_angle(d - d0)) > tol_rad:
        return False
    c, sn = math.cos(d), math.sin(d)
    ex, ey = s_k[0] - ex0, s_k[1] - ey0
    rx = x - zx0 - (c * ex - sn * ey)
    ry = y - zy0 - (sn * ex + c * ey)
    return math.hypot(rx, ry) <= tol_m
