"""vcan0 works as the drivers use SocketCAN: frames cross between buses, the kernel filters, and
can-utils' candump sees what python-can sends (its log lines parse with wmr.drivers.candump)."""

from __future__ import annotations

import shutil
import subprocess
import time
from collections.abc import Callable

import can
import pytest
from wmr.drivers.candump import LoggedFrame, parse_line

Opener = Callable[..., can.BusABC]


def test_a_frame_crosses_between_two_buses_both_ways(socketcan_bus: Opener) -> None:
    a, b = socketcan_bus(), socketcan_bus()
    a.send(can.Message(arbitration_id=0x181, data=b"\x01\x02\x03", is_extended_id=False))
    got = b.recv(timeout=2.0)
    assert got is not None and got.arbitration_id == 0x181 and bytes(got.data) == b"\x01\x02\x03"
    b.send(can.Message(arbitration_id=0x1F334455, data=b"\xaa" * 8, is_extended_id=True))
    back = a.recv(timeout=2.0)
    assert back is not None and back.is_extended_id and back.arbitration_id == 0x1F334455


def test_the_kernel_filters_and_no_own_frames(socketcan_bus: Opener) -> None:
    """What the drivers rely on (docs/drivers.md): can_filters and receive_own_messages=False."""
    tx = socketcan_bus(receive_own_messages=False)
    rx = socketcan_bus(can_filters=[{"can_id": 0x281, "can_mask": 0x7FF, "extended": False}])
    for ident in (0x181, 0x281):
        tx.send(can.Message(arbitration_id=ident, data=bytes([ident & 0xFF]), is_extended_id=False))
    got = rx.recv(timeout=2.0)
    assert got is not None and got.arbitration_id == 0x281
    assert rx.recv(timeout=0.2) is None  # 0x181 was filtered out in the kernel
    assert tx.recv(timeout=0.2) is None  # nor does the sender see its own frames


def test_candump_sees_a_frame_sent_by_python_can(socketcan_bus: Opener, vcan_channel: str) -> None:
    if shutil.which("candump") is None:
        pytest.skip("no candump (can-utils)")
    bus = socketcan_bus()
    msg = can.Message(arbitration_id=0x123, data=bytes.fromhex("DEADBEEF"), is_extended_id=False)
    with subprocess.Popen(
        ["candump", "-L", "-n", "1", vcan_channel], stdout=subprocess.PIPE, text=True
    ) as dump:
        deadline = time.monotonic() + 5.0
        while dump.poll() is None and time.monotonic() < deadline:  # until candump listens
            bus.send(msg)
            time.sleep(0.05)
        if dump.poll() is None:
            dump.kill()
        out, _ = dump.communicate(timeout=5.0)
    assert dump.returncode == 0, f"candump saw no frame in 5 s: {out!r}"
    frame = parse_line(out.splitlines()[0])
    assert isinstance(frame, LoggedFrame), out
    assert (frame.channel, frame.arbitration_id, frame.data) == (vcan_channel, 0x123, bytes(msg.data))
