"""The sd_notify client against a real AF_UNIX datagram socket standing in for systemd."""

from __future__ import annotations

import os
import socket
import tempfile
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest
from wmr.runtime.loop.sdnotify import SdNotifier

#: sockaddr_un.sun_path is 108 bytes on Linux, NUL included.
_MAX_UNIX_PATH = 100


class FakeManager:
    """The receiving end of NOTIFY_SOCKET, as systemd would hold it."""

    def __init__(self, sock: socket.socket, notify_socket: str, path: Path | None) -> None:
        self.sock = sock
        self.notify_socket = notify_socket
        self.path = path

    def recv(self, timeout: float = 2.0) -> str:
        self.sock.settimeout(timeout)
        return self.sock.recv(65536).decode()

    def assert_empty(self) -> None:
        self.sock.setblocking(False)
        with pytest.raises(BlockingIOError):
            self.sock.recv(65536)

    def env(self, **extra: str) -> dict[str, str]:
        return {"NOTIFY_SOCKET": self.notify_socket, **extra}


@pytest.fixture
def short_dir(tmp_path: Path) -> Iterator[Path]:
    """tmp_path, or a short directory under /tmp when tmp_path is too long for an AF_UNIX address."""
    if len(str(tmp_path / "notify.sock")) <= _MAX_UNIX_PATH:
        yield tmp_path
        return
    with tempfile.TemporaryDirectory(prefix="wmr-") as d:
        yield Path(d)


@pytest.fixture
def manager(short_dir: Path) -> Iterator[FakeManager]:
    path = short_dir / "notify.sock"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(path))
    try:
        yield FakeManager(sock, str(path), path)
    finally:
        sock.close()


def test_exact_datagrams(manager: FakeManager) -> None:
    with SdNotifier.from_env(manager.env(WATCHDOG_USEC="2000000")) as n:
        assert n.enabled
        assert n.ready()
        assert manager.recv() == "READY=1"
        assert n.status("tracking lemniscate, 0 faults")
        assert manager.recv() == "STATUS=tracking lemniscate, 0 faults"
        assert n.watchdog()
        assert manager.recv() == "WATCHDOG=1"
        assert n.stopping()
        assert manager.recv() == "STOPPING=1"
        assert n.send_failures == 0
    manager.assert_empty()


def test_combined_fields_in_one_datagram(manager: FakeManager) -> None:
    with SdNotifier.from_env(manager.env()) as n:
        assert n.ready(status="running")
        assert manager.recv() == "READY=1\nSTATUS=running"
        assert n.notify(STATUS="x", EXTEND_TIMEOUT_USEC=5)
        assert manager.recv() == "STATUS=x\nEXTEND_TIMEOUT_USEC=5"
        assert n.extend_timeout(1.5)
        assert manager.recv() == "EXTEND_TIMEOUT_USEC=1500000"
        assert n.send("MAINPID=1\nSTATUS=raw")
        assert manager.recv() == "MAINPID=1\nSTATUS=raw"


def test_newlines_in_status_are_sanitised(manager: FakeManager) -> None:
    with SdNotifier.from_env(manager.env()) as n:
        assert n.status("line one\nREADY=1\r\nline three\n")
        assert manager.recv() == "STATUS=line one READY=1 line three"
        assert n.notify(STATUS="a\nWATCHDOG=trigger")
        assert manager.recv() == "STATUS=a WATCHDOG=trigger"
    manager.assert_empty()


def test_abstract_socket() -> None:
    name = f"wmr-test-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
        sock.bind(b"\0" + name.encode())
        fake = FakeManager(sock, "@" + name, None)
        with SdNotifier.from_env(fake.env()) as n:
            assert n.enabled
            assert n.ready()
            assert fake.recv() == "READY=1"
            assert n.status("abstract")
            assert fake.recv() == "STATUS=abstract"


def test_watchdog_due_every_half_interval(manager: FakeManager) -> None:
    n = SdNotifier.from_env(manager.env(WATCHDOG_USEC="2000000", WATCHDOG_PID=str(os.getpid())))
    assert n.watchdog_interval_s == 2.0
    t0 = 1000.0
    assert n.watchdog_due(t0)  # the first tick kicks straight away
    assert not n.watchdog_due(t0)
    assert not n.watchdog_due(t0 + 0.5)
    assert not n.watchdog_due(t0 + 0.999)
    assert n.watchdog_due(t0 + 1.0)  # interval / 2
    assert not n.watchdog_due(t0 + 1.9)
    assert n.watchdog_due(t0 + 2.05)  # the next deadline is measured from the kick
    assert not n.watchdog_due(t0 + 3.0)
    assert n.watchdog_due(t0 + 3.05)
    # A simulated 1 kHz loop over 10 s kicks 10 times (every 1 s), never more.
    kicks = sum(n.watchdog_due(t0 + 10.0 + k * 1e-3) for k in range(10_000))
    assert kicks == 10
    n.close()


