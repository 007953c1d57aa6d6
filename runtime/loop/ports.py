"""What a Runtime is given rather than reaching for: its devices, clock, sleep, commands and observers.

Every tool builds the ports it needs and hands them in (``Runtime(cfg, ports)``): ``wmr run`` the real
ones (``wmr.runtime.ports.robot_ports``), recording wraps the transports and the clock, replay serves a
recording through its own transports, clock and command box, scenarios run on a virtual clock with
scripted hooks. Nothing is patched into a built Runtime.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, TextIO

from wmr.runtime.log import Log
from wmr.runtime.loop.clock import monotonic_ns, sleep_until_ns
from wmr.runtime.loop.commands import CommandBox

if TYPE_CHECKING:
    from wmr.drivers.devices import Devices
    from wmr.runtime.loop.sdnotify import SdNotifier

#: Start of every tick, before the commands are taken: (the Runtime, now_s). Fault injection, scripted
#: events, recording. (Any: the Runtime's module imports this one.)
TickHook = Callable[[Any, float], None]
#: End of every tick (publish stage): (tick, now_s, tau_r, tau_l, safety state). Recording, replay.
TickObserver = Callable[[int, float, float, float, str], None]


@dataclass(slots=True)
class Ports:
    """A Runtime's connections to the world outside the tick pipeline."""

    #: Builds the robot's devices at start-up (after telemetry opened, before the first tick).
    devices: Callable[[], Devices]
    #: Monotonic nanoseconds; the loop's only time source.
    clock: Callable[[], int] = monotonic_ns
    #: Sleep until a clock() deadline (absolute ns).
    sleep_until: Callable[[int], None] = sleep_until_ns
    #: Operators' commands (telemetry puts them; the safety stage takes them at the start of a tick).
    commands: CommandBox = field(default_factory=CommandBox)
    tick_hooks: list[TickHook] = field(default_factory=list)
    tick_observers: list[TickObserver] = field(default_factory=list)
    #: systemd's notify socket (None: from $NOTIFY_SOCKET).
    notifier: SdNotifier | None = None
    #: Where the one-line status goes (None: nowhere).
    status_stream: TextIO | None = None
    #: The overrun streak the safety stage judges tick k on (None: the loop's own). A replay gives the
    #: recorded one: a replay has no overruns of its own.
    overrun_streak: Callable[[int], int] | None = None
    #: The runtime's structured log lines (stderr by default).
    log: Log = field(default_factory=Log)
