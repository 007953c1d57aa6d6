"""The thread every emulator runs in (a real device is another processor), and its start/stop."""

from __future__ import annotations

import threading
from typing import Self


class EmulatorThread:
    """start() runs ``_run`` in a daemon thread until ``_stop`` is set; stop() sets it, joins the
    thread and calls ``_after_stop()`` (the pty, the bus); a context manager. A subclass names the
    thread (``thread_name``) and may prepare in ``_before_start()`` (under no lock of this class)."""

    thread_name = "emulator"

    def __init__(self) -> None:
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> Self:
        if self._thread is None:
            self._before_start()
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name=self.thread_name, daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        thread, self._thread = self._thread, None
        self._signal_stop()
        if thread is not None:
            thread.join(timeout=2.0)
        self._after_stop()

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _before_start(self) -> None:
        return None

    def _signal_stop(self) -> None:
        self._stop.set()

    def _after_stop(self) -> None:
        return None

    def _run(self) -> None:
        raise NotImplementedError
