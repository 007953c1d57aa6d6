"""WitMotionImu against the WitMotion emulator over a real pty: rate, values, mounting, configuration,
silence, garbage, serial errors, and a poll that never blocks."""

from __future__ import annotations

import math
import random
import time
from collections.abc import Iterator
from dataclasses import dataclass, field

import pytest
import serial
from wmr.drivers.errors import DriverOpenError
from wmr.drivers.interfaces import Imu, ImuSample
from wmr.drivers.settings import SettingError, describe_settings
from wmr.drivers.sim.emulators.witmotion import WitMotionEmulator, matrix_to_quaternion
from wmr.drivers.sim.world import SimWorld
from wmr.drivers.witmotion import protocol as wp
from wmr.drivers.witmotion.driver import (
    MAX_POLL_BYTES,
    Mounting,
    WitMotionImu,
    WitMotionSettings,
    euler_to_matrix,
    matrix_to_euler,
    quaternion_to_matrix,
)

BIAS = 0.02  # rad/s
TICK_S = 0.002  # the loop polls at 500 Hz


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


@pytest.fixture
def world() -> SimWorld:
    """A robot turning at about 1 rad/s while driving forward."""
    w = SimWorld()
    w.reset(v_mps=0.3, w_radps=1.0)
    w.apply_torque(0.8, -0.8)
    return w


@pytest.fixture
def emulators() -> Iterator[list[WitMotionEmulator]]:
    made: list[WitMotionEmulator] = []
    yield made
    for emu in made:
        emu.stop()


@pytest.fixture
def imus() -> Iterator[list[WitMotionImu]]:
    made: list[WitMotionImu] = []
    yield made
    for imu in made:
        imu.close()


@dataclass
class Run:
    samples: list[ImuSample] = field(default_factory=list)
    truths: list[tuple[float, float]] = field(default_factory=list)  # world (yaw rate, yaw) at each
    poll_s: list[float] = field(default_factory=list)
    last_now: float = 0.0


def run(imu: WitMotionImu, seconds: float, world: SimWorld | None = None) -> Run:
    """Poll like the loop does (time.monotonic, every TICK_S); collect each new sample."""
    out = Run()
    prev = imu.latest()
    end = time.monotonic() + seconds
    while (now := time.monotonic()) < end:
        t0 = time.perf_counter()
        imu.poll(now)
        out.poll_s.append(time.perf_counter() - t0)
        out.last_now = now
        s = imu.latest()
        if s is not None and s is not prev:
            out.samples.append(s)
            if world is not None:
                with world.lock:
                    st = world.state()
                out.truths.append((st.yaw_rate_radps, st.phi_rad))
            prev = s
        time.sleep(TICK_S)
    return out


def start(
    emulators: list[WitMotionEmulator], imus: list[WitMotionImu], world: SimWorld, **kw: object
) -> tuple[WitMotionEmulator, WitMotionImu]:
    settings_kw = {k[4:]: kw.pop(k) for k in list(kw) if k.startswith("imu_")}
    emu = WitMotionEmulator(world, **kw)  # type: ignore[arg-type]
    emulators.append(emu)
    emu.start()
    imu = WitMotionImu(WitMotionSettings(port=emu.path, config_gap_s=0.01, **settings_kw))  # type: ignore[arg-type]
    imus.append(imu)
    imu.open()
    return emu, imu


# ---------------------------------------------------------------------------------------- pure parts


def test_settings_defaults_and_bounds() -> None:
    s = WitMotionSettings()
    assert (s.port, s.baudrate, s.configure_rate_hz, s.save_config) == ("/dev/wmr-imu", 115200, 0, False)
    assert (s.z_sign, s.yaw_offset_rad, s.latency_s, s.use_quaternion) == (1, 0.0, 0.0, False)
    assert s.stale_timeout_s == 0.1
    assert {i.name for i in describe_settings(WitMotionSettings)} >= {"port", "z_sign", "stale_timeout_s"}
    for bad in ({"z_sign": 0}, {"configure_rate_hz": 150}, {"port": ""}, {"baudrate": 1234},
                {"stale_timeout_s": 0.0}, {"yaw_offset_rad": 4.0}):  # fmt: skip
        with pytest.raises(SettingError):
            WitMotionSettings(**bad)  # type: ignore[arg-type]


def test_implements_imu() -> None:
    assert isinstance(WitMotionImu(WitMotionSettings()), Imu)


@pytest.mark.parametrize("z_sign", [1, -1])
def test_mounting_round_trips(z_sign: int) -> None:
    rng = random.Random(3)
    for _ in range(50):
        m = Mounting(z_sign, rng.uniform(-math.pi, math.pi))
        v = (rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-5, 5))
        assert m.to_body(*m.to_device(*v)) == pytest.approx(v, abs=1e-12)
        att = (rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-math.pi, math.pi))
        r_wd = m.device_attitude(euler_to_matrix(*att))
        assert m.body_attitude(r_wd) == pytest.approx(att, abs=1e-9)
        q = quaternion_to_matrix(*matrix_to_quaternion(r_wd))
        assert q is not None and q == pytest.approx(r_wd, abs=1e-9)


