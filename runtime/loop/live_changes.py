"""Changes an operator may make while the loop runs (``wmr cmd ROBOT trajectory NAME | gains K=V ...``).

Both are validated exactly like the configuration file (same parser, same key paths in the refusal)
and take effect between ticks. A new trajectory is re-anchored at its point closest to the robot;
new gains rebuild the controller, restarted from the measured state (bumpless).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from wmr.control.trajectories import make_trajectory
from wmr.control.types import Trajectory
from wmr.runtime.config.controller import ControllerConfig, parse_controller
from wmr.runtime.config.sections import live_keys, section_to_dict
from wmr.runtime.config.tools import ConfigError, Section

#: What ``gains`` may change: the controller's keys declared ``live`` (runtime/config/controller.py),
#: key -> (its subsection, its declaration).
_LIVE = live_keys(ControllerConfig)
GAIN_KEYS = tuple(sorted(_LIVE))
TRAJECTORY_KINDS = ("line", "circle", "figure-eight", "lemniscate", "hold")


def apply_gains(cfg: ControllerConfig, pairs: tuple[tuple[str, str], ...]) -> ControllerConfig:
    """The controller configuration with KEY=VALUE pairs applied; ConfigError names what is wrong."""
    if not pairs:
        raise ConfigError("gains", f"give KEY=VALUE pairs; keys: {', '.join(GAIN_KEYS)}")
    tree = section_to_dict(cfg)
    for key, text in pairs:
        live = _LIVE.get(key)
        if live is None:
            raise ConfigError(f"gains.{key}", f"unknown gain; keys: {', '.join(GAIN_KEYS)}")
        section, info = live
        value: Any = text
        if info.kind == "float":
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
