"""The live ``trajectory`` command takes every kind the configuration's ``trajectory`` section takes, with
its parameters (``wmr cmd ROBOT trajectory figure-eight a_m=1.5 period_s=12``), and refuses what the
configuration refuses, with the key path (csv aside: a file on the robot, sent as a path instead)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest
from wmr.control.trajectories import TRAJECTORY_KINDS, Circle, FigureEight, Line
from wmr.runtime.config.profiles import parse_trajectory
from wmr.runtime.config.runtime_config import load_config
from wmr.runtime.config.tools import ConfigError, Section
from wmr.runtime.loop.clock import VirtualClock
from wmr.runtime.loop.live_changes import live_trajectory, trajectory_args
from wmr.runtime.loop.runtime import Runtime
from wmr.runtime.ports import sim_host, virtual_time_ports
from wmr.runtime.telemetry.publisher import parse_command

#: One set of parameters per kind, as a configuration file could give them.
PARAMS = {
    "line": {"vx_mps": 0.3, "vy_mps": 0.0, "x0_m": 0.5},
    "circle": {"radius_m": 2.0, "omega_radps": 0.25, "cx_m": 1.0},
    "figure-eight": {"a_m": 1.5, "period_s": 12.0},
    "lemniscate": {"a_m": 1.0, "period_s": 30.0},
    "hold": {"x0_m": 0.1, "y0_m": -0.2, "phi0_rad": 0.5},
}


def _args(text: str) -> tuple[tuple[str, str], ...]:
    got = trajectory_args(text)
    assert not isinstance(got, str), got
    return got


def test_every_kind_of_the_configuration_is_a_live_trajectory_with_its_parameters() -> None:
    assert set(PARAMS) == set(TRAJECTORY_KINDS)
    for kind, params in PARAMS.items():
        from_config = parse_trajectory(Section({"kind": kind, **params}, "trajectory"), Path("."))
        text = " ".join([kind, *(f"{k}={v}" for k, v in params.items())])
        said, live = live_trajectory(_args(text))
        assert live == from_config, kind
        assert said == text
        said, default = live_trajectory(_args(kind))  # every parameter has a default
        assert said == kind and default == parse_trajectory(Section({"kind": kind}, "trajectory"), Path("."))


@pytest.mark.parametrize(
    ("text", "words"),
    [
        (
            "figure8",
            "trajectory: expected one of line, circle, figure-eight, lemniscate, hold; got 'figure8'",
        ),
        ("circle spin=2", "unknown parameter 'spin'"),
        ("circle omega_radps=0", "omega_radps must be != 0"),
        ("circle radius_m=fast", "trajectory.radius_m: expected a number"),
        ("circle radius_m=inf", "trajectory.radius_m: expected a finite number"),
        ("circle radius_m=1 radius_m=2", "trajectory.radius_m: given twice"),
        ("csv", "send the points with cmd/path"),
    ],
)
def test_what_the_configuration_refuses_is_refused(text: str, words: str) -> None:
    with pytest.raises(ConfigError, match=words.replace("(", r"\(")):
        live_trajectory(_args(text))


def test_the_command_syntax_over_zenoh() -> None:
    key = "wmr/r1/cmd/trajectory"
    assert parse_command(key, "figure-eight a_m=1.5, period_s=12") == (
        "trajectory",
        (("name", "figure-eight"), ("a_m", "1.5"), ("period_s", "12")),
    )
    assert parse_command(key, "circle") == ("trajectory", (("name", "circle"),))
    for bad in ("", "a_m=1", "circle radius_m", "circle radius_m=1;reboot", "circle R=1"):
        assert isinstance(parse_command(key, bad), str), bad


def test_a_running_loop_takes_the_documented_command_and_refuses_a_wrong_one() -> None:
    """In the loop, through the command box: `wmr cmd sim trajectory figure-eight a_m=1.5 period_s=12`
    (docs/telemetry.md) replaces the circle, re-anchored where the robot is; figure8 is refused with
    the kinds, and the figure-eight keeps running."""
    cfg = load_config()
    cfg = dataclasses.replace(cfg, telemetry=dataclasses.replace(cfg.telemetry, enabled=False))
    tokens: dict[str, int] = {}

    def operator(rt: Runtime, now_s: float) -> None:
        t = now_s - rt.motion_start_s
        if rt.motion_start_s > 0.0 and t > 1.0 and not tokens:
            for name, text in (("good", "figure-eight a_m=1.5 period_s=12"), ("bad", "figure8")):
                tokens[name] = rt.commands.put("trajectory", _args(text), source="test")

    rt = Runtime(cfg, virtual_time_ports(cfg, sim_host(cfg), VirtualClock(), tick_hooks=[operator]))
    assert isinstance(rt.trajectory, Circle)
    summary = rt.run(4.0)
    good, bad = (rt.commands.wait(tokens[k], 0.0) for k in ("good", "bad"))
    assert good is not None and good.accepted and "figure-eight a_m=1.5 period_s=12" in good.reason
    assert bad is not None and not bad.accepted and "expected one of line, circle, figure-eight" in bad.reason
    assert (
        isinstance(rt.trajectory, FigureEight) and rt.trajectory.a_m == 1.5 and rt.trajectory.period_s == 12
    )
    assert rt.safety is not None and rt.safety.output.state.value == "RUN"
    assert summary.metrics is not None and math.isfinite(summary.metrics.max_error_m)
    assert not isinstance(rt.trajectory, Line)


def test_a_scenario_event_sends_the_same_command() -> None:
    from wmr.runtime.sim.events import _command_args, parse_events

    (ev,) = parse_events(
        [{"kind": "command", "at_s": 1.0, "command": "trajectory", "payload": "circle radius_m=2"}]
    )
    assert _command_args(ev) == (("name", "circle"), ("radius_m", "2"))
    said, traj = live_trajectory(_command_args(ev))
    assert said == "circle radius_m=2" and isinstance(traj, Circle) and traj.radius_m == 2.0
