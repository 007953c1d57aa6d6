"""Telemetry payloads: JSON objects with a versioned schema name, and the JSON Schema that describes them.

Every payload is a JSON object whose ``schema`` field names its schema and version; the zenoh sample's
encoding says the same (``application/json;wmr.telemetry.state/1``, see ``encoding``). The schema
document is ``TELEMETRY_SCHEMA`` below; docs/telemetry.schema.json is a copy of it, regenerated with
``python -m wmr.runtime.telemetry.schema > docs/telemetry.schema.json`` (a test keeps the two equal).

``state_sample`` is called from the loop at the telemetry rate: it only builds a dict from the plain
floats it is given (a few microseconds); serialising it is the publisher's job. Non-finite numbers
(an invalid controller output) become ``null`` at serialisation (``jsonable``): strict JSON readers,
Foxglove among them, reject ``NaN``.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

from wmr.runtime.safety.inputs import SafetyState

if TYPE_CHECKING:
    import zenoh
    from wmr.drivers.interfaces import DriverHealth

STATE_SCHEMA = "wmr.telemetry.state/1"
EVENT_SCHEMA = "wmr.telemetry.event/1"
STATUS_SCHEMA = "wmr.status/1"
COMMAND_REPLY_SCHEMA = "wmr.command.reply/1"
ODOM_SCHEMA = "wmr.telemetry.odom/1"
SCENE_SCHEMA = "wmr.telemetry.scene/1"  # runtime/telemetry/scene.py builds it and the state's proximity
SCHEMAS = (STATE_SCHEMA, EVENT_SCHEMA, STATUS_SCHEMA, COMMAND_REPLY_SCHEMA, ODOM_SCHEMA, SCENE_SCHEMA)
#: The variance given to what a planar robot does not estimate (z, roll, pitch): ROS's "unknown".
UNKNOWN_VARIANCE = 1e6

#: The supervisor's state names, what ``safety.state`` carries (one source: runtime/safety/inputs.py).
SAFETY_STATES = tuple(s.value for s in SafetyState)

_NUM: dict[str, Any] = {"$ref": "#/$defs/number"}


def _obj(
    props: Mapping[str, Any], required: Sequence[str] | None = None, *, extra: bool = False
) -> dict[str, Any]:
    return {
        "type": "object",
        "properties": dict(props),
        "required": list(props) if required is None else list(required),
        "additionalProperties": extra,
    }


def _nums(*names: str) -> dict[str, Any]:
    return _obj({n: _NUM for n in names})


_COUNT = {"type": "integer", "minimum": 0}
_DRIVER_HEALTH = _obj({n: _COUNT for n in ("messages", "malformed", "dropped", "timeouts", "errors")})

STATE_DEF = _obj(
    {
        "schema": {"const": STATE_SCHEMA},
        "robot": {"type": "string", "description": "robot_id (also the key chunk after wmr/)"},
        "t_s": {**_NUM, "description": "runtime time of the tick, s since the loop started"},
        "tick": _COUNT,
        "mono_ns": {**_COUNT, "description": "robot's CLOCK_MONOTONIC at the tick, ns (same-host latency)"},
        "pose": {**_nums("x_m", "y_m", "yaw_rad"), "description": "estimated pose"},
        "ref": {**_nums("x_m", "y_m", "phi_rad", "v_mps", "w_radps"), "description": "reference"},
        "error": {
            **_nums("x_e_m", "y_e_m", "phi_e_rad", "position_m"),
            "description": "tracking errors in the robot frame and |P_d - P|",
        },
        "zeta": {**_nums("v_mps", "w_radps"), "description": "measured body rates (v, w)"},
        "zeta_c": {**_nums("v_mps", "w_radps"), "description": "kinematic-law commanded rates (v_c, w_c)"},
        "torque": {
            **_nums("cmd_r_nm", "cmd_l_nm", "applied_r_nm", "applied_l_nm"),
            "description": "controller output and what the safety gate applied",
        },
        "eso": {**_nums("d_v", "d_w"), "description": "ESO total-disturbance estimates (v-dot, w-dot units)"},
        "gains": {**_nums("mu_v", "mu_w"), "description": "adaptive switching gains"},
        "safety": _obj(
            {
                "state": {"enum": list(SAFETY_STATES), "description": "the safety supervisor's state"},
                "reasons": {"type": "array", "items": {"type": "string"}},
            }
        ),
        "loop": {
            **_obj(
                {
                    "wake_p99_us": _NUM,
                    "compute_p99_us": _NUM,
                    "overruns": _COUNT,
                    "missed_ticks": _COUNT,
                }
            ),
            "description": "loop health (p99 figures since start, refreshed by the runtime about once a second)",
        },
        "drivers": {
            "type": "object",
            "additionalProperties": _DRIVER_HEALTH,
            "description": "health counters per driver kind",
        },
        "proximity": {
            **_obj(
                {
                    "ranges_m": {
                        "type": "array",
                        "items": {"type": "number"},
                        "description": "each ultrasonic sensor's range in sensor order (-1: no echo)",
                    },
                    "clearance_m": {"type": "number", "description": "in the direction of travel (-1: none)"},
                    "obstacle": {"type": "boolean", "description": "the obstacle detector sees one"},
                    "obstacle_m": {"type": "number", "description": "its distance (-1: none given)"},
                    "touch": {"type": "boolean", "description": "the bumper is pressed"},
                },
                required=("ranges_m", "clearance_m"),
            ),
            "description": "the proximity sensors as the safety supervisor sees them (absent without any)",
        },
        "path": {
            **_obj(
                {
                    "path_id": {"type": "string"},
                    "done_m": _NUM,
                    "left_m": _NUM,
                    "time_to_go_s": _NUM,
                    "started": {"type": "boolean", "description": "false until the splice point is reached"},
                }
            ),
            "description": "the path from cmd/path being followed (absent when none runs)",
        },
    },
    required=(
        [
            "schema",
            "robot",
            "t_s",
            "tick",
            "pose",
            "ref",
            "error",
            "zeta",
            "zeta_c",
            "torque",
            "eso",
            "gains",
            "safety",
            "loop",
        ]
    ),
)

EVENT_DEF = _obj(
    {
        "schema": {"const": EVENT_SCHEMA},
        "robot": {"type": "string"},
        "seq": {**_COUNT, "description": "1, 2, ... per node: a gap is a lost event"},
        "unix_s": {"type": "number", "description": "wall-clock time the event was offered"},
        "mono_ns": _COUNT,
        "level": {"enum": ["debug", "info", "warn", "error"]},
        "event": {"type": "string", "pattern": "^[a-z][a-z0-9_]*$"},
        "fields": {"type": "object"},
    }
)

STATUS_DEF = _obj(
    {
        "schema": {"const": STATUS_SCHEMA},
        "robot": {"type": "string"},
        "version": {"type": "string"},
        "uptime_s": {"type": "number", "minimum": 0},
        "telemetry": {
            "type": "object",
            "description": "the node's own counters (drops, events, offer_state cost)",
        },
        "config": {"type": "object", "description": "configuration summary"},
        "loop": {"type": "object", "description": "loop statistics"},
        "safety": {"type": "object", "description": "safety state and reasons"},
    },
    required=("schema", "robot", "version", "uptime_s", "telemetry"),
    extra=True,
)

COMMAND_REPLY_DEF = _obj(
    {
        "schema": {"const": COMMAND_REPLY_SCHEMA},
        "robot": {"type": "string"},
        "command": {"type": "string"},
        "args": {
            "type": "array",
            "items": {"type": "array", "items": {"type": "string"}, "minItems": 2, "maxItems": 2},
        },
        "accepted": {"type": "boolean"},
        "reason": {"type": "string"},
    }
)

_COV36 = {"type": "array", "items": _NUM, "minItems": 36, "maxItems": 36, "description": "6x6, row-major"}
ODOM_DEF = _obj(
    {
        "schema": {"const": ODOM_SCHEMA},
        "robot": {"type": "string"},
        "stamp": {**_obj({"unix_s": _NUM, "mono_ns": _COUNT}), "description": "when the tick ran"},
        "t_s": _NUM,
        "frame_id": {"type": "string", "description": "the pose's frame: map (REP-105)"},
        "child_frame_id": {"type": "string", "description": "the twist's frame: base_link"},
        "pose": _obj(
            {
                "position": _nums("x", "y", "z"),
                "orientation": {**_nums("x", "y", "z", "w"), "description": "a quaternion (yaw only)"},
                "covariance": {**_COV36, "description": "x, y, z, roll, pitch, yaw (6x6, row-major)"},
            }
        ),
        "twist": _obj(
            {
                "linear": _nums("x", "y", "z"),
                "angular": _nums("x", "y", "z"),
                "covariance": {**_COV36, "description": "vx, vy, vz, wx, wy, wz (6x6, row-major)"},
            }
        ),
    }
)

_CONE = _nums("x_m", "y_m", "yaw_rad", "fov_rad", "max_range_m")
SCENE_DEF = _obj(
    {
        "schema": {"const": SCENE_SCHEMA},
        "robot": {"type": "string"},
        "t_s": _NUM,
        "frame_id": {"type": "string", "description": "the path's frame: map"},
        "body": {
            **_nums("radius_m", "half_track_m", "wheel_radius_m"),
            "description": "the robot's outline (a disc about P) and its wheels",
        },
        "sensors": {"type": "array", "items": _CONE, "description": "the ultrasonic ring, in base_link"},
        "detector": {**_CONE, "description": "the obstacle detector's cone (absent without one)"},
        "path_ahead": {
            **_obj(
                {
                    "horizon_s": _NUM,
                    "step_s": _NUM,
                    "poses": {"type": "array", "items": _nums("x_m", "y_m", "yaw_rad")},
                }
            ),
            "description": "the reference path from the current path time on, in map",
        },
    },
    required=("schema", "robot", "t_s", "frame_id", "body", "sensors", "path_ahead"),
)

_DEFS: dict[str, Any] = {
    "number": {"type": ["number", "null"], "description": "null when not finite"},
    "state": STATE_DEF,
    "odom": ODOM_DEF,
    "event": EVENT_DEF,
    "status": STATUS_DEF,
    "command_reply": COMMAND_REPLY_DEF,
    "scene": SCENE_DEF,
}
_DEF_OF = {
    STATE_SCHEMA: "state",
    EVENT_SCHEMA: "event",
    STATUS_SCHEMA: "status",
    COMMAND_REPLY_SCHEMA: "command_reply",
    ODOM_SCHEMA: "odom",
    SCENE_SCHEMA: "scene",
}

TELEMETRY_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "$id": "https://wmr-runtime.invalid/telemetry.schema.json",
    "title": "wmr-runtime telemetry payloads",
    "description": "One of: " + ", ".join(SCHEMAS) + " (the payload's 'schema' field says which).",
    "oneOf": [
        {"$ref": f"#/$defs/{d}"} for d in ("state", "event", "status", "command_reply", "odom", "scene")
    ],
    "$defs": _DEFS,
}


def schema_for(name: str) -> dict[str, Any]:
    """A standalone JSON Schema for one payload kind (what an MCAP channel's schema record carries)."""
    d = _DEF_OF[name]
    return {
        "$schema": TELEMETRY_SCHEMA["$schema"],
        "title": name,
        **_DEFS[d],
        "$defs": {"number": _DEFS["number"]},
    }


def wrap_pi(a: float) -> float:
    """An angle in (-pi, pi], as every published angle is (pose yaw, reference heading; docs/telemetry.md).
    The controller keeps the reference's heading unwrapped; only what leaves the robot is wrapped.
    Not finite: returned as it is (published as null)."""
    if not math.isfinite(a):
        return a
    r = math.remainder(a, _TWO_PI)  # [-pi, pi]
    return r + _TWO_PI if r <= -math.pi else r


_TWO_PI = 2.0 * math.pi


def encoding(name: str) -> zenoh.Encoding:
    """``application/json`` with the schema named (``Encoding.APPLICATION_JSON.with_schema``)."""
    import zenoh

    return zenoh.Encoding.APPLICATION_JSON.with_schema(name)


# A flat keyword signature and one dict literal on purpose: built every published tick, no loop or copy.
def state_sample(
    *,
    robot: str,
    t_s: float,
    tick: int,
    x: float,
    y: float,
    yaw: float,
    x_d: float,
    y_d: float,
    phi_d: float,
    v_d: float,
    w_d: float,
    x_e: float,
    y_e: float,
    phi_e: float,
    v: float,
    w: float,
    v_c: float,
    w_c: float,
    tau_cmd_r: float,
    tau_cmd_l: float,
    tau_r: float,
    tau_l: float,
    d_v: float = 0.0,
    d_w: float = 0.0,
    mu_v: float = 0.0,
    mu_w: float = 0.0,
    safety: str = "RUN",
    reasons: Sequence[str] = (),
    wake_p99_us: float = math.nan,
    compute_p99_us: float = math.nan,
    overruns: int = 0,
    missed_ticks: int = 0,
    drivers: Mapping[str, DriverHealth] | None = None,
    mono_ns: int = 0,
    path: Mapping[str, object] | None = None,
    proximity: Mapping[str, object] | None = None,
) -> dict[str, Any]:
    """One state sample (schema wmr.telemetry.state/1) from plain values; cheap, no serialisation.

    ``drivers`` maps a driver kind to its ``DriverHealth`` (leave it out to skip the block, e.g. on
    all but every tenth sample). ``reasons`` is kept as given (a tuple is fine).
    """
    out: dict[str, Any] = {
        "schema": STATE_SCHEMA,
        "robot": robot,
        "t_s": t_s,
        "tick": tick,
        "mono_ns": mono_ns,
        "pose": {"x_m": x, "y_m": y, "yaw_rad": yaw},
        "ref": {"x_m": x_d, "y_m": y_d, "phi_rad": phi_d, "v_mps": v_d, "w_radps": w_d},
        "error": {"x_e_m": x_e, "y_e_m": y_e, "phi_e_rad": phi_e, "position_m": math.hypot(x_d - x, y_d - y)},
        "zeta": {"v_mps": v, "w_radps": w},
        "zeta_c": {"v_mps": v_c, "w_radps": w_c},
        "torque": {
            "cmd_r_nm": tau_cmd_r,
            "cmd_l_nm": tau_cmd_l,
            "applied_r_nm": tau_r,
            "applied_l_nm": tau_l,
        },
        "eso": {"d_v": d_v, "d_w": d_w},
        "gains": {"mu_v": mu_v, "mu_w": mu_w},
        "safety": {"state": safety, "reasons": reasons},
        "loop": {
            "wake_p99_us": wake_p99_us,
            "compute_p99_us": compute_p99_us,
            "overruns": overruns,
            "missed_ticks": missed_ticks,
        },
    }
    if drivers is not None:
        out["drivers"] = {
            k: {
                "messages": h.messages,
                "malformed": h.malformed,
                "dropped": h.dropped,
                "timeouts": h.timeouts,
                "errors": h.errors,
            }
            for k, h in drivers.items()
        }
    if path is not None:
        out["path"] = dict(path)
    if proximity is not None:  # runtime/telemetry/scene.py proximity_block
        out["proximity"] = proximity
    return out


def odom_sample(
    *,
    robot: str,
    t_s: float,
    mono_ns: int,
    unix_s: float,
    x: float,
    y: float,
    yaw: float,
    v: float,
    w: float,
    pose_cov: Sequence[Sequence[float]],
    twist_var: tuple[float, float, float],
) -> dict[str, Any]:
    """One odometry sample (wmr.telemetry.odom/1): nav_msgs/Odometry field for field (docs/telemetry.md).

    ``pose_cov``: the 3x3 covariance of (x, y, yaw); ``twist_var``: the variances of (vx, vy, wz)."""
    u = UNKNOWN_VARIANCE
    c = pose_cov
    pose = [
        c[0][0], c[0][1], 0.0, 0.0, 0.0, c[0][2],
        c[1][0], c[1][1], 0.0, 0.0, 0.0, c[1][2],
        0.0, 0.0, u, 0.0, 0.0, 0.0,
        0.0, 0.0, 0.0, u, 0.0, 0.0,
        0.0, 0.0, 0.0, 0.0, u, 0.0,
        c[2][0], c[2][1], 0.0, 0.0, 0.0, c[2][2],
    ]  # fmt: skip
    vx, vy, wz = twist_var
    twist = [0.0] * 36
    for i, value in ((0, vx), (7, vy), (14, u), (21, u), (28, u), (35, wz)):
        twist[i] = value
    half = 0.5 * yaw
    return {
        "schema": ODOM_SCHEMA,
        "robot": robot,
        "stamp": {"unix_s": unix_s, "mono_ns": mono_ns},
        "t_s": t_s,
        "frame_id": "map",
        "child_frame_id": "base_link",
        "pose": {
            "position": {"x": x, "y": y, "z": 0.0},
            "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(half), "w": math.cos(half)},
            "covariance": pose,
        },
        "twist": {
            "linear": {"x": v, "y": 0.0, "z": 0.0},
            "angular": {"x": 0.0, "y": 0.0, "z": w},
            "covariance": twist,
        },
    }


def jsonable(value: Any) -> Any:
    """A copy with non-finite floats as None and tuples as lists (the slow path of serialisation)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, str | int | bool) or value is None:
        return value
    return str(value)


_ENCODER = json.JSONEncoder(allow_nan=False, separators=(",", ":"), check_circular=False)


def dumps(obj: Mapping[str, Any]) -> tuple[str, bool]:
    """Strict JSON of a payload, and whether it had to be cleaned (non-finite numbers, odd types)."""
    try:
        return _ENCODER.encode(obj), False
    except (ValueError, TypeError):
        return _ENCODER.encode(jsonable(obj)), True


def main() -> int:
    print(json.dumps(TELEMETRY_SCHEMA, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
