"""drivers/can_socket.py on this host (no CAN here: tests/socketcan/ runs it on vcan0 in a VM).

The python-can side on the virtual bus, and the socket side (SO_RCVBUF, SO_MEMINFO's drop count) on a
loopback UDP socket, which the kernel buffers and drops from exactly as it does a CAN_RAW socket's."""

from __future__ import annotations

import socket
import sys

import can
import pytest
from wmr.drivers.can_socket import CanBusOptions, ReceiveDrops, bus_socket, open_can
from wmr.drivers.transport import REAL_DEVICES

FILTERS = [{"can_id": 0x181, "can_mask": 0x7FF, "extended": False}]


def test_on_the_virtual_bus_filters_are_dropped_and_there_is_no_socket() -> None:
    opened = open_can(REAL_DEVICES, "virtual", "can-socket-test", CanBusOptions(FILTERS), owner="t")
    other = can.Bus(interface="virtual", channel="can-socket-test")
    try:
        assert not opened.filtered_below_python and opened.socket is None
        assert opened.receive_buffer_bytes == 0
        # Software filters would make recv(0) return None at a foreign frame, ending a drain early:
        # they are gone, every frame arrives and the driver sorts them.
        for cob in (0x123, 0x181):
            other.send(can.Message(arbitration_id=cob, data=b"\x00", is_extended_id=False))
        got = [opened.bus.recv(timeout=0.0), opened.bus.recv(timeout=0.0)]
        assert [m.arbitration_id for m in got if m is not None] == [0x123, 0x181]
        assert ReceiveDrops(opened.socket).poll(1.0) == 0
    finally:
        opened.bus.shutdown()
        other.shutdown()


@pytest.mark.skipif(sys.platform != "linux", reason="SO_MEMINFO is Linux's")
def test_receive_drops_counts_what_a_full_buffer_dropped() -> None:
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        rx.bind(("127.0.0.1", 0))
        rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # the kernel's minimum-ish: a few datagrams
        drops = ReceiveDrops(rx, every_s=0.1)
        assert drops.poll(0.0) == 0
        for _ in range(500):
            tx.sendto(b"x" * 16, rx.getsockname())
        assert drops.poll(0.05) == 0  # read at most every 0.1 s
        lost = drops.poll(0.2)
        rx.setblocking(False)
        kept = 0
        while True:
            try:
                rx.recv(64)
            except BlockingIOError:
                break
            kept += 1
        assert lost == 500 - kept > 0 and drops.total == lost
        assert drops.poll(0.4) == 0  # nothing new
        assert drops.poll(0.0) == 0  # a clock that went back reads at once, and finds nothing new
    finally:
        rx.close()
        tx.close()


def test_bus_socket_looks_through_a_wrapper() -> None:
    class Wrapper:
        def __init__(self, inner: object) -> None:
            self.inner = inner

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:

        class Bus:
            socket = s

        assert bus_socket(Wrapper(Bus())) is s
    assert bus_socket(Wrapper(object())) is None
