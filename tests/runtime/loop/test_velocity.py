"""Velocity commands in the loop (cmd/velocity): the reference is the commanded twist integrated (the
tracking controller keeps running), within the acceleration limits; out-of-order commands are dropped
and counted; a lost sender (no command within the dead-man time) brings a controlled stop."""

from __future__ import annotations

import dataclasses
import io
import itertools
import json
import math
from pathlib import Path

from wmr.control.trajectories import Hold
from wmr.control.twist_reference import TwistLimits, TwistReference
from wmr.control.types import Reference
from wmr.runtime.config.runtime_config import load_config
from wmr.runtime.log import Log
from wmr.runtime.loop.clock import VirtualClock
from wmr.runtime.loop.runtime import Runtime
from wmr.runtime.ports import sim_host, virtual_time_ports
from wmr.runtime.telemetry.config import TelemetryConfig


def _args(v: float, w: float, seq: int) -> tuple[tuple[str, str], ...]:
    return (("v", repr(v)), ("w", repr(w)), ("seq", str(seq)))


def test_the_twist_ramps_within_its_limits_and_stops_after_the_dead_man_time() -> None:
    lim = TwistLimits(v_max_mps=0.5, a_max_mps2=0.5, deadman_s=0.3)
    ref = TwistReference(Reference(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), 0.0, lim)
    assert ref.command(2.0, 0.0, 0.0) == (0.5, 0.0)  # clamped to v_max
    dt, t = 0.002, 0.0
    speeds = []
    while t < 0.25:
        t += dt
        ref.advance(t, t)
        speeds.append(ref.sample(t).v_mps)
        ref.command(0.5, 0.0, t)
    assert all(b - a <= 0.5 * dt + 1e-12 for a, b in itertools.pairwise(speeds))
    last_command = t
    while t < last_command + 2.0:
        t += dt
        ref.advance(t, t)
    assert ref.at_rest and ref.sample(t).x_m > 0.0


def test_velocity_commands_drive_the_robot_and_a_lost_sender_stops_it() -> None:
    cfg = dataclasses.replace(load_config(), telemetry=TelemetryConfig(), trajectory=Hold())
    seq = [0]
    stopped_sending = 4.0
    answers = []
    speeds: list[tuple[float, float]] = []

    def teleop(rt: Runtime, now_s: float) -> None:
        t = now_s - rt.motion_start_s
        if 0.5 < t < stopped_sending and rt.stats.ticks % 10 == 0:  # 50 Hz
            seq[0] += 1
            answers.append(rt.commands.put("velocity", _args(0.4, 0.2, seq[0]), source="test"))
            if seq[0] == 20:  # a late, out-of-order sample
                answers.append(rt.commands.put("velocity", _args(1.0, 0.0, 3), source="test"))

    def observe(tick: int, now_s: float, tau_r: float, tau_l: float, state: str) -> None:
        speeds.append((now_s - rt.motion_start_s, math.hypot(*rt._last_zeta)))

    ports = virtual_time_ports(
        cfg, sim_host(cfg), VirtualClock(), tick_hooks=[teleop], tick_observers=[observe]
    )
    rt = Runtime(cfg, ports)
    rt.run(8.0)
    results = [rt.commands.wait(a, 0.0) for a in answers]
    assert sum(1 for r in results if r is not None and not r.accepted) == 1
    assert rt.paths.velocity_dropped == 1
    moving = [v for t, v in speeds if 2.5 < t < stopped_sending]
    assert moving and min(moving) > 0.3  # following the commanded 0.4 m/s
    # Stopped within the dead-man time plus the ramp (0.4 m/s at 0.5 m/s^2) and the controller's lag.
    limits = rt.paths.twist_limits
    settle = stopped_sending + limits.deadman_s + 0.4 / limits.a_max_mps2 + 1.0
    assert all(v < 0.02 for t, v in speeds if t > settle), [v for t, v in speeds if t > settle][:5]


