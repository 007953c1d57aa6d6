"""One contract suite per driver interface, run against every backend in BACKEND_CASES.

Each kind runs against its ``fake`` backend (on simulated time, polled as fast as it goes) and
against its real driver talking to the device emulator (drivers/sim/emulators/, wired as
runtime/sim/emulation.py does: CAN devices on a private python-can ``virtual`` channel, serial devices
on a pty). The emulators run in threads and advance the world on time.monotonic() themselves, so
those cases are polled in real time (every TICK_S, now_s = the monotonic clock since the set-up).

To check another backend, append a BackendCase whose ``setup`` builds it on the given SimWorld
(and starts and stops what serves it): every test of its kind then runs against it unchanged.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from typing import Any

import pytest
from wmr.drivers import registry
from wmr.drivers.cia402.settings import Cia402Settings
from wmr.drivers.interfaces import (
    Driver,
    DriverHealth,
    Imu,
    ImuSample,
    ObstacleDetector,
    PositionSensor,
    RangeSensors,
    TouchSensor,
    WheelDrives,
)
from wmr.drivers.sensorboard.driver import SensorBoardSettings
from wmr.drivers.sim.emulated import cia402_emulator
from wmr.drivers.sim.emulators.sensorboard import SensorBoardEmulator
from wmr.drivers.sim.emulators.stargazer import StarGazerEmulator
from wmr.drivers.sim.emulators.witmotion import WitMotionEmulator
from wmr.drivers.sim.world import Obstacle, SimWorld
from wmr.drivers.stargazer.driver import StarGazerSettings
from wmr.drivers.witmotion.driver import WitMotionSettings

DT = 0.001  # the loop's tick on simulated time
TICK_S = 0.002  # the loop's tick in real time (the runtime's 500 Hz)
SETTLE_S = 0.05  # real time: how long a device is given to act on a write that must change nothing
SETTLE_TIMEOUT_S = 1.0  # real time: the longest a device may take to act on a write

Setup = Callable[[SimWorld, int], contextlib.AbstractContextManager[Driver]]


@dataclass(frozen=True)
class BackendCase:
    """A backend of one kind and how a test gets it.

    ``setup(world, seed)`` is a context manager that yields the driver (built, not opened); leaving
    it closes the driver and stops whatever serves it (emulator thread, bus, pty), also when the
    test failed. ``realtime``: the device runs on its own clock (an emulator thread), so the driver
    is polled in real time; else on simulated time. ``first_sample_s``: how long after open() the
    first sample may take (a fake samples at its first poll; a device sends at its own rate, and
    what it sent before the driver opened is gone).
    """

    kind: str
    backend: str
    setup: Setup
    realtime: bool = False
    first_sample_s: float = 0.0

    def __str__(self) -> str:
        return f"{self.kind}-{self.backend}"


def _registry_case(kind: str, backend: str) -> BackendCase:
    @contextlib.contextmanager
    def setup(world: SimWorld, seed: int) -> Iterator[Driver]:
        settings = registry.settings_type(kind, backend)()
        driver = registry.create(kind, backend, settings, world=world, seed=seed)
        try:
            yield driver
        finally:
            driver.close()

    return BackendCase(kind, backend, setup)


# ---------------------------------------------------------------- emulated devices

_channels = itertools.count()


def _channel(kind: str) -> str:
    """A virtual CAN channel of this test's own (python-can's virtual buses are per channel name)."""
    return f"contract-{kind}-{os.getpid()}-{next(_channels)}"


@contextlib.contextmanager
def _cia402(world: SimWorld, seed: int) -> Iterator[Driver]:
    channel = _channel("drives")
    # Supervision as loose as runtime/sim/emulation.py's: the emulator's thread shares a loaded machine.
    s = Cia402Settings(
        interface="virtual",
        channel=channel,
        heartbeat_timeout_s=0.3,
        pdo_timeout_s=0.3,
        consumer_heartbeat_ms=300,
        startup_timeout_s=2.0,
    )
    emu = cia402_emulator(world, s, channel, seed)
    with contextlib.ExitStack() as stack:  # unwinds in reverse: the driver closes, then the emulator stops
        emu.start()
        stack.callback(emu.stop)
        driver = registry.create("drives", "cia402", s)
        stack.callback(driver.close)
        yield driver


@contextlib.contextmanager
def _stargazer(world: SimWorld, seed: int) -> Iterator[Driver]:
    # The emulator reports at once (latency 0, as runtime/sim/emulation.py sets it); quick vendor pacing
    # and ack timeout (as in test_stargazer_driver.py) keep open() short.
    s = StarGazerSettings(port="/dev/null", latency_s=0.0, byte_pause_s=0.002, ack_timeout_s=0.2)
    with contextlib.ExitStack() as stack:
        emu = StarGazerEmulator(
            world, convention=s, rate_hz=10.0, noise_xy_m=0.01, noise_yaw_rad=0.01, seed=seed
        )
        stack.callback(emu.stop)  # the pty exists from construction on
        emu.start()
        driver = registry.create("position", "stargazer", replace(s, port=emu.path))
        stack.callback(driver.close)
        yield driver


@contextlib.contextmanager
def _witmotion(world: SimWorld, seed: int) -> Iterator[Driver]:
    with contextlib.ExitStack() as stack:
        emu = WitMotionEmulator(world, rate_hz=200.0, gyro_bias_radps=0.01, gyro_noise_radps=0.002, seed=seed)
        stack.callback(emu.stop)
        emu.start()
        driver = registry.create("imu", "witmotion", WitMotionSettings(port=emu.path))
        stack.callback(driver.close)
        yield driver


def _sensorboard(kind: str) -> Setup:
    @contextlib.contextmanager
    def setup(world: SimWorld, seed: int) -> Iterator[Driver]:
        channel = _channel(kind)
        with contextlib.ExitStack() as stack:
            emu = SensorBoardEmulator(world, channel=channel, interface="virtual", seed=seed)
            stack.callback(emu.stop)
            emu.start()
            settings = SensorBoardSettings(interface="virtual", channel=channel)
            driver = registry.create(kind, "sensorboard", settings)
            stack.callback(driver.close)
            yield driver

    return setup


FIRST_SAMPLE_S = 0.5  # a device's first report after open(): a period (<= 0.1 s) and room for load

EMULATED_CASES: list[BackendCase] = [
    BackendCase("drives", "cia402", _cia402, realtime=True, first_sample_s=FIRST_SAMPLE_S),
    BackendCase("position", "stargazer", _stargazer, realtime=True, first_sample_s=FIRST_SAMPLE_S),
    BackendCase("imu", "witmotion", _witmotion, realtime=True, first_sample_s=FIRST_SAMPLE_S),
    *(
        BackendCase(kind, "sensorboard", _sensorboard(kind), realtime=True, first_sample_s=FIRST_SAMPLE_S)
        for kind in ("ranges", "obstacle", "touch")
    ),
]

BACKEND_CASES: list[BackendCase] = [
    *(_registry_case(kind, "fake") for kind in registry.known_kinds()),
    *EMULATED_CASES,
]


def _cases(kind: str | None = None) -> list[Any]:
    return [pytest.param(c, id=str(c)) for c in BACKEND_CASES if kind is None or c.kind == kind]


# ---------------------------------------------------------------- the rig: one backend, its world, its clock


class Rig:
    """A backend set up for one test, and the loop that polls it on the case's clock.

    A tick is what the runtime's loop does for the driver: ``poll(now)``, and for wheel drives
    ``write(now)`` (a CiA 402 master sends SYNC and its heartbeat there: without them the drives
    send nothing and fault). On simulated time the clock starts at 0 and moves DT a tick, as fast
    as the loop goes; in real time now is the monotonic clock since the set-up, a tick every TICK_S.
    """

    def __init__(self, case: BackendCase, world: SimWorld, driver: Driver) -> None:
        self.case = case
        self.world = world
        self.driver = driver
        self.realtime = case.realtime
        self._writes = isinstance(driver, WheelDrives)
        self._sim_next = 0.0  # simulated time of the next tick
        self._t0 = time.monotonic()

    def time(self, sim_s: float) -> float:
        """The time to hand the driver now: sim_s on simulated time, the real clock in real time."""
        return time.monotonic() - self._t0 if self.realtime else sim_s

    def _tick(self, now: float) -> None:
        self.driver.poll(now)
        if self._writes:
            self.driver.write(now)  # type: ignore[attr-defined]

    def run(self, duration_s: float) -> Iterator[float]:
        """Tick for duration_s from the rig's clock on, yielding each tick's time after the poll."""
        if not self.realtime:
            start = self._sim_next
            for k in range(round(duration_s / DT)):
                now = start + k * DT
                self._tick(now)
                self._sim_next = start + (k + 1) * DT
                yield now
            return
        end = time.monotonic() + duration_s
        while True:
            now = time.monotonic() - self._t0
            self._tick(now)
            yield now
            if time.monotonic() >= end:
                return
            time.sleep(TICK_S)

    def poll_for(self, duration_s: float) -> float:
        """Tick for duration_s; the time of the last poll."""
        last = math.nan
        for last in self.run(duration_s):  # noqa: B007 - the last value is the point
            pass
        return last

    def poll_until(self, pred: Callable[[], bool], within_s: float) -> bool:
        """Tick until pred() holds, for at most within_s after the first tick; whether it held."""
        start: float | None = None
        for now in self.run(within_s if self.realtime else within_s + DT):
            start = now if start is None else start
            if pred() or now - start >= within_s:
                break
        return pred()

    def settle(self, pred: Callable[[], bool] | None = None) -> None:
        """Let the device act on what the driver just sent.

        A fake acts within the call, so on simulated time there is nothing to wait for (and the
        clock does not move). A real device acts when its thread has read the bus: tick until
        pred() holds (at most SETTLE_TIMEOUT_S), or for SETTLE_S when nothing is to change.
        """
        if not self.realtime:
            return
        if pred is None:
            self.poll_for(SETTLE_S)
        else:
            self.poll_until(pred, SETTLE_TIMEOUT_S)


@pytest.fixture
def world() -> SimWorld:
    """A robot moving forward and turning, with obstacles ahead, aside and touching-distance close."""
    w = SimWorld(obstacles=[Obstacle(1.2, 0.0, 0.2), Obstacle(0.0, 1.5, 0.3), Obstacle(-2.0, -1.0, 0.4)])
    w.apply_torque(0.6, 0.4)
    return w


@pytest.fixture
def rig(case: BackendCase, world: SimWorld) -> Iterator[Rig]:
    """The case's backend on the world; closed and its device stopped after the test, pass or fail."""
    with case.setup(world, 0) as driver:
        yield Rig(case, world, driver)


