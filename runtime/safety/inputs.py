"""What the safety supervisor reads and answers every tick: its states, the input snapshot, the output.

``SafetyInputs`` is one mutable, slotted object the runtime fills every tick (plain floats, nothing
copied); the ``set_*`` helpers take the driver types. ``SafetyOutput`` and ``Transition`` are
NamedTuples (cheap to build, immutable).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING, NamedTuple

if TYPE_CHECKING:
    from wmr.drivers.interfaces import ObstacleState, RangeReading, TouchState, WheelState

__all__ = ["SafetyInputs", "SafetyOutput", "SafetyState", "Transition"]

_INF = math.inf


class SafetyState(Enum):
    RUN = "RUN"
    SLOW = "SLOW"
    STOP = "STOP"
    ESTOP = "ESTOP"
    FAULT = "FAULT"


class Transition(NamedTuple):
    t_s: float
    from_state: SafetyState
    to_state: SafetyState
    reasons: tuple[str, ...]


class SafetyOutput(NamedTuple):
    """What the supervisor decided this tick.

    speed_scale: the *target* fraction of the reference speed (RUN 1, SLOW in (0, 1), else 0); feed it
    to a :class:`~wmr.runtime.safety.SpeedScaler`, which ramps towards it within the deceleration limits.
    clearance_m: the clearance in the direction of motion (inf: nothing seen); direction: +1 forward,
    -1 backward, 0 not translating.
    """

    state: SafetyState
    reasons: tuple[str, ...]
    speed_scale: float
    torque_enabled: bool
    drives_enabled: bool
    holding: bool
    awaiting_start: bool
    awaiting_reset: bool
    clearance_m: float
    direction: int


@dataclass(slots=True, kw_only=True, eq=False)
class SafetyInputs:
    """The snapshot the runtime fills every tick (mutate one instance; nothing is copied).

    Stream times (``*_t_s``) are the last sample times on the runtime's clock: ``-inf`` when the
    device is configured but never reported, ``None`` when it is not configured (not checked).
    ``v_ref_mps`` is the trajectory's own (unscaled) forward speed at the current path time: its
    sign gives the direction of travel while the robot is nearly stopped. ``ranges``: one entry per
    range sensor in sensor order, metres (inf: nothing in range, None: never reported).
    Estimator fields come from ``EstimatorHealth`` and ``PoseEstimator.last_correction_m``.
    """

    now_s: float = 0.0
    v_mps: float = 0.0
    w_radps: float = 0.0
    psi_r_dot: float = 0.0
    psi_l_dot: float = 0.0
    tau_r_nm: float = 0.0
    tau_l_nm: float = 0.0
    cmd_valid: bool = True
    v_ref_mps: float = 0.0
    tracking_error_m: float = 0.0
    drives_t_s: float | None = -_INF
    position_t_s: float | None = None
    imu_t_s: float | None = None
    ranges_t_s: float | None = None
    obstacle_t_s: float | None = None
    touch_t_s: float | None = None
    ranges: tuple[float | None, ...] = ()
    obstacle_detected: bool = False
    obstacle_distance_m: float = math.nan
    touch_pressed: bool = False
    drive_fault: str = ""
    fix_age_s: float = 0.0
    position_std_m: float = 0.0
    last_correction_m: float = 0.0
    overrun_streak: int = 0

    # Helpers from the driver types (the runtime may also set the fields directly).

    def set_wheels(self, w: WheelState) -> None:
        self.drives_t_s = w.t_s
        self.psi_r_dot = w.psi_r_dot
        self.psi_l_dot = w.psi_l_dot

    def set_ranges(self, readings: tuple[RangeReading | None, ...]) -> None:
        """Ranges in sensor order; the stream time is the *oldest* sensor's, so one silent sensor of
        the ring makes the stream stale (and one that never reported makes it -inf)."""
        self.ranges = tuple(None if r is None else r.range_m for r in readings)
        oldest = _INF
        for r in readings:
            t = -_INF if r is None else r.t_s
            if t < oldest:
                oldest = t
        self.ranges_t_s = oldest if readings else -_INF

    def set_obstacle(self, s: ObstacleState | None) -> None:
        if s is None:
            self.obstacle_t_s = -_INF
            self.obstacle_detected = False
            return
        self.obstacle_t_s = s.t_s
        self.obstacle_detected = s.detected
        self.obstacle_distance_m = s.distance_m

    def set_touch(self, s: TouchState | None) -> None:
        if s is None:
            self.touch_t_s = -_INF
            self.touch_pressed = False
            return
        self.touch_t_s = s.t_s
        self.touch_pressed = s.pressed