def test_a_recorded_teleoperation_replays_bit_for_bit(tmp_path: Path) -> None:
    import yaml
    from wmr.runtime.record.reader import read_recording
    from wmr.runtime.record.recorder import Recorder
    from wmr.runtime.record.replay import Replayer
    from wmr.runtime.record.replay_config import replay_config

    raw = yaml.safe_load(Path(load_config().source).read_text(encoding="utf-8"))
    raw["trajectory"] = {"kind": "hold"}
    raw["telemetry"] = {"enabled": False}
    raw["sim"]["devices"] = "emulated"
    (tmp_path / "hold.yaml").write_text(yaml.safe_dump(raw), encoding="utf-8")
    cfg = load_config(tmp_path / "hold.yaml")
    seq = [0]

    def teleop(rt: Runtime, now_s: float) -> None:
        if 0.3 < now_s - rt.motion_start_s < 1.5 and rt.stats.ticks % 25 == 0:
            seq[0] += 1
            rt.commands.put("velocity", _args(0.3, -0.2, seq[0]), source="test")

    rec = Recorder(tmp_path / "teleop.mcap", cfg)
    Runtime(cfg, rec.ports(tick_hooks=[teleop])).run(2.5)
    rec.close()
    recording = read_recording(tmp_path / "teleop.mcap")
    assert sum(1 for items, _ in recording.commands.values() for c in items if c.name == "velocity") == seq[0]
    result = Replayer(recording, replay_config(recording)).run()
    assert result.identical, result.as_dict()["first_divergence"]


# ---------------------------------------------------------------- a stop while velocity commands drive


def test_a_twist_past_its_dead_man_time_rests_at_once_when_path_time_stands_still() -> None:
    lim = TwistLimits(deadman_s=0.3)
    ref = TwistReference(Reference(1.0, 2.0, 0.5, 0.4, 0.1, 0.0, 0.0), 5.0, lim, now_s=10.0)
    ref.command(0.4, 0.1, 10.0)
    ref.advance(5.0, 20.0)  # path time stands still (a STOP at scale 0): nothing moves, nothing ramps
    assert not ref.at_rest
    ref.rest(10.2)  # within the dead-man time (loop time): the command still counts
    assert not ref.at_rest
    ref.rest(10.4)
    assert ref.at_rest and ref.sample(5.0)[:3] == (1.0, 2.0, 0.5)


def test_an_ended_twist_holds_its_speeds_while_stopping_and_follows_no_command() -> None:
    lim = TwistLimits(a_max_mps2=0.5, deadman_s=0.3)
    ref = TwistReference(Reference(0.0, 0.0, 0.0, 0.4, 0.0, 0.0, 0.0), 0.0, lim, now_s=0.0)
    ref.command(0.4, 0.0, 0.0)
    ref.anchor(1.0, -1.0, 0.3)
    ref.end()
    assert ref.ended and ref.command(0.1, 0.5, 0.1) == (0.1, 0.5)  # clamped and answered, not followed
    ref.advance(0.1, 0.1, stopping=True)  # the time-scaling stops it: the twist adds no ramp of its own
    r = ref.sample(0.1)
    assert (r.v_mps, r.w_radps) == (0.4, 0.0)
    assert math.isclose(r.x_m, 1.0 + 0.04 * math.cos(0.3)) and math.isclose(
        r.y_m, -1.0 + 0.04 * math.sin(0.3)
    )
    ref.advance(0.2, 0.2)  # a stop that cleared before the reference stood: it ramps to rest
    assert math.isclose(ref.sample(0.2).v_mps, 0.35)
    ref.rest(0.2)
    assert ref.at_rest


Action = tuple[float, str]


def _drive(
    actions: list[Action], duration_s: float
) -> tuple[Runtime, list[tuple[float, str, float, float, float]], list[str]]:
    """The default circle (configs/sim.yaml) in virtual time with ``actions`` at their motion times:
    ``velocity`` (v=0.5, w=0), ``stop``, ``estop``, ``reset``, ``start``, ``path`` (2 m straight on
    from the reference). Returns the runtime, (t, state, measured v, x, y) every tick, the log's lines."""
    cfg = dataclasses.replace(load_config(), telemetry=TelemetryConfig())
    pending = sorted(actions)
    ticks: list[tuple[float, str, float, float, float]] = []

    def act(rt: Runtime, now_s: float) -> None:
        if rt.motion_start_s == 0.0:
            return
        while pending and now_s - rt.motion_start_s >= pending[0][0]:
            _, name = pending.pop(0)
            if name == "velocity":
                rt.commands.put("velocity", _args(0.5, 0.0, 1), source="test")
            elif name == "path":
                r = rt.trajectory.sample(rt.safety.scaler.tau) if rt.safety is not None else None
                assert r is not None
                pts = [[r.x_m + d * math.cos(r.phi_rad), r.y_m + d * math.sin(r.phi_rad)] for d in (0, 1, 2)]
                got = rt.paths.prepare(json.dumps({"path_id": "after", "points": pts}))
                assert not isinstance(got, str), got
                rt.commands.put("path", got[0], source="test", payload=got[1])
            else:
                rt.commands.put(name, (), source="test")

    def observe(tick: int, now_s: float, tau_r: float, tau_l: float, state: str) -> None:
        ticks.append((now_s - rt.motion_start_s, state, rt._last_zeta[0], rt.estimator.x, rt.estimator.y))

    logs = io.StringIO()
    ports = virtual_time_ports(
        cfg, sim_host(cfg), VirtualClock(), tick_hooks=[act], tick_observers=[observe], log=Log(stream=logs)
    )
    rt = Runtime(cfg, ports)
    rt.run(duration_s)
    assert not pending
    return rt, ticks, logs.getvalue().splitlines()


