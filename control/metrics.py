"""Tracking and effort metrics of a run (batch work on arrays, numpy).

Position error e = sqrt(ex^2 + ey^2) of the tracked point (the paper's Table 3: RMSE, max, min), plus
final error, velocity-error RMSE (zeta_c - zeta), torque RMS, torque total variation (a chattering
measure: sum |tau[k+1] - tau[k]| over both wheels, per second) and wheel energy (integral of
|tau psi_dot| dt over both wheels).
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
