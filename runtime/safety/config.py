"""The safety supervisor's thresholds: one frozen, validated dataclass (docs/safety.md explains each).

Every field has a default that suits the paper's robot (76 kg, wheel radius 0.06 m, 500 Hz loop).
``__post_init__`` rejects a bad value with a ``ValueError`` that names the field, so a typo in the
configuration cannot silently switch a protection off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

__all__ = ["SafetyConfig"]

_BOOL_FIELDS = frozenset({"obstacle_detector_stop", "require_start_after_reset"})
_INT_FIELDS = frozenset({"overrun_streak_limit"})
# May be 0: 0 switches the check off (tracking error, stop monitor) or removes the band (hysteresis).
_ZERO_OK = frozenset(
    {"tracking_error_limit_m", "stop_monitor_margin_s", "clearance_hysteresis_m", "fov_margin_deg"}
)


@dataclass(frozen=True, slots=True)
class SafetyConfig:
    """Thresholds of :class:`wmr.runtime.safety.SafetySupervisor`. SI units; angles in degrees where named.

    Limits applied to every torque command (``SafetySupervisor.gate``):

    - ``torque_limit_nm``: peak wheel torque; both wheels are scaled together (the turn is kept).
    - ``wheel_speed_limit_radps``: above it, torque that would speed a wheel up further is removed.

    Controlled stop (STOP, stop category 1) by time-scaling the reference (``SpeedScaler``):

    - ``decel_mps2``: the forward deceleration the stop ramp may ask for.
    - ``wheel_accel_limit_radps2``: the wheel acceleration the ramp may ask for (limits the ramp of a
      turning reference, where a wheel runs faster than the body).
    - ``min_ref_speed_mps``: the "small" in ``decel / max(|v_ref|, small)``: the ramp rate at which a
      nearly stopped reference is scaled.

    Obstacle clearance (automatic SLOW/STOP, like a laser scanner's protective field with auto-restart):

    - ``slow_distance_m``: clearance in the direction of motion below which the reference is slowed.
    - ``stop_distance_m``: clearance at or below which STOP is commanded (see docs/safety.md for the
      stopping-distance check this value has to pass).
    - ``clearance_hysteresis_m``: an obstacle STOP ends once the clearance exceeds stop + this.
    - ``obstacle_detector_stop``: a detection by the (forward) obstacle detector commands STOP.
    - ``fov_margin_deg``: a sensor protects a direction of travel when that direction lies within its
      half field of view plus this margin.
    - ``direction_deadband_mps``: |v| below this counts as "nearly stopped"; the direction of motion
      is then the reference's.

    Stream timeouts (a stream that has reported once and then goes silent this long):
    ``drives_timeout_s`` -> FAULT, ``touch_timeout_s`` -> ESTOP (we cannot know whether we hit
    something), ``position_timeout_s``, ``imu_timeout_s``, ``ranges_timeout_s``,
    ``obstacle_timeout_s`` -> STOP.

    Estimator and loop health (-> STOP, start needed once cleared):

    - ``pose_jump_m``: the estimator's last correction moved the pose further than this.
    - ``max_position_std_m``: position 1-sigma above this.
    - ``overrun_streak_limit``: this many loop overruns in a row.
    - ``saturation_time_s``: the controller asked for the torque limit (or more) this long without a break.
    - ``tracking_error_limit_m``: distance to the reference above this (0: off).

    Standstill and restart:

    - ``holding_speed_mps``, ``holding_yaw_rate_radps``: below both, a STOP has reached standstill
      ("holding"); a reset is refused while the robot moves faster.
    - ``stop_monitor_margin_s``: a STOP is monitored against the deceleration it was given (like
      SS1 of IEC 61800-5-2): after this grace (the controller's lag), |v| and |w| must stay below
      the linear ramp from their values at the start of the stop down to zero over the ramp time
      max(|v| / decel, max|psi_dot| / wheel accel), plus the tolerances below, else ESTOP. 0: off.
    - ``stop_monitor_speed_mps``, ``stop_monitor_yaw_rate_radps``: the tolerances of that ramp, and
      the standstill band at its end: above the encoders' resolution and noise (at 500 Hz one count
      of a 16384-count encoder is 0.012 m/s on a 0.06 m wheel) and the controller's slow creep
      back to a frozen reference.
    - ``require_start_after_reset``: after power-on and after a reset the robot waits for a start.
    """

    torque_limit_nm: float = 20.0
    wheel_speed_limit_radps: float = 30.0
    wheel_accel_limit_radps2: float = 20.0
    decel_mps2: float = 1.0
    min_ref_speed_mps: float = 0.05
    slow_distance_m: float = 1.0
    stop_distance_m: float = 0.35
    clearance_hysteresis_m: float = 0.05
    obstacle_detector_stop: bool = True
    fov_margin_deg: float = 10.0
    direction_deadband_mps: float = 0.02
    drives_timeout_s: float = 0.05
    position_timeout_s: float = 1.0
    imu_timeout_s: float = 0.1
    ranges_timeout_s: float = 0.3
    obstacle_timeout_s: float = 0.3
    touch_timeout_s: float = 0.1
    pose_jump_m: float = 0.3
    max_position_std_m: float = 0.2
    overrun_streak_limit: int = 20
    saturation_time_s: float = 1.0
    tracking_error_limit_m: float = 1.5
    holding_speed_mps: float = 0.02
    holding_yaw_rate_radps: float = 0.05
    stop_monitor_margin_s: float = 1.0
    stop_monitor_speed_mps: float = 0.05
    stop_monitor_yaw_rate_radps: float = 0.15
    require_start_after_reset: bool = True

    def __post_init__(self) -> None:
        for f in fields(self):
            name = f.name
            value = getattr(self, name)
            if name in _BOOL_FIELDS:
                if not isinstance(value, bool):
                    raise ValueError(f"{name} must be a bool, got {value!r}")
                continue
            if name in _INT_FIELDS:
                if not (isinstance(value, int) and not isinstance(value, bool) and value >= 1):
                    raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
                continue
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"{name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value!r}")
            if name in _ZERO_OK:
                if value < 0.0:
                    raise ValueError(f"{name} must be >= 0, got {value!r}")
            elif value <= 0.0:
                raise ValueError(f"{name} must be > 0, got {value!r}")
        if self.stop_distance_m >= self.slow_distance_m:
            raise ValueError(
                f"stop_distance_m must be < slow_distance_m = {self.slow_distance_m!r}, "
                f"got {self.stop_distance_m!r}"
            )
        if self.fov_margin_deg >= 90.0:
            raise ValueError(f"fov_margin_deg must be < 90, got {self.fov_margin_deg!r}")

    def stopping_distance_m(self, v_mps: float, reaction_time_s: float) -> float:
        """Distance covered from a STOP decision at speed v until standstill: v t_r + v^2 / (2 decel)."""
        v = abs(v_mps)
        return v * reaction_time_s + v * v / (2.0 * self.decel_mps2)

    def max_approach_speed_mps(self, reaction_time_s: float) -> float:
        """The highest speed at which an obstacle first seen at ``slow_distance_m`` still leaves
        ``stop_distance_m``: v t_r + v^2 / (2 decel) = slow_distance_m - stop_distance_m, solved for v."""
        a, tr = self.decel_mps2, reaction_time_s
        span = self.slow_distance_m - self.stop_distance_m
        return -a * tr + math.sqrt((a * tr) ** 2 + 2.0 * a * span)
