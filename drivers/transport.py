"""The one place real drivers get their I/O: CAN buses (python-can) and serial ports (pyserial).

Every real driver opens its bus or port through ``open_can_bus`` / ``open_serial`` and nothing else,
so the whole process's device I/O can be swapped at one point: the process-wide ``TransportFactory``.
The default opens the real thing (``can.Bus``, ``serial.Serial``). ``wmr run --record`` installs a
factory whose buses and ports record every frame and byte they pass (runtime/record/recorder.py);
``wmr replay`` installs one whose buses and ports serve a recording back (runtime/record/replay.py).

``owner`` names the driver that opens the transport (``cia402``, ``stargazer``, ...): a recording
keys its streams by it, because channel and port names differ from run to run (an emulated robot's
virtual bus and pseudo-terminals) while the drivers that open them, and the order they do it in,
do not. The default factory ignores it.

Exceptions are the libraries' own (``can.CanError``, ``serial.SerialException``, ``OSError``,
``ValueError``): the drivers turn them into DriverErrors as before.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager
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


_DEFAULT = TransportFactory()
_lock = threading.Lock()
_factory: TransportFactory = _DEFAULT


def get_transport_factory() -> TransportFactory:
    return _factory


def set_transport_factory(factory: TransportFactory | None) -> TransportFactory:
    """Install ``factory`` for the whole process (None: the default); returns the previous one."""
    global _factory
    with _lock:
        previous, _factory = _factory, factory if factory is not None else _DEFAULT
    return previous


@contextmanager
def transport_factory(factory: TransportFactory) -> Iterator[TransportFactory]:
    """``with transport_factory(f): ...``: ``f`` while inside, the previous factory after."""
    previous = set_transport_factory(factory)
    try:
        yield factory
    finally:
        set_transport_factory(previous)


def open_can_bus(interface: str, channel: str, *, owner: str = "", **kwargs: Any) -> can.BusABC:
    """A python-can bus (``can.Bus(interface=..., channel=..., **kwargs)`` by default)."""
    return _factory.open_can_bus(interface, channel, owner=owner, **kwargs)


def open_serial(port: str, baudrate: int, *, owner: str = "", **kwargs: Any) -> SerialLike:
    """A serial port (``serial.Serial(port=..., baudrate=..., **kwargs)`` by default)."""
    return _factory.open_serial(port, baudrate, owner=owner, **kwargs)
