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
from wmr.runtime.config.controller import ControllerConfig, check_observer_rate, parse_controller, parse_robot
from wmr.runtime.config.plant import SCENARIO_INITIAL, parse_plant
from wmr.runtime.config.profiles import parse_slip, parse_trajectory
from wmr.runtime.config.sections import build, build_settings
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


#: The actuator torque limit of the simulated robot unless a scenario says otherwise: the safety
#: supervisor's default limit on the real robot (docs/safety.md), for every controller.
DEFAULT_TORQUE_LIMIT_NM = SafetyConfig().torque_limit_nm


def _torque_limit(sec: Section) -> float:
    """``plant.torque_limit_nm``: a number > 0, or ``none`` / ``null`` / ``.inf`` for no limit."""
    if not sec.has("torque_limit_nm"):
        return DEFAULT_TORQUE_LIMIT_NM
    raw = sec.raw("torque_limit_nm")
    if raw is None or (isinstance(raw, str) and raw.strip().lower() == "none"):
        return math.inf
    if isinstance(raw, float) and raw == math.inf:
        return math.inf
    if isinstance(raw, str):
        raise ConfigError(
            sec.key_path("torque_limit_nm"), f"expected a number in N m or none, got {show(raw)}"
        )
    return sec.get_float("torque_limit_nm", gt=0.0, unit="N m")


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
    name = top.get_str("name", path.stem)
    description = top.get_str("description", "")
    duration = top.get_float("duration_s", 10.0, gt=0.0, max=3600.0, unit="s")
    dt = top.get_float("dt_s", 0.001, gt=0.0, max=0.1, unit="s")
    model = parse_robot(top.section("robot"))
    trajectory = parse_trajectory(top.section("trajectory"), path.parent)
    slip = parse_slip(top.section("slip"), path.parent)

    plant_sec = top.section("plant")
    physics = parse_plant(plant_sec, model, scenario=True, finish=False)
    torque_limit = _torque_limit(plant_sec)
    substep = plant_sec.get_float("max_substep_s", 0.001, gt=0.0, max=0.01, unit="s")
    plant_sec.finish()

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
    loop = top.get_bool("loop", bool(events))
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
        torque_limit_nm=torque_limit,
        max_substep_s=substep,
    )
    return Scenario(name, description, setup, model, controller, str(path), events, safety, loop)


def with_controller(s: Scenario, kind: str) -> Scenario:
    return replace(s, controller=replace(s.controller, kind=kind))


PAPER_MODEL = PAPER_ROBOT
