"""Telemetry off the loop thread (runtime/telemetry/tick_record.py, sender.py): a tick record gives the
payloads the loop used to build, JSON for JSON; a full ring drops the newest records and counts them (the
status reply, ``wmr telemetry``'s gaps); the loop runs on while the sender is stuck in a put; closing
sends what is queued and joins the thread within its bound.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import threading
import time
from collections.abc import Callable
from types import SimpleNamespace
from typing import Any, ClassVar

import jsonschema
import pytest
from conftest import wait_until
from wmr.control.controller import ControllerStatus
from wmr.control.types import Reference
from wmr.runtime.config.runtime_config import load_config
from wmr.runtime.log import Log
from wmr.runtime.loop import telemetry_stage
from wmr.runtime.loop.paths import PathProgress
from wmr.runtime.loop.runtime import Runtime
from wmr.runtime.loop.sdnotify import SdNotifier
from wmr.runtime.ports import robot_ports
from wmr.runtime.safety import SafetyInputs, SafetyOutput, SafetyState
from wmr.runtime.telemetry.publisher import TelemetryNode
from wmr.runtime.telemetry.scene import proximity_block
from wmr.runtime.telemetry.schema import (
    ODOM_SCHEMA,
    STATE_SCHEMA,
    dumps,
    odom_sample,
    schema_for,
    state_sample,
    wrap_pi,
)
from wmr.runtime.telemetry.sender import RING_CAPACITY, TelemetrySender
from wmr.runtime.telemetry.subscriber import FleetSubscriber, RobotView
from wmr.runtime.telemetry.tick_record import FIELDS, SIZE, fill, new_record, samples


class _Est:
    def pose_covariance(self) -> tuple[float, ...]:
        return (0.01, 0.002, -0.001, 0.02, 0.003, 0.004)

    def covariance_diag(self) -> tuple[float, ...]:
        return (0.01, 0.02, 0.004, 1e-5, 0.03, 0.04)


def _plan() -> Any:
    path = SimpleNamespace(
        arc_length_at=lambda t: 0.5 * t, remaining_m=lambda t: 3.0 - 0.5 * t, time_to_go_s=lambda t: 6.0 - t
    )
    return SimpleNamespace(path_id="p1", t_splice_s=2.0, path=path)


def _tick(case: str) -> dict[str, Any]:
    """One tick's values as the loop has them."""
    nan = math.nan
    return {
        "tick": 6170,
        "now_s": 12.34,
        "mono_ns": 4567191200631,
        "unix_s": 1765970000.25,
        "pose": (0.412, -0.911, -1.99 if case != "wrap" else 7.5),
        "ref": Reference(0.415, -0.909, -1.99 if case != "wrap" else -9.0, 1.0, -1.0, 0.0, 0.0),
        "status": ControllerStatus(1.001, -0.999, 0.002, -0.001, 0.003, -0.31, 0.05, 1.62, nan if case == "nan" else 1.55),
        "v": 0.998,
        "w": -1.002,
        "cmd": (2.1, 4.3),
        "tau": (2.1, 4.3) if case != "stop" else (0.0, 0.0),
        "out": SafetyOutput(
            SafetyState.STOP if case == "stop" else SafetyState.RUN,
            ("operator stop",) if case == "stop" else (),
            0.0 if case == "stop" else 1.0, case != "stop", True, False, False, False,
            0.8 if case == "prox" else math.inf, 1,
        ),
        "wake": nan if case == "nan" else 250.0,
        "compute": 180.0,
        "overruns": 3,
        "missed": 1,
        "tau_path": 3.0,
        "plan": _plan() if case == "path" else None,
        "prox": (True, True, True) if case == "prox" else None,
        "inp": SafetyInputs(ranges=(0.8, None, math.inf, 1.2), obstacle_detected=True, obstacle_distance_m=0.5,
                            touch_pressed=False),
    }  # fmt: skip


