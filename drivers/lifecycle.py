"""What every driver's lifecycle shares (the ``Driver`` protocol of drivers/interfaces.py).

``DriverLifecycle``: ``active``, activate() refused before open(), deactivate(); a subclass says what
``opened`` means (a port, a bus, a subscription held). ``DeviceDriver`` adds what the real devices'
drivers are made with: their name, settings, the TransportFactory their port or bus comes from, and
their DriverHealth.
"""

from __future__ import annotations

from typing import Generic, TypeVar

from wmr.drivers.errors import DriverError
from wmr.drivers.interfaces import DriverHealth
from wmr.drivers.transport import REAL_DEVICES, TransportFactory

S = TypeVar("S")


class DriverLifecycle:
    """``active``, activate() (refused before open()) and deactivate(); ``opened`` by the subclass."""

    name: str
    _active: bool = False

    @property
    def opened(self) -> bool:
        raise NotImplementedError

    @property
    def active(self) -> bool:
        return self._active

    def activate(self) -> None:
        if not self.opened:
            raise DriverError(f"{self.name}: activate() before open()")
        self._active = True

    def deactivate(self) -> None:
        self._active = False


class DeviceDriver(DriverLifecycle, Generic[S]):
    """A real device's driver: its name, settings, transports (given by the caller: recording,
    replay; else the real devices; also the clock its blocking phases time themselves by,
    ``_transports.monotonic()`` and ``.sleep()``) and health."""

    def __init__(self, name: str, settings: S, transports: TransportFactory | None) -> None:
        self.name = name
        self.settings = settings
        self._transports = transports if transports is not None else REAL_DEVICES
        self.health = DriverHealth()
        self._active = False
