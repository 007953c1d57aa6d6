"""The one place real drivers get their I/O: CAN buses (python-can) and serial ports (pyserial).

Every real driver opens its bus or port through the ``TransportFactory`` it was given (its
``transports`` argument; ``wmr.drivers.registry.create`` passes the robot's) and nothing else, so a
robot's device I/O can be swapped at one point, per robot, with nothing process-wide. The default
opens the real thing (``can.Bus``, ``serial.Serial``). ``wmr run --record`` gives factories whose
buses and ports record every frame and byte they pass (runtime/record/record_transport.py);
``wmr replay`` one whose buses and ports serve a recording back (runtime/record/replay_transport.py).

The factory is also the drivers' own clock: ``monotonic()`` and ``sleep()`` time their blocking
phases (the CiA 402 start-up, SDO and state-machine waits, the StarGazer's acknowledgements, the
WitMotion configuration gap), so that a recording can keep the values the deadlines were measured
against and a replay can give them back (docs/replay.md, "Deadlines the drivers time themselves").
The default is the real clock (``time.monotonic()``, ``time.sleep()``); the loop's clock is another
thing (the Ports), which the drivers never read.

``owner`` names the driver that opens the transport (``cia402``, ``stargazer``, ...): a recording
keys its streams by it, because channel and port names differ from run to run (an emulated robot's
virtual bus and pseudo-terminals) while the drivers that open them, and the order they do it in,
do not. The default factory ignores it.

Exceptions are the libraries' own (``can.CanError``, ``serial.SerialException``, ``OSError``,
``ValueError``): the drivers turn them into DriverErrors as before.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    import can


class SerialLike(Protocol):
    """What the drivers use of ``serial.Serial`` (non-blocking reads: ``timeout=0``)."""

    @property
    def in_waiting(self) -> int: ...

    def read(self, size: int = 1) -> bytes: ...

    def write(self, data: bytes) -> int | None: ...

    def flush(self) -> None: ...

    def reset_input_buffer(self) -> None: ...

    def close(self) -> None: ...


class TransportFactory:
    """Opens the real devices. Subclasses wrap or replace what is opened."""

    def open_can_bus(self, interface: str, channel: str, *, owner: str = "", **kwargs: Any) -> can.BusABC:
        import can  # python-can only where a bus is opened

        bus: can.BusABC = can.Bus(interface=interface, channel=channel, **kwargs)
        return bus

    def open_serial(self, port: str, baudrate: int, *, owner: str = "", **kwargs: Any) -> SerialLike:
        import serial  # pyserial only where a serial device is opened

        ser: SerialLike = serial.Serial(port=port, baudrate=baudrate, **kwargs)
        return ser

    def monotonic(self) -> float:
        """The drivers' clock for the deadlines of their blocking phases (s, any epoch)."""
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        """A blocking phase's pause (a wait step, a pause between writes to a device)."""
        time.sleep(seconds)


#: The real devices: what a driver given no factory opens through. A constant (it holds no state and
#: nothing replaces it); a recording or a replay gives its drivers their own factory instead.
REAL_DEVICES = TransportFactory()
