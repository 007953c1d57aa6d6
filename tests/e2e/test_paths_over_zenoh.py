"""`wmr run` (sim) takes paths over zenoh from another process: followed to their end, replaced halfway
without a jump in the reference, hostile messages refused with the motion unchanged (issue 13)."""

from __future__ import annotations

import json
import math
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

import yaml
from e2e_helpers import ROOT, WMR, end_run, free_port, start_run, wait_for
from wmr.runtime.config.runtime_config import LoopConfig
from wmr.runtime.telemetry.subscriber import open_client, send_command

ROBOT = "e2e-path"
V_MAX = 0.5  # paths.v_max_mps (the default)


class _Watch:
    """The robot's state samples and events, as a subscriber in this (another) process sees them."""

    def __init__(self, session: Any) -> None:
        self.states: list[dict[str, Any]] = []
        self.events: list[dict[str, Any]] = []
        self.odom: list[dict[str, Any]] = []
        self._lock = threading.Lock()
        self._subs = [
            session.declare_subscriber(f"wmr/{ROBOT}/telemetry/state", self._on(self.states)),
            session.declare_subscriber(f"wmr/{ROBOT}/telemetry/events", self._on(self.events)),
            session.declare_subscriber(f"wmr/{ROBOT}/telemetry/odom", self._on(self.odom)),
        ]

    def _on(self, into: list[dict[str, Any]]) -> Any:
        def put(sample: Any) -> None:
            with self._lock:
                into.append(json.loads(sample.payload.to_bytes()))

        return put

    def last_state(self) -> dict[str, Any]:
        with self._lock:
            return self.states[-1]

    def event(self, name: str, path_id: str) -> dict[str, Any] | None:
        with self._lock:
            for e in self.events:
                if e["event"] == name and e["fields"].get("path_id") == path_id:
                    return e
        return None

    def wait(self, until: Any, timeout_s: float) -> Any:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            got = until()
            if got:
                return got
            time.sleep(0.02)
        with self._lock:  # what the robot said meanwhile: the events and its last state
            seen = [(e["event"], e["fields"]) for e in self.events][-10:]
            last = self.states[-1] if self.states else {}
        raise AssertionError(
            f"timed out after {timeout_s} s; events {seen}; safety {last.get('safety')}, path {last.get('path')}"
        )


def _ahead(state: dict[str, Any], turn: float) -> list[list[float]]:
    """A path from 0.8 m ahead of the reference along its heading, then turning by ``turn`` (rad)."""
    ref = state["ref"]
    x, y, phi = ref["x_m"], ref["y_m"], ref["phi_rad"]
    pts = [[x + d * math.cos(phi), y + d * math.sin(phi)] for d in (0.8, 1.6, 2.4)]
    for k in range(1, 5):
        a = phi + turn * k / 4
        pts.append([pts[-1][0] + 0.5 * math.cos(a), pts[-1][1] + 0.5 * math.sin(a)])
    return pts


def _send(session: Any, body: dict[str, Any] | str) -> tuple[bool, str]:
    text = body if isinstance(body, str) else json.dumps(body)
    out = send_command(session, ROBOT, "path", text, timeout_s=5.0)
    return out.accepted, out.reason


