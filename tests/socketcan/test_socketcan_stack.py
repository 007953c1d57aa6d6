"""What the kernel's CAN stack does that python-can's virtual bus does not, and how the drivers meet it.

Runs where a vcan0 exists (``make test-socketcan`` boots a VM for it; elsewhere every test skips).
Each test writes down one difference found (docs/drivers.md, "On a real SocketCAN stack") and
checks the driver counts it and survives. Supervision is loose: the VM is a software-emulated CPU.
"""

from __future__ import annotations

import socket
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import replace

import can
import pytest
from wmr.drivers.can_socket import CanBusOptions, ReceiveDrops, bus_socket, open_can
from wmr.drivers.cia402.driver import Cia402Drives
from wmr.drivers.cia402.protocol import PowerState as PS
from wmr.drivers.cia402.settings import Cia402Settings
from wmr.drivers.sim.emulators.cia402_drive import Cia402DriveEmulator
from wmr.drivers.sim.world import SimWorld
from wmr.drivers.transport import REAL_DEVICES

TICK_S = 0.002


def _settings(channel: str, **kw: object) -> Cia402Settings:
    base = Cia402Settings(
        interface="socketcan",
        channel=channel,
        heartbeat_timeout_s=1.0,
        pdo_timeout_s=1.0,
        consumer_heartbeat_ms=1000,
        sdo_timeout_s=1.0,
        startup_timeout_s=10.0,
    )
    return replace(base, **kw)  # type: ignore[arg-type]


class Robot:
    """Two emulated drives and the driver, both on SocketCAN sockets of one channel."""

    def __init__(self, channel: str, **kw: object) -> None:
        self.world = SimWorld()
        self.emu = Cia402DriveEmulator(self.world, interface="socketcan", channel=channel).start()
        self.drives = Cia402Drives(_settings(channel, **kw))
        self.t0 = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self.t0

    def tick(self, seconds: float, cmd: tuple[float, float] = (0.0, 0.0)) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            now = self.now()
            self.drives.poll(now)
            self.drives.command(*cmd)
            self.drives.write(now)
            time.sleep(TICK_S)

    def tick_until(
        self, pred: Callable[[], bool], timeout_s: float, cmd: tuple[float, float] = (0.0, 0.0)
    ) -> None:
        end = time.monotonic() + timeout_s
        while not pred():
            assert time.monotonic() < end, "condition not met in time"
            self.tick(TICK_S, cmd)

    def close(self) -> None:
        self.drives.close()
        self.emu.stop()


@pytest.fixture
def robot(vcan_channel: str) -> Iterator[Callable[..., Robot]]:
    made: list[Robot] = []

    def make(**kw: object) -> Robot:
        r = Robot(vcan_channel, **kw)
        made.append(r)
        r.drives.open()
        r.drives.activate()
        r.tick(0.05)
        return r

    yield make
    for r in made:
        r.close()


def _node(channel: str, **kw: object) -> can.BusABC:
    return can.Bus(interface="socketcan", channel=channel, **kw)


def _drain(bus: can.BusABC, quiet_s: float = 0.2, limit_s: float = 10.0) -> list[can.Message]:
    """What ``bus`` holds, until it is quiet for ``quiet_s`` (or ``limit_s``: a live bus never is)."""
    out: list[can.Message] = []
    end = time.monotonic() + limit_s
    while time.monotonic() < end and (msg := bus.recv(timeout=quiet_s)) is not None:
        out.append(msg)
    return out


# ---------------------------------------------------------------- the driver on the stack


def test_driver_runs_the_drives_over_socketcan(robot: Callable[..., Robot]) -> None:
    r = robot()
    assert r.drives.enabled and r.drives.fault == ""
    r.tick(0.3, (0.5, -0.5))
    assert r.world.torque == (0.5, -0.5)
    state = r.drives.latest()
    assert state is not None and state.t_s > 0.0
    assert r.drives.health.malformed == 0 and r.drives.health.dropped == 0
    r.drives.quick_stop()
    r.tick_until(lambda: r.emu.power_state(1) != PS.OPERATION_ENABLED, 2.0)
    assert r.emu.power_state(1) in (PS.QUICK_STOP_ACTIVE, PS.SWITCH_ON_DISABLED)


def test_emcy_faults_with_the_code_and_activate_recovers(robot: Callable[..., Robot]) -> None:
    r = robot()
    r.tick(0.05, (1.0, 1.0))
    r.emu.inject_emcy(0x2310, node=2)
    r.tick_until(lambda: r.drives.fault != "", 2.0)
    assert "node 2 (left)" in r.drives.fault and "EMCY 0x2310" in r.drives.fault
    assert not r.drives.enabled
    r.tick_until(lambda: r.emu.power_state(2) == PS.FAULT, 5.0)
    r.drives.activate()  # fault reset, then enable
    assert r.drives.enabled and r.drives.fault == ""