def _sample(driver: Driver) -> Any:
    """The driver's latest sample (for a position sensor: the fix taken now, if any)."""
    if isinstance(driver, PositionSensor):
        return driver.take_fix()
    return driver.latest()  # type: ignore[attr-defined]


def _values(sample: Any) -> list[tuple[int | None, float, list[float]]]:
    """(stream, t_s, numbers that must be finite) of a sample of any kind. The stream is the sensor of
    a range reading (each sensor of a ring reports at its own time), None for the other kinds."""
    if isinstance(sample, tuple) and sample and not hasattr(sample, "_fields"):  # ranges: one per sensor
        out: list[tuple[int | None, float, list[float]]] = []
        for r in sample:
            if r is not None:
                assert not math.isnan(r.range_m) and r.range_m >= 0.0
                out.append((r.sensor, r.t_s, []))
        return out
    fields = sample._asdict()
    t = fields.pop("t_s")
    if "distance_m" in fields:  # nan when nothing detected or no distance given
        d = fields.pop("distance_m")
        assert math.isnan(d) or d >= 0.0
    if "gyro_z" in fields:
        # The attitude is nan until the IMU has sent one (drivers/interfaces.py: ImuSample), and the
        # yaw stays nan on an IMU that gives none. A WitMotion sends a cycle's rate packet before its
        # angle packet, so its first sample has no attitude yet: nan is allowed here, never inf, and
        # test_samples_are_finite_with_increasing_times checks that roll and pitch do arrive.
        for name in ("roll_rad", "pitch_rad", "yaw_rad"):
            a = fields.pop(name)
            assert math.isnan(a) or math.isfinite(a), (name, a)
    return [(None, t, [float(v) for v in fields.values()])]


