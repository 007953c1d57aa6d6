"""Fake wheel drives fed from the plant: quantised encoder angles, wheel rates, torque actual.

Why a fake: the runtime's loop, safety and telemetry run unchanged against the simulated robot.
Each poll (the drives report every SYNC on the real bus) gives a new WheelState measured at now_s;
``write`` hands the commanded torque to the world, where it is held until the next write.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from drivers.fake.world import FakeDriver, SimWorld
from drivers.interfaces import WheelState
from drivers.settings import check_settings, setting

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True, slots=True)
class FakeDriveSettings:
    """Settings of the fake wheel drives."""

    counts_per_rev: int = setting(
        16384, unit="counts/rev", min=1, doc="encoder resolution (angle quantisation)"
    )
    rate_noise_radps: float = setting(0.0, unit="rad/s", min=0.0, doc="std of white noise on the wheel rates")
    torque_limit_nm: float = setting(0.0, unit="N m", min=0.0, doc="the drive's own torque clamp; 0 = none")

    def __post_init__(self) -> None:
        check_settings(self)


class FakeWheelDrives(FakeDriver):
    """Both wheel drives of the simulated robot (right, left)."""

    def __init__(self, settings: FakeDriveSettings, world: SimWorld, *, seed: int = 0) -> None:
        super().__init__("fake_drives", world, seed)
        self.settings = settings
        self._rad_per_count = _TWO_PI / settings.counts_per_rev
        self._cmd = (0.0, 0.0)
        self._applied = (0.0, 0.0)
        self._latest: WheelState | None = None
        self._fault = ""

    @property
    def enabled(self) -> bool:
        return self.active

    @property
    def fault(self) -> str:
        return self._fault

    def inject_fault(self, text: str) -> None:
        """A drive fault (an EMCY, a lost heartbeat): the drive removes torque until activate() resets it."""
        self._fault = text
        self.health.errors += 1
        self.health.last_error = text

    def activate(self) -> None:
        """Enable operation; like a CiA 402 drive, this first resets a fault."""
        super().activate()
        self._fault = ""

    def latest(self) -> WheelState | None:
        return self._latest

    def command(self, tau_r_nm: float, tau_l_nm: float) -> None:
        """Set the torque for the next write; ignored unless active."""
        if not self.active:
            return
        lim = self.settings.torque_limit_nm
        if lim > 0.0:
            # NaN passes through on purpose: the world refuses it and counts it.
            tau_r_nm = tau_r_nm if math.isnan(tau_r_nm) else min(lim, max(-lim, tau_r_nm))
            tau_l_nm = tau_l_nm if math.isnan(tau_l_nm) else min(lim, max(-lim, tau_l_nm))
        self._cmd = (tau_r_nm, tau_l_nm)

    def write(self, now_s: float) -> None:
        """Hand the commanded torque (zero unless active) to the world from now_s on."""
        if not self.opened:
            return
        self.world.advance(now_s)  # the previous torque held up to now
        tau = self._cmd if self.active and not self._fault else (0.0, 0.0)
        self.world.apply_torque(*tau)
        self._applied = self.world.torque

    def _on_deactivate(self) -> None:
        self._cmd = (0.0, 0.0)
        if self.opened:
            self.world.apply_torque(0.0, 0.0)
            self._applied = (0.0, 0.0)

    def _poll(self, now_s: float) -> None:
        if self._latest is not None and now_s <= self._latest.t_s:
            return  # no new SYNC since the last sample
        s = self.world.state()
        q = self._rad_per_count
        noise = self.settings.rate_noise_radps
        gauss = self._rng.gauss
        rr = s.psi_r_dot + (gauss(0.0, noise) if noise > 0.0 else 0.0)
        rl = s.psi_l_dot + (gauss(0.0, noise) if noise > 0.0 else 0.0)
        self._latest = WheelState(
            now_s,
            math.floor(s.psi_r_rad / q) * q,
            math.floor(s.psi_l_rad / q) * q,
            rr,
            rl,
            self._applied[0],
            self._applied[1],
        )
        self._received(now_s)
