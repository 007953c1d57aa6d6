"""The body's velocity at P, fast: the accelerometer integrated, held to the estimated position.

The pose estimator (control/estimator.py) knows the slip delta_v and the skid u only as fast as the
10 Hz position fixes let its random-walk slip states follow them: a slip that changes within a second
is mostly missed (measured: 4-5 cm/s RMS error under a 0.2 Hz slip). The IMU's accelerometer measures
the specific force at P in the body frame (a level floor):

    a_x = v_x_dot - w v_y,    a_y = v_y_dot + w v_x        (v_x forward, v_y = u lateral, w yaw rate)

This observer integrates it into the body velocity and P's position, and holds the position to the
estimator's (which the fixes keep right) with a second-order complementary filter, double pole at
-``bandwidth_radps``:

    p_hat_dot = R(yaw) v_hat + 2 w0 (p_est - p_hat)
    v_hat_dot = a + w x v_hat + w0^2 R(yaw)^T (p_est - p_hat)

Above w0 the velocity is the accelerometer's, below it the position's derivative. A constant
accelerometer bias b offsets the position by b / w0^2 and the velocity by 2 b / w0 (1 cm/s at
0.01 m/s^2, w0 = 2 rad/s; the skid deadband of slip-asmc is above it). Outputting the position's rate
instead would remove that offset but pass the position's noise (measured: 2-3x the error). Without an accelerometer sample (nan) the acceleration
is taken as 0: the observer then differentiates the estimated position. Outputs: ``v_slip`` = encoder
v - v_x_hat and ``u_skid`` = v_y_hat, what ``Measurement`` carries. Measured in docs/model.md
("slip-asmc"): 1.2 cm/s (delta_v) and 1.6 cm/s (u) RMS under a 0.2 Hz slip. Plain floats.
"""

from __future__ import annotations

import math


class BodyMotionObserver:
    """Complementary filter of P's body velocity (module docstring)."""

    def __init__(self, bandwidth_radps: float = 2.0) -> None:
        if not (math.isfinite(bandwidth_radps) and bandwidth_radps > 0.0):
            raise ValueError(f"bandwidth_radps must be finite and > 0, got {bandwidth_radps!r}")
        self.bandwidth_radps = bandwidth_radps
        self._kp = 2.0 * bandwidth_radps
        self._kv = bandwidth_radps * bandwidth_radps
        self.reset()

    def reset(self) -> None:
        """Start again from the next update's estimate (position, slip and skid)."""
        self.initialised = False
        self.p_x = self.p_y = 0.0
        self.v_x = self.v_y = 0.0
        self.v_slip = 0.0
        self.u_skid = 0.0

    def update(
        self,
        dt_s: float,
        v_encoder_mps: float,
        est_x_m: float,
        est_y_m: float,
        est_yaw_rad: float,
        est_v_slip: float,
        est_u_skid: float,
        yaw_rate_radps: float,
        accel_x: float,
        accel_y: float,
    ) -> None:
        """One step of dt with the accelerations and yaw rate held over it (nan: not measured)."""
        if not self.initialised:
            self.p_x, self.p_y = est_x_m, est_y_m
            self.v_x, self.v_y = v_encoder_mps - est_v_slip, est_u_skid
            self.initialised = True
        else:
            if not (accel_x - accel_x == 0.0 and accel_y - accel_y == 0.0):
                accel_x = accel_y = 0.0
            w = yaw_rate_radps if yaw_rate_radps - yaw_rate_radps == 0.0 else 0.0
            c, s = math.cos(est_yaw_rad), math.sin(est_yaw_rad)
            ex, ey = est_x_m - self.p_x, est_y_m - self.p_y
            vx, vy = self.v_x, self.v_y
            kp, kv = self._kp, self._kv
            px = self.p_x + dt_s * (c * vx - s * vy + kp * ex)
            py = self.p_y + dt_s * (s * vx + c * vy + kp * ey)
            vx_new = vx + dt_s * (accel_x + w * vy + kv * (c * ex + s * ey))
            vy_new = vy + dt_s * (accel_y - w * vx + kv * (c * ey - s * ex))
            if px - px == 0.0 and py - py == 0.0 and vx_new - vx_new == 0.0 and vy_new - vy_new == 0.0:
                self.p_x, self.p_y, self.v_x, self.v_y = px, py, vx_new, vy_new
            else:  # a non-finite input: start again from the estimate
                self.initialised = False
        self.v_slip = v_encoder_mps - self.v_x
        self.u_skid = self.v_y
