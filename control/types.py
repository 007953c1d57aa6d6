"""Small value types shared by the control layer (immutable, cheap to build on the hot path)."""

from __future__ import annotations

import math
from typing import NamedTuple, Protocol


class Reference(NamedTuple):
    """A trajectory sample at time t for the tracked point (the axle midpoint P).

    x_m, y_m: position; phi_rad: heading; v_mps, w_radps: reference forward and yaw rates;
    v_dot, w_dot: their time derivatives (needed by (14) when the reference velocity varies);
    speed_scale: below 1 while the safety supervisor slows or stops the path (1: the trajectory's own).
    """

    x_m: float
    y_m: float
    phi_rad: float
    v_mps: float
    w_radps: float
    v_dot: float
    w_dot: float
    speed_scale: float = 1.0


class SlipSample(NamedTuple):
    """Skid and slip at time t, the paper's p0 = (u, theta_r, theta_l) and its time derivative.

    u_mps: lateral skid velocity; theta_r/theta_l_radps: wheel slip rates (the wheel spins this much
    faster than rolling without slip would need); *_dot: time derivatives.
    """

    u_mps: float
    theta_r_radps: float
    theta_l_radps: float
    u_dot: float
    theta_r_dot: float
    theta_l_dot: float


NO_SLIP = SlipSample(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


class Trajectory(Protocol):
    """A reference trajectory: a pure function of time."""

    @property
    def name(self) -> str: ...

    def sample(self, t_s: float) -> Reference: ...


class SlipProfile(Protocol):
    """A skid/slip profile: a pure function of time (bounded, with bounded derivative)."""

    @property
    def name(self) -> str: ...

    def sample(self, t_s: float) -> SlipSample: ...


class Measurement(NamedTuple):
    """What the controller sees each tick: pose of the tracked point P and zeta = (v, w) from the encoders.

    The body's motion, for controllers that use it (the paper's controllers ignore it): ``v_slip_mps``
    the estimated delta_v (encoder v minus the true forward velocity of P), ``u_skid_mps`` the
    estimated lateral skid velocity of P, ``yaw_rate_radps`` the measured true yaw rate (the gyro,
    bias removed; nan when no fresh sample).
    """

    x_m: float
    y_m: float
    phi_rad: float
    v_mps: float
    w_radps: float
    v_slip_mps: float = 0.0
    u_skid_mps: float = 0.0
    yaw_rate_radps: float = math.nan


class WheelTorques(NamedTuple):
    """Wheel torque command (right, left) in N m; ``valid`` is False when the controller refused its input."""

    right_nm: float
    left_nm: float
    valid: bool = True


ZERO_TORQUE_INVALID = WheelTorques(0.0, 0.0, False)


def step_inputs_finite(m: Measurement, ref: Reference, dt_s: float) -> bool:
    """A controller step's inputs are usable: dt > 0 and every number finite (a sum is finite only if
    all its terms are, and costs one call instead of twelve)."""
    return (
        dt_s > 0.0
        and math.isfinite(dt_s)
        and math.isfinite(m.x_m + m.y_m + m.phi_rad + m.v_mps + m.w_radps)
        and math.isfinite(ref.x_m + ref.y_m + ref.phi_rad + ref.v_mps + ref.w_radps + ref.v_dot + ref.w_dot)
    )
