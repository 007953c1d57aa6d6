"""Paths in the loop (runtime/loop/paths.py, path_stage.py): checked off the tick, spliced without a
jump, followed to path_done, replaced (path_aborted), refused with a reason, replayed bit for bit."""

from __future__ import annotations

import dataclasses
import io
import json
import math
from pathlib import Path
from typing import Any

import pytest
from wmr.control.trajectories import Line
from wmr.runtime.config.paths import PathsConfig
from wmr.runtime.config.runtime_config import RuntimeConfig, load_config
from wmr.runtime.log import Log
from wmr.runtime.loop.clock import VirtualClock
from wmr.runtime.loop.paths import parse_path_message
from wmr.runtime.loop.runtime import Runtime
from wmr.runtime.ports import sim_host, virtual_time_ports
from wmr.runtime.telemetry.config import TelemetryConfig

CFG = PathsConfig()


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        ("[1, 2", "not JSON"),
        ('{"points": [[0, 0], [NaN, 1]]}', "not JSON"),
        ("[[0, 0], [1, 1]]", "expected a JSON object"),
        ('{"points": [[0, 0], [1, 1]], "extra": 1}', "unknown key(s) extra"),
        ('{"points": [[0, 0], [1, 1]], "frame": "odom"}', "map frame"),
        ('{"points": [[0, 0], [1, 1]], "poses": [[0, 0, 0]]}', "either points"),
        ('{"points": [[0, 0], [1, true]]}', "point 1: expected 2 numbers"),
        ('{"poses": [[0, 0], [1, 1]]}', "point 0: expected 3 numbers"),
        ('{"points": [[0, 0], [1, 1]], "speeds": [1]}', "one number (m/s) per point"),
        ('{"path_id": 7, "points": [[0, 0], [1, 1]]}', "path_id"),
    ],
)
def test_a_path_message_is_refused_with_its_reason(text: str, reason: str) -> None:
    got = parse_path_message(text, CFG)
    assert isinstance(got, str) and reason in got, got


def test_too_many_points_or_bytes_are_refused_before_any_work() -> None:
    many = json.dumps({"points": [[float(i), 0.0] for i in range(CFG.max_points + 1)]})
    assert "more than paths.max_points" in str(parse_path_message(many, CFG))
    small = dataclasses.replace(CFG, max_payload_bytes=1024)
    assert "max_payload_bytes" in str(parse_path_message(" " * 2000, small))


def _sim(tmp_trajectory: Any = None) -> RuntimeConfig:
    cfg = load_config()
    return dataclasses.replace(cfg, telemetry=TelemetryConfig(), trajectory=tmp_trajectory or Line(0.3, 0.0))


def _ahead(rt: Runtime, dist: float, turn: float) -> list[list[float]]:
    assert rt.safety is not None
    r = rt.trajectory.sample(rt.safety.scaler.tau + rt.cfg.paths.splice_lead_s)
    pts = [[r.x_m + d * math.cos(r.phi_rad), r.y_m + d * math.sin(r.phi_rad)] for d in (0.5, dist / 2, dist)]
    for k in range(1, 4):
        a = r.phi_rad + turn * k / 3
        pts.append([pts[-1][0] + 0.4 * math.cos(a), pts[-1][1] + 0.4 * math.sin(a)])
    return pts


def _send(rt: Runtime, body: dict[str, Any]) -> int | str:
    """What the zenoh thread does with a cmd/path message: prepare (plan), then put it in the box."""
    got = rt.paths.prepare(json.dumps(body))
    if isinstance(got, str):
        return got
    args, plan = got
    return rt.commands.put("path", args, source="test", payload=plan)


def test_a_path_is_followed_to_its_end_and_a_replacement_splices_without_a_jump() -> None:
    cfg = _sim()
    logs = io.StringIO()
    sent: dict[str, int | str] = {}
    steps: list[float] = []
    last: list[tuple[float, float]] = []

    def operator(rt: Runtime, now_s: float) -> None:
        t = now_s - rt.motion_start_s
        if t > 1.0 and "a" not in sent:
            sent["a"] = _send(rt, {"path_id": "a", "points": _ahead(rt, 3.0, 1.0)})
        if t > 6.0 and "b" not in sent:
            sent["b"] = _send(rt, {"path_id": "b", "points": _ahead(rt, 2.0, -1.0)})

    def reference(tick: int, now_s: float, tau_r: float, tau_l: float, state: str) -> None:
        ref = rt.path_sample
        assert ref is not None
        if last:
            steps.append(math.hypot(ref.x_m - last[0][0], ref.y_m - last[0][1]))
            last.clear()
        last.append((ref.x_m, ref.y_m))

    clock = VirtualClock()
    ports = virtual_time_ports(
        cfg, sim_host(cfg), clock, tick_hooks=[operator], tick_observers=[reference], log=Log(logs)
    )
    rt = Runtime(cfg, ports)
    rt.run(25.0)
    lines = logs.getvalue().splitlines()
    assert all(isinstance(v, int) and v > 0 for v in sent.values()), sent
    assert rt.commands.wait(int(sent["a"]), 0.0) is not None
    assert any("event=path_started path_id=a" in ln for ln in lines)
    assert any("event=path_aborted path_id=a" in ln and "replaced" in ln for ln in lines), lines
    done = [ln for ln in lines if "event=path_done path_id=b" in ln]
    assert done, lines
    assert float(done[0].split("final_error_m=")[1].split()[0]) <= 0.05
    # Virtual time: every tick is one period; the reference never moves more than v_max in it.
    assert max(steps) <= cfg.paths.v_max_mps / cfg.loop.rate_hz * 1.0001