def test_mounting_upside_down_and_rotated() -> None:
    flip = Mounting(-1, 0.0)
    assert flip.to_body(0.0, 0.0, -9.8) == pytest.approx((0.0, 0.0, 9.8))  # gravity on device -z
    assert flip.to_body(0.0, 0.0, -1.0)[2] == pytest.approx(1.0)  # device -z rate = body yaw rate
    roll, pitch, _ = matrix_to_euler(flip.device_attitude(euler_to_matrix(0.0, 0.0, 0.5)))
    assert abs(roll) == pytest.approx(math.pi) and pitch == pytest.approx(0.0, abs=1e-12)
    turned = Mounting(1, math.pi / 2)  # device x = body y (left)
    assert turned.to_body(1.0, 0.0, 0.0) == pytest.approx((0.0, 1.0, 0.0), abs=1e-12)
    assert turned.body_attitude(euler_to_matrix(0.0, 0.0, 0.2)) == pytest.approx(
        (0.0, 0.0, 0.2 - math.pi / 2), abs=1e-12
    )


def test_open_error_wrapped() -> None:
    imu = WitMotionImu(WitMotionSettings(port="/dev/does-not-exist-wmr-imu"))
    with pytest.raises(DriverOpenError) as info:
        imu.open()
    assert isinstance(info.value.__cause__, serial.SerialException)
    imu.poll(1.0)  # not opened: nothing happens
    assert imu.latest() is None


# ---------------------------------------------------------------------------------------- over a pty


@pytest.mark.parametrize(
    ("z_sign", "offset", "quat"), [(1, 0.0, False), (-1, 0.7, True)], ids=["upright", "flipped-turned-quat"]
)
def test_samples_follow_the_world(
    world: SimWorld,
    emulators: list[WitMotionEmulator],
    imus: list[WitMotionImu],
    z_sign: int,
    offset: float,
    quat: bool,
) -> None:
    _, imu = start(
        emulators, imus, world, gyro_bias_radps=BIAS, z_sign=z_sign, yaw_offset_rad=offset,
        send_quaternion=quat, imu_z_sign=z_sign, imu_yaw_offset_rad=offset, imu_use_quaternion=quat,
    )  # fmt: skip
    r = run(imu, 0.6, world)
    rate = len(r.samples) / 0.6
    assert 120.0 < rate < 230.0, rate  # ~200 Hz (a loaded machine delays the emulator thread)
    assert imu.health.malformed == 0  # a partial packet at open is skipped, not malformed
    assert imu.health.errors == 0 and imu.health.timeouts == 0
    for s, (w_true, phi_true) in list(zip(r.samples, r.truths, strict=True))[5:]:
        assert s.gyro_z == pytest.approx(w_true + BIAS, abs=0.01)  # the TRUE yaw rate + bias
        assert s.gyro_x == pytest.approx(BIAS, abs=0.003) and s.gyro_y == pytest.approx(BIAS, abs=0.003)
        assert s.accel_z == pytest.approx(wp.GRAVITY_MPS2, abs=0.01)
        assert s.accel_y == pytest.approx(0.4 * w_true, abs=0.15)  # centripetal, forward ~0.3-0.5 m/s
        assert abs(s.roll_rad) < 1e-3 and abs(s.pitch_rad) < 1e-3
        # The attitude of a sample is one output period (5 ms) older than its gyro.
        # 0.06 rad: the sample is compared with the world a few ms later (~1 rad/s turn on a loaded
        # machine); a wrong sign, offset or axis mapping is off by far more.
        assert abs(_wrap(s.yaw_rad - phi_true)) < 0.06
    assert r.samples[-1].t_s <= r.last_now
    assert abs(w_true) > 0.8  # the robot did turn


def test_latency_and_nan_before_first_packets(
    world: SimWorld, emulators: list[WitMotionEmulator], imus: list[WitMotionImu]
) -> None:
    _, imu = start(emulators, imus, world, imu_latency_s=0.015)
    assert imu.latest() is None
    r = run(imu, 0.1)
    assert r.samples
    assert r.samples[-1].t_s == pytest.approx(imu.health.last_rx_s - 0.015)
    # A gyro packet alone gives a sample with nan acceleration and attitude.
    lone = WitMotionImu(WitMotionSettings(port="unused"))
    lone._opened = True
    lone._decode(5.0, wp.encode(wp.AngularRate(0.0, 0.0, 0.5, 20.0)))
    s = lone.latest()
    assert s is not None and s.gyro_z == pytest.approx(0.5, abs=1e-3)
    assert math.isnan(s.accel_x) and math.isnan(s.yaw_rad)