def test_watchdog_for_another_pid_is_ignored(manager: FakeManager) -> None:
    with SdNotifier.from_env(manager.env(WATCHDOG_USEC="2000000", WATCHDOG_PID=str(os.getpid() + 1))) as n:
        assert n.enabled  # notifications still work
        assert n.watchdog_interval_s is None
        assert not any(n.watchdog_due(t) for t in (0.0, 1.0, 1e9))
        assert not n.watchdog()
        assert n.ready()
        assert manager.recv() == "READY=1"
    manager.assert_empty()  # no WATCHDOG=1 went out


@pytest.mark.parametrize("usec", ["", "0", "-5", "abc"])
def test_absent_or_invalid_watchdog_usec(manager: FakeManager, usec: str) -> None:
    with SdNotifier.from_env(manager.env(WATCHDOG_USEC=usec)) as n:
        assert n.enabled
        assert n.watchdog_interval_s is None
        assert not n.watchdog_due(0.0)


def test_without_notify_socket_everything_is_a_noop() -> None:
    env = {"WATCHDOG_USEC": "2000000"}  # a watchdog without a socket is meaningless
    with SdNotifier.from_env(env) as n:
        assert not n.enabled
        assert n.watchdog_interval_s is None
        assert not n.watchdog_due(0.0)
        assert not n.watchdog_due(1e9)
        assert not n.ready()
        assert not n.status("x")
        assert not n.watchdog()
        assert not n.stopping()
        assert not n.notify(STATUS="x")
        assert not n.send("READY=1")
        assert n.send_failures == 0
    assert env == {"WATCHDOG_USEC": "2000000"}


@pytest.mark.parametrize("value", ["relative/path.sock", "@", "vsock:2:1234"])
def test_unusable_notify_socket_disables(value: str) -> None:
    with SdNotifier.from_env({"NOTIFY_SOCKET": value}) as n:
        assert not n.enabled
        assert not n.ready()


def test_vanished_socket_never_raises(manager: FakeManager) -> None:
    n = SdNotifier.from_env(manager.env(WATCHDOG_USEC="1000000"))
    assert n.ready()
    manager.sock.close()
    assert manager.path is not None
    manager.path.unlink()  # systemd went away: ENOENT
    assert not n.watchdog()
    assert not n.status("still running")
    assert n.send_failures == 2
    assert n.enabled  # it keeps trying: systemd may come back (daemon-reexec re-creates the socket)
    n.close()


def test_socket_with_nobody_listening_never_raises(manager: FakeManager) -> None:
    n = SdNotifier.from_env(manager.env())
    manager.sock.close()  # the file stays, nobody is bound: ECONNREFUSED
    assert not n.ready()
    assert n.send_failures == 1
    n.close()


def test_full_queue_never_blocks(manager: FakeManager) -> None:
    """A manager that does not read fills the queue: sends fail with EAGAIN at once, never block."""
    n = SdNotifier.from_env(manager.env(WATCHDOG_USEC="1000000"))
    t0 = time.monotonic()
    results = [n.status(f"tick {k}") for k in range(5_000)]
    elapsed = time.monotonic() - t0
    assert not all(results)
    assert n.send_failures == results.count(False) > 0
    assert elapsed < 2.0
    assert manager.recv() == "STATUS=tick 0"  # what was queued arrived intact and in order
    n.close()


def test_resumes_after_manager_comes_back(manager: FakeManager) -> None:
    n = SdNotifier.from_env(manager.env())
    path = manager.path
    assert path is not None
    manager.sock.close()
    path.unlink()
    assert not n.ready()
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as again:
        again.bind(str(path))
        assert n.ready()
        again.settimeout(2.0)
        assert again.recv(100) == b"READY=1"
    n.close()


def test_close_is_idempotent_and_disables(manager: FakeManager) -> None:
    n = SdNotifier.from_env(manager.env(WATCHDOG_USEC="1000000"))
    n.close()
    n.close()
    assert not n.enabled
    assert n.watchdog_interval_s is None
    assert not n.watchdog_due(1e9)
    assert not n.ready()
    assert n.send_failures == 0
    manager.assert_empty()


def test_unset_environment(manager: FakeManager) -> None:
    env = manager.env(WATCHDOG_USEC="2000000", WATCHDOG_PID=str(os.getpid()), OTHER="kept")
    kept = SdNotifier.from_env(env)
    assert set(env) == {"NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID", "OTHER"}  # default: untouched
    kept.close()
    n = SdNotifier.from_env(env, unset_environment=True)
    assert env == {"OTHER": "kept"}
    assert n.enabled
    assert n.watchdog_interval_s == 2.0  # read before removal
    assert n.ready()
    assert manager.recv() == "READY=1"
    n.close()


def test_defaults_to_os_environ(manager: FakeManager, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("NOTIFY_SOCKET", manager.notify_socket)
    monkeypatch.delenv("WATCHDOG_USEC", raising=False)
    with SdNotifier.from_env() as n:
        assert n.ready()
        assert manager.recv() == "READY=1"
    assert os.environ["NOTIFY_SOCKET"] == manager.notify_socket


def test_rejects_a_nonsense_interval() -> None:
    with pytest.raises(ValueError, match="positive"):
        SdNotifier("/run/x", watchdog_interval_s=0.0)
