"""Payload schemas: the docs copy is the code's, samples validate, non-finite numbers become null, and
building a state sample is cheap enough for the loop."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import jsonschema
import pytest
from hypothesis import given
from hypothesis import strategies as st
from wmr.drivers.interfaces import DriverHealth
from wmr.runtime.telemetry.publisher import parse_command
from wmr.runtime.telemetry.schema import STATE_SCHEMA, TELEMETRY_SCHEMA, dumps, schema_for, state_sample

ROOT = Path(__file__).resolve().parents[3]
DOC_SCHEMA = ROOT / "docs" / "telemetry.schema.json"


def sample(**changes: Any) -> dict[str, Any]:
    values: dict[str, Any] = dict(
        robot="r1", t_s=1.5, tick=750, x=0.1, y=-0.2, yaw=0.3, x_d=0.15, y_d=-0.1, phi_d=0.31, v_d=1.0, w_d=-1.0,
        x_e=0.05, y_e=0.1, phi_e=0.01, v=0.9, w=-0.95, v_c=1.02, w_c=-1.01, tau_cmd_r=3.0, tau_cmd_l=2.5,
        tau_r=3.0, tau_l=2.5, d_v=0.4, d_w=-0.2, mu_v=1.6, mu_w=1.4, safety="RUN", reasons=(),
        wake_p99_us=220.0, compute_p99_us=140.0, overruns=2, missed_ticks=1, mono_ns=123,
    )  # fmt: skip
    values.update(changes)
    return state_sample(**values)


def validator() -> jsonschema.Draft202012Validator:
    return jsonschema.Draft202012Validator(TELEMETRY_SCHEMA)


def test_docs_schema_is_the_code_schema() -> None:
    assert json.loads(DOC_SCHEMA.read_text(encoding="utf-8")) == TELEMETRY_SCHEMA, (
        "regenerate: python -c 'import wmr.runtime.telemetry.schema as s; s.main()' > docs/telemetry.schema.json"
    )
    jsonschema.Draft202012Validator.check_schema(TELEMETRY_SCHEMA)


def test_state_sample_validates_and_round_trips() -> None:
    health = {"drives": DriverHealth(messages=10, dropped=1), "imu": DriverHealth()}
    s = sample(drivers=health, reasons=("obstacle 0.8 m ahead",), safety="SLOW")
    text, cleaned = dumps(s)
    assert not cleaned
    back = json.loads(text)
    validator().validate(back)
    jsonschema.Draft202012Validator(schema_for(STATE_SCHEMA)).validate(back)
    assert back["error"]["position_m"] == pytest.approx(math.hypot(0.05, 0.1))
    assert back["drivers"]["drives"] == {
        "messages": 10,
        "malformed": 0,
        "dropped": 1,
        "timeouts": 0,
        "errors": 0,
    }
    assert back["safety"] == {"state": "SLOW", "reasons": ["obstacle 0.8 m ahead"]}


def test_non_finite_numbers_become_null() -> None:
    text, cleaned = dumps(sample(tau_cmd_r=math.nan, wake_p99_us=math.inf))
    assert cleaned
    assert "NaN" not in text and "Infinity" not in text
    back = json.loads(text)
    assert back["torque"]["cmd_r_nm"] is None and back["loop"]["wake_p99_us"] is None
    validator().validate(back)


def test_a_sample_of_the_wrong_shape_is_refused() -> None:
    s = json.loads(dumps(sample())[0])
    del s["pose"]["yaw_rad"]
    with pytest.raises(jsonschema.ValidationError):
        validator().validate(s)


def test_state_sample_is_cheap() -> None:
    """The loop calls it at the telemetry rate: a few microseconds (median of 2000 calls)."""
    health = {k: DriverHealth() for k in ("drives", "position", "imu", "ranges", "obstacle", "touch")}
    for drivers in (None, health):
        times = []
        for _ in range(2000):
            t0 = time.perf_counter_ns()
            sample(drivers=drivers)
            times.append(time.perf_counter_ns() - t0)
        times.sort()
        median_us = times[len(times) // 2] / 1000
        assert median_us < 25.0, f"state_sample median {median_us:.1f} us (drivers={drivers is not None})"


@pytest.mark.parametrize(
    ("key", "payload", "expected"),
    [
        ("wmr/r1/cmd/stop", "", ("stop", ())),
        ("wmr/*/cmd/estop", "", ("estop", ())),
        ("wmr/r1/cmd/trajectory", "figure8", ("trajectory", (("name", "figure8"),))),
        ("wmr/r1/cmd/gains", "mu_v=1.5, k1=2", ("gains", (("mu_v", "1.5"), ("k1", "2")))),
        ("wmr/r1/cmd/gains", "switching=tanh", ("gains", (("switching", "tanh"),))),
        ("wmr/r1/cmd/trajectory", "figure-eight", ("trajectory", (("name", "figure-eight"),))),
    ],
)
def test_commands_parsed(key: str, payload: str, expected: object) -> None:
    assert parse_command(key, payload) == expected


@pytest.mark.parametrize(
    ("key", "payload", "words"),
    [
        ("wmr/r1/cmd/fly", "", "unknown command 'fly'"),
        ("wmr/r1/cmd/**", "", "unknown command"),
        ("wmr/r1/cmd/stop/now", "", "malformed command key"),
        ("wmr/r1/cmd/stop", "please", "takes no payload"),
        ("wmr/r1/cmd/trajectory", "", "needs a name"),
        ("wmr/r1/cmd/trajectory", "../etc", "needs a name"),
        ("wmr/r1/cmd/gains", "", "KEY=VALUE"),
        ("wmr/r1/cmd/gains", "mu_v", "expected KEY=VALUE"),
        ("wmr/r1/cmd/gains", "mu_v=1;reboot", "expected KEY=VALUE"),
        ("wmr/r1/cmd/gains", "mu_v=", "expected KEY=VALUE"),
        ("wmr/r1/cmd/gains", "mu_v=nan", "must be finite"),
    ],
)
def test_bad_commands_refused_with_a_reason(key: str, payload: str, words: str) -> None:
    reason = parse_command(key, payload)
    assert isinstance(reason, str) and words in reason, reason


@given(st.text(max_size=40), st.text(max_size=80))
def test_parse_command_never_raises(name: str, payload: str) -> None:
    out = parse_command(f"wmr/r1/cmd/{name}", payload)
    assert isinstance(out, str | tuple)