def test_config_write_changes_the_rate(
    world: SimWorld, emulators: list[WitMotionEmulator], imus: list[WitMotionImu]
) -> None:
    emu, imu = start(emulators, imus, world, rate_hz=10.0, imu_configure_rate_hz=100, imu_save_config=True)
    deadline = time.monotonic() + 0.5
    while emu.rate_hz != 100.0 and time.monotonic() < deadline:
        time.sleep(0.005)
    assert emu.rate_hz == 100.0
    assert [w.register for w in emu.config_writes] == [wp.REG_KEY, wp.REG_RRATE, wp.REG_SAVE]
    assert emu.saves == 1 and emu.rejected_writes == 0
    r = run(imu, 0.5)
    assert 50.0 < len(r.samples) / 0.5 < 115.0  # ~100 Hz after the rate write (a loaded machine delays it)


def test_emulator_refuses_writes_before_unlock(world: SimWorld, emulators: list[WitMotionEmulator]) -> None:
    emu = WitMotionEmulator(world, rate_hz=10.0)
    emulators.append(emu)
    emu.start()
    with serial.Serial(emu.path, 115200, timeout=0) as port:
        port.write(wp.set_rate(200))
        deadline = time.monotonic() + 0.5
        while emu.rejected_writes == 0 and time.monotonic() < deadline:
            time.sleep(0.005)
    assert emu.rejected_writes == 1 and emu.rate_hz == 10.0


def test_silence_gives_no_new_samples_then_recovers(
    world: SimWorld, emulators: list[WitMotionEmulator], imus: list[WitMotionImu]
) -> None:
    emu, imu = start(emulators, imus, world)
    assert run(imu, 0.1).samples
    emu.inject_silence(0.3)
    time.sleep(0.02)  # what was on the way arrives
    imu.poll(time.monotonic())
    frozen = imu.latest()
    assert frozen is not None
    r = run(imu, 0.2)
    assert r.samples == [] and imu.latest() is frozen
    assert r.last_now - frozen.t_s > 0.15  # what the runtime's staleness check sees
    assert imu.stale and imu.health.timeouts == 1
    r = run(imu, 0.25)
    assert len(r.samples) > 20 and not imu.stale and imu.health.timeouts == 1
    assert imu.health.errors == 0


def test_garbage_corrupt_checksums_and_split_writes_are_counted_not_fatal(
    world: SimWorld, emulators: list[WitMotionEmulator], imus: list[WitMotionImu]
) -> None:
    emu, imu = start(
        emulators, imus, world, gyro_bias_radps=BIAS, split_packets=True, corrupt_checksum_probability=0.1
    )
    emu.inject_garbage(300, seed=7)
    r = run(imu, 0.5, world)
    emu.inject_garbage(64, seed=8)
    r2 = run(imu, 0.2, world)
    assert emu.corrupted > 10 and emu.garbage_sent == 364
    assert imu.health.malformed >= emu.corrupted  # each corrupted packet is at least one DecodeError
    assert imu.decoder.resyncs > 5
    assert imu.health.errors == 0
    samples = r.samples + r2.samples
    assert len(samples) / 0.7 > 150.0  # ~ 200 Hz * (1 - 0.1) of the gyro packets survive
    for s, (w_true, _) in list(zip(samples, r.truths + r2.truths, strict=True))[5:]:
        assert s.gyro_z == pytest.approx(w_true + BIAS, abs=0.01)


def test_poll_never_blocks(
    world: SimWorld, emulators: list[WitMotionEmulator], imus: list[WitMotionImu]
) -> None:
    emu, imu = start(emulators, imus, world, split_packets=True)
    r = run(imu, 0.3)
    emu.inject_silence(1.0)
    r_silent = run(imu, 0.1)  # nothing to read: must return at once
    polls = sorted(r.poll_s + r_silent.poll_s)
    assert len(polls) > 100
    assert polls[len(polls) // 2] < 0.0005  # median
    assert polls[-1] < 0.02  # worst (a blocking read would wait for data: > 0.1 s of silence)
    assert max(r_silent.poll_s) < 0.01


def test_backlog_after_a_stall_is_capped(
    world: SimWorld, emulators: list[WitMotionEmulator], imus: list[WitMotionImu]
) -> None:
    _, imu = start(emulators, imus, world)
    run(imu, 0.05)
    time.sleep(0.4)  # a stalled loop: ~80 cycles (2.6 kB) pile up
    t0 = time.perf_counter()
    imu.poll(time.monotonic())
    took = time.perf_counter() - t0
    assert imu.dropped_bytes > 0 and imu.health.dropped > 0
    assert took < 0.02
    assert imu.decoder.pending < wp.PACKET_LEN
    before = imu.samples
    run(imu, 0.1)
    assert imu.samples - before > 10
    assert MAX_POLL_BYTES < 2600


def test_serial_error_in_poll_counted_and_reopen_throttled(
    world: SimWorld, emulators: list[WitMotionEmulator], imus: list[WitMotionImu]
) -> None:
    emu, imu = start(emulators, imus, world, imu_reopen_interval_s=10.0)
    assert run(imu, 0.05).samples
    emu.stop()  # the device disappears (USB unplugged)
    run(imu, 0.05)
    assert imu.health.errors == 1 and imu.health.last_error
    assert imu.stats()["reopens"] == 0
    imu.poll(time.monotonic() + 11.0)  # the next reopen attempt fails too: counted, not raised
    assert imu.health.errors == 2
