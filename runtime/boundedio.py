"""Reading input files that may be anything: bounded in size and line length, text decoded line by line.

Every error is an ``InputFileError`` whose message is one short line naming the file and where in it
(``path:line (byte N)``), never the content beyond a short excerpt: a capture directory or a
recording handed to ``wmr replay`` may be binary garbage, a device such as /dev/urandom, or huge.
"""

from __future__ import annotations

import os
import reprlib
import stat
from collections.abc import Iterator
from pathlib import Path
from typing import Any

MiB = 1024 * 1024

_short = reprlib.Repr()
_short.maxstring = 60
_short.maxother = 60
_short.maxlist = _short.maxdict = _short.maxtuple = _short.maxset = 4
_short.maxlevel = 2


class InputFileError(Exception):
    """A file that cannot be read as what it should be; the message says which and where."""


def short(value: Any) -> str:
    """A repr of at most about 60 characters, whatever ``value`` is (never an unbounded echo)."""
    return _short.repr(value)


def _size_text(n: int) -> str:
    if n >= MiB:
        return f"{n / MiB:.0f} MiB"
    return f"{n / 1024:.0f} KiB" if n >= 1024 else f"{n} bytes"


def open_regular(path: Path, limit: int, what: str) -> tuple[Any, int]:
    """An open binary file and its size; refuses what is not a regular file or is larger than ``limit``."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        raise InputFileError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except ValueError:  # a NUL in the name
        raise InputFileError(f"{short(str(path))}: not a file name") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise InputFileError(f"{path}: not a regular file (a {what} is a file, not a device or a pipe)")
        if st.st_size > limit:
            raise InputFileError(
                f"{path}: {_size_text(st.st_size)} is larger than the {_size_text(limit)} a {what} may be"
            )
        return os.fdopen(fd, "rb"), st.st_size
    except BaseException:
        os.close(fd)
        raise


def read_bytes(path: Path, limit: int, what: str, *, magic: bytes = b"") -> bytes:
    """The whole file, at most ``limit`` bytes (one that grows past it while read is refused too).

    ``magic``: when the file does not start with it, only its first bytes are read and returned
    (enough for the caller to say what the file is not, without reading a large one whole)."""
    f, size = open_regular(path, limit, what)
    with f:
        data: bytes = f.read(len(magic)) if magic else b""
        if data != magic:
            return data
        try:
            data = _read_bounded(f, data, size, limit)
        except MemoryError:
            raise InputFileError(f"{path}: {_size_text(size)} do not fit in this process's memory") from None
    if len(data) > limit:
        raise InputFileError(f"{path}: larger than the {_size_text(limit)} a {what} may be")
    return data


def _read_bounded(f: Any, head: bytes, size: int, limit: int) -> bytes:
    """``head`` and the rest of ``f``, at most ``limit`` + 1 bytes in all. Each read asks for what
    the file holds (plus one, to see it grew), never for ``limit``: a read of n bytes allocates n
    bytes first, and a limit of gigabytes does not fit a small board's memory."""
    parts, total = [head], len(head)
    want = max(size - total, 0) + 1
    while total <= limit:
        chunk = f.read(min(want, limit + 1 - total))
        if not chunk:
            break
        parts.append(chunk)
        total += len(chunk)
        want = 1 << 20  # it grew while read: on in MiB pieces
    return b"".join(parts)


def read_text(path: Path, limit: int, what: str) -> str:
    """The whole file as UTF-8 text; a byte that is not names its offset."""
    data = read_bytes(path, limit, what)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise InputFileError(
            f"{path}:{line} (byte {exc.start}): not UTF-8 text (0x{data[exc.start]:02x}): a {what} is text"
        ) from None


def text_lines(path: Path, limit: int, max_line: int, what: str) -> Iterator[tuple[int, str]]:
    """(line number from 1, line without its end) of a UTF-8 text file, read line by line.

    At most ``limit`` bytes in all and ``max_line`` bytes per line: memory stays bounded whatever
    the file holds, and a file of random bytes fails at its first line."""
    f, _ = open_regular(path, limit, what)
    with f:
        offset = 0
        n = 0
        while True:
            raw: bytes = f.readline(max_line + 1)
            if not raw:
                return
            n += 1
            if len(raw) > max_line and not raw.endswith(b"\n"):
                raise InputFileError(
                    f"{path}:{n} (byte {offset}): a line longer than {max_line} bytes: not a {what}"
                )
            try:
                text = raw.decode("utf-8")
            except UnicodeDecodeError as exc:
                raise InputFileError(
                    f"{path}:{n} (byte {offset + exc.start}): not UTF-8 text "
                    f"(0x{raw[exc.start]:02x}): a {what} is text"
                ) from None
            offset += len(raw)
            if offset > limit:
                raise InputFileError(f"{path}:{n}: larger than the {_size_text(limit)} a {what} may be")
            yield n, text.rstrip("\r\n")
