"""Fake wheel drives fed from the plant: quantised encoder angles, wheel rates, torque actual.

Why a fake: the runtime's loop, safety and telemetry run unchanged against the simulated robot.
Each poll (the drives report every SYNC on the real bus) gives a new WheelState measured at now_s;
``write`` hands the commanded torque to the world, where it is held until the next write.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from wmr.drivers.errors import DriverFault
from wmr.drivers.interfaces import WheelState
from wmr.drivers.settings import check_settings, setting
from wmr.drivers.sim.world import FakeDriver, SimWorld

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True, slots=True)
class FakeDriveSettings:
    """Settings of the fake wheel drives."""

    counts_per_rev: int = setting(
        16384, unit="counts/rev", min=1, doc="encoder resolution (angle quantisation)"
    )
    rate_noise_radps: float = setting(0.0, unit="rad/s", min=0.0, doc="std of white noise on the wheel rates")
    torque_limit_nm: float = setting(0.0, unit="N m", min=0.0, doc="the drive's own torque clamp; 0 = none")
    quick_stop_decel_radps2: float = setting(
        40.0, unit="rad/s^2", gt=0.0, doc="wheel deceleration of the drives' own quick stop ramp (0x6085)"
    )
    quick_stop_torque_nm: float = setting(
        20.0, unit="N m", gt=0.0, doc="the drive's torque limit while it runs its quick stop (0x6072)"
    )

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
        self._fault_persists = False  # a fault a fault reset cannot clear (a broken power stage)
        self._quick_stopped = False

    @property
    def enabled(self) -> bool:
        return self.active

    @property
    def fault(self) -> str:
        return self._fault

    def inject_fault(self, text: str, *, wheel: int = 0, persistent: bool = False) -> None:
        """A fault of one drive (an EMCY): that drive runs its fault reaction, its own quick stop ramp
        (0x605E = 2), and ignores torque commands until a fault reset; ``persistent``: the reset is
        refused. The other drive is stopped by the master (the supervisor's FAULT: quick_stop)."""
        self._fault = text
        self._fault_persists = persistent
        self.health.errors += 1
        self.health.last_error = text
        self._brake(wheel)

    def quick_stop(self) -> None:
        """Both drives decelerate on their own ramp (CiA 402 quick stop, option code 2) and remove
        torque at standstill; the world runs the ramp, so it does not depend on the host loop."""
        self._active = False
        self._cmd = (0.0, 0.0)
        self._quick_stopped = True
        if self.opened:
            self._brake(0)
            self._brake(1)

    def reset_fault(self, now_s: float) -> str:
        """A fault reset (controlword bit 7 edge): "" once the drives are out of fault, else why not."""
        if not self._fault:
            return ""
        if self._fault_persists:
            return f"{self._fault} persists after a fault reset"
        if now_s < self.silent_until_s:
            return "the drives are still silent"
        self._fault = ""
        return ""

    def activate(self) -> None:
        """Enable operation, from a quick stop too; a fault that persists refuses it."""
        if self._fault and self._fault_persists:
            raise DriverFault(f"{self.name}: cannot enable: {self._fault}")
        super().activate()
        self._fault = ""
        self._quick_stopped = False
        self.world.release(0)
        self.world.release(1)

    def _brake(self, wheel: int) -> None:
        s = self.settings
        self.world.quick_stop(wheel, s.quick_stop_decel_radps2, s.quick_stop_torque_nm)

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
