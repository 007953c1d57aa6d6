"""Fixtures for tests on a real SocketCAN interface, vcan0: they run where it exists, else skip.

The host's kernel here has no CAN: `make test-socketcan` runs these tests in a QEMU VM whose kernel
has vcan0 (tests/socketcan/vm/run_in_vm.py); in `make test` they skip. ``vcan_channel`` is the
channel name (or a skip); ``socketcan_bus`` opens python-can ``socketcan`` buses on it, shut down
after the test. Every test here runs under a hard timeout: on a hang the stacks are printed and
pytest exits, so a VM run ends naming the culprit, not at the runner's overall timeout.
"""

from __future__ import annotations

import contextlib
import faulthandler
import os
import socket
import sys
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import can
import pytest

CHANNEL = "vcan0"
HARD_TIMEOUT_S = 60.0  # per test; the VM's CPU is emulated, 10-20x slower than the host's


@pytest.fixture(autouse=True)
def _hard_timeout(request: pytest.FixtureRequest) -> Iterator[None]:
    """A test still running after HARD_TIMEOUT_S: its threads' stacks on the real stderr, then exit 3."""
    capman = request.config.pluginmanager.getplugin("capturemanager")
    limit_s = float(getattr(request.module, "HARD_TIMEOUT_S", HARD_TIMEOUT_S))  # a module may need more

    def expire() -> None:
        with capman.global_and_fixture_disabled() if capman else contextlib.nullcontext():
            print(f"\n{request.node.nodeid}: still running after {limit_s:.0f} s:", file=sys.stderr)
            faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
        os._exit(3)

    timer = threading.Timer(limit_s, expire)
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        timer.cancel()


def vcan_missing(channel: str = CHANNEL) -> str | None:
    """Why SocketCAN on channel cannot be used here, or None."""
    if not hasattr(socket, "AF_CAN"):
        return "no AF_CAN in this Python"
    if not (Path("/sys/class/net") / channel).exists():
        return f"no {channel} here (the host has no CAN): `make test-socketcan` runs these in a VM"
    return None


@pytest.fixture
def vcan_channel() -> str:
    reason = vcan_missing()
    if reason:
        pytest.skip(reason)
    return CHANNEL


@pytest.fixture
def socketcan_bus(vcan_channel: str) -> Iterator[Callable[..., can.BusABC]]:
    """A factory: ``socketcan_bus(**kwargs)`` opens a bus on vcan0 (kwargs go to can.Bus)."""
    buses: list[can.BusABC] = []

    def open_bus(**kwargs: Any) -> can.BusABC:
        bus = can.Bus(interface="socketcan", channel=vcan_channel, **kwargs)
        buses.append(bus)
        return bus

    yield open_bus
    for bus in buses:
        bus.shutdown()
