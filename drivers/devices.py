"""Build one robot's devices from its drivers section: the registry's backends, the transports, the sim.

The one place a robot's ``DriverSet`` is made (the loop receives it through its ports). A fake or
emulated backend gets the simulated robot (``wmr.drivers.sim.host.SimHost``) it is given; the plant
world is never made by the loop.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

from wmr.drivers import registry
from wmr.drivers.errors import DriverConfigError
from wmr.drivers.interfaces import (
    Driver,
    DriverSet,
    SimulatedPlant,
)

if TYPE_CHECKING:
    from wmr.drivers.sim.host import SimHost
    from wmr.drivers.transport import TransportFactory


class DeviceSpec(Protocol):
    """One entry of a drivers section (``wmr.runtime.config.runtime_config.DriverConfig`` is one)."""

    @property
    def backend(self) -> str: ...

    @property
    def settings(self) -> Any: ...

    @property
    def seed(self) -> int: ...


@dataclass(slots=True)
class Devices:
    """What ``build_devices`` made: the drivers, and the simulated robot behind them if any."""

    drivers: DriverSet
    plant: SimulatedPlant | None = None
    _host: SimHost | None = field(default=None, repr=False)

    def stop(self) -> None:
        """Stop what runs beside the drivers (device emulators); the drivers close themselves."""
        if self._host is not None:
            self._host.stop()


def build_devices(
    specs: Mapping[str, DeviceSpec],
    *,
    transports: TransportFactory | None = None,
    sim: SimHost | None = None,
) -> Devices:
    """The drivers of ``specs`` (kind -> spec), real ones opening their I/O through ``transports``."""
    if "drives" not in specs:
        raise DriverConfigError("a robot needs its wheel drives: the drivers have no 'drives'")
    made: dict[str, Driver] = {}
    try:
        for kind, spec in specs.items():
            made[kind] = registry.create(
                kind, spec.backend, spec.settings, seed=spec.seed, transports=transports, sim=sim
            )
    except BaseException:
        if sim is not None:
            sim.stop()
        raise
    return Devices(DriverSet.of_kinds(made), sim, sim)
