"""The mapping of telemetry payloads to Foxglove messages, decoded with the schemas they declare; the
scalars' JSON Schema and the Foxglove-safe copies of the telemetry schemas (no $ref, const, type arrays)."""

from __future__ import annotations

import json
import math
from typing import Any

import jsonschema
import pytest
from fox_helpers import protobuf_class
from google.protobuf.json_format import MessageToDict
from wmr.runtime.foxglove.messages import TOPICS, FleetMapper, Out, channel_spec
from wmr.runtime.foxglove.safe_schema import foxglove_safe, strip_nulls, violations
from wmr.runtime.foxglove.scalars import SCALARS_SCHEMA, scalars
from wmr.runtime.telemetry.scene import proximity_block, scene_sample
from wmr.runtime.telemetry.schema import SCHEMAS, dumps, odom_sample, schema_for, state_sample

RING = [
    (0.35 * math.cos(k * math.pi / 4), 0.35 * math.sin(k * math.pi / 4), k * math.pi / 4, 0.52, 3.0)
    for k in range(8)
]


def wire(payload: dict[str, Any]) -> dict[str, Any]:
    """As a subscriber receives it: strict JSON (non-finite numbers null)."""
    return dict(json.loads(dumps(payload)[0]))


_STATE_ARGS: dict[str, Any] = dict(
        robot="r1", t_s=2.0, tick=1000, x=1.0, y=-0.5, yaw=0.6, x_d=1.02, y_d=-0.48, phi_d=0.61, v_d=0.5,
        w_d=0.1, x_e=0.02, y_e=0.01, phi_e=0.01, v=0.49, w=0.11, v_c=0.5, w_c=0.1, tau_cmd_r=2.0,
        tau_cmd_l=1.5, tau_r=2.0, tau_l=1.5, d_v=0.3, d_w=-0.1, mu_v=1.6, mu_w=1.4, safety="SLOW",
        reasons=("obstacle 0.9 m ahead",), wake_p99_us=210.0, compute_p99_us=150.0, overruns=1,
        missed_ticks=0, mono_ns=5,
        proximity=proximity_block([0.9, None, math.inf, 2.5, None, None, None, None], 0.9, True, 0.8, False),
)  # fmt: skip


def state(**changes: Any) -> dict[str, Any]:
    return wire(state_sample(**{**_STATE_ARGS, **changes}))


def scene() -> dict[str, Any]:
    return wire(
        scene_sample(
            robot="r1", t_s=1.9, half_track_m=0.25, wheel_radius_m=0.1, sensors=RING,
            detector=(0.3, 0.0, 0.0, 0.4, 1.5), path=[(1.0, -0.5, 0.6), (1.1, -0.44, 0.62), (1.2, -0.38, 0.64)],
        )
    )  # fmt: skip


def odom() -> dict[str, Any]:
    cov = ((1e-4, 1e-6, 2e-7), (1e-6, 9e-5, -3e-7), (2e-7, -3e-7, 1e-5))
    return wire(
        odom_sample(
            robot="r1", t_s=2.0, mono_ns=7, unix_s=1.7e9, x=1.0, y=-0.5, yaw=0.6, v=0.49, w=0.11,
            pose_cov=cov, twist_var=(1e-3, 2e-3, 3e-6),
        )
    )  # fmt: skip


def decode(outs: list[Out]) -> dict[str, Any]:
    """topic -> the decoded message, with the schema each channel declares."""
    got: dict[str, Any] = {}
    for spec, data in outs:
        if spec.message_encoding == "protobuf":
            assert spec.schema_encoding == "protobuf"
            cls = protobuf_class(spec.schema_name, spec.schema_data)
            msg = cls.FromString(data)
            assert msg.ByteSize() == len(data)
            got[spec.topic] = MessageToDict(msg, preserving_proto_field_name=True)
        else:
            assert (spec.message_encoding, spec.schema_encoding) == ("json", "jsonschema")
            declared = json.loads(spec.schema_data)
            payload = json.loads(data)
            jsonschema.Draft202012Validator(declared).validate(payload)
            got[spec.topic] = payload
    return got


def test_every_topic_declares_a_well_known_schema_or_the_scalars() -> None:
    names = {n: channel_spec("r1", n).schema_name for n in TOPICS}
    assert names == {
        "tf": "foxglove.FrameTransform",
        "pose": "foxglove.PoseInFrame",
        "reference": "foxglove.PoseInFrame",
        "estimate": "foxglove.Odometry",
        "path": "foxglove.PosesInFrame",
        "trail": "foxglove.PosesInFrame",
        "scene": "foxglove.SceneUpdate",
        "scalars": "wmr.foxglove.Scalars",
        "log": "foxglove.Log",
    }
    assert all(channel_spec("r1", n).topic == f"/r1/{n}" for n in TOPICS)


