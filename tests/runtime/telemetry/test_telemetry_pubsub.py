"""State, events, status and liveliness over real zenoh sessions on 127.0.0.1."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from typing import Any

import jsonschema
from conftest import ROOT, free_port, wait_until
from wmr.runtime.telemetry.publisher import TelemetryNode
from wmr.runtime.telemetry.schema import STATE_SCHEMA, STATUS_SCHEMA, TELEMETRY_SCHEMA, state_sample
from wmr.runtime.telemetry.subscriber import FleetSubscriber, Received


class Collected:
    """Everything a subscriber received, accumulated across polls."""

    def __init__(self, sub: FleetSubscriber) -> None:
        self.sub = sub
        self.items: list[Received] = []

    def poll(self) -> list[Received]:
        self.items.extend(self.sub.drain())
        return self.items

    def of(self, kind: str) -> list[Received]:
        return [r for r in self.poll() if r.kind == kind]


def tick_sample(robot: str, tick: int, rate_hz: float) -> dict[str, Any]:
    t = tick / rate_hz
    return state_sample(
        robot=robot, t_s=t, tick=tick, x=t, y=0.0, yaw=0.0, x_d=t, y_d=0.01, phi_d=0.0, v_d=1.0, w_d=0.0,
        x_e=0.0, y_e=0.01, phi_e=0.0, v=1.0, w=0.0, v_c=1.0, w_c=0.0, tau_cmd_r=1.0, tau_cmd_l=1.0,
        tau_r=1.0, tau_l=1.0, mono_ns=time.monotonic_ns(),
    )  # fmt: skip


def publish(node: TelemetryNode, rate_hz: float, n: int, robot: str | None = None) -> list[int]:
    """n samples at rate_hz on a monotonic schedule (absolute deadlines, no drift); per-call costs (ns)."""
    period = 1.0 / rate_hz
    start = time.monotonic()
    costs: list[int] = []
    for i in range(n):
        delay = start + i * period - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        s = tick_sample(robot or node.robot_id, i, rate_hz)
        t0 = time.perf_counter_ns()
        node.offer_state(s)
        costs.append(time.perf_counter_ns() - t0)
    return costs


def test_state_at_100hz_for_10s_delivered_and_valid(make_node: Callable[..., Any]) -> None:
    node, _loop, endpoint = make_node("r1")
    with FleetSubscriber((endpoint,), "r1", events=False) as sub:
        c = Collected(sub)
        time.sleep(0.3)  # the subscription reaches the robot
        costs: list[int] = []
        th = threading.Thread(target=lambda: costs.extend(publish(node, 100.0, 1000)), name="publisher-100hz")
        th.start()
        th.join(timeout=15.0)
        assert not th.is_alive(), "publisher thread did not finish"
        wait_until(lambda: len(c.of("state")) >= 1000, 1.0)
        states = c.of("state")
    ticks = {json.loads(r.payload)["tick"] for r in states}
    assert len(ticks) >= 999, f"received {len(ticks)} of 1000 samples (>= 99.9 % required)"
    assert node.drops == 0 and node.states == 1000
    v = jsonschema.Draft202012Validator(TELEMETRY_SCHEMA)
    for r in states:
        payload = json.loads(r.payload)
        v.validate(payload)
        assert payload["schema"] == STATE_SCHEMA
    assert states[0].encoding == f"application/json;{STATE_SCHEMA}"
    costs.sort()
    assert costs[len(costs) // 2] < 1_000_000, "offer_state median over 1 ms: it must never block"


def test_status_queryable_and_liveliness(make_node: Callable[..., Any]) -> None:
    status = {
        "config": {"robot_id": "r1", "rate_hz": 500.0},
        "loop": {"ticks": 42},
        "safety": {"state": "ok"},
    }
    node, _loop, endpoint = make_node("r1", status=lambda: status)
    with FleetSubscriber((endpoint,), "all") as sub:
        c = Collected(sub)
        assert wait_until(lambda: bool(c.of("alive")), 3.0), "no liveliness token seen"
        assert c.of("alive")[0].key == "wmr/r1/alive"
        replies = sub.query_status(2.0)
        assert len(replies) == 1
        body = json.loads(replies[0].payload)
        jsonschema.Draft202012Validator(TELEMETRY_SCHEMA).validate(body)
        assert body["schema"] == STATUS_SCHEMA and body["robot"] == "r1"
        assert body["config"] == status["config"] and body["loop"] == {"ticks": 42}
        assert body["uptime_s"] >= 0 and body["version"]
        assert body["telemetry"]["mode"] == "peer" and body["telemetry"]["drops"] == 0
        node.close()  # the robot goes away: its token disappears
        assert wait_until(lambda: bool(c.of("gone")), 3.0), "token not withdrawn"


def test_events_all_delivered_in_order(make_node: Callable[..., Any]) -> None:
    node, _loop, endpoint = make_node("r1")
    with FleetSubscriber((endpoint,), "r1") as sub:
        c = Collected(sub)
        time.sleep(0.3)
        for i in range(200):
            assert node.offer_event("waypoint", i=i)
        assert wait_until(lambda: len(c.of("events")) >= 200, 5.0)
    events = [json.loads(r.payload) for r in c.of("events")]
    assert [e["fields"]["i"] for e in events] == list(range(200))
    assert [e["seq"] for e in events] == list(range(1, 201))
    v = jsonschema.Draft202012Validator(TELEMETRY_SCHEMA)
    for e in events:
        v.validate(e)
    assert node.events_dropped == 0 and node.events_published == 200


def test_two_robots_told_apart_through_a_router(
    make_node: Callable[..., Any], router: Callable[[], str]
) -> None:
    """A fleet: r1 (peer) and r2 (client) connect to a router; one subscriber watches wmr/*."""
    r = router()
    n1, _, _ = make_node("r1", connect=(r,))
    n2, _, _ = make_node("r2", mode="client", listen=(), connect=(r,))
    with FleetSubscriber((r,), "all") as sub:
        c = Collected(sub)
        assert wait_until(lambda: {x.robot for x in c.of("alive")} == {"r1", "r2"}, 5.0)
        for i in range(20):
            n1.offer_state(tick_sample("r1", i, 50.0))
            n2.offer_state(tick_sample("r2", 1000 + i, 50.0))
            time.sleep(0.005)
        assert wait_until(lambda: len(c.of("state")) >= 40, 3.0)
        states = c.of("state")
        by_robot: dict[str, list[int]] = {}
        for x in states:
            p = json.loads(x.payload)
            assert p["robot"] == x.robot, "payload robot and key robot disagree"
            by_robot.setdefault(x.robot, []).append(p["tick"])
        assert by_robot == {"r1": list(range(20)), "r2": list(range(1000, 1020))}
        statuses = {x.robot for x in sub.query_status(2.0)}
        assert statuses == {"r1", "r2"}


def test_closed_node_offers_nothing_and_never_raises(make_node: Callable[..., Any]) -> None:
    node, _loop, _endpoint = make_node("r1")
    node.close()
    assert not node.is_open
    assert node.offer_state(tick_sample("r1", 0, 50.0)) is False
    assert node.offer_event("late") is False
    node.close()  # idempotent


_FORK_SCRIPT = """
import os, sys
from wmr.runtime.loop.commands import CommandBox
from wmr.runtime.telemetry.config import TelemetryConfig
from wmr.runtime.telemetry.publisher import TelemetryNode
node = TelemetryNode(TelemetryConfig(enabled=True, listen=(sys.argv[1],)), "r1", CommandBox(), dict).open()
pid = os.fork()
if pid == 0:
    print("child", node.is_open, node.offer_state({"a": 1}), flush=True)
    node.close()
    sys.exit(0)
_, status = os.waitpid(pid, 0)
print("parent", node.is_open, node.offer_state({"a": 1}), os.waitstatus_to_exitcode(status), flush=True)
node.close()
"""


def test_a_forked_child_sees_the_node_closed_and_exits_cleanly() -> None:
    import subprocess
    import sys

    r = subprocess.run(
        [sys.executable, "-c", _FORK_SCRIPT, f"tcp/127.0.0.1:{free_port()}"],
        capture_output=True, text=True, timeout=30, cwd=ROOT,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines() == ["child False False", "parent True True 0"], r.stdout + r.stderr
