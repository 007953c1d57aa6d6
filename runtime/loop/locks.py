"""One robot, one runtime: exclusive locks on the robot and on its devices, taken before any is touched.

A second ``wmr run`` of the same robot, or of another robot configured on the same CAN channel or
serial port, would reset the first one's drives during its start-up (NMT reset, drive enable) and
fight it for the bus. So ``wmr run`` first takes, without waiting, an ``flock(2)`` on one file per

- robot: ``robot-<robot_id>.lock``, always (the simulated robot too);
- CAN channel of a real driver: ``can-<interface>-<channel>.lock`` (python-can's ``virtual``
  interface is in-process and identifies no device: not locked; emulated devices use it);
- serial port of a real driver: ``serial-<real path>.lock``, the udev symlink resolved, so two names
  of one tty are one lock.

The lock files live in one directory (``lock_dir``): ``loop.lock_dir`` when configured, else
``/run/wmr`` when it is a writable directory (the service's runtime directory, shared with anyone who
runs ``wmr`` as the service user), else ``$XDG_RUNTIME_DIR/wmr``, else ``<tmp>/wmr-locks-<uid>``.
The holder writes its pid into the file, so a refusal names it. The kernel drops an flock when its
process dies, however it dies: a stale file is never a held lock, and files are never removed
(removing one races with a process about to lock it).

What a file lock cannot see: another user's runtime locking in another directory, and a second CAN
master on another computer on the same bus.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import stat
import tempfile
import time
import urllib.parse
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from wmr.runtime.config.runtime_config import RuntimeConfig

SYSTEM_LOCK_DIR = Path("/run/wmr")
_READ_PID_TRIES = 5  # a holder that has just locked may not have written its pid yet


class LockError(RuntimeError):
    """A lock could not be taken: held by another process, or the lock file cannot be opened."""


class LockHeld(LockError):
    def __init__(self, what: str, path: Path, pid: int | None) -> None:
        holder = f"pid {pid}" if pid is not None else "a process whose pid is not recorded"
        super().__init__(f"{what} is in use by another runtime ({holder}; lock {path})")
        self.what = what
        self.path = path
        self.pid = pid


@dataclass(frozen=True, slots=True)
class LockSpec:
    name: str  # the lock file's name
    what: str  # what it protects, for messages: "robot wmr-1", "CAN channel can0 (socketcan)"


def _quote(text: str) -> str:
    return urllib.parse.quote(text, safe="")


def robot_lock(robot_id: str) -> LockSpec:
    return LockSpec(f"robot-{_quote(robot_id)}.lock", f"robot {robot_id}")


def device_locks(cfg: RuntimeConfig) -> list[LockSpec]:
    """One lock per physical device the configured real drivers open (CAN channel, serial port)."""
    out: dict[str, LockSpec] = {}
    for kind, d in cfg.drivers.items():
        if d.backend == "fake":
            continue
        s = d.settings
        port = getattr(s, "port", None)
        if isinstance(port, str) and port:
            real = os.path.realpath(port)
            spec = LockSpec(f"serial-{_quote(real)}.lock", f"serial port {port} (drivers.{kind})")
            out.setdefault(spec.name, spec)
        interface, channel = getattr(s, "interface", None), getattr(s, "channel", None)
        if isinstance(interface, str) and isinstance(channel, str) and interface != "virtual":
            chan = os.path.realpath(channel) if channel.startswith("/") else channel
            spec = LockSpec(
                f"can-{_quote(interface)}-{_quote(chan)}.lock", f"CAN channel {channel} ({interface})"
            )
            out.setdefault(spec.name, spec)
    return list(out.values())


def runtime_locks(cfg: RuntimeConfig) -> list[LockSpec]:
    """The robot's lock, then its devices' locks (sorted: two runtimes always lock in one order)."""
    return [robot_lock(cfg.robot_id), *sorted(device_locks(cfg), key=lambda s: s.name)]


def _private_dir(path: Path) -> Path:
    """Create (0700) or check a per-user directory in a shared place: ours, a directory, no symlink."""
    with contextlib.suppress(FileExistsError):
        path.mkdir(mode=0o700, parents=False)
    st = path.lstat()
    if not stat.S_ISDIR(st.st_mode) or st.st_uid != os.getuid():
        raise LockError(f"lock directory {path} is not a directory owned by uid {os.getuid()}")
    return path


def lock_dir(configured: str = "") -> Path:
    """The lock directory: ``configured`` (created if missing), or the first usable default."""
    if configured:
        path = Path(configured)
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise LockError(f"loop.lock_dir {configured}: {exc.strerror or exc}") from None
        return path
    if SYSTEM_LOCK_DIR.is_dir() and os.access(SYSTEM_LOCK_DIR, os.W_OK | os.X_OK):
        return SYSTEM_LOCK_DIR
    xdg = os.environ.get("XDG_RUNTIME_DIR", "")
    if xdg and os.path.isabs(xdg) and os.path.isdir(xdg) and os.access(xdg, os.W_OK | os.X_OK):
        try:
            return _private_dir(Path(xdg) / "wmr")
        except (OSError, LockError):
            pass
    try:
        return _private_dir(Path(tempfile.gettempdir()) / f"wmr-locks-{os.getuid()}")
    except OSError as exc:
        raise LockError(f"no usable lock directory: {exc}") from None


def _read_pid(fd: int) -> int | None:
    for i in range(_READ_PID_TRIES):
        try:
            text = os.pread(fd, 64, 0).decode("ascii", "replace")
        except OSError:
            return None
        first = text.split("\n", 1)[0].strip()
        if first.isdigit():
            return int(first)
        time.sleep(0.01 * (i + 1))
    return None


def _open_lock_file(path: Path) -> tuple[int, bool]:
    """(fd, writable): read-write when we may, else read-only (flock works on either)."""
    flags = os.O_CLOEXEC | os.O_NOFOLLOW
    try:
        return os.open(path, os.O_RDWR | os.O_CREAT | flags, 0o644), True
    except PermissionError:
        try:
            return os.open(path, os.O_RDONLY | flags), False
        except OSError as exc:
            raise LockError(f"cannot open lock file {path}: {exc.strerror or exc}") from None
    except OSError as exc:
        raise LockError(f"cannot open lock file {path}: {exc.strerror or exc}") from None


class RuntimeLocks:
    """Held locks; ``release()`` (idempotent) or process exit frees them. A context manager."""

    def __init__(self, directory: Path, specs: list[LockSpec]) -> None:
        self.directory = directory
        self.specs = specs
        self._fds: list[int] = []

    @property
    def held(self) -> bool:
        return bool(self._fds)

    def acquire(self) -> RuntimeLocks:
        """Take every lock without waiting; on the first one held elsewhere release ours and raise LockHeld."""
        try:
            for spec in self.specs:
                self._fds.append(self._take(self.directory / spec.name, spec.what))
        except BaseException:
            self.release()
            raise
        return self

    def _take(self, path: Path, what: str) -> int:
        fd, writable = _open_lock_file(path)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            pid = _read_pid(fd) if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN) else None
            os.close(fd)
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
                raise LockHeld(what, path, pid) from None
            raise LockError(f"cannot lock {path}: {exc.strerror or exc}") from None
        if writable:
            with contextlib.suppress(OSError):
                os.ftruncate(fd, 0)
                os.pwrite(fd, f"{os.getpid()}\n{what}\n".encode(), 0)
        return fd

    def release(self) -> None:
        fds, self._fds = self._fds, []
        for fd in reversed(fds):
            with contextlib.suppress(OSError):
                os.close(fd)  # closing the last descriptor drops the flock

    def __enter__(self) -> RuntimeLocks:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


def lock_runtime(cfg: RuntimeConfig) -> RuntimeLocks:
    """Take the robot's and its devices' locks (LockError, LockHeld naming the holder's pid, when not)."""
    return RuntimeLocks(lock_dir(cfg.loop.lock_dir), runtime_locks(cfg)).acquire()
