"""Structured log lines on stderr (journald keeps them): ``level=warn event=overrun count=3 ...``.

One writer owns the terminal. Lines come from several threads (the loop, zenoh's callbacks, the
telemetry event worker, the command thread) and ``wmr run`` keeps a live status line on the same
terminal, so every record is written whole: one ``write`` call of the complete line ending in ``\\n``,
under one lock. When the status line is up on that stream, a record clears it first (``\\r`` and
erase-line, in the same write) and redraws it after the record: a log line always starts at column 0
and a status fragment never shares its line. ``show_status()`` draws the status line under the same lock,
``end_status()`` closes it with a newline. On a stream that is not a terminal there is no status line
at all (``wmr run`` gives the loop none): nothing but whole records.

Warnings from the hot path go through a Throttle so a persistent problem logs once per interval,
with the number of occurrences since the last line.
"""

from __future__ import annotations

import logging
import os
import sys
import threading
from typing import TextIO

_CLEAR = "\r\x1b[2K"  # back to column 0, erase the line
_lock = threading.RLock()  # every write to a log or status stream (re-entrant: a handler never deadlocks)


class _Status:
    """The status line that is up, and where (at most one per process: the loop's terminal)."""

    stream: TextIO | None = None
    text = ""


def _fmt(value: object) -> str:
    text = f"{value:.6g}" if isinstance(value, float) else str(value)
    if text == "" or any(c in text for c in ' ="\n\r\t'):
        text = '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'
        text = text.replace("\n", "\\n").replace("\r", "\\r").replace("\t", "\\t")
    return text


def format_record(level: str, event: str, **fields: object) -> str:
    """One record as its line, without the newline: ``level=... event=... key=value ...``."""
    parts = [f"level={level}", f"event={event}"] + [f"{k}={_fmt(v)}" for k, v in fields.items()]
    return " ".join(parts)


def write_line(line: str, stream: TextIO | None = None) -> None:
    """Write one whole line (``line`` has no newline): cleared and redrawn around the status line."""
    out = stream if stream is not None else sys.stderr
    with _lock:
        text = line + "\n"
        if _Status.stream is out and _Status.text:
            text = _CLEAR + text + _Status.text
        try:
            out.write(text)
            out.flush()
        except (OSError, ValueError):  # a closed stderr must not take the runtime down
            if _Status.stream is out:
                _Status.stream = None


def log(level: str, event: str, stream: TextIO | None = None, **fields: object) -> None:
    write_line(format_record(level, event, **fields), stream)


def _width(stream: TextIO) -> int:
    try:
        columns = os.get_terminal_size(stream.fileno()).columns
    except (OSError, ValueError, AttributeError):
        columns = 0  # not a terminal (a test's stream)
    return max(20, columns) if columns > 0 else 1 << 16  # 0: a terminal of unknown size, no wrap to avoid


def show_status(stream: TextIO, text: str) -> bool:
    """Draw (or redraw) the one status line on ``stream`` (a terminal); False once it cannot be written.

    Cut to the terminal's width: a wrapped line could not be cleared by the next record."""
    text = text[: _width(stream) - 1]
    with _lock:
        _Status.stream, _Status.text = stream, text
        try:
            stream.write(_CLEAR + text)
            stream.flush()
        except (OSError, ValueError):
            _Status.stream, _Status.text = None, ""
            return False
    return True


def end_status(stream: TextIO) -> None:
    """The status line stays as it is, the cursor moves to the next line; log lines then stand alone."""
    with _lock:
        if _Status.stream is not stream:
            return
        shown = bool(_Status.text)
        _Status.stream, _Status.text = None, ""
        if shown:
            try:
                stream.write("\n")
                stream.flush()
            except (OSError, ValueError):
                pass


class Log:
    """Where one runtime's lines go: its port (``Ports.log``), so a replay or a test can keep them apart
    from the process's stderr without redirecting it. ``stream`` None: stderr, looked up at each line."""

    __slots__ = ("stream",)

    def __init__(self, stream: TextIO | None = None) -> None:
        self.stream = stream

    def __call__(self, level: str, event: str, **fields: object) -> None:
        log(level, event, self.stream, **fields)


_LEVELS = {logging.DEBUG: "debug", logging.INFO: "info", logging.WARNING: "warn"}


class RecordHandler(logging.Handler):
    """Python ``logging`` records (a library's, a driver's) as our records, through the same writer."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            level = _LEVELS.get(record.levelno, "error" if record.levelno >= logging.ERROR else "debug")
            fields: dict[str, object] = {"logger": record.name, "message": record.getMessage()}
            if record.exc_info:
                fields["traceback"] = (
                    logging.Formatter().formatException(record.exc_info).replace("\n", " | ")
                )
            write_line(format_record(level, "python_log", **fields))
        except Exception:
            self.handleError(record)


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
