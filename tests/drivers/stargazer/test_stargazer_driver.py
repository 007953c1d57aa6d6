"""The StarGazer driver against the emulator over a real pty: start-up handshake, parameter writes,
retries, vendor pacing, fixes of P for each layout, dead zones, silence, garbage, non-blocking poll."""

from __future__ import annotations

import itertools
import math
import resource
import time
from collections.abc import Callable, Iterator
from dataclasses import replace
from typing import Any

import pytest
import serial
from wmr.drivers.errors import DriverFault, DriverOpenError, DriverTimeout
from wmr.drivers.interfaces import PositionFix, PositionSensor
from wmr.drivers.settings import SettingError
from wmr.drivers.sim.emulators.stargazer import StarGazerEmulator
from wmr.drivers.sim.world import SimWorld
from wmr.drivers.stargazer.driver import MAX_READ, StarGazerSensor, StarGazerSettings

POSE = (1.25, -0.8, 2.4)  # where P is: x, y (m), heading (rad)
# A convention that exercises every term: swapped and signed axes, angle offset, a sensor mounted
# off P and turned, and a marker frame offset and turned in the map.
CONVENTION = dict(
    swap_xy=True, sign_x=1, sign_y=-1, sign_angle=-1, angle_offset_rad=0.3,
    sensor_x_m=0.12, sensor_y_m=-0.05, sensor_yaw_rad=math.pi / 2,
    map_x_m=1.5, map_y_m=-2.0, map_yaw_rad=0.7,
)  # fmt: skip
FAST = dict(byte_pause_s=0.002, ack_timeout_s=0.2)  # quick start-up for the tests that do not pace


@pytest.fixture
def world() -> SimWorld:
    w = SimWorld()
    w.reset(*POSE)
    return w


@pytest.fixture
def rig(world: SimWorld) -> Iterator[Callable[..., tuple[StarGazerEmulator, StarGazerSensor]]]:
    """rig(emulator kwargs..., settings=dict(...), open=True) -> (emulator, sensor); all closed after."""
    made: list[Any] = []

    def make(
        *, settings: dict[str, Any] | None = None, open: bool = True, **emu: Any
    ) -> tuple[StarGazerEmulator, StarGazerSensor]:
        cfg = StarGazerSettings(**{**CONVENTION, **FAST, **(settings or {})}, port="/dev/null")
        emulator = StarGazerEmulator(world, convention=cfg, update_delay_s=0.05, **emu).start()
        made.append(emulator)
        sensor = StarGazerSensor(replace(cfg, port=emulator.path))
        made.append(sensor)
        if open:
            sensor.open()
        return emulator, sensor

    yield make
    for thing in reversed(made):
        thing.close()


def run(sensor: StarGazerSensor, seconds: float) -> list[tuple[float, PositionFix]]:
    """Poll every millisecond for this long; (poll time, fix) for each fix taken."""
    out = []
    end = time.monotonic() + seconds
    while (now := time.monotonic()) < end:
        sensor.poll(now)
        fix = sensor.take_fix()
        if fix is not None:
            out.append((now, fix))
        time.sleep(0.001)
    return out


def until(cond: Callable[[], bool], timeout_s: float = 1.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.002)
    return cond()


def assert_at_pose(fix: PositionFix, pose: tuple[float, float, float], tol_m: float, tol_rad: float) -> None:
    assert math.hypot(fix.x_m - pose[0], fix.y_m - pose[1]) < tol_m
    assert abs(math.remainder(fix.yaw_rad - pose[2], math.tau)) < tol_rad


# ---------------------------------------------------------------- start-up


def test_start_up_sequence_and_close(rig: Callable[..., Any]) -> None:
    emulator, sensor = rig(open=False)
    time.sleep(0.15)
    assert emulator.reports_sent == 0 and not emulator.calculating  # silent until CalcStart
    sensor.open()
    as_interface: PositionSensor = sensor  # statically
    assert isinstance(as_interface, PositionSensor) and sensor.opened
    assert emulator.commands == ["#CalcStop", "@Version", "#CalcStart"]
    assert sensor.version == "2.09"
    assert emulator.calculating
    assert sensor.health.timeouts == 0 and sensor.health.malformed == 0
    sensor.activate()
    assert sensor.active
    sensor.close()
    assert not sensor.opened and not sensor.active
    assert until(lambda: not emulator.calculating)
    assert emulator.commands[-1] == "#CalcStop"
    sensor.open()  # and again
    assert emulator.calculating and emulator.commands[-1] == "#CalcStart"


