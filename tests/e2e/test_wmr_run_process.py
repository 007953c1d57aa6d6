"""`wmr run` as a process: SIGTERM is a commanded stop (exit 0, fast), config errors exit 2."""

from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

import pytest
from e2e_helpers import WMR, end_run, start_run, wait_for


def test_sigterm_is_a_commanded_stop_within_100ms(tmp_path: Path) -> None:
    proc, sock = start_run(["--no-status"], tmp_path, 20.0)
    try:
        wait_for(sock)
        time.sleep(0.5)  # driving
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        wait_for(sock, b"STOPPING=1")
        stop_latency = time.monotonic() - t0
        out, err = proc.communicate(timeout=20)
    finally:
        end_run(proc, sock)
    assert proc.returncode == 0, err
    assert stop_latency < 0.1, f"stop took {stop_latency * 1000:.0f} ms"
    assert "SIGTERM received" in out


def test_sigint_exit_0_with_summary() -> None:
    proc = subprocess.Popen(
        [*WMR, "run", "--no-status"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    time.sleep(3.0)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err
    assert "SIGINT received" in out and "wake" in out and "tracking" in out


@pytest.mark.parametrize(
    ("content", "fragment"),
    [("loop: {rate_hz: fast}\n", "loop.rate_hz: expected a number"), ("bogus: 1\n", "bogus: unknown key")],
)
def test_config_error_exit_2(tmp_path: Path, content: str, fragment: str) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(content)
    r = subprocess.run([*WMR, "run", "--config", str(bad)], capture_output=True, text=True, timeout=30)
    assert r.returncode == 2
    assert fragment in r.stderr
    r = subprocess.run([*WMR, "check-config", str(bad)], capture_output=True, text=True, timeout=30)
    assert r.returncode == 2
    assert fragment in r.stderr


def test_usage_error_exit_2() -> None:
    r = subprocess.run([*WMR, "run", "--duration", "-1"], capture_output=True, text=True, timeout=30)
    assert r.returncode == 2
