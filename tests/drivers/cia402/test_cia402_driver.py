"""The CiA 402 driver against two emulated drives on python-can's in-process virtual bus.

Every test has a channel of its own; the driver runs on the real monotonic clock (its heartbeat
supervision and the emulator's must agree) at about 500 Hz, as the runtime would.
"""

from __future__ import annotations

import itertools
import math
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from typing import Any

import can
import pytest
from wmr.drivers.cia402 import protocol as p
from wmr.drivers.cia402.driver import Cia402Drives
from wmr.drivers.cia402.protocol import PowerState as PS
from wmr.drivers.cia402.settings import Cia402Settings
from wmr.drivers.errors import DriverFault, DriverTimeout
from wmr.drivers.interfaces import WheelDrives
from wmr.drivers.settings import SettingError, describe_settings
from wmr.drivers.sim.emulators.cia402_drive import Cia402DriveEmulator
from wmr.drivers.sim.world import SimWorld
from wmr.drivers.transport import TransportFactory

TICK = 0.002
_channels = itertools.count()


@dataclass
class Rig:
    world: SimWorld
    emu: Cia402DriveEmulator
    drives: Cia402Drives
    channel: str
    t0: float

    def now(self) -> float:
        return time.monotonic() - self.t0

    def tick(self, seconds: float, cmd: tuple[float, float] | None = None, *, write: bool = True) -> float:
        """Run the loop (poll, command, write) for ``seconds``; the time of the last tick."""
        end = time.monotonic() + seconds
        now = self.now()
        while time.monotonic() < end:
            now = self.now()
            self.drives.poll(now)
            if cmd is not None:
                self.drives.command(*cmd)
            if write:
                self.drives.write(now)
            time.sleep(TICK)
        return now

    def tick_until(
        self, pred: Callable[[], bool], timeout: float, cmd: tuple[float, float] | None = None
    ) -> float:
        """Tick until pred() holds; the time it took (fails after ``timeout``)."""
        start = time.monotonic()
        while not pred():
            assert time.monotonic() - start < timeout, "condition not met in time"
            self.tick(TICK, cmd)
        return time.monotonic() - start

    def bus(self) -> can.BusABC:
        """Another node on the bus (a test tool)."""
        return can.Bus(interface="virtual", channel=self.channel, receive_own_messages=False)


def wait_until(pred: Callable[[], bool], timeout: float) -> float:
    start = time.monotonic()
    while not pred():
        assert time.monotonic() - start < timeout, "condition not met in time"
        time.sleep(0.0005)
    return time.monotonic() - start


def _settings(channel: str, **kw: object) -> Cia402Settings:
    base = Cia402Settings(interface="virtual", channel=channel, startup_timeout_s=1.0)
    return replace(base, **kw)  # type: ignore[arg-type]


@pytest.fixture
def make_rig() -> Iterator[Callable[..., Rig]]:
    made: list[Rig] = []

    def make(*, open_: bool = True, active: bool = False, **kw: object) -> Rig:
        channel = f"cia402-test-{next(_channels)}"
        world = SimWorld()
        emu = Cia402DriveEmulator(world, channel=channel)
        emu.start()
        rig = Rig(world, emu, Cia402Drives(_settings(channel, **kw)), channel, time.monotonic())
        made.append(rig)
        if open_:
            rig.drives.open()
            rig.tick(0.02)
        if active:
            rig.drives.activate()
            rig.tick(0.01)
        return rig

    yield make
    for rig in made:
        rig.drives.close()
        rig.emu.stop()


# ---------------------------------------------------------------- start-up


