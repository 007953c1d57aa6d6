"""The JSON Schemas of a recording's JSON topics (``/config``, ``/transport``, ``/commands``, ...), what
runtime/record/format.py's ``JSON_SCHEMAS`` declares for them in the MCAP file.

Foxglove-safe (runtime/foxglove/safe_schema.py ``violations``): one ``type`` per property, no ``$ref``,
no ``const``, no type arrays, ``properties`` on every object; what a schema leaves open (a driver's
settings, a transport's parameters, a command's arguments, which are arrays of pairs) is left to
``additionalProperties``, so a validator accepts it and Foxglove shows it as it is. Nothing is required:
older recordings, and the fields a later version adds, validate alike.
"""

from __future__ import annotations

from typing import Any

_INT = {"type": "integer"}
_STR = {"type": "string"}
_NUM = {"type": "number"}
_BOOL = {"type": "boolean"}
_PHASE = {"type": "string", "enum": ["startup", "tick", "after"]}


def _obj(props: dict[str, Any], description: str = "", *, extra: bool = True) -> dict[str, Any]:
    out: dict[str, Any] = {"type": "object", "properties": props, "additionalProperties": extra}
    if description:
        out["description"] = description
    return out


_DRIVER = _obj(
    {
        "backend": _STR,
        "seed": _INT,
        "settings": _obj({}, "the driver's settings as it was built (open: they differ by driver)"),
    }
)

RECORDING_JSON_SCHEMAS: dict[str, dict[str, Any]] = {
    "wmr.Config": _obj(
        {
            "format": _STR,
            "format_version": _INT,
            "version": _STR,
            "robot_id": _STR,
            "source": _STR,
            "rate_hz": _NUM,
            "simulated": _BOOL,
            "devices": {"type": "string", "description": "real, fake or emulated"},
            "yaml": {"type": "string", "description": "the configuration file's text"},
            "drivers": {
                "type": "object",
                "properties": {},
                "additionalProperties": _DRIVER,
                "description": "kind -> the driver as built",
            },
            "batch_ms": _NUM,
            "python": _STR,
        },
        "YAML text, version, robot id, effective driver settings",
    ),
    "wmr.TransportEvent": _obj(
        {
            "tick": _INT,
            "phase": _PHASE,
            "stream": _STR,
            "kind": {"type": "string", "enum": ["can", "serial"]},
            "owner": _STR,
            "event": {
                "type": "string",
                "enum": ["open", "open_failed", "close", "set_filters", "reset_input_buffer"],
            },
            "error": _STR,
            "params": _obj({}, "the bus's or port's parameters"),
        },
        "a bus or port opened, closed, its filters set",
    ),
    "wmr.Commands": _obj(
        {
            "tick": _INT,
            "phase": _PHASE,
            "items": {
                "type": "array",
                "items": _obj(
                    {"name": _STR, "source": _STR},
                    "one command; args: [[key, value], ...] (not declared: an array of arrays)",
                ),
            },
            "estop": _BOOL,
        },
        "operator commands as the loop took them in one tick",
    ),
    "wmr.StartupClock": _obj(
        {"values_ns": {"type": "array", "items": _INT, "description": "the loop clock before tick 0, ns"}}
    ),
    "wmr.DriverClock": _obj(
        {
            "phase": _PHASE,
            "tick": _INT,
            "values": {"type": "array", "items": _NUM},
        },
        "values (s) the drivers' own clock returned in one segment, in call order",
    ),
    "wmr.Gap": _obj(
        {
            "first_tick": _INT,
            "first_phase": _PHASE,
            "last_tick": _INT,
            "last_phase": _PHASE,
            "dropped": _INT,
            "dropped_total": _INT,
        },
        "inputs dropped because the writer fell behind",
    ),
    "wmr.Summary": _obj(
        {
            "reason": _STR,
            "error": _STR,
            "messages": _INT,
            "dropped": _INT,
            "gaps": _INT,
            "ticks": _INT,
        },
        "the recording's counts and how the run ended",
    ),
}
