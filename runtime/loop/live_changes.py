"""Changes an operator may make while the loop runs (``wmr cmd ROBOT trajectory NAME | gains K=V ...``).

Both are validated exactly like the configuration file (same parser, same key paths in the refusal)
and take effect between ticks. A new trajectory is re-anchored at its point closest to the robot;
new gains rebuild the controller, restarted from the measured state (bumpless).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict
from typing import Any

from wmr.control.trajectories import make_trajectory
from wmr.control.types import Trajectory
from wmr.runtime.config.controller import ControllerConfig, parse_controller
from wmr.runtime.config.tools import ConfigError, Section

_SECTION_OF = {
    "k1": "kinematic",
    "k2": "kinematic",
    "k3": "kinematic",
    "lambda_v": "asmc",
    "lambda_w": "asmc",
    "mu_v": "asmc",
    "mu_w": "asmc",
    "eta": "asmc",
    "mu_min": "asmc",
    "mu_max": "asmc",
    "switching": "asmc",
    "boundary_layer": "asmc",
    "integral_limit": "asmc",
    "bandwidth_radps": "observer",
    "alpha": "observer",
    "sigma": "observer",
    "natural_freq_radps": "pi",
    "damping": "pi",
    "torque_limit_nm": "pi",
}
GAIN_KEYS = tuple(sorted(_SECTION_OF))
TRAJECTORY_KINDS = ("line", "circle", "figure-eight", "lemniscate")


def _as_yaml_tree(cfg: ControllerConfig) -> dict[str, Any]:
    tree = asdict(cfg)
    tree["asmc"]["switching"] = cfg.asmc.switching.value
    slip = tree["slip"]
    tree["slip"] = {
        "observer_bandwidth_radps": slip["observer_bandwidth_radps"],
        "boundary_layer": slip["boundary_layer"],
        **slip["compensation"],
    }
    return tree


def apply_gains(cfg: ControllerConfig, pairs: tuple[tuple[str, str], ...]) -> ControllerConfig:
    """The controller configuration with KEY=VALUE pairs applied; ConfigError names what is wrong."""
    if not pairs:
        raise ConfigError("gains", f"give KEY=VALUE pairs; keys: {', '.join(GAIN_KEYS)}")
    tree = _as_yaml_tree(cfg)
    for key, text in pairs:
        section = _SECTION_OF.get(key)
        if section is None:
            raise ConfigError(f"gains.{key}", f"unknown gain; keys: {', '.join(GAIN_KEYS)}")
        value: Any = text
        if key != "switching":
            try:
                value = float(text)
            except ValueError:
                raise ConfigError(f"controller.{section}.{key}", f"expected a number, got {text!r}") from None
        tree[section][key] = value
    return parse_controller(Section(tree, "controller"), cfg.kind)


def named_trajectory(name: str, params: Mapping[str, float] | None = None) -> Trajectory:
    """A trajectory by kind name with its default parameters (the paper's line and circle by default)."""
    if name not in TRAJECTORY_KINDS:
        raise ConfigError("trajectory", f"expected one of {', '.join(TRAJECTORY_KINDS)}; got {name!r}")
    try:
        return make_trajectory(name, dict(params or {}))
    except ValueError as exc:
        raise ConfigError("trajectory", str(exc)) from None
