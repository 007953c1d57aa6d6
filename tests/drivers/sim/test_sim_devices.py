"""The simulated robot behind the fake and emulated backends, and how a config's devices are built.

drivers/sim/host.py (SimHost), drivers/sim/emulated.py (each emulated backend: the real driver
against its emulator, on a private python-can ``virtual`` bus or a real pseudo-terminal),
drivers/devices.py (build_devices) and runtime/ports.py (sim_host, robot_ports). Emulators are
threads with ptys: every test stops what it started, and ``_no_leftovers`` checks that no emulator
thread or pty is left behind.
"""

from __future__ import annotations

import dataclasses
import math
import os
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import yaml
from wmr.drivers import registry
from wmr.drivers.cia402.driver import Cia402Drives
from wmr.drivers.cia402.protocol import PowerState
from wmr.drivers.devices import Devices, build_devices
from wmr.drivers.errors import DriverConfigError
from wmr.drivers.interfaces import (
    DriverSet,
    Imu,
    ObstacleDetector,
    PositionSensor,
    RangeSensors,
    TouchSensor,
    WheelDrives,
)
from wmr.drivers.sensorboard.driver import SensorBoardObstacle, SensorBoardRanges, SensorBoardTouch
from wmr.drivers.settings import SettingError
from wmr.drivers.sim.emulated import (
    EmulatedBoardSettings,
    EmulatedDrivesSettings,
    EmulatedImuSettings,
    EmulatedStarGazerSettings,
    emulated_drives,
    emulated_imu,
    emulated_obstacle,
    emulated_ranges,
    emulated_stargazer,
    emulated_touch,
)
from wmr.drivers.sim.emulators.stargazer import StarGazerEmulator
from wmr.drivers.sim.emulators.witmotion import WitMotionEmulator
from wmr.drivers.sim.host import SimHost
from wmr.drivers.sim.world import SimWorld
from wmr.drivers.stargazer.driver import StarGazerSensor
from wmr.drivers.transport import REAL_DEVICES
from wmr.drivers.witmotion.driver import WitMotionImu
from wmr.runtime.config.runtime_config import (
    DriverConfig,
    RuntimeConfig,
    emulated_devices,
    load_config,
)
from wmr.runtime.config.tools import ConfigError
from wmr.runtime.ports import robot_ports, sim_host
from wmr.runtime.telemetry.config import TelemetryConfig

SIM_YAML = Path(__file__).resolve().parents[3] / "configs" / "sim.yaml"
EMULATOR_THREADS = ("cia402-emulator", "stargazer-emulator", "witmotion-emulator", "sensorboard-emu")
TICK_S = 0.002


def _emulator_threads() -> list[str]:
    return sorted(t.name for t in threading.enumerate() if t.name.startswith(EMULATOR_THREADS))


def _pty_fds() -> int:
    """File descriptors of this process on a pseudo-terminal (an emulator's master or slave side)."""
    n = 0
    for fd in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        if target == "/dev/ptmx" or target.startswith("/dev/pts/"):
            n += 1
    return n