def test_heartbeat_loss_faults_and_activate_recovers(robot: Callable[..., Robot]) -> None:
    r = robot(heartbeat_timeout_s=0.5, pdo_timeout_s=5.0)
    r.tick(0.05, (1.0, 1.0))
    r.emu.inject_silence(1.5)
    r.tick_until(lambda: r.drives.fault != "", 5.0)
    assert "heartbeat lost from node" in r.drives.fault
    assert not r.drives.enabled and r.drives.health.timeouts >= 1
    time.sleep(1.5)
    r.emu.clear()
    r.tick(0.1)
    assert "heartbeat lost" in r.drives.fault  # latched, though the heartbeats are back
    r.drives.activate()
    assert r.drives.fault == "" and r.drives.enabled
    r.drives.command(1.0, 1.0)
    r.tick_until(lambda: r.world.torque[0] > 0.99 and r.world.torque[1] > 0.99, 3.0, (1.0, 1.0))


def test_own_frames_are_not_echoed_but_other_sockets_see_them(
    vcan_channel: str, robot: Callable[..., Robot]
) -> None:
    listener = _node(vcan_channel)
    try:
        r = robot()
        r.tick(0.1)
        seen = _drain(listener, 0.05, limit_s=0.5)
    finally:
        listener.shutdown()
    # The kernel loops our RPDOs and SYNCs back to every other socket of the host (local_loopback) ...
    assert any(m.arbitration_id == 0x080 for m in seen), "SYNC not seen by another socket"
    # ... but not to ours: nothing the driver sent came back as a foreign or malformed frame.
    assert r.drives.foreign_frames == 0 and r.drives.health.malformed == 0
    # python-can says is_rx = False for every one of them: the kernel flags a frame sent by any socket
    # of this host MSG_DONTROUTE, which python-can reads as "sent", not only our own socket's frames.
    assert seen and not any(m.is_rx for m in seen)


def test_kernel_filters_keep_foreign_ids_out(vcan_channel: str, robot: Callable[..., Robot]) -> None:
    r = robot()
    opened = open_can(REAL_DEVICES, "socketcan", vcan_channel, CanBusOptions(r.drives._filters()), owner="t")
    opened.bus.shutdown()
    assert opened.filtered_below_python  # python-can says the kernel filters
    other = _node(vcan_channel)
    try:
        for cob in (0x185, 0x705, 0x000, 0x123):  # another node's TPDO and heartbeat, an NMT, a stray id
            other.send(can.Message(arbitration_id=cob, data=b"\x01\x00", is_extended_id=False))
        r.tick(0.1)
    finally:
        other.shutdown()
    assert r.drives.foreign_frames == 0  # on the virtual bus these four are counted as foreign
    assert r.drives.enabled


def test_error_frames_are_counted_and_bus_off_faults(vcan_channel: str, robot: Callable[..., Robot]) -> None:
    r = robot()
    other = _node(vcan_channel)
    try:
        warn = can.Message(is_error_frame=True, arbitration_id=0x004, data=b"\x00\x08" + bytes(6))
        other.send(warn)
        r.tick_until(lambda: r.drives.health.errors >= 1, 1.0)
        assert "TX warning" in r.drives.health.last_error and r.drives.fault == ""
        other.send(can.Message(is_error_frame=True, arbitration_id=0x040, data=bytes(8)))
        r.tick_until(lambda: r.drives.fault != "", 1.0)
    finally:
        other.shutdown()
    assert r.drives.fault == "CAN bus-off" and not r.drives.enabled


def test_error_frames_off_are_not_delivered(vcan_channel: str, robot: Callable[..., Robot]) -> None:
    r = robot(error_frames=False)
    other = _node(vcan_channel)
    try:
        other.send(can.Message(is_error_frame=True, arbitration_id=0x040, data=bytes(8)))
        r.tick(0.2)
    finally:
        other.shutdown()
    assert r.drives.health.errors == 0 and r.drives.fault == ""  # CAN_RAW_ERR_FILTER 0: none arrive


def test_kernel_timestamps_are_wall_clock(vcan_channel: str) -> None:
    a, b = _node(vcan_channel), _node(vcan_channel)
    try:
        before = time.time()
        a.send(can.Message(arbitration_id=0x321, data=b"\x01", is_extended_id=False))
        msg = b.recv(timeout=2.0)
    finally:
        a.shutdown()
        b.shutdown()
    assert msg is not None
    # SO_TIMESTAMPNS: the kernel's receive time on the realtime clock (the virtual bus: time.time() at send),
    # not the loop's monotonic clock: the drivers stamp frames with the poll's time instead.
    assert before - 0.01 <= msg.timestamp <= time.time() + 0.01


# ---------------------------------------------------------------- bursts: receive buffer and ENOBUFS


