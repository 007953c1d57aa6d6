"""One robot, one runtime (issue 10, item 6): `wmr run` locks the robot and its devices before it touches
any, and a zenoh node that cannot open is a start-up error when ``telemetry.required``.

Every runtime here locks in its own directory (``loop.lock_dir``), listens on 127.0.0.1 only (or not
at all) and runs under a timeout.
"""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import yaml
from e2e_helpers import ROOT, WMR, free_port, start_run, wait_for


def _sim_yaml(lock_dir: Path, **telemetry: Any) -> dict[str, Any]:
    cfg: dict[str, Any] = yaml.safe_load((ROOT / "configs" / "sim.yaml").read_text())
    cfg["loop"]["lock_dir"] = str(lock_dir)
    cfg["telemetry"] = {**cfg["telemetry"], "enabled": False, **telemetry}
    return cfg


def _write(path: Path, cfg: dict[str, Any]) -> Path:
    path.write_text(yaml.safe_dump(cfg), encoding="utf-8")
    return path


def _run(config: Path, *args: str) -> subprocess.CompletedProcess[str]:
    """`wmr run --config CONFIG ARGS --no-status` to its end (a minute at most), its output captured."""
    return subprocess.run(
        [*WMR, "run", "--config", str(config), *args, "--no-status"],
        capture_output=True,
        text=True,
        timeout=60,
    )


def _start_and_wait_ready(config: Path, tmp_path: Path) -> subprocess.Popen[str]:
    proc, sock = start_run(["--config", str(config), "--no-status"], tmp_path, 30.0)
    try:
        wait_for(sock)
    except BaseException:
        proc.kill()
        proc.communicate(timeout=30)
        raise
    finally:
        sock.close()
    return proc


def test_a_second_run_of_the_robot_is_refused_naming_the_first_ones_pid(tmp_path: Path) -> None:
    config = _write(tmp_path / "sim.yaml", _sim_yaml(tmp_path / "locks"))
    first = _start_and_wait_ready(config, tmp_path)
    try:
        t0 = time.monotonic()
        second = _run(config, "--duration", "2")
        refused_after = time.monotonic() - t0
        assert first.poll() is None, "the first runtime must run on"
        first.send_signal(signal.SIGTERM)
        out, err = first.communicate(timeout=30)
    finally:
        if first.poll() is None:
            first.kill()
    assert second.returncode == 1, second.stdout + second.stderr
    lines = second.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in second.stderr, second.stderr
    assert "robot sim is in use by another runtime" in lines[0] and f"pid {first.pid}" in lines[0], lines[0]
    assert second.stdout == "", "refused before anything ran: no summary"
    assert refused_after < 15.0
    assert first.returncode == 0 and "SIGTERM received" in out, err
    # The lock went with the first process: the robot can be run again.
    again = _run(config, "--duration", "0.2")
    assert again.returncode == 0, again.stderr


def _robot_yaml(lock_dir: Path, robot_id: str, imu_port: str) -> dict[str, Any]:
    """configs/robot.yaml on a CAN channel and a StarGazer port of its own; only the IMU may be shared."""
    cfg: dict[str, Any] = yaml.safe_load((ROOT / "configs" / "robot.yaml").read_text())
    cfg["robot_id"] = robot_id
    cfg["loop"] = {"lock_dir": str(lock_dir), "startup_timeout_s": 1.0}
    cfg["telemetry"] = {"enabled": False}
    drivers = cfg["drivers"]
    for kind in ("drives", "ranges", "obstacle", "touch"):
        drivers[kind]["settings"]["channel"] = f"can-{robot_id}"
    drivers["position"]["settings"]["port"] = f"/dev/stargazer-{robot_id}"
    drivers["imu"]["settings"]["port"] = imu_port
    return cfg


HOLDER = """
import sys, time
from pathlib import Path
from wmr.runtime.config.runtime_config import load_config
from wmr.runtime.loop.locks import RuntimeLocks, device_locks, lock_dir
cfg = load_config(Path(sys.argv[1]))
locks = RuntimeLocks(lock_dir(cfg.loop.lock_dir), device_locks(cfg)).acquire()
print("HELD", flush=True)
sys.stdin.read()
"""


def test_a_device_held_by_another_robot_is_refused_before_it_is_opened(tmp_path: Path) -> None:
    """Robot B names the IMU by another path to the same tty robot A's runtime holds: refused, untouched."""
    locks = tmp_path / "locks"
    tty = tmp_path / "ttyUSB7"  # stands in for the device: it is never opened (not a tty: open would fail)
    tty.write_text("")
    alias = tmp_path / "wmr-imu"
    alias.symlink_to(tty)
    a = _write(tmp_path / "a.yaml", _robot_yaml(locks, "robot-a", str(tty)))
    b = _write(tmp_path / "b.yaml", _robot_yaml(locks, "robot-b", str(alias)))
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(a)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "HELD"
        r = _run(b)
    finally:
        holder.kill()
        holder.communicate(timeout=30)
    assert r.returncode == 1, r.stderr
    line = r.stderr.strip()
    assert "\n" not in line and f"serial port {alias}" in line and f"pid {holder.pid}" in line, line
    assert "driver start-up failed" not in r.stderr, "the lock comes before any device is opened"
    # With the holder gone B gets past its locks (and then fails on the devices this machine lacks).
    r = _run(b)
    assert r.returncode == 1 and "in use by another runtime" not in r.stderr


def test_required_telemetry_on_a_taken_port_is_a_start_up_error(tmp_path: Path) -> None:
    port = free_port()
    taken = socket.socket()
    taken.bind(("127.0.0.1", port))
    taken.listen()
    try:
        endpoint = [f"tcp/127.0.0.1:{port}"]
        required = _write(
            tmp_path / "required.yaml",
            _sim_yaml(tmp_path / "l1", enabled=True, listen=endpoint, required=True),
        )
        r = _run(required, "--duration", "1")
        assert r.returncode == 1, r.stdout + r.stderr
        assert r.stdout == "", "nothing ran"
        msg = [ln for ln in r.stderr.splitlines() if ln.startswith("wmr run:")]
        assert len(msg) == 1 and "Address already in use" in msg[0] and "telemetry.required" in msg[0], (
            r.stderr
        )
        assert ".rs:" not in msg[0], "zenoh's Rust source locations are not part of the message"
        # Not required (the simulation's default): a warning, and it runs on without telemetry.
        optional = _write(
            tmp_path / "optional.yaml",
            _sim_yaml(tmp_path / "l2", enabled=True, listen=endpoint, required=False),
        )
        r = _run(optional, "--duration", "0.5")
        assert r.returncode == 0, r.stderr
        assert "event=telemetry_unavailable" in r.stderr and "telemetry.required is false" in r.stderr
        assert "duration reached" in r.stdout
    finally:
        taken.close()


def test_shipped_configs_say_whether_telemetry_is_required(tmp_path: Path) -> None:
    from wmr.runtime.config.runtime_config import load_config

    assert load_config(ROOT / "configs" / "sim.yaml").telemetry.required is False
    robot: dict[str, Any] = yaml.safe_load((ROOT / "configs" / "robot.yaml").read_text())
    assert robot["telemetry"]["required"] is True


def test_lock_dir_must_be_absolute(tmp_path: Path) -> None:
    cfg = _sim_yaml(tmp_path)
    cfg["loop"]["lock_dir"] = "relative/locks"
    r = subprocess.run(
        [*WMR, "check-config", str(_write(tmp_path / "c.yaml", cfg))],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and "loop.lock_dir" in r.stderr and "absolute" in r.stderr