def _backed_up_m(ticks: list[tuple[float, str, float, float, float]], after_s: float) -> float:
    """How far the robot drove backwards after ``after_s``: its measured speed's negative part,
    integrated (one tick is 2 ms at 500 Hz)."""
    return sum(max(0.0, -v) for t, _, v, _, _ in ticks if t > after_s) * 0.002


def _states(rt: Runtime) -> list[str]:
    return [state for _, state, _, _ in rt.transitions_since(0.0)]


def test_a_stop_after_velocity_commands_stops_along_the_robots_motion_and_stays_in_stop() -> None:
    # Before: the twist took over at the circle's reference 0.5 m beside the converging robot, and the
    # STOP held the reference there: the robot backed up towards it and the stop monitor tripped ESTOP.
    rt, ticks, _ = _drive([(1.0, "velocity"), (1.1, "stop")], 4.0)
    assert _states(rt) == ["RUN", "STOP"] and rt.safety is not None
    assert rt.safety.supervisor.counters["stop_monitor"] == 0
    assert min(v for t, _, v, _, _ in ticks if t > 1.1) > -0.03  # no backing up
    assert _backed_up_m(ticks, 1.1) < 0.02
    assert all(abs(v) < 0.02 for t, _, v, _, _ in ticks if t > 3.0)  # at rest
    twist = rt.paths.twist
    assert twist is not None and twist.ended and twist.at_rest


def test_an_estop_after_velocity_commands_ends_the_twist_and_a_restart_does_not_drive_back() -> None:
    actions = [(1.0, "velocity"), (1.1, "estop"), (2.5, "reset"), (2.6, "start")]
    rt, ticks, _ = _drive(actions, 4.5)
    assert _states(rt) == ["RUN", "ESTOP", "STOP", "RUN"] and rt.safety is not None
    assert rt.safety.supervisor.counters["stop_monitor"] == 0
    twist = rt.paths.twist
    assert twist is not None and twist.ended and twist.at_rest
    # The drives' quick stop ran the robot on past the frozen reference; re-engaged, it stays put.
    assert all(abs(v) < 0.03 for t, _, v, _, _ in ticks if t > 2.6)


def test_a_lost_sender_after_a_velocity_command_stops_the_robot_where_it_drives() -> None:
    rt, ticks, _ = _drive([(1.0, "velocity")], 4.5)
    assert _states(rt) == ["RUN"]
    assert min(v for t, _, v, _, _ in ticks if t > 1.0) > -0.03
    assert _backed_up_m(ticks, 1.0) < 0.02
    assert all(abs(v) < 0.02 for t, _, v, _, _ in ticks if t > 4.0)
    twist = rt.paths.twist
    assert twist is not None and twist.at_rest and not twist.ended


def test_a_path_after_velocity_commands_is_followed_to_its_end() -> None:
    rt, ticks, lines = _drive([(1.0, "velocity"), (3.5, "path")], 12.0)
    assert _states(rt) == ["RUN"]
    assert any("event=path_done path_id=after" in line for line in lines), [
        line for line in lines if "path" in line
    ]
    assert _backed_up_m([r for r in ticks if r[0] < 3.5], 1.0) < 0.02


def test_after_a_stop_and_a_start_a_path_replaces_the_velocity_twist_and_is_followed() -> None:
    # Before: path time stood still in the STOP, so the twist never came to rest and every path was
    # refused with "velocity commands are driving the robot".
    actions = [(1.0, "velocity"), (1.1, "stop"), (3.0, "start"), (3.5, "path")]
    rt, ticks, lines = _drive(actions, 12.0)
    assert _states(rt) == ["RUN", "STOP", "RUN"]
    assert _backed_up_m([r for r in ticks if r[0] < 3.0], 1.1) < 0.02
    assert rt.paths.twist is None
    assert any("event=path_done path_id=after" in line for line in lines), [
        line for line in lines if "path" in line
    ]
    assert rt.safety is not None and rt.safety.supervisor.counters["stop_monitor"] == 0