def _newest(sample: Any) -> float:
    return max((t for _, t, _ in _values(sample)), default=-math.inf)


# ---------------------------------------------------------------- every interface


@pytest.mark.parametrize("case", _cases())
def test_implements_its_interface(case: BackendCase, rig: Rig) -> None:
    driver = rig.driver
    assert isinstance(driver, Driver)
    assert isinstance(driver, registry.INTERFACES[case.kind])
    assert isinstance(driver.name, str) and driver.name
    assert isinstance(driver.health, DriverHealth)


@pytest.mark.parametrize("case", _cases())
def test_health_counters_move(case: BackendCase, rig: Rig) -> None:
    driver = rig.driver
    driver.open()
    before = driver.health.messages
    last = rig.poll_for(0.5)
    assert driver.health.messages > before
    assert 0.0 <= driver.health.last_rx_s <= last
    assert driver.health.as_dict()["messages"] == driver.health.messages
    driver.close()


@pytest.mark.parametrize("case", _cases())
def test_poll_without_new_data_is_quick_and_keeps_the_sample(case: BackendCase, rig: Rig) -> None:
    driver = rig.driver
    driver.open()
    now = rig.poll_for(0.3)
    if isinstance(driver, PositionSensor):
        kept = driver.in_dead_zone
    else:
        kept = _sample(driver)
        assert kept is not None
    messages = driver.health.messages
    t = time.perf_counter()
    for _ in range(200):
        driver.poll(now)  # same instant: on simulated time nothing new can have arrived
    per_poll = (time.perf_counter() - t) / 200
    assert per_poll < 0.01  # generous: a loaded 2-core machine; a blocking poll takes 100s of ms
    # A real device keeps sending whatever the loop's clock says, so data may arrive during these
    # polls: the backend-neutral point is that a poll that decodes nothing keeps the sample as it was,
    # and one that does decode something only replaces it with a sample at least as new.
    assert rig.realtime or driver.health.messages == messages
    if driver.health.messages == messages:
        if isinstance(driver, PositionSensor):
            assert driver.in_dead_zone == kept
        else:
            assert _sample(driver) == kept
    elif not isinstance(driver, PositionSensor):
        got = _sample(driver)
        assert got is not None
        assert got == kept or _newest(got) >= _newest(kept)
    driver.close()


