"""Velocity commands in the loop (cmd/velocity): the reference is the commanded twist integrated (the
tracking controller keeps running), within the acceleration limits; out-of-order commands are dropped
and counted; a lost sender (no command within the dead-man time) brings a controlled stop."""

from __future__ import annotations

import dataclasses
import itertools
import math
from pathlib import Path

from wmr.control.trajectories import Hold
from wmr.control.twist_reference import TwistLimits, TwistReference
from wmr.control.types import Reference
from wmr.runtime.config.runtime_config import load_config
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
        ref.advance(t)
        speeds.append(ref.sample(t).v_mps)
        ref.command(0.5, 0.0, t)
    assert all(b - a <= 0.5 * dt + 1e-12 for a, b in itertools.pairwise(speeds))
    last_command = t
    while t < last_command + 2.0:
        t += dt
        ref.advance(t)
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