def test_a_state_sample_maps_to_decodable_messages_with_its_values() -> None:
    fleet = FleetMapper()
    fleet.map("scene", "r1", scene(), 1_000_000_000)
    got = decode(fleet.map("state", "r1", state(), 2_000_000_123))
    assert set(got) == {"/r1/tf", "/r1/pose", "/r1/reference", "/r1/scalars", "/r1/trail", "/r1/scene"}
    tf = got["/r1/tf"]
    assert (tf["parent_frame_id"], tf["child_frame_id"]) == ("map", "base_link")
    assert tf["timestamp"] == "1970-01-01T00:00:02.000000123Z"  # the log time given
    assert tf["translation"]["x"] == 1.0 and tf["translation"]["y"] == -0.5
    assert tf["rotation"]["z"] == pytest.approx(math.sin(0.3)) and tf["rotation"]["w"] == pytest.approx(
        math.cos(0.3)
    )
    pose = got["/r1/pose"]
    assert pose["frame_id"] == "map" and pose["pose"]["position"]["x"] == 1.0
    ref = got["/r1/reference"]["pose"]
    assert ref["position"]["x"] == 1.02 and ref["orientation"]["z"] == pytest.approx(math.sin(0.305))
    s = got["/r1/scalars"]
    assert s["error"]["position_m"] == pytest.approx(math.hypot(0.02, 0.02))
    assert s["torque"] == {"cmd_r_nm": 2.0, "cmd_l_nm": 1.5, "applied_r_nm": 2.0, "applied_l_nm": 1.5}
    assert s["eso"] == {"d_v": 0.3, "d_w": -0.1} and s["gains"] == {"mu_v": 1.6, "mu_w": 1.4}
    assert s["safety"] == {"state": "SLOW", "level": 1, "reasons": "obstacle 0.9 m ahead"}
    assert s["loop"]["wake_p99_us"] == 210.0 and s["proximity"]["nearest_m"] == 0.9
    ents = {e["id"]: e for e in got["/r1/scene"]["entities"]}
    assert set(ents) == {"r1/body", "r1/ultrasonic", "r1/obstacles"}
    assert all(e["frame_id"] == "base_link" and e["frame_locked"] for e in ents.values())
    assert len(ents["r1/ultrasonic"]["triangles"]) == 9  # eight ultrasonic cones and the detector's
    assert len(ents["r1/obstacles"]["spheres"]) == 2  # the two echoes (0.9 m, 2.5 m)
    sphere = ents["r1/obstacles"]["spheres"][0]["pose"]["position"]
    assert sphere["x"] == pytest.approx(0.35 + 0.9) and sphere.get("y", 0.0) == pytest.approx(0.0)
    body = ents["r1/body"]
    assert body["cylinders"][0]["size"]["x"] == pytest.approx(0.7)
    assert body["texts"][0]["text"] == "r1 SLOW"


def test_the_scene_gives_the_path_ahead_and_the_odometry_the_estimate() -> None:
    fleet = FleetMapper()
    path = decode(fleet.map("scene", "r1", scene(), 1))["/r1/path"]
    assert path["frame_id"] == "map" and len(path["poses"]) == 3
    assert path["poses"][2]["position"]["x"] == pytest.approx(1.2)
    est = decode(fleet.map("odom", "r1", odom(), 1))["/r1/estimate"]
    assert (est["frame_id"], est["body_frame_id"]) == ("map", "base_link")
    assert est["pose"]["position"]["x"] == 1.0 and est["linear_velocity"]["x"] == 0.49
    assert len(est["pose_covariance"]) == 36 and est["pose_covariance"][0] == 1e-4
    assert est["pose_covariance"][5] == 2e-7 and est["velocity_covariance"][0] == 1e-3


def test_non_finite_values_stay_out_of_the_scalars_and_nan_in_the_poses() -> None:
    fleet = FleetMapper()
    got = decode(fleet.map("state", "r1", state(tau_cmd_r=math.nan, wake_p99_us=math.inf, x=math.nan), 1))
    s = got["/r1/scalars"]
    assert "cmd_r_nm" not in s["torque"] and "wake_p99_us" not in s["loop"]
    assert got["/r1/pose"]["pose"]["position"]["x"] == "NaN"  # protobuf's JSON for a NaN double


