"""SIGTERM and SIGINT as a commanded stop of ``wmr run``, from start-up until the process exits.

The handler only sets flags (no output: a print from a handler that interrupted a print raises),
so any number of signals, at any moment, are one commanded stop: the first names the reason, the
rest are counted. It stays installed through the shutdown and the summary. When ``wmr run`` owns the
process (the ``wmr`` command, not a caller in the same interpreter) both signals are ignored from
the end of ``main_run`` on: the drives are already at zero torque and disabled, and the default
SIGINT handler would otherwise turn a late Ctrl-C into a KeyboardInterrupt or, once the interpreter
restores SIG_DFL at exit, into death by the signal (exit -2) after a clean shutdown.
A caller in the same interpreter (tests) gets its previous handlers back instead.
"""

from __future__ import annotations

import signal
from collections.abc import Callable
from types import FrameType
from typing import Any

SIGNALS = (signal.SIGTERM, signal.SIGINT)


class StopSignals:
    def __init__(self, *, owns_process: bool) -> None:
        self.owns_process = owns_process
        self.first = ""  # "SIGINT received" once a signal came
        self.count = 0
        self._stop: Callable[[str], None] | None = None
        self._previous: dict[int, Any] = {}

    def install(self) -> StopSignals:
        if not self._previous:
            self._previous = {s: signal.signal(s, self._on_signal) for s in SIGNALS}
        return self

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        self.count += 1
        if not self.first:
            self.first = f"{signal.Signals(signum).name} received"
        stop = self._stop
        if stop is not None:
            stop(self.first)  # Runtime.request_stop: idempotent, keeps the first reason

    def attach(self, request_stop: Callable[[str], None]) -> None:
        """Signals from now on stop through ``request_stop`` (one that came before: at once)."""
        self._stop = request_stop
        if self.first:
            request_stop(self.first)

    def uninstall(self) -> None:
        """End of ``wmr run``: the process ignores both signals until it exits; a caller gets its own back."""
        previous, self._previous = self._previous, {}
        for s, h in previous.items():
            signal.signal(
                s, signal.SIG_IGN if self.owns_process else (h if h is not None else signal.SIG_DFL)
            )
