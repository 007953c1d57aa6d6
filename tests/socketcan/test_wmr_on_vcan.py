"""`wmr run` with emulated devices on vcan0, and can-utils interop, on the kernel's CAN stack.

Runs where a vcan0 exists (``make test-socketcan`` boots a VM for it). What it leaves in
``$WMR_VM_OUT`` (the VM's read-write folder on the host) is checked again on the host afterwards
(tests/socketcan/host/): the recording replays bit for bit there too.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import pytest
import yaml
from wmr.drivers.can_socket import CanBusOptions, open_can
from wmr.drivers.candump import LoggedFrame, parse_log
from wmr.drivers.cia402 import protocol as p
from wmr.drivers.cia402.driver import Cia402Drives
from wmr.drivers.cia402.settings import Cia402Settings
from wmr.drivers.transport import REAL_DEVICES
from wmr.runtime.cli.main import main

ROOT = Path(__file__).resolve().parents[2]
WMR = [sys.executable, "-m", "wmr"]
RUN_S = 2.0
HARD_TIMEOUT_S = 240.0  # conftest's per-test limit: whole wmr processes on an emulated CPU


@pytest.fixture
def out_dir(tmp_path: Path) -> Path:
    """Where the host will look afterwards ($WMR_VM_OUT), else a temporary folder."""
    shared = os.environ.get("WMR_VM_OUT")
    out = Path(shared) if shared else tmp_path
    out.mkdir(parents=True, exist_ok=True)
    return out


def _need(tool: str) -> str:
    path = shutil.which(tool)
    if path is None:
        pytest.skip(f"{tool} not installed (can-utils)")
    return path


def _vm_config(out: Path) -> Path:
    """configs/sim-vcan.yaml for a software-emulated CPU (Python runs 10-60x slower in the VM): the
    loop at 50 Hz and the IMU at 25 Hz, the drives' start-up and supervision loose, no telemetry. Same drivers, bus and devices."""
    cfg = yaml.safe_load((ROOT / "configs" / "sim-vcan.yaml").read_text())
    cfg["loop"].update(rate_hz=50, startup_timeout_s=60.0)
    cfg["drivers"]["imu"] = {"backend": "emulated", "settings": {"rate_hz": 25.0}}
    cfg["drivers"]["drives"] = {
        "backend": "emulated",
        "settings": {
            "heartbeat_timeout_s": 2.0,
            "pdo_timeout_s": 2.0,
            "consumer_heartbeat_ms": 2000,
            "sdo_timeout_s": 5.0,
            "startup_timeout_s": 60.0,
        },
    }
    cfg["systemd"]["max_overrun_streak"] = 1_000_000
    cfg["telemetry"]["enabled"] = False  # zenoh is not what is tested here, and costs ~10 s to open there
    path = out / "sim-vcan-vm.yaml"
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return path


def _wmr(*args: str, timeout: float) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*WMR, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def test_wmr_run_on_vcan_records_and_candump_decodes(vcan_channel: str, out_dir: Path) -> None:
    candump = _need("candump")
    log = out_dir / "candump.log"
    rec = out_dir / "vcan-run.mcap"
    rec.unlink(missing_ok=True)
    with log.open("w") as f:
        dump = subprocess.Popen([candump, "-L", vcan_channel], stdout=f, stderr=subprocess.PIPE)
        try:
            time.sleep(0.3)  # candump's socket is bound before the first frame
            t0 = time.monotonic()
            run = _wmr(
                "run",
                "--config",
                str(_vm_config(out_dir)),
                "--duration",
                str(RUN_S),
                "--no-status",
                "--json",
                "--record",
                str(rec),
                timeout=240,
            )
        finally:
            dump.send_signal(signal.SIGINT)
            dump.wait(timeout=10)
    assert run.returncode == 0, run.stderr[-3000:]
    summary = json.loads(run.stdout.strip().splitlines()[-1])
    print(
        f"wmr run on vcan0 ({time.monotonic() - t0:.1f} s):",
        {k: summary[k] for k in ("reason", "ticks", "loop")},
    )
    assert summary["ticks"] > 0, summary
    assert rec.stat().st_size > 0 and log.stat().st_size > 0
    # Decoding the candump log and replaying the recording: on the host (tests/socketcan/host/), 10-60x faster.


def test_canplayer_of_an_export_reaches_the_drivers_decoder(vcan_channel: str, out_dir: Path) -> None:
    canplayer = _need("canplayer")
    exported = out_dir / "exported.log"
    # In this process: a `wmr` process's start-up alone takes ~10 s on the VM's emulated CPU.
    kept = str(ROOT / "tests" / "data" / "emulated-2s.mcap")
    assert main(["export-can", kept, str(exported), "--channel", vcan_channel]) == 0
    # The driver's socket (its kernel filters, a buffer for the whole file) and its decoder.
    drives = Cia402Drives(Cia402Settings())  # not opened: its filters and node ids
    filters = drives._filters()
    ours = {int(f["can_id"]) for f in filters}
    sent = [f for f in parse_log(exported.read_text().splitlines()) if isinstance(f, LoggedFrame)]
    expected = sum(1 for f in sent if f.arbitration_id in ours)
    opened = open_can(
        REAL_DEVICES,
        "socketcan",
        vcan_channel,
        CanBusOptions(filters, receive_buffer_bytes=8 << 20),
        owner="cia402",
    )
    nodes = tuple(drives._by_id)
    events: Counter[str] = Counter()
    done = threading.Event()

    def receive() -> None:
        while not done.is_set():
            msg = opened.bus.recv(timeout=0.1)
            if msg is not None:
                events[type(p.decode(msg.arbitration_id, bytes(msg.data), nodes)).__name__] += 1

    rx = threading.Thread(target=receive, daemon=True)
    rx.start()
    try:
        play = subprocess.run(
            [canplayer, "-I", str(exported), f"{vcan_channel}={vcan_channel}"],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert play.returncode == 0, play.stderr
        deadline = time.monotonic() + 10.0
        while sum(events.values()) < expected and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        done.set()
        rx.join(timeout=5)
        opened.bus.shutdown()
    assert sum(events.values()) == expected, (events, expected)
    assert events["Malformed"] == 0 and events["Foreign"] == 0, events
    assert events["Tpdo1"] > 0 and events["Heartbeat"] > 0, events
