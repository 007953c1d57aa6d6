"""What the loop publishes, as it publishes it: every state and odometry sample of a running sim, after
the publisher's serialisation, validates against the JSON Schema (docs/telemetry.schema.json), the
``safety.state`` of a stopped and an e-stopped robot included; and every published angle is wrapped to
(-pi, pi] (docs/telemetry.md, "Angles"), the circle's reference heading after it passed -pi too.

The zenoh node is replaced by one that keeps what it would put (the loop's telemetry stage builds the
samples for real); the run is on a virtual clock (the samples, not the machine's load).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
from typing import Any, ClassVar

import jsonschema
import pytest
from wmr.control.trajectories import Circle
from wmr.runtime.config.runtime_config import load_config
from wmr.runtime.loop import telemetry_stage
from wmr.runtime.loop.clock import VirtualClock
from wmr.runtime.loop.runtime import Runtime
from wmr.runtime.ports import sim_host, virtual_time_ports
from wmr.runtime.safety import SafetyState
from wmr.runtime.telemetry.publisher import TelemetryNode
from wmr.runtime.telemetry.schema import (
    ODOM_SCHEMA,
    SAFETY_STATES,
    STATE_SCHEMA,
    TELEMETRY_SCHEMA,
    dumps,
    schema_for,
    wrap_pi,
)


class CapturingNode(TelemetryNode):
    """A telemetry node that opens no zenoh session and keeps every payload it is offered, as JSON."""

    sent: ClassVar[list[dict[str, Any]]] = []

    def open(self) -> TelemetryNode:
        return self

    def close(self) -> None:
        pass

    def offer_state(self, sample: dict[str, Any]) -> bool:
        self.sent.append(json.loads(dumps(sample)[0]))
        return True

    def offer_odom(self, sample: dict[str, Any]) -> bool:
        self.sent.append(json.loads(dumps(sample)[0]))
        return True

    def offer_event(self, event: str, level: str = "info", **fields: object) -> bool:
        return True

    def link_lost(self) -> bool:
        return False


@pytest.fixture(scope="module")
def published(request: pytest.FixtureRequest) -> list[dict[str, Any]]:
    """6 s of the default circle (its heading passes -pi after pi s of motion), a stop at 4.5 s and an
    e-stop at 5.5 s of motion: every payload the loop offered."""
    mp = pytest.MonkeyPatch()
    request.addfinalizer(mp.undo)
    CapturingNode.sent = []
    mp.setattr(telemetry_stage, "TelemetryNode", CapturingNode)
    cfg = load_config()
    assert cfg.telemetry.enabled and isinstance(cfg.trajectory, Circle)
    cfg = dataclasses.replace(cfg, telemetry=dataclasses.replace(cfg.telemetry, rate_hz=50.0))
    sent: list[str] = []

    def operator(rt: Runtime, now_s: float) -> None:
        t = now_s - rt.motion_start_s
        for at, name in ((4.5, "stop"), (5.5, "estop")):
            if t >= at and name not in sent and rt.motion_start_s > 0.0:
                sent.append(name)
                rt.commands.put(name, source="test")

    rt = Runtime(cfg, virtual_time_ports(cfg, sim_host(cfg), VirtualClock(), tick_hooks=[operator]))
    rt.run(7.0)
    assert sent == ["stop", "estop"]
    return list(CapturingNode.sent)


def test_every_published_sample_validates_against_the_schema(published: list[dict[str, Any]]) -> None:
    whole = jsonschema.Draft202012Validator(TELEMETRY_SCHEMA)
    own = {name: jsonschema.Draft202012Validator(schema_for(name)) for name in (STATE_SCHEMA, ODOM_SCHEMA)}
    states = [p for p in published if p["schema"] == STATE_SCHEMA]
    assert len(states) >= 250 and len(published) >= 2 * len(states) - 1  # 50 Hz, and odometry beside
    for payload in published:
        whole.validate(payload)
        own[payload["schema"]].validate(payload)
    seen = [s["safety"]["state"] for s in states]
    assert {"RUN", "STOP", "ESTOP"} <= set(seen), sorted(set(seen))
    assert seen.index("RUN") < seen.index("STOP") < seen.index("ESTOP")
    stopped = next(s for s in states if s["safety"]["state"] == "STOP")
    assert any("operator stop" in r for r in stopped["safety"]["reasons"]), stopped["safety"]


def test_the_schema_enum_is_the_supervisors_state_names() -> None:
    assert SAFETY_STATES == tuple(s.value for s in SafetyState) == ("RUN", "SLOW", "STOP", "ESTOP", "FAULT")
    state = TELEMETRY_SCHEMA["$defs"]["state"]["properties"]["safety"]["properties"]["state"]
    assert state["enum"] == list(SAFETY_STATES)
    sample = {"state": "ok", "reasons": []}
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(sample, TELEMETRY_SCHEMA["$defs"]["state"]["properties"]["safety"])


def test_pose_yaw_and_reference_heading_are_both_wrapped(published: list[dict[str, Any]]) -> None:
    states = [p for p in published if p["schema"] == STATE_SCHEMA]
    yaw = [s["pose"]["yaw_rad"] for s in states]
    phi = [s["ref"]["phi_rad"] for s in states]
    assert all(-math.pi < a <= math.pi for a in yaw + phi)
    # The circle turns clockwise at 1 rad/s from heading 0: its reference heading wrapped past -pi
    # (a jump of ~+2 pi between two samples), and so did the estimated yaw that follows it.
    assert any(b - a > 5.0 for a, b in itertools.pairwise(phi)), "the reference never passed -pi"
    assert any(b - a > 5.0 for a, b in itertools.pairwise(yaw)), "the yaw never passed -pi"
    # Both on the same branch: pose and reference agree to the tracking error, not to 2 pi.
    running = [s for s in states if s["safety"]["state"] == "RUN" and s["t_s"] > 2.0]
    assert running
    for s in running:
        assert abs(wrap_pi(s["pose"]["yaw_rad"] - s["ref"]["phi_rad"])) < 0.3
    # Odometry's quaternion is of the same wrapped yaw.
    odom = [p for p in published if p["schema"] == ODOM_SCHEMA]
    for o, s in zip(odom, states, strict=False):
        q = o["pose"]["orientation"]
        assert 2.0 * math.atan2(q["z"], q["w"]) == pytest.approx(s["pose"]["yaw_rad"], abs=1e-9)


@pytest.mark.parametrize(
    ("a", "wrapped"),
    [(0.0, 0.0), (math.pi, math.pi), (-math.pi, math.pi), (3 * math.pi, math.pi), (-3.5, 2 * math.pi - 3.5),
     (7.0, 7.0 - 2 * math.pi), (-7.0, -7.0 + 2 * math.pi), (1e6, math.remainder(1e6, 2 * math.pi))],
)  # fmt: skip
def test_wrap_pi(a: float, wrapped: float) -> None:
    assert wrap_pi(a) == pytest.approx(wrapped, abs=1e-12)
    assert -math.pi < wrap_pi(a) <= math.pi
    assert math.isnan(wrap_pi(math.nan)) and wrap_pi(math.inf) == math.inf
