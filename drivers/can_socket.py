"""Opening a CAN bus the way the real stack needs it: one function for every CAN driver.

The drivers (CiA 402 drives, sensor board) ask for the same things of a bus, whatever python-can
interface is behind it, and nothing here or in them branches on the interface's name:

- **No echo of our own frames** (``receive_own_messages=False``): on SocketCAN another socket of this
  host (candump, the emulators in a test) still sees what we send (the kernel's local loopback), but
  our socket does not read its own frames back.
- **Filters below Python, or none.** Filters for the frame ids the driver reads are asked for; where
  python-can applies them in software instead (``virtual``, some adapters), ``recv(timeout=0)`` returns
  None for a frame it filters out, as if the bus were empty, and one foreign frame would end a tick's
  drain. There the filters are dropped again and the driver ignores foreign ids itself.
  ``_is_filtered`` is how python-can's interfaces (socketcan, kvaser, vector) say theirs run below Python.
- **Error frames on or off** (``ignore_rx_error_frames``, SocketCAN's CAN_RAW_ERR_FILTER): the
  controller's error frames (bus-off, error passive, lost arbitration) arrive as frames with
  ``is_error_frame`` set, which the drivers count and a bus-off of which is a fault.
- **A receive buffer sized for a burst** (SO_RCVBUF): a socket's buffer holds a few hundred frames
  by default (the kernel's net.core.rmem_default; each frame costs an skb, not 16 bytes); frames past
  it are dropped by the kernel, silently for the reader. Where the bus has no socket the size is
  ignored. Asking past net.core.rmem_max needs CAP_NET_ADMIN (SO_RCVBUFFORCE); without it the kernel
  caps the size, and the effective size is what this returns, for the driver to report. The frames
  dropped meanwhile are counted by the socket, not by python-can: ``ReceiveDrops`` reads the count.
"""

from __future__ import annotations

import math
import socket
import struct
import sys
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import can
    from wmr.drivers.transport import TransportFactory

#: The settings of every CAN driver that these options come from (their docs, written once).
RECEIVE_BUFFER_DOC = (
    "SocketCAN socket receive buffer (SO_RCVBUF, as the kernel counts it); 0 = net.core.rmem_default. "
    "Past net.core.rmem_max only with CAP_NET_ADMIN"
)
ERROR_FRAMES_DOC = "receive the controller's error frames (counted; a bus-off is a fault)"

#: Python's socket module has no SO_RCVBUFFORCE; Linux's value (asm-generic/socket.h, x86 and ARM alike)
_SO_RCVBUFFORCE_LINUX = 33
#: SO_MEMINFO (asm-generic/socket.h) and its array (linux/sock_diag.h: SK_MEMINFO_VARS, SK_MEMINFO_DROPS)
_SO_MEMINFO = 55
_SK_MEMINFO_VARS = 9
_SK_MEMINFO_DROPS = 8

#: python-can's filter dictionaries
CanFilters = list[dict[str, int | bool]]


@dataclass(frozen=True, slots=True)
class CanBusOptions:
    """What a CAN driver asks of its bus (from its settings)."""

    filters: CanFilters | None = None
    error_frames: bool = True
    receive_buffer_bytes: int = 0  # 0 = the kernel's default


@dataclass(slots=True)
class OpenedBus:
    """A bus as opened, with what the stack made of the options."""

    bus: can.BusABC
    filtered_below_python: bool
    receive_buffer_bytes: int  # effective (the kernel's figure, doubled for its bookkeeping); 0 = no socket
    socket: socket.socket | None = None  # the OS socket under it (receive_drops), None on virtual or a replay


class ReceiveDrops:
    """Frames the kernel dropped because a socket's receive buffer was full: python-can is never told
    (it reads what is left), but the socket counts them (SO_MEMINFO's SK_MEMINFO_DROPS, Linux >= 4.x).
    ``poll(now_s)`` reads the count at most every ``every_s`` and returns the frames dropped since the
    last read (0 without a socket: on ``virtual`` and in a replay, where nothing is dropped)."""

    def __init__(self, sock: socket.socket | None, every_s: float = 0.1) -> None:
        self._sock = sock if sys.platform == "linux" else None
        self._every_s = every_s
        self._next_s = -math.inf
        self._seen = self._read()
        self.total = 0

    def _read(self) -> int:
        if self._sock is None:
            return 0
        try:
            info = self._sock.getsockopt(socket.SOL_SOCKET, _SO_MEMINFO, 4 * _SK_MEMINFO_VARS)
        except OSError:  # an old kernel: no count, as on virtual
            self._sock = None
            return 0
        return int(struct.unpack_from("I", info, 4 * _SK_MEMINFO_DROPS)[0])

    def poll(self, now_s: float) -> int:
        if self._sock is None or self._next_s - self._every_s <= now_s < self._next_s:
            return 0  # (a clock that went back reads at once)
        self._next_s = now_s + self._every_s
        count = self._read()
        new = (count - self._seen) & 0xFFFF_FFFF  # a u32 counter
        self._seen = count
        self.total += new
        return new


def open_can(
    transports: TransportFactory,
    interface: str,
    channel: str,
    options: CanBusOptions,
    *,
    owner: str,
    **kwargs: Any,
) -> OpenedBus:
    """Open ``interface``/``channel`` through ``transports`` with ``options`` (module docstring).

    ``kwargs`` go to python-can as they are (a bitrate). Raises what python-can and the OS raise."""
    bus = transports.open_can_bus(
        interface,
        channel,
        owner=owner,
        receive_own_messages=False,
        ignore_rx_error_frames=not options.error_frames,
        **({"can_filters": options.filters} if options.filters else {}),
        **kwargs,
    )
    try:
        below = bool(options.filters) and bool(getattr(bus, "_is_filtered", False))
        if options.filters and not below:
            bus.set_filters(None)
        sock = bus_socket(bus)
        rcvbuf = _set_receive_buffer(sock, options.receive_buffer_bytes) if sock is not None else 0
    except BaseException:
        bus.shutdown()
        raise
    return OpenedBus(bus, below, rcvbuf, sock)


def bus_socket(bus: Any) -> socket.socket | None:
    """The OS socket under ``bus`` (through recording wrappers: their ``inner``), or None."""
    for _ in range(4):  # a recording wraps once; never loop on a strange object
        sock = getattr(bus, "socket", None)
        if isinstance(sock, socket.socket):
            return sock
        bus = getattr(bus, "inner", None)
        if bus is None:
            return None
    return None


def _set_receive_buffer(sock: socket.socket, size: int) -> int:
    """``size`` asked of ``sock`` (0: left as it is); the size the kernel gave."""
    if size > 0:
        force = getattr(socket, "SO_RCVBUFFORCE", _SO_RCVBUFFORCE_LINUX if sys.platform == "linux" else None)
        try:
            if force is None:
                raise PermissionError  # no way past rmem_max here: the capped one below
            sock.setsockopt(socket.SOL_SOCKET, force, size)  # past rmem_max: needs CAP_NET_ADMIN
        except PermissionError:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, size)  # capped at net.core.rmem_max
    return int(sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF))
