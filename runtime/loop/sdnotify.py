"""The systemd notification protocol (sd_notify(3)) without libsystemd: readiness, status, watchdog.

systemd starts the runtime as a ``Type=notify`` service with ``NOTIFY_SOCKET`` set to an AF_UNIX
datagram socket (a path, or an abstract name written ``@name``) and, when ``WatchdogSec=`` is set,
``WATCHDOG_USEC`` (the watchdog timeout in microseconds) and ``WATCHDOG_PID`` (the process it expects
the keep-alives from). Each notification is one datagram of newline-separated ``KEY=VALUE`` lines::

    notifier = SdNotifier.from_env()
    ...                                        # open devices, lock memory, set SCHED_FIFO
    notifier.ready()                           # "READY=1": systemctl start returns now
    while running:
        now = time.monotonic()
        ...                                    # one control tick
        if healthy and notifier.watchdog_due(now):
            notifier.watchdog()                # "WATCHDOG=1", at most every interval/2
    notifier.stopping()                        # "STOPPING=1"
    notifier.close()

The keep-alive must only be sent while the loop is healthy: a loop that stalls or reports itself
unhealthy stops kicking, and systemd kills it (SIGABRT) after ``WatchdogSec=`` and restarts it.

Without ``NOTIFY_SOCKET`` (run by hand, in tests, in a container) every method is a cheap no-op that
returns False, and :attr:`SdNotifier.enabled` is False.

Sending never blocks and never raises: the socket is non-blocking, and any ``OSError`` (``EAGAIN``
when systemd is slow to drain the queue, ``ENOBUFS``, ``ECONNREFUSED`` or ``ENOENT`` when the manager
went away or re-executed) is counted in :attr:`SdNotifier.send_failures` and the call returns False.
"""

from __future__ import annotations

import errno
import logging
import math
import os
import socket
from collections.abc import Mapping, MutableMapping
from types import TracebackType

__all__ = ["SdNotifier"]

_log = logging.getLogger(__name__)

#: The environment variables of the protocol; ``unset_environment`` removes them all.
_ENV_KEYS = ("NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID")


def _one_line(value: object) -> str:
    """A value that cannot break the ``KEY=VALUE`` framing: newlines become single spaces."""
    return " ".join(str(value).splitlines()).strip()


def _socket_address(raw: str) -> str | bytes | None:
    """The address to ``sendto``: a filesystem path, or ``b"\\0name"`` for ``@name``; None if invalid."""
    if raw.startswith("@") and len(raw) > 1:
        return b"\0" + os.fsencode(raw[1:])
    if raw.startswith("/"):
        return raw
    return None  # sd_notify(3) accepts absolute paths and '@' names only (vsock: needs systemd >= 254)


def _parse_watchdog(environ: Mapping[str, str]) -> float | None:
    """The watchdog timeout in seconds, or None when the watchdog is off or meant for another process."""
    usec = environ.get("WATCHDOG_USEC", "").strip()
    if not usec:
        return None
    pid = environ.get("WATCHDOG_PID", "").strip()
    if pid:
        try:
            if int(pid) != os.getpid():
                return None
        except ValueError:
            _log.warning("ignoring the systemd watchdog: WATCHDOG_PID=%r is not a process id", pid)
            return None
    try:
        value = int(usec)
    except ValueError:
        _log.warning("ignoring the systemd watchdog: WATCHDOG_USEC=%r is not an integer", usec)
        return None
    if value <= 0:
        return None
    return value / 1e6


