"""`wmr run` on a terminal (a pty) while commands arrive from other threads and processes (issue 14):
every log line starts at column 0 and is one whole record, never sharing its line with the status line
or another record; a refused command is logged once; a command client closing is no operator link lost.
Off a terminal there is no status line (no carriage return) at all."""

from __future__ import annotations

import contextlib
import fcntl
import os
import re
import socket
import struct
import subprocess
import termios
import threading
import time
from pathlib import Path

import yaml
from e2e_helpers import ROOT, WMR, end_run, free_port, start_run, wait_for

ROBOT = "e2e-term"
_PAIR = re.compile(r'([a-z_][a-z0-9_]*)=("(?:[^"\\]|\\.)*"|[^\s"]+)')
_CSI = re.compile(r"\x1b\[([0-9;]*)([A-Za-z])")


def render(raw: str) -> list[str]:
    """The lines a terminal shows for ``raw``: CR goes to column 0, ESC[2K erases the line, LF ends it."""
    lines: list[str] = []
    line: list[str] = []
    col = 0
    i = 0
    while i < len(raw):
        c = raw[i]
        m = _CSI.match(raw, i) if c == "\x1b" else None
        if m is not None:
            if m.group(2) == "K" and m.group(1) == "2":
                line = []
            i = m.end()
            continue
        if c == "\r":
            col = 0
        elif c == "\n":
            lines.append("".join(line))
            line, col = [], 0
        else:
            while len(line) < col:
                line.append(" ")
            if col < len(line):
                line[col] = c
            else:
                line.append(c)
            col += 1
        i += 1
    if line:
        lines.append("".join(line))
    return lines


def whole_record(line: str) -> dict[str, str]:
    pairs = _PAIR.findall(line)
    assert " ".join(f"{k}={v}" for k, v in pairs) == line, f"not one whole record: {line!r}"
    return dict(pairs)


def _config(tmp_path: Path, port: int) -> Path:
    cfg = yaml.safe_load((ROOT / "configs" / "sim.yaml").read_text())
    cfg["robot_id"] = ROBOT
    cfg["loop"]["status_interval_s"] = 0.02  # the status line redrawn 50 times a second
    cfg["telemetry"]["listen"] = [f"tcp/127.0.0.1:{port}"]
    cfg["telemetry"]["command_timeout_s"] = 2.0  # a loaded machine's loop still answers in time
    path = tmp_path / "sim.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def test_log_lines_never_share_a_line_with_the_status_line_on_a_terminal(tmp_path: Path) -> None:
    from wmr.runtime.telemetry.subscriber import open_client, send_command

    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    notify = tmp_path / "notify.sock"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(notify))
    sock.settimeout(30.0)
    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 50, 200, 0, 0))  # 200 columns
    proc = subprocess.Popen(
        [*WMR, "run", "--config", str(_config(tmp_path, port)), "--duration", "7"],
        stdin=subprocess.DEVNULL,
        stdout=slave,
        stderr=slave,
        env={**os.environ, "NOTIFY_SOCKET": str(notify)},
    )
    os.close(slave)
    chunks: list[bytes] = []

    def read_all() -> None:
        while True:
            try:
                data = os.read(master, 65536)
            except OSError:  # EIO: every writer of the pty is gone
                return
            if not data:
                return
            chunks.append(data)

    reader = threading.Thread(target=read_all, daemon=True)
    reader.start()
    sent = {"loop": 0, "zenoh": 0}
    lock = threading.Lock()
    try:
        wait_for(sock)

        def refused(kind: str, payload: str) -> None:
            s = open_client((endpoint,))  # each thread its own session, closed at the end
            try:
                for _ in range(15):
                    out = send_command(s, ROBOT, "gains", payload, 3.0)
                    assert not out.accepted, out.reason
                    with lock:
                        sent[kind] += 1
                    time.sleep(0.01)
            finally:
                s.close()

        threads = [
            threading.Thread(target=refused, args=("loop", "k1=-1")),  # the loop refuses it
            threading.Thread(target=refused, args=("loop", "k1=-2")),
            threading.Thread(target=refused, args=("zenoh", "mu_v=inf")),  # refused in zenoh's callback
        ]
        for t in threads:
            t.start()
        for name in ("stop", "start"):  # one-shot command clients, each its own process and session
            r = subprocess.run(
                [*WMR, "cmd", ROBOT, name, "--connect", endpoint], capture_output=True, text=True, timeout=30
            )
            assert r.returncode in (0, 1), r.stdout + r.stderr
        for t in threads:
            t.join(timeout=60)
        proc.wait(timeout=60)
        reader.join(timeout=10)
    finally:
        end_run(proc, sock)
        with contextlib.suppress(OSError):
            os.close(master)
    assert proc.returncode == 0
    raw = b"".join(chunks).decode("utf-8", errors="replace")
    assert "\r\x1b[2Kt=" in raw, "no status line was drawn: the pty was not taken for a terminal"
    lines = render(raw)
    records = []
    for line in lines:
        if "level=" in line:
            assert line.startswith("level="), f"a log line that does not start at column 0: {line!r}"
            records.append(whole_record(line))
        elif "event=" in line:
            raise AssertionError(f"a record fragment: {line!r}")
        elif line.startswith("t="):
            assert line.endswith("missed=0") or re.search(r" missed=\d+$", line), f"a cut status: {line!r}"
    assert sent == {"loop": 30, "zenoh": 15}
    loop_refusals = [r for r in records if r["event"] == "command" and r.get("name") == "gains"]
    assert len(loop_refusals) == 30, "each command the loop refused is logged once, by the loop"
    assert all(r["accepted"] == "False" for r in loop_refusals)
    zenoh_refusals = [r for r in records if r["event"] == "command_refused" and "finite" in r["reason"]]
    assert len(zenoh_refusals) == 15, "each refusal decided in zenoh's callback logged once, there"
    again = [r for r in records if r["event"] == "command_refused" and "k1" in r["reason"]]
    assert not again, f"the loop's refusals logged a second time: {again[:2]}"
    assert not [r for r in records if r["event"] == "operator_link_lost"], "a command client is no operator"
    assert any(line.startswith("wmr run: duration reached") for line in lines)
    assert any("loop budget 2000 us at 500 Hz: " in line for line in lines)


def test_no_status_line_off_a_terminal(tmp_path: Path) -> None:
    proc, sock = start_run(
        ["--config", str(_config(tmp_path, free_port())), "--duration", "1.5"], tmp_path, 30.0
    )
    try:
        out, err = proc.communicate(timeout=60)
    finally:
        end_run(proc, sock)
    assert proc.returncode == 0, err
    assert "\r" not in err and "\x1b" not in err
    for line in err.splitlines():
        whole_record(line)
    assert "steady     position error over the last half of the run" in out
