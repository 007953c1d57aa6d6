"""What the end-to-end tests share: `wmr` as a child process, a free TCP port, sd_notify readiness."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

WMR = [sys.executable, "-m", "wmr.runtime.cli.main"]
ROOT = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_run(
    args: list[str], tmp_path: Path, timeout_s: float
) -> tuple[subprocess.Popen[str], socket.socket]:
    """`wmr run ARGS` with $NOTIFY_SOCKET on a datagram socket of ours (reads time out after timeout_s);
    the caller waits for its messages (``wait_for``) and closes the socket."""
    notify = tmp_path / "notify.sock"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(notify))
    sock.settimeout(timeout_s)
    proc = subprocess.Popen(
        [*WMR, "run", *args],
        env={**os.environ, "NOTIFY_SOCKET": str(notify)},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    return proc, sock


def wait_for(sock: socket.socket, message: bytes = b"READY=1") -> None:
    """Until the runtime sends ``message`` (READY=1, STOPPING=1) on its notify socket."""
    while sock.recv(4096) != message:
        pass


def end_run(proc: subprocess.Popen[str], sock: socket.socket) -> None:
    """Kill the runtime if it is still running; close the notify socket."""
    if proc.poll() is None:
        proc.kill()
    sock.close()
