"""Changes an operator may make while the loop runs (``wmr cmd ROBOT trajectory KIND [K=V ...] | gains K=V ...``).

Both are validated exactly like the configuration file (same parser, same key paths in the refusal)
and take effect between ticks. A new trajectory is re-anchored at its point closest to the robot;
new gains rebuild the controller, restarted from the measured state (bumpless).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from typing import Any

from wmr.control.trajectories import TRAJECTORY_KINDS as _MADE
from wmr.control.trajectories import make_trajectory
from wmr.control.types import Trajectory
from wmr.runtime.config.controller import ControllerConfig, parse_controller
from wmr.runtime.config.sections import live_keys, section_to_dict
from wmr.runtime.config.tools import ConfigError, Section

#: What ``gains`` may change: the controller's keys declared ``live`` (runtime/config/controller.py),
#: key -> (its subsection, its declaration).
_LIVE = live_keys(ControllerConfig)
GAIN_KEYS = tuple(sorted(_LIVE))
#: What ``trajectory`` takes: every kind of the configuration's ``trajectory`` section, with its
#: parameters (docs/scenarios.md, "trajectories"), but ``csv``: a file on the robot (send its points
#: with ``cmd/path`` instead, ``wmr cmd ROBOT path FILE``).
TRAJECTORY_KINDS = _MADE
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")
_PARAM = re.compile(r"[a-z][a-z0-9_]{0,63}")
_VALUE = re.compile(r"[A-Za-z0-9_.+-]{1,64}")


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


def trajectory_args(text: str) -> tuple[tuple[str, str], ...] | str:
    """A ``trajectory`` payload, ``KIND [KEY=VALUE ...]`` (spaces or commas between), as the command's
    args ``(("name", KIND), (KEY, VALUE), ...)``, or why not. The syntax only: ``live_trajectory``
    checks the kind, the keys and the values."""
    items = [t for t in re.split(r"[\s,]+", text.strip()) if t]
    if not items or not _NAME.fullmatch(items[0]):
        return f"trajectory needs a name (its kind: 1-64 of A-Z a-z 0-9 _ . -) as payload, got {text[:80]!r}"
    args = [("name", items[0])]
    for item in items[1:]:
        key, sep, value = item.partition("=")
        if not sep or not _PARAM.fullmatch(key) or not _VALUE.fullmatch(value):
            return f"trajectory: expected KEY=VALUE after the kind (e.g. radius_m=2), got {item[:80]!r}"
        args.append((key, value))
    return tuple(args)


def live_trajectory(args: tuple[tuple[str, str], ...]) -> tuple[str, Trajectory]:
    """The trajectory a ``trajectory`` command's args give, and how its answer names it. Refused
    (ConfigError) as the configuration's ``trajectory`` section would refuse the same kind and keys."""
    kind = args[0][1] if args and args[0][0] == "name" else ""
    params: dict[str, float] = {}
    for key, text in args[1:]:
        try:
            value = float(text)
        except ValueError:
            raise ConfigError(f"trajectory.{key}", f"expected a number, got {text!r}") from None
        if not math.isfinite(value) or key in params:
            why = "given twice" if key in params else f"expected a finite number, got {text!r}"
            raise ConfigError(f"trajectory.{key}", why)
        params[key] = value
    said = " ".join([kind, *(f"{k}={v}" for k, v in args[1:])])
    return said, named_trajectory(kind, params)


def named_trajectory(name: str, params: Mapping[str, float] | None = None) -> Trajectory:
    """A trajectory by kind name with its default parameters (the paper's line and circle by default)."""
    if name == "csv":
        raise ConfigError("trajectory", "csv reads a file on the robot: send the points with cmd/path")
    if name not in TRAJECTORY_KINDS:
        raise ConfigError("trajectory", f"expected one of {', '.join(TRAJECTORY_KINDS)}; got {name!r}")
    try:
        return make_trajectory(name, dict(params or {}))
    except ValueError as exc:
        raise ConfigError("trajectory", str(exc)) from None
