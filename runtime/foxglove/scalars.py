"""The plottable values of a state sample, on one JSON channel (``/<robot>/scalars``), and its JSON Schema.

The schema is written for Foxglove's JSON-schema parser, which switches on ``type``: every property has
exactly one ``type`` (no type arrays), there is no ``$ref`` and no ``const``; an object always has
``properties``. A value that is missing or not finite in the sample is left out of the message (none is
required), so a message is never null anywhere and always validates. Plot paths:
``/sim/scalars.error.position_m``, ``/sim/scalars.torque.applied_r_nm``, ``/sim/scalars.safety.level``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

SCALARS_SCHEMA_NAME = "wmr.foxglove.Scalars"
#: The safety state as a number (plottable, and a State Transitions / Indicator panel's value).
SAFETY_LEVELS = {"RUN": 0, "SLOW": 1, "STOP": 2, "ESTOP": 3, "FAULT": 4}

# (group, field in the message, (block, key) in the state sample)
_FIELDS: tuple[tuple[str, tuple[tuple[str, str, str], ...]], ...] = (
    (
        "error",
        (
            ("x_e_m", "error", "x_e_m"),
            ("y_e_m", "error", "y_e_m"),
            ("phi_e_rad", "error", "phi_e_rad"),
            ("position_m", "error", "position_m"),
        ),
    ),
    (
        "speed",
        (
            ("v_mps", "zeta", "v_mps"),
            ("w_radps", "zeta", "w_radps"),
            ("v_c_mps", "zeta_c", "v_mps"),
            ("w_c_radps", "zeta_c", "w_radps"),
            ("v_ref_mps", "ref", "v_mps"),
            ("w_ref_radps", "ref", "w_radps"),
        ),
    ),
    (
        "torque",
        (
            ("cmd_r_nm", "torque", "cmd_r_nm"),
            ("cmd_l_nm", "torque", "cmd_l_nm"),
            ("applied_r_nm", "torque", "applied_r_nm"),
            ("applied_l_nm", "torque", "applied_l_nm"),
        ),
    ),
    ("eso", (("d_v", "eso", "d_v"), ("d_w", "eso", "d_w"))),
    ("gains", (("mu_v", "gains", "mu_v"), ("mu_w", "gains", "mu_w"))),
    (
        "loop",
        (
            ("wake_p99_us", "loop", "wake_p99_us"),
            ("compute_p99_us", "loop", "compute_p99_us"),
            ("overruns", "loop", "overruns"),
            ("missed_ticks", "loop", "missed_ticks"),
        ),
    ),
)
_INTEGERS = {"overruns", "missed_ticks"}
_UNITS = {"_m": "m", "_rad": "rad", "_mps": "m/s", "_radps": "rad/s", "_nm": "N m", "_us": "us"}


def _unit(name: str) -> str:
    for suffix, unit in _UNITS.items():
        if name.endswith(suffix):
            return unit
    return ""


def _num_schema(name: str) -> dict[str, Any]:
    if name in _INTEGERS:
        return {"type": "integer", "minimum": 0}
    unit = _unit(name)
    return {"type": "number", **({"description": unit} if unit else {})}


def _group(props: dict[str, Any], description: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {"type": "object", "properties": props}
    if description:
        out["description"] = description
    return out


SCALARS_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": SCALARS_SCHEMA_NAME,
    "description": "plottable values of one wmr.telemetry.state/1 sample (missing or non-finite: left out)",
    "type": "object",
    "properties": {
        "t_s": {"type": "number", "description": "runtime time of the tick, s"},
        "tick": {"type": "integer", "minimum": 0},
        **{group: _group({f: _num_schema(f) for f, _, _ in fields}) for group, fields in _FIELDS},
        "safety": _group(
            {
                "state": {"type": "string", "enum": list(SAFETY_LEVELS)},
                "level": {
                    "type": "integer",
                    "minimum": 0,
                    "description": "RUN 0, SLOW 1, STOP 2, ESTOP 3, FAULT 4",
                },
                "reasons": {"type": "string", "description": "the supervisor's reasons, joined with '; '"},
            }
        ),
        "proximity": _group(
            {
                "clearance_m": {"type": "number", "description": "m in the direction of travel (-1: none)"},
                "nearest_m": {"type": "number", "description": "the nearest ultrasonic echo (-1: none)"},
                "obstacle": {"type": "boolean"},
                "touch": {"type": "boolean"},
            },
            "absent when the robot has no proximity sensor",
        ),
    },
}


def _finite(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def scalars(p: Mapping[str, Any]) -> dict[str, Any]:
    """The scalars message of one state sample (a dict as received: non-finite numbers may be null)."""
    out: dict[str, Any] = {}
    for key in ("t_s", "tick"):
        if _finite(p.get(key)):
            out[key] = p[key]
    for group, fields in _FIELDS:
        g: dict[str, Any] = {}
        for name, block, key in fields:
            b = p.get(block)
            if isinstance(b, Mapping):
                v = b.get(key)
                if _finite(v):
                    g[name] = v
        out[group] = g
    safety = p.get("safety")
    if isinstance(safety, Mapping):
        state = str(safety.get("state", ""))
        s: dict[str, Any] = {"reasons": "; ".join(str(r) for r in safety.get("reasons", ()))}
        if state in SAFETY_LEVELS:
            s["state"] = state
            s["level"] = SAFETY_LEVELS[state]
        out["safety"] = s
    prox = p.get("proximity")
    if isinstance(prox, Mapping):
        echoes = [r for r in prox.get("ranges_m", ()) if _finite(r) and r >= 0.0]
        px: dict[str, Any] = {"nearest_m": min(echoes) if echoes else -1.0}
        if _finite(prox.get("clearance_m")):
            px["clearance_m"] = prox["clearance_m"]
        for flag in ("obstacle", "touch"):
            if isinstance(prox.get(flag), bool):
                px[flag] = prox[flag]
        out["proximity"] = px
    return out