def _flood(channel: str, n: int, cob: int = 0x181) -> None:
    """``n`` frames sent as fast as cansend-like code can (pacing on ENOBUFS, never dropping one)."""
    tx = _node(channel)
    try:
        for i in range(n):
            msg = can.Message(arbitration_id=cob, data=i.to_bytes(4, "little"), is_extended_id=False)
            while True:
                try:
                    tx.send(msg, timeout=1.0)
                    break
                except can.CanOperationError:
                    time.sleep(0.0005)
    finally:
        tx.shutdown()


def test_a_burst_overflows_the_default_receive_buffer_not_a_larger_one(vcan_channel: str) -> None:
    small = open_can(REAL_DEVICES, "socketcan", vcan_channel, CanBusOptions(), owner="small")
    big = open_can(
        REAL_DEVICES, "socketcan", vcan_channel, CanBusOptions(receive_buffer_bytes=4 << 20), owner="big"
    )
    try:
        assert big.receive_buffer_bytes >= 4 << 20 > small.receive_buffer_bytes > 0
        drops = ReceiveDrops(small.socket)
        _flood(vcan_channel, 2000)  # nobody reads meanwhile
        got_small, got_big = len(_drain(small.bus)), len(_drain(big.bus))
        dropped = drops.poll(1.0)
    finally:
        small.bus.shutdown()
        big.bus.shutdown()
    assert got_big == 2000
    assert got_small < 2000  # the kernel dropped the rest: python-can is not told ...
    assert dropped == 2000 - got_small  # ... the socket counts them (SO_MEMINFO)
    print(f"default SO_RCVBUF {small.receive_buffer_bytes} B held {got_small} of 2000 frames")


def test_the_driver_survives_a_flood(vcan_channel: str, robot: Callable[..., Robot]) -> None:
    """Another node floods the bus with frames of our ids, faster than a tick's bounded drain (64
    frames) takes them: the kernel drops what the socket's buffer cannot hold, the driver counts the
    malformed ones it reads, skips them, and keeps its drives running on the TPDOs that get through."""
    r = robot(heartbeat_timeout_s=5.0, pdo_timeout_s=5.0, consumer_heartbeat_ms=5000)
    r.tick(0.05, (0.3, 0.3))
    flood = threading.Thread(target=_flood, args=(vcan_channel, 3000), daemon=True)
    flood.start()  # the right drive's TPDO1 id with 4 bytes: malformed
    while flood.is_alive():
        r.tick(0.02, (0.3, 0.3))
    flood.join()
    r.tick(0.3, (0.3, 0.3))
    assert r.drives.health.malformed > 0  # counted, skipped ...
    assert r.drives.fault == "" and r.drives.enabled  # ... and the drives kept running
    assert r.world.torque == pytest.approx((0.3, 0.3), abs=0.01)


def test_the_driver_counts_what_the_kernel_dropped_while_it_stalled(
    vcan_channel: str, robot: Callable[..., Robot]
) -> None:
    """A loop stall (nobody polls) while another node bursts: the socket's buffer overflows, the
    driver counts the kernel's drops in health.dropped, and the drives run on (loose supervision)."""
    r = robot(heartbeat_timeout_s=5.0, pdo_timeout_s=5.0, consumer_heartbeat_ms=5000)
    r.tick(0.05, (0.3, 0.3))
    before = r.drives.health.dropped
    _flood(vcan_channel, 2000)  # our TPDO1 id (4 bytes: malformed): into our buffer, past it
    r.tick(0.3, (0.3, 0.3))
    lost = r.drives.health.dropped - before
    assert lost > 1000, lost  # ~280 frames fit the default buffer
    assert "CAN receive buffer full" in r.drives.health.last_error or r.drives.health.malformed > 0
    assert r.drives.fault == "" and r.drives.enabled
    print(f"stalled through 2000 frames: {lost} dropped by the kernel, counted")


def _tc(*args: str) -> None:
    done = subprocess.run(["tc", *args], timeout=10, capture_output=True, text=True)
    assert done.returncode == 0, f"tc {' '.join(args)}: {done.stderr.strip()}"


def test_enobufs_when_the_tx_queue_is_full_is_counted(vcan_channel: str, robot: Callable[..., Robot]) -> None:
    r = robot()
    sock = bus_socket(r.drives._bus)
    assert isinstance(sock, socket.socket)
    # vcan has no queue; a slow token bucket in front of it fills as a busy real bus's queue does.
    _tc("qdisc", "add", "dev", vcan_channel, "root", "tbf", "rate", "8kbit", "burst", "64", "limit", "64")
    try:
        for _ in range(200):
            r.drives.write(r.now())  # never raises
        dropped = r.drives.health.dropped
        last = r.drives.health.last_error
    finally:
        _tc("qdisc", "del", "dev", vcan_channel, "root")
    assert dropped > 0 and "errno 105" in last, last  # ENOBUFS, as can0 reports it at txqueuelen
    r.tick_until(lambda: r.drives.latest() is not None and r.drives.enabled, 2.0)
    r.tick(0.2, (0.2, 0.2))
    assert r.drives.fault == "" and r.world.torque == pytest.approx((0.2, 0.2), abs=0.01)
