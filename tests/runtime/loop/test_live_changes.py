"""Operator changes while the loop runs: gains and trajectory, validated like the config file."""

from __future__ import annotations

import dataclasses

import pytest
from wmr.runtime.config.runtime_config import load_config
from wmr.runtime.config.tools import ConfigError
from wmr.runtime.loop.clock import VirtualClock
from wmr.runtime.loop.live_changes import apply_gains, named_trajectory
from wmr.runtime.loop.runtime import Runtime
from wmr.runtime.ports import virtual_time_ports
from wmr.runtime.sim.scenario import load_scenario
from wmr.runtime.sim.scenario_loop import loop_config


def test_apply_gains_validates_like_the_config() -> None:
    cfg = load_config().controller
    new = apply_gains(cfg, (("k1", "2.0"), ("lambda_v", "0.8"), ("switching", "saturation")))
    assert new.kinematic.k1 == 2.0 and new.asmc.lambda_v == 0.8 and new.asmc.switching.value == "saturation"
    assert new.kinematic.k2 == cfg.kinematic.k2
    with pytest.raises(ConfigError, match="gains.kp: unknown gain"):
        apply_gains(cfg, (("kp", "1"),))
    with pytest.raises(ConfigError, match="controller.kinematic.k1: expected a number"):
        apply_gains(cfg, (("k1", "fast"),))
    with pytest.raises(ConfigError, match="controller.kinematic.k1: expected > 0"):
        apply_gains(cfg, (("k1", "-1"),))


def test_gains_of_a_slip_asmc_keep_its_slip_section() -> None:
    """The slip section round-trips through a live change (its keys are nested in the config)."""
    from wmr.runtime.config.controller import parse_controller
    from wmr.runtime.config.tools import Section

    cfg = parse_controller(Section({"kind": "slip-asmc", "slip": {"skid_filter_s": 0.3}}, "controller"))
    new = apply_gains(cfg, (("k1", "1.2"),))
    assert new.kind == "slip-asmc" and new.kinematic.k1 == 1.2
    assert new.slip == cfg.slip


def test_named_trajectory() -> None:
    assert named_trajectory("circle").sample(0.0).y_m == 1.0
    with pytest.raises(ConfigError, match="expected one of line, circle"):
        named_trajectory("spiral")


def test_gains_and_trajectory_commands_in_the_loop() -> None:
    scenario = dataclasses.replace(load_scenario("event-touch"), events=())
    cfg = loop_config(scenario, "eso-asmc")
    clock = VirtualClock()
    rt = Runtime(cfg, virtual_time_ports(cfg, None, clock))
    tokens: dict[str, int] = {}

    def operator(r: Runtime, now_s: float) -> None:
        t = now_s - r.motion_start_s
        if t > 1.0 and "gains" not in tokens:
            tokens["gains"] = r.commands.put("gains", (("k1", "2.5"),), source="test")
            tokens["bad"] = r.commands.put("gains", (("k1", "-3"),), source="test")
        if t > 2.0 and "trajectory" not in tokens:
            tokens["trajectory"] = r.commands.put("trajectory", (("name", "circle"),), source="test")

    rt.hooks.append(operator)
    rt.run(4.0)
    good = rt.commands.wait(tokens["gains"], 0.0)
    bad = rt.commands.wait(tokens["bad"], 0.0)
    traj = rt.commands.wait(tokens["trajectory"], 0.0)
    assert good is not None and good.accepted
    assert bad is not None and not bad.accepted and "controller.kinematic.k1" in bad.reason
    assert traj is not None and traj.accepted
    assert rt.controller_config.kinematic.k1 == 2.5
    assert rt.trajectory.sample(0.0).y_m == 1.0  # the circle
