"""Scripted events through the real loop (fakes, estimator, supervisor) in simulated time: each input
reaches its safe state within its budget; latching, refused resets, recovery, bumpless restart."""

from __future__ import annotations

import dataclasses
import itertools
from typing import Any

import pytest
from wmr.runtime.cli.sim import run_one
from wmr.runtime.loop.clock import VirtualClock
from wmr.runtime.loop.runtime import Runtime
from wmr.runtime.ports import sim_host, virtual_time_ports
from wmr.runtime.sim.events import Event, EventRunner
from wmr.runtime.sim.scenario import load_scenario
from wmr.runtime.sim.scenario_loop import loop_config

DT = 0.002


def _events(name: str) -> list[dict[str, Any]]:
    run = run_one(load_scenario(name), "eso-asmc")
    assert run.events is not None
    return run.events


def test_touch_torque_off_same_tick_latched_then_recovers() -> None:
    touch, reset, start = _events("event-touch")
    assert touch["state_entered"] == "ESTOP" and touch["ticks_until_reaction"] == 0
    assert touch["distance_until_standstill_m"] is not None  # it came to rest (coasting, torque off)
    assert reset["answer"].startswith("accepted") and reset["state_entered"] == "STOP"
    assert start["state_entered"] == "RUN"


@pytest.mark.parametrize(
    ("scenario", "state", "budget_s"),
    [
        ("event-silent-imu", "STOP", 0.1),  # imu_timeout_s
        ("event-silent-position", "STOP", 1.0),  # position_timeout_s
        ("event-heartbeat-loss", "FAULT", 0.05),  # drives_timeout_s
        ("event-emcy", "FAULT", 0.0),
    ],
)
def test_input_reaches_safe_state_within_budget(scenario: str, state: str, budget_s: float) -> None:
    (ev,) = _events(scenario)
    assert ev["state_entered"] == state
    assert ev["ticks_until_reaction"] <= round(budget_s / DT) + 1  # its timeout + one tick


def test_obstacle_standstill_before_contact() -> None:
    (ev,) = _events("event-obstacle")
    assert ev["state_entered"] in ("SLOW", "STOP")
    assert ev["min_obstacle_clearance_m"] > 0.0
    assert ev["distance_until_standstill_m"] is not None


def test_garbage_is_counted_not_a_stop() -> None:
    (ev,) = _events("event-garbage-position")
    assert ev["state_entered"] is None  # malformed frames are skipped; the stream is still fresh


def test_loop_stall_stops_the_robot() -> None:
    (ev,) = _events("event-stall")
    assert ev["state_entered"] == "STOP" and ev["ticks_until_reaction"] <= 1


def _run(
    events: tuple[Event, ...], duration: float = 6.0
) -> tuple[Runtime, EventRunner, list[tuple[float, float]]]:
    scenario = dataclasses.replace(load_scenario("event-touch"), events=events)
    cfg = loop_config(scenario, "eso-asmc")
    clock = VirtualClock()
    host = sim_host(cfg)
    assert host is not None
    runner = EventRunner(events, stall=clock.stall, world=host.world)
    rt = Runtime(cfg, virtual_time_ports(cfg, host, clock))
    torques: list[tuple[float, float]] = []
    rt.hooks.append(runner)
    rt.hooks.append(lambda r, now: torques.append(host.world.torque))
    rt.run(duration)
    return rt, runner, torques


def test_reset_refused_while_cause_persists_then_accepted() -> None:
    rt, runner, _ = _run(
        (
            Event("touch", 1.0, duration_s=3.0),
            Event("command", 2.5, command="reset"),
            Event("command", 4.5, command="reset"),
        )
    )
    _, early, late = runner.outcomes
    assert early.command_answer.startswith("refused") and "touch pressed" in early.command_answer
    assert late.command_answer.startswith("accepted")
    assert rt.safety is not None and rt.safety.supervisor.counters["touch"] == 1


def test_restart_after_estop_is_bumpless() -> None:
    rt, _, torques = _run(
        (
            Event("touch", 1.0, duration_s=0.2),
            Event("command", 4.5, command="reset"),
            Event("command", 4.6, command="start"),
        ),
        duration=7.0,
    )
    # The first torque after the ESTOP period is where the drives were re-engaged (at the reset).
    estop_end = next(i for i in range(round(1.5 / DT), len(torques)) if torques[i] != (0.0, 0.0))
    # While latched the master commands no torque: the drives brake on their own quick stop ramp
    # (opposing the motion), then hold torque off at standstill.
    assert all(t == (0.0, 0.0) for t in torques[round(2.0 / DT) : estop_end])
    # 20 ticks: StarGazer fixes (every 50 ticks) move the pose estimate, which is not a re-engagement effect.
    window = torques[estop_end - 1 : estop_end + 20]
    steps = [max(abs(a[0] - b[0]), abs(a[1] - b[1])) for a, b in itertools.pairwise(window)]
    assert max(steps) < 1.0, f"torque jump {max(steps):.2f} N m on re-engagement"
    assert rt.safety is not None and rt.safety.output.state.value == "RUN"
