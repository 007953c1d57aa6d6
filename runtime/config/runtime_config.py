"""The runtime's configuration: YAML -> one typed, frozen object per component, checked before start.

Top-level sections (docs/configuration.md documents every key):
robot_id, robot, loop, trajectory, controller, estimator, drivers, sim, safety, systemd.
Inconsistent settings are rejected here too: an observer unstable at the loop rate, a fake driver
without a ``sim`` section to feed it, a CAN bus loaded over 80 % at this rate and bitrate, and a
timeout shorter than two periods of what it watches (``check_stream_timeouts``).
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from wmr.control.estimator import EstimatorSettings
from wmr.control.params import PlantParams, RobotParams
from wmr.control.types import SlipProfile, Trajectory
from wmr.drivers import registry
from wmr.drivers.errors import DriverConfigError
from wmr.drivers.settings import describe_setting, setting, subsection
from wmr.runtime.config.controller import ControllerConfig, check_observer_rate, parse_controller, parse_robot
from wmr.runtime.config.paths import PathsConfig
from wmr.runtime.config.plant import SIM_INITIAL, parse_plant
from wmr.runtime.config.profiles import parse_slip, parse_trajectory
from wmr.runtime.config.sections import build, build_settings, read_key
from wmr.runtime.config.tools import ConfigError, Section, load_checked
from wmr.runtime.loop.realtime import RealtimeConfig
from wmr.runtime.safety import SafetyConfig
from wmr.runtime.telemetry.config import TelemetryConfig, parse_telemetry

DRIVER_KINDS = registry.KINDS
TOP_LEVEL_KEYS = (
    "telemetry",
    "robot_id",
    "robot",
    "loop",
    "trajectory",
    "controller",
    "estimator",
    "drivers",
    "sim",
    "safety",
    "systemd",
    "paths",
)
ROBOT_ID = re.compile(r"[A-Za-z0-9_-]{1,64}")  # a robot id: also the cli's (runtime/cli/arguments.py)


def _robot_id(sec: Section, name: str, default: str) -> str:
    value = sec.get_str(name, default)
    if not ROBOT_ID.fullmatch(value):
        raise ConfigError(
            sec.key_path(name),
            f"expected 1-64 letters, digits, '-' or '_' (a zenoh key chunk), got {value!r}",
        )
    return value


@dataclass(frozen=True, slots=True)
class RobotIdentity:
    """``robot_id`` (top level)."""

    robot_id: str = setting("wmr", parse=_robot_id, doc="the robot's name in its zenoh keys and locks")


def _absolute_dir(sec: Section, name: str, default: str) -> str:
    value = sec.get_str(name, default)
    if value and not value.startswith("/"):
        raise ConfigError(sec.key_path(name), f"expected an absolute directory, got {value[:80]!r}")
    return value


@dataclass(frozen=True, slots=True)
class LoopConfig:
    """``loop`` (declared once: wmr.runtime.config.sections reads it in this order)."""

    rate_hz: float = setting(500.0, unit="Hz", min=10.0, max=2000.0)
    realtime: RealtimeConfig = subsection(RealtimeConfig)
    dt_clamp_factor: float = setting(
        3.0, min=1.0, max=100.0, doc="measured dt is clamped to [period / factor, period * factor]"
    )
    overrun_warn_interval_s: float = setting(1.0, unit="s", gt=0.0)
    status_interval_s: float = setting(0.2, unit="s", gt=0.0)
    startup_timeout_s: float = setting(
        3.0, unit="s", gt=0.0, max=120.0, doc="drivers up and a first position fix before READY"
    )
    autostart: bool = setting(
        False, doc="send the supervisor a start once ready (simulation); the robot waits for an operator"
    )
    lock_dir: str = setting(
        "",
        parse=_absolute_dir,
        doc='where `wmr run` takes its robot and device locks; "" = auto (runtime/loop/locks.py)',
    )

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz


@dataclass(frozen=True, slots=True)
class DriverConfig:
    """``drivers.<kind>``: ``backend``, ``seed`` and ``settings`` (the backend's settings class)."""

    kind: str
    backend: str  # one of registry.known_backends(kind), required
    settings: Any
    seed: int = setting(
        0,
        min=0,
        doc="seed of a fake driver's random numbers (noise, dropouts, outliers); ignored by the others",
    )


@dataclass(frozen=True, slots=True)
class SimConfig:
    """The simulated robot that fake drivers (or, with devices = "emulated", device emulators) are fed from."""

    slip: SlipProfile
    plant: PlantParams  # sim.plant: the true robot, its load and its floor
    initial_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    initial_velocity: tuple[float, float] = (0.0, 0.0)
    devices: str = setting(
        "fake",
        choices=("fake", "emulated"),
        doc='"fake": drivers read the plant; "emulated": real drivers talk to device emulators',
    )
    can_interface: str = setting(
        "virtual",
        doc="python-can interface of the emulated drives and sensor board (socketcan: on the kernel's "
        "CAN stack, e.g. vcan0)",
    )
    can_channel: str = setting(
        "", doc="their CAN channel; empty = a private in-process bus (with can_interface virtual)"
    )


@dataclass(frozen=True, slots=True)
class SystemdConfig:
    watchdog: bool = setting(True)
    status_interval_s: float = setting(1.0, unit="s", gt=0.0)
    max_overrun_streak: int = setting(
        50, min=1, doc="consecutive overruns after which the loop counts as unhealthy"
    )


@dataclass(frozen=True, slots=True)
class RuntimeConfig:
    robot_id: str
    model: RobotParams
    loop: LoopConfig
    trajectory: Trajectory
    trajectory_kind: str
    controller: ControllerConfig
    estimator: EstimatorSettings
    drivers: dict[str, DriverConfig]
    sim: SimConfig | None
    safety: SafetyConfig
    systemd: SystemdConfig
    source: str
    telemetry: TelemetryConfig = field(default_factory=TelemetryConfig)
    paths: PathsConfig = field(default_factory=PathsConfig)

    def summary(self) -> dict[str, object]:
        return {
            "robot_id": self.robot_id,
            "source": self.source,
            "rate_hz": self.loop.rate_hz,
            "controller": self.controller.kind,
            "trajectory": self.trajectory_kind,
            "drivers": {k: d.backend for k, d in self.drivers.items()},
            "simulated": self.sim is not None,
        }


def default_config_path() -> Path:
    return Path(str(importlib.resources.files("wmr.configs"))) / "sim.yaml"


def load_config(path: Path | None = None) -> RuntimeConfig:
    return load_checked(path if path is not None else default_config_path(), parse_config)


#: A timeout must span this many periods of what it watches: one late or lost sample (or one
#: late tick) must not trip it. The drives' own heartbeat checks use the same rule.
MIN_TIMEOUT_PERIODS = 2.0
STREAM_KINDS = registry.KINDS


def _sample_rate(kind: str, d: DriverConfig) -> tuple[str, float] | None:
    """(key, Hz) of a driver's configured sample rate, when the configuration sets one."""
    for name in ("rate_hz", "configure_rate_hz"):  # fakes; the WitMotion's rate register
        value = getattr(d.settings, name, None)
        if isinstance(value, int | float) and not isinstance(value, bool) and value > 0:
            return f"drivers.{kind}.settings.{name}", float(value)
    return None


def _require_periods(timeout_key: str, timeout_s: float, periods: list[tuple[str, float, str]]) -> None:
    """``periods``: (key, period in s, how the key's value reads); the longest one is named."""
    key, period, shown = max(periods, key=lambda p: p[1])
    if timeout_s < MIN_TIMEOUT_PERIODS * period * (1.0 - 1e-9):
        raise ConfigError(
            key,
            f"{shown} (period {period:g} s) is too slow for {timeout_key} = {timeout_s:g} s "
            f"(a timeout must span >= {MIN_TIMEOUT_PERIODS:g} periods)",
        )


def check_stream_timeouts(
    period_s: float, period_key: str, drivers: dict[str, DriverConfig], safety: SafetyConfig
) -> None:
    """Every stream timeout spans MIN_TIMEOUT_PERIODS sample periods, a sample being seen no more
    often than once a loop tick: the supervisor's ``safety.<kind>_timeout_s`` against the sensor's
    rate and the loop period, and the real drivers' own timeouts likewise."""
    loop = (
        period_key,
        period_s,
        f"{1.0 / period_s:g} Hz" if period_key.endswith("_hz") else f"{period_s:g} s",
    )
    for kind in STREAM_KINDS:
        d = drivers.get(kind)
        if d is None:
            continue
        periods = [loop]
        rate = _sample_rate(kind, d)
        if rate is not None:
            periods.append((rate[0], 1.0 / rate[1], f"{rate[1]:g} Hz"))
        timeout = float(getattr(safety, f"{kind}_timeout_s"))
        _require_periods(f"safety.{kind}_timeout_s", timeout, periods)
        s = d.settings
        own = f"drivers.{kind}.settings"
        if d.backend == "witmotion":
            _require_periods(f"{own}.stale_timeout_s", s.stale_timeout_s, periods)
        elif d.backend == "sensorboard":
            _require_periods(f"{own}.board_timeout_s", s.board_timeout_s, periods)
        elif d.backend == "cia402":
            # One TPDO per SYNC, one SYNC per tick; our heartbeat goes out from the tick as well.
            _require_periods(f"{own}.pdo_timeout_s", s.pdo_timeout_s, periods)
            hb = (
                f"{own}.producer_heartbeat_ms",
                s.producer_heartbeat_ms / 1000.0,
                f"{s.producer_heartbeat_ms} ms",
            )
            _require_periods(f"{own}.heartbeat_timeout_s", s.heartbeat_timeout_s, [*periods, hb])
            if s.consumer_heartbeat_ms:
                consumer = s.consumer_heartbeat_ms / 1000.0
                _require_periods(f"{own}.consumer_heartbeat_ms ({consumer:g} s)", consumer, [*periods, hb])


_ROBOT_ID_KEY = describe_setting(RobotIdentity, "robot_id")
_SEED = describe_setting(DriverConfig, "seed")
_DEVICES = describe_setting(SimConfig, "devices")
_CAN_INTERFACE = describe_setting(SimConfig, "can_interface")
_CAN_CHANNEL = describe_setting(SimConfig, "can_channel")


def _parse_drivers(sec: Section) -> dict[str, DriverConfig]:
    out: dict[str, DriverConfig] = {}
    for kind in DRIVER_KINDS:
        if not sec.has(kind):
            if kind == "drives":
                raise ConfigError(sec.key_path(kind), "is required (the wheel drives)")
            sec.raw(kind, None)
            continue
        d = sec.section(kind)
        backend = d.get_str("backend", choices=registry.known_backends(kind))
        seed = read_key(d, _SEED)
        try:
            settings_cls = registry.settings_type(kind, backend)
        except DriverConfigError as exc:
            raise ConfigError(d.key_path("backend"), str(exc)) from None
        settings: object = build_settings(settings_cls, d.section("settings"))
        if backend == "sensorboard":
            # Building the driver (no bus opened) checks the signal mapping against the DBC file.
            try:
                registry.create(kind, backend, settings)
            except DriverConfigError as exc:
                raise ConfigError(d.key_path("settings"), str(exc)) from None
        d.finish()
        out[kind] = DriverConfig(kind, backend, settings, seed)
    sec.finish()
    return out


def _parse_sim(sec: Section, model: RobotParams, base_dir: Path) -> SimConfig:
    devices = read_key(sec, _DEVICES)
    slip = parse_slip(sec.section("slip"), base_dir)
    physics = parse_plant(sec.section("plant"), model)
    init = build(SIM_INITIAL, sec.section("initial"))
    can_interface = read_key(sec, _CAN_INTERFACE)
    can_channel = read_key(sec, _CAN_CHANNEL)
    if can_interface != "virtual" and not can_channel:
        raise ConfigError(
            sec.key_path("can_channel"), f"expected a channel of {can_interface} (e.g. vcan0), got none"
        )
    sec.finish()
    return SimConfig(slip, physics, init.pose, init.velocity, devices, can_interface, can_channel)


def emulated_devices(cfg: RuntimeConfig) -> RuntimeConfig:
    """``cfg`` with ``sim.devices: emulated`` (a config with a sim section): what the file would have said."""
    if cfg.sim is None:
        raise ValueError("emulated devices need the simulated robot (a sim section)")
    return dataclasses.replace(
        cfg, sim=dataclasses.replace(cfg.sim, devices="emulated"), drivers=_emulated(cfg.drivers)
    )


def _emulated(drivers: dict[str, DriverConfig]) -> dict[str, DriverConfig]:
    """``sim.devices: emulated``: every fake device becomes its emulated backend (the real driver
    against a device emulator), with that backend's default settings."""
    out = dict(drivers)
    for kind, d in drivers.items():
        if d.backend == "fake":
            out[kind] = DriverConfig(kind, "emulated", registry.settings_type(kind, "emulated")(), d.seed)
    return out


def _check_can_load(drivers: dict[str, DriverConfig], rate_hz: float) -> None:
    """Two drives' PDOs plus SYNC every tick must leave headroom on the bus (<= 80 %)."""
    d = drivers.get("drives")
    if d is None or d.backend != "cia402":
        return
    from wmr.drivers.cia402.protocol import check_bus_load

    try:
        check_bus_load(rate_hz, d.settings.bitrate, 2, heartbeat_ms=d.settings.producer_heartbeat_ms)
    except ValueError as exc:
        raise ConfigError("drivers.drives.settings.bitrate", f"{exc} (loop.rate_hz = {rate_hz:g})") from None


def parse_config(data: Any, path: Path) -> RuntimeConfig:
    top = Section(data, "")
    top.expect(TOP_LEVEL_KEYS)
    robot_id = read_key(top, _ROBOT_ID_KEY)
    model = parse_robot(top.section("robot"))
    loop = build(LoopConfig, top.section("loop"))
    traj_sec = top.section("trajectory")
    trajectory_kind = traj_sec.get_str("kind") if traj_sec.has("kind") else "?"
    trajectory = parse_trajectory(Section(top.raw("trajectory", {}), "trajectory"), path.parent)
    controller = parse_controller(top.section("controller"))
    # At the largest dt the loop may clamp to, not only the nominal period (a stall, an overrun).
    check_observer_rate(
        controller, loop.period_s * loop.dt_clamp_factor, "controller.observer.bandwidth_radps"
    )
    estimator = build_settings(EstimatorSettings, top.section("estimator"))
    drivers = _parse_drivers(top.section("drivers"))
    sim = _parse_sim(top.section("sim"), model, path.parent) if top.has("sim") else None
    _check_can_load(drivers, loop.rate_hz)
    fakes = [k for k, d in drivers.items() if d.backend in ("fake", "emulated")]
    real = [f"{k}={d.backend}" for k, d in drivers.items() if d.backend not in ("fake", "emulated")]
    if sim is not None and real:
        raise ConfigError(
            "sim",
            f"the simulated robot needs every driver on the fake backend (sim.devices switches "
            f"them to emulated devices); got {', '.join(real)}",
        )
    if fakes and sim is None:
        raise ConfigError(
            "sim",
            f"is required: drivers {', '.join(fakes)} use the fake backend, fed from the simulated robot",
        )
    if sim is not None and sim.devices == "emulated":
        drivers = _emulated(drivers)
    safety = build_settings(SafetyConfig, top.section("safety"))
    systemd = build(SystemdConfig, top.section("systemd"))
    paths = build(PathsConfig, top.section("paths"))
    telemetry = parse_telemetry(top.section("telemetry"), loop_rate_hz=loop.rate_hz, base_dir=path.parent)
    top.finish()
    check_stream_timeouts(loop.period_s, "loop.rate_hz", drivers, safety)
    if not math.isfinite(loop.period_s):
        raise ConfigError("loop.rate_hz", "expected a finite rate")
    return RuntimeConfig(
        robot_id,
        model,
        loop,
        trajectory,
        trajectory_kind,
        controller,
        estimator,
        drivers,
        sim,
        safety,
        systemd,
        str(path),
        telemetry,
        paths,
    )
