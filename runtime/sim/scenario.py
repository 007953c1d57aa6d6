"""Scenario files for ``wmr sim``: YAML -> a validated, frozen Scenario (schema in docs/scenarios.md).

A scenario names a trajectory, a slip profile, the nominal robot model, the controller gains, and
overrides that apply to the simulated plant alone (model mismatch, load torques), so that the same
controller can be run against a robot that differs from its model.
"""

from __future__ import annotations

import importlib.resources
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from wmr.control.params import PAPER_ROBOT, RobotParams
from wmr.control.simulation import SimSetup
from wmr.control.slip import NoSlip
from wmr.control.trajectories import PAPER_LINE
from wmr.drivers.settings import setting
from wmr.runtime.config.controller import ControllerConfig, check_observer_rate, parse_controller, parse_robot
from wmr.runtime.config.plant import SCENARIO_INITIAL, parse_plant
from wmr.runtime.config.profiles import parse_slip, parse_trajectory
from wmr.runtime.config.sections import build, build_settings, declare, key, keys_of, read_key
from wmr.runtime.config.tools import ConfigError, Section, load_checked, show
from wmr.runtime.safety import SafetyConfig
from wmr.runtime.sim.events import Event, parse_events


@dataclass(frozen=True, slots=True)
class Scenario:
    name: str
    description: str
    setup: SimSetup
    model: RobotParams  # what the controller believes
    controller: ControllerConfig
    source: str
    events: tuple[Event, ...] = ()
    safety: SafetyConfig | None = None  # for loop runs; None: the embedded configuration's
    loop: bool = False  # run through the runtime's loop (always with events; `wmr sim --loop` asks too)


def scenario_dir() -> Path:
    """The scenarios shipped with the package (configs/scenarios)."""
    return Path(str(importlib.resources.files("wmr.configs.scenarios")))


def list_scenarios() -> list[str]:
    return sorted(p.stem for p in scenario_dir().glob("*.yaml"))


