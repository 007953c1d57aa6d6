"""Operator commands crossing from the non-real-time side (zenoh, signals, scripts) into the loop.

The loop takes whatever arrived at the start of a tick; commands apply between ticks. The box is
bounded: a flood of commands cannot grow memory or stall the loop (the excess is refused, counted,
and the sender is told). An e-stop is never dropped: it is a flag, not a queue entry.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field

COMMANDS = ("start", "stop", "estop", "reset", "trajectory", "gains", "path", "velocity")


@dataclass(frozen=True, slots=True)
class Command:
    name: str
    args: tuple[tuple[str, str], ...] = ()
    source: str = ""
    token: int = 0  # lets the sender find the loop's answer
    #: Work done for the loop off the tick (a planned path); the args alone say the same (a replay).
    payload: object = None


@dataclass(slots=True)
class CommandResult:
    token: int
    accepted: bool
    reason: str


@dataclass
class CommandBox:
    capacity: int = 16
    refused: int = 0
    _lock: threading.Lock = field(default_factory=threading.Lock)
    _items: list[Command] = field(default_factory=list)
    _estop: bool = False
    _results: dict[int, CommandResult] = field(default_factory=dict)
    _events: dict[int, threading.Event] = field(default_factory=dict)
    _next_token: int = 1
    #: Told what the loop took, when it took anything (a recording records it): a declared seam.
    on_take: Callable[[list[Command], bool], None] | None = None

    def put(
        self, name: str, args: tuple[tuple[str, str], ...] = (), source: str = "", payload: object = None
    ) -> int:
        """Queue a command; returns its token, or 0 if the box is full (then it was refused)."""
        with self._lock:
            token = self._next_token
            self._next_token += 1
            if name == "estop":
                self._estop = True
            elif len(self._items) >= self.capacity:
                self.refused += 1
                return 0
            self._items.append(Command(name, args, source, token, payload))
            self._events[token] = threading.Event()
            return token

    def take(self) -> tuple[list[Command], bool]:
        """All commands since the last take, and whether an e-stop was requested (loop side, cheap)."""
        items, estop = self._take()
        if (items or estop) and self.on_take is not None:
            self.on_take(items, estop)
        return items, estop

    def _take(self) -> tuple[list[Command], bool]:
        if not self._items and not self._estop:
            return [], False
        with self._lock:
            items, self._items = self._items, []
            estop, self._estop = self._estop, False
        return items, estop

    def answer(self, token: int, accepted: bool, reason: str) -> None:
        """Loop side: record the outcome of a command (the sender may be waiting for it)."""
        with self._lock:
            self._results[token] = CommandResult(token, accepted, reason)
            ev = self._events.pop(token, None)
        if ev is not None:
            ev.set()

    def wait(self, token: int, timeout_s: float) -> CommandResult | None:
        """Sender side: the loop's answer, or None if it did not come in time."""
        with self._lock:
            done = self._results.pop(token, None)
            ev = self._events.get(token)
        if done is not None or ev is None:
            return done
        if not ev.wait(timeout_s):
            return None
        with self._lock:
            return self._results.pop(token, None)
