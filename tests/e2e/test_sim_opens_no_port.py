"""`wmr sim` opens no network port unless asked to (issue 10, item 7): the embedded configuration's
telemetry listens on tcp/127.0.0.1:7447, where a robot on the same machine listens too.

The check watches the `wmr sim` process itself: every few milliseconds, the sockets among its open
file descriptors that are bound in /proc/<pid>/net/{tcp,tcp6,udp,udp6}.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
from pathlib import Path

WMR = [sys.executable, "-m", "wmr.runtime.cli.main"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _bound_ports(pid: int) -> set[tuple[str, int]]:
    """(protocol, local port) of every TCP socket listening and every UDP socket bound, owned by pid."""
    inodes: set[str] = set()
    try:
        for fd in os.listdir(f"/proc/{pid}/fd"):
            try:
                target = os.readlink(f"/proc/{pid}/fd/{fd}")
            except OSError:
                continue
            if target.startswith("socket:["):
                inodes.add(target[8:-1])
    except OSError:
        return set()
    found: set[tuple[str, int]] = set()
    for proto in ("tcp", "tcp6", "udp", "udp6"):
        try:
            lines = Path(f"/proc/{pid}/net/{proto}").read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            cols = line.split()
            if len(cols) < 10 or cols[9] not in inodes:
                continue
            if proto.startswith("tcp") and cols[3] != "0A":  # 0A: LISTEN
                continue
            found.add((proto, int(cols[1].rsplit(":", 1)[1], 16)))
    return found


def _run_watched(args: list[str]) -> tuple[subprocess.CompletedProcess[str], set[tuple[str, int]]]:
    proc = subprocess.Popen([*WMR, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen: set[tuple[str, int]] = set()
    done = threading.Event()

    def watch() -> None:
        while not done.is_set():
            seen.update(_bound_ports(proc.pid))
            done.wait(0.002)

    t = threading.Thread(target=watch, daemon=True)
    t.start()
    try:
        out, err = proc.communicate(timeout=120)
    finally:
        done.set()
        t.join(timeout=5)
        if proc.poll() is None:
            proc.kill()
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err), seen


def test_event_scenario_opens_no_port_and_says_nothing_of_telemetry() -> None:
    r, ports = _run_watched(["sim", "--scenario", "event-touch", "--json"])
    assert r.returncode == 0, r.stderr
    result = json.loads(r.stdout)
    assert result["mode"] == "loop" and result["events"], "the scenario ran through the loop"
    assert ports == set(), f"wmr sim opened {sorted(ports)}"
    assert "telemetry" not in r.stderr, r.stderr


def test_telemetry_on_request_listens_where_asked() -> None:
    port = _free_port()
    r, ports = _run_watched(
        ["sim", "--scenario", "event-touch", "--json", "--telemetry", f"tcp/127.0.0.1:{port}"]
    )
    assert r.returncode == 0, r.stderr
    assert "event=telemetry_open" in r.stderr
    assert any(p == port for _proto, p in ports), f"listening on {sorted(ports)}, asked for {port}"


def test_telemetry_on_request_that_cannot_listen_is_an_error() -> None:
    port = _free_port()
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", port))
        taken.listen()
        r = subprocess.run(
            [*WMR, "sim", "--scenario", "event-touch", "--telemetry", f"tcp/127.0.0.1:{port}"],
            capture_output=True,
            text=True,
            timeout=120,
        )
    assert r.returncode == 1, r.stdout + r.stderr
    msg = [ln for ln in r.stderr.splitlines() if ln.startswith("wmr sim:")]
    assert len(msg) == 1 and "Address already in use" in msg[0], r.stderr
    bad = subprocess.run(
        [*WMR, "sim", "--scenario", "event-touch", "--telemetry", "nonsense"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad.returncode == 2 and "--telemetry.listen[0]" in bad.stderr, bad.stderr