class SdNotifier:
    """A client of systemd's notification socket. Build it with :meth:`from_env`.

    ``address`` is ``NOTIFY_SOCKET`` as systemd writes it (None: disabled); ``watchdog_interval_s`` is
    the watchdog timeout (None: no watchdog).
    """

    __slots__ = (
        "_address",
        "_kick_period_s",
        "_next_kick_s",
        "_sock",
        "_watchdog_s",
        "last_errno",
        "send_failures",
    )

    def __init__(self, address: str | None, watchdog_interval_s: float | None = None) -> None:
        if watchdog_interval_s is not None and not (
            math.isfinite(watchdog_interval_s) and watchdog_interval_s > 0
        ):
            raise ValueError(
                f"watchdog_interval_s must be a positive number of seconds, got {watchdog_interval_s!r}"
            )
        self.send_failures = 0
        #: errno of the last failed send, or None.
        self.last_errno: int | None = None
        self._sock: socket.socket | None = None
        self._address: str | bytes | None = None
        if address:
            target = _socket_address(address)
            if target is None:
                _log.warning("systemd notifications off: NOTIFY_SOCKET=%r is not a path or @name", address)
            else:
                try:
                    # Opened once; non-blocking so that a slow or absent manager can never stall a tick.
                    sock = socket.socket(
                        socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_NONBLOCK | socket.SOCK_CLOEXEC
                    )
                except OSError as exc:
                    _log.warning("systemd notifications off: cannot create a socket: %s", exc)
                else:
                    self._sock, self._address = sock, target
        self._watchdog_s: float | None = watchdog_interval_s if self._sock is not None else None
        # The keep-alive goes out every half interval, as sd_watchdog_enabled(3) recommends.
        self._kick_period_s = self._watchdog_s / 2.0 if self._watchdog_s is not None else math.inf
        self._next_kick_s = -math.inf if self._watchdog_s is not None else math.inf

    @classmethod
    def from_env(
        cls, environ: MutableMapping[str, str] | None = None, *, unset_environment: bool = False
    ) -> SdNotifier:
        """Read ``NOTIFY_SOCKET``, ``WATCHDOG_USEC`` and ``WATCHDOG_PID`` from ``environ`` (``os.environ``).

        The watchdog is honoured only when ``WATCHDOG_PID`` is absent or names this process (a child
        that inherited the variables must not kick its parent's watchdog).

        ``unset_environment=True`` removes the three variables from ``environ`` after reading them,
        like sd_notify(3)'s ``unset_environment``, so that processes started later do not inherit
        them. It defaults to False: the runtime starts no children that could talk to systemd, and
        leaving the environment alone keeps ``from_env`` free of side effects (tests, re-reads).
        """
        env: MutableMapping[str, str] = os.environ if environ is None else environ
        address = env.get("NOTIFY_SOCKET") or None
        watchdog_s = _parse_watchdog(env) if address else None
        if unset_environment:
            for key in _ENV_KEYS:
                env.pop(key, None)
        return cls(address, watchdog_s)

    # -- state ---------------------------------------------------------------------------------------

    @property
    def enabled(self) -> bool:
        """True when there is a notification socket to talk to (and it is not closed)."""
        return self._sock is not None

    @property
    def watchdog_interval_s(self) -> float | None:
        """The watchdog timeout systemd enforces (``WATCHDOG_USEC`` / 1e6), or None without a watchdog."""
        return self._watchdog_s

    def watchdog_due(self, now_s: float) -> bool:
        """True when a keep-alive should be sent now: at most once per half watchdog interval.

        ``now_s`` is the caller's monotonic clock. Returning True arms the next deadline, so call
        :meth:`watchdog` right after. Costs one float comparison when not due; always False without
        a watchdog.
        """
        if now_s < self._next_kick_s:
            return False
        self._next_kick_s = now_s + self._kick_period_s
        return True

    # -- messages ------------------------------------------------------------------------------------

    def send(self, text: str) -> bool:
        """Send one raw notification datagram (newline-separated ``KEY=VALUE`` lines).

        Returns True when the datagram was queued, False when disabled or on any socket error (which
        is counted in :attr:`send_failures`, never raised).
        """
        sock = self._sock
        if sock is None or self._address is None:
            return False
        try:
            sock.sendto(text.encode("utf-8", "replace"), self._address)
        except OSError as exc:
            self._failed(exc)
            return False
        return True

    def notify(self, **fields: object) -> bool:
        """Send ``KEY=VALUE`` fields in one datagram, e.g. ``notify(READY=1, STATUS="running")``.

        Values are sanitised to one line each so that they cannot inject other fields.
        """
        if self._sock is None or not fields:
            return False
        return self.send("\n".join(f"{key}={_one_line(value)}" for key, value in fields.items()))

    def ready(self, status: str | None = None) -> bool:
        """``READY=1`` (optionally with a ``STATUS=`` line): start-up is complete."""
        if status is None:
            return self.send("READY=1")
        return self.notify(READY=1, STATUS=status)

    def status(self, text: str) -> bool:
        """``STATUS=text`` on one line (newlines become spaces): shown by ``systemctl status``."""
        return self.notify(STATUS=text)

    def watchdog(self) -> bool:
        """``WATCHDOG=1``: the keep-alive. Send it only while healthy; see :meth:`watchdog_due`."""
        if self._watchdog_s is None:
            return False
        return self.send("WATCHDOG=1")

    def stopping(self, status: str | None = None) -> bool:
        """``STOPPING=1`` (optionally with a ``STATUS=`` line): a commanded shutdown has begun."""
        if status is None:
            return self.send("STOPPING=1")
        return self.notify(STOPPING=1, STATUS=status)

    def extend_timeout(self, seconds: float) -> bool:
        """``EXTEND_TIMEOUT_USEC=``: ask for more start-up or stop time (e.g. a slow CAN bus bring-up)."""
        return self.notify(EXTEND_TIMEOUT_USEC=max(0, int(seconds * 1e6)))

    # -- lifetime ------------------------------------------------------------------------------------

    def close(self) -> None:
        """Close the socket; later calls are no-ops that return False. Idempotent."""
        sock, self._sock = self._sock, None
        self._watchdog_s = None
        self._next_kick_s = math.inf
        if sock is not None:
            sock.close()

    def __enter__(self) -> SdNotifier:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def __repr__(self) -> str:
        return (
            f"SdNotifier(enabled={self.enabled}, watchdog_interval_s={self._watchdog_s}, "
            f"send_failures={self.send_failures})"
        )

    def _failed(self, exc: OSError) -> None:
        self.send_failures += 1
        self.last_errno = exc.errno
        # Log the first failure and then every 1000th, so that a dead socket cannot flood the journal
        # (or slow the loop). The expected errors get a debug line; anything else a warning.
        if self.send_failures == 1 or self.send_failures % 1000 == 0:
            expected = exc.errno in (errno.EAGAIN, errno.ENOBUFS, errno.ECONNREFUSED, errno.ENOENT)
            _log.log(
                logging.INFO if expected else logging.WARNING,
                "systemd notification not sent (%d failures so far): %s",
                self.send_failures,
                exc,
            )
