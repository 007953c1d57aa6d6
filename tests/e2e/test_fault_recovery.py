"""Issue 10, safety and recovery, through the public entry point `wmr sim --scenario NAME --json`:
every fault path ends in a safe state that an operator can recover from (the shipped fault scenarios).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest
from wmr.control.asmc import AsmcController, AsmcGains
from wmr.control.eso import FalEso
from wmr.control.params import PAPER_ROBOT, KinematicGains
from wmr.control.types import Measurement, Reference
from wmr.runtime.cli.main import main

G = 9.80665


def _sim(capsys: pytest.CaptureFixture[str], scenario: str) -> dict[str, Any]:
    code = main(["sim", "--scenario", scenario, "--json"])
    out = capsys.readouterr().out
    assert code == 0, out
    result: dict[str, Any] = json.loads(out)
    return result


def _by_kind(run: dict[str, Any]) -> dict[tuple[str, float], dict[str, Any]]:
    return {(e["command"] or e["kind"], e["time_s"]): e for e in run["events"]}


def test_emcy_then_reset_and_start_runs_again(capsys: pytest.CaptureFixture[str]) -> None:
    """10.1: the FAULT of a resettable drive fault is cleared by the operator's reset (the drive gets
    its fault-reset edge) and the start brings the robot back to RUN by 7 s."""
    ev = _by_kind(_sim(capsys, "event-emcy-reset"))
    assert ev[("emcy", 2.0)]["state_entered"] == "FAULT"
    reset, start = ev[("reset", 6.5)], ev[("start", 6.6)]
    assert reset["answer"].startswith("accepted") and reset["state_entered"] == "STOP"
    assert start["answer"].startswith("accepted") and start["state_entered"] == "RUN"


def test_a_persisting_drive_fault_refuses_the_reset_with_its_reason(
    capsys: pytest.CaptureFixture[str],
) -> None:
    run = _sim(capsys, "event-emcy-persistent")
    ev = _by_kind(run)
    reset = ev[("reset", 6.5)]
    assert reset["answer"].startswith("refused") and "drive fault: EMCY 0x2310" in reset["answer"]
    assert reset["state_entered"] is None and reset["caused_transition"] is False
    assert run["final_state"] == "FAULT"


def test_heartbeat_loss_then_reset_once_the_drives_are_back(capsys: pytest.CaptureFixture[str]) -> None:
    ev = _by_kind(_sim(capsys, "event-heartbeat-loss-reset"))
    assert ev[("heartbeat_loss", 2.0)]["state_entered"] == "FAULT"
    assert ev[("reset", 6.5)]["answer"].startswith("accepted")
    assert ev[("start", 6.6)]["state_entered"] == "RUN"


def test_a_stall_stops_without_escalating_to_estop(capsys: pytest.CaptureFixture[str]) -> None:
    """10.2: after a loop stall the controlled STOP follows its ramp; residual creep is no ESTOP."""
    run = _sim(capsys, "event-stall")
    stall = run["events"][0]
    assert stall["state_entered"] == "STOP"
    assert run["final_state"] == "STOP"


def test_a_long_stall_stops_where_the_robot_is(capsys: pytest.CaptureFixture[str]) -> None:
    """A 2 s hang (as SIGSTOP): the robot is past its frozen reference when the loop resumes; the STOP
    re-anchors there and holds, instead of driving back until the stop monitor latches an ESTOP."""
    run = _sim(capsys, "event-stall-long")
    assert run["events"][0]["state_entered"] == "STOP"
    assert run["final_state"] == "STOP"
    assert run["final_error_m"] < 0.05


def test_touch_is_an_active_stop_on_a_dry_floor(capsys: pytest.CaptureFixture[str]) -> None:
    """10.3: at 0.5 m/s with the robot's torque limit: standstill within 0.10 m and 0.5 s, heading kept."""
    touch = _sim(capsys, "event-touch")["events"][0]
    assert touch["state_entered"] == "ESTOP" and touch["ticks_until_reaction"] == 0
    assert touch["distance_until_standstill_m"] <= 0.10
    assert touch["standstill_after_s"] <= 0.5
    assert abs(touch["yaw_change_until_standstill_deg"]) < 1.0


