"""The simulated robot behind the fake and emulated backends: one plant world and its device emulators.

A ``SimHost`` is made by whoever builds a robot's devices (``wmr.drivers.devices.build_devices``), never by
the loop. Fake backends read and drive its ``world`` directly; emulated backends start an emulator here
(a thread speaking the device's wire protocol, on a private python-can virtual bus, or SocketCAN where
``sim.can_interface`` says so, or a pseudo-terminal)
and hand back the real driver connected to it. The loop sees the host only as a
``wmr.drivers.interfaces.SimulatedPlant``: advance it between ticks when no emulator does, and tell the
true position for the estimator's error.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from typing import Any

from wmr.drivers.sim.world import SimWorld


class SimHost:
    """One simulated robot: its world, the emulators started for it, and their private channel."""

    def __init__(self, world: SimWorld, *, can_interface: str = "virtual", can_channel: str = "") -> None:
        self.world = world
        #: the emulated CAN devices' bus: by default a private in-process virtual bus; a SocketCAN
        #: channel (vcan0) puts them and their drivers on the kernel's CAN stack
        self.can_interface = can_interface
        self.channel = can_channel or f"wmr-sim-{os.getpid()}-{id(self):x}"
        self.emulators: dict[str, Any] = {}
        self._lock = threading.Lock()

    # ------------------------------------------------------------------ emulators

    def emulator(self, name: str, start: Callable[[SimWorld, str], Any]) -> Any:
        """The emulator ``name``, started on first use (``start(world, channel)``) and shared after."""
        with self._lock:
            emu = self.emulators.get(name)
            if emu is None:
                emu = start(self.world, self.channel)
                self.emulators[name] = emu
            return emu

    def stop(self) -> None:
        """Stop every emulator (idempotent)."""
        with self._lock:
            emulators = list(self.emulators.values())
            self.emulators.clear()
        for emu in emulators:
            emu.stop()

    # ------------------------------------------------------------------ SimulatedPlant

    @property
    def fed_by_loop(self) -> bool:
        """True when the loop must advance the world: emulators advance it themselves, on their clock."""
        return not self.emulators

    def advance(self, t_s: float) -> None:
        self.world.advance(t_s)

    def true_position(self) -> tuple[float, float]:
        s = self.world.state()
        return s.x_p_m, s.y_p_m
