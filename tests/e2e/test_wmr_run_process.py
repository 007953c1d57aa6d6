"""`wmr run` as a process: SIGTERM is a commanded stop (exit 0, fast), config errors exit 2."""

from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

import pytest
import yaml
from e2e_helpers import ROOT, WMR, end_run, start_run, wait_for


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


def test_a_stalled_run_is_flagged_against_the_loop_budget(tmp_path: Path) -> None:
    """The process stopped for 0.2 s (SIGSTOP, SIGCONT): 100 deadlines of the 500 Hz loop skipped; the
    summary says so against the budget instead of passing it without comment."""
    cfg = yaml.safe_load((ROOT / "configs" / "sim.yaml").read_text())
    cfg["robot_id"] = "e2e-budget"  # its own lock: other runs of the default robot do not refuse it
    cfg["telemetry"]["enabled"] = False
    config = tmp_path / "sim.yaml"
    config.write_text(yaml.safe_dump(cfg))
    proc, sock = start_run(["--config", str(config), "--no-status", "--duration", "2.5"], tmp_path, 20.0)
    try:
        wait_for(sock)
        time.sleep(0.5)
        proc.send_signal(signal.SIGSTOP)
        time.sleep(0.2)
        proc.send_signal(signal.SIGCONT)
        out, err = proc.communicate(timeout=30)
    finally:
        end_run(proc, sock)
    assert proc.returncode == 0, err
    line = next(x for x in out.splitlines() if "loop budget" in x)
    assert "loop budget 2000 us at 500 Hz: EXCEEDED: " in line, line
    missed = int(line.rsplit(", ", 1)[1].split()[0])
    assert missed >= 90, line  # the stall alone skips ~100 deadlines
    assert "steady     position error over the last half of the run (t >= " in out
    overruns = [x for x in err.splitlines() if "event=overrun" in x]
    assert overruns and all(" count=" in x and " total=" in x and " worst_late_us=" in x for x in overruns)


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