@pytest.mark.parametrize("case", _cases())
def test_samples_are_finite_with_increasing_times(case: BackendCase, rig: Rig) -> None:
    driver = rig.driver
    driver.open()
    times: dict[int | None, list[float]] = {}
    newest: list[float] = []
    last: Any = None
    n = 0
    for now in rig.run(1.0):
        sample = _sample(driver)
        if sample is None or sample == last:
            continue
        last = sample
        values = _values(sample)
        if not values:  # a ring none of whose sensors has reported yet
            continue
        for stream, t, numbers in values:
            assert t <= now + 1e-12
            assert all(math.isfinite(v) for v in numbers), sample
            times.setdefault(stream, []).append(t)
            n += 1
        newest.append(max(t for _, t, _ in values))
    assert n >= 2
    # Each stream's times never go back; each new sample brings something newer than the last one.
    # (A ring's sensors are separate streams: a board sends them in several frames, at different
    # times, so one sample may hold older readings of some sensors next to newer ones of others.)
    for ts in times.values():
        assert ts == sorted(ts)
    assert all(b > a for a, b in itertools.pairwise(newest))
    if isinstance(last, ImuSample):  # the attitude may be nan at first, but it arrives
        assert math.isfinite(last.roll_rad) and math.isfinite(last.pitch_rad), last
    driver.close()


# ---------------------------------------------------------------- wheel drives
#
# A fake drive applies a write at once; a CiA 402 drive at the SYNC its thread reads next, and
# reports the torque in the TPDOs that answer it. So after each write the contract gives the device
# time to act (Rig.settle: nothing on simulated time) before it looks at the world's torque.