def resolve_scenario(name_or_path: str) -> Path:
    """A file path, or the name of a shipped scenario (``paper-line``)."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") or path.exists():
        return path
    shipped = scenario_dir() / f"{name_or_path}.yaml"
    if shipped.exists():
        return shipped
    names = list_scenarios()
    shown = ", ".join(names)
    if len(shown) > 120:  # the error stays one short line; the list is one command away
        shown = shown[: shown.rfind(", ", 0, 120)] + ", ..."
    raise ConfigError(
        name_or_path,
        f"no such scenario file or name; shipped scenarios ({len(names)}, `wmr sim --list`): {shown}",
    )


def load_scenario(name_or_path: str) -> Scenario:
    return load_checked(resolve_scenario(name_or_path), parse_scenario)


def check_loop_timeouts(dt_s: float, safety: SafetyConfig | None) -> None:
    """A loop run (events, ``loop: true``, ``wmr sim --loop``) runs the embedded configuration's drivers
    at 1 / dt_s: its timeouts must span two periods of the streams they watch, as in a configuration."""
    from wmr.runtime.config.runtime_config import check_stream_timeouts, load_config

    base = load_config()
    check_stream_timeouts(dt_s, "dt_s", base.drivers, safety if safety is not None else base.safety)


def _torque_limit(sec: Section, name: str, default: float) -> float:
    """``plant.torque_limit_nm``: a number > 0, or ``none`` / ``null`` / ``.inf`` for no limit."""
    if not sec.has(name):
        return default  # not marked as read: an unknown key's message lists the keys read
    raw = sec.raw(name)
    if raw is None or (isinstance(raw, str) and raw.strip().lower() == "none"):
        return math.inf
    if isinstance(raw, float) and raw == math.inf:
        return math.inf
    info = _LIMITS[name]
    if isinstance(raw, str):
        raise ConfigError(sec.key_path(name), f"expected a number in {info.unit} or none, got {show(raw)}")
    return float(read_key(sec, info._replace(parse=None), default))


#: A scenario's defaults are SimSetup's (wmr.control), but for the actuator torque limit of the
#: simulated robot: the safety supervisor's default limit on the real robot (docs/safety.md), for
#: every controller. The keys below declare the bounds and units of SimSetup's fields.
DEFAULT_TORQUE_LIMIT_NM = SafetyConfig().torque_limit_nm
_SETUP = SimSetup(PAPER_LINE, NoSlip(), torque_limit_nm=DEFAULT_TORQUE_LIMIT_NM)
#: The scenario's own ``duration_s`` and ``dt_s``.
TIMING = declare(
    SimSetup, _SETUP, duration_s=key(gt=0.0, max=3600.0, unit="s"), dt_s=key(gt=0.0, max=0.1, unit="s")
)
#: ``plant`` keys beyond the plant's own (read after them).
PLANT_LIMITS = declare(
    SimSetup,
    _SETUP,
    torque_limit_nm=key(gt=0.0, unit="N m", parse=_torque_limit),
    max_substep_s=key(gt=0.0, max=0.01, unit="s"),
)
_TIMING, _LIMITS = keys_of(TIMING), keys_of(PLANT_LIMITS)


@dataclass(frozen=True, slots=True)
class ScenarioKeys:
    """A scenario's own scalar keys besides TIMING (defaults that depend on the file or on other keys
    are given when read)."""

    name: str = setting("", doc="default: the file's name without .yaml")
    description: str = setting("")
    loop: bool = setting(False, doc="run through the runtime's loop; default: true when there are events")


_KEYS = keys_of(ScenarioKeys)


def parse_scenario(data: Any, path: Path) -> Scenario:
    top = Section(data, "")
    top.expect(
        (
            "name",
            "description",
            "duration_s",
            "dt_s",
            "robot",
            "trajectory",
            "slip",
            "plant",
            "initial",
            "controller",
            "events",
            "safety",
            "loop",
        )
    )
    name = read_key(top, _KEYS["name"], path.stem)
    description = read_key(top, _KEYS["description"])
    duration = read_key(top, _TIMING["duration_s"])
    dt = read_key(top, _TIMING["dt_s"])
    model = parse_robot(top.section("robot"))
    trajectory = parse_trajectory(top.section("trajectory"), path.parent)
    slip = parse_slip(top.section("slip"), path.parent)

    plant_sec = top.section("plant")
    physics = parse_plant(plant_sec, model, scenario=True, finish=False)
    limits = build(PLANT_LIMITS, plant_sec)

    init_raw = top.raw("initial", {})
    if init_raw == "reference":
        ref0 = trajectory.sample(0.0)
        pose = (ref0.x_m, ref0.y_m, ref0.phi_rad)
        velocity = (ref0.v_mps, ref0.w_radps)
    else:
        init = build(SCENARIO_INITIAL, Section(init_raw, "initial"))
        pose, velocity = init.pose, init.velocity

    controller = parse_controller(top.section("controller"))
    check_observer_rate(controller, dt, "controller.observer.bandwidth_radps")
    events = parse_events(top.get_list("events"), "events")
    loop = read_key(top, _KEYS["loop"], bool(events))
    if events and not loop:
        raise ConfigError(top.key_path("loop"), "false, but events run only in the loop")
    safety = build_settings(SafetyConfig, top.section("safety")) if top.has("safety") else None
    if not top.has("safety"):
        top.raw("safety", None)
    top.finish()
    if loop:
        check_loop_timeouts(dt, safety)
    setup = SimSetup(
        trajectory=trajectory,
        slip=slip,
        duration_s=duration,
        dt_s=dt,
        initial_pose=pose,
        initial_velocity=velocity,
        plant_params=physics,
        torque_limit_nm=limits.torque_limit_nm,
        max_substep_s=limits.max_substep_s,
    )
    return Scenario(name, description, setup, model, controller, str(path), events, safety, loop)


def with_controller(s: Scenario, kind: str) -> Scenario:
    return replace(s, controller=replace(s.controller, kind=kind))


PAPER_MODEL = PAPER_ROBOT