def _wait_until(pred: Callable[[], bool], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():
        assert time.monotonic() < deadline, "condition not met in time"
        time.sleep(0.005)


@pytest.fixture(autouse=True)
def _no_leftovers() -> Iterator[None]:
    threads, ptys = _emulator_threads(), _pty_fds()
    yield
    assert _emulator_threads() == threads
    assert _pty_fds() == ptys


@pytest.fixture
def host() -> Iterator[SimHost]:
    h = SimHost(SimWorld())
    try:
        yield h
    finally:
        h.stop()


def _config() -> RuntimeConfig:
    """The shipped configs/sim.yaml, telemetry off."""
    return dataclasses.replace(load_config(), telemetry=TelemetryConfig())


def _write_sim_yaml(path: Path, **sim: object) -> Path:
    data = yaml.safe_load(SIM_YAML.read_text(encoding="utf-8"))
    data["sim"].update(sim)
    data["telemetry"] = {"enabled": False}
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


# ------------------------------------------------------------------ SimHost


class _Started:
    """What a start function returns: something with stop(), counting the calls."""

    def __init__(self) -> None:
        self.stops = 0

    def stop(self) -> None:
        self.stops += 1


def test_host_starts_each_emulator_once_and_shares_it(host: SimHost) -> None:
    calls: list[tuple[SimWorld, str]] = []

    def start(world: SimWorld, channel: str) -> _Started:
        calls.append((world, channel))
        time.sleep(0.01)  # a slow start: concurrent callers must still get the one emulator
        return _Started()

    got: list[object] = []
    threads = [threading.Thread(target=lambda: got.append(host.emulator("x", start))) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(calls) == 1
    assert calls[0] == (host.world, host.channel)
    assert len(got) == 4 and all(g is got[0] for g in got)
    other = host.emulator("y", start)
    assert other is not got[0] and len(calls) == 2
    assert host.emulators == {"x": got[0], "y": other}


def test_host_channels_are_private() -> None:
    a, b = SimHost(SimWorld()), SimHost(SimWorld())
    assert a.channel != b.channel
    assert str(os.getpid()) in a.channel


def test_host_stop_stops_every_emulator_once_and_is_idempotent() -> None:
    host = SimHost(SimWorld())
    try:
        sg = host.emulator("position", lambda w, ch: StarGazerEmulator(w).start())
        imu = host.emulator("imu", lambda w, ch: WitMotionEmulator(w).start())
        assert "stargazer-emulator" in _emulator_threads()
        assert "witmotion-emulator" in _emulator_threads()
        assert not sg.port.closed and not imu.port.closed
    finally:
        host.stop()
    assert host.emulators == {}
    assert "stargazer-emulator" not in _emulator_threads()
    assert "witmotion-emulator" not in _emulator_threads()
    assert sg.port.closed and imu.port.closed  # the ptys are gone: a driver sees the port vanish
    counted = _Started()
    host.emulator("z", lambda w, ch: counted)
    host.stop()
    host.stop()  # idempotent: nothing left to stop, no error
    assert counted.stops == 1


def test_fed_by_loop_without_emulators_and_not_with_one(host: SimHost) -> None:
    assert host.fed_by_loop  # fakes only: the loop advances the world
    host.emulator("position", lambda w, ch: StarGazerEmulator(w).start())
    assert not host.fed_by_loop  # an emulator advances the world on its own clock


def test_true_position_is_the_worlds_point_p() -> None:
    world = SimWorld()
    world.reset(0.4, -0.25, 0.3, 0.5, 0.0)
    host = SimHost(world)
    assert host.true_position() == pytest.approx((0.4, -0.25))
    host.advance(10.0)  # the time origin
    host.advance(10.4)
    x, y = host.true_position()
    s = world.state()
    assert (x, y) == (s.x_p_m, s.y_p_m)
    assert math.hypot(x - 0.4, y + 0.25) > 0.05  # it coasted forward at 0.5 m/s


# ------------------------------------------------------------------ emulated backends


def _tick(drives: WheelDrives, seconds: float, cmd: tuple[float, float] | None = None) -> None:
    """The loop's read and write stages on the drives, at about 500 Hz, for ``seconds``."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        now = time.monotonic()
        drives.poll(now)
        if cmd is not None:
            drives.command(*cmd)
        drives.write(now)
        time.sleep(TICK_S)


def test_emulated_drives_open_activate_and_report_wheel_feedback(host: SimHost) -> None:
    settings = EmulatedDrivesSettings(heartbeat_timeout_s=0.5, pdo_timeout_s=0.5, sdo_timeout_s=1.5)
    drives = emulated_drives(settings, host, REAL_DEVICES)
    assert isinstance(drives, Cia402Drives) and isinstance(drives, WheelDrives)
    s = drives.settings
    assert (s.interface, s.channel) == ("virtual", host.channel)  # the host's private bus
    assert (s.heartbeat_timeout_s, s.pdo_timeout_s, s.sdo_timeout_s) == (0.5, 0.5, 1.5)
    assert s.consumer_heartbeat_ms == settings.consumer_heartbeat_ms
    emu = host.emulators["drives"]
    assert emulated_drives(settings, host, REAL_DEVICES) is not drives  # a new driver ...
    assert host.emulators["drives"] is emu  # ... on the one emulator
    try:
        drives.open()
        _tick(drives, 0.05)
        assert emu.power_state(1) == emu.power_state(2) == PowerState.SWITCHED_ON
        assert not drives.enabled
        drives.activate()
        assert drives.enabled and drives.fault == ""
        assert emu.power_state(1) == emu.power_state(2) == PowerState.OPERATION_ENABLED
        _tick(drives, 0.05)
        before = drives.latest()
        assert before is not None
        _tick(drives, 0.4, (0.5, 0.5))
        assert host.world.torque[0] > 0.1 and host.world.torque[1] > 0.1  # the emulator applies it
        after = drives.latest()
        assert after is not None and drives.fault == ""
        assert after.t_s > before.t_s
        assert after.psi_r_rad > before.psi_r_rad + 0.01  # both wheels turned forward
        assert after.psi_l_rad > before.psi_l_rad + 0.01
        assert after.psi_r_dot > 0.0 and after.psi_l_dot > 0.0
        assert drives.health.messages > 0
    finally:
        drives.close()
    assert host.world.torque == (0.0, 0.0)  # close() disabled the drives


def test_emulated_stargazer_reports_the_worlds_position_over_a_pty(host: SimHost) -> None:
    host.world.reset(0.4, -0.2, 0.5)
    settings = EmulatedStarGazerSettings(rate_hz=20.0, noise_xy_m=0.0, noise_yaw_rad=0.0)
    sensor = emulated_stargazer(settings, host, REAL_DEVICES)
    assert isinstance(sensor, StarGazerSensor) and isinstance(sensor, PositionSensor)
    emu = host.emulators["position"]
    assert sensor.settings.port == emu.path and emu.path.startswith("/dev/pts/")
    assert sensor.settings.latency_s == 0.0
    try:
        sensor.open()
        sensor.activate()
        fixes = []

        def got_fix() -> bool:
            sensor.poll(time.monotonic())
            fix = sensor.take_fix()
            if fix is not None:
                fixes.append(fix)
            return bool(fixes)

        _wait_until(got_fix, 5.0)
        assert fixes[0].x_m == pytest.approx(0.4, abs=0.01)
        assert fixes[0].y_m == pytest.approx(-0.2, abs=0.01)
        assert fixes[0].yaw_rad == pytest.approx(0.5, abs=0.02)
        assert sensor.health.messages > 0
    finally:
        sensor.close()


def test_emulated_imu_streams_the_gyro_bias_of_a_standing_robot(host: SimHost) -> None:
    settings = EmulatedImuSettings(rate_hz=100.0, gyro_bias_radps=0.05, gyro_noise_radps=0.0)
    imu = emulated_imu(settings, host, REAL_DEVICES)
    assert isinstance(imu, WitMotionImu) and isinstance(imu, Imu)
    assert imu.settings.port == host.emulators["imu"].path
    try:
        imu.open()
        imu.activate()

        def sampled() -> bool:
            imu.poll(time.monotonic())
            return imu.latest() is not None and imu.health.messages >= 5

        _wait_until(sampled, 5.0)
        sample = imu.latest()
        assert sample is not None
        assert sample.gyro_z == pytest.approx(0.05, abs=0.005)  # a robot at rest: the bias alone
    finally:
        imu.close()


def test_the_three_sensor_board_kinds_share_one_emulator(host: SimHost) -> None:
    board = EmulatedBoardSettings()
    ranges = emulated_ranges(board, host, REAL_DEVICES)
    obstacle = emulated_obstacle(board, host, REAL_DEVICES)
    touch = emulated_touch(board, host, REAL_DEVICES)
    assert isinstance(ranges, SensorBoardRanges) and isinstance(ranges, RangeSensors)
    assert isinstance(obstacle, SensorBoardObstacle) and isinstance(obstacle, ObstacleDetector)
    assert isinstance(touch, SensorBoardTouch) and isinstance(touch, TouchSensor)
    assert list(host.emulators) == ["sensorboard"]  # ONE board for the three kinds
    assert [t for t in _emulator_threads() if t.startswith("sensorboard-emu")] == [
        f"sensorboard-emu-{host.channel}"
    ]
    for d in (ranges, obstacle, touch):
        assert (d.settings.interface, d.settings.channel) == ("virtual", host.channel)
    drivers = (ranges, obstacle, touch)
    try:
        for d in drivers:
            d.open()
            d.activate()

        def all_reported() -> bool:
            now = time.monotonic()
            for d in drivers:
                d.poll(now)
            return (
                all(r is not None for r in ranges.latest())
                and obstacle.latest() is not None
                and touch.latest() is not None
            )

        _wait_until(all_reported, 5.0)
        assert ranges.count == len(ranges.latest()) == 8
        assert all(r is not None and r.range_m == math.inf for r in ranges.latest())  # an empty world
        state = obstacle.latest()
        assert state is not None and not state.detected
        pressed = touch.latest()
        assert pressed is not None and not pressed.pressed
    finally:
        for d in drivers:
            d.close()


@pytest.mark.parametrize(
    ("cls", "kwargs", "message"),
    [
        (
            EmulatedDrivesSettings,
            {"heartbeat_timeout_s": 0.0},
            "heartbeat_timeout_s: expected > 0 s, got 0.0",
        ),
        (EmulatedDrivesSettings, {"pdo_timeout_s": -0.1}, "pdo_timeout_s: expected > 0 s, got -0.1"),
        (
            EmulatedDrivesSettings,
            {"consumer_heartbeat_ms": 0},
            "consumer_heartbeat_ms: expected >= 1 ms, got 0",
        ),
        (
            EmulatedDrivesSettings,
            {"consumer_heartbeat_ms": 1.5},
            "consumer_heartbeat_ms: expected an integer",
        ),
        (EmulatedDrivesSettings, {"sdo_timeout_s": math.nan}, "sdo_timeout_s: expected a finite number"),
        (EmulatedStarGazerSettings, {"rate_hz": 0.0}, "rate_hz: expected > 0 Hz, got 0.0"),
        (EmulatedStarGazerSettings, {"noise_xy_m": -0.01}, "noise_xy_m: expected >= 0 m, got -0.01"),
        (EmulatedStarGazerSettings, {"noise_yaw_rad": -1.0}, "noise_yaw_rad: expected >= 0 rad, got -1.0"),
        (EmulatedImuSettings, {"rate_hz": -200.0}, "rate_hz: expected > 0 Hz, got -200.0"),
        (EmulatedImuSettings, {"gyro_noise_radps": -0.5}, "gyro_noise_radps: expected >= 0 rad/s, got -0.5"),
        (EmulatedImuSettings, {"gyro_bias_radps": math.inf}, "gyro_bias_radps: expected a finite number"),
    ],
)
def test_emulated_settings_validate_their_bounds(cls: type, kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(SettingError) as info:
        cls(**kwargs)
    assert str(info.value).startswith(message)
    assert info.value.field == next(iter(kwargs))


def test_an_out_of_bounds_emulated_setting_in_a_config_file_names_its_key(tmp_path: Path) -> None:
    path = _write_sim_yaml(tmp_path / "bad.yaml", devices="emulated")
    data = yaml.safe_load(path.read_text(encoding="utf-8"))
    data["drivers"]["position"] = {"backend": "emulated", "settings": {"rate_hz": -5.0}}
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_config(path)
    text = str(info.value)
    assert "drivers.position.settings.rate_hz" in text and "-5" in text


# ------------------------------------------------------------------ build_devices


def test_build_devices_makes_a_driver_set_from_specs(host: SimHost) -> None:
    cfg = _config()
    devices = build_devices(cfg.drivers, sim=host)
    assert isinstance(devices, Devices) and isinstance(devices.drivers, DriverSet)
    assert devices.plant is host  # the loop sees the host as its SimulatedPlant
    d = devices.drivers
    for driver, interface in (
        (d.drives, WheelDrives),
        (d.position, PositionSensor),
        (d.imu, Imu),
        (d.ranges, RangeSensors),
        (d.obstacle, ObstacleDetector),
        (d.touch, TouchSensor),
    ):
        assert isinstance(driver, interface)
    assert host.emulators == {} and host.fed_by_loop  # fakes start no emulator
    specs = {k: v for k, v in cfg.drivers.items() if k in ("drives", "imu")}
    fewer = build_devices(specs, sim=host).drivers
    assert fewer.imu is not None and fewer.position is None and fewer.touch is None


def test_build_devices_emulated_starts_the_emulators_and_stop_stops_them(host: SimHost) -> None:
    cfg = emulated_devices(_config())
    devices = build_devices(cfg.drivers, sim=host)
    try:
        assert sorted(host.emulators) == ["drives", "imu", "position", "sensorboard"]
        assert not host.fed_by_loop
        assert isinstance(devices.drivers.drives, Cia402Drives)
        assert isinstance(devices.drivers.position, StarGazerSensor)
        assert isinstance(devices.drivers.imu, WitMotionImu)
        assert len(_emulator_threads()) == 4
    finally:
        devices.stop()
    assert host.emulators == {} and _emulator_threads() == []
    devices.stop()  # again: nothing left


def test_a_failing_backend_stops_the_emulators_already_started(host: SimHost) -> None:
    specs = {
        "drives": DriverConfig("drives", "emulated", EmulatedDrivesSettings()),
        "position": DriverConfig("position", "emulated", EmulatedStarGazerSettings()),
        "imu": DriverConfig("imu", "emulated", EmulatedStarGazerSettings()),  # the wrong settings
    }
    with pytest.raises(DriverConfigError, match="imu backend 'emulated' needs EmulatedImuSettings settings"):
        build_devices(specs, sim=host)
    assert host.emulators == {}
    assert _emulator_threads() == []
    bad_backend = {**specs, "imu": DriverConfig("imu", "nope", EmulatedImuSettings())}
    with pytest.raises(DriverConfigError, match="unknown imu backend 'nope'"):
        build_devices(bad_backend, sim=host)
    assert host.emulators == {} and _emulator_threads() == []


def test_specs_without_drives_are_a_config_error_and_stop_the_emulators(host: SimHost) -> None:
    specs = {"position": DriverConfig("position", "emulated", EmulatedStarGazerSettings())}
    try:
        with pytest.raises(DriverConfigError):
            build_devices(specs, sim=host)
        assert host.emulators == {}
    finally:
        host.stop()  # this test itself leaves nothing behind


def test_fakes_without_a_simulated_robot_are_a_clear_config_error() -> None:
    cfg = _config()
    with pytest.raises(DriverConfigError) as info:
        build_devices(cfg.drivers)
    assert str(info.value) == "drives backend 'fake' runs on the simulated world: give it a SimWorld"
    emulated = {"drives": DriverConfig("drives", "emulated", EmulatedDrivesSettings())}
    with pytest.raises(
        DriverConfigError, match="drives backend 'emulated' runs on the simulated world: give it a SimHost"
    ):
        build_devices(emulated)
    assert _emulator_threads() == []


# ------------------------------------------------------------------ runtime/ports.py


def test_sim_host_is_none_without_a_sim_section() -> None:
    cfg = _config()
    assert sim_host(dataclasses.replace(cfg, sim=None)) is None


def test_sim_host_places_the_robot_at_the_configured_initial_pose(tmp_path: Path) -> None:
    path = _write_sim_yaml(tmp_path / "placed.yaml", initial={"x_m": 0.7, "y_m": -0.3, "phi_rad": 1.0})
    cfg = load_config(path)
    host = sim_host(cfg)
    assert host is not None
    assert host.fed_by_loop and host.emulators == {}
    assert host.true_position() == pytest.approx((0.7, -0.3))
    assert host.world.state().phi_rad == pytest.approx(1.0)
    assert sim_host(cfg) is not host  # a new simulated robot each call


def test_robot_ports_build_devices_only_when_asked(host: SimHost) -> None:
    cfg = emulated_devices(_config())
    threads, ptys = _emulator_threads(), _pty_fds()
    ports = robot_ports(cfg, sim=host)
    own = robot_ports(cfg)  # its own SimHost, made when devices() is called
    assert host.emulators == {}  # nothing started, nothing opened yet
    assert _emulator_threads() == threads and _pty_fds() == ptys
    devices = ports.devices()
    try:
        assert devices.plant is host
        assert sorted(host.emulators) == ["drives", "imu", "position", "sensorboard"]
        assert _pty_fds() > ptys  # the StarGazer's and the IMU's pseudo-terminals
        assert devices.drivers.drives.health.messages == 0  # built, not opened: the loop opens them
    finally:
        devices.stop()
    other = own.devices()
    try:
        assert other.plant is not None and other.plant is not host
        assert len(_emulator_threads()) == 4
    finally:
        other.stop()
    assert _emulator_threads() == threads and _pty_fds() == ptys


def test_robot_ports_of_the_fake_robot_make_a_fed_world_per_call() -> None:
    cfg = _config()
    ports = robot_ports(cfg)
    a, b = ports.devices(), ports.devices()
    try:
        assert a.plant is not None and b.plant is not None and a.plant is not b.plant
        assert a.plant.fed_by_loop
        assert a.drivers.drives is not b.drivers.drives
    finally:
        a.stop()
        b.stop()


def test_sim_devices_emulated_in_a_file_makes_every_fake_emulated(tmp_path: Path) -> None:
    fake = load_config(_write_sim_yaml(tmp_path / "fake.yaml"))
    assert all(d.backend == "fake" for d in fake.drivers.values())
    cfg = load_config(_write_sim_yaml(tmp_path / "emulated.yaml", devices="emulated"))
    assert cfg.sim is not None and cfg.sim.devices == "emulated"
    assert set(cfg.drivers) == set(fake.drivers)
    for kind, d in cfg.drivers.items():
        assert d.backend == "emulated", kind
        assert isinstance(d.settings, registry.settings_type(kind, "emulated")), kind
        assert d.seed == fake.drivers[kind].seed, kind
    assert cfg.drivers == emulated_devices(fake).drivers  # what the file said, when it was read
    with pytest.raises(ValueError, match="a sim section"):
        emulated_devices(dataclasses.replace(fake, sim=None))