def _old_payloads(v: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """What the loop's telemetry stage built before issue 15 (its tick(), written out as it was)."""
    x, y, yaw = v["pose"]
    yaw = wrap_pi(yaw)
    ref, st, out = v["ref"], v["status"], v["out"]
    progress = PathProgress(None)  # type: ignore[arg-type]
    progress.plan = v["plan"]
    inp = v["inp"]
    prox = None
    if v["prox"] is not None:  # drivers_proximity: the drivers' latest readings, as the supervisor has them
        prox = proximity_block(list(inp.ranges), out.clearance_m, inp.obstacle_detected, inp.obstacle_distance_m,
                               inp.touch_pressed)  # fmt: skip
    state = state_sample(
        robot="sim", t_s=v["now_s"], tick=v["tick"], x=x, y=y, yaw=yaw, x_d=ref.x_m, y_d=ref.y_m,
        phi_d=wrap_pi(ref.phi_rad), v_d=ref.v_mps, w_d=ref.w_radps, x_e=st.x_e, y_e=st.y_e, phi_e=st.phi_e,
        v=v["v"], w=v["w"], v_c=st.v_c, w_c=st.w_c, tau_cmd_r=v["cmd"][0], tau_cmd_l=v["cmd"][1],
        tau_r=v["tau"][0], tau_l=v["tau"][1], d_v=st.d_hat_v, d_w=st.d_hat_w, mu_v=st.mu_hat_v,
        mu_w=st.mu_hat_w, safety=out.state.value, reasons=out.reasons, wake_p99_us=v["wake"],
        compute_p99_us=v["compute"], overruns=v["overruns"], missed_ticks=v["missed"], mono_ns=v["mono_ns"],
        path=progress.state(v["tau_path"]) if progress.plan is not None else None, proximity=prox,
    )  # fmt: skip
    xx, xy, xa, yy, ya, aa = _Est().pose_covariance()
    _, _, _, gyro_var, slip_var, skid_var = _Est().covariance_diag()
    odom = odom_sample(
        robot="sim", t_s=v["now_s"], mono_ns=v["mono_ns"], unix_s=v["unix_s"], x=x, y=y, yaw=yaw, v=v["v"],
        w=v["w"], pose_cov=((xx, xy, xa), (xy, yy, ya), (xa, ya, aa)), twist_var=(slip_var, skid_var, gyro_var),
    )  # fmt: skip
    return state, odom


def _fill(rec: list[Any], v: dict[str, Any], est: Any = None) -> None:
    est = est if est is not None else _Est()
    progress = PathProgress(None)  # type: ignore[arg-type]
    progress.plan = v["plan"]
    fill(
        rec, v["tick"], v["now_s"], v["mono_ns"], v["unix_s"], v["pose"], v["ref"], v["status"], v["v"], v["w"],
        v["cmd"][0], v["cmd"][1], v["tau"][0], v["tau"][1], v["out"], v["wake"], v["compute"], v["overruns"],
        v["missed"], progress, v["tau_path"], v["prox"], v["inp"], est,
    )  # fmt: skip


@pytest.mark.parametrize("case", ["plain", "stop", "path", "prox", "nan", "wrap"])
def test_a_record_gives_the_old_payloads_json_for_json(case: str) -> None:
    v = _tick(case)
    rec = new_record()
    _fill(rec, v)
    state, odom = samples("sim", rec)
    old_state, old_odom = _old_payloads(v)
    assert odom is not None
    assert dumps(state) == dumps(old_state)
    assert dumps(odom) == dumps(old_odom)
    for payload, name in ((state, STATE_SCHEMA), (odom, ODOM_SCHEMA)):
        jsonschema.Draft202012Validator(schema_for(name)).validate(json.loads(dumps(payload)[0]))
    if case == "nan":
        assert dumps(state)[1], "a non-finite number is cleaned to null"
    if case == "path":
        assert state["path"] == {
            "path_id": "p1",
            "done_m": 0.5,
            "left_m": 2.5,
            "time_to_go_s": 5.0,
            "started": True,
        }


def test_the_record_has_a_fixed_layout_and_no_estimator_means_no_odometry() -> None:
    assert len(FIELDS) == SIZE == len(set(FIELDS))
    rec = new_record()
    v = _tick("plain")
    _fill(rec, v)
    assert len(rec) == SIZE
    progress = PathProgress(None)  # type: ignore[arg-type]
    fill(rec, 1, 0.1, 1, 0.0, (0.0, 0.0, 0.0), v["ref"], v["status"], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, v["out"],
         1.0, 1.0, 0, 0, progress, 0.0, None, None, None)  # fmt: skip
    assert len(rec) == SIZE and samples("sim", rec)[1] is None


class _Node:
    """Stands in for TelemetryNode: keeps the payloads it is offered; ``gate`` cleared: a put that hangs."""

    def __init__(self, put_s: float = 0.0) -> None:
        self.states: list[dict[str, Any]] = []
        self.odoms: list[dict[str, Any]] = []
        self.scenes: list[dict[str, Any]] = []
        self.gate = threading.Event()
        self.gate.set()
        self.inside = threading.Event()
        self.put_s = put_s

    def offer_state(self, sample: dict[str, Any]) -> bool:
        self.inside.set()
        self.gate.wait()
        if self.put_s:
            time.sleep(self.put_s)
        self.states.append(sample)
        return True

    def offer_odom(self, sample: dict[str, Any]) -> bool:
        self.odoms.append(sample)
        return True

    def offer_scene(self, sample: dict[str, Any]) -> bool:
        self.scenes.append(sample)
        return True


def _hand_over(sender: TelemetrySender, tick: int) -> bool:
    rec = sender.claim()
    if rec is None:
        return False
    v = _tick("plain")
    v["tick"] = tick
    _fill(rec, v)
    sender.publish()
    return True


def test_a_full_ring_drops_the_newest_records_and_counts_them() -> None:
    node = _Node()
    node.gate.clear()  # the first put hangs
    sender = TelemetrySender(node, "sim", capacity=8).start()  # type: ignore[arg-type]
    try:
        assert _hand_over(sender, 0)
        assert node.inside.wait(5.0), "the sender never took the first record"
        taken = [t for t in range(1, 20) if _hand_over(sender, t)]
        assert taken == list(range(1, 8)), "the slot being sent is not reused; the newest are dropped"
        c = sender.counters()
        assert c["records"] == 8 and c["records_dropped"] == 12 and c["records_pending"] == 8
        node.gate.set()
        assert wait_until(lambda: sender.counters()["records_pending"] == 0, 3.0)
        assert [s["tick"] for s in node.states] == list(range(8)), "what was queued goes out, in order"
        assert len(node.odoms) == 8
        assert _hand_over(sender, 20)  # room again
    finally:
        node.gate.set()
        assert sender.close(2.0)
    assert sender.counters()["records_sent"] == 9


def test_closing_sends_what_is_queued_and_joins_within_its_bound() -> None:
    node = _Node(put_s=0.002)
    node.gate.clear()
    sender = TelemetrySender(node, "sim", capacity=64).start()  # type: ignore[arg-type]
    for t in range(50):
        assert _hand_over(sender, t)
    sender.offer_scene(1.0, [(0.0, 0.0, 0.0)])
    node.gate.set()
    t0 = time.monotonic()
    assert sender.close(1.0), "the sender did not end"
    assert time.monotonic() - t0 < 1.0
    assert [s["tick"] for s in node.states] == list(range(50)) and not sender.running
    # A sender stuck in a put: close() gives up at its bound and says so; the records stay counted.
    stuck = _Node()
    stuck.gate.clear()
    sender = TelemetrySender(stuck, "sim").start()  # type: ignore[arg-type]
    assert _hand_over(sender, 0) and _hand_over(sender, 1)
    assert stuck.inside.wait(5.0)
    t0 = time.monotonic()
    assert not sender.close(0.2)
    assert 0.15 < time.monotonic() - t0 < 1.0
    assert sender.counters()["records_pending"] == 2
    stuck.gate.set()


def test_a_record_that_cannot_be_built_is_counted_and_the_sender_goes_on() -> None:
    node = _Node()
    errors: list[BaseException] = []
    sender = TelemetrySender(node, "sim", on_error=errors.append).start()  # type: ignore[arg-type]
    rec = sender.claim()
    assert rec is not None
    rec[:] = [None] * SIZE  # not a record: samples() raises
    sender.publish()
    assert _hand_over(sender, 7)
    assert sender.close(2.0)
    assert sender.errors == 1 and len(errors) == 1 and [s["tick"] for s in node.states] == [7]


def test_the_status_reply_and_wmr_telemetry_show_the_drops(make_node: Callable[..., Any]) -> None:
    node, _loop, endpoint = make_node("r1")
    gate = threading.Event()
    put = node.offer_state

    def hanging(sample: dict[str, Any]) -> bool:
        gate.wait()
        return bool(put(sample))

    node.offer_state = hanging
    sender = TelemetrySender(node, "r1", capacity=4).start()
    node.sender = sender
    try:
        with FleetSubscriber((endpoint,), "r1", events=False) as sub:
            time.sleep(0.5)
            ticks = list(range(0, 200, 10))
            for t in ticks[:10]:  # the first one hangs in the put, 3 more queued, 6 dropped
                _hand_over(sender, t)
            body = json.loads(sub.query_status(2.0)[0].payload)
            assert body["telemetry"]["records_dropped"] == 6 and body["telemetry"]["records_pending"] == 4
            assert body["telemetry"]["ring_capacity"] == 4
            gate.set()
            assert wait_until(lambda: sender.counters()["records_pending"] == 0, 3.0)
            for t in ticks[10:]:
                _hand_over(sender, t)
                assert wait_until(lambda: sender.counters()["records_pending"] == 0, 3.0)
            view = RobotView("r1")
            got: list[int] = []

            def all_arrived() -> bool:
                got.extend(_states(sub, view))
                return len(got) >= 14

            assert wait_until(all_arrived, 3.0)
            assert got == ticks[:4] + ticks[10:]
            assert view.gaps == 6, "wmr telemetry's live line counts the dropped records as gaps"
            body = json.loads(sub.query_status(2.0)[0].payload)
            assert body["telemetry"]["records_dropped"] == 6 and body["telemetry"]["records_sent"] == 14
    finally:
        gate.set()
        sender.close(2.0)


def _states(sub: FleetSubscriber, view: RobotView) -> list[int]:
    out = []
    for rec in sub.drain(0.05):
        if rec.kind == "state":
            p = json.loads(rec.payload)
            view.add_state(p, rec.mono_ns)
            out.append(p["tick"])
    return out


class _StuckNode(TelemetryNode):
    """A node that opens no session and whose state put never returns (until the test ends)."""

    made: ClassVar[list[_StuckNode]] = []
    gate = threading.Event()

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.made.append(self)

    def open(self) -> TelemetryNode:
        return self

    def close(self) -> None:
        pass

    def offer_state(self, sample: dict[str, Any]) -> bool:
        self.gate.wait()
        return True

    def offer_odom(self, sample: dict[str, Any]) -> bool:
        return True

    def offer_scene(self, sample: dict[str, Any]) -> bool:
        return True

    def offer_event(self, event: str, level: str = "info", **fields: object) -> bool:
        return True

    def link_lost(self) -> bool:
        return False


def test_the_loop_runs_on_while_the_sender_is_stuck_in_a_put(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(telemetry_stage, "TelemetryNode", _StuckNode)
    _StuckNode.made = []
    _StuckNode.gate.clear()
    cfg = load_config()
    cfg = dataclasses.replace(
        cfg,
        loop=dataclasses.replace(cfg.loop, rate_hz=500.0),
        telemetry=dataclasses.replace(cfg.telemetry, enabled=True, rate_hz=50.0),
    )
    lines = io.StringIO()
    rt = Runtime(cfg, robot_ports(cfg, notifier=SdNotifier(None), log=Log(lines)))
    try:
        t0 = time.monotonic()
        summary = rt.run(3.0)
        took = time.monotonic() - t0
    finally:
        _StuckNode.gate.set()
    st = summary.stats
    assert st.ticks >= 0.9 * 3.0 * 500.0 - 500, "the loop did not keep its rate"
    # A loop waiting on the stuck put would wait for good; the bound only keeps a loaded machine's noise out.
    assert st.stages["publish"].percentile_us(99) < 5000.0
    c = _StuckNode.made[0].counters()
    assert c["records_sent"] == 0 and c["records_pending"] == RING_CAPACITY
    assert c["records"] == RING_CAPACITY, "the ring filled and nothing was taken from it"
    offered = -(-st.ticks // 10)  # a record every 10th tick, the first tick's included
    handed, dropped = int(str(c["records"])), int(str(c["records_dropped"]))
    assert abs(handed + dropped - offered) <= 1, (c, st.ticks)
    text = lines.getvalue()
    assert "telemetry_ring_full" in text and "telemetry_sender_stuck" in text
    assert took < 3.0 + 10.0, "closing waited for the stuck sender beyond its bound"
