"""Settings and health report of wmr.control.estimator.PoseEstimator (split from it to keep modules small)."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import NamedTuple

__all__ = ["EstimatorHealth", "EstimatorSettings"]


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
    - ``catchup_steps_per_tick``: K, the most re-propagation work one tick does for delayed
      measurements (a step through one history entry is one unit, a measurement update, a new
      fix's gate included, UPDATE_STEPS): a fix d seconds old reaches the current estimate about d / (K - 1) s after it
      arrived, the current estimate being predicted on its own meanwhile. 0: no bound (the whole
      re-propagation in the tick the fix arrives, as before issue 15). 1 is refused (it would never
      catch up).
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
    - ``output_smoothing_s``: time constant of the output smoothing (0 disables it). The filter state
      takes each correction at once, where it belongs in time; the pose given to the controller is the
      state minus a correction offset that takes each correction and decays exponentially with this
      time constant, so a fix does not step the pose (and the torque). A re-localisation, a reset
      and a correction larger than ``output_smoothing_max_m`` are passed at once.
    - ``output_smoothing_max_m``: a correction moving the position further than this is not smoothed:
      the output jumps onto the filter state (keep it at or below the safety's ``pose_jump_m``).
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
    catchup_steps_per_tick: int = 12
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
    output_smoothing_s: float = 0.1
    output_smoothing_max_m: float = 0.3

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "use_imu_yaw":
                if not isinstance(value, bool):
                    raise ValueError(f"use_imu_yaw must be a bool, got {value!r}")
                continue
            if f.name in ("relocalise_after", "inflate_after", "catchup_steps_per_tick"):
                if not (isinstance(value, int) and not isinstance(value, bool) and value >= 0):
                    raise ValueError(f"{f.name} must be an integer >= 0, got {value!r}")
                if f.name == "catchup_steps_per_tick" and value == 1:
                    raise ValueError("catchup_steps_per_tick must be 0 (no bound) or >= 2, got 1")
                continue
            if isinstance(value, bool) or not isinstance(value, float | int) or not math.isfinite(value):
                raise ValueError(f"{f.name} must be a finite number, got {value!r}")
            if f.name == "imu_yaw_offset_rad":
                continue
            if f.name in ("gyro_hold_s", "fix_time_tolerance_s", "output_smoothing_s"):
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