# Drive tests: each a written-out open/activate/command/write/settle script (alike in steps, not logic).
@pytest.mark.parametrize("case", _cases("drives"))
def test_drives_ignore_commands_until_active(case: BackendCase, rig: Rig) -> None:
    drives, world = rig.driver, rig.world
    assert isinstance(drives, WheelDrives)
    drives.open()
    drives.poll(rig.time(0.0))
    assert not drives.enabled
    drives.command(2.0, -1.0)
    drives.write(rig.time(0.0))
    rig.settle()
    assert world.torque == (0.0, 0.0)
    drives.activate()
    assert drives.enabled
    assert drives.fault == ""
    drives.write(rig.time(0.001))
    rig.settle()
    assert world.torque == (0.0, 0.0)  # the command given before activate was not kept
    drives.command(2.0, -1.0)
    drives.write(rig.time(0.002))
    rig.settle(lambda: world.torque == (2.0, -1.0))
    assert world.torque == (2.0, -1.0)
    drives.poll(rig.time(0.003))

    def reported() -> bool:
        st = drives.latest()
        return st is not None and (st.tau_r_nm, st.tau_l_nm) == (2.0, -1.0)

    rig.settle(reported)
    st = drives.latest()
    assert st is not None and (st.tau_r_nm, st.tau_l_nm) == (2.0, -1.0)
    assert drives.enabled and drives.fault == ""
    drives.close()


@pytest.mark.parametrize("case", _cases("drives"))
def test_drives_deactivate_sends_zero_torque(case: BackendCase, rig: Rig) -> None:
    drives, world = rig.driver, rig.world
    assert isinstance(drives, WheelDrives)
    drives.open()
    drives.activate()
    drives.command(1.5, 1.5)
    drives.write(rig.time(0.0))
    rig.settle(lambda: world.torque == (1.5, 1.5))
    assert world.torque == (1.5, 1.5)
    drives.deactivate()
    assert world.torque == (0.0, 0.0)  # at once: deactivate() returns once the stop is done
    assert not drives.enabled
    drives.command(1.0, 1.0)
    drives.write(rig.time(0.01))
    rig.settle()
    assert world.torque == (0.0, 0.0)
    drives.activate()
    drives.write(rig.time(0.02))
    rig.settle()
    assert world.torque == (0.0, 0.0)  # the command does not survive a deactivate
    drives.command(1.0, 1.0)
    drives.write(rig.time(0.03))
    drives.close()
    assert world.torque == (0.0, 0.0)


# ---------------------------------------------------------------- position


@pytest.mark.parametrize("case", _cases("position"))
def test_take_fix_returns_each_fix_once(case: BackendCase, rig: Rig) -> None:
    sensor = rig.driver
    assert isinstance(sensor, PositionSensor)
    sensor.open()
    fixes = []
    for _ in rig.run(1.0):
        fix = sensor.take_fix()
        if fix is not None:
            fixes.append(fix)
            assert sensor.take_fix() is None
    assert len(fixes) >= 3
    assert len(set(fixes)) == len(fixes)
    assert all(b.t_s > a.t_s for a, b in itertools.pairwise(fixes))
    sensor.close()


# ---------------------------------------------------------------- the others


@pytest.mark.parametrize("case", _cases("ranges"))
def test_ranges_one_entry_per_sensor(case: BackendCase, rig: Rig) -> None:
    ranges = rig.driver
    assert isinstance(ranges, RangeSensors)
    ranges.open()
    assert len(ranges.latest()) == ranges.count
    rig.poll_for(0.2)
    got = ranges.latest()
    assert len(got) == ranges.count
    assert [r.sensor for r in got if r is not None] == list(range(ranges.count))


@pytest.mark.parametrize("case", _cases("imu") + _cases("obstacle") + _cases("touch"))
def test_nothing_before_the_first_sample(case: BackendCase, rig: Rig) -> None:
    driver = rig.driver
    assert isinstance(driver, Imu | ObstacleDetector | TouchSensor)
    assert driver.latest() is None
    driver.open()
    # A fake samples at its first poll (first_sample_s = 0: one poll at 0.0); a device reports at its
    # own rate, and what it sent before open() is gone: its first sample comes within first_sample_s.
    rig.poll_until(lambda: driver.latest() is not None, case.first_sample_s)
    assert driver.latest() is not None or case.kind == "imu"
