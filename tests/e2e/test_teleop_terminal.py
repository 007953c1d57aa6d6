"""`wmr teleop` in a real terminal (tmux): the arrow keys drive the robot (`wmr run`, sim, its own
process), the status line shows the commanded and measured speeds, Ctrl-C stops the robot first."""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import yaml
from e2e_helpers import ROOT, end_run, free_port, start_run, wait_for

ROBOT = "e2e-teleop"
pytestmark = pytest.mark.skipif(shutil.which("tmux") is None, reason="tmux is not installed")


def _tmux(*args: str) -> str:
    return subprocess.run(["tmux", *args], capture_output=True, text=True, timeout=10, check=True).stdout


def _pane(session: str) -> str:
    return _tmux("capture-pane", "-p", "-t", session)


def _until(cond: Any, timeout_s: float) -> Any:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        got = cond()
        if got:
            return got
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout_s} s")


def test_teleop_drives_with_the_arrow_keys_and_ctrl_c_stops_the_robot(tmp_path: Path) -> None:
    port = free_port()
    cfg = yaml.safe_load((ROOT / "configs" / "sim.yaml").read_text())
    cfg["robot_id"] = ROBOT
    cfg["trajectory"] = {"kind": "hold"}
    cfg["telemetry"]["listen"] = [f"tcp/127.0.0.1:{port}"]
    config = tmp_path / "sim.yaml"
    config.write_text(yaml.safe_dump(cfg))
    proc, sock = start_run(["--config", str(config), "--no-status", "--duration", "40"], tmp_path, 30.0)
    session = f"wmr-teleop-{port}"
    try:
        wait_for(sock)
        # The pane stays after teleop exits, so its last lines can be read.
        cmd = f"{sys.executable} -m wmr teleop {ROBOT} --connect tcp/127.0.0.1:{port}; sleep 30"
        _tmux("new-session", "-d", "-s", session, "-x", "160", "-y", "10", cmd)
        _until(lambda: "command v=+0.00" in _pane(session), 20.0)
        for _ in range(4):  # 4 x 0.05 m/s
            _tmux("send-keys", "-t", session, "Up")
            time.sleep(0.15)
        _until(lambda: "command v=+0.20" in _pane(session), 10.0)

        def moving() -> bool:
            line = _pane(session)
            if "robot v=" not in line:
                return False
            v = float(line.split("robot v=")[1].split()[0])
            return v > 0.15

        _until(moving, 15.0)
        _tmux("send-keys", "-t", session, "C-c")
        out = _until(lambda: next((p for p in [_pane(session)] if "stop accepted" in p), ""), 15.0)
        assert f"wmr teleop: {ROBOT}: stop accepted" in out
    finally:
        subprocess.run(["tmux", "kill-session", "-t", session], capture_output=True, timeout=10, check=False)
        proc_out: tuple[str, str] | None = None
        if proc.poll() is None:
            proc.terminate()
            try:
                proc_out = proc.communicate(timeout=20)
            except subprocess.TimeoutExpired:
                proc_out = None
        end_run(proc, sock)
    assert proc_out is not None
    assert "command name=stop source=zenoh accepted=True" in proc_out[1], proc_out[1][-2000:]