def test_an_event_is_a_log_line() -> None:
    ev = {"schema": "wmr.telemetry.event/1", "robot": "r1", "seq": 3, "unix_s": 1.0, "mono_ns": 1,
          "level": "warn", "event": "safety_state", "fields": {"state": "STOP"}}  # fmt: skip
    log = decode(FleetMapper().map("events", "r1", ev, 5))["/r1/log"]
    assert log["level"] == "WARNING" and log["name"] == "r1" and log["message"].startswith("safety_state")


def _walk(node: Any) -> list[tuple[str, Any]]:
    out: list[tuple[str, Any]] = []
    if isinstance(node, dict):
        for k, v in node.items():
            out.append((k, v))
            out.extend(_walk(v))
    elif isinstance(node, list):
        for v in node:
            out.extend(_walk(v))
    return out


def assert_foxglove_safe(schema: dict[str, Any]) -> None:
    keys = _walk(schema)
    assert not [k for k, _ in keys if k in ("$ref", "const", "$defs", "oneOf", "anyOf")]
    assert not [v for k, v in keys if k == "type" and not isinstance(v, str)]
    assert violations(schema) == []
    jsonschema.Draft202012Validator.check_schema(schema)


def test_the_scalars_schema_is_foxglove_safe_and_validates_the_messages() -> None:
    assert_foxglove_safe(SCALARS_SCHEMA)
    v = jsonschema.Draft202012Validator(SCALARS_SCHEMA)
    for s in (state(), state(safety="FAULT", proximity=None), state(tau_r=math.nan)):
        v.validate(scalars(s))
    with pytest.raises(jsonschema.ValidationError):
        v.validate({"torque": {"applied_r_nm": None}})


@pytest.mark.parametrize("name", SCHEMAS)
def test_the_foxglove_safe_copy_of_every_telemetry_schema(name: str) -> None:
    original = schema_for(name)
    assert violations(original) != []  # the source uses $ref, const and nullable numbers
    assert_foxglove_safe(foxglove_safe(original))


def test_cleaned_payloads_validate_against_the_safe_copies() -> None:
    cases = {
        "wmr.telemetry.state/1": state(wake_p99_us=math.nan, tau_cmd_r=math.inf),
        "wmr.telemetry.odom/1": odom(),
        "wmr.telemetry.scene/1": scene(),
    }
    for name, payload in cases.items():
        safe = jsonschema.Draft202012Validator(foxglove_safe(schema_for(name)))
        safe.validate(strip_nulls(payload))
    s = strip_nulls(cases["wmr.telemetry.state/1"])
    assert "wake_p99_us" not in s["loop"] and "cmd_r_nm" not in s["torque"]
    with pytest.raises(jsonschema.ValidationError):  # the copy still says what is wrong
        jsonschema.Draft202012Validator(foxglove_safe(schema_for("wmr.telemetry.state/1"))).validate(
            {**s, "pose": {"x_m": "north"}}
        )


def test_the_scene_and_the_proximity_block_validate_against_the_telemetry_schema() -> None:
    from wmr.runtime.telemetry.schema import TELEMETRY_SCHEMA

    v = jsonschema.Draft202012Validator(TELEMETRY_SCHEMA)
    v.validate(scene())
    s = state()
    assert s["proximity"] == {
        "ranges_m": [0.9, -1.0, -1.0, 2.5, -1.0, -1.0, -1.0, -1.0],  # no echo (None, inf): -1, never null
        "clearance_m": 0.9,
        "obstacle": True,
        "obstacle_m": 0.8,
        "touch": False,
    }
    v.validate(s)
    assert dumps(state_sample(**{**_STATE_ARGS, "proximity": proximity_block([None], math.inf)}))[1] is False


def test_robots_sharing_a_view_have_a_body_frame_each() -> None:
    fleet = FleetMapper(fleet=True)
    for robot in ("r1", "r2"):
        got = decode(fleet.map("state", robot, {**state(), "robot": robot}, 1))
        assert got[f"/{robot}/tf"]["child_frame_id"] == f"{robot}/base_link"
        assert {e["frame_id"] for e in got[f"/{robot}/scene"]["entities"]} == {f"{robot}/base_link"}
        assert (
            decode(fleet.map("odom", robot, odom(), 1))[f"/{robot}/estimate"]["body_frame_id"]
            == f"{robot}/base_link"
        )
