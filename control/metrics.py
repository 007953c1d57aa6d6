"""Tracking and effort metrics of a run (batch work on arrays, numpy).

Position error e = sqrt(ex^2 + ey^2) of the tracked point (the paper's Table 3: RMSE, max, min), plus
final error, velocity-error RMSE (zeta_c - zeta), torque RMS, torque total variation (a chattering
measure: sum |tau[k+1] - tau[k]| over both wheels, per second) and wheel energy (integral of
|tau psi_dot| dt over both wheels). RejectionMetrics: what the disturbances did (against a twin run
without them), steady-state error, settling after the slip ends, and divergence (docs/model.md, Metrics).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class TrackingMetrics:
    rmse_m: float
    max_error_m: float
    min_error_m: float
    final_error_m: float
    velocity_rmse: float
    torque_rms_nm: float
    torque_tv: float
    energy_j: float

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def position_error(x: Array, y: Array, x_d: Array, y_d: Array) -> Array:
    out: Array = np.hypot(x_d - x, y_d - y)
    return out


def compute_metrics(
    t: Array,
    x: Array,
    y: Array,
    x_d: Array,
    y_d: Array,
    v_err: Array,
    w_err: Array,
    tau_r: Array,
    tau_l: Array,
    psi_r_dot: Array,
    psi_l_dot: Array,
) -> TrackingMetrics:
    """Metrics of sampled signals; the torque at index k is the one held over [t_k, t_k+1)."""
    if t.size < 2:
        raise ValueError("metrics need at least two samples")
    e = position_error(x, y, x_d, y_d)
    duration = float(t[-1] - t[0])
    dt = np.diff(t)
    power = np.abs(tau_r * psi_r_dot) + np.abs(tau_l * psi_l_dot)
    energy = float(np.sum(power[:-1] * dt))
    tv = float(np.sum(np.abs(np.diff(tau_r))) + np.sum(np.abs(np.diff(tau_l))))
    return TrackingMetrics(
        rmse_m=float(np.sqrt(np.mean(e * e))),
        max_error_m=float(np.max(e)),
        min_error_m=float(np.min(e)),
        final_error_m=float(e[-1]),
        velocity_rmse=float(np.sqrt(np.mean(v_err * v_err + w_err * w_err))),
        torque_rms_nm=float(np.sqrt(np.mean(0.5 * (tau_r * tau_r + tau_l * tau_l)))),
        torque_tv=tv / duration if duration > 0 else math.nan,
        energy_j=energy,
    )


class RunningMetrics:
    """The same metrics, accumulated sample by sample in O(1) memory (the runtime's loop runs for hours).

    ``add`` takes the sample at t_k with the torque held over [t_k, t_k+1); the energy of a sample is
    counted when the next one arrives, as in compute_metrics.
    """

    __slots__ = ("_e2", "_first_t", "_last", "_max", "_min", "_n", "_tau2", "_tv", "_vel2", "energy_j")

    def __init__(self) -> None:
        self._n = 0
        self._e2 = 0.0
        self._max = -math.inf
        self._min = math.inf
        self._vel2 = 0.0
        self._tau2 = 0.0
        self._tv = 0.0
        self.energy_j = 0.0
        self._first_t = math.nan
        self._last: tuple[float, float, float, float, float] | None = None  # t, tau_r, tau_l, power, e

    @property
    def count(self) -> int:
        return self._n

    def add(
        self,
        t: float,
        error_m: float,
        v_err: float,
        w_err: float,
        tau_r: float,
        tau_l: float,
        psi_r_dot: float,
        psi_l_dot: float,
    ) -> None:
        power = abs(tau_r * psi_r_dot) + abs(tau_l * psi_l_dot)
        last = self._last
        if last is None:
            self._first_t = t
        else:
            self.energy_j += last[3] * (t - last[0])
            self._tv += abs(tau_r - last[1]) + abs(tau_l - last[2])
        self._n += 1
        self._e2 += error_m * error_m
        if error_m > self._max:
            self._max = error_m
        if error_m < self._min:
            self._min = error_m
        self._vel2 += v_err * v_err + w_err * w_err
        self._tau2 += 0.5 * (tau_r * tau_r + tau_l * tau_l)
        self._last = (t, tau_r, tau_l, power, error_m)

    def result(self) -> TrackingMetrics:
        last = self._last
        if last is None or self._n < 2:
            raise ValueError("metrics need at least two samples")
        n = self._n
        duration = last[0] - self._first_t
        return TrackingMetrics(
            rmse_m=math.sqrt(self._e2 / n),
            max_error_m=self._max,
            min_error_m=self._min,
            final_error_m=last[4],
            velocity_rmse=math.sqrt(self._vel2 / n),
            torque_rms_nm=math.sqrt(self._tau2 / n),
            torque_tv=self._tv / duration if duration > 0 else math.nan,
            energy_j=self.energy_j,
        )


# ---------------------------------------------------------------- rejection, settling, divergence

#: The band the tracking error must stay within to count as settled (m).
SETTLING_BAND_M = 0.02
#: The steady-state error is the RMS tracking error over this last fraction of the run.
STEADY_STATE_FRACTION = 0.2
#: A run diverged when its tracking error exceeds max(DIVERGENCE_MIN_M, 2 x its initial error): for
#: this robot (reference speeds ~1 m/s, 20 N m accelerating it at ~9 m/s^2) 5 m off the path is lost,
#: not lagging; a run that starts far away is not diverged for starting there. The Monte Carlo uses
#: the same 5 m.
DIVERGENCE_MIN_M = 5.0


@dataclass(frozen=True, slots=True)
class RejectionMetrics:
    """How well a run rejects its disturbances, measured on the true position of P.

    disturbance_*: distance between P in the run and P in its twin (the same run without slip, load
    and plant mismatch), sample by sample: what the disturbances did, the start-up transient taken out
    (None without a twin or when the twin is not finite). steady_state_error_m: RMS tracking error
    over the last STEADY_STATE_FRACTION of the run. settling_time_s: from the end of the last slip
    until the tracking error stays within SETTLING_BAND_M (None when the slip never ends, ends after
    the run, or the error never settles). diverged, with its reason; torque_peak_nm: max |tau|.
    """

    disturbance_rms_m: float | None
    disturbance_max_m: float | None
    steady_state_error_m: float | None
    settling_time_s: float | None
    diverged: bool
    diverged_reason: str
    torque_peak_nm: float | None

    def as_dict(self) -> dict[str, float | bool | str | None]:
        out: dict[str, float | bool | str | None] = asdict(self)
        out["diverged_reason"] = self.diverged_reason or None
        return out


def _finite_or_none(v: float) -> float | None:
    return v if math.isfinite(v) else None


def _rounded(v: float | None) -> float | None:
    """A time from differences of sample times, without their float noise (to the microsecond)."""
    return None if v is None else round(v, 6)


def divergence_bound_m(initial_error_m: float = 0.0) -> float:
    """max(DIVERGENCE_MIN_M, 2 x the initial tracking error)."""
    start = 2.0 * initial_error_m if math.isfinite(initial_error_m) else 0.0
    return max(DIVERGENCE_MIN_M, start)


def disturbance_distance(
    x: Array, y: Array, x_twin: Array, y_twin: Array
) -> tuple[float | None, float | None]:
    """(RMS, max) over time of |P - P_twin|, over the samples both runs have; None if not finite."""
    n = min(x.size, x_twin.size)
    if n == 0:
        return None, None
    d = np.hypot(x[:n] - x_twin[:n], y[:n] - y_twin[:n])
    if not np.all(np.isfinite(d)):
        return None, None
    return float(np.sqrt(np.mean(d * d))), float(np.max(d))


def steady_state_error(t: Array, e: Array, fraction: float = STEADY_STATE_FRACTION) -> float | None:
    """RMS of e over the samples in the last ``fraction`` of [t0, tN] (None if not finite)."""
    if t.size == 0:
        return None
    start = float(t[-1]) - fraction * float(t[-1] - t[0])
    tail = e[t >= start]
    if tail.size == 0:
        tail = e[-1:]
    return _finite_or_none(float(np.sqrt(np.mean(tail * tail))))


def settling_time(t: Array, e: Array, after_s: float, band_m: float = SETTLING_BAND_M) -> float | None:
    """Time from ``after_s`` (on t's clock; the first sample if earlier) until e stays within ``band_m``
    to the end of the run.

    0 when e is within the band from ``after_s`` on; None when ``after_s`` is not finite or beyond
    the run, or the error is outside the band (or not finite) at the last sample.
    """
    if t.size == 0 or not math.isfinite(after_s):
        return None
    t_after = max(float(t[0]), after_s)
    if t_after > float(t[-1]):
        return None
    window = t >= t_after
    outside = np.flatnonzero(window & ~(e <= band_m))  # NaN counts as outside
    if outside.size == 0:
        return 0.0
    last = int(outside[-1])
    if last + 1 >= t.size:
        return None
    return float(t[last + 1]) - t_after


@np.errstate(over="ignore", invalid="ignore")  # a diverged run: inf/nan, reported, not warned
def rejection_metrics(
    t: Array,
    x: Array,
    y: Array,
    x_d: Array,
    y_d: Array,
    tau_r: Array,
    tau_l: Array,
    *,
    twin: tuple[Array, Array] | None,
    slip_end_s: float,
    state: tuple[Array, ...] = (),
    failure: str = "",
) -> RejectionMetrics:
    """The rejection metrics of a run sampled at t (true P: x, y; reference: x_d, y_d; applied torque).

    ``twin``: (x, y) of the twin's P on the same time grid; ``slip_end_s``: when the last slip ends,
    on t's clock; ``state``: more signals that must stay finite (heading, velocities); ``failure``:
    why the run failed ("" when it did not: cut short, a non-finite command). Diverged: a
    ``failure``, any non-finite state or torque, or a tracking error beyond divergence_bound_m.
    """
    e = position_error(x, y, x_d, y_d)
    reason = failure
    if not reason:
        finite_state = all(bool(np.all(np.isfinite(a))) for a in (x, y, *state))
        if not finite_state:
            reason = "state not finite"
        elif not (np.all(np.isfinite(tau_r)) and np.all(np.isfinite(tau_l))):
            reason = "torque not finite"
        else:
            bound = divergence_bound_m(float(e[0]) if e.size else 0.0)
            worst = float(np.max(e)) if e.size else 0.0
            if not worst <= bound:
                reason = f"tracking error {worst:.3g} m beyond the {bound:.3g} m bound"
    peak = float(max(np.max(np.abs(tau_r)), np.max(np.abs(tau_l)))) if tau_r.size else math.nan
    d_rms, d_max = disturbance_distance(x, y, *twin) if twin is not None else (None, None)
    return RejectionMetrics(
        disturbance_rms_m=d_rms,
        disturbance_max_m=d_max,
        steady_state_error_m=steady_state_error(t, e),
        settling_time_s=_rounded(settling_time(t, e, slip_end_s)),
        diverged=bool(reason),
        diverged_reason=reason,
        torque_peak_nm=_finite_or_none(peak),
    )