def test_startup_maps_pdos_by_sdo_and_selects_cst(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig()
    d, emu = rig.drives, rig.emu
    assert isinstance(d, WheelDrives)
    for node in (1, 2):
        od = emu.od_value
        assert [od(node, 0x1600, i) for i in range(3)] == [2, 0x6040_0010, 0x6071_0010]
        assert [od(node, 0x1A00, i) for i in range(4)] == [3, 0x6041_0010, 0x6064_0020, 0x6077_0010]
        assert [od(node, 0x1A01, i) for i in range(2)] == [1, 0x606C_0020]
        assert od(node, 0x1400, 1) == 0x200 + node and od(node, 0x1400, 2) == 1
        assert od(node, 0x1800, 1) == 0x180 + node and od(node, 0x1800, 2) == 1
        assert od(node, 0x1801, 1) == 0x280 + node and od(node, 0x1801, 2) == 1
        assert od(node, 0x1802, 1) & p.PDO_INVALID  # the default TPDO3 was switched off
        assert od(node, 0x6060) == 10 and od(node, 0x6061) == 10
        assert od(node, 0x1017) == 20 and od(node, 0x1016, 1) == 0x7F << 16 | 100
        assert emu.nmt_state(node) == p.HB_OPERATIONAL
        assert emu.power_state(node) == PS.SWITCHED_ON
    assert not d.enabled and d.fault == ""
    assert d.latest() is not None
    assert rig.world.torque == (0.0, 0.0)
    d.activate()
    assert d.enabled and d.fault == ""
    assert emu.power_state(1) == emu.power_state(2) == PS.OPERATION_ENABLED


def test_open_resets_a_drive_left_in_fault(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig(open_=False)
    rig.emu.inject_emcy(0x3210, node=2)
    assert rig.emu.power_state(2) == PS.FAULT
    rig.drives.open()
    assert rig.emu.power_state(2) == PS.SWITCHED_ON


def test_open_fails_on_a_lasting_fault_and_on_silence(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig(open_=False, startup_timeout_s=0.3)
    rig.emu.set_fault(0x4310, node=1)
    with pytest.raises(DriverFault, match=r"node 1: fault"):
        rig.drives.open()
    assert rig.drives.latest() is None
    rig.emu.clear()
    rig.drives.open()  # the bus was shut down on failure: open() again works
    assert rig.emu.power_state(1) == PS.SWITCHED_ON
    rig.drives.close()
    rig.emu.inject_silence(5.0)
    t = time.monotonic()
    with pytest.raises(DriverTimeout, match="no boot-up"):
        rig.drives.open()
    assert time.monotonic() - t < 0.5


# ---------------------------------------------------------------- torque and feedback


def test_torque_reaches_the_world_and_the_state_follows_the_plant(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig(active=True)
    d = rig.drives
    d.command(2.0, -1.0)  # before a write nothing moves
    assert rig.world.torque == (0.0, 0.0)
    rig.tick(0.3, (2.0, -1.0))
    assert rig.world.torque == (2.0, -1.0)  # 200 and 100 per mille of 10 N m, left mirrored
    st = d.latest()
    assert st is not None
    assert (st.tau_r_nm, st.tau_l_nm) == (2.0, -1.0)
    truth = rig.world.state()
    assert st.psi_r_dot > 0.5 and st.psi_l_dot < -0.1
    assert st.psi_r_dot == pytest.approx(truth.psi_r_dot, abs=0.1)
    assert st.psi_l_dot == pytest.approx(truth.psi_l_dot, abs=0.1)
    assert st.psi_r_rad == pytest.approx(truth.psi_r_rad, abs=0.05)
    assert st.psi_l_rad == pytest.approx(truth.psi_l_rad, abs=0.05)
    assert d.health.dropped == d.health.malformed == 0 and d.fault == ""
    times = []
    for _ in range(20):
        rig.tick(TICK, (2.0, -1.0))
        s = d.latest()
        assert s is not None
        times.append(s.t_s)
    assert times == sorted(times) and len(set(times)) > 5


def test_commands_are_ignored_until_active(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig()
    rig.drives.command(2.0, 2.0)
    rig.tick(0.05, (2.0, 2.0))
    assert rig.world.torque == (0.0, 0.0)
    rig.drives.activate()
    rig.tick(0.02)
    assert rig.world.torque == (0.0, 0.0)  # the command before activate was not kept


def test_lost_pdos_are_tolerated(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig(active=True)
    rig.emu.drop_pdo_probability = 0.2
    before = rig.drives.health.messages
    rig.tick(0.2, (1.0, 1.0))
    assert rig.emu.dropped_pdos > 0
    assert rig.drives.fault == "" and rig.drives.enabled
    assert rig.drives.health.messages > before


# ---------------------------------------------------------------- faults


def test_heartbeat_loss_faults_within_the_timeout_and_activate_recovers(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig(active=True, pdo_timeout_s=0.5)
    rig.tick(0.05, (1.0, 1.0))
    rig.emu.inject_silence(0.3)
    took = rig.tick_until(lambda: rig.drives.fault != "", 0.5, (1.0, 1.0))
    assert "heartbeat lost from node" in rig.drives.fault
    assert 0.1 - 0.025 <= took <= 0.1 + 0.03  # timeout, minus one heartbeat period, plus a poll
    assert not rig.drives.enabled and rig.drives.health.timeouts >= 1
    time.sleep(0.3)
    rig.emu.clear()
    rig.tick(0.05)
    assert "heartbeat lost" in rig.drives.fault  # latched, though the heartbeats are back
    # The drive missed our heartbeat meanwhile: its fault reaction (a quick stop, held at standstill
    # for 0.3 s) ends in FAULT.
    rig.tick_until(lambda: rig.emu.power_state(1) == PS.FAULT, 1.0)
    rig.drives.activate()  # fault reset, then enable
    assert rig.drives.fault == "" and rig.drives.enabled
    rig.tick(0.05, (1.0, 1.0))
    assert rig.world.torque == (1.0, 1.0)


def test_emcy_faults_with_the_code_and_stops_both_drives(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig(active=True)
    rig.tick(0.05, (1.0, 1.0))
    assert rig.world.torque == (1.0, 1.0)
    rig.emu.inject_emcy(0x2310, node=2)
    rig.tick_until(lambda: rig.drives.fault != "", 0.1, (1.0, 1.0))
    fault = rig.drives.fault
    assert "node 2 (left)" in fault and "EMCY 0x2310" in fault and "overcurrent" in fault
    assert rig.drives.health.errors >= 1 and not rig.drives.enabled
    rig.tick(0.03, (1.0, 1.0))
    # The healthy right drive brakes with the faulted one (quick stop), the left runs its fault
    # reaction (0x605E = 2, written at start-up); both switch the power stage off at standstill.
    assert rig.emu.power_state(1) in (PS.QUICK_STOP_ACTIVE, PS.SWITCH_ON_DISABLED)
    assert rig.emu.od_value(2, 0x605E) == 2 and rig.emu.od_value(1, 0x605A) == 2
    rig.tick_until(
        lambda: rig.emu.power_state(1) == PS.SWITCH_ON_DISABLED and rig.emu.power_state(2) == PS.FAULT, 1.0
    )
    truth = rig.world.state()
    assert abs(truth.psi_r_dot) < 0.1 and abs(truth.psi_l_dot) < 0.1
    assert rig.world.torque == (0.0, 0.0)
    rig.drives.activate()
    assert rig.drives.enabled and rig.drives.fault == ""


def test_a_lasting_fault_makes_activate_fail(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig(active=True, startup_timeout_s=0.2)
    rig.emu.set_fault(0x4310, node=1)
    rig.tick_until(lambda: rig.drives.fault != "", 0.1)
    with pytest.raises(DriverFault, match="0x4310"):
        rig.drives.activate()
    assert rig.drives.fault != "" and not rig.drives.enabled
    rig.emu.clear()
    rig.drives.activate()
    assert rig.drives.enabled


def test_reset_fault_clears_a_resettable_drive_fault_and_refuses_a_lasting_one(
    make_rig: Callable[..., Rig],
) -> None:
    """The operator's reset (issue 10.1): a fault-reset edge, then *switched on*; the latched fault
    clears only when the drives get there, else the reason says why."""
    rig = make_rig(active=True, startup_timeout_s=0.3)
    rig.emu.inject_emcy(0x2310, node=1)
    rig.tick_until(lambda: rig.drives.fault != "", 0.1)
    rig.tick_until(lambda: rig.emu.power_state(1) == PS.FAULT, 1.0)  # after its fault reaction
    assert rig.drives.reset_fault(rig.now()) == ""
    assert rig.drives.fault == "" and rig.emu.power_state(1) == PS.SWITCHED_ON
    rig.drives.activate()
    rig.tick(0.03, (1.0, 1.0))
    assert rig.drives.enabled and rig.world.torque == (1.0, 1.0)
    rig.emu.set_fault(0x4310, node=2)
    rig.tick_until(lambda: rig.drives.fault != "", 0.1)
    why = rig.drives.reset_fault(rig.now())
    assert "still faulted after a fault reset" in why and "node 2 (left)" in why
    assert "0x4310" in rig.drives.fault
    rig.emu.clear()
    assert rig.drives.reset_fault(rig.now()) == "" and rig.drives.fault == ""


def test_reset_fault_waits_for_the_heartbeat_to_come_back(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig(active=True, pdo_timeout_s=0.5)
    rig.tick(0.05, (1.0, 1.0))
    rig.emu.inject_silence(0.3)
    rig.tick_until(lambda: "heartbeat lost" in rig.drives.fault, 0.5)
    assert "no heartbeat from node" in rig.drives.reset_fault(rig.now())
    time.sleep(0.3)
    rig.emu.clear()
    rig.tick(0.05)
    assert rig.drives.reset_fault(rig.now()) == ""  # heartbeats back: the drive's 0x8130 is reset too
    assert rig.emu.power_state(1) == PS.SWITCHED_ON and rig.drives.fault == ""


def test_quick_stop_brakes_both_wheels_on_the_drives_ramp(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig(active=True)
    rig.tick(0.3, (3.0, 3.0))
    before = rig.world.state()
    assert before.psi_r_dot > 1.0 and before.psi_l_dot > 1.0
    rig.drives.quick_stop()
    assert not rig.drives.enabled
    rig.tick_until(
        lambda: rig.emu.power_state(1) == PS.SWITCH_ON_DISABLED == rig.emu.power_state(2), 1.0, (3.0, 3.0)
    )
    after = rig.world.state()
    assert abs(after.psi_r_dot) < 0.1 and abs(after.psi_l_dot) < 0.1 and rig.world.torque == (0.0, 0.0)
    assert rig.drives.fault == ""


def test_statusword_fault_without_emcy(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig(active=True)
    other = rig.bus()
    try:  # a tool switches the drive off behind our back (SDO controlword = disable voltage)
        other.send(
            can.Message(
                arbitration_id=0x601, data=p.sdo_download(1, 0x6040, 0, 0, 2).data, is_extended_id=False
            )
        )
        rig.tick_until(lambda: rig.drives.fault != "", 0.1)
    finally:
        other.shutdown()
    assert "node 1 (right) left operation enabled: switch on disabled" in rig.drives.fault


def test_garbage_is_counted_not_fatal(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig(active=True)
    rig.emu.inject_garbage(12)
    other = rig.bus()
    try:
        for cob in (0x185, 0x705, 0x000):  # another node's TPDO and heartbeat, an NMT: not ours
            other.send(can.Message(arbitration_id=cob, data=b"\x01\x00", is_extended_id=False))
        rig.tick(0.05, (0.5, 0.5))
    finally:
        other.shutdown()
    assert rig.drives.health.malformed == 12
    assert rig.drives.foreign_frames >= 3
    assert rig.drives.fault == "" and rig.drives.enabled
    assert rig.world.torque == (0.5, 0.5)


def test_bus_errors_counted_and_bus_off_faults(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig(active=True)
    other = rig.bus()
    try:
        warn = can.Message(is_error_frame=True, arbitration_id=p.ERR_CONTROLLER, data=b"\x00\x08" + bytes(6))
        other.send(warn)
        rig.tick(0.02)
        assert rig.drives.health.errors == 1 and "TX warning" in rig.drives.health.last_error
        assert rig.drives.fault == ""
        other.send(can.Message(is_error_frame=True, arbitration_id=0x40, data=bytes(8)))
        rig.tick_until(lambda: rig.drives.fault != "", 0.1)
    finally:
        other.shutdown()
    assert rig.drives.fault == "CAN bus-off" and not rig.drives.enabled


def test_enobufs_is_counted_as_dropped(make_rig: Callable[..., Rig], monkeypatch: pytest.MonkeyPatch) -> None:
    rig = make_rig(active=True)
    bus = rig.drives._bus
    assert bus is not None

    def full(msg: can.Message, timeout: float | None = None) -> None:
        raise can.CanOperationError("Failed to transmit: No buffer space available", error_code=105)

    monkeypatch.setattr(bus, "send", full)
    for _ in range(5):
        rig.drives.write(rig.now())  # never raises
    assert rig.drives.health.dropped >= 15  # 2 RPDO1 + SYNC per write
    assert "errno 105" in rig.drives.health.last_error
    monkeypatch.undo()
    rig.tick(0.03, (0.5, 0.5))
    assert rig.drives.fault == "" and rig.world.torque == (0.5, 0.5)


def test_runtime_death_makes_the_drive_fault_and_drop_torque(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig(active=True)
    last = rig.tick(0.05, (2.0, -1.0))
    assert rig.world.torque == (2.0, -1.0)
    t_last = time.monotonic()  # the runtime dies: no write (SYNC, heartbeat) any more
    # The drive misses our heartbeat (0x1016, 100 ms) and runs its fault reaction on its own: the
    # quick stop ramp (0x605E = 2), then FAULT with the power stage off at standstill.
    took = wait_until(lambda: rig.emu.power_state(1) in (PS.FAULT_REACTION_ACTIVE, PS.FAULT), 0.3)
    assert took <= 0.1 + 0.01 and time.monotonic() - t_last >= 0.1 - 0.025
    wait_until(lambda: rig.emu.power_state(1) == PS.FAULT and rig.world.torque == (0.0, 0.0), 1.0)
    truth = rig.world.state()
    assert abs(truth.psi_r_dot) < 0.1 and abs(truth.psi_l_dot) < 0.1  # braked, not coasting
    assert (1, 0x8130) in rig.emu.emcy_log and (2, 0x8130) in rig.emu.emcy_log
    rig.drives.poll(last + 0.12)
    assert "0x8130" in rig.drives.fault


@pytest.mark.parametrize(
    ("mode", "stopped"), [("disable", PS.SWITCH_ON_DISABLED), ("quick_stop", PS.QUICK_STOP_ACTIVE)]
)
def test_deactivate_gives_zero_torque_and_disabled(
    make_rig: Callable[..., Rig], mode: str, stopped: PS
) -> None:
    rig = make_rig(active=True, stop_mode=mode)
    rig.tick(0.05, (1.5, 1.5))
    assert rig.world.torque == (1.5, 1.5)
    rig.drives.deactivate()
    assert rig.world.torque == (0.0, 0.0)
    assert not rig.drives.enabled
    assert rig.emu.power_state(1) == rig.emu.power_state(2) == stopped
    # Quick stop option code 2: held at standstill for 0.3 s, then switch on disabled, torque off.
    rig.tick_until(lambda: rig.emu.power_state(1) == PS.SWITCH_ON_DISABLED, 1.0, (1.0, 1.0))
    rig.tick(0.02, (1.0, 1.0))
    assert rig.world.torque == (0.0, 0.0) and rig.drives.fault == ""
    rig.drives.activate()
    rig.tick(0.02)
    assert rig.world.torque == (0.0, 0.0)  # the command does not survive a deactivate
    rig.tick(0.03, (1.0, 1.0))
    assert rig.world.torque == (1.0, 1.0)


def test_close_leaves_the_drives_pre_operational_and_quiet(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig(active=True)
    rig.tick(0.03, (1.0, 1.0))
    rig.drives.close()
    assert rig.world.torque == (0.0, 0.0)
    wait_until(lambda: all(rig.emu.nmt_state(n) == p.HB_PRE_OPERATIONAL for n in (1, 2)), 0.1)
    assert rig.emu.od_value(1, 0x1016, 1) == rig.emu.od_value(2, 0x1016, 1) == 0
    time.sleep(0.15)  # longer than the consumer time: no heartbeat fault after an orderly close
    assert rig.emu.power_state(1) != PS.FAULT and rig.emu.emcy_log == []
    rig.drives.poll(1.0)
    rig.drives.write(1.0)  # closed: nothing happens, nothing raises


def test_a_rebooted_drive_is_reconfigured_by_activate(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig(active=True)
    other = rig.bus()
    try:
        other.send(
            can.Message(arbitration_id=0x000, data=p.nmt(p.NMT_RESET_NODE, 2).data, is_extended_id=False)
        )
        rig.tick_until(lambda: rig.drives.fault != "", 0.1)
    finally:
        other.shutdown()
    assert "node 2 (left) reset" in rig.drives.fault
    assert rig.emu.od_value(2, 0x1A00, 0) == 1  # its mapping is back to the default
    rig.drives.activate()
    assert rig.drives.enabled and rig.emu.od_value(2, 0x1A00, 0) == 3 and rig.emu.od_value(2, 0x6060) == 10
    rig.tick(0.03, (1.0, 1.0))
    assert rig.world.torque == (1.0, 1.0) and rig.drives.fault == ""


# ---------------------------------------------------------------- a clock that only waiting moves


class _WaitedBus(can.BusABC):
    """The test's bus; once the clock is frozen, a receive that finds nothing moves the clock on by
    exactly the time it was asked to wait, as a capture replay's clock (runtime/record) does."""

    def __init__(self, inner: can.BusABC, clock: _WaitedClock) -> None:
        super().__init__(channel="waited")
        self._inner, self._clock = inner, clock

    def recv(self, timeout: float | None = None) -> can.Message | None:
        t = self._clock.t
        if t is None:
            return self._inner.recv(timeout)
        msg = self._inner.recv(0.0)
        if msg is None and timeout:
            self._clock.t = t + timeout
        return msg

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._inner.send(msg, timeout)

    def shutdown(self) -> None:
        self._inner.shutdown()
        super().shutdown()


class _WaitedClock(TransportFactory):
    """The real clock until ``freeze()``, then one at 1.0 s that only the driver's waits move: with
    binary fractions near 1 s every wait ends exactly at its deadline, and nothing else moves it."""

    def __init__(self) -> None:
        self.t: float | None = None

    def freeze(self) -> None:
        self.t = 1.0

    def open_can_bus(self, interface: str, channel: str, *, owner: str = "", **kwargs: Any) -> can.BusABC:
        return _WaitedBus(super().open_can_bus(interface, channel, owner=owner, **kwargs), self)

    def monotonic(self) -> float:
        return time.monotonic() if self.t is None else self.t

    def sleep(self, seconds: float) -> None:
        if self.t is None:
            time.sleep(seconds)
        else:
            self.t += seconds


@pytest.mark.parametrize("phase", ["deactivate", "activate", "reset_fault"])
def test_a_wait_whose_clock_lands_on_its_deadline_ends(phase: str) -> None:
    """A state-machine wait on silent drives ends at its deadline on a clock that only its own
    waits move (a capture replay): landing exactly on the deadline is a timeout, not one more cycle
    that neither waits nor times out (which spun for ever in a capture replay's shutdown)."""
    channel = f"cia402-test-{next(_channels)}"
    world = SimWorld()
    emu = Cia402DriveEmulator(world, channel=channel).start()
    clock = _WaitedClock()
    drives = Cia402Drives(_settings(channel, stop_mode="disable"), transports=clock)
    got: list[object] = []
    thread: threading.Thread | None = None

    def blocking() -> None:
        try:
            if phase == "deactivate":
                drives.deactivate()
                got.append(drives.health.last_error)
            elif phase == "activate":
                drives.activate()
            else:
                got.append(drives.reset_fault(last))
        except DriverTimeout as exc:
            got.append(exc)

    try:
        drives.open()
        last = 0.0
        if phase != "activate":
            drives.activate()
        if phase == "reset_fault":
            emu.set_fault(0x4310, node=1)
            deadline = time.monotonic() + 1.0
            while drives.fault == "" and time.monotonic() < deadline:
                last = time.monotonic()
                drives.poll(last)
                drives.write(last)
                time.sleep(TICK)
            assert "0x4310" in drives.fault
        emu.inject_silence(60.0)  # no answer any more
        time.sleep(0.02)
        clock.freeze()
        thread = threading.Thread(target=blocking, daemon=True)
        thread.start()
        thread.join(timeout=10.0)
        assert not thread.is_alive(), f"{phase} never returned: its wait spun at its deadline"
        assert clock.t is not None and clock.t > 1.0
        (result,) = got
        if phase == "deactivate":
            assert result == "deactivate: the drives did not confirm the stop"
        elif phase == "activate":
            assert isinstance(result, DriverTimeout) and "did not reach operation enabled" in str(result)
        else:
            assert isinstance(result, str) and result.startswith("still faulted after a fault reset")
    finally:
        if thread is None or not thread.is_alive():  # (a spinning one still holds the driver)
            drives.close()
        emu.stop()


# ---------------------------------------------------------------- settings


def test_settings_are_checked() -> None:
    names = [info.name for info in describe_settings(Cia402Settings)]
    assert names[:3] == ["interface", "channel", "bitrate"] and "stop_mode" in names
    with pytest.raises(SettingError, match="node ids"):
        Cia402Settings(left_node_id=1)
    with pytest.raises(SettingError, match="consumer_heartbeat_ms"):
        Cia402Settings(consumer_heartbeat_ms=30)
    with pytest.raises(SettingError, match="heartbeat_timeout_s"):
        Cia402Settings(heartbeat_timeout_s=0.03)
    with pytest.raises(SettingError, match="bitrate"):
        Cia402Settings(bitrate=300_000)
    with pytest.raises(SettingError, match="stop_mode"):
        Cia402Settings(stop_mode="coast")
    assert Cia402Settings(consumer_heartbeat_ms=0).consumer_heartbeat_ms == 0
    assert math.isclose(p.bus_load(500, Cia402Settings().bitrate, 2), 0.3525)