def test_parameter_writes_then_set_end_and_parameter_update(rig: Callable[..., Any]) -> None:
    settings = dict(mark_type="HLD2L", height_fix="Yes", mark_height_mm=2650, mark_mode="Map")
    emulator, sensor = rig(settings=settings, open=False)
    t0 = time.monotonic()
    sensor.open()
    assert time.monotonic() - t0 >= 0.05  # waited for the flash write
    assert emulator.commands == [
        "#CalcStop", "@Version", "#MarkType|HLD2L", "#HeightFix|Yes", "#MarkHeight|2650",
        "#MarkMode|Map", "#SetEnd", "#CalcStart",
    ]  # fmt: skip
    assert emulator.updates_sent == 1
    for name, value in (
        ("MarkType", "HLD2L"),
        ("HeightFix", "Yes"),
        ("MarkHeight", "2650"),
        ("MarkMode", "Map"),
    ):
        assert emulator.committed[name] == value


def test_height_calc_waits_for_the_update(rig: Callable[..., Any]) -> None:
    emulator, _ = rig(settings=dict(run_height_calc=True))
    assert emulator.commands[-2:] == ["#HeightCalc", "#CalcStart"] and emulator.updates_sent == 1


def test_retries_when_the_sensor_ignores_the_first_commands(rig: Callable[..., Any]) -> None:
    emulator, sensor = rig(settings=dict(ack_timeout_s=0.1), open=False)
    emulator.ignore_commands(2)
    sensor.open()
    assert emulator.commands[:4] == ["#CalcStop", "#CalcStop", "#CalcStop", "@Version"]
    assert sensor.health.timeouts == 2 and emulator.calculating


def test_timeout_when_the_sensor_never_answers(rig: Callable[..., Any]) -> None:
    emulator, sensor = rig(settings=dict(ack_timeout_s=0.05, retries=2), open=False)
    emulator.ignore_commands(1000)
    with pytest.raises(DriverTimeout, match=r"CalcStop after 3 attempt"):
        sensor.open()
    assert not sensor.opened and emulator.commands == ["#CalcStop"] * 3


def test_timeout_when_the_flash_write_never_ends(rig: Callable[..., Any], world: SimWorld) -> None:
    emulator, sensor = rig(settings=dict(mark_type="HLD3S", update_timeout_s=0.2), open=False)
    emulator.update_delay_s = 5.0
    with pytest.raises(DriverTimeout, match="ParameterUpdate"):
        sensor.open()
    assert not sensor.opened


def test_version_read_is_best_effort(rig: Callable[..., Any]) -> None:
    emulator, sensor = rig(settings=dict(ack_timeout_s=0.05), open=False)
    emulator.params.pop("Version")  # an old firmware that does not answer
    sensor.open()
    assert sensor.version == "" and emulator.calculating


def test_missing_port() -> None:
    sensor = StarGazerSensor(StarGazerSettings(port="/dev/does-not-exist-stargazer"))
    with pytest.raises(DriverOpenError, match="does-not-exist"):
        sensor.open()
    sensor.poll(0.0)  # harmless when closed
    assert sensor.take_fix() is None


