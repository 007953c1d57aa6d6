"""A fake IMU: the gyro measures the body's TRUE yaw rate, which the encoders do not see under slip.

Why: that difference is the IMU's whole value to the estimator (encoder w = yaw rate + slip term), so
the fake must keep it: gyro_z = PlantState.yaw_rate_radps + bias + noise, where the bias is a
constant plus an optional random walk. Yaw, when the device provides it, is the true heading plus a
linear drift and noise. Accelerations: the specific force at P in the body frame, from the finite
differences of P's true body velocity (forward v_x, lateral v_y = the skid u) between samples:
a_x = v_x_dot - yaw_rate v_y, a_y = v_y_dot + yaw_rate v_x (centripetal), z = +9.81; plus a
constant bias and white noise (a level floor: no gravity component in x, y).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from wmr.drivers.interfaces import ImuSample
from wmr.drivers.settings import check_settings, setting
from wmr.drivers.sim.world import Delayed, FakeDriver, Schedule, SimWorld

GRAVITY_MPS2 = 9.81


@dataclass(frozen=True, slots=True)
class FakeImuSettings:
    """Settings of the fake IMU."""

    rate_hz: float = setting(200.0, unit="Hz", gt=0.0, doc="sample rate")
    latency_s: float = setting(0.0, unit="s", min=0.0, max=1.0, doc="from measurement to arrival")
    gyro_noise_radps: float = setting(0.002, unit="rad/s", min=0.0, doc="std of gyro white noise")
    gyro_bias_radps: float = setting(0.01, unit="rad/s", doc="constant gyro bias (all axes)")
    gyro_bias_walk: float = setting(0.0, unit="rad/s/sqrt(s)", min=0.0, doc="gyro bias random walk density")
    accel_noise_mps2: float = setting(0.0, unit="m/s^2", min=0.0, doc="std of accelerometer white noise")
    accel_bias_mps2: float = setting(0.0, unit="m/s^2", doc="constant accelerometer bias (x and y)")
    provides_yaw: bool = setting(True, doc="whether the device reports a yaw angle (else nan)")
    yaw_noise_rad: float = setting(0.005, unit="rad", min=0.0, doc="std of the yaw noise")
    yaw_drift_radps: float = setting(0.0, unit="rad/s", doc="linear yaw drift since the first sample")

    def __post_init__(self) -> None:
        check_settings(self)


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


class FakeImu(FakeDriver):
    """Body rates, accelerations and yaw of the simulated robot."""

    def __init__(self, settings: FakeImuSettings, world: SimWorld, *, seed: int = 0) -> None:
        super().__init__("fake_imu", world, seed)
        self.settings = settings
        self._schedule = Schedule(settings.rate_hz)
        self._pending: Delayed[ImuSample] = Delayed(settings.latency_s)
        self._latest: ImuSample | None = None
        self._bias_walk = 0.0
        self._t_first: float | None = None
        self._prev: tuple[float, float, float] | None = None  # (t, forward, lateral) of the previous sample

    @property
    def bias_radps(self) -> float:
        """The gyro bias now (constant plus walk): for tests and estimator checks."""
        return self.settings.gyro_bias_radps + self._bias_walk

    def latest(self) -> ImuSample | None:
        return self._latest

    def _poll(self, now_s: float) -> None:
        if self._schedule.due(now_s):
            self._pending.push(now_s, self._measure(now_s))
        for sample in self._pending.arrived(now_s):
            self._latest = sample
            self._received(now_s)

    def _measure(self, now_s: float) -> ImuSample:
        cfg = self.settings
        rng = self._rng
        gauss = rng.gauss
        s = self.world.state()
        if self._t_first is None:
            self._t_first = now_s
        fwd, lat, rate = s.forward_mps, s.lateral_mps, s.yaw_rate_radps
        a_fwd = -rate * lat
        a_lat = rate * fwd
        if self._prev is not None:
            dt = now_s - self._prev[0]
            if dt > 0.0:
                a_fwd += (fwd - self._prev[1]) / dt
                a_lat += (lat - self._prev[2]) / dt
            if cfg.gyro_bias_walk > 0.0:
                self._bias_walk += cfg.gyro_bias_walk * math.sqrt(max(dt, 0.0)) * gauss(0.0, 1.0)
        self._prev = (now_s, fwd, lat)
        ab = cfg.accel_bias_mps2
        bias = self.bias_radps
        gn, an = cfg.gyro_noise_radps, cfg.accel_noise_mps2
        yaw = math.nan
        if cfg.provides_yaw:
            drift = cfg.yaw_drift_radps * (now_s - self._t_first)
            yaw = _wrap(s.phi_rad + drift + gauss(0.0, cfg.yaw_noise_rad))
        return ImuSample(
            now_s,
            bias + gauss(0.0, gn),
            bias + gauss(0.0, gn),
            s.yaw_rate_radps + bias + gauss(0.0, gn),
            a_fwd + ab + gauss(0.0, an),
            a_lat + ab + gauss(0.0, an),
            GRAVITY_MPS2 + gauss(0.0, an),
            0.0,
            0.0,
            yaw,
        )
