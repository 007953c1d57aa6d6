"""A pseudo-terminal pair: the emulator holds the master side, the driver opens the slave path
with pyserial exactly as it would open /dev/ttyUSB0."""

from __future__ import annotations

import contextlib
import os
import select
import termios
import tty


class PtyPort:
    """Master side of a pty; ``path`` is the slave device a driver opens (e.g. /dev/pts/5)."""

    def __init__(self) -> None:
        self.master_fd, self._slave_fd = os.openpty()
        tty.setraw(self._slave_fd)  # no echo, no line discipline: bytes pass as they are
        attrs = termios.tcgetattr(self._slave_fd)
        attrs[3] &= ~termios.ECHO
        termios.tcsetattr(self._slave_fd, termios.TCSANOW, attrs)
        os.set_blocking(self.master_fd, False)
        self.path = os.ttyname(self._slave_fd)
        self.closed = False

    def write(self, data: bytes) -> int:
        """Write what the master can take now; returns the number of bytes written (0 if full)."""
        if self.closed:
            return 0
        try:
            return os.write(self.master_fd, data)
        except (BlockingIOError, InterruptedError):
            return 0
        except OSError:
            return 0

    def read(self, timeout_s: float = 0.0, max_bytes: int = 4096) -> bytes:
        """Bytes the driver sent, waiting at most timeout_s for the first."""
        if self.closed:
            return b""
        try:
            ready, _, _ = select.select([self.master_fd], [], [], timeout_s)
            if not ready:
                return b""
            return os.read(self.master_fd, max_bytes)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:
            return b""  # EIO once the slave side is closed

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        for fd in (self.master_fd, self._slave_fd):
            with contextlib.suppress(OSError):
                os.close(fd)

    def __enter__(self) -> PtyPort:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
