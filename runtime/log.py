"""Structured log lines on stderr (journald keeps them): ``level=warn event=overrun count=3 ...``.

Warnings from the hot path go through a Throttle so a persistent problem logs once per interval,
with the number of occurrences since the last line.
"""

from __future__ import annotations

import contextlib
import sys
from typing import TextIO


def _fmt(value: object) -> str:
    text = f"{value:.6g}" if isinstance(value, float) else str(value)
    if text == "" or any(c in text for c in ' ="'):
        text = '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return text


def log(level: str, event: str, stream: TextIO | None = None, **fields: object) -> None:
    out = stream if stream is not None else sys.stderr
    parts = [f"level={level}", f"event={event}"] + [f"{k}={_fmt(v)}" for k, v in fields.items()]
    with contextlib.suppress(OSError, ValueError):  # a closed stderr must not take the runtime down
        print(" ".join(parts), file=out, flush=True)


class Log:
    """Where one runtime's lines go: its port (``Ports.log``), so a replay or a test can keep them apart
    from the process's stderr without redirecting it. ``stream`` None: stderr, looked up at each line."""

    __slots__ = ("stream",)

    def __init__(self, stream: TextIO | None = None) -> None:
        self.stream = stream

    def __call__(self, level: str, event: str, **fields: object) -> None:
        log(level, event, self.stream, **fields)


class Throttle:
    """At most one report per ``interval_s``; counts what it suppressed."""

    __slots__ = ("interval_s", "last_s", "suppressed")

    def __init__(self, interval_s: float) -> None:
        self.interval_s = interval_s
        self.last_s = -1e18
        self.suppressed = 0

    def ready(self, now_s: float) -> int:
        """Returns 0 when the caller must stay silent, else the number of occurrences to report (>= 1)."""
        if now_s - self.last_s < self.interval_s:
            self.suppressed += 1
            return 0
        n = self.suppressed + 1
        self.suppressed = 0
        self.last_s = now_s
        return n