def test_touch_on_ice_stops_as_short_as_friction_allows(capsys: pytest.CaptureFixture[str]) -> None:
    """On ice (mu 0.1, rolling resistance 0.015) no stop is shorter than v^2 / (2 (mu + crr) g): the
    quick stop gets within 30 % of it (10 % below for the robot's speed just under 0.5 m/s)."""
    touch = _sim(capsys, "event-touch-icy")["events"][0]
    bound = 0.5**2 / (2.0 * (0.1 + 0.015) * G)
    assert 0.9 * bound <= touch["distance_until_standstill_m"] <= 1.3 * bound
    dry = _sim(capsys, "event-touch")["events"][0]
    assert touch["distance_until_standstill_m"] > 1.5 * dry["distance_until_standstill_m"]


def test_a_drive_fault_while_slow_does_not_reach_the_obstacle(capsys: pytest.CaptureFixture[str]) -> None:
    ev = _by_kind(_sim(capsys, "event-fault-while-slow"))
    assert ev[("obstacle", 2.0)]["state_entered"] == "SLOW"
    fault = ev[("emcy", 2.5)]
    assert fault["state_entered"] == "FAULT" and fault["standstill_after_s"] is not None
    assert ev[("obstacle", 2.0)]["min_obstacle_clearance_m"] > 0.2
    assert abs(fault["yaw_change_until_standstill_deg"]) < 2.0  # one drive's fault: the other brakes with it


def test_events_are_credited_only_with_the_transitions_they_caused(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """10.5: a touch during an outage's STOP is credited with its ESTOP, not with the later reset."""
    ev = _by_kind(_sim(capsys, "event-touch-during-outage"))
    outage, touch = ev[("silence", 2.0)], ev[("touch", 3.5)]
    assert outage["state_entered"] == "STOP" and any("position fix" in r for r in outage["reasons"])
    assert touch["state_entered"] == "ESTOP" and "touch pressed" in touch["reasons"]
    assert touch["ticks_until_reaction"] == 0
    assert "operator reset" in ev[("reset", 6.0)]["reasons"]


def test_an_event_that_causes_nothing_says_so(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "nothing.yaml"
    path.write_text(
        "name: nothing\nduration_s: 5.0\ndt_s: 0.002\ntrajectory: {kind: line, vx_mps: 0.5, vy_mps: 0.0}\n"
        "slip: {kind: none}\ninitial: reference\n"
        "events:\n  - {kind: garbage, at_s: 1.0, device: imu, frames: 5}\n"
        "  - {kind: command, at_s: 3.5, command: stop}\n",
        encoding="utf-8",
    )
    garbage, stop = _sim(capsys, str(path))["events"]
    assert garbage["state_entered"] is None and garbage["caused_transition"] is False
    assert stop["state_entered"] == "STOP"


def test_a_live_gain_change_that_would_make_the_observer_unstable_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """10.4: `gains bandwidth_radps=900` with the fal observer is refused (validated at the largest dt
    the loop may clamp to), and the run goes on."""
    path = tmp_path / "gains.yaml"
    path.write_text(
        "name: gains\nduration_s: 3.0\ndt_s: 0.002\ntrajectory: {kind: line, vx_mps: 0.5, vy_mps: 0.0}\n"
        "slip: {kind: none}\ninitial: reference\n"
        "controller: {observer: {kind: fal, bandwidth_radps: 100.0}}\n"
        "events:\n  - {kind: command, at_s: 1.0, command: gains, payload: 'bandwidth_radps=900'}\n"
        "  - {kind: command, at_s: 1.5, command: gains, payload: 'bandwidth_radps=150'}\n",
        encoding="utf-8",
    )
    run = _sim(capsys, str(path))
    refused, accepted = run["events"]
    assert (
        refused["answer"].startswith("refused") and "controller.observer.bandwidth_radps" in refused["answer"]
    )
    assert accepted["answer"].startswith("accepted")
    assert run["final_state"] == "RUN" and run["invalid_steps"] == 0


def test_a_controller_whose_observer_cannot_step_returns_an_invalid_output() -> None:
    eso = (FalEso(400.0, 0.5, 0.01), FalEso(400.0, 0.5, 0.01))
    ctl = AsmcController(PAPER_ROBOT, KinematicGains(), AsmcGains(), eso)
    m = Measurement(0.0, 0.0, 0.0, 0.0, 0.0)
    ref = Reference(0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0)
    assert ctl.update(m, ref, 0.001)[0].valid
    out, status = ctl.update(m, ref, 0.006)  # 400 rad/s * 6 ms = 2.4: forward Euler unstable
    assert not out.valid and out.right_nm == 0.0 and out.left_nm == 0.0
    assert math.isfinite(status.d_hat_v)
