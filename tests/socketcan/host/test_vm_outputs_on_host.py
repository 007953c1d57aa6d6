"""Back on the host after ``make test-socketcan``: what the VM's run left replays bit for bit here.

The recording was made by `wmr run` on vcan0 inside the VM (tests/socketcan/test_wmr_on_vcan.py), by
the real CiA 402 and sensor-board drivers on SocketCAN sockets; the replay serves its frames to the
same drivers on this machine, which has no CAN at all. ``WMR_VM_OUT`` names the folder (the Makefile
sets it); without it these tests skip.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]


def _out(name: str) -> Path:
    shared = os.environ.get("WMR_VM_OUT")
    if not shared:
        pytest.skip("WMR_VM_OUT not set: `make test-socketcan` runs this after the VM")
    path = Path(shared) / name
    if not path.exists():
        pytest.fail(f"{path}: the VM's run left no such file (did tests/socketcan/test_wmr_on_vcan.py run?)")
    return path


def _wmr(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "wmr", *args], cwd=ROOT, capture_output=True, text=True, timeout=240
    )


def test_the_vcan_recording_replays_identical_on_the_host() -> None:
    rec = _out("vcan-run.mcap")
    replay = _wmr("replay", str(rec))
    assert replay.returncode == 0, replay.stdout + replay.stderr
    assert "IDENTICAL" in replay.stdout, replay.stdout
    print(replay.stdout.strip())


def test_the_vms_candump_log_decodes_on_the_host() -> None:
    """`candump -L vcan0` of the run, taken beside it in the VM, decoded by `wmr decode can`."""
    log = _out("candump.log")
    decoded = _wmr("decode", "can", str(log))
    assert decoded.returncode == 0, decoded.stderr
    assert "0 errors" in decoded.stderr, decoded.stderr
    kinds = Counter(json.loads(line)["type"] for line in decoded.stdout.splitlines())
    # The whole exchange of a run: start-up SDOs, NMT, heartbeats, RPDOs + SYNC and TPDOs, the board.
    for kind in ("Heartbeat", "Rpdo", "SyncFrame", "Tpdo1", "Tpdo2", "SensorBoard", "Sdo", "NmtCommand"):
        assert kinds[kind] > 0, (kind, kinds)
    print(dict(kinds))