def test_paths_from_another_process_are_followed_replaced_and_refused(tmp_path: Path) -> None:
    port = free_port()
    cfg = yaml.safe_load((ROOT / "configs" / "sim.yaml").read_text())
    cfg["robot_id"] = ROBOT
    cfg["trajectory"] = {"kind": "line", "vx_mps": 0.3, "vy_mps": 0.0}  # waiting for a planner, slowly
    cfg["telemetry"]["listen"] = [f"tcp/127.0.0.1:{port}"]
    cfg["telemetry"]["rate_hz"] = cfg["loop"]["rate_hz"]  # every tick's reference: the jump check
    config = tmp_path / "sim.yaml"
    config.write_text(yaml.safe_dump(cfg))
    proc, sock = start_run(["--config", str(config), "--no-status", "--duration", "60"], tmp_path, 30.0)
    try:
        wait_for(sock)
        session = open_client([f"tcp/127.0.0.1:{port}"], timeout_s=5.0)
        try:
            watch = _Watch(session)
            watch.wait(lambda: len(watch.states) > 200, 20.0)
            moving = watch.last_state()

            # Hostile messages: refused with a reason, the motion unchanged (still the line).
            hostile: list[dict[str, Any] | str] = [
                "not json",
                '{"points": [[0, 0], [NaN, 1]]}',
                json.dumps([[0, 0], [1, 1]]),
                {"points": [[0.0, 0.0]]},
                {"points": [[1000.0, 0.0], [1001.0, 0.0]]},
                {"points": [[5.0, 5.0]] * 3},
                {"points": [[0.0, 0.0], [1.0, "a"]]},
                {"points": [[0.0, 0.0], [1.0, 0.0]], "speeds": [1e9, 1e9]},
                {"points": [[float(i), 0.0] for i in range(20_000)]},
                {"points": [[0.0, 0.0], [1.0, 0.0]], "frame": "odom"},
            ]
            for body in hostile:
                ok, reason = _send(session, body)
                assert not ok and reason, (body if isinstance(body, str) else str(body)[:80], reason)
            assert all(e["event"] != "path_started" for e in watch.events)
            assert watch.last_state().get("path") is None and moving.get("path") is None

            # Path A, sent by `wmr cmd ROBOT path FILE` (another process): accepted.
            a = tmp_path / "a.csv"
            a.write_text("x,y\n" + "".join(f"{x},{y}\n" for x, y in _ahead(watch.last_state(), 1.2)))
            sent = subprocess.run(
                [*WMR, "cmd", ROBOT, "path", str(a), "--connect", f"tcp/127.0.0.1:{port}", "--timeout", "5"],
                capture_output=True,
                text=True,
                timeout=60,
            )
            assert sent.returncode == 0, sent.stdout + sent.stderr
            watch.wait(lambda: watch.event("path_started", "a"), 10.0)
            # Halfway along A: path B replaces it.
            watch.wait(
                lambda: (
                    (p := watch.last_state().get("path"))
                    and p["path_id"] == "a"
                    and p["done_m"] > p["left_m"]
                ),
                60.0,
            )
            ok, reason = _send(session, {"path_id": "b", "points": _ahead(watch.last_state(), -1.0)})
            assert ok, reason
            aborted = watch.wait(lambda: watch.event("path_aborted", "a"), 10.0)
            assert "replaced" in aborted["fields"]["reason"]
            done = watch.wait(lambda: watch.event("path_done", "b"), 60.0)
            assert done["fields"]["final_error_m"] <= 0.05
            final = watch.last_state()
            # Velocity commands from this process at 20 Hz follow; then the sender dies (stops sending).
            seq = 0
            end = time.monotonic() + 3.0
            while time.monotonic() < end:
                seq += 1
                out = send_command(
                    session, ROBOT, "velocity", json.dumps({"v": 0.3, "w": 0.2, "seq": seq}), 2.0
                )
                assert out.accepted, out.reason
                time.sleep(0.05)
            driving = watch.last_state()
            died = time.monotonic()
            # Standstill within the dead-man time plus the stop from 0.3 m/s (0.6 s at 0.5 m/s^2) and the
            # controller's settling.
            watch.wait(lambda: abs(watch.last_state()["zeta"]["v_mps"]) < 0.02, 0.3 + 0.6 + 2.0)
            stopped_after = time.monotonic() - died
        finally:
            session.close()
    finally:
        end_run(proc, sock)
    # No jump in the reference between two ticks, through both splices: it moves at most v_max times the
    # loop's dt (the path time a tick advances by; the reference of tick k is sampled at the path time
    # tick k-1 reached, so its step is bounded by that tick's dt: the wake-to-wake time before it).
    # Up to path B's end: the velocity commands' twist takes over at the robot's pose, a step of the
    # tracking error (docs/telemetry.md).
    by_tick = {s["tick"]: s for s in watch.states if s["tick"] <= final["tick"]}
    period = 1.0 / cfg["loop"]["rate_hz"]
    factor = cfg["loop"].get("dt_clamp_factor", LoopConfig().dt_clamp_factor)
    lo, hi = period / factor, period * factor
    worst, checked = 0.0, 0
    for k, s1 in by_tick.items():
        s0, before = by_tick.get(k - 1), by_tick.get(k - 2)
        if s0 is None or before is None:
            continue  # a dropped sample: no pair to judge
        dt = min(max(s0["t_s"] - before["t_s"], lo), hi)  # the loop's dt: measured, then clamped
        step = math.hypot(s1["ref"]["x_m"] - s0["ref"]["x_m"], s1["ref"]["y_m"] - s0["ref"]["y_m"])
        worst = max(worst, step / dt)
        checked += 1
    assert checked > 1000
    assert worst <= V_MAX * 1.001, worst
    assert final["error"]["position_m"] <= 0.05
    assert abs(driving["zeta"]["v_mps"] - 0.3) < 0.05 and driving.get("path") is None
    # Odometry for planners at the state's rate: valid against its schema, the same pose as the state.
    import jsonschema
    from wmr.runtime.telemetry.schema import ODOM_SCHEMA, schema_for

    assert len(watch.odom) > 1000
    validator = jsonschema.Draft202012Validator(schema_for(ODOM_SCHEMA))
    odom = watch.odom[-1]
    validator.validate(odom)
    assert odom["frame_id"] == "map" and odom["child_frame_id"] == "base_link"
    q = odom["pose"]["orientation"]
    assert abs(q["z"] ** 2 + q["w"] ** 2 - 1.0) < 1e-9 and odom["pose"]["covariance"][0] > 0.0
    assert stopped_after <= 0.3 + 0.6 + 2.0
