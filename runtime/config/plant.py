"""The simulated robot's sections, declared once for the runtime config and the scenarios.

``sim.plant`` / a scenario's ``plant``: the true robot (``params`` over the controller's model, then
``mass_scale`` and ``inertia_scale``), its load and its floor, read into wmr.control's PlantParams
(a plain dataclass: its defaults are its own, the keys' bounds and units are declared here).
``sim.initial`` / a scenario's ``initial``: the initial pose and velocity (InitialState).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from wmr.control.params import PlantParams, RobotParams
from wmr.drivers.settings import setting
from wmr.runtime.config.controller import parse_robot
from wmr.runtime.config.sections import build, declare, key, spec_of, without_units
from wmr.runtime.config.tools import Section


def _scale(sec: Section, name: str) -> float:
    return sec.get_float(name, 1.0, gt=0.0, max=10.0)


def _true_robot(scales_first: bool) -> Callable[[Section, str, RobotParams], RobotParams]:
    """The ``robot`` of PlantParams: ``params`` over the model, scaled (a scenario reads the scales
    first, the runtime config its params: the first bad key of two is the one each reported)."""

    def parse(sec: Section, _name: str, model: RobotParams) -> RobotParams:
        if scales_first:
            mass, inertia = _scale(sec, "mass_scale"), _scale(sec, "inertia_scale")
            return parse_robot(sec.section("params"), model).scaled(mass, inertia)
        robot = parse_robot(sec.section("params"), model)
        return robot.scaled(_scale(sec, "mass_scale"), _scale(sec, "inertia_scale"))

    return parse


_PHYSICS = {
    "load_torque_nm": key(length=2, unit="N m"),
    "load_ripple_nm": key(length=2, unit="N m"),
    "load_ripple_hz": key(min=0.0, max=100.0, unit="Hz"),
    "rolling_resistance": key(min=0.0, lt=1.0),
    # Floor friction: bounds what the drives' quick stop can brake (an ideal anti-lock stop; the
    # plant itself does not model traction, its skid and slip are the slip profile's).
    "friction_mu": key(min=0.0, max=2.0),
}
SIM_PLANT = declare(PlantParams, robot=key(parse=_true_robot(scales_first=False)), **_PHYSICS)
SCENARIO_PLANT = declare(PlantParams, robot=key(parse=_true_robot(scales_first=True)), **_PHYSICS)


def parse_plant(
    sec: Section, model: RobotParams, *, scenario: bool = False, finish: bool = True
) -> PlantParams:
    """The plant section over the controller's ``model``; ``finish=False``: the caller reads more keys."""
    return build(SCENARIO_PLANT if scenario else SIM_PLANT, sec, PlantParams(model), finish=finish)


@dataclass(frozen=True, slots=True)
class InitialState:
    """The robot's state at t = 0 (``initial``)."""

    x_m: float = setting(0.0, unit="m")
    y_m: float = setting(0.0, unit="m")
    phi_rad: float = setting(0.0, unit="rad")
    v_mps: float = setting(0.0, unit="m/s")
    w_radps: float = setting(0.0, unit="rad/s")

    @property
    def pose(self) -> tuple[float, float, float]:
        return (self.x_m, self.y_m, self.phi_rad)

    @property
    def velocity(self) -> tuple[float, float]:
        return (self.v_mps, self.w_radps)


SCENARIO_INITIAL = spec_of(InitialState)
SIM_INITIAL = without_units(SCENARIO_INITIAL)  # sim.initial's messages have never named units