def test_vendor_byte_pacing(rig: Callable[..., Any]) -> None:
    pause = 0.02
    emulator, sensor = rig(settings=dict(byte_pause_s=pause, ack_timeout_s=0.5), open=False)
    sensor.open()
    sent = sum(len(c) + 2 for c in emulator.commands)  # body + STX + ETX
    assert len(emulator.byte_gaps) == sent - len(emulator.commands)
    assert [len(t) for t in emulator.frame_byte_times] == [len(c) + 2 for c in emulator.commands]
    # The emulator stamps a byte when its thread reads it: if it reads byte i-1 late (a loaded
    # machine), gap i looks short by as much as gap i-1 looks long. Such a gap is accepted when the
    # two together still span two paced gaps, and at most one gap in ten may need that.
    for times in emulator.frame_byte_times:
        gaps = [b - a for a, b in itertools.pairwise(times)]
        for i, gap in enumerate(gaps):
            compensated = i > 0 and gaps[i - 1] + gap >= 2 * 0.8 * pause
            assert gap >= 0.8 * pause or compensated, gaps
    assert sorted(emulator.byte_gaps)[len(emulator.byte_gaps) // 10] >= 0.8 * pause


# ---------------------------------------------------------------- fixes


@pytest.mark.parametrize(("layout", "markers"), [("fw209", 1), ("multi", 2), ("fw2008", 1)])
def test_fixes_are_the_pose_of_p_for_each_layout(rig: Callable[..., Any], layout: str, markers: int) -> None:
    _, sensor = rig(layout=layout, markers=markers, rate_hz=20.0)
    fixes = run(sensor, 0.32)
    assert 2 <= len(fixes) <= 8  # ~6 at 20 Hz; a loaded machine delays the emulator thread
    for now, fix in fixes:
        # two decimals of cm and degrees on the wire; the lever arm turns 0.01 deg into ~0.02 mm
        assert_at_pose(fix, POSE, 2e-4, 2e-4)
        assert fix.t_s == pytest.approx(now - sensor.settings.latency_s, abs=1e-9)
        assert fix.marker_id == 2322
    assert sensor.health.malformed == 0 and not sensor.in_dead_zone


def test_fixes_at_10_hz_within_the_noise(rig: Callable[..., Any]) -> None:
    sigma_xy, sigma_yaw = 0.01, 0.005
    _, sensor = rig(noise_xy_m=sigma_xy, noise_yaw_rad=sigma_yaw, seed=3)
    fixes = run(sensor, 1.05)
    assert 7 <= len(fixes) <= 12  # ~10 at 10 Hz
    times = [t for t, _ in fixes]
    gaps = [b - a for a, b in itertools.pairwise(times)]
    assert sum(gaps) / len(gaps) == pytest.approx(0.1, abs=0.03)
    for _, fix in fixes:
        assert_at_pose(fix, POSE, 5 * sigma_xy * math.sqrt(2), 5 * sigma_yaw)
    assert sensor.health.messages == len(fixes) and sensor.health.last_rx_s == times[-1]


def test_each_fix_is_taken_once(rig: Callable[..., Any]) -> None:
    _, sensor = rig(rate_hz=50.0)
    time.sleep(0.1)
    sensor.poll(time.monotonic())
    assert sensor.take_fix() is not None
    assert sensor.take_fix() is None


def test_height_calculation_reports_give_no_fix(rig: Callable[..., Any]) -> None:
    _, sensor = rig(mode="Z", rate_hz=50.0)
    assert run(sensor, 0.15) == []
    assert sensor.health.messages >= 4 and not sensor.in_dead_zone


# ---------------------------------------------------------------- dead zones, silence


def test_dead_zone_gives_no_fix_and_the_flag(rig: Callable[..., Any], world: SimWorld) -> None:
    emulator, sensor = rig(rate_hz=20.0, dead_zones=[(1.0, -1.0, 2.0, 0.0)])
    assert run(sensor, 0.2) == []
    assert sensor.in_dead_zone and not sensor.silent and emulator.dead_zones_sent >= 3
    with world.lock:
        world.reset(3.0, 0.5, -1.0)
    fixes = run(sensor, 0.2)
    assert fixes and not sensor.in_dead_zone
    assert_at_pose(fixes[-1][1], (3.0, 0.5, -1.0), 2e-4, 2e-4)


def test_silence_counts_as_dead_zone_after_the_timeout(rig: Callable[..., Any]) -> None:
    emulator, sensor = rig(rate_hz=20.0, settings=dict(dead_zone_timeout_s=0.2))
    assert run(sensor, 0.15) and not sensor.in_dead_zone
    emulator.inject_silence(0.45)
    run(sensor, 0.01)  # a report already on the way
    last_report = sensor.health.last_rx_s
    assert run(sensor, 0.1) == [] and not sensor.in_dead_zone  # within the timeout: not yet
    assert until(lambda: (sensor.poll(time.monotonic()), sensor.in_dead_zone)[1], 0.3)
    assert 0.2 <= time.monotonic() - last_report < 0.3
    assert sensor.silent and sensor.health.timeouts == 1 and "no report" in sensor.health.last_error
    fixes = run(sensor, 0.4)
    assert fixes and not sensor.in_dead_zone and not sensor.silent


def test_no_report_at_all_after_open(rig: Callable[..., Any]) -> None:
    emulator, sensor = rig(rate_hz=20.0, settings=dict(dead_zone_timeout_s=0.1))
    emulator.drop_probability = 1.0
    run(sensor, 0.2)
    assert sensor.in_dead_zone and sensor.silent and emulator.dropped >= 2


# ---------------------------------------------------------------- faults


def test_garbage_overlong_and_split_frames_are_counted_not_fatal(rig: Callable[..., Any]) -> None:
    emulator, sensor = rig(rate_hz=50.0)
    assert run(sensor, 0.1)
    emulator.inject_partial(10)
    emulator.inject_garbage(300, seed=7)
    emulator.inject_overlong()
    fixes = run(sensor, 0.4)
    assert len(fixes) >= 10  # 20 sent (50 Hz), a few lost with the garbage and overlong frame
    assert sensor.health.malformed == 2  # the garbage run, the overlong frame; split frames are fine
    assert "malformed" in sensor.health.last_error
    for _, fix in fixes:
        assert_at_pose(fix, POSE, 2e-4, 2e-4)


def timed_poll(sensor: StarGazerSensor) -> float:
    """How long one poll took, not counting time the thread was preempted by other work.

    Wall time is what matters (a blocking read costs no CPU); but on a loaded machine the scheduler
    may take the CPU away in the middle of a poll, which is not the poll blocking. So when the
    thread was involuntarily switched out (``ru_nivcsw``), its CPU time is returned instead;
    a voluntary switch (sleeping in a read) keeps the wall time and fails the test.
    """
    before = resource.getrusage(resource.RUSAGE_THREAD).ru_nivcsw
    wall, cpu = time.perf_counter(), time.thread_time()
    sensor.poll(time.monotonic())
    wall, cpu = time.perf_counter() - wall, time.thread_time() - cpu
    preempted = resource.getrusage(resource.RUSAGE_THREAD).ru_nivcsw != before
    return cpu if preempted else wall


def test_poll_never_blocks(rig: Callable[..., Any]) -> None:
    emulator, sensor = rig(rate_hz=200.0)
    idle = [timed_poll(sensor) for _ in range(100)]  # nothing (or one report) waiting
    # a burst waiting: 0.3 s of reports at 200 Hz and garbage
    emulator.inject_garbage(500, seed=1)
    time.sleep(0.3)
    emulator.inject_silence(1.0)  # keep the emulator quiet while we time
    time.sleep(0.01)
    assert sensor._ser is not None and sensor._ser.in_waiting > MAX_READ  # more than one poll's worth
    burst = []
    while sensor._ser.in_waiting:
        burst.append(timed_poll(sensor))
    assert 2 <= len(burst) <= 6  # at most MAX_READ bytes a poll
    assert max(burst) < 0.02, burst  # a blocking read would wait for the port: 100s of ms
    assert max(idle) < 0.02, idle
    assert sensor.take_fix() is not None and sensor.health.malformed == 1


def test_transient_serial_error_is_counted(rig: Callable[..., Any]) -> None:
    _, sensor = rig(rate_hz=50.0)
    real = sensor._ser

    class Flaky:
        @property
        def in_waiting(self) -> int:
            raise serial.SerialException("framing error")

    sensor._ser = Flaky()
    sensor.poll(time.monotonic())
    assert sensor.health.errors == 1 and "framing error" in sensor.health.last_error
    sensor._ser = real
    assert run(sensor, 0.1)


def test_port_vanishing_is_a_fault(rig: Callable[..., Any]) -> None:
    emulator, sensor = rig(rate_hz=50.0)
    assert run(sensor, 0.05) is not None
    emulator.close()
    with pytest.raises(DriverFault, match="vanished"):
        sensor.poll(time.monotonic())
    sensor.close()  # best effort, no exception


# ---------------------------------------------------------------- settings


def test_settings_are_checked() -> None:
    with pytest.raises(SettingError, match="sign_x"):
        StarGazerSettings(sign_x=2)
    with pytest.raises(SettingError, match="mark_type"):
        StarGazerSettings(mark_type="HLD9X")
    with pytest.raises(SettingError, match="byte_pause_s"):
        StarGazerSettings(byte_pause_s=-0.1)
    assert StarGazerSettings().parameter_writes() == []
    assert StarGazerSettings(mark_mode="Alone", mark_height_mm=2200).parameter_writes() == [
        ("MarkHeight", "2200"),
        ("MarkMode", "Alone"),
    ]