def test_a_start_far_from_the_robot_is_refused_and_the_motion_unchanged() -> None:
    cfg = _sim()
    said: list[int | str] = []

    def operator(rt: Runtime, now_s: float) -> None:
        if now_s - rt.motion_start_s > 1.0 and not said:
            said.append(_send(rt, {"points": [[100.0, 100.0], [101.0, 100.0]]}))

    rt = Runtime(cfg, virtual_time_ports(cfg, sim_host(cfg), VirtualClock(), tick_hooks=[operator]))
    rt.run(2.0)
    assert isinstance(said[0], str) and "paths.max_start_distance_m" in said[0]
    assert rt.paths.progress.plan is None and isinstance(rt.trajectory, Line)


def test_a_recorded_run_with_a_path_replays_bit_for_bit(tmp_path: Path) -> None:
    """The command records the message and its splice time; the replay plans it again, in the tick."""
    import yaml
    from wmr.runtime.record.reader import read_recording
    from wmr.runtime.record.recorder import Recorder
    from wmr.runtime.record.replay import Replayer
    from wmr.runtime.record.replay_config import replay_config

    raw = yaml.safe_load(Path(load_config().source).read_text(encoding="utf-8"))
    raw["trajectory"] = {"kind": "line", "vx_mps": 0.3, "vy_mps": 0.0}
    raw["telemetry"] = {"enabled": False}
    raw["sim"]["devices"] = "emulated"
    (tmp_path / "line.yaml").write_text(yaml.safe_dump(raw), encoding="utf-8")
    cfg = load_config(tmp_path / "line.yaml")  # the recording keeps the file: the replay reads it back
    sent: list[int | str] = []

    def operator(rt: Runtime, now_s: float) -> None:
        if now_s - rt.motion_start_s > 0.5 and not sent:
            sent.append(_send(rt, {"path_id": "r", "points": _ahead(rt, 1.5, 0.8)}))

    rec = Recorder(tmp_path / "path.mcap", cfg)
    rt = Runtime(cfg, rec.ports(tick_hooks=[operator]))
    rt.run(2.5)
    rec.close()
    assert sent and isinstance(sent[0], int)
    recording = read_recording(tmp_path / "path.mcap")
    assert any(c[0].name == "path" for c, _ in recording.commands.values()), "the path command was recorded"
    result = Replayer(recording, replay_config(recording)).run()
    d = result.as_dict()
    assert result.identical, (d["first_divergence"], d["notes"])


def test_duplicate_points_with_their_speeds_are_planned() -> None:
    """A planner's repeated point (and its speed) is dropped, not a refusal for mismatched speeds."""
    from wmr.control.types import Reference
    from wmr.runtime.loop.paths import path_limits, plan_request

    cfg = load_config()
    req = parse_path_message(
        json.dumps({"points": [[0.5, 0], [1, 0], [1, 0], [2, 0.5]], "speeds": [0.3, 0.3, 0.2, 0.3]}), CFG
    )
    assert not isinstance(req, str)
    rest = Line(0.3, 0.0)
    limits = path_limits(CFG, cfg.model, cfg.safety.wheel_speed_limit_radps)
    plan = plan_request(req, before=rest, t_splice_s=0.0, limits=limits, slip_speed_scale=1.0)
    assert plan.points == 3 and plan.path.length_m > 1.5
    assert isinstance(plan.spliced.sample(0.0), Reference)


def test_a_robot_holding_its_pose_takes_a_path_from_rest() -> None:
    """trajectory kind hold: the robot waits; the path starts at rest where it stands."""
    from wmr.control.trajectories import Hold

    cfg = _sim(Hold())
    logs = io.StringIO()
    sent: list[int | str] = []

    def planner(rt: Runtime, now_s: float) -> None:
        if now_s - rt.motion_start_s > 0.5 and not sent:
            sent.append(_send(rt, {"path_id": "h", "points": [[0.5, 0.0], [1.5, 0.3], [2.0, 1.0]]}))

    rt = Runtime(
        cfg, virtual_time_ports(cfg, sim_host(cfg), VirtualClock(), tick_hooks=[planner], log=Log(logs))
    )
    rt.run(20.0)
    assert sent and isinstance(sent[0], int), sent
    assert "event=path_done path_id=h" in logs.getvalue(), logs.getvalue()
